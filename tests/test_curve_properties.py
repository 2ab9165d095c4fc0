"""Curve files (``gyrolab fit``): any bytes give a fit or one InputError line, never another exception (issue 22).

Property tests with hypothesis (derandomised, so a failure is reproducible),
and the fault cases of issue 22 item 3 through the command line: each one
line on stderr, exit status 2, nothing written.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gyrolab.characterize import fit_curve, read_curve
from gyrolab.cli import main
from gyrolab.errors import GyrolabError, InputError

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

# a curve a tool would print: tau in whole samples at 100 Hz, the deviation of white rate noise
GOOD = [(0.01 * 2**k, 0.01 / math.sqrt(2**k)) for k in range(6)]

# the pieces a curve file is made of, and some it should not hold
TOKENS = st.sampled_from(["tau", "adev", "tau [s]", "sigma", ",", "\t", ";", " ", "\n", "\r\n", "\r", "#", '"',
                          "0.01", "0.02", "0.04", "0.08", "0.16", "1e-3", "-0.5", "0", "nan", "inf", "1e999",
                          "x", "\ufeff", "\x00", "é", "1,5"])


def _text_of(points, header="tau [s],adev", delim=","):
    return "\n".join([header] + [f"{t!r}{delim}{a!r}" for t, a in points]) + "\n"


def _read_and_fit(path):
    """read_curve then fit_curve as `gyrolab fit` runs them (100 Hz, a record long enough for every tau)."""
    tau, adev = read_curve(path)
    return fit_curve(tau, adev, unit="deg/s", n_samples=100_000, sample_rate=100.0, source=path.name)


def _one_input_error_or_a_fit(path):
    try:
        fit = _read_and_fit(path)
    except GyrolabError as exc:
        assert "\n" not in str(exc) and str(exc).strip()
        return None
    assert fit.tau.size >= 4 and all(fit.tau[1:] > fit.tau[:-1])
    return fit


@SETTINGS
@given(data=st.binary(max_size=2048))
def test_any_bytes_give_a_fit_or_one_line(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("c") / "curve.csv"
    path.write_bytes(data)
    _one_input_error_or_a_fit(path)


@SETTINGS
@given(pieces=st.lists(TOKENS, max_size=80))
def test_any_text_of_curve_pieces_gives_a_fit_or_one_line(tmp_path_factory, pieces):
    path = tmp_path_factory.mktemp("c") / "curve.csv"
    path.write_text("".join(pieces), encoding="utf-8", errors="surrogatepass")
    _one_input_error_or_a_fit(path)


@settings(SETTINGS, max_examples=25)
@given(k=st.integers(0, len(GOOD) - 1), value=st.sampled_from(["-1e-3", "0", "nan", "inf", "-inf", "x", ""]),
       column=st.sampled_from([0, 1]))
def test_one_bad_value_is_named_by_line_and_column(tmp_path_factory, k, value, column):
    rows = [[repr(t), repr(a)] for t, a in GOOD]
    rows[k][column] = value
    path = tmp_path_factory.mktemp("c") / "curve.csv"
    path.write_text("tau [s],adev\n" + "\n".join(",".join(r) for r in rows) + "\n")
    with pytest.raises(InputError) as info:
        read_curve(path)
    assert info.value.line == k + 2 and info.value.column == ("tau [s]", "adev")[column]


@settings(SETTINGS, max_examples=15)
@given(order=st.permutations(range(len(GOOD))), delim=st.sampled_from([",", "\t", ";", " "]))
def test_a_good_curve_in_any_order_is_read_or_refused_for_its_order(tmp_path_factory, order, delim):
    points = [GOOD[i] for i in order]
    path = tmp_path_factory.mktemp("c") / "curve.csv"
    path.write_text(_text_of(points, header=delim.join(["tau", "adev"]), delim=delim))
    if list(order) == sorted(order):
        tau, adev = read_curve(path)
        assert list(tau) == [t for t, _ in GOOD] and list(adev) == [a for _, a in GOOD]
    else:
        with pytest.raises(InputError, match="does not increase from the row before"):
            read_curve(path)


def _curve(tmp, kind):
    path = tmp / "curve.csv"
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "only comments":
        path.write_text("# imu_utils\n# tau adev\n")
    elif kind == "one point":
        path.write_text(_text_of(GOOD[:1]))
    elif kind == "non-increasing tau":
        path.write_text(_text_of([GOOD[0], GOOD[2], GOOD[1], *GOOD[3:]]))
    elif kind == "repeated tau":
        path.write_text(_text_of([GOOD[0], GOOD[1], GOOD[1], *GOOD[2:]]))
    elif kind == "negative deviation":
        path.write_text(_text_of([GOOD[0], (GOOD[1][0], -GOOD[1][1]), *GOOD[2:]]))
    elif kind == "NaN deviation":
        path.write_text(_text_of(GOOD).replace(repr(GOOD[3][1]), "nan"))
    elif kind == "ragged row":
        path.write_text(_text_of(GOOD) + "0.64,0.001,7\n")
    elif kind == "not UTF-8":
        path.write_bytes(_text_of(GOOD).encode("utf-16"))
    elif kind in ("a folder", "samples 1e18", "samples too few", "rate 1e-320", "rate 1e300"):
        path.write_text(_text_of(GOOD))
        if kind == "a folder":
            path = tmp / "folder.csv"
            path.mkdir()
    else:
        raise AssertionError(kind)
    return path


@pytest.mark.parametrize("kind, options, fragment", [
    ("empty", [], "is empty (no header row and no points)"),
    ("only comments", [], "is empty (no header row and no points)"),
    ("one point", [], "has 1 point(s); a fit needs at least 4"),
    ("non-increasing tau", [], "line 4, column tau [s]: tau = 0.02 s does not increase from the row before (0.04"),
    ("repeated tau", [], "line 4, column tau [s]: tau = 0.02 s does not increase"),
    ("negative deviation", [], "line 3, column adev: data row 2 (after the header): '-0.00707"),
    ("NaN deviation", [], "line 5, column adev: data row 4 (after the header): 'nan' is not a positive"),
    ("ragged row", [], "line 8: has 3 fields where the header row (line 1) has 2"),
    ("not UTF-8", [], "is not UTF-8 text"),
    ("a folder", [], "is not a regular file"),
    ("samples 1e18", ["--samples", "1000000000000000000"], "--samples 1000000000000000000 is more than 1e+06 times"),
    ("samples too few", ["--samples", "40"], "--samples 40 is too short for the curve's longest cluster time"),
    ("rate 1e-320", ["--sample-rate", "1e-320"], "--sample-rate must be at least 2.23e-308"),
    ("rate 1e300", ["--sample-rate", "1e300"], "--samples 100000 is too short for the curve's longest cluster time"),
])
def test_fit_refuses_a_bad_curve_or_option_in_one_line(tmp_path, capsys, recwarn, kind, options, fragment):
    path = _curve(tmp_path, kind)
    argv = ["fit", str(path), "--units", "deg/s", "--samples", "100000", "--sample-rate", "100",
            "--out", str(tmp_path / "out"), "--no-plot", "-q"]
    for flag, value in zip(options[::2], options[1::2]):
        argv[argv.index(flag) + 1] = value
    status = main(argv)
    _, err = capsys.readouterr()
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert fragment in lines[0], lines[0]
    assert not (tmp_path / "out").exists()
    assert [w for w in recwarn if issubclass(w.category, RuntimeWarning)] == []

"""Property-based: malformed tables, time columns and bags always end in one line, exit 2, input unchanged.

hypothesis generates the damage (a bad cell, a ragged row, stamps that go
back or repeat, too few rows, binary junk, a bag with a NaN or backward
stamps) on a valid seeded log; every case must give exit status 2, exactly
one line on stderr naming the input, no traceback, and leave the input's bytes
as they were. derandomize=True and no example database: the same examples on
every run and machine; the example counts keep the suite to seconds.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gyrolab.cli import main
from gyrolab.io import write_imu_bag

SEED = 23
N = 240  # rows of the valid log: enough for an analysis (>= 100), few enough to be quick
HEADER = ["t [s]", "gx [deg/s]", "gy [deg/s]", "gz [deg/s]"]

SETTINGS = settings(max_examples=30, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])


def _rows(n=N, seed=SEED):
    rng = np.random.default_rng(seed)
    g = rng.normal(0.0, 0.05, (n, 3))
    return [[repr(round(i * 0.01, 10))] + [repr(float(v)) for v in g[i]] for i in range(n)]


def _text(rows, header=HEADER, delim=","):
    return "\n".join([delim.join(header)] + [delim.join(r) for r in rows]) + "\n"


def _characterize(path, *extra):
    """Run the CLI in-process: (status, stderr)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        status = main(["characterize", str(path), "--out", str(path.parent / "out"), "--no-plot", "-q", *extra])
    return status, err.getvalue()


def _assert_refused(path, *extra):
    before = hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None
    status, err = _characterize(path, *extra)
    lines = err.strip().splitlines()
    assert status == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith("gyrolab: error: ")
    assert path.name in lines[0], lines[0]
    if before is not None:
        assert hashlib.sha256(path.read_bytes()).hexdigest() == before
    assert not (path.parent / "out").exists()  # a refused run leaves no output folder behind


BAD_CELLS = st.sampled_from(["abc", "", "nan", "NaN", "inf", "-inf", "1.2.3", "--", "0x1g", "1e999", "\"\"", "1,5"])


@SETTINGS
@given(row=st.integers(0, N - 1), col=st.integers(0, 3), cell=BAD_CELLS)
def test_a_bad_cell_is_refused_naming_the_file(row, col, cell):
    rows = _rows()
    rows[row][col] = cell
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "log.csv"
        path.write_text(_text(rows), encoding="utf-8")
        _assert_refused(path)


@SETTINGS
@given(row=st.integers(0, N - 1), extra=st.integers(-2, 2).filter(lambda k: k != 0))
def test_a_ragged_row_is_refused(row, extra):
    rows = _rows()
    rows[row] = rows[row][:4 + extra] if extra < 0 else rows[row] + ["0.0"] * extra
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "ragged.csv"
        path.write_text(_text(rows), encoding="utf-8")
        _assert_refused(path)


@SETTINGS
@given(row=st.integers(1, N - 1), back=st.floats(0.0, 5.0), unit=st.sampled_from(["s", "ms"]))
def test_time_stamps_that_repeat_or_go_back_are_refused(row, back, unit):
    """t[row] <= t[row - 1]: a repeated stamp (back = 0) or one earlier than its predecessor."""
    scale = 1000.0 if unit == "ms" else 1.0
    rows = _rows()
    for r in rows:
        r[0] = repr(float(r[0]) * scale)
    rows[row][0] = repr(float(rows[row - 1][0]) - back * 0.01 * scale)
    header = [f"t [{unit}]"] + HEADER[1:]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "stamps.csv"
        path.write_text(_text(rows, header), encoding="utf-8")
        _assert_refused(path)


@SETTINGS
@given(n=st.integers(0, 99), delim=st.sampled_from([",", "\t", ";"]))
def test_too_few_rows_are_refused(n, delim):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "short.csv"
        path.write_text(_text(_rows(n), delim=delim), encoding="utf-8")
        _assert_refused(path)


@settings(SETTINGS, max_examples=20)
@given(junk=st.binary(min_size=1, max_size=4096), suffix=st.sampled_from([".csv", ".csv.gz", ".parquet", ".bag",
                                                                           ".mcap", ".db3"]))
def test_binary_junk_is_refused_in_every_format(junk, suffix):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"junk{suffix}"
        path.write_bytes(junk)
        _assert_refused(path)


@SETTINGS
@given(cut=st.floats(0.01, 0.99))
def test_a_gzip_cut_short_is_refused(cut):
    import gzip

    data = gzip.compress(_text(_rows(4000)).encode(), mtime=0)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "cut.csv.gz"
        path.write_bytes(data[: max(1, int(len(data) * cut))])
        _assert_refused(path)


@settings(SETTINGS, max_examples=8)
@given(fault=st.sampled_from(["nan", "inf", "backward", "repeat", "short", "dead"]), where=st.integers(1, N - 1),
       fmt=st.sampled_from([".mcap", ".bag"]))
def test_bag_contents_are_checked(fault, where, fmt):
    rng = np.random.default_rng(SEED)
    n = N if fault != "short" else 50
    where = min(where, n - 1)
    t = np.arange(n) * 0.01
    g = rng.normal(0.0, 0.05, (n, 3))
    if fault == "nan":
        g[where, 1] = np.nan
    elif fault == "inf":
        g[where, 2] = np.inf
    elif fault == "backward":
        t[where] = t[where - 1] - 0.02
    elif fault == "repeat":
        t[where] = t[where - 1]
    elif fault == "dead":
        g[:] = 0.25
    with tempfile.TemporaryDirectory() as tmp:
        path = write_imu_bag(Path(tmp) / f"imu{fmt}", t, g, None)
        _assert_refused(Path(path))

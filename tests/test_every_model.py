"""Every model shape the fit can select, through every output: the command line with its plot, the files, a fleet.

Issue 17: a Gauss-Markov term in the selected model crashed allan.png's legend, and a fleet of such logs
failed every log. Each case of :data:`CASES` is a seeded simulated log whose fit selects one model shape
(plain N+B+K, a Gauss-Markov bump, a low-pass with and without white noise after it, angle quantisation,
a rate ramp, two Gauss-Markov terms); the test first asserts that the fit really holds what the case is
for (so that a change in the simulator or the selection that stops reaching it fails here, rather than
quietly covering less), then checks allan.png's legend (one entry per component, a fixed colour per kind),
characterization.json, allan.csv, kalibr_imu.yaml and the terminal's model line; ``gyrolab fit`` on each
log's published curve, and a fleet over all logs, follow. A new model shape is a new row of CASES.
"""

from __future__ import annotations

import functools
import json
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pacsv
import pytest
import yaml

from gyrolab import characterize as characterize_module
from gyrolab import components, gmm
from gyrolab.allan import allan_deviation
from gyrolab.characterize import CURVE_OUTPUT_FILES, OUTPUT_FILES
from gyrolab.cli import FLAGS, main
from gyrolab.fleet import FLEET_FILES, run_fleet
from gyrolab.noise_models import KINDS
from gyrolab.simulate import GyroNoise, drifting_line, simulate_sensor

SEED = 20170117  # issue 17
N_SAMPLES = 2**17  # 22 min at 100 Hz: B's floor and K's rise both inside the Allan curve, ~1 s per log
DT = 0.01  # [s]
#: N 0.3 deg/sqrt(h), B 3.6 deg/h, K 43 deg/h/sqrt(h) (in base units: deg/sqrt(s), deg/s, deg/s/sqrt(s))
NBK = GyroNoise(angle_random_walk=0.005, bias_instability=1e-3, rate_random_walk=2e-4)
ACCEL_SCALE = 0.4  # an accelerometer axis: the gyro's noise, times this, in m/s^2 (gravity added on z)
GRAVITY = 9.80665  # [m/s^2]


@dataclass(frozen=True)
class Case:
    """One model shape.

    Attributes
    ----------
    rate : callable
        ``rate(rng) -> ndarray (N_SAMPLES,)``: one axis's rate error. [deg/s]
    holds : dict of str -> int
        Kind -> number of components of that kind (coefficient > 0) every axis's fit must hold; kinds not
        named are free.
    options : dict
        :func:`gyrolab.characterize.characterize` options beyond the defaults (the command line's flags:
        :func:`_argv`).
    axes : str
        The gyro axes written (one panel of allan.png each, the figure's cost).
    accel : bool
        Also write accelerometer axes (the same noise, scaled), which must hold the same.
    forced_gm : (int, int) or None
        (min_gm, max_gm) forced on :func:`gyrolab.gmm.fit_gmm`, for a structure no option reaches (the
        default selection stops at one Gauss-Markov term).
    """

    rate: object
    holds: dict
    options: dict = field(default_factory=dict)
    axes: str = "x"
    accel: bool = False
    forced_gm: tuple | None = None


def _angle_quantised(rng, q):
    """N+B+K plus white angle noise of standard deviation q [deg]: Q = q (Allan variance 3 Q^2 / tau^2)."""
    return simulate_sensor(N_SAMPLES, DT, NBK, rng=rng) + np.diff(q * rng.standard_normal(N_SAMPLES + 1)) / DT


def _white_after_lowpass(rng, fraction):
    """N+B+K through a 50 ms low-pass, then white noise of `fraction` of N added after the filter."""
    x = simulate_sensor(N_SAMPLES, DT, NBK, lowpass=0.05, rng=rng)
    return x + fraction * NBK.angle_random_walk / math.sqrt(DT) * rng.standard_normal(N_SAMPLES)


def _ramped(rng, ramp=5e-5):
    """N+B+K plus a rate ramp R [deg/s^2] (the rate drifts by R times the record's length)."""
    return simulate_sensor(N_SAMPLES, DT, NBK, rng=rng) + ramp * DT * np.arange(N_SAMPLES)


CASES = {
    "plain": Case(lambda rng: simulate_sensor(N_SAMPLES, DT, NBK, rng=rng),
                  holds={"N": 1, "B": 1, "K": 1, "GM": 0, "LP": 0, "Q": 0}),
    "gauss_markov": Case(lambda rng: simulate_sensor(N_SAMPLES, DT, NBK, bumps=[(0.008, 5.0)], rng=rng),
                         holds={"GM": 1, "LP": 0}, axes="xyz", accel=True),  # colours alike on 6 panels
    "lowpass": Case(lambda rng: simulate_sensor(N_SAMPLES, DT, NBK, lowpass=0.05, rng=rng),
                    holds={"LP": 1, "N": 0}),
    "lowpass_and_white": Case(lambda rng: _white_after_lowpass(rng, 0.4), holds={"LP": 1, "N": 1, "GM": 0}),
    "quantisation": Case(lambda rng: _angle_quantised(rng, 0.003), holds={"Q": 1, "GM": 0}),
    "rate_ramp": Case(_ramped, holds={"R": 1}, options={"terms": ("Q", "N", "B", "K", "R")}),
    "rate_ramp_nnls": Case(_ramped, holds={"N": 1, "R": 1},
                           options={"method": "nnls", "terms": ("N", "B", "K", "R")}),
    "sinusoid": Case(lambda rng: simulate_sensor(N_SAMPLES, DT, NBK, rng=rng) + drifting_line(
        N_SAMPLES, DT, 0.03, 23.0, rng=rng), holds={"SIN": 1, "GM": 0}),
    "wandering_line": Case(lambda rng: simulate_sensor(N_SAMPLES, DT, NBK, rng=rng) + drifting_line(
        N_SAMPLES, DT, 0.03, 17.0, excursion=0.3, correlation_time=0.5, rng=rng), holds={"OSC": 1, "GM": 0}),
    "two_gauss_markov": Case(
        lambda rng: simulate_sensor(N_SAMPLES, DT, NBK, bumps=[(0.006, 1.0), (0.004, 40.0)], rng=rng),
        holds={"GM": 2}, forced_gm=(2, 2)),
}


def _argv(options):
    """The command-line flags of characterize() options (gyrolab.cli.FLAGS)."""
    argv = []
    for name, value in options.items():
        argv += [FLAGS[name], ",".join(value) if isinstance(value, tuple) else str(value)]
    return argv


def _write_log(path, case, seed):
    """The case's log as a CSV: its gyro axes (and accelerometer axes), each axis its own seeded draws."""
    cols = {"t [s]": np.arange(N_SAMPLES) * DT}
    for i, axis in enumerate(case.axes):
        cols[f"g{axis} [deg/s]"] = case.rate(np.random.default_rng([seed, i]))
    if case.accel:
        for i, axis in enumerate(case.axes):
            gravity = GRAVITY if axis == "z" else 0.0
            cols[f"a{axis} [m/s^2]"] = gravity + ACCEL_SCALE * case.rate(np.random.default_rng([seed, 3 + i]))
    pacsv.write_csv(pa.table(cols), path)  # pyarrow's writer: floats as their shortest round-trip text, fast
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("logs")
    return {name: _write_log(folder / f"{name}.csv", case, SEED + k) for k, (name, case) in enumerate(CASES.items())}


@pytest.fixture()
def forced(monkeypatch):
    """A function that forces a case's Gauss-Markov count on every fit made while the test runs."""
    def force(case):
        if case.forced_gm is not None:
            low, high = case.forced_gm
            monkeypatch.setattr(gmm, "fit_gmm", functools.partial(gmm.fit_gmm, min_gm=low, max_gm=high))
    return force


def _expected_files(case):
    """The files characterize writes for `case`: kalibr_imu.yaml only where the log has an accelerometer."""
    return [name for name in OUTPUT_FILES if case.accel or name != "kalibr_imu.yaml"]


def _held(fit):
    """Kind -> number of components of the fit with a coefficient above 0."""
    return Counter(comp.kind for comp, _ in fit.components(fit.tau).values() if comp.coefficient > 0)


def _assert_holds(case, char):
    for a in char.axes.values():
        held = _held(a.fit)
        for kind, count in case.holds.items():
            assert held[kind] == count, (a.label, a.fit.model, dict(held))


def _run_capturing(argv, monkeypatch):
    """Run the command line; return its status and the Characterization and allan.png figure it wrote."""
    seen = {}
    write_outputs, allan_figure = characterize_module.write_outputs, characterize_module.allan_figure

    def writing(char, *args, **kwargs):
        seen["char"] = char
        return write_outputs(char, *args, **kwargs)

    def drawing(char):
        seen["figure"] = allan_figure(char)
        return seen["figure"]

    monkeypatch.setattr(characterize_module, "write_outputs", writing)
    monkeypatch.setattr(characterize_module.files, "allan_figure", drawing)
    status = main([str(a) for a in argv])
    return status, seen.get("char"), seen.get("figure")


# --------------------------------------------------------------------------- the catalogue's table


@pytest.mark.parametrize("kind", KINDS)
def test_every_kind_of_the_catalogue_has_a_label_and_a_colour(kind):
    # a new kind of gyrolab.noise_models joins gyrolab.components.STYLES (one entry); until then it would be
    # shown with the generic label and grey
    assert kind in components.STYLES, f"add {kind!r} to gyrolab.components.STYLES"


def test_an_unknown_kind_gets_a_generic_label_and_grey():
    comp = gmm.Component("XYZ", 2.5e-6, None, 3.0)
    text = components.label("XYZ1", comp)
    assert text.startswith("XYZ1 (XYZ): coefficient 2.5e-06") and "tc 3" in text
    assert components.color("XYZ1", "XYZ") == components.GENERIC_COLOR


def test_labels_are_in_the_units_asked_for():
    gm = gmm.Component("GM", 0.004**2, None, 20.0)
    assert components.label("GM1", gm) == "GM1: sigma 14.4 deg/h, T 20 s"  # 0.004 deg/s = 14.4 deg/h
    assert components.label("GM1", gm, "si", "m/s^2") == "GM1: sigma 0.004 m/s^2, T 20 s"
    assert components.label("N", gmm.Component("N", 0.01**2, None)) == "N = 0.6 deg/sqrt(h)"  # 0.01 deg/sqrt(s)
    assert components.label("LP", gmm.Component("LP", 0.01**2, None, 0.05)) == \
        "LP: N 0.6 deg/sqrt(h) low-passed, T 0.05 s"
    assert components.color("GM1", "GM") != components.color("GM2", "GM")
    line = gmm.Component("OSC", 0.01**2, None, 1.0 / (math.pi * 0.2), frequency=17.0)  # FWHM 0.2 Hz
    # a line's rms is a rate, in the record's own unit whatever the system (not B's deg/h)
    assert components.label("OSC1", line) == "OSC1: rms 0.01 deg/s at 17 Hz, FWHM 0.2 Hz"
    assert components.label("SIN2", gmm.Component("SIN", 0.01**2, None, frequency=50.0), "si", "m/s^2") == \
        "SIN2: rms 0.01 m/s^2 at 50 Hz"


# --------------------------------------------------------------------------- one log, every output


@pytest.mark.parametrize("name", list(CASES))
def test_characterize_writes_every_output_for_the_model(name, logs, tmp_path, monkeypatch, capsys, forced):
    case = CASES[name]
    forced(case)
    out = tmp_path / "out"
    status, char, fig = _run_capturing(["characterize", logs[name], "--out", out, *_argv(case.options)], monkeypatch)
    text, err = capsys.readouterr()
    assert status == 0, err
    _assert_holds(case, char)
    # every file; kalibr_imu.yaml only with an accelerometer (Kalibr's reader needs its keys)
    assert sorted(p.name for p in out.iterdir() if p.name in OUTPUT_FILES) == sorted(_expected_files(case))

    # allan.png: per panel the curve, the fit, then one entry per component, each in its kind's colour
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert len(panels) == len(char.axes)
    for ax, a in zip(panels, char.axes.values()):
        texts = [t.get_text() for t in ax.get_legend().get_texts()]
        parts = {key: comp for key, (comp, _) in a.fit.components(a.fit.tau).items() if comp.coefficient > 0}
        assert texts[1] == "fit" and len(texts) == 2 + len(parts), (a.label, texts)
        labels = {key: text for key, (_, text) in a.sensor.component_labels(a.fit).items()}
        assert texts[2:] == [labels[key] for key in parts]
        assert [t.split()[0].rstrip(":") for t in texts[2:]] == list(parts)  # "GM1: sigma ...", "N = ..."
        lines = {line.get_label(): line for line in ax.get_lines()}
        for key, comp in parts.items():
            assert lines[labels[key]].get_color() == components.color(key, comp.kind)

    # characterization.json: the model and each Gauss-Markov term, per axis
    doc = json.loads((out / "characterization.json").read_text())
    for a in char.axes.values():
        entry = doc[a.sensor.section][a.axis]
        fit_doc = entry["fit"]
        held = _held(a.fit)
        if a.fit.method == "gmm":
            assert fit_doc["model"] == a.fit.model
            assert len(fit_doc["gauss_markov"]) == held["GM"]
            for g in fit_doc["gauss_markov"]:
                assert g["sigma"] > 0 and g["correlation_time_s"] > 0 and g["sigma_unit"] == a.sensor.term_unit("B")
            assert (fit_doc["rolloff"]["lowpass"] is not None) == bool(held["LP"])
        assert set(entry["terms"]) == {a.sensor.names[s] for s in a.fit.terms}

    # allan.csv: every axis, the fit at every tau
    table = pd.read_csv(out / "allan.csv")
    assert len(table) == sum(len(a.allan) for a in char.axes.values())
    assert np.isfinite(table["fit"]).all()

    # kalibr_imu.yaml, written only with an accelerometer (Kalibr refuses a file without its keys): every key
    # a number > 0, and each component Kalibr has no key for named in a NOTE; without one, a note says why not
    assert char.kalibr["gyroscope_noise_density"] > 0 and char.kalibr["gyroscope_random_walk"] > 0
    if not case.accel:
        assert not (out / "kalibr_imu.yaml").exists()
        assert any(note.startswith("kalibr_imu.yaml not written") for note in char.notes)
    else:
        kalibr_text = (out / "kalibr_imu.yaml").read_text()
        kalibr = yaml.safe_load(kalibr_text)
        assert all(kalibr[key] > 0 for key in ("gyroscope_noise_density", "gyroscope_random_walk",
                                               "accelerometer_noise_density", "accelerometer_random_walk"))
        for a in char.axes.values():
            for key, (comp, label) in a.sensor.component_labels(a.fit).items():
                if comp.kind not in characterize_module.KALIBR_KINDS and comp.coefficient > 0:
                    assert label in kalibr_text, (a.label, key)

    # the terminal: a model line per axis naming every component beyond the table's columns N, B, K
    for a in char.axes.values():
        if a.fit.method != "gmm":
            continue
        line = next(t for t in text.splitlines() if t.startswith(f"{a.sensor.axis_prefix}{a.axis}: model "))
        for comp, label in a.sensor.component_labels(a.fit).values():
            if comp.kind not in ("N", "B", "K") and comp.coefficient > 0:
                assert label in line


@pytest.mark.parametrize("name", [n for n in CASES if CASES[n].options.get("method", "gmm") == "gmm"])
def test_fit_of_the_published_curve_writes_its_outputs(name, logs, tmp_path, monkeypatch, capsys, forced):
    # `gyrolab fit` on the x axis's Allan deviation, written as a published curve is (tau, deviation)
    forced(CASES[name])
    result = allan_deviation(pd.read_csv(logs[name])["gx [deg/s]"].to_numpy(), DT, taus="log")
    curve_path = tmp_path / "curve.csv"
    pd.DataFrame({"tau [s]": result.tau, "adev [deg/s]": result.deviation}).to_csv(curve_path, index=False)
    seen = {}
    write_curve_outputs = characterize_module.write_curve_outputs

    def writing(curve, *args, **kwargs):
        seen["curve"] = curve
        return write_curve_outputs(curve, *args, **kwargs)

    monkeypatch.setattr(characterize_module, "write_curve_outputs", writing)
    out = tmp_path / "fit"
    status = main(["fit", str(curve_path), "--units", "deg/s", "--samples", str(N_SAMPLES), "--sample-rate",
                   str(1 / DT), "--out", str(out)])
    text, err = capsys.readouterr()
    assert status == 0, err
    assert sorted(p.name for p in out.iterdir() if p.name in CURVE_OUTPUT_FILES) == sorted(CURVE_OUTPUT_FILES)
    fit = seen["curve"].fit
    held = _held(fit)
    doc = json.loads((out / "terms.json").read_text())
    assert doc["fit"]["model"] == fit.model and len(doc["fit"]["gauss_markov"]) == held["GM"]
    legend = [t.get_text() for t in characterize_module.curve_figure(seen["curve"]).axes[0].get_legend().get_texts()]
    assert len(legend) == 2 + sum(held.values())
    assert f"model {fit.model}" in text


# --------------------------------------------------------------------------- a fleet of them




def _fleets():
    """The cases grouped by their options and forcing: one fleet each."""
    groups = {}
    for name, case in CASES.items():
        groups.setdefault((tuple(case.options.items()), case.forced_gm), []).append(name)
    return list(groups.values())


@pytest.mark.parametrize("names", _fleets(), ids="+".join)
def test_a_fleet_of_every_model_fails_no_log(names, logs, tmp_path, client, forced):
    case = CASES[names[0]]
    forced(case)
    out = tmp_path / "fleet"
    result = run_fleet([logs[n] for n in names], out, options=case.options, plot=True, client=client)
    assert [(r.name, r.status, r.message) for r in result.results] == [(f"{n}.csv", "ok", "") for n in names]
    table = pd.read_csv(out / "fleet.csv", keep_default_na=False, na_values=[""])
    assert (table["status"] == "ok").all() and sorted(set(table["log"])) == sorted(f"{n}.csv" for n in names)
    assert all((out / f).is_file() for f in FLEET_FILES) and len(pd.read_parquet(out / "fleet.parquet")) == len(table)
    for n in names:
        assert all((out / f"{n}.csv" / f).is_file() for f in _expected_files(CASES[n])), n

"""``gyrolab characterize LOG --davar``: the dynamic Allan deviation of each gyro axis (gyrolab.characterize.davar),
its stationarity verdict (gyrolab.allan.dynamic.stationarity), davar.json and davar.png in the output transaction.

References: each window's deviation against allantools.oadev of the window's samples (an independent
implementation); a stationary simulation's static OADEV (allantools, the whole record) against the windows'
intervals; the verdict against the simulation's truth (stationary noise, or a warm-up's drifting bias).

``python tests/test_davar.py false-alarms 200`` measures the verdict's false-alarm rate on stationary
simulations (not part of the suite; about a minute per noise for 200 seeds).
"""

from __future__ import annotations

import json
import sys

import allantools
import numpy as np
import pandas as pd
import pytest

from cli_run import one_error_line, run_cli
from gyrolab.allan.dynamic import FALSE_ALARM, bartlett_p_value, dynamic_allan_deviation, stationarity
from gyrolab.characterize import characterize_path, check_outputs, write_outputs
from gyrolab.characterize import davar as davar_module
from gyrolab.characterize.davar import DavarRequest
from gyrolab.outputs import OutputError
from gyrolab.simulate import GyroNoise, simulate_noise

DT = 0.01  # [s]
#: The paper's gyro (N 0.6 deg/sqrt(h), B 20 deg/h, K 50 deg/h/sqrt(h)): white, flicker and random walk.
NOISE = GyroNoise.from_datasheet(angle_random_walk=0.6, bias_instability=20.0, rate_random_walk=50.0)


def _gyro(n, seed, warm_up=0.0):
    """(n, 3) gyro rates [deg/s]: NOISE on each axis; x with a warm-up bias ``warm_up * exp(-t / 60 s)``."""
    rng = np.random.default_rng(seed)
    g = np.column_stack([simulate_noise(n, DT, NOISE, rng) for _ in range(3)])
    g[:, 0] += warm_up * np.exp(-np.arange(n) * DT / 60.0)
    return g


def _csv(path, g, gap_at=None):
    t = np.arange(g.shape[0]) * DT
    keep = np.ones(g.shape[0], dtype=bool)
    if gap_at is not None:
        keep[gap_at:gap_at + 5] = False  # 5 dropped samples
    pd.DataFrame({"t [s]": t[keep], "gx [deg/s]": g[keep, 0], "gy [deg/s]": g[keep, 1],
                  "gz [deg/s]": g[keep, 2]}).to_csv(path, index=False)
    return path


@pytest.fixture(scope="module")
def warm(tmp_path_factory):
    """A 10-minute log whose x axis warms up (0.3 deg/s, 60 s time constant); y and z stationary."""
    return _csv(tmp_path_factory.mktemp("davar") / "warm.csv", _gyro(60_000, 11, warm_up=0.3))


# --------------------------------------------------------------------------- the numbers


def test_each_window_is_allantools_oadev_and_a_stationary_record_agrees_with_the_static_curve():
    """White + flicker + random walk: every window's deviation is allantools' OADEV of its samples (to 1e-9:
    two implementations of one sum); the whole record's OADEV (allantools) lies within the windows' 68.3 %
    intervals at about 68 % of the (window, tau) points. The share's spread over seeds is about 0.05 (the
    points of one window are correlated across tau), so [0.5, 0.85] is a 3-sigma band; the verdict is
    'stationary' (its false-alarm rate is 1 %, and this seed is one of the 99 %)."""
    y = _gyro(100_000, 3)[:, 1]
    d = dynamic_allan_deviation(y, DT, 100.0, 50.0)
    assert d.deviation.shape == (19, d.tau.size)
    for w in (0, 7, 18):
        s = d.start[w]
        _, ref, _, _ = allantools.oadev(y[s:s + d.window_samples], rate=1 / DT, data_type="freq", taus=d.tau)
        np.testing.assert_allclose(d.deviation[w], ref, rtol=1e-9)
    _, static, _, _ = allantools.oadev(y, rate=1 / DT, data_type="freq", taus=d.tau)
    inside = (d.ci_low <= static) & (static <= d.ci_high)
    assert 0.5 <= inside.mean() <= 0.85, inside.mean()
    assert stationarity(d).stationary is True


def test_the_windows_share_one_noise_type_so_no_window_has_an_interval_far_too_narrow():
    """White noise, 20 windows of 10^4 samples: at m = 256 (39 cluster means) a window's own noise
    identification now and then reads white phase noise (edf ~5000 instead of ~56); the shared type gives
    every window the white-FM edf, within 15 % of the edf that the windows' scatter shows (2 / var of the
    relative Allan variance over 20 windows x 10 seeds: 10 % sampling error)."""
    rel = []
    for seed in range(10):
        y = 0.05 * np.random.default_rng(seed).standard_normal(200_000)
        d = dynamic_allan_deviation(y, DT, 100.0, 100.0)
        k = int(np.flatnonzero(d.m == 256)[0])
        assert np.all(d.edf[:, k] == d.edf[0, k]) and d.alpha[k] == 0
        rel.extend(d.deviation[:, k] ** 2 / np.mean(d.deviation[:, k] ** 2))
    assert 2.0 / np.var(rel, ddof=1) == pytest.approx(d.edf[0, k], rel=0.15)


def test_bartlett_p_value_against_scipy():
    """Whole degrees of freedom, equal: the variances of normal samples are what scipy.stats.bartlett tests."""
    from scipy import stats

    rng = np.random.default_rng(5)
    groups = [rng.normal(0, s, 21) for s in (1.0, 1.1, 0.9, 1.3)]
    ref = stats.bartlett(*groups).pvalue
    s2 = np.array([np.var(g, ddof=1) for g in groups])
    assert bartlett_p_value(s2, np.full(4, 20.0)) == pytest.approx(ref, rel=1e-9)


def test_false_alarms_are_rare_on_stationary_records():
    """40 stationary records (the paper's noise, default windows): at a 1 % false-alarm rate, 3 or more alarms
    would have probability 0.008. The measured rate over 200 seeds is in docs/outputs.md."""
    alarms = 0
    for seed in range(40):
        y = simulate_noise(20_000, DT, NOISE, np.random.default_rng(seed))
        d = dynamic_allan_deviation(y, DT, 20.0, 10.0)
        alarms += stationarity(d).stationary is False
    assert alarms <= 2


def test_a_warm_up_is_not_stationary():
    """A bias 0.2 deg/s at the start that decays with a 60 s time constant on the paper's noise."""
    y = _gyro(60_000, 4, warm_up=0.2)[:, 0]
    v = stationarity(dynamic_allan_deviation(y, DT, 60.0, 30.0))
    assert v.stationary is False and v.p_value[v.worst] < FALSE_ALARM / v.tested
    assert v.windows.tolist() == list(range(0, 19, 2))  # the disjoint windows: every other one


def test_a_small_significant_change_of_the_noise_level_does_not_count():
    """White noise whose level rises by 5 % halfway through 10^6 samples: at the shortest taus (edf ~8e4) the
    change is significant far beyond the threshold, but the deviation moves by a factor of 1.05, under
    MIN_RATIO (1.2); with min_ratio=1 it counts."""
    y = np.random.default_rng(8).standard_normal(1_000_000)
    y[500_000:] *= 1.05
    d = dynamic_allan_deviation(y, DT, 1000.0, 500.0)
    v = stationarity(d)
    assert v.p_value[0] < 1e-12 and 1.03 < v.ratio[0] < 1.08
    assert v.stationary is True
    assert stationarity(d, min_ratio=1.0).stationary is False


# --------------------------------------------------------------------------- the command and its files


def test_command_writes_davar_files_and_says_the_warm_up(warm, tmp_path, capsys):
    status, out, err = run_cli(["characterize", warm, "--davar", "-o", tmp_path / "o", "--no-progress"], capsys)
    assert status == 0, err
    assert "wrote characterization.json, allan.csv, allan.png, davar.json, davar.png into" in out
    said = [line for line in out.splitlines() if "not stationary" in line]
    assert len(said) == 1 and said[0].startswith("note: gyro x: not stationary: at tau")
    doc = json.loads((tmp_path / "o" / "davar.json").read_text())
    assert [doc["axes"][a]["stationarity"]["stationary"] for a in "xyz"] == [False, True, True]
    x = doc["axes"]["x"]
    assert doc["window_s"] == pytest.approx(60.0) and doc["step_s"] == pytest.approx(30.0)
    assert len(x["window_centre_s"]) == 19 and x["window_centre_s"][0] == pytest.approx(30.0)
    assert np.shape(x["deviation_deg_s"]) == (19, len(x["tau_s"])) == np.shape(x["ci_high_deg_s"])
    notes = json.loads((tmp_path / "o" / "characterization.json").read_text())["notes"]
    assert sum("not stationary" in n for n in notes) == 1


def test_no_plot_writes_the_numbers_without_the_figure(warm, tmp_path, capsys):
    status, out, err = run_cli(["characterize", warm, "--davar", "--davar-window", "120", "--davar-step", "120",
                                "--no-plot", "-q", "-o", tmp_path / "o"], capsys)
    assert status == 0, err
    assert (tmp_path / "o" / "davar.json").is_file() and not (tmp_path / "o" / "davar.png").exists()
    doc = json.loads((tmp_path / "o" / "davar.json").read_text())
    assert doc["window_s"] == pytest.approx(120.0) and len(doc["axes"]["y"]["window_centre_s"]) == 5


def test_davar_files_are_in_the_transaction(warm, tmp_path, monkeypatch):
    """A failure while the figure is drawn leaves the previous set as it was (no davar.json either); a run
    without the request removes the davar files that gyrolab wrote."""
    out = tmp_path / "o"
    request = DavarRequest()
    char = characterize_path(warm, davar=request)
    write_outputs(char, out, plot=False)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def broken(_):
        raise RuntimeError("the figure failed")

    monkeypatch.setattr(davar_module, "davar_figure_of", broken)
    with pytest.raises(RuntimeError, match="the figure failed"):
        write_outputs(char, out, plot=True, davar=request)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    monkeypatch.undo()
    written = write_outputs(char, out, plot=True, davar=request)
    assert {"davar.json", "davar.png"} <= {p.name for p in written}
    write_outputs(char, out, plot=False)
    assert not (out / "davar.json").exists() and not (out / "davar.png").exists()


def test_a_foreign_davar_json_is_refused_before_the_analysis(tmp_path):
    (tmp_path / "davar.json").write_text("{}")
    check_outputs(tmp_path, davar=False)  # not written without the request: no refusal
    with pytest.raises(OutputError, match="davar.json"):
        check_outputs(tmp_path, davar=True)


def test_out_of_core_equals_in_memory(tmp_path):
    """With a gap (the longest gap-free segment analysed, the first 45000 samples) and a spike replaced: the
    same samples read back from the spool give the same numbers, bit for bit; windows longer than the spool's
    whole-window limit go through the streaming Allan pass (1e-9 relative, gyrolab.streaming's bound)."""
    g = _gyro(50_000, 7, warm_up=0.3)
    g[30_000, 1] += 5.0  # a spike
    path = _csv(tmp_path / "gap.csv", g, gap_at=45_000)
    options = {"gaps": "split", "outliers": "exclude"}
    runs = {}
    for name, ooc, whole in (("memory", False, None), ("spool", True, None), ("blocks", True, 1000)):
        request = DavarRequest(30.0) if whole is None else DavarRequest(30.0, whole_window_samples=whole)
        char = characterize_path(path, out_of_core=ooc, davar=request, **options)
        runs[name] = (request, char)
    mem, spool, blocks = (runs[k][0] for k in ("memory", "spool", "blocks"))
    assert list(mem.axes) == list(spool.axes) == ["x", "y", "z"]
    for axis in "xyz":
        a, b, c = mem.axes[axis], spool.axes[axis], blocks.axes[axis]
        assert np.array_equal(a.deviation, b.deviation) and np.array_equal(a.ci_high, b.ci_high)
        np.testing.assert_allclose(c.deviation, a.deviation, rtol=1e-9)
        assert np.array_equal(a.time, b.time)
    assert [n for n in runs["memory"][1].notes if "stationary" in n] == \
        [n for n in runs["spool"][1].notes if "stationary" in n]
    assert mem.verdicts["x"].stationary is False


def test_a_raw_log_brings_its_temperature_into_the_figure(tmp_path, write_simulated_log, capsys):
    """A gyrolab raw log of a warm-up (die temperature 25 -> 35 degC; the paper's 0.1 (deg/s)/degC moves every
    axis's bias by 1 deg/s): the figure has the temperature panel under the three heat maps, and every axis
    is called non-stationary."""
    n = 30_000
    t = np.arange(n) * DT
    temperature = 35.0 - 10.0 * np.exp(-t / 60.0)
    path = write_simulated_log(tmp_path, "warm", np.zeros((n, 3)), DT, bias=[0.0, 0.0, 0.0],
                               temperature=temperature, acceleration=[0.0, 0.0, 1.0],
                               noise=GyroNoise.from_datasheet(angle_random_walk=0.6), seed=2)
    request = DavarRequest()
    characterize_path(path, davar=request)
    assert request.temperature is not None and len(request.temperature) == n
    assert [v.stationary for v in request.verdicts.values()] == [False, False, False]
    fig = davar_module.davar_figure_of(request)
    assert fig.axes[3].get_ylabel() == "temperature [degC]"


def test_the_heat_maps_share_one_colour_scale_and_one_colour_bar():
    """Three axes whose noise differs 10x each: every panel's heat map is drawn with one norm, from the
    least to the largest deviation of all three (computed here from the deviations), and one colour bar
    with its unit spans the three, so a colour is the same deviation in every panel."""
    from gyrolab.thermal_plot import davar_figure

    rng = np.random.default_rng(21)
    davars = {a: dynamic_allan_deviation(level * rng.standard_normal(20_000), DT, 20.0, 10.0)
              for a, level in zip("xyz", (0.01, 0.1, 1.0))}
    time = np.arange(20_000) * DT
    fig = davar_figure(davars, time, 25.0 + 0.001 * time)
    meshes = [c for ax in fig.axes[:3] for c in ax.collections]
    assert len(meshes) == 3
    values = np.concatenate([d.deviation.ravel() for d in davars.values()])
    values = values[np.isfinite(values) & (values > 0)]
    # each panel's own range lies inside the shared one and none spans it (10x apart): a per-panel scale fails
    assert max(d.deviation.min() for d in davars.values()) > 5 * values.min()
    for mesh in meshes:
        assert mesh.norm is meshes[0].norm
        assert (mesh.norm.vmin, mesh.norm.vmax) == (values.min(), values.max())
    bars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert len(bars) == 1 and bars[0].get_ylabel() == "Allan deviation [deg/s]"
    assert fig.axes[3].get_ylabel() == "temperature [degC]"


@pytest.mark.parametrize("argv, flag", [
    (["--davar", "--davar-window", "0"], "--davar-window"),
    (["--davar", "--davar-window", "-5"], "--davar-window"),
    (["--davar", "--davar-window", "nan"], "--davar-window"),
    (["--davar", "--davar-window", "1e6"], "--davar-window"),  # longer than the 600 s log
    (["--davar", "--davar-window", "0.05"], "--davar-window"),  # 5 samples
    (["--davar", "--davar-step", "0.001"], "--davar-step"),  # a tenth of a sample
    (["--davar-window", "30"], "--davar-window"),  # without --davar
    (["--davar-step", "30"], "--davar-step"),
])
def test_bad_davar_flags_end_in_one_line_naming_the_flag(warm, tmp_path, capsys, argv, flag):
    status, _, err = run_cli(["characterize", warm, "-o", tmp_path / "o", "-q", *argv], capsys)
    assert status == 2
    line = one_error_line(err)
    assert flag in line and "davar_" not in line
    assert not (tmp_path / "o" / "davar.json").exists()


def test_a_fleet_with_davar_is_refused_in_one_line(warm, tmp_path, capsys):
    status, _, err = run_cli(["characterize", warm, warm, "--davar", "-o", tmp_path / "f", "-q"], capsys)
    assert status == 2
    assert "--davar is for one log, not a fleet" in one_error_line(err)
    assert not (tmp_path / "f").exists()


def test_a_step_split_segment_counts_its_windows_from_the_first_sample_analysed(tmp_path):
    """White noise with a bias step on x at 200 s: with the step policy 'note' the step is a non-stationarity
    of x; with 'split' the analysed segment starts just after it (the window centres say where), and every
    axis is stationary (seed 2 is one of the verdict's 1 % false alarms on y: p = 3e-4 at tau 0.64 s)."""
    rng = np.random.default_rng(3)
    g = 0.01 / np.sqrt(DT) * rng.standard_normal((60_000, 3))
    g[20_000:, 0] += 0.05  # 5 sigma of a 100-sample block mean: found by gyrolab.steps
    path = _csv(tmp_path / "step.csv", g)
    verdicts = {}
    for steps in ("note", "split"):
        request = DavarRequest(30.0)
        char = characterize_path(path, davar=request, steps=steps)
        verdicts[steps] = [request.verdicts[a].stationary for a in "xyz"]
    start = char.axes[("gyro", "x")].bias_steps.segment[0]
    assert request.axes["x"].time[0] == pytest.approx(start * DT + 15.0)
    assert verdicts == {"note": [False, True, True], "split": [True, True, True]}


def test_without_davar_nothing_of_it_is_imported(warm, tmp_path):
    """The command without --davar never imports gyrolab.characterize.davar (its cost is nothing)."""
    import subprocess

    code = ("import sys; from gyrolab.cli import main; "
            f"status = main(['characterize', {str(warm)!r}, '-q', '--no-plot', '-o', {str(tmp_path / 'o')!r}]); "
            "print(status, 'gyrolab.characterize.davar' in sys.modules, 'gyrolab.allan.dynamic' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["0", "False", "False"]


def _false_alarms(seeds):
    """Share of stationary records the verdict calls non-stationary, per noise (default windows: 19, 10
    disjoint), on 10^5 samples at 100 Hz."""
    noises = {"white": GyroNoise(angle_random_walk=0.01),
              "paper's N, B, K": NOISE,
              "flicker only": GyroNoise(bias_instability=0.002),
              "random walk only": GyroNoise(rate_random_walk=0.001)}
    for name, noise in noises.items():
        alarms = 0
        for seed in range(seeds):
            y = simulate_noise(100_000, DT, noise, np.random.default_rng(10_000 + seed))
            alarms += stationarity(dynamic_allan_deviation(y, DT, 100.0, 50.0)).stationary is False
        print(f"{name}: {alarms} of {seeds} ({alarms / seeds:.3f})", flush=True)


if __name__ == "__main__" and len(sys.argv) == 3 and sys.argv[1] == "false-alarms":
    _false_alarms(int(sys.argv[2]))

"""Every report notebook executed end to end through papermill, and its numbers checked independently.

The report is built once into a temporary folder (module fixture). The values
files of the tuning node, Fig. 3, Fig. 5 and the walkthrough are then compared
with computations that share no code with gyrolab: the raw CSV read with numpy
and converted by the datasheet constants of its meta file, allantools'
Allan deviations at the same cluster times, filterpy's Kalman filter and RTS
smoother, and closed forms. A notebook that raises fails the build with the
cell's traceback (NotebookFailed carries the cell and the error).
"""

from __future__ import annotations

import json
import math

import allantools
import nbformat
import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from gyrolab import paths
from gyrolab.report import REPORT_NOTEBOOKS, NotebookFailed, build, load_values

pytestmark = pytest.mark.notebook

# Small parameters where a notebook has a cost knob; the logs are the committed ones.
SMALL = {"walkthrough": {"replicates": 60, "q_sweep_decades": [-8, -5, -2]},
         "fig3": {"per_decade": 5}, "fig4": {"q_sweep_decades": [-7, -4, -1]},
         "fig5": {"q_sweep_decades": [-7, -4, -1]}}

# Same formulas on the same doubles, summed in another order (allantools integrates
# the rate into phase first): the logs' deviations agree to ~1e-12 relative.
ALLAN_RTOL = 1e-9
# filterpy's Joseph-form covariance against gyrolab's P = K R: rounding only; on
# tests/test_kalman.py's cases the estimates differ by <= 3e-13 deg/s, and an RMSE
# over 1000 samples of such estimates by less; 1e-9 relative leaves room.
FILTER_RTOL = 1e-9


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    try:
        build(out, SMALL, progress=False)
    except NotebookFailed as exc:  # show the cell's traceback, not only its last line
        pytest.fail(f"{exc}\n{exc.traceback}", pytrace=False)
    return out


def values(report, name):
    return load_values(report / name / f"{name}.values.json")


def _raw(stem):
    """A raw log read with numpy only: columns by name, and its meta file."""
    path = paths.RAW_DIR / f"{stem}.csv"
    data = np.genfromtxt(path, delimiter=",", names=True, dtype=np.float64)
    meta = json.loads((paths.RAW_DIR / f"{stem}.meta.json").read_text())
    return data, meta


def _rate_x(data):
    """The x rate: counts / 131 LSB/(deg/s) (MPU-3050 datasheet, the meta file's column note). [deg/s]"""
    return data["gx"] / 131.0


def _filterpy(y, q, r, smooth=False):
    """gyrolab's scalar filter set up in filterpy: x0 = first sample, P0 = 1 (the paper's K0 = 1, P0 = 1)."""
    kf = KalmanFilter(dim_x=1, dim_z=1)
    kf.x = np.array([[y[0]]])
    kf.P = np.array([[1.0]])
    kf.F = np.eye(1)
    kf.H = np.eye(1)
    kf.Q = np.array([[q]])
    kf.R = np.array([[r]])
    xs, ps, _, _ = kf.batch_filter(y.reshape(-1, 1, 1))
    if smooth:
        xs, _, _, _ = kf.rts_smoother(xs, ps)
    return xs[:, 0, 0]


def _rms(e):
    return float(np.sqrt(np.mean(np.square(e))))


def _riccati_gain(q, r):
    """Steady gain of the scalar filter: P- = (Q + sqrt(Q^2 + 4QR))/2, K = P-/(P- + R)."""
    p = 0.5 * (q + math.sqrt(q * q + 4.0 * q * r))
    return p / (p + r)


@pytest.mark.parametrize("entry", REPORT_NOTEBOOKS, ids=[e.name for e in REPORT_NOTEBOOKS])
def test_notebook_outputs(report, entry):
    name = entry.name
    v = values(report, name)
    assert v["title"]
    for fig in v.get("figures", []):
        for suffix in ("png", "svg"):
            assert (report / name / f"{fig}.{suffix}").is_file(), (name, fig, suffix)
    html = (report / name / f"{name}.html").read_text()
    assert "Traceback" not in html


def test_index_links_every_notebook(report):
    page = (report / "index.html").read_text()
    for entry in REPORT_NOTEBOOKS:
        assert f"href='{entry.name}/{entry.name}.html'" in page


def test_tuning_curve_is_allantools_oadev_of_the_long_log(report):
    data, _ = _raw("static_long")
    rate = _rate_x(data)
    dt = 0.1  # the meta file's sample period; t_us steps of 100000
    assert np.all(np.diff(data["t_us"]) == 100000)
    curve = np.genfromtxt(report / "tuning" / "tuning_allan.csv", delimiter=",", names=True,
                          dtype=None, encoding="utf-8")
    m = np.round(curve["tau"] / dt).astype(int)
    tau, dev, _, n = allantools.oadev(rate, rate=1.0 / dt, data_type="freq", taus=curve["tau"])
    common = np.isin(m, np.round(tau / dt).astype(int))
    # allantools drops results made of a single difference; the curve keeps them with their edf
    assert np.all(curve["n_terms"][~common] == 1)
    np.testing.assert_allclose(curve["adev"][common], dev, rtol=ALLAN_RTOL)
    np.testing.assert_array_equal(curve["n_terms"][common], n)
    # overlapping estimator: n - 2m + 1 differences (NIST SP 1065 eq. 11)
    np.testing.assert_array_equal(curve["n_terms"], rate.size - 2 * m + 1)


def test_tuning_q_and_r_are_the_closed_forms_of_its_terms(report):
    t = values(report, "tuning")["tuning"]
    assert t["dt"] == 0.1 and t["axis"] == "x"
    assert t["r"] == pytest.approx(t["N"] ** 2 / t["dt"], rel=1e-12)  # R = N^2 / dt
    # Q = K^2 dt plus a Gauss-Markov term for B, which is positive
    assert t["q"] > t["K"] ** 2 * t["dt"]
    # its T_c from the fitted terms: tau* = sqrt(3) N / K, the minimum of N^2/tau + K^2 tau/3 (closed form),
    # over the GM peak position 1.8926 (El-Sheimy et al. 2008; tests/test_tuning.py checks it numerically)
    assert t["t_c"] == pytest.approx(math.sqrt(3.0) * t["N"] / t["K"] / 1.8926178601723587, rel=1e-12)
    # the simulation's N is 0.6 deg/sqrt(h) (data/params): a 3 h record pins N to ~1 %;
    # 5 % is far outside that and still catches a unit slip (a factor 60 or sqrt(3600))
    assert t["N"] * 60.0 == pytest.approx(0.6, rel=0.05)


def test_fig3_table_is_allantools_adev_before_and_after_filterpy(report):
    v = values(report, "fig3")
    table = next(t for k, t in v["tables"].items() if k.startswith("Allan deviation at the paper's taus"))
    cols = table["columns"]
    rows = np.array(table["rows"], dtype=float)
    tau, before, n_diff, after = (rows[:, cols.index(c)] for c in
                                  ("tau [s]", "before [deg/s]", "differences", "after [deg/s]"))
    np.testing.assert_allclose(tau, [0.1, 0.2, 0.4, 1, 2, 4, 10, 50])  # the paper's cluster times
    data, _ = _raw("static_short")
    rate = _rate_x(data)
    S = rate - rate.mean()  # eq. 6
    # non-overlapping eq. 13: floor(n/m) - 1 differences
    m = np.round(tau / 0.1).astype(int)
    np.testing.assert_array_equal(n_diff, rate.size // m - 1)
    ok = n_diff > 1  # allantools drops single-difference points (tau = 50 s here)
    _, dev, _, _ = allantools.adev(S, rate=10.0, data_type="freq", taus=tau[ok])
    np.testing.assert_allclose(before[ok], dev, rtol=ALLAN_RTOL)
    q, r = v["quoted"]["Q [(deg/s)^2]"], v["quoted"]["R [(deg/s)^2]"]
    tuning = values(report, "tuning")["tuning"]
    assert (q, r) == (tuning["q"], tuning["r"])  # read from the tuning node, not re-derived
    filtered = _filterpy(S, q, r)
    _, dev_after, _, _ = allantools.adev(filtered, rate=10.0, data_type="freq", taus=tau[ok])
    np.testing.assert_allclose(after[ok], dev_after, rtol=ALLAN_RTOL)


def test_fig5_errors_are_eq5_and_filterpy_on_the_constant_phase(report):
    v = values(report, "fig5")
    q = v["quoted"]
    assert q["phase"] == "constant" and v["short"] == "Fig. 5"
    table = v["tables"]["Error against the commanded rate"]
    rmse = {row[0]: row[table["columns"].index("RMSE [deg/s]")] for row in table["rows"]}
    data, meta = _raw("ratetable")
    ref = np.genfromtxt(paths.RAW_DIR / "ratetable.reference.csv", delimiter=",", names=True)["commanded_rate_dps"]
    static, _ = _raw("static_short")
    J = _rate_x(static).mean()  # eq. 6 on the static log
    assert q["J (zero-offset from the static log) [deg/s]"] == pytest.approx(J, rel=1e-12)
    # eq. 5 with the datasheet constants: 0.1 (deg/s)/degC about 25 degC, 0.1 (deg/s)/g;
    # temperature and specific force by the meta file's conversions
    temp = 35.0 + (data["temp"] + 13200.0) / 280.0
    assert "(raw + 13200) / 280" in meta["columns"]["temp"]["description"]
    accel = data["ax"] / 256.0
    compensated = _rate_x(data) - J - 0.1 * (temp - 25.0) - 0.1 * accel
    hold = slice(int(np.flatnonzero(ref >= ref.max() - 1e-9)[0]), ref.size)  # the constant-rate phase
    y, ref_hold = compensated[hold], ref[hold]
    assert q["samples"] == y.size == 1000
    assert rmse["compensated (eq. 5)"] == pytest.approx(_rms(y - ref_hold), rel=1e-12)
    # Q table = (table acceleration x dt)^2 = (0.6 deg/s^2 x 0.1 s)^2
    assert q["Q table [(deg/s)^2]"] == pytest.approx(3.6e-3, rel=1e-12)
    r, q_static, q_table = q["R [(deg/s)^2]"], q["Q static [(deg/s)^2]"], q["Q table [(deg/s)^2]"]
    expected = {
        "+ Kalman, static Q": _rms(_filterpy(y, q_static, r) - ref_hold),
        "+ Kalman, table Q": _rms(_filterpy(y, q_table, r) - ref_hold),
        "+ RTS smoother, table Q": _rms(_filterpy(y, q_table, r, smooth=True) - ref_hold),
    }
    for name, value in expected.items():
        assert rmse[name] == pytest.approx(value, rel=FILTER_RTOL), name


def test_fig4_filter_lag_is_reported(report):
    v = values(report, "fig4")
    assert v["quoted"]["phase"] == "ramp" and v["short"] == "Fig. 4"
    rows = {r[0]: r for r in v["tables"]["Error against the commanded rate"]["rows"]}
    lag = v["tables"]["Error against the commanded rate"]["columns"].index("lag [s]")
    # the static Q makes the filter lag the ramp by far more than the table Q does
    assert rows["+ Kalman, static Q"][lag] > 5 * rows["+ Kalman, table Q"][lag]
    # the offline smoother has (almost) no lag
    assert rows["+ RTS smoother, table Q"][lag] < 0.1


def test_fig1_quotes_the_zero_offset(report):
    q = values(report, "fig1")["quoted"]
    rate = _rate_x(_raw("static_short")[0])
    assert q["samples"] == rate.size == 1000 and q["dt [s]"] == pytest.approx(0.1)
    assert q["zero-offset J [deg/s]"] == pytest.approx(rate.mean(), rel=1e-12)  # eq. 6
    assert q["std of S [deg/s]"] == pytest.approx(rate.std(), rel=1e-12)


def test_fig2_filter_lowers_the_noise(report):
    q = values(report, "fig2")["quoted"]
    assert q["std after [deg/s]"] < 0.5 * q["std before [deg/s]"]
    assert q["steady gain"] == pytest.approx(_riccati_gain(q["Q [(deg/s)^2]"], q["R [(deg/s)^2]"]), rel=1e-12)


def test_walkthrough_numbers_against_allantools_and_closed_forms(report):
    q = values(report, "walkthrough")["quoted"]
    rate = _rate_x(_raw("static_short")[0])
    S = rate - rate.mean()
    assert q["zero-offset J [deg/s]"] == pytest.approx(rate.mean(), rel=1e-12)
    _, dev, _, _ = allantools.adev(S, rate=10.0, data_type="freq", taus=[1.0])
    assert q["sigma(1 s) by hand, eq. 13 [deg/s]"] == pytest.approx(dev[0], rel=ALLAN_RTOL)
    q_guess, r_guess = q["Q guessed [(deg/s)^2]"], q["R guessed [(deg/s)^2]"]
    assert r_guess == pytest.approx(np.var(S), rel=1e-12)
    k = _riccati_gain(q_guess, r_guess)
    assert q["guessed Q: steady gain"] == pytest.approx(k, rel=1e-12)
    assert q["guessed Q: low-pass time constant [s]"] == pytest.approx(-0.1 / math.log(1.0 - k), rel=1e-12)
    # the by-hand loop (kalman.predict / kalman.update) is the batch filter to rounding
    assert q["by hand vs gyrolab.kalman_filter, largest difference [deg/s]"] < 1e-12
    tuning = values(report, "tuning")["tuning"]
    assert (q["identified Q [(deg/s)^2]"], q["identified R [(deg/s)^2]"]) == (tuning["q"], tuning["r"])
    assert q["table Q [(deg/s)^2]"] == pytest.approx(3.6e-3, rel=1e-12)  # (0.6 deg/s^2 x 0.1 s)^2
    # the truth it quotes is the long log's recorded simulation parameters, in the datasheet units it says
    recorded = json.loads((paths.RAW_DIR / "static_long.meta.json").read_text())["provenance"]["parameters"]
    noise = recorded["gyro"]["noise"]
    assert q["simulation truth N [deg/sqrt(h)]"] == noise["angle_random_walk_deg_per_sqrt_h"]
    assert q["simulation truth B [deg/h]"] == noise["bias_instability_deg_per_h"]
    assert q["simulation truth K [deg/h/sqrt(h)]"] == noise["rate_random_walk_deg_per_h_per_sqrt_h"]
    # and the fit it compares with that truth recovers N: 3 h at 10 Hz, N's scatter is ~0.3 % (1-sigma 0.0014 of 0.6)
    assert q["GMM fit N [deg/sqrt(h)]"] == pytest.approx(noise["angle_random_walk_deg_per_sqrt_h"], rel=0.03)
    # the fits of a sensor with a low-pass and rounding: the truth of N is the white level
    # sqrt(N^2 + LSB^2 dt / 12) (rounding adds white rate noise of variance LSB^2/12 per sample)
    white = math.sqrt((0.6 / 60.0) ** 2 + 0.05**2 * 0.01 / 12.0) * 60.0  # [deg/sqrt(h)]
    assert q["low-pass + rounding: truth N [deg/sqrt(h)]"] == pytest.approx(white, rel=1e-12)
    assert q["low-pass + rounding: truth B [deg/h]"] == pytest.approx(20.0, rel=1e-12)
    # issue 9's target for N (within 3 %) holds for the GMM, which models the roll-off; NNLS, which cannot,
    # misses N by more (a 20 ms low-pass at 10 ms samples bends the whole -1/2 region)
    gmm_n = q["low-pass + rounding: gmm (the default) N [deg/sqrt(h)]"]
    nnls_n = q["low-pass + rounding: nnls N [deg/sqrt(h)]"]
    assert abs(gmm_n / white - 1) <= 0.03
    assert abs(nnls_n / white - 1) > abs(gmm_n / white - 1)


def test_walkthrough_temperature_term_against_the_logs_truth_and_closed_forms(report):
    q = values(report, "walkthrough")["quoted"]
    data, meta = _raw("thermal")
    gyro = meta["provenance"]["parameters"]["gyro"]
    assert gyro["reference_temperature_degC"] == 25.0  # the stated cubic is about 25 degC: its slope there is c1
    for axis in "xyz":
        truth = gyro["temperature_polynomial"][axis]["c1_dps_per_degC"]
        assert q[f"{axis}: true slope at 25 degC [(deg/s)/degC]"] == truth
        slope = q[f"{axis}: identified slope at 25 degC [(deg/s)/degC]"]
        sigma = q[f"{axis}: identified slope at 25 degC, 1-sigma [(deg/s)/degC]"]
        # the fit's sigmas hold under the paper's B and K (rms pull 0.95 over 40 simulated runs of this experiment,
        # data/README.md): 4 sigma, tests/test_thermal_experiment.py's PULL, a miss of about 1 in 16000
        assert abs(slope - truth) <= 4 * sigma, axis
        assert abs(slope) < 0.2 * 0.1  # a board's term, an order of magnitude under the datasheet's 0.1
    # the Allan deviation at the longest tau, raw and with eq. 5's datasheet terms removed, from the CSV and the meta
    # file's conversions alone: rate = gx / 131, T = 35 + (temp + 13200) / 280 [degC]. That tau is half the run
    # (1200 s of 2400 s), where the overlapping estimator holds one difference, of the two halves' means:
    # sigma^2 = (mean_2 - mean_1)^2 / 2 (allantools drops a point of one term, so the closed form)
    sensor = meta["sensors"]["temperature"]
    temperature = sensor["offset_degC"] + (data["temp"] + sensor["count_offset_lsb"]) / sensor["sensitivity_lsb_per_degC"]
    rate = _rate_x(data)
    assert rate.size == 24000 and np.all(np.diff(data["t_us"]) == 100000)
    eq5 = rate - 0.1 * (temperature - 25.0) - 0.1 * data["ax"] / 256.0  # eq. 5's terms, 256 LSB/g (the meta file)
    for series, key in ((rate, "raw"), (eq5, "eq. 5 removed")):
        first, second = series[:12000].mean(), series[12000:].mean()
        assert q[f"warm-up, x axis: Allan deviation at the longest tau, {key} [deg/s]"] == pytest.approx(
            abs(second - first) / math.sqrt(2.0), rel=ALLAN_RTOL)
    raw = q["warm-up, x axis: Allan deviation at the longest tau, raw [deg/s]"]
    compensated = q["warm-up, x axis: Allan deviation at the longest tau, bias(T) removed [deg/s]"]
    # what the text says: the identified term takes the warm-up's drift away (0.0021 against 0.10 deg/s on this run:
    # the claim is an order of magnitude), and eq. 5's datasheet line, ten times too steep, leaves more than was there
    assert compensated < 0.1 * raw
    assert q["warm-up, x axis: Allan deviation at the longest tau, eq. 5 removed [deg/s]"] > raw


def test_walkthrough_answers_are_hidden_and_left_out_of_the_page(report):
    # JupyterLab and Notebook 7 reveal a cell's output when it runs and a Markdown cell's source when Run All
    # renders it, whatever the metadata says; a <details> element stays closed (checked in a browser by hand,
    # docs/report.md). So each answer's text is inside one, and the code cells' source stays collapsed.
    source = nbformat.read(paths.NOTEBOOK_DIR / "00-walkthrough.ipynb", as_version=4)
    answers = [c for c in source.cells if "answer" in c.metadata.get("tags", [])]
    assert len(answers) == 6
    for n, cell in enumerate(answers, 1):
        if cell.cell_type == "markdown":
            assert cell.source.startswith(f"<details><summary><b>Answer {n}</b>")
            assert cell.source.rstrip().endswith("</details>")
        else:
            assert cell.metadata["jupyter"]["source_hidden"] is True
            # the line a collapsed cell shows names the answer and gives nothing away; the rest runs folded
            assert cell.source.splitlines()[:2] == [f"# Answer {n}", f'with hidden_answer("Answer {n}"):']
    html = (report / "walkthrough" / "walkthrough.html").read_text()
    assert "Answer 1" not in html and "Answer 4" not in html
    executed = nbformat.read(report / "walkthrough" / "walkthrough.ipynb", as_version=4)
    answer4 = next(c for c in executed.cells if c.source.startswith("# Answer 4"))
    (output,) = answer4.outputs  # one folded block: nothing printed outside it
    folded = output["data"]["text/html"]
    assert folded.startswith("<details><summary><b>Answer 4</b>") and folded.endswith("</details>")
    # twice the angle random walk, same K: R = N^2/dt x 4; K_inf ~ sqrt(Q/R) and the time
    # constant ~ dt/K to first order in K ~ 0.008, so 0.500 and 2.000 to three decimals
    assert "R x 4.000, gain x 0.500, time constant x 2.000" in folded
    assert "R x 4.000, gain x 0.500, time constant x 2.000" in output["data"]["text/plain"]


def test_notebooks_committed_clean():
    for path in sorted(paths.NOTEBOOK_DIR.glob("*.ipynb")):
        nb = json.loads(path.read_text())
        first_code = next(c for c in nb["cells"] if c["cell_type"] == "code")
        assert "parameters" in first_code["metadata"].get("tags", []), path
        for cell in nb["cells"]:
            if cell["cell_type"] == "code":
                assert not cell["outputs"] and cell["execution_count"] is None, path

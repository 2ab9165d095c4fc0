"""Tests of gyrolab.characterize, the library behind ``gyrolab characterize``.

Oracles: the truth of simulated logs (written by ``gyrolab simulate``), allantools
on an MPU-6050-shaped log, the IEEE Std 952 read-off rule by hand, and closed
forms of the unit conversions. The command line's own behaviour (parsing, one
error line, its flags) is tested in tests/test_cli.py.
"""

from __future__ import annotations

import json
import math

import matplotlib
import numpy as np
import pandas as pd
import pytest
import yaml

from gyrolab.characterize import (
    ACCEL,
    GYRO,
    Characterization,
    LogInputError,
    OptionError,
    characterize,
    write_outputs,
)
from gyrolab.cli import main
from gyrolab.io import file_sha256, read_imu_log, write_imu_bag
from gyrolab.simulate import GyroNoise, simulate_noise

SEED = 7
DEG = math.pi / 180.0


def _write_csv(path, t, g):
    """A log with a time column [s] and three gyro columns [deg/s]."""
    frame = pd.DataFrame({"t [s]": t, "gx [deg/s]": g[:, 0], "gy [deg/s]": g[:, 1], "gz [deg/s]": g[:, 2]})
    frame.to_csv(path, index=False, float_format="%.17g")
    return path


def _white_log(tmp_path, n=1000, sigma=0.05, dt=0.01, name="log.csv"):
    g = np.random.default_rng(SEED).normal(0.0, sigma, (n, 3))
    return _write_csv(tmp_path / name, np.arange(n) * dt, g), g


# ---------------------------------------------------------------------------
# outputs against simulated truth

TRUTH = {"arw": 0.6, "bias_instability": 20.0, "rrw": 100.0}  # deg/sqrt(h), deg/h, deg/h/sqrt(h)
# The default fit (efficient GMM) states calibrated 1-sigma uncertainties: `make validate` finds the
# truth inside 2 stated sigma in >= 92 % of seeds for N and B on sets like this one (README, coverage
# table). 18 checks (3 terms x 3 axes x 2 sensors) at 4 sigma miss with probability ~1e-3 if the sigmas
# are right; a sigma 2x too small (the old NNLS's) would miss at 4 sigma ~5 % of the time per check.
Z_MAX = 4.0


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sim")
    log = tmp / "sim.parquet"
    status = main([
        "simulate", str(log), "--samples", "1000000", "--sample-rate", "100", "--arw", str(TRUTH["arw"]),
        "--bias-instability", str(TRUTH["bias_instability"]), "--rrw", str(TRUTH["rrw"]), "--bias", "0.5,-1,2",
        "--accel-noise-density", "0.002", "--accel-random-walk", "1e-4", "--seed", str(SEED), "-q",
    ])
    assert status == 0
    out = tmp / "out"
    before = file_sha256(log)
    char = characterize(read_imu_log(log))
    write_outputs(char, out, plot=False)  # plot: see the bag test
    assert file_sha256(log) == before
    return log, out, char


def test_characterization_json_recovers_the_simulated_terms(simulated):
    log, out, char = simulated
    doc = json.loads((out / "characterization.json").read_text())
    truth = json.loads(log.with_name("sim.truth.json").read_text())
    assert doc["input"]["sha256"] == file_sha256(log)
    assert doc["sampling"]["samples"] == 1_000_000
    assert doc["sampling"]["sample_rate_hz"] == pytest.approx(100.0, rel=1e-9)  # float stamps i * 0.01
    assert doc["sampling"]["gaps"]["count"] == 0
    for axis, bias in zip("xyz", (0.5, -1.0, 2.0)):
        e = doc["gyro"][axis]
        assert e["mean"] == pytest.approx(bias, abs=0.05)  # RRW wanders ~K*sqrt(T)/sqrt(3) ~ 0.02 deg/s
        for name, key in (("angle_random_walk", "arw"), ("bias_instability", "bias_instability"),
                          ("rate_random_walk", "rrw")):
            term = e["terms"][name]
            assert term["unit"] == {"arw": "deg/sqrt(h)", "bias_instability": "deg/h", "rrw": "deg/h/sqrt(h)"}[key]
            assert term["uncertainty"] and term["uncertainty"] > 0
            assert abs(term["value"] - TRUTH[key]) <= Z_MAX * term["uncertainty"], (axis, name, term)
            assert "efficient generalized method of moments" in term["method"]
            # seen: a value with its uncertainty, and a limit only where it is below 2 sigma (not significant)
            assert term["upper_limit"] is None or term["value"] < 2 * term["uncertainty"]
        # SI values are the same numbers converted: N [rad/s/sqrt(Hz)] = N [deg/sqrt(h)] / 60 * pi/180
        si = e["terms"]["angle_random_walk"]["si"]
        assert si["unit"] == "rad/s/sqrt(Hz)"
        assert si["value"] == pytest.approx(e["terms"]["angle_random_walk"]["value"] / 60 * DEG, rel=1e-12)
    assert truth["angle_random_walk"]["rad_per_s_per_sqrt_hz"] == pytest.approx(0.6 / 60 * DEG, rel=1e-12)
    acc = doc["accelerometer"]
    for axis in "xyz":
        nd = acc[axis]["terms"]["velocity_random_walk"]
        assert nd["unit"] == "m/s^2/sqrt(Hz)"
        assert abs(nd["value"] - 0.002) <= Z_MAX * nd["uncertainty"]


def test_the_json_is_the_typed_result(simulated):
    # characterization.json is Characterization.to_dict(); its numbers are the typed ones
    _, out, char = simulated
    assert isinstance(char, Characterization)
    assert json.loads((out / "characterization.json").read_text()) == json.loads(json.dumps(char.to_dict()))
    doc = char.to_dict()
    for (sensor, axis), a in char.axes.items():
        entry = doc[a.sensor.section][axis]
        for sym in ("N", "B", "K"):
            name = a.sensor.names[sym]
            value, unc, unit = a.term(sym)
            assert (entry["terms"][name]["value"], entry["terms"][name]["uncertainty"]) == (value, unc)
            assert entry["terms"][name]["unit"] == unit
        # the gyro's terms are reported in datasheet units: N [deg/sqrt(h)] = 60 N [deg/sqrt(s)]
        if sensor == "gyro":
            assert a.term("N")[0] == pytest.approx(60.0 * a.fit.angle_random_walk, rel=1e-15)
            assert entry["kalman"]["q"] == a.tuning.q and entry["kalman"]["r"] == a.tuning.r
            # T_c from the fitted terms: tau* = sqrt(3) N/K, clipped to the fitted taus, over 1.89
            n, k = a.fit.angle_random_walk, a.fit.rate_random_walk
            tau_star = min(max(math.sqrt(3.0) * n / k, a.fit.tau[0]), a.fit.tau[-1])
            assert entry["kalman"]["correlation_time_s"] == pytest.approx(tau_star / 1.8926178601723587,
                                                                          rel=1e-12)
        else:  # the accelerometer's in SI, the fit's base units unchanged
            assert a.term("N")[0] == a.fit.angle_random_walk and "kalman" not in entry
        assert entry["allan_minimum"]["tau_s"] == a.minimum.tau
    assert set(char.fits) == set(char.allan) == set(char.axes)


def test_kalibr_yaml_has_the_noise_density_and_the_rate_random_walk(simulated):
    _, out, _ = simulated
    text = (out / "kalibr_imu.yaml").read_text()
    values = yaml.safe_load(text)
    doc = json.loads((out / "characterization.json").read_text())
    gyro = doc["gyro"]
    n_si = max(gyro[a]["terms"]["angle_random_walk"]["si"]["value"] for a in "xyz")
    k_si = max(gyro[a]["terms"]["rate_random_walk"]["si"]["value"] for a in "xyz")
    b_si = max(gyro[a]["terms"]["bias_instability"]["si"]["value"] for a in "xyz")
    assert values["gyroscope_noise_density"] == pytest.approx(n_si, rel=1e-12)  # the largest axis, unmodified
    assert values["gyroscope_random_walk"] == pytest.approx(k_si, rel=1e-12)  # K, not B
    assert values["gyroscope_random_walk"] != pytest.approx(b_si, rel=0.5)
    # and close to the simulated truth in Kalibr's units: N to 1 % (its sigma is 0.1 %); K, known to
    # about +-10 % per axis and here the largest of three axes, to 50 %
    assert values["gyroscope_noise_density"] == pytest.approx(0.6 / 60 * DEG, rel=0.01)
    assert values["gyroscope_random_walk"] == pytest.approx(100 / 3600**1.5 * DEG, rel=0.5)
    assert values["accelerometer_noise_density"] == pytest.approx(0.002, rel=0.01)
    assert values["accelerometer_random_walk"] == pytest.approx(1e-4, rel=0.5)
    assert values["update_rate"] == 100.0
    assert values["rostopic"] == "/imu0"
    assert "unmodified" in text and "NOT the bias instability" in text


def test_allan_csv(simulated):
    _, out, _ = simulated
    frame = pd.read_csv(out / "allan.csv")
    assert set(frame.columns) >= {"sensor", "axis", "tau_s", "adev", "adev_lo", "adev_hi", "edf", "fit", "unit"}
    gx = frame[(frame.sensor == "gyro") & (frame.axis == "x")]
    assert (gx.adev_lo < gx.adev).all() and (gx.adev < gx.adev_hi).all()
    assert gx.tau_s.iloc[0] == pytest.approx(0.01, rel=1e-9)  # first cluster = one sample
    assert set(frame.sensor) == {"gyro", "accel"}
    assert set(frame[frame.sensor == "accel"].unit) == {"m/s^2"}
    assert not (out / "allan.png").exists()  # plot=False


def test_mpu6050_shaped_csv_agrees_with_allantools_by_hand(tmp_path):
    """A CSV shaped like the MPU-6050 logger's; the Allan deviation, N and B checked against allantools."""
    import allantools

    rng = np.random.default_rng(SEED)
    n = 30_000  # 5 minutes at 100 Hz
    rate = 0.6 / 60 / math.sqrt(0.01) * rng.standard_normal((n, 3)) + np.cumsum(
        4e-5 * rng.standard_normal((n, 3)), axis=0) + np.array([-3.3, 1.1, -0.5])
    counts = np.rint(rate * 131).astype(int)
    acc = np.rint(rng.normal(0, 40, (n, 3)) + [2600, -600, 14700]).astype(int)
    pre = "Fs,100\nLogging Type,1\nInitialization time,-1\nWaiting time,-1\nax,ay,az,gx,gy,gz\n"
    body = "\n".join(",".join(map(str, r)) for r in np.column_stack([acc, counts]))
    path = tmp_path / "example_data.csv"
    path.write_text(pre + body + "\n", encoding="utf-8")
    char = characterize(read_imu_log(path, units="counts", sensitivity=131, sample_rate=100))
    write_outputs(char, tmp_path / "out", plot=False)
    table = pd.read_csv(tmp_path / "out" / "allan.csv")
    for k, axis in enumerate("xyz"):
        a = char.axes[("gyro", axis)]
        y = counts[:, k] / 131.0
        taus, adev, _, _ = allantools.oadev(y, rate=100.0, data_type="freq", taus=a.allan.tau)
        m = len(taus)  # allantools stops short of m = n/2
        np.testing.assert_allclose(a.allan.deviation[:m], adev, rtol=1e-12)  # the typed result, full precision
        mine = table[(table.sensor == "gyro") & (table.axis == axis)]
        np.testing.assert_allclose(mine.adev.to_numpy()[:m], adev, rtol=1e-8)  # allan.csv has 10 digits
        # by hand: B = min sigma / 0.664 over the taus with >= 10 clusters, in deg/h
        ok = taus * 100 * 10 <= n
        b_hand = adev[ok].min() / math.sqrt(2 * math.log(2) / math.pi) * 3600
        assert char.to_dict()["gyro"][axis]["allan_minimum"]["bias_instability"]["value"] == pytest.approx(
            b_hand, rel=1e-8)
        # by hand: N = sigma(tau = 1 s) * 60 [deg/sqrt(h)]. That one point scatters by its own confidence
        # interval (about +-5 % here, 300 clusters of 1 s), while the fit uses the whole -1/2 slope; the
        # random walk's share at 1 s is 5e-4 relative. So they must agree within 3 of that point's
        # 1-sigma half-widths.
        n_hand = float(np.exp(np.interp(0.0, np.log(taus), np.log(adev)))) * 60
        i1 = int(np.argmin(np.abs(np.log(a.allan.tau))))
        half = (a.allan.ci_high[i1] - a.allan.ci_low[i1]) / 2 * 60
        n_fit = a.term("N")[0]
        assert abs(n_fit - n_hand) <= 3 * half, (axis, n_fit, n_hand, half)
        assert n_fit == pytest.approx(0.6, rel=0.02)  # and the fit is on the simulated truth (2 % ~ 5 sigma)
    assert char.sensors == (GYRO,) and char.to_dict()["accelerometer"] is None  # no accel units: skipped
    assert any("accelerometer columns ax, ay, az" in note for note in char.notes)


# ---------------------------------------------------------------------------
# policies


def _log_with_gap(tmp_path):
    n, dt = 1000, 0.01
    g = np.random.default_rng(SEED).normal(0.0, 0.05, (n, 3))
    keep = np.r_[0:300, 305:n]  # samples 300..304 dropped
    return _write_csv(tmp_path / "gap.csv", keep * dt, g[keep])


def test_gaps_split_analyses_the_longest_segment_and_ignore_keeps_all(tmp_path):
    log = read_imu_log(_log_with_gap(tmp_path))
    split = characterize(log, gaps="split")
    assert split.gaps.segment == (300, 995) and split.samples == 695
    doc = split.to_dict()
    assert doc["sampling"]["gaps"]["count"] == 1 and doc["sampling"]["gaps"]["dropped_samples"] == 5
    assert doc["sampling"]["gap_policy"]["segment"] == {"start": 300, "stop": 995, "samples": 695}
    assert doc["sampling"]["analysed"]["samples"] == 695
    ignore = characterize(log, gaps="ignore")
    assert ignore.samples == 995 and ignore.gaps.segment is None
    assert "treated as contiguous" in ignore.to_dict()["sampling"]["gap_policy"]["action"]


def test_refused_gaps_name_the_parameter_not_a_flag(tmp_path):
    log = read_imu_log(_log_with_gap(tmp_path))
    with pytest.raises(LogInputError) as exc:
        characterize(log)
    text = str(exc.value)
    assert "gap.csv, line 302: 1 gap(s) in the time stamps" in text
    assert "gaps='split'" in text and "gaps='ignore'" in text and "--" not in text
    # a caller with its own names for the parameters (the command line) says them its way
    assert "pass --gaps split to analyse" in exc.value.named({"gaps": "--gaps"})


def test_outliers_are_reported_and_excluded_on_request(tmp_path):
    n, dt = 2000, 0.01
    g = np.random.default_rng(SEED).normal(0.0, 0.05, (n, 3))
    g[700, 0] = 5.0  # a 100-sigma single-sample spike on gx
    log = read_imu_log(_write_csv(tmp_path / "spike.csv", np.arange(n) * dt, g))
    kept = characterize(log)
    spike = kept.outliers[("gyro", "x")]
    assert spike.count == 1 and spike.index.tolist() == [700] and not spike.replaced
    assert spike.time.tolist() == [pytest.approx(7.0)]
    assert kept.to_dict()["outliers"]["gyro"]["x"]["indices"] == [700]
    excl = characterize(log, outliers="exclude")
    assert excl.outliers[("gyro", "x")].replaced
    assert excl.to_dict()["outliers"]["gyro"]["x"]["replaced"] is True
    # the spike dominated the short-tau Allan deviation; replaced, the ARW falls back to the noise's
    n_kept = kept.axes[("gyro", "x")].term("N")[0]
    n_excl = excl.axes[("gyro", "x")].term("N")[0]
    assert n_excl < 0.8 * n_kept
    assert n_excl == pytest.approx(0.05 * math.sqrt(0.01) * 60, rel=0.1)  # sigma sqrt(dt) [deg/sqrt(h)]


def test_a_ros_bag_characterises_with_its_topic_and_plots_without_touching_rcparams(tmp_path):
    n, dt = 20_000, 0.005
    g = np.column_stack([simulate_noise(n, dt, GyroNoise.from_datasheet(angle_random_walk=0.5), SEED + k)
                         for k in range(3)])
    bag = write_imu_bag(tmp_path / "imu.mcap", np.arange(n) * dt, g, topic="/sensors/imu")
    char = characterize(read_imu_log(bag))
    before = dict(matplotlib.rcParams)
    write_outputs(char, tmp_path / "o")
    assert dict(matplotlib.rcParams) == before  # the plot's style is its own (gyrolab.plotting.style_context)
    assert (tmp_path / "o" / "allan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert char.kalibr["rostopic"] == "/sensors/imu" and char.kalibr["update_rate"] == 200.0
    assert char.kalibr["gyroscope_noise_density"] == pytest.approx(0.5 / 60 * DEG, rel=0.02)  # 3 x 2e4 samples
    # the bag's accelerometer is constant zero: no accelerometer keys, so no kalibr_imu.yaml, and a note says why
    assert "accelerometer_noise_density" not in char.kalibr and not (tmp_path / "o" / "kalibr_imu.yaml").exists()
    assert any(note.startswith("kalibr_imu.yaml not written") for note in char.notes)
    assert ACCEL in char.sensors and not char.sensor_axes(ACCEL)
    assert any("accel x is constant" in note for note in char.notes)


# ---------------------------------------------------------------------------
# options: checked once, here, naming the library's parameters


@pytest.mark.parametrize("kwargs, parameter, fragment", [
    ({"gaps": "interpolate"}, "gaps", "unknown gap policy gaps 'interpolate'"),
    ({"outliers": "drop"}, "outliers", "unknown outlier policy outliers 'drop'"),
    ({"outlier_threshold": -1}, "outlier_threshold", "outlier_threshold must be a positive finite number"),
    ({"per_decade": 0}, "per_decade", "per_decade must be a whole number >= 1, got 0"),
    ({"per_decade": 2.5}, "per_decade", "per_decade must be a whole number >= 1, got 2.5"),
    ({"confidence": 1.0}, "confidence", "confidence must be in (0, 1)"),
    ({"method": "lsq"}, "method", "unknown fit method method 'lsq'; choose one of 'gmm', 'nnls', 'ols'"),
    ({"terms": ("N", "X")}, "terms", "unknown noise term in terms 'X'"),
    ({"terms": ()}, "terms", "terms is empty"),
    ({"fit_tau_range": (0.0, None)}, "fit_tau_range[0]", "fit_tau_range[0] must be a positive finite number [s]"),
    ({"fit_tau_range": 0.2}, "fit_tau_range", "fit_tau_range must be a pair (low, high) [s]"),
    ({"fit_tau_range": (5.0, 2.0)}, "fit_tau_range",
     "fit_tau_range[0] (5 s) must be below fit_tau_range[1] (2 s)"),
])
def test_bad_options_raise_option_error_naming_the_parameter(tmp_path, kwargs, parameter, fragment):
    path, _ = _white_log(tmp_path)
    with pytest.raises(OptionError) as exc:
        characterize(read_imu_log(path), **kwargs)
    assert exc.value.parameter == parameter
    assert fragment in str(exc.value)
    assert "--" not in str(exc.value)  # library messages name no command-line flag


def test_sensor_kinds_are_data():
    # every unit a sensor reports comes from gyrolab.units; checked here against the definitions:
    # datasheet N in deg/sqrt(h), an accelerometer's N in m/s^2/sqrt(Hz) (Kalibr's wiki)
    assert GYRO.term_unit("N") == "deg/sqrt(h)" and GYRO.term_unit("K") == "deg/h/sqrt(h)"
    assert ACCEL.term_unit("N") == "m/s^2/sqrt(Hz)" and ACCEL.term_unit("K") == "m/s^3/sqrt(Hz)"
    assert GYRO.in_system("B", 1.0) == (3600.0, "deg/h")
    assert ACCEL.in_system("B", 2e-3) == (2e-3, "m/s^2")
    assert GYRO.in_system("N", None, "si") == (None, "rad/s/sqrt(Hz)")
    assert GYRO.kalibr_keys == ("gyroscope_noise_density", "gyroscope_random_walk")
    assert ACCEL.names["N"] == "velocity_random_walk" and GYRO.names["N"] == "angle_random_walk"


def test_plotting_styles_its_figures_without_changing_global_rcparams(tmp_path):
    import matplotlib.pyplot as plt

    from gyrolab.plotting import STYLE, new_axes, plot_series, save_figure

    before = dict(matplotlib.rcParams)
    ax = plot_series(np.arange(10) * 0.1, np.arange(10.0))
    png = save_figure(ax.figure, tmp_path, "series", formats=("png",))[0]
    assert dict(matplotlib.rcParams) == before
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the style still reaches the figure: STYLE's grid is drawn on gyrolab's axes
    assert STYLE["axes.grid"] and all(line.get_visible() for line in ax.get_xgridlines())
    # and a figure the caller makes afterwards keeps the caller's settings
    with matplotlib.rc_context({"axes.grid": False}):
        fig, own = plt.subplots()
        assert not any(line.get_visible() for line in own.get_xgridlines())
    plt.close("all")
    assert new_axes(own) is own


def test_a_term_not_seen_gets_an_upper_limit_in_every_unit_block_and_in_kalibr(tmp_path, capsys):
    # 10^4 samples of white noise: no B and no K to see, so the GMM gives each a one-sided 95 % upper
    # limit instead of a value (value 0, no uncertainty), in datasheet, SI and base units alike.
    path, _ = _white_log(tmp_path, n=10_000)
    out = tmp_path / "out"
    assert main(["characterize", str(path), "--out", str(out), "--no-plot"]) == 0
    table = capsys.readouterr().out
    doc = json.loads((out / "characterization.json").read_text())
    for axis in "xyz":
        e = doc["gyro"][axis]
        fit = e["fit"]
        assert fit["method"] == "gmm" and fit["model"] == fit["candidates"][0]["model"]
        assert 0.0 <= fit["j_test_p_value"] <= 1.0 and fit["inflation"] >= 1.0
        assert fit["rolloff"]["handling"] in ("modelled", "excluded", "not needed")
        for c in fit["candidates"]:
            assert set(c) == {"model", "J", "dof", "p_value", "criterion", "own_weights", "weight"}
        k = e["terms"]["rate_random_walk"]
        for block in (k, k["datasheet"], k["si"], k["base"]):
            assert block["value"] == 0.0 and block["uncertainty"] is None and block["upper_limit"] > 0
        # the same limit in three units: datasheet [deg/h/sqrt(h)] = 60 * 60 base [deg/s/sqrt(s)] ...
        assert k["datasheet"]["upper_limit"] == pytest.approx(3600.0 * 60.0 * k["base"]["upper_limit"], rel=1e-12)
        assert k["si"]["upper_limit"] == pytest.approx(DEG * k["base"]["upper_limit"], rel=1e-12)
        # ... and Kalibr gets the limit, saying that it is one
        assert e["kalibr"]["random_walk"] == pytest.approx(k["si"]["upper_limit"], rel=1e-12)
        assert e["kalibr"]["random_walk_is_upper_limit"] is True
        n = e["terms"]["angle_random_walk"]
        assert n["value"] > 0 and n["uncertainty"] > 0 and n["upper_limit"] is None
    assert f"< {doc['gyro']['x']['terms']['rate_random_walk']['upper_limit']:.4g}" in table
    assert "one-sided 95 % upper limit" in table
    # a gyro-only log gets no kalibr_imu.yaml (Kalibr's reader refuses one without the accelerometer keys),
    # and a note says why
    assert not (out / "kalibr_imu.yaml").exists()
    assert "kalibr_imu.yaml not written: the log has no accelerometer" in table

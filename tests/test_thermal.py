"""The temperature term (eq. 3) identified from simulated warm-ups, its exports applied as the firmwares do,
the dynamic Allan deviation, and ``gyrolab thermal`` end to end.

Reference values are the simulation's truth (the bias polynomial it adds, the noise it draws from
:func:`gyrolab.simulate.simulate_noise`). ``python tests/test_thermal.py coverage [SEEDS]`` measures the
coverage of the stated sigmas over seeds (docs/thermal.md quotes its table); it is not part of the suite.
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np
import pytest

from gyrolab.allan import allan_deviation
from gyrolab.allan.dynamic import dynamic_allan_deviation
from gyrolab.errors import GyrolabError, InputError, OptionError
from gyrolab.outputs import OutputError
from gyrolab.simulate import GyroNoise, simulate_noise
from gyrolab.thermal_compensated import compensation_allan, write_compensated_log
from gyrolab import thermal
from gyrolab.thermal import PAPER_SLOPE, Polynomial, fit_thermal, temperature_direction
from gyrolab.thermal_files import (ARDUPILOT_NAME, JSON_NAME, PX4_NAME, ardupilot_params, px4_params,
                                   read_ardupilot_params, read_px4_params, write_thermal_outputs)
from gyrolab.thermal_log import read_thermal_log

DT = 0.01  # sample period [s]
RAD = math.pi / 180.0
#: The simulated bias per axis: coefficients of (T - 35 degC)^k, constant first [deg/s / degC^k]; a slope of
#: about 0.008 (deg/s)/degC, an ArduPilot calibration's of a Pixhawk 6X, and curvature an MEMS gyro shows.
CUBIC = {"x": (0.30, 0.008, -2.0e-4, 3.0e-6), "y": (-0.10, 0.006, 1.0e-4, -2.0e-6), "z": (0.05, -0.004, 0.0, 4.0e-6)}
WHITE = GyroNoise(angle_random_walk=0.05 * math.sqrt(DT))  # 0.05 deg/s per sample at 100 Hz


def truth(axis, temperature, coefficients=CUBIC):
    return np.polynomial.polynomial.polyval(np.asarray(temperature) - 35.0, coefficients[axis])


def warmup(seed, *, n=120_000, t0=15.0, t1=45.0, time_constant=300.0, noise=WHITE, coefficients=CUBIC,
           step=None):
    """A static warm-up: T(t) = t1 - (t1 - t0) exp(-t / time_constant), bias(T) + noise per axis.

    Returns (time [s], temperature [degC] as the sensor reads it, gyro dict [deg/s]).
    """
    rng = np.random.default_rng(seed)
    time = np.arange(n) * DT
    temperature = t1 - (t1 - t0) * np.exp(-time / time_constant)
    read = temperature if step is None else np.round(temperature / step) * step
    gyro = {a: truth(a, temperature, coefficients) + simulate_noise(n, DT, noise, rng) for a in coefficients}
    return time, read, gyro


def _within(poly, true_coefficients, k_sigma):
    """Each coefficient about 35 degC within k_sigma of the truth."""
    p = poly.about(35.0)
    true = np.zeros(p.order + 1)
    true[: len(true_coefficients)] = true_coefficients[: p.order + 1]
    return np.abs(p.coefficients - true) <= k_sigma * np.maximum(p.sigmas, 1e-15)


# --------------------------------------------------------------------------- the polynomial type


def test_polynomial_about_is_the_same_curve():
    """Re-centring changes the coefficients, not the curve or its uncertainty (a linear map, closed form)."""
    rng = np.random.default_rng(0)
    a = rng.standard_normal((4, 4))
    p = Polynomial(30.0, np.array([0.1, 0.01, -1e-3, 1e-5]), a @ a.T * 1e-8)
    q = p.about(25.0)
    grid = np.linspace(10, 50, 9)
    assert np.allclose(p(grid), q(grid), rtol=0, atol=1e-12)
    assert np.allclose(p.uncertainty(grid), q.uncertainty(grid), rtol=1e-9)
    assert q.coefficients[0] == pytest.approx(p(25.0))  # the constant is the value at the new reference
    assert q.coefficients[1] == pytest.approx(p.slope(25.0)[0])


# --------------------------------------------------------------------------- recovery


def test_cubic_recovered_within_its_sigmas():
    """The order chosen is the simulation's (3) and every coefficient is within 4 sigma of the truth.

    4 sigma: a 1-in-16000 miss per coefficient for a calibrated sigma; the coverage over 200 seeds is in
    docs/thermal.md.
    """
    _, temperature, gyro = warmup(1)
    fit = fit_thermal(temperature, gyro, dt=DT)
    for axis, coefficients in CUBIC.items():
        a = fit.axes[axis]
        assert a.order == 3 and a.chosen_by == "bic"
        assert _within(a.polynomial, coefficients, 4.0).all(), (axis, a.polynomial.about(35.0).coefficients)
        true_slope = coefficients[1] + 2 * coefficients[2] * (25 - 35) + 3 * coefficients[3] * (25 - 35) ** 2
        assert abs(a.slope_25 - true_slope) <= 4 * a.slope_25_sigma
        assert a.sample_residual_rms == pytest.approx(0.05, rel=0.02)  # the white noise left: 0.05 deg/s
        assert a.hysteresis is None  # a warm-up only heats
    assert fit.t_min == 15.0 and fit.t_max == pytest.approx(45.0 - 30.0 * math.exp(-(120_000 - 1) * DT / 300.0))
    assert fit.heating_fraction > 0.5 and fit.cooling_fraction == 0.0


def test_bias_wander_widens_the_sigmas_and_says_so():
    """With bias instability (B = 0.002 deg/s) the residuals' noise model finds B within 20 % and widens the
    sigmas (a note says so); with white noise alone the B and K it finds are a tenth of those or less, N within
    5 % of the truth, and the sigmas stay within 20 % of the fit's formula."""
    flicker = GyroNoise(angle_random_walk=0.05 * math.sqrt(DT), bias_instability=0.002)
    _, temperature, gyro = warmup(23, noise=flicker)
    fit = fit_thermal(temperature, {"x": gyro["x"]}, dt=DT)
    a = fit.axes["x"]
    assert a.noise_terms["B"] == pytest.approx(0.002, rel=0.2) and a.widening > 2
    assert any("widened" in n for n in fit.notes)
    _, temperature, gyro = warmup(23)
    fit = fit_thermal(temperature, {"x": gyro["x"]}, dt=DT)
    a = fit.axes["x"]
    # a tenth: B 2e-4 deg/s; K 1e-5 deg/s/sqrt(s), whose wander over the 20-minute log, K sqrt(T / 3) = 2e-4 deg/s
    assert a.noise_terms["B"] <= 2e-4 and a.noise_terms["K"] <= 1e-5 and a.widening < 1.2
    assert a.noise_terms["N"] == pytest.approx(0.05 * math.sqrt(DT), rel=0.05)
    assert not any("widened" in n for n in fit.notes)


def test_linear_term_chosen_and_compared_with_the_paper():
    """A linear truth (eq. 3's form, 0.008 (deg/s)/degC) is fitted as order 1, 12x below the paper's 0.1."""
    coefficients = {"x": (0.2, 0.008)}
    _, temperature, gyro = warmup(2, coefficients=coefficients)
    a = fit_thermal(temperature, gyro).axes["x"]
    assert a.order == 1
    assert abs(a.slope_25 - 0.008) <= 4 * a.slope_25_sigma
    assert a.to_dict()["slope_over_paper"] == pytest.approx(0.08, rel=0.05)
    assert PAPER_SLOPE == 0.1


def test_order_can_be_fixed_and_is_checked():
    _, temperature, gyro = warmup(3, n=40_000)
    fit = fit_thermal(temperature, gyro, order=5)
    a = fit.axes["x"]
    assert a.order == 5 and a.chosen_by == "given" and a.criterion == {}
    assert a.cubic.order == 3 and not np.allclose(a.cubic.coefficients, a.polynomial.coefficients[:4])
    assert any("best cubic" in n for n in fit.notes)
    with pytest.raises(OptionError, match="order"):
        fit_thermal(temperature, gyro, order=7)
    with pytest.raises(OptionError, match="needs 6 temperature bins"):
        fit_thermal(temperature, gyro, order=4, bin_width=6.0)  # 30 degC in 6 degC bins: 5 bins


def test_spikes_left_out():
    """Spikes of 20 deg/s (400 sigma) are all found, and the fit stays within its sigmas."""
    _, temperature, gyro = warmup(4)
    rng = np.random.default_rng(40)
    where = rng.choice(temperature.size, 50, replace=False)
    gyro["x"][where] += 20.0
    a = fit_thermal(temperature, gyro).axes["x"]
    assert a.spikes == 50
    assert _within(a.polynomial, CUBIC["x"], 4.0).all()


def test_a_long_plateau_does_not_dominate():
    """Two thirds of the log at the top temperature, where the bias sits 0.01 deg/s above the curve (a soak
    effect no polynomial in T holds). A least-squares fit over the samples gives the plateau two thirds of the
    weight and bends towards it; the binned fit gives it one bin of 40: its error below 43 degC is within 3 of
    its own sigmas and under 0.7 of the sample fit's (0.45 for this seed, 0.45-0.55 over seeds 5-7)."""
    n = 150_000
    time = np.arange(n) * DT
    temperature = np.minimum(15.0 + 30.0 * time / (n * DT / 3), 45.0)  # a ramp, then a plateau
    rng = np.random.default_rng(5)
    y = truth("x", temperature) + 0.01 * (temperature >= 45.0) + simulate_noise(n, DT, WHITE, rng)
    a = fit_thermal(temperature, {"x": y}, order=3).axes["x"]
    grid = np.linspace(15.0, 43.0, 50)
    binned_error = np.max(np.abs(a.polynomial(grid) - truth("x", grid)))
    naive = np.polynomial.polynomial.Polynomial.fit(temperature, y, 3)
    naive_error = np.max(np.abs(naive(grid) - truth("x", grid)))
    assert binned_error < 3 * a.polynomial.uncertainty(grid).max()
    assert binned_error < 0.7 * naive_error


@pytest.mark.parametrize("step", [1.0, 1.0 / 16.0])
def test_coarse_temperature_steps(step):
    """Whole degrees (PX4 #13551) and 1/16 degC: the step is found, bins are whole steps, the slope recovered."""
    _, temperature, gyro = warmup(6, step=step)
    fit = fit_thermal(temperature, {"x": gyro["x"]})
    assert fit.resolution == pytest.approx(step)
    assert (fit.bin_width / step) == pytest.approx(round(fit.bin_width / step))
    a = fit.axes["x"]
    true_slope = CUBIC["x"][1] - 20 * CUBIC["x"][2] + 300 * CUBIC["x"][3]
    # whole degrees leave 30 bins; the mean reading of a bin is the mean true temperature within 1/12 degC^2
    # of variance, far below the slope's sigma here
    assert abs(a.slope_25 - true_slope) <= 4 * a.slope_25_sigma
    assert any("steps of" in n for n in fit.notes)


def test_heating_then_cooling_hysteresis():
    """Up 15 -> 45 degC then down: the bias 0.004 deg/s higher on the way up; the hysteresis measures it."""
    n = 120_000
    time = np.arange(n) * DT
    half = n * DT / 2
    temperature = np.where(time < half, 15 + 30 * time / half, 45 - 30 * (time - half) / half)
    rng = np.random.default_rng(7)
    y = truth("x", temperature) + np.where(time < half, 0.002, -0.002) + simulate_noise(n, DT, WHITE, rng)
    fit = fit_thermal(temperature, {"x": y}, dt=DT)
    h = fit.axes["x"].hysteresis
    assert h is not None and h.bins >= 20
    assert abs(h.mean_difference - 0.004) <= 4 * h.mean_difference_sigma
    assert h.overlap[0] < 17 and h.overlap[1] > 43
    assert fit.heating_fraction == pytest.approx(0.5, abs=0.05)
    assert fit.cooling_fraction == pytest.approx(0.5, abs=0.05)


#: The paper's noise terms (N 0.6 deg/sqrt(h), B 20 deg/h, K 50 deg/h/sqrt(h)) in deg/s units.
PAPER_NOISE = GyroNoise(angle_random_walk=0.6 / 60, bias_instability=20 / 3600, rate_random_walk=50 / 3600 / 60)


def heater(seed, *, n=6000, dt=0.2, noise=PAPER_NOISE):
    """A board heater: 15 degC, heated towards 45 degC (time constant 120 s) for half the log, then cooling
    back (160 s); bias(T) + noise per axis. Returns (temperature [degC], gyro dict [deg/s])."""
    rng = np.random.default_rng(seed)
    time = np.arange(n) * dt
    half = n * dt / 2
    off = 15.0 + 30.0 * (1.0 - math.exp(-half / 120.0))
    temperature = np.where(time < half, 15.0 + 30.0 * (1.0 - np.exp(-time / 120.0)),
                           15.0 + (off - 15.0) * np.exp(-(time - half) / 160.0))
    return temperature, {a: truth(a, temperature) + simulate_noise(n, dt, noise, rng) for a in CUBIC}


def heater_pulls(seeds, noise=PAPER_NOISE):
    """Pulls (identified - truth) / sigma of the slope at 25 degC (order by BIC) and of the hysteresis (the truth
    has none), every axis of every seed."""
    slopes, hyst = [], []
    for seed in seeds:
        temperature, gyro = heater(seed, noise=noise)
        fit = fit_thermal(temperature, gyro, dt=0.2)
        for axis, c in CUBIC.items():
            a = fit.axes[axis]
            slopes.append((a.slope_25 - (c[1] - 20 * c[2] + 300 * c[3])) / a.slope_25_sigma)
            hyst.append(a.hysteresis.mean_difference / a.hysteresis.mean_difference_sigma)
    return np.array(slopes), np.array(hyst)


def test_the_sigmas_cover_under_the_papers_bias_wander():
    """Under the paper's B and K the wander is of the size of the cubic's bend over a 20-minute heater cycle.
    Over 8 seeds x 3 axes (24 pulls each) the rms pull of the slope at 25 degC and of the hysteresis lies in
    [0.6, 1.4]: for calibrated sigmas the rms of 24 normal pulls lies in [0.61, 1.41] with 99.5 % probability
    (chi-square, 24 dof), and 18 of 24 or more lie within 2 sigma (binomial, 0.95: 99.99 %). The noise model
    fitted on the bare residuals (the polynomial's absorption of the wander ignored) gave the hysteresis an
    rms pull of 3.6 on these seeds (slope 1.38, 46 % within 1); this noise model 0.83 (slope 0.90)."""
    slopes, hyst = heater_pulls(range(300, 308))
    assert 0.6 <= math.sqrt(np.mean(slopes ** 2)) <= 1.4, slopes
    assert 0.6 <= math.sqrt(np.mean(hyst ** 2)) <= 1.4, hyst
    assert np.count_nonzero(np.abs(slopes) <= 2) >= 18 and np.count_nonzero(np.abs(hyst) <= 2) >= 18


def test_batched_allan_variance_is_allan_deviations():
    """The noise model's batched Allan variance from every start (stride 0) is gyrolab.allan.allan_deviation's
    squared (the same estimator, NIST SP 1065 eq. 11), to rounding; at its default stride within a few percent
    for white noise."""
    rng = np.random.default_rng(12)
    rate = rng.standard_normal((2, 5000))
    sizes = np.array([1, 2, 5, 13, 40, 100, 400, 1200])
    batched = thermal._cluster_averages(rate, sizes, stride=0)
    for row, b in zip(rate, batched):
        ref = allan_deviation(row, 1.0, taus=sizes.astype(float)).deviation ** 2
        np.testing.assert_allclose(b, ref, rtol=1e-9)
    strided = thermal._cluster_averages(rate, sizes[:6])
    np.testing.assert_allclose(strided, batched[:, :6], rtol=0.1)  # white: 1/tau; the strided sums' scatter


def test_direction_of_a_flickering_coarse_sensor_is_holding():
    """A constant temperature read by a whole-degree sensor that flickers between 30 and 31 degC holds."""
    rng = np.random.default_rng(8)
    t = np.round(30.5 + 0.2 * rng.standard_normal(50_000))
    d = temperature_direction(t, DT, resolution=1.0)
    assert not d.any()


# --------------------------------------------------------------------------- bad temperature


def test_missing_and_constant_temperature_one_line():
    _, temperature, gyro = warmup(9, n=20_000)
    with pytest.raises(InputError, match="records no temperature") as e:
        fit_thermal(None, gyro)
    assert "temperature_column" in str(e.value) and "\n" not in str(e.value)
    bad = temperature.copy()
    bad[[123, 456]] = np.nan
    with pytest.raises(InputError, match=r"missing \(NaN or inf\) at 2 samples, the first sample 123"):
        fit_thermal(bad, gyro)
    with pytest.raises(InputError, match="constant \\(25 degC\\)"):
        fit_thermal(np.full(temperature.size, 25.0), gyro)
    with pytest.raises(InputError, match="only 2 bin"):
        fit_thermal(np.where(np.arange(temperature.size) < 10_000, 20.0, 21.0), gyro)


def test_narrow_range_is_a_note():
    _, temperature, gyro = warmup(10, n=40_000, t0=30.0, t1=36.0)
    fit = fit_thermal(temperature, {"x": gyro["x"]})
    assert any("covers only" in n and "10 degC" in n for n in fit.notes)
    assert any("25 degC lies outside" in n for n in fit.notes)


# --------------------------------------------------------------------------- exports applied as the firmwares do


def _px4_apply(params, temperature, rate_rad, instance=0):
    """PX4's temperature_compensation: offset = X0 + X1 dT + X2 dT^2 + X3 dT^3, dT = clamp(T) - TREF; subtracted."""
    g = f"TC_G{instance}"
    dtemp = np.clip(temperature, params[f"{g}_TMIN"], params[f"{g}_TMAX"]) - params[f"{g}_TREF"]
    out = []
    for i, r in enumerate(rate_rad):
        x = [params[f"{g}_X{k}_{i}"] for k in range(4)]
        out.append(r - (x[0] + x[1] * dtemp + x[2] * dtemp ** 2 + x[3] * dtemp ** 3))
    return out


def _ardupilot_apply(params, temperature, rate_rad, cal_temp, imu=1):
    """ArduPilot's TCal::correct_sensor after the boot gyro calibration at cal_temp (offsets = rate there)."""
    p = f"INS_TCAL{imu}"
    lo, hi = params[f"{p}_TMIN"], params[f"{p}_TMAX"]

    def poly(axis, tdiff):
        c = [params[f"{p}_GYR{k}_{axis}"] * 1e-6 for k in (1, 2, 3)]
        return (c[0] + (c[1] + c[2] * tdiff) * tdiff) * tdiff

    t, tc = np.clip(temperature, lo, hi), float(np.clip(cal_temp, lo, hi))
    return [r - poly(axis, t - 35.0) + poly(axis, tc - 35.0) for axis, r in zip("XYZ", rate_rad)]


def test_exports_applied_as_the_firmwares_do_remove_the_bias():
    """Each file parsed back and applied by its firmware's law leaves of the simulated bias(T) (which spans
    0.25 deg/s) no more than 4 of the fit's own sigmas over the range; outside it the clamp holds the end value."""
    _, temperature, gyro = warmup(11)
    fit = fit_thermal(temperature, gyro)
    grid = np.linspace(fit.t_min, fit.t_max, 61)
    bias_rad = [truth(a, grid) * RAD for a in "xyz"]
    tolerance = 4 * max(fit.axes[a].cubic.uncertainty(grid).max() for a in "xyz") * RAD  # [rad/s]
    px4 = read_px4_params(px4_params(fit, instance=1, device_id=2490378))
    assert px4["TC_G1_ID"] == 2490378 and px4["TC_G_ENABLE"] == 1
    assert px4["TC_G1_TREF"] == pytest.approx(0.5 * (fit.t_min + fit.t_max))
    left = _px4_apply(px4, grid, bias_rad, instance=1)
    assert max(np.max(np.abs(r)) for r in left) < tolerance
    ardu = read_ardupilot_params(ardupilot_params(fit, imu=2))
    assert ardu["INS_TCAL2_ENABLE"] == 1
    cal_temp = fit.t_min + 2.0  # the board calibrated its gyro offsets at boot, 2 degC above the start
    boot = [truth(a, cal_temp) * RAD for a in "xyz"]
    left = _ardupilot_apply(ardu, grid, [b - o for b, o in zip(bias_rad, boot)], cal_temp, imu=2)
    assert max(np.max(np.abs(r)) for r in left) < tolerance
    # above TMAX both clamp: the correction at 60 degC is the one at TMAX
    hot = _px4_apply(px4, np.array([60.0, fit.t_max]), [np.zeros(2)] * 3, instance=1)
    assert hot[0][0] == pytest.approx(hot[0][1])


def test_export_formats():
    """PX4: QGroundControl's five tab-separated fields, types 6 and 9, the names PX4 reads; ArduPilot: the 12
    names its TCal group has for a gyro, values without exponents (its script's rule)."""
    _, temperature, gyro = warmup(12, n=40_000)
    fit = fit_thermal(temperature, gyro)
    text = px4_params(fit)
    rows = [line.split("\t") for line in text.splitlines() if not line.startswith("#")]
    assert all(len(r) == 5 and r[:2] == ["1", "1"] for r in rows)
    names = {r[2]: r[4] for r in rows}
    expected = {"TC_G_ENABLE", "TC_G0_ID", "TC_G0_TMIN", "TC_G0_TMAX", "TC_G0_TREF"} | {
        f"TC_G0_X{k}_{i}" for k in range(4) for i in range(3)}
    assert set(names) == expected
    assert names["TC_G0_ID"] == "6" and names["TC_G0_X3_2"] == "9"
    assert "# Vehicle-Id Component-Id Name Value Type" in text.splitlines()
    text = ardupilot_params(fit)
    lines = [line for line in text.splitlines() if not line.startswith("#")]
    assert {line.split()[0] for line in lines} == {"INS_TCAL1_ENABLE", "INS_TCAL1_TMIN", "INS_TCAL1_TMAX"} | {
        f"INS_TCAL1_GYR{k}_{a}" for k in (1, 2, 3) for a in "XYZ"}
    assert not any("e" in line.split()[1].lower() for line in lines)
    gyr1 = read_ardupilot_params(text)["INS_TCAL1_GYR1_X"]
    assert gyr1 == pytest.approx(fit.axes["x"].cubic.about(35.0).coefficients[1] * RAD * 1e6, rel=1e-6)
    with pytest.raises(InputError):
        px4_params(fit, instance=4)


def test_one_axis_exports_zeros_for_the_others():
    _, temperature, gyro = warmup(13, n=40_000)
    fit = fit_thermal(temperature, {"x": gyro["x"]})
    px4 = read_px4_params(px4_params(fit))
    assert px4["TC_G0_X1_1"] == 0.0 and px4["TC_G0_X0_2"] == 0.0 and px4["TC_G0_X1_0"] != 0.0
    assert "axis(es) Y, Z not fitted" in px4_params(fit)


def test_a_dead_axis_is_noted_and_keeps_the_others_in_place():
    """A constant y axis is not fitted, said so, and x and z stay PX4's axes 0 and 2 (not 0 and 1)."""
    _, temperature, gyro = warmup(20, n=40_000)
    gyro["y"] = np.zeros_like(gyro["y"])
    fit = fit_thermal(temperature, gyro, dt=DT)
    assert set(fit.axes) == {"x", "z"} and any("y: constant" in n for n in fit.notes)
    px4 = read_px4_params(px4_params(fit))
    assert px4["TC_G0_X1_1"] == 0.0 and px4["TC_G0_X1_2"] != 0.0
    with pytest.raises(InputError, match="every gyro axis is constant"):
        fit_thermal(temperature, {"x": np.ones(temperature.size)})


def test_thermal_files_written_as_one_set(tmp_path):
    _, temperature, gyro = warmup(14, n=40_000)
    fit = fit_thermal(temperature, gyro, dt=DT)
    out = tmp_path / "out"
    written = write_thermal_outputs(fit, out, document={"log": {"name": "sim"}}, source="sim")
    assert {p.name for p in written} == {JSON_NAME, PX4_NAME, ARDUPILOT_NAME}
    body = json.loads((out / JSON_NAME).read_text())
    axis = body["thermal"]["axes"]["x"]
    assert axis["order"] == 3 and axis["paper_slope_dps_per_degC"] == 0.1
    assert axis["polynomial_dps"]["units"][:2] == ["deg/s", "deg/s/degC^1"]
    assert body["thermal"]["temperature_range_degC"] == [fit.t_min, fit.t_max]
    assert (out / ".gyrolab-manifest.json").is_file()
    write_thermal_outputs(fit, out)  # gyrolab's own files are replaced
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / PX4_NAME).write_text("my parameters\n")
    with pytest.raises(OutputError):
        write_thermal_outputs(fit, mine)
    assert (mine / PX4_NAME).read_text() == "my parameters\n"


# --------------------------------------------------------------------------- reading a log's temperature


def _write_csv(path, time, temperature, gyro, bad_row=None):
    lines = ["t [s],gx [deg/s],gy [deg/s],gz [deg/s],temp_C"]
    for i in range(time.size):
        temp = "abc" if i == bad_row else f"{temperature[i]:.4f}"
        lines.append(f"{time[i]:.2f},{gyro['x'][i]:.6f},{gyro['y'][i]:.6f},{gyro['z'][i]:.6f},{temp}")
    path.write_text("\n".join(lines) + "\n")


def test_read_thermal_log_from_a_table(tmp_path):
    time, temperature, gyro = warmup(15, n=6000, time_constant=20.0)
    path = tmp_path / "log.csv"
    _write_csv(path, time, temperature, gyro)
    tlog = read_thermal_log(path, temperature_column="temp_C")
    assert tlog.source == "temp_C" and tlog.log.axes == ("x", "y", "z")
    assert np.allclose(tlog.temperature, np.round(temperature, 4), atol=1e-9)
    by_number = read_thermal_log(path, temperature_column=5)
    assert np.array_equal(by_number.temperature, tlog.temperature)
    with pytest.raises(InputError, match="records no temperature"):
        read_thermal_log(path)
    with pytest.raises(OptionError, match="is the gyro rate column"):
        read_thermal_log(path, temperature_column="gx [deg/s]")
    path.write_text(path.read_text().replace("temp_C", "temp [degC]", 1))
    bracketed = read_thermal_log(path, temperature_column="temp")  # the header's unit, in brackets
    assert np.array_equal(bracketed.temperature, tlog.temperature) and bracketed.source == "temp [degC]"
    with pytest.raises(InputError, match="temperature column 'tmp' is not among the columns"):
        read_thermal_log(path, temperature_column="tmp")
    _write_csv(path, time, temperature, gyro, bad_row=99)
    with pytest.raises(InputError, match=r"line 101, column temp_C"):  # header is line 1, row 99 is line 101
        read_thermal_log(path, temperature_column="temp_C")


def test_raw_log_brings_its_temperature_the_papers_room_is_constant():
    """The project's static raw log was recorded (simulated) at 25 degC in a constant-temperature room (the
    paper's section 4): its die temperature is read, and the fit refuses it in one line naming the file."""
    from gyrolab import paths

    path = paths.RAW_DIR / "static_short.csv"
    tlog = read_thermal_log(path)
    assert tlog.source == "raw log" and tlog.temperature.size == tlog.log.n_samples
    with pytest.raises(InputError, match="constant \\(25 degC\\)") as e:
        fit_thermal(tlog.temperature, tlog.log.gyro, dt=tlog.log.dt, file=path)
    assert str(e.value).startswith(str(path))
    with pytest.raises(OptionError, match="brings its own temperature"):
        read_thermal_log(path, temperature_column="temp")


# --------------------------------------------------------------------------- the compensated log


def test_compensated_log_has_no_temperature_term_left(tmp_path):
    """The compensated log, read back as a table, has a slope at 25 degC within 4 sigma of 0, and its Allan
    deviation at the longest tau is far below the raw one (the warm-up's drift, 0.25 deg/s, removed)."""
    time, temperature, gyro = warmup(19, n=60_000, time_constant=150.0)
    fit = fit_thermal(temperature, gyro)
    path = write_compensated_log(tmp_path / "comp.csv", time, fit.compensate(gyro, temperature), temperature)
    again = read_thermal_log(path, temperature_column="temperature_degC")
    assert again.log.axes == ("x", "y", "z") and again.log.inferred["gyro_columns"][0] == "gx [deg/s]"
    refit = fit_thermal(again.temperature, again.log.gyro)
    for a in refit.axes.values():
        assert abs(a.slope_25) <= 4 * a.slope_25_sigma
    gains = compensation_allan(fit, gyro, temperature, DT)
    for g in gains.values():
        assert g.compensated[-1] < 0.2 * g.raw[-1]
        assert g.compensated[0] == pytest.approx(g.raw[0], rel=0.01)  # the white noise at the shortest tau stays
    with pytest.raises(OutputError, match="exists"):
        write_compensated_log(path, time, gyro, temperature)
    with pytest.raises(OutputError, match=".csv or .parquet"):
        write_compensated_log(tmp_path / "comp.txt", time, gyro, temperature)


def _set_and_log(tmp_path, seed=22):
    """A fit of a short warm-up and its compensated log (a CompensatedLog to `path`), for the writing tests."""
    from gyrolab.thermal_compensated import CompensatedLog

    time, temperature, gyro = warmup(seed, n=6000, time_constant=20.0)
    fit = fit_thermal(temperature, gyro, dt=DT)
    return fit, lambda path: CompensatedLog(path, time, fit.compensate(gyro, temperature), temperature)


def _snapshot(folder):
    """Every file under `folder` (hidden ones too) -> its bytes."""
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_compensated_log_is_written_with_the_set(tmp_path):
    """Outside the folder: written, equal to the compensated rates (9 significant digits, the CSV's format);
    inside it: one of the set's files, in its manifest, replaced by the next run like the others."""
    fit, comp = _set_and_log(tmp_path)
    out = tmp_path / "out"
    written = write_thermal_outputs(fit, out, compensated=comp(tmp_path / "comp.csv"))
    assert written[-1] == tmp_path / "comp.csv" and (out / JSON_NAME) in written
    back = read_thermal_log(tmp_path / "comp.csv", temperature_column="temperature_degC")
    expected = comp(tmp_path / "comp.csv")
    np.testing.assert_allclose(back.log.gyro["x"], expected.gyro["x"], rtol=1e-8, atol=1e-12)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".comp.csv")]  # no temporary folder left
    written = write_thermal_outputs(fit, out, compensated=comp(out / "sub" / "comp.parquet"))
    manifest = json.loads((out / ".gyrolab-manifest.json").read_text())
    assert "sub/comp.parquet" in manifest["files"] and (out / "sub" / "comp.parquet") in written
    write_thermal_outputs(fit, out, compensated=comp(out / "sub" / "comp.parquet"))  # gyrolab's own: replaced
    assert read_thermal_log(out / "sub" / "comp.parquet", temperature_column="temperature_degC").log.n_samples == 6000


@pytest.mark.parametrize("fault", ["no space", "interrupt", "figure"])
def test_a_failed_write_leaves_the_previous_set_and_no_compensated_log(tmp_path, monkeypatch, fault):
    """A failure once the set is staged (the commit's hashing: a full disk, or Ctrl-C) or while it is being
    written (a figure): the previous set is unchanged byte for byte, the compensated log was never put in
    place (or was removed again), and nothing temporary is left beside it or in the folder."""
    import errno

    from gyrolab import outputs

    fit, comp = _set_and_log(tmp_path)
    out = tmp_path / "out"
    write_thermal_outputs(fit, out, compensated=comp(tmp_path / "first.csv"))
    before = _snapshot(out)
    real = outputs.sha256_file

    def failing(path):
        if ".gyrolab-staging-" in str(path):  # the commit hashing the staged files: the set is complete
            assert (tmp_path / "second.csv").exists()  # the compensated log already linked in place
            if fault == "interrupt":
                raise KeyboardInterrupt
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(path)

    class Broken:
        def savefig(self, *args, **kwargs):
            raise OSError(errno.EIO, "Input/output error")

    figures = None
    if fault == "figure":
        figures = {"thermal.png": Broken()}
    else:
        monkeypatch.setattr(outputs, "sha256_file", failing)
    with pytest.raises(KeyboardInterrupt if fault == "interrupt" else OutputError):
        write_thermal_outputs(fit, out, figures=figures, compensated=comp(tmp_path / "second.csv"))
    monkeypatch.undo()
    assert _snapshot(out) == before
    assert not (tmp_path / "second.csv").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["first.csv", "out"]


def test_ctrl_c_between_the_link_and_the_swap_waits_until_both_are_in_place(tmp_path, monkeypatch):
    """SIGINT arriving once the compensated log is linked, while the set is swapped in, is held back and
    delivered after: the new set and the compensated log are then both in place (never one alone)."""
    import signal

    from gyrolab import outputs

    fit, comp = _set_and_log(tmp_path)
    out = tmp_path / "out"
    real = outputs.sha256_file
    sent = []

    def interrupting(path):
        if ".gyrolab-staging-" in str(path) and not sent:
            sent.append(path)
            signal.raise_signal(signal.SIGINT)  # held back: no KeyboardInterrupt here
        return real(path)

    monkeypatch.setattr(outputs, "sha256_file", interrupting)
    with pytest.raises(KeyboardInterrupt):
        write_thermal_outputs(fit, out, compensated=comp(tmp_path / "comp.csv"))
    monkeypatch.undo()
    assert sent and (out / JSON_NAME).exists() and (tmp_path / "comp.csv").exists()
    assert read_thermal_log(tmp_path / "comp.csv", temperature_column="temperature_degC").log.n_samples == 6000


def test_a_compensated_log_made_meanwhile_is_not_replaced_and_nothing_is_committed(tmp_path):
    """A file that appears at the compensated log's path while the set is written (another program) is kept
    as it is; the run is refused in one line and the folder keeps its previous set."""
    fit, comp = _set_and_log(tmp_path)
    out = tmp_path / "out"
    write_thermal_outputs(fit, out)
    before = _snapshot(out)
    log = comp(tmp_path / "comp.csv")

    class Racing(type(log)):
        def write(self, target):
            super().write(target)
            (tmp_path / "comp.csv").write_text("a user's file\n")

    racing = Racing(log.path, log.time, log.gyro, log.temperature)
    with pytest.raises(OutputError, match="exists") as e:
        write_thermal_outputs(fit, out, compensated=racing)
    assert "\n" not in str(e.value) and str(e.value).startswith(str(tmp_path / "comp.csv"))
    assert (tmp_path / "comp.csv").read_text() == "a user's file\n" and _snapshot(out) == before


def test_compensated_log_refusals_come_before_the_analysis(tmp_path, capsys):
    """An existing file, the input log itself, a folder that does not exist, a user's file inside the output
    folder: one line each on stderr, exit status 2, nothing written (no output folder made) and the files
    as they were."""
    from gyrolab import cli

    time, temperature, gyro = warmup(23, n=6000, time_constant=20.0)
    path = tmp_path / "log.csv"
    _write_csv(path, time, temperature, gyro)
    mine = tmp_path / "mine.csv"
    mine.write_text("mine\n")
    log_bytes = path.read_bytes()
    out = tmp_path / "out"
    cases = [(mine, "exists"), (path, "is the input log"), (tmp_path / "no" / "c.csv", "does not exist"),
             (tmp_path / "c.txt", ".csv or .parquet")]
    for target, why in cases:
        assert cli.main(["thermal", str(path), "--temperature-column", "temp_C", "--out", str(out), "--no-plot",
                         "-q", "--write-compensated", str(target)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and why in err[0] and str(target) in err[0], err
        assert not out.exists()
    assert mine.read_text() == "mine\n" and path.read_bytes() == log_bytes
    out.mkdir()
    (out / "user.csv").write_text("user\n")
    assert cli.main(["thermal", str(path), "--temperature-column", "temp_C", "--out", str(out), "--no-plot", "-q",
                     "--write-compensated", str(out / "user.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "user.csv" in err[0] and "manifest" in err[0]
    assert sorted(p.name for p in out.iterdir()) == ["user.csv"] and (out / "user.csv").read_text() == "user\n"


# --------------------------------------------------------------------------- the dynamic Allan deviation


def test_dynamic_allan_of_a_stationary_record_is_the_static_one():
    """White noise: the whole record's OADEV lies within each window's 68.3 % interval at about 68 % of the
    (window, tau) points. 150 points, correlated across tau within a window: the share's spread is about
    0.06 (measured over seeds), so [0.5, 0.85] is a 3-sigma band."""
    rng = np.random.default_rng(16)
    y = 0.05 * rng.standard_normal(400_000)
    d = dynamic_allan_deviation(y, DT, 400.0, step=400.0)
    assert d.deviation.shape == (10, d.tau.size) and d.time[0] == pytest.approx(200.0)
    static = allan_deviation(y, DT, d.tau)
    inside = (d.ci_low <= static.deviation) & (static.deviation <= d.ci_high)
    assert 0.5 <= inside.mean() <= 0.85
    first = allan_deviation(y[:40_000], DT, d.tau)
    assert np.array_equal(first.deviation, d.deviation[0])  # each window is allan_deviation of its samples


def test_dynamic_allan_shows_a_warm_up():
    """A warm-up's bias drift (0.2 deg/s with a 300 s time constant) lifts the early windows' long taus far
    above the late windows' intervals; the short taus (white noise) stay alike."""
    rng = np.random.default_rng(17)
    n = 360_000
    t = np.arange(n) * DT
    y = 0.2 * np.exp(-t / 300.0) + 0.05 * rng.standard_normal(n)
    d = dynamic_allan_deviation(y, DT, 360.0)
    assert d.step == pytest.approx(90.0)
    long = d.tau.size - 1
    assert d.deviation[0, long] > 3 * d.ci_high[-1, long]
    assert d.deviation[0, 0] == pytest.approx(d.deviation[-1, 0], rel=0.05)


def test_dynamic_allan_options_checked():
    y = np.zeros(1000) + np.arange(1000) % 3
    with pytest.raises(OptionError, match="window"):
        dynamic_allan_deviation(y, DT, 100.0)  # longer than the record (10 s)
    with pytest.raises(OptionError, match="window"):
        dynamic_allan_deviation(y, DT, 0.05)  # 5 samples
    with pytest.raises(GyrolabError):
        dynamic_allan_deviation(y, DT, 5.0, step=-1.0)


# --------------------------------------------------------------------------- the command


def _command(argv):
    """``gyrolab thermal ...`` through gyrolab.cli.main when it is registered there, else through a parser that
    registers it the way cli does (with cli's own reading options)."""
    from gyrolab import cli, thermal_cli

    sub = next(a for a in cli.build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    if "thermal" in sub.choices:
        return cli.main(argv)
    parser = cli._Parser(prog="gyrolab")
    subparsers = parser.add_subparsers(dest="command", parser_class=cli._Parser)
    thermal_cli.add_parser(subparsers, cli._add_input_arguments)
    args = parser.parse_args(argv)
    return args.func(args)


def test_thermal_command_end_to_end(tmp_path, capsys):
    time, temperature, gyro = warmup(18, n=12_000, time_constant=40.0)
    path = tmp_path / "log.csv"
    _write_csv(path, time, temperature, gyro)
    out = tmp_path / "out"
    assert _command(["thermal", str(path), "--temperature-column", "temp_C", "--out", str(out),
                     "--px4-device-id", "7", "--davar-window", "30",
                     "--write-compensated", str(tmp_path / "comp.parquet")]) == 0
    printed = capsys.readouterr().out
    assert "slope at 25 degC" in printed and "wrote" in printed
    names = {p.name for p in out.iterdir()}
    assert {JSON_NAME, PX4_NAME, ARDUPILOT_NAME, "thermal.png", "davar.png"} <= names
    body = json.loads((out / JSON_NAME).read_text())
    assert body["log"]["temperature_source"] == "temp_C"
    assert body["dynamic_allan"]["x"]["window_s"] == pytest.approx(30.0)
    assert read_px4_params((out / PX4_NAME).read_text())["TC_G0_ID"] == 7
    gain = body["compensation"]["x"]
    assert gain["compensated_at_longest_tau_dps"] < gain["raw_at_longest_tau_dps"]
    assert read_thermal_log(tmp_path / "comp.parquet", temperature_column="temperature_degC").log.n_samples == 12_000


def test_thermal_command_errors_are_one_line_naming_flags(tmp_path, capsys):
    """Through gyrolab.cli.main: a table without --temperature-column, and a bad --davar-window, end with one
    line on stderr, exit status 2, the library's parameters said as this command's flags."""
    from gyrolab import cli

    time, temperature, gyro = warmup(21, n=6000, time_constant=20.0)
    path = tmp_path / "log.csv"
    _write_csv(path, time, temperature, gyro)
    assert cli.main(["thermal", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "records no temperature" in err[0] and "--temperature-column" in err[0]
    assert cli.main(["thermal", str(path), "--temperature-column", "temp_C", "--out", str(tmp_path / "o"),
                     "--davar-window", "1000", "--no-plot", "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--davar-window" in err[0]
    assert not (tmp_path / "o" / JSON_NAME).exists()


# --------------------------------------------------------------------------- coverage over seeds (not a test)


def coverage(seeds=200, noise=WHITE, first=1000):
    """Pulls (identified - truth) / sigma over seeds: each coefficient about 35 degC of the order-3 fit, the slope
    at 25 degC of the order BIC chose; and the orders chosen 1-5."""
    pulls, orders = {}, []
    true_slope = CUBIC["x"][1] - 20 * CUBIC["x"][2] + 300 * CUBIC["x"][3]
    for seed in range(first, first + seeds):
        _, temperature, gyro = warmup(seed, n=180_000, time_constant=600.0, noise=noise)
        fit = fit_thermal(temperature, {"x": gyro["x"]}, dt=DT)
        a = fit.axes["x"]
        orders.append(a.order)
        p = fit_thermal(temperature, {"x": gyro["x"]}, dt=DT, order=3).axes["x"].polynomial.about(35.0)
        for k in range(4):
            pulls.setdefault(f"c{k}", []).append((p.coefficients[k] - CUBIC["x"][k]) / p.sigmas[k])
        pulls.setdefault("slope_25", []).append((a.slope_25 - true_slope) / a.slope_25_sigma)
    return {k: np.array(v) for k, v in pulls.items()}, np.bincount(orders, minlength=6)[1:]


if __name__ == "__main__" and sys.argv[1:2] == ["coverage"]:
    n_seeds = int(sys.argv[2]) if len(sys.argv) > 2 else 200
    for label, noise in (("white 0.05 deg/s", WHITE),
                         ("white + bias instability 0.002 deg/s",
                          GyroNoise(angle_random_walk=0.05 * math.sqrt(DT), bias_instability=0.002)),
                         ("white + rate random walk 2e-4 deg/s/sqrt(s)",
                          GyroNoise(angle_random_walk=0.05 * math.sqrt(DT), rate_random_walk=2e-4))):
        pulls, orders = coverage(n_seeds, noise)
        print(f"{label} ({n_seeds} seeds): " + "; ".join(
            f"{k} rms {math.sqrt(np.mean(v ** 2)):.2f}, within 1 {np.mean(np.abs(v) <= 1):.2f}, "
            f"within 2 {np.mean(np.abs(v) <= 2):.2f}" for k, v in pulls.items())
            + f"; orders chosen 1-5: {orders.tolist()}", flush=True)

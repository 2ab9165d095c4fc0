"""gyrolab.simulate and the experiments' conditions: closed forms and seeded recovery.

The noise model's normalisation is checked three ways: the exact expected Allan
variance of the generator's spectrum (no randomness), simulated records against
the IEEE Std 952 closed forms with allantools as the Allan estimator, and the
recovery of N, B, K by gyrolab.allan's NNLS fit.
"""

from __future__ import annotations

import math

import allantools
import numpy as np
import pytest
import scipy.signal
import scipy.special

from gyrolab import experiments
from gyrolab.allan import allan_deviation, fit_noise_terms
from gyrolab.errors import GyrolabError, InputError
from gyrolab.gmm import octave_avar
from gyrolab.model import ADXL345, MPU3050_THERMOMETER
from gyrolab.model import MPU3050
from gyrolab.noise_models import LineShape, mean_avar
from gyrolab.simulate import (
    ALGORITHM_VERSION,
    DATASHEET_TO_BASE,
    AccelNoise,
    GyroNoise,
    _flicker_psd,
    _hurwitz_zeta3,
    bias_step,
    damped_oscillator,
    drifting_line,
    first_order_lowpass,
    gauss_markov,
    simulate_log,
    simulate_noise,
)

# The project's assumed MPU-3050 noise (data/README.md), datasheet units.
N_DS, B_DS, K_DS = 0.6, 20.0, 50.0
N, B, K = N_DS / 60.0, B_DS / 3600.0, K_DS / 216000.0  # deg/sqrt(s), deg/s, deg/s/sqrt(s)
PLATEAU = math.sqrt(2.0 * math.log(2.0) / math.pi)  # 0.6643: sigma_B / B (IEEE Std 952 C.1.3)


def _oadev(x, dt, taus):
    taus_out, dev, _, _ = allantools.oadev(x, rate=1.0 / dt, data_type="freq", taus=list(taus))
    assert np.allclose(taus_out, taus)
    return dev


def _rel_sigma(alpha, m, n):
    """1-sigma relative error of an overlapping Allan deviation (chi-square, Greenhall's edf)."""
    edf = allantools.edf_greenhall(alpha=alpha, d=2, m=m, N=n + 1, overlapping=True, modified=False)
    return 1.0 / math.sqrt(2.0 * edf)


def _expected_avar(psd, freq, dt, m, length):
    """Exact E[overlapping AVAR] of a stationary sequence with two-sided PSD `psd` on rfft bins."""
    tau = m * dt
    weight = np.full(freq.size, 2.0)  # +f and -f bins
    if length % 2 == 0:
        weight[-1] = 1.0  # the Nyquist bin exists once
    power = psd * weight / (length * dt)
    transfer = 4.0 * np.sin(np.pi * freq * tau) ** 4 / (m**2 * np.sin(np.pi * freq * dt) ** 2)
    return 0.5 * float(np.sum(power * transfer))


# ------------------------------------------------------------------- units


def test_datasheet_to_base_units_match_the_allan_module():
    from gyrolab.allan import convert_term

    noise = GyroNoise.from_datasheet(N_DS, B_DS, K_DS)
    # independent conversions: 1 h = 3600 s
    assert noise.angle_random_walk == pytest.approx(0.01, rel=1e-15)
    assert noise.bias_instability == pytest.approx(20.0 / 3600.0, rel=1e-15)
    assert noise.rate_random_walk == pytest.approx(50.0 / 3600.0**1.5, rel=1e-15)
    for symbol, name, ds in (("N", "angle_random_walk", N_DS), ("B", "bias_instability", B_DS),
                             ("K", "rate_random_walk", K_DS)):
        back, _ = convert_term(symbol, getattr(noise, name), "datasheet")
        assert back == pytest.approx(ds, rel=1e-12)  # float round trip only
        assert noise.datasheet[name] == back
    assert set(DATASHEET_TO_BASE) == {"angle_random_walk", "bias_instability", "rate_random_walk"}


def test_gyro_noise_speaks_base_units_like_the_fit():
    # MPU-3000/3050 datasheet: 0.01 (deg/s)/sqrt(Hz) = 0.01 deg/sqrt(s) = 0.6 deg/sqrt(h);
    # GyroNoise holds base units, as NoiseFit's properties do (the glossary of gyrolab)
    assert GyroNoise(angle_random_walk=0.01).datasheet["angle_random_walk"] == pytest.approx(0.6, rel=1e-14)
    assert GyroNoise.from_datasheet(angle_random_walk=0.6).angle_random_walk == pytest.approx(0.01, rel=1e-15)
    with pytest.raises(TypeError):
        GyroNoise(0.01)  # keyword-only: a call says which coefficient (and so which unit) each number is
    x = simulate_noise(400_000, 0.01, GyroNoise(angle_random_walk=0.01), rng=21)
    fit = fit_noise_terms(allan_deviation(x, 0.01, taus="octave"), terms=("N",))
    # N from the fit in base units, against the GyroNoise's own field: 3 sigma of the fit
    assert abs(fit.angle_random_walk - 0.01) <= 3 * fit.terms["N"].uncertainty


def test_accel_noise_draws_the_same_processes_in_si():
    # AccelNoise is the accelerometer's own type: same draws, m/s^2 out. With the same seed and the
    # same numbers the series equal a GyroNoise's (the maths does not know the unit).
    acc = AccelNoise(velocity_random_walk=0.002, bias_instability=1e-4, acceleration_random_walk=1e-4)
    gyr = GyroNoise(angle_random_walk=0.002, bias_instability=1e-4, rate_random_walk=1e-4)
    np.testing.assert_array_equal(simulate_noise(5000, 0.01, acc, rng=3), simulate_noise(5000, 0.01, gyr, rng=3))
    with pytest.raises(GyrolabError, match=r"velocity_random_walk must be a non-negative.*\[m/s\^2/sqrt\(Hz\)\]"):
        AccelNoise(velocity_random_walk=-1.0)


# ------------------------------------------------------- exact normalisation


def test_hurwitz_zeta_matches_scipy():
    q = np.concatenate([np.geomspace(1e-9, 1.0, 2001), [0.5, 1.0 - 1e-9]])
    # the Euler-Maclaurin tail is stated good to 1e-10 of the sum
    np.testing.assert_allclose(_hurwitz_zeta3(q), scipy.special.zeta(3.0, q), rtol=1e-10)


def test_flicker_spectrum_gives_the_ieee_plateau_at_every_tau():
    # No randomness: the generator's PSD on its FFT grid, pushed through the exact
    # discrete overlapping-Allan transfer function, must give (2 ln 2 / pi) B^2.
    dt, length = 0.1, 2**20
    freq = np.fft.rfftfreq(length, dt)[1:]
    psd = _flicker_psd(freq, dt, B, None)
    for m in (1, 2, 3, 10, 100):
        ratio = math.sqrt(_expected_avar(psd, freq, dt, m, length)) / (PLATEAU * B)
        # exact up to the missing power below 1/(L dt) (~(pi tau / (L dt))^2 < 1e-7) and the
        # 1e-10 zeta tail; a sampled instead of interval-averaged 1/f law is off by 9 % at m = 1
        assert ratio == pytest.approx(1.0, abs=1e-6), m
    # and it is the 1/f law at low frequency
    low = freq < 1e-3
    np.testing.assert_allclose(psd[low] * 2 * np.pi * freq[low] / B**2, 1.0, rtol=1e-5)


def test_flicker_cutoff_follows_ieee_952_closed_form():
    # IEEE Std 952-1997 C.1.3: band-limited flicker (f <= f0) has
    # sigma^2 = 2 B^2 / pi [ln 2 - sin^3 x (sin x + 4 x cos x) / (2 x^2) + Ci(2x) - Ci(4x)], x = pi f0 tau
    dt, length, f0 = 0.1, 2**22, 0.5
    freq = np.fft.rfftfreq(length, dt)[1:]
    psd = _flicker_psd(freq, dt, B, f0)
    assert np.all(psd[freq > f0] == 0)
    for m in (1, 4, 20, 200):
        x = math.pi * f0 * m * dt
        ci2, ci4 = scipy.special.sici(2 * x)[1], scipy.special.sici(4 * x)[1]
        ieee = 2 * B**2 / math.pi * (
            math.log(2) - math.sin(x) ** 3 * (math.sin(x) + 4 * x * math.cos(x)) / (2 * x**2) + ci2 - ci4
        )
        # the bin sum approximates the integral; 2^22 bins leave < 1e-4 relative
        assert _expected_avar(psd, freq, dt, m, length) == pytest.approx(ieee, rel=1e-4), m


# ------------------------------------------------ simulated records, closed forms


def test_white_part_has_per_sample_variance_n2_over_dt():
    dt, n = 0.01, 400_000
    x = simulate_noise(n, dt, GyroNoise.from_datasheet(angle_random_walk=N_DS), rng=11)
    expected = N**2 / dt
    # sample variance of n Gaussian samples: relative std sqrt(2/n) = 0.22 %; 4 sigma
    assert x.var() == pytest.approx(expected, rel=4 * math.sqrt(2 / n))
    # mean and lag-1 correlation of white noise: std 1/sqrt(n) (in sigmas / in rho); 4 sigma
    assert abs(x.mean()) < 4 * math.sqrt(expected / n)
    assert abs(np.corrcoef(x[:-1], x[1:])[0, 1]) < 4 / math.sqrt(n)
    dev = _oadev(x, dt, [1.0, 10.0])
    for tau, d in zip((1.0, 10.0), dev):
        # ARW: sigma(tau) = N / sqrt(tau); 4 sigma of the estimate (alpha = 0, Greenhall edf)
        assert d / (N / math.sqrt(tau)) == pytest.approx(1.0, abs=4 * _rel_sigma(0, round(tau / dt), n))


def test_flicker_part_has_the_allan_plateau():
    dt, n = 0.1, 2**20
    x = simulate_noise(n, dt, GyroNoise.from_datasheet(bias_instability=B_DS), rng=12)
    taus = [0.1, 1.0, 10.0, 100.0]
    for tau, d in zip(taus, _oadev(x, dt, taus)):
        # sigma = 0.664 B at every tau; 4 sigma of the estimate (flicker FM, alpha = -1)
        assert d / (PLATEAU * B) == pytest.approx(1.0, abs=4 * _rel_sigma(-1, round(tau / dt), n)), tau


def test_rate_random_walk_part_has_slope_one_half():
    dt, n = 0.1, 2**20
    x = simulate_noise(n, dt, GyroNoise.from_datasheet(rate_random_walk=K_DS), rng=13)
    taus = np.array([0.1, 1.0, 10.0, 100.0, 1000.0])
    dev = _oadev(x, dt, taus)
    rel = np.array([_rel_sigma(-2, round(t / dt), n) for t in taus])
    for tau, d, r in zip(taus, dev, rel):
        # sigma^2 = K^2 tau / 3 exactly at every tau = m dt (interval averages; a plain
        # running sum would read 22 % high at m = 1); 4 sigma of the estimate (alpha = -2)
        assert d / (K * math.sqrt(tau / 3)) == pytest.approx(1.0, abs=4 * r), tau
    slope = np.polyfit(np.log(taus), np.log(dev), 1)[0]
    # two-decade lever arm per point: slope error <= sqrt(2) max(rel) / ln(10^4) ~ 0.02; 4 sigma
    assert slope == pytest.approx(0.5, abs=4 * math.sqrt(2) * rel.max() / math.log(1e4))


def test_recovery_of_n_b_k_by_the_weighted_fit():
    from gyrolab.allan import allan_deviation, fit_noise_terms

    # 2^20 samples at 0.1 s (29 h): ARW dominates tau < 7 s, B 7-760 s, K 760-52000 s,
    # about two decades each.
    dt, n = 0.1, 2**20
    x = simulate_noise(n, dt, GyroNoise.from_datasheet(N_DS, B_DS, K_DS), rng=2024)
    fit = fit_noise_terms(allan_deviation(x, dt, taus="log"), method="nnls", terms=("N", "B", "K"))
    truth = {"N": N, "B": B, "K": K}
    for symbol, true in truth.items():
        term = fit.terms[symbol]
        assert term.uncertainty is not None and term.uncertainty > 0
        # 5 stated sigma: the stated 1-sigma counts one independent Allan point per octave,
        # and over 40 seeds (this set-up, taus="log") the estimates still scattered with an
        # rms of 1.14 (N), 1.49 (B) and 1.78 (K) stated sigma, unbiased; 5 stated sigma is
        # >= 2.8 actual sigma. A missing sqrt(3) or 0.664 is far outside it.
        assert abs(term.value - true) < 5 * term.uncertainty, (symbol, term.value, true, term.uncertainty)


# ------------------------------------------------------- seeds and draw order


def test_same_seed_same_output_and_generator_accepted():
    noise = GyroNoise.from_datasheet(N_DS, B_DS, K_DS)
    a = simulate_noise(5000, 0.1, noise, rng=7)
    np.testing.assert_array_equal(a, simulate_noise(5000, 0.1, noise, rng=7))
    np.testing.assert_array_equal(a, simulate_noise(5000, 0.1, noise, rng=np.random.default_rng(7)))
    b = simulate_noise(5000, 0.1, noise, rng=8)
    assert not np.allclose(a, b)


def test_components_are_independent_draws_that_add():
    # documented draw order: every component always draws, so switching terms off
    # leaves the others unchanged sample for sample
    full = simulate_noise(3000, 0.1, GyroNoise.from_datasheet(N_DS, B_DS, K_DS), rng=5)
    parts = [simulate_noise(3000, 0.1, nz, rng=5) for nz in
             (GyroNoise.from_datasheet(N_DS, 0, 0), GyroNoise.from_datasheet(0, B_DS, 0),
              GyroNoise.from_datasheet(0, 0, K_DS))]
    # float summation order only
    np.testing.assert_allclose(full, sum(parts), rtol=0, atol=1e-14)
    assert all(np.std(p) > 0 for p in parts)
    assert np.all(simulate_noise(100, 0.1, GyroNoise(), rng=5) == 0)


def test_simulate_log_draws_are_seeded():
    n = 500
    args = (np.zeros((n, 3)), 0.1)
    kw = dict(bias=[1, 2, 3], temperature=np.full(n, 25.0), acceleration=[0, 0, 1],
              noise=GyroNoise.from_datasheet(N_DS, B_DS, K_DS), accel_noise=0.003)
    a = simulate_log(*args, **kw, rng=3).frame
    assert a.equals(simulate_log(*args, **kw, rng=3).frame)
    assert not a.equals(simulate_log(*args, **kw, rng=4).frame)
    assert "gyrolab.simulate/" in ALGORITHM_VERSION


# --------------------------------------------------- the log: drift, counts


def test_log_is_true_rate_plus_eq5_drift_quantised():
    n = 400
    t = np.arange(n) * 0.1
    rate = np.column_stack([10 * np.sin(t), -5 + 0 * t, 0.3 * t])
    temp = 25.0 + 2.0 * np.sin(t / 7)
    acc = np.column_stack([0 * t, np.cos(t), 1 + 0 * t])
    bias = np.array([-3.34, 1.09, -0.50])
    sim = simulate_log(rate, 0.1, bias=bias, temperature=temp, acceleration=acc, noise=GyroNoise(), rng=0)
    # eq. 5 written out: A0 + (t - 25) 0.1 + 0.1 a, with the datasheet constants
    drift = bias + 0.1 * (temp[:, None] - 25.0) + 0.1 * acc
    np.testing.assert_allclose(sim.drift, drift, rtol=0, atol=1e-12)  # float arithmetic only
    expected = np.rint((rate + drift) * 131.0).astype(int)
    for k, col in enumerate(("gx", "gy", "gz")):
        np.testing.assert_array_equal(sim.frame[col].to_numpy(), expected[:, k])
    np.testing.assert_array_equal(sim.frame["az"].to_numpy(), 256)
    np.testing.assert_array_equal(sim.frame["ay"].to_numpy(), np.rint(acc[:, 1] * 256).astype(int))
    # MPU-3050 temperature sensor: raw = (T - 35) * 280 - 13200
    np.testing.assert_array_equal(sim.frame["temp"].to_numpy(), np.rint((temp - 35) * 280 - 13200).astype(int))
    np.testing.assert_array_equal(sim.frame["t_us"].to_numpy(), np.arange(n) * 100_000)
    assert list(sim.frame.columns) == ["t_us", "gx", "gy", "gz", "ax", "ay", "az", "temp"]


def test_counts_round_to_nearest_and_saturate():
    lsb = 1.0 / 131.0
    rates = np.array([[7 * lsb + 0.3 * lsb, -7 * lsb - 0.3 * lsb, 7 * lsb + 0.6 * lsb],
                      [300.0, -300.0, 0.0],
                      [1e6, -1e6, 250.0]])
    acc = np.array([[0.0, 0.0, 0.0], [20.0, -20.0, 15.99], [0.0, 0.0, 0.0]])
    sim = simulate_log(rates, 0.1, bias=[0, 0, 0], temperature=[25.0, 25.0, 25.0], acceleration=acc,
                       noise=GyroNoise(), rng=0)
    f = sim.frame
    assert (f.gx[0], f.gy[0], f.gz[0]) == (7, -7, 8)  # nearest count
    assert (f.gx[1], f.gy[1]) == (32767, -32768)  # int16 saturation
    assert f.gz[1] == round(0.1 * 15.99 * 131)  # the g-sensitivity term alone: 209 counts
    assert (f.gx[2], f.gy[2], f.gz[2]) == (32767, -32768, 32750)  # 250 deg/s * 131 fits in int16
    assert (f.ax[1], f.ay[1], f.az[1]) == (4095, -4096, 4093)  # ADXL345 +-16 g, 13 bits
    assert f.temp[0] == -16000  # 25 degC = 35 + (-16000 + 13200) / 280


def test_per_axis_noise_and_accel_noise():
    n = 20_000
    sim = simulate_log(np.zeros((n, 3)), 0.1, bias=[0, 0, 0], temperature=np.full(n, 25.0),
                       acceleration=[0, 0, 1], noise=[GyroNoise.from_datasheet(0.6), GyroNoise.from_datasheet(1.2),
                              GyroNoise()],
                       accel_noise=[0.01, 0.0, 0.02], rng=1)
    std = sim.noise.std(axis=0)
    # per-sample std N / sqrt(dt); relative std of a sample std 1/sqrt(2n) = 0.5 %; 4 sigma
    np.testing.assert_allclose(std[:2], [0.01 / math.sqrt(0.1), 0.02 / math.sqrt(0.1)], rtol=4 / math.sqrt(2 * n))
    assert std[2] == 0
    acc_std = sim.frame[["ax", "ay", "az"]].to_numpy().std(axis=0) / 256
    # + quantisation (1/256 g)^2/12, at 4 sigma of a sample std
    np.testing.assert_allclose(acc_std[[0, 2]], np.sqrt(np.array([0.01, 0.02]) ** 2 + 1 / 256**2 / 12),
                               rtol=4 / math.sqrt(2 * n))
    assert acc_std[1] == 0


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"true_rate": np.zeros(10)}, InputError, r"true_rate must have shape \(n, 3\)"),
        ({"temperature": np.full(9, 25.0)}, InputError, "temperature has 9 samples but true_rate has 10"),
        ({"temperature": np.r_[np.full(9, 25.0), np.nan]}, InputError, "non-finite"),
        ({"acceleration": np.zeros((10, 2))}, InputError, r"acceleration must have shape \(10, 3\)"),
        ({"bias": [1, 2]}, InputError, "bias must be three finite numbers"),
        ({"dt": 1e-7}, GyrolabError, "not a whole number of microseconds"),
        ({"dt": -0.1}, GyrolabError, "dt must be a positive"),
        ({"noise": 0.6}, GyrolabError, "noise must be a GyroNoise"),
        ({"noise": [GyroNoise()] * 2}, GyrolabError, r"three \(x, y, z\), got 2"),
        ({"noise": AccelNoise(velocity_random_walk=0.002)}, GyrolabError, "noise must be a GyroNoise"),
        ({"accel_noise": -1.0}, GyrolabError, "accel_noise"),
    ],
)
def test_simulate_log_rejects_bad_input(kwargs, error, match):
    args = dict(true_rate=np.zeros((10, 3)), dt=0.1, bias=[0, 0, 0], temperature=np.full(10, 25.0),
                acceleration=[0, 0, 1], noise=GyroNoise.from_datasheet(0.6))
    args.update(kwargs)
    with pytest.raises(error, match=match):
        simulate_log(args.pop("true_rate"), args.pop("dt"), **args)


def test_noise_rejects_bad_parameters():
    with pytest.raises(GyrolabError, match="angle_random_walk must be a non-negative"):
        GyroNoise.from_datasheet(angle_random_walk=-1)
    with pytest.raises(GyrolabError, match="above the Nyquist frequency 5 Hz"):
        simulate_noise(10, 0.1, GyroNoise.from_datasheet(bias_instability=1, bias_instability_cutoff=6.0))
    with pytest.raises(GyrolabError, match="positive whole number of samples"):
        simulate_noise(0, 0.1, GyroNoise())


# -------------------------------------------------------- experiment conditions


def test_static_conditions():
    params = experiments.load_params("static_short")
    prof = experiments.profiles(params)
    assert prof.time.size == 1000 and prof.time[-1] == pytest.approx(99.9)
    assert np.all(prof.true_rate == 0) and prof.commanded_rate is None
    np.testing.assert_array_equal(prof.acceleration, np.tile([0.0, 0.0, 1.0], (1000, 1)))  # z up, level
    # +-0.05 degC with a 6 h period: 25 + 0.05 sin(2 pi t / 21600)
    long = experiments.profiles(experiments.load_params("static_long"))
    assert long.time.size == 108_000
    assert long.temperature.max() == pytest.approx(25.05, abs=1e-6)  # peak at t = 5400 s, sampled
    assert long.temperature[54_000] == pytest.approx(25.0 + 0.05 * math.sin(math.pi / 2), abs=1e-12)


def test_rate_table_conditions():
    params = experiments.load_params("ratetable")
    prof = experiments.profiles(params)
    t = prof.time
    assert t.size == 2000
    # 0 -> 60 deg/s in 100 s (0.6 deg/s^2), then 60 deg/s: 1000 samples each (the paper's)
    np.testing.assert_allclose(prof.commanded_rate[:1000], 0.6 * t[:1000], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(prof.commanded_rate[1000:], 60.0)
    np.testing.assert_array_equal(prof.true_rate[:, 0], prof.commanded_rate)
    assert np.all(prof.true_rate[:, 1:] == 0)
    # gravity along x (x up); centripetal -omega^2 r / g on y; tangential alpha r / g on z; r = 0.2 m
    omega = math.radians(60.0)
    assert np.all(prof.acceleration[:, 0] == 1.0)
    assert prof.acceleration[-1, 1] == pytest.approx(-(omega**2) * 0.2 / 9.80665, rel=1e-12)
    assert prof.acceleration[500, 2] == pytest.approx(math.radians(0.6) * 0.2 / 9.80665, rel=1e-12)
    assert prof.acceleration[1500, 2] == 0.0
    # self-heating 25 -> 26.5 degC, time constant 120 s
    assert prof.temperature[0] == 25.0
    assert prof.temperature[1200] == pytest.approx(25.0 + 1.5 * (1 - math.exp(-1.0)), rel=1e-12)


def test_experiment_meta_records_every_parameter():
    exp = experiments.simulate_experiment("ratetable")
    prov = exp.meta["provenance"]
    assert prov["generator"] == "gyrolab.simulate" and prov["algorithm_version"] == ALGORITHM_VERSION
    assert prov["seed"] == exp.params["seed"]
    assert prov["parameters"] == experiments.load_params("ratetable")
    assert exp.meta["reference"] is not None and exp.reference is not None
    # the x axis reads true rate + bias + 0.1 * 1 g + the temperature term, on average over the hold
    hold = slice(1000, 2000)
    measured = exp.log.frame["gx"].to_numpy()[hold] / 131.0
    expected = 60.0 - 3.34 + 0.1 + 0.1 * (exp.profiles.temperature[hold] - 25.0)
    # 1000 samples of per-sample std ~0.034 deg/s plus bias drift over 100 s: mean within 0.02 deg/s
    assert np.mean(measured - expected) == pytest.approx(0.0, abs=0.02)


def test_bad_params_are_reported():
    params = experiments.load_params("static_short")
    del params["gyro"]["noise"]["bias_instability_deg_per_h"]
    with pytest.raises(InputError, match="'gyro.noise.bias_instability_deg_per_h'"):
        experiments.simulate_experiment(params)
    params = experiments.load_params("ratetable")
    params["n_samples"] = 1999
    with pytest.raises(InputError, match="ramp \\+ hold = 200 s is 2000 samples"):
        experiments.profiles(params)
    params = experiments.load_params("ratetable")
    params["motion"]["radial_axis"] = "z"
    with pytest.raises(GyrolabError, match="only that geometry is implemented"):
        experiments.profiles(params)
    with pytest.raises(InputError, match="no such parameter file"):
        experiments.load_params("nonesuch")


def test_sensor_constants():
    assert MPU3050.sensitivity == 131.0 and ADXL345.sensitivity == 256.0
    # MPU-3050 datasheet: T = 35 + (raw + 13200) / 280
    assert MPU3050_THERMOMETER.to_celsius(-13200) == 35.0
    assert MPU3050_THERMOMETER.to_celsius(-15720) == pytest.approx(26.0, abs=1e-12)


def test_first_order_filters_equal_scipy_lfilter_bit_for_bit():
    # The low-pass and the Gauss-Markov process run the first-order recursion in a numba kernel
    # instead of scipy.signal.lfilter (whose import costs 0.7 s); the kernel does lfilter's
    # operations in lfilter's order, so the outputs are identical, not merely close.
    rng = np.random.default_rng(7)
    for n, dt, tf in ((1, 0.01, 0.02), (2, 0.001, 1.0), (1000, 0.01, 0.02), (100_001, 0.005, 3.0)):
        x = rng.standard_normal(n) * 10.0 ** rng.uniform(-3, 3)
        phi = math.exp(-dt / tf)
        expected = scipy.signal.lfilter([1.0 - phi], [1.0, -phi], x, zi=[phi * x[0]])[0]
        np.testing.assert_array_equal(first_order_lowpass(x, dt, tf), expected)
        strided = np.repeat(x, 2)[::2]  # a non-contiguous view of the same samples
        np.testing.assert_array_equal(first_order_lowpass(strided, dt, tf), expected)
    n, dt, sigma, tc = 5000, 0.01, 0.3, 2.0
    phi = math.exp(-dt / tc)
    w = np.random.default_rng(3).standard_normal(n + 1)  # gauss_markov's draws for seed 3
    drive = sigma * math.sqrt(-math.expm1(-2.0 * dt / tc)) * w[1:]
    expected = scipy.signal.lfilter([1.0], [1.0, -phi], drive, zi=[phi * sigma * w[0]])[0]
    np.testing.assert_array_equal(gauss_markov(n, dt, sigma, tc, rng=3), expected)



# ----------------------------------------------- spectral lines and a bias step


def test_drifting_line_without_wander_is_a_sinusoid_of_random_phase():
    n, dt, rms, f0 = 20_000, 0.01, 0.3, 12.34
    x = drifting_line(n, dt, rms, f0, rng=5)
    phase0 = 2.0 * math.pi * np.random.default_rng(5).random()  # its first draw
    k = np.arange(n)
    # the direct phase reaches 1.6e4 rad here, whose float64 rounding (~4e-12 rad) bounds the agreement
    np.testing.assert_allclose(x, math.sqrt(2.0) * rms * np.cos(2.0 * math.pi * f0 * dt * k + phase0),
                               rtol=0, atol=1e-10)
    # the wander's draws come after the phase: the same seed starts at the same phase
    assert drifting_line(n, dt, rms, f0, excursion=0.1, correlation_time=5.0, rng=5)[0] == x[0]
    assert drifting_line(n, dt, rms, f0, rng=6)[0] != x[0]


def test_drifting_line_keeps_its_amplitude_and_wanders_by_its_excursion():
    # slow wander (2 pi s T_c = 12.6 >> 1): the spectrum is a Gaussian of rms width s around f0.
    # The record holds 262 correlation times, so the sample rms of the frequency is s within
    # about 1/sqrt(2 * 131) = 6 %; the Hann window's own 0.5-bin spread adds 0.2 % in quadrature.
    n, dt, rms, f0, s, tc = 2**18, 0.01, 0.3, 20.0, 0.2, 10.0
    x = drifting_line(n, dt, rms, f0, excursion=s, correlation_time=tc, rng=1)
    assert np.sqrt(np.mean(x**2)) == pytest.approx(rms, rel=1e-3)  # constant amplitude
    f, p = scipy.signal.welch(x, 1.0 / dt, nperseg=4096)
    centre = np.sum(p * f) / np.sum(p)
    assert centre == pytest.approx(f0, abs=0.05)
    assert np.sqrt(np.sum(p * (f - centre) ** 2) / np.sum(p)) == pytest.approx(s, rel=0.15)


def test_damped_oscillator_has_the_allan_variance_of_the_osc_component():
    # the real part of the complex AR(1) of gyrolab.noise_models' OSC kind: the mean octave Allan
    # variance over seeds within 4 standard errors (of that mean, from the seeds' own spread) of eq. 1
    n, dt, rms, f0, tc, seeds = 2**15, 0.01, 0.5, 7.3, 0.8, 64
    tau = octave_avar(np.zeros(n), dt)[0]
    curves = np.array([octave_avar(damped_oscillator(n, dt, rms, f0, tc, rng=s), dt)[1] for s in range(seeds)])
    expected = mean_avar("OSC", tau, dt, LineShape(f0, tc), rms**2)
    se = curves.std(axis=0, ddof=1) / math.sqrt(seeds)
    assert np.all(np.abs(curves.mean(axis=0) - expected) < 4.0 * se), (curves.mean(axis=0) / expected)


def test_bias_step_closed_form_allan_variance():
    # a step at sample p, at least 2m samples from both ends: the second difference of the cluster sums
    # is a triangle of height m size, so sigma^2 = size^2 (2 m^2 + 1) / (6 m (n - 2m + 1)) exactly
    n, dt, size = 4000, 0.01, -0.7
    x = bias_step(n, dt, 2001 * dt, size)  # 2001 * 0.01 / 0.01 = 2001.0000000000002: still sample 2001
    assert np.all(x[:2001] == 0.0) and np.all(x[2001:] == size)
    m = np.array([1, 2, 5, 64, 500, 1000])
    res = allan_deviation(x, dt, taus=m * dt)
    np.testing.assert_allclose(res.variance, size**2 * (2 * m**2 + 1) / (6 * m * (n - 2 * m + 1)), rtol=1e-9)
    assert np.all(bias_step(10, 0.1, -1.0, 2.0) == 2.0) and np.all(bias_step(10, 0.1, 5.0, 2.0) == 0.0)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: drifting_line(10, 0.01, 1.0, 50.0), "not below the Nyquist frequency 50 Hz"),
        (lambda: drifting_line(10, 0.01, -1.0, 5.0), "rms must be a non-negative"),
        (lambda: drifting_line(10, 0.01, 1.0, 5.0, excursion=-0.1), "excursion must be a non-negative"),
        (lambda: damped_oscillator(10, 0.01, 1.0, 0.0, 1.0), "frequency must be a positive"),
        (lambda: damped_oscillator(10, 0.01, 1.0, 5.0, 0.0), "time_constant must be a positive"),
        (lambda: drifting_line(10, 0.01, 1.0, 5.0, correlation_time=0.0), "correlation_time must be a positive"),
        (lambda: bias_step(10, 0.01, float("nan"), 1.0), "time must be a finite number"),
        (lambda: bias_step(10, 0.01, 1.0, "big"), "size must be a number"),
    ],
)
def test_lines_and_steps_reject_bad_parameters(call, match):
    with pytest.raises(GyrolabError, match=match):
        call()

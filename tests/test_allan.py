"""Tests of gyrolab.allan.allan_deviation: published values, closed forms, allantools, CIs, noise ID, errors."""

from __future__ import annotations

import warnings

import allantools
import numpy as np
import pytest

from gyrolab import _kernels
from gyrolab.allan import (
    NOISE_ID_MIN_POINTS,
    PAPER_TAUS,
    AllanResult,
    GyrolabWarning,
    allan_deviation,
    log_taus,
)
from gyrolab.errors import GyrolabError, InputError


def nist_1000():
    """NIST SP 1065 section 12.3's test set: n_0 = 1234567890, n_{i+1} = 16807 n_i mod 2147483647, n_i / 2147483647.

    The published values are reproduced by n_0..n_999 (the seed included); n_1..n_1000 gives
    ADEV(1) = 0.29234 instead of 0.29223.
    """
    n = np.empty(1000, dtype=np.int64)
    n[0] = 1234567890
    for i in range(1, 1000):
        n[i] = (16807 * n[i - 1]) % 2147483647
    return n / 2147483647.0


def flicker(n, rng, h=1.0, dt=1.0):
    """Flicker (1/f) noise by FFT shaping: one-sided PSD h / f, DC removed."""
    spec = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, dt)
    gain = np.zeros_like(f)
    gain[1:] = np.sqrt(h / f[1:] / (2.0 * dt))
    return np.fft.irfft(spec * gain, n)


# ---------------------------------------------------------------- published values


@pytest.mark.parametrize(
    ("overlapping", "published"),
    [
        (False, ("2.922319e-01", "9.965736e-02", "3.897804e-02")),  # NIST SP 1065 Table 31, ADEV
        (True, ("2.922319e-01", "9.159953e-02", "3.241343e-02")),  # NIST SP 1065 Table 31, overlapping ADEV
    ],
)
def test_nist_sp1065_1000_point_set(overlapping, published):
    res = allan_deviation(nist_1000(), 1.0, taus=[1.0, 10.0, 100.0], overlapping=overlapping)
    # the published values carry 7 significant digits: compare exactly those digits
    assert [f"{v:.6e}" for v in res.deviation] == list(published)
    assert res.tau.tolist() == [1.0, 10.0, 100.0]


# ---------------------------------------------------------------- closed forms


@pytest.mark.parametrize("overlapping", [True, False])
def test_constant_input_gives_zero(overlapping):
    res = allan_deviation(np.full(1000, 0.1), 0.1, taus="octave", overlapping=overlapping)
    # 0.1 is not a binary fraction; what is left after removing the mean is rounding only
    assert np.all(res.deviation < 1e-15)
    assert np.all(res.ci_low <= res.deviation) and np.all(res.ci_high < 1e-14)
    assert np.all(np.isfinite(res.edf)) and np.all(res.edf > 0)


@pytest.mark.parametrize("overlapping", [True, False])
def test_ramp_gives_r_tau_over_sqrt2(overlapping):
    dt, r = 0.1, 0.37  # [s], ramp slope [deg/s^2]
    rate = r * dt * np.arange(1000) + 5.0
    res = allan_deviation(rate, dt, taus="octave", overlapping=overlapping)
    # exact identity for a linear rate; 1e-9 leaves room for rounding of the cumulative sum (~1e-12 seen)
    np.testing.assert_allclose(res.deviation, r * res.tau / np.sqrt(2.0), rtol=1e-9)


@pytest.mark.parametrize("overlapping", [True, False])
def test_white_noise_follows_sigma_sqrt_dt_over_tau(overlapping):
    sigma, dt = 0.05, 0.01  # [deg/s], [s]
    rng = np.random.default_rng(11)
    res = allan_deviation(sigma * rng.standard_normal(200_000), dt, overlapping=overlapping, confidence=0.999)
    truth = sigma * np.sqrt(dt / res.tau)  # N = sigma * sqrt(dt)
    # 99.9 % intervals: a correct CI misses one of these 17 points with probability ~1.7 %
    assert np.all(res.ci_low <= truth) and np.all(truth <= res.ci_high)
    # and the interval is not vacuous: at tau = dt it is within 2 % of the value
    assert res.ci_high[0] / res.ci_low[0] < 1.04


# ---------------------------------------------------------------- allantools


@pytest.fixture(scope="module")
def biased_record():
    """Bias 3 deg/s + white + a little random walk, 20 000 samples at 100 Hz."""
    rng = np.random.default_rng(5)
    n = 20_000
    return 3.0 + 0.5 * rng.standard_normal(n) + np.cumsum(1e-3 * rng.standard_normal(n))


@pytest.mark.parametrize("grid", ["octave", "log", "paper"])
@pytest.mark.parametrize("overlapping", [True, False])
def test_agrees_with_allantools(biased_record, grid, overlapping):
    dt = 0.01
    res = allan_deviation(biased_record, dt, taus=grid, overlapping=overlapping)
    fn = allantools.oadev if overlapping else allantools.adev
    tau, dev, _, n = fn(biased_record, rate=1.0 / dt, data_type="freq", taus=res.tau)
    common = np.isin(res.m, np.round(tau / dt))  # match on m: m * 0.01 and m / 100 can differ in the last bit
    # allantools drops results made of a single difference (its remove_small_ns); we keep them (edf says how few)
    np.testing.assert_array_equal(~common, res.n_terms == 1)
    # allantools integrates the 3 deg/s bias into phase, which costs it ~1e-11; 1e-9 is the brief's bound
    np.testing.assert_allclose(res.deviation[common], dev, rtol=1e-9)
    np.testing.assert_array_equal(res.n_terms[common], n)


def test_log_taus_helper_gives_requested_count():
    taus = log_taus(10**7, 0.01, 100)
    m = np.round(taus / 0.01).astype(int)
    assert m.size == np.unique(m).size >= 100
    assert m[0] == 1 and m[-1] == 10**7 // 2
    assert np.all(np.diff(np.log(m)) > 0)
    # few samples: every cluster size is used
    np.testing.assert_array_equal(np.round(log_taus(40, 1.0, 100)), np.arange(1, 21))


def test_log_grid_density():
    res = allan_deviation(np.random.default_rng(0).standard_normal(100_000), 1.0, taus="log", per_decade=10)
    decades = np.log10(res.m[-1])
    # unique integers, roughly per_decade per decade (fewer at m < 10 where integers collide)
    assert 0.7 * 10 * decades <= res.m.size <= 10 * decades + 2
    assert np.all(np.diff(res.m) > 0)


def test_paper_taus_at_paper_rate():
    rng = np.random.default_rng(2)
    res = allan_deviation(rng.standard_normal(1000), 0.1, taus="paper", overlapping=False)
    # 1000 samples at 0.1 s: tau = 50 s leaves 2 clusters, one difference (METHOD.md section 5)
    np.testing.assert_allclose(res.tau, PAPER_TAUS)
    assert res.n_terms[-1] == 1 and res.n_terms[0] == 999


# ---------------------------------------------------------------- confidence intervals


@pytest.mark.parametrize("overlapping", [True, False])
def test_ci_coverage_on_white_noise(overlapping):
    reps, n, ms = 200, 2048, np.array([1, 4, 16, 64])
    rng = np.random.default_rng(1234)
    covered = np.zeros(ms.size)
    for _ in range(reps):
        res = allan_deviation(rng.standard_normal(n), 1.0, taus=ms.astype(float), overlapping=overlapping)
        truth = 1.0 / np.sqrt(ms)  # white noise of unit variance: sigma^2(m) = 1/m exactly
        covered += (res.ci_low <= truth) & (truth <= res.ci_high)
    frac = covered / reps
    # binomial sd of one fraction: sqrt(0.683 * 0.317 / 200) = 0.033; allow 4 sd per tau
    assert np.all(np.abs(frac - 0.683) < 4 * 0.033), frac
    # pooled over the 4 taus (800 trials, sd 0.0165), allow 3.5 sd
    assert abs(frac.mean() - 0.683) < 3.5 * 0.0165, frac


def test_edf_matches_allantools_greenhall(biased_record):
    for overlapping in (True, False):
        res = allan_deviation(biased_record, 0.01, overlapping=overlapping)
        n = biased_record.size
        for m, a, edf, src in zip(res.m, res.alpha, res.edf, res.alpha_source):
            ref = allantools.edf_greenhall(alpha=int(a), d=2, m=int(m), N=n + 1, overlapping=overlapping, modified=False)
            # same formula, same inputs: only float rounding separates them
            assert edf == pytest.approx(ref, rel=1e-12), (m, a, src)


def test_ci_bounds_match_allantools_confidence_interval(biased_record):
    res = allan_deviation(biased_record, 0.01, confidence=0.9)
    for dev, edf, lo, hi in zip(res.deviation, res.edf, res.ci_low, res.ci_high):
        ref_lo, ref_hi = allantools.confidence_interval(dev, edf, ci=0.9)
        # chi2.isf vs 1 - cdf quantile: equal to rounding
        assert (lo, hi) == pytest.approx((ref_lo, ref_hi), rel=1e-10)


# ---------------------------------------------------------------- noise identification


def _cumsum(y):
    S = np.empty(y.size + 1)
    _kernels.centred_cumsum(y, float(np.mean(y)), S)
    return S


@pytest.mark.parametrize("kind", ["white", "walk", "flicker", "white_angle"])
def test_noise_id_kernel_matches_allantools(kind):
    rng = np.random.default_rng(8)
    n = 3000
    y = {
        "white": rng.standard_normal(n),
        "walk": np.cumsum(rng.standard_normal(n)),
        "flicker": flicker(n, rng),
        "white_angle": np.diff(rng.standard_normal(n + 1)),
    }[kind]
    ms = np.array([1, 2, 3, 5, 8, 13, 21, 34, 55, 89], dtype=np.int64)
    rho, d = _kernels.lag1_noise_id(_cumsum(y), ms, NOISE_ID_MIN_POINTS, 2)
    for m, r, dd in zip(ms, rho, d):
        alpha_int, _, ref_d, ref_rho = allantools.autocorr_noise_id(y, int(m), data_type="freq")
        assert dd == ref_d
        # the same sums reorganised into one pass: equal to ~1e-12 (cancellation in the detrend expansion)
        assert r == pytest.approx(ref_rho, abs=1e-9)


@pytest.mark.parametrize(("kind", "alpha"), [("white", 0), ("walk", -2), ("flicker", -1)])
def test_noise_id_picks_the_right_type(kind, alpha):
    rng = np.random.default_rng(21)
    n = 2**17
    y = {"white": rng.standard_normal(n), "walk": np.cumsum(rng.standard_normal(n)), "flicker": flicker(n, rng)}[kind]
    res = allan_deviation(y, 1.0)
    well = (n // res.m) >= 1000  # >= 1000 cluster means: rho has sd < 0.03, far from the 0.25 boundaries
    assert well.sum() >= 7
    assert np.all(res.alpha[well] == alpha), res.alpha
    acf = np.array([s == "acf" for s in res.alpha_source])
    # every tau that could be identified was, and most of them correctly (few points at the long end)
    np.testing.assert_array_equal(acf, n // res.m >= NOISE_ID_MIN_POINTS)
    assert np.mean(res.alpha[acf] == alpha) >= 0.75


def test_noise_id_fallbacks():
    rng = np.random.default_rng(4)
    res = allan_deviation(rng.standard_normal(4096), 0.01)
    short = 4096 // res.m < NOISE_ID_MIN_POINTS
    assert short.any()
    last_identified = np.flatnonzero(~short)[-1]
    for k in np.flatnonzero(short):
        assert res.alpha_source[k] == "nearest"
        assert res.alpha[k] == res.alpha[last_identified]
    # a record too short for any identification falls back to the curve's slope (white: mu = -1 -> alpha 0)
    tiny = allan_deviation(rng.standard_normal(25), 1.0)
    assert set(tiny.alpha_source) <= {"slope"}
    assert np.all(np.abs(tiny.alpha) <= 2)


def test_white_angle_noise_uses_fallback_edf_without_crashing():
    # white angle noise (alpha = 2) out to m = n/2, where Greenhall's case 4 has no formula
    rng = np.random.default_rng(6)
    y = np.diff(rng.standard_normal(2049))
    for overlapping in (True, False):
        res = allan_deviation(y, 1.0, overlapping=overlapping)
        acf = np.array([s == "acf" for s in res.alpha_source])
        assert np.mean(res.alpha[acf] == 2) >= 0.75
        assert np.all(np.isfinite(res.edf)) and np.all(res.edf > 0)
        assert np.all(res.ci_low <= res.deviation) and np.all(res.deviation <= res.ci_high)


@pytest.mark.parametrize("overlapping", [True, False])
def test_fallback_edf_where_greenhall_has_no_case(overlapping, capsys):
    from gyrolab.allan.edf import edfs

    n = 2048
    ms = np.array([1, 512, 700, 1024], dtype=np.int64)
    n_terms = (n - 2 * ms + 1) if overlapping else (n // ms - 1)
    edf = edfs(np.full(4, 2), ms, n, overlapping, n_terms)
    big_n = n + 1.0
    simple = (big_n + 1) * (big_n - 2 * ms) / (2 * (big_n - ms))  # NIST SP 1065 Table 5, white PM
    ref1 = allantools.edf_greenhall(alpha=2, d=2, m=1, N=n + 1, overlapping=overlapping, modified=False)
    assert edf[0] == pytest.approx(ref1, rel=1e-12)  # Greenhall has a case here
    with pytest.raises(NotImplementedError):  # ... and none at m = 1024 (2 clusters)
        allantools.edf_greenhall(alpha=2, d=2, m=1024, N=n + 1, overlapping=overlapping, modified=False)
    expected_last = simple[-1] if overlapping else n_terms[-1]
    assert edf[-1] == pytest.approx(expected_last, rel=1e-12)
    assert np.all(edf > 0)


# ---------------------------------------------------------------- result object


def test_result_frame_and_fields():
    rng = np.random.default_rng(3)
    res = allan_deviation(rng.standard_normal(5000), 0.01, taus="octave")
    assert isinstance(res, AllanResult)
    frame = res.to_frame()
    assert list(frame.columns) == ["tau_s", "adev", "adev_lo", "adev_hi", "avar", "edf", "alpha", "n_terms"]
    assert len(frame) == len(res) == res.tau.size == 12  # m = 1 .. 2048 <= 5000 / 2
    np.testing.assert_allclose(frame.avar, frame.adev**2)
    np.testing.assert_array_equal(res.n_terms, 5000 - 2 * res.m + 1)
    assert res.dt == 0.01 and res.n_samples == 5000 and res.overlapping and res.confidence == 0.683
    assert np.all(res.ci_low < res.deviation) and np.all(res.deviation < res.ci_high)
    with pytest.raises(ValueError):
        res.deviation[0] = 1.0  # read-only arrays: a frozen result stays frozen


def test_warmup_call_is_valid():
    rng = np.random.default_rng(0)
    res = allan_deviation(rng.standard_normal(4096), 0.01, taus="octave")
    assert len(res) == 12


# ---------------------------------------------------------------- warnings and errors


def test_drops_taus_too_long_with_a_warning():
    y = np.random.default_rng(0).standard_normal(1000)
    with pytest.warns(GyrolabWarning, match=r"dropped taus 60, 100 s: .*m <= n/2 = 500.*n\*dt = 1000 \* 0.1 s = 100 s"):
        res = allan_deviation(y, 0.1, taus=[1.0, 50.0, 60.0, 100.0])
    np.testing.assert_allclose(res.tau, [1.0, 50.0])


def test_rounds_taus_with_a_warning_and_merges_duplicates():
    y = np.random.default_rng(0).standard_normal(1000)
    with pytest.warns(GyrolabWarning, match=r"rounded to whole multiples of dt = 0.1 s: 0.25 s -> 0.2 s \(m = 2\)"):
        res = allan_deviation(y, 0.1, taus=[0.2, 0.25, 1.0])
    np.testing.assert_allclose(res.tau, [0.2, 1.0])
    with pytest.warns(GyrolabWarning, match=r"0.01 s -> 0.1 s \(m = 1\)"):
        allan_deviation(y, 0.1, taus=[0.01])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        allan_deviation(y, 0.1, taus=[0.1 * 3, 0.7])  # within 1e-6 of a multiple: no warning


def test_no_tau_left_raises():
    y = np.random.default_rng(0).standard_normal(100)
    with pytest.warns(GyrolabWarning, match="dropped"):
        with pytest.raises(InputError, match=r"no tau is short enough .* longest usable tau is n/2 \* dt = 5 s"):
            allan_deviation(y, 0.1, taus=[10.0, 20.0])


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"rate": []}, InputError, "rate has 0 samples, at least 2"),
        ({"rate": [1.0]}, InputError, "rate has 1 samples, at least 2"),
        ({"rate": [1.0, np.nan, 2.0]}, InputError, "non-finite samples .* first at index 1"),
        ({"rate": [1.0, 2.0, np.inf]}, InputError, "non-finite"),
        ({"rate": np.ones((10, 3))}, InputError, "one-dimensional"),
        ({"dt": 0.0}, GyrolabError, r"dt must be a positive finite number \[s\]"),
        ({"dt": -1.0}, GyrolabError, "dt must be a positive"),
        ({"taus": "decade"}, GyrolabError, "unknown taus 'decade'; choose one of 'paper', 'octave', 'log'"),
        ({"taus": [1.0, -2.0]}, GyrolabError, r"positive finite cluster times \[s\]; got \[-2.0\]"),
        ({"taus": [0.0]}, GyrolabError, "positive finite"),
        ({"taus": []}, GyrolabError, "non-empty"),
        ({"confidence": 1.0}, GyrolabError, r"confidence must be in \(0, 1\)"),
        ({"confidence": 0.0}, GyrolabError, r"confidence must be in \(0, 1\)"),
        ({"overlapping": "yes"}, GyrolabError, "overlapping must be True or False"),
        ({"taus": "log", "per_decade": 0}, GyrolabError, "per_decade must be a positive integer"),
    ],
)
def test_bad_input_is_rejected(kwargs, exc, match):
    args = {"rate": np.random.default_rng(0).standard_normal(100), "dt": 0.1}
    args.update(kwargs)
    with pytest.raises(exc, match=match):
        allan_deviation(**args)

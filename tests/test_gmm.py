"""Tests of the efficient-GMM noise-term estimator (gyrolab.gmm, gyrolab.noise_models) and its simulator parts.

References are independent of the code under test: closed forms (IEEE Std 952 Annex C, the AR(1)
autocovariance summed by brute force), Greenhall & Riley's edf (allantools.edf_greenhall) and Monte Carlo
over explicit seeds, with tolerances from the Monte Carlo's own sampling error. The slow, many-seed
coverage study is validate/coverage.py (make validate); the fast versions here use few seeds and
thresholds justified by binomial arithmetic.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from allantools import edf_greenhall
from scipy.linalg import toeplitz

from gyrolab import noise_models as nm
from gyrolab.allan import GyrolabWarning, NoiseFit, allan_deviation, fit_noise_terms
from gyrolab.errors import GyrolabError, InputError
from gyrolab.gmm import fit_gmm, octave_avar
from gyrolab.simulate import (
    GyroNoise,
    first_order_lowpass,
    gauss_markov,
    round_to_lsb,
    simulate_noise,
    simulate_sensor,
)

DT = 0.01
LN2_PI = 2.0 * math.log(2.0) / math.pi


def oavar(y, ms):
    """Overlapping Allan variance straight from its definition (NIST SP 1065 eq. 11), numpy only."""
    out = []
    for m in ms:
        c = np.cumsum(np.concatenate(([0.0], y)))
        d = c[2 * m:] - 2.0 * c[m:-m] + c[:-2 * m]
        out.append(np.mean(d**2) / (2.0 * m * m))
    return np.array(out)


# ---------------------------------------------------------------- mean Allan variance (eq. 1)


@pytest.mark.parametrize("kind,tc", [("GM", 0.37), ("GM", 40.0), ("LP", 0.013)])
def test_mean_avar_of_ar1_equals_the_brute_force_quadratic_form(kind, tc):
    # reference: E[avar(m)] = h^T R h / (2 m^2) with R the Toeplitz autocovariance a phi^|k| of 2m samples
    # and h = (-1 x m, +1 x m): no closed form of ours involved
    phi = math.exp(-DT / tc)
    a = 0.7 if kind == "GM" else 0.7 * (1 - phi) / ((1 + phi) * DT)  # LP's coefficient is N_f^2
    ms = np.array([1, 2, 3, 8, 50, 300])
    got = nm.mean_avar(kind, ms * DT, DT, tc, 0.7)
    for m, g in zip(ms, got):
        R = a * toeplitz(phi ** np.arange(2 * m))
        h = np.concatenate((-np.ones(m), np.ones(m)))
        assert g == pytest.approx(h @ R @ h / (2.0 * m * m), rel=1e-9), m  # rounding only


def test_mean_avar_power_laws_are_ieee_952():
    tau = np.array([0.01, 0.3, 7.0])
    assert nm.mean_avar("N", tau, DT, a=4.0) == pytest.approx(4.0 / tau)
    assert nm.mean_avar("K", tau, DT, a=4.0) == pytest.approx(4.0 * tau / 3.0)
    assert nm.mean_avar("B", tau, DT, a=4.0) == pytest.approx(np.full(3, 4.0 * LN2_PI))
    assert nm.mean_avar("Q", tau, DT, a=4.0) == pytest.approx(12.0 / tau**2)
    # the generalised covariances reproduce the same means through eq. 1 (h^2 ln h for flicker, |h|^3/12 for K)
    for kind in ("N", "B", "K"):
        g = lambda h: nm.generalised_covariance(kind, 4.0, h, DT)  # noqa: E731
        via_g = (6 * g(0 * tau) - 8 * g(tau) + 2 * g(2 * tau)) / (2 * tau**2)
        assert via_g == pytest.approx(nm.mean_avar(kind, tau, DT, a=4.0), rel=1e-10), kind


def test_long_correlation_time_loses_no_precision():
    # tc / dt = 1e7: the naive V(n) formula cancels catastrophically. For tau << tc an AR(1) is a random walk
    # with step variance a (1 - phi^2) ~ 2 a dt / tc, whose discrete Allan variance is q^2 (2 m^2 + 1) / (6 m)
    # (K^2 tau / 3 plus the sampling term); corrections are O(tau / tc) = 1e-5
    ms = np.array([1, 10, 100])
    tc = 1e5
    got = nm.mean_avar("GM", ms * DT, DT, tc, 1.0)
    ref = (2.0 * DT / tc) * (2.0 * ms**2 + 1.0) / (6.0 * ms)
    np.testing.assert_allclose(got, ref, rtol=1e-4)


# ---------------------------------------------------------------- covariance (eq. 2)


def test_covariance_white_m1_closed_form():
    # white noise, m = 1: z_i = (y_{i+1} - y_i)/sqrt2 has var s^2 and lag-1 correlation -1/2, so
    # Var(mean of T z^2) = (2 T + 2 (T - 1) / 4 * 2) s^4 / T^2 = (3 T - 1) s^4 / T^2 exactly
    n = 1000
    s2 = 0.3
    C = nm.avar_covariance([("N", s2 * DT, None)], np.array([1]), n, DT)
    T = n - 1
    assert C[0, 0] == pytest.approx((3 * T - 1) * s2**2 / T**2, rel=1e-12)


@pytest.mark.parametrize("kind,alpha", [("N", 0), ("B", -1), ("K", -2)])
def test_covariance_diagonal_matches_greenhall_edf(kind, alpha):
    # Greenhall & Riley's edf is built on continuous-time noise, so it is exact only once the cluster spans
    # many samples: from m = 64 on the two agree to 0.5 % (white and RW: 0.05 %; flicker 0.5 %, the
    # quadrature and Greenhall's own approximation of the flicker sw function)
    n = 20000
    ms = 2 ** np.arange(6, 13)
    C = nm.avar_covariance([(kind, 1.0, None)], ms, n, DT)
    edf = 2.0 * nm.mean_avar(kind, ms * DT, DT) ** 2 / np.diag(C)
    ref = np.array([edf_greenhall(alpha=alpha, d=2, m=int(m), N=n + 1, overlapping=True, modified=False) for m in ms])
    np.testing.assert_allclose(edf, ref, rtol=5e-3)


def test_quadrature_agrees_with_the_exact_lag_sum(monkeypatch):
    comps = [("N", 1e-4, None), ("B", 9e-6, None), ("K", 2.5e-7, None), ("GM", 1e-5, 3.0), ("LP", 1e-4, 0.02)]
    ms = 2 ** np.arange(0, 12)
    fast = nm.avar_covariance(comps, ms, 2**14, DT)
    monkeypatch.setattr(nm, "EXACT_LAGS", 10**9)
    exact = nm.avar_covariance(comps, ms, 2**14, DT)
    scale = np.sqrt(np.outer(np.diag(exact), np.diag(exact)))
    assert np.max(np.abs(fast - exact) / scale) < 1e-3  # measured 6e-5: sum-vs-integral error near the kinks


def test_covariance_equals_the_gaussian_quadratic_form_whatever_the_caches_hold():
    # reference: for Gaussian y with covariance R, Cov(y^T A y, y^T B y) = 2 tr(A R B R) (Isserlis), with
    # A the overlapping estimator's quadratic form on the rate samples and R the white + AR(1) Toeplitz
    # autocovariance: no node, quadrature or cached contrast of ours involved. n = 300 keeps every pair of
    # cluster sizes in the exactly summed regime; only the long-memory tails are integrated (the tolerance).
    n, ms = 300, np.array([1, 2, 3, 5, 8, 13])
    N, gm, tc_gm, lp, tc_lp = 1e-4, 2e-5, 0.05, 4e-5, 0.02
    comps = [("N", N, None), ("GM", gm, tc_gm), ("LP", lp, tc_lp)]
    lags = np.arange(n)
    phi_lp = math.exp(-DT / tc_lp)
    R = toeplitz(gm * math.exp(-DT / tc_gm) ** lags
                 + lp * (1 - phi_lp) / ((1 + phi_lp) * DT) * phi_lp ** lags)  # LP's coefficient is N_f^2
    R[np.diag_indices(n)] += N / DT

    def form(m):  # sigma^2(m) = y^T A y, from the second differences of the angle (NIST SP 1065 eq. 11)
        T = n - 2 * m + 1
        D = np.zeros((T, n))
        for i in range(T):
            D[i, i:i + m] -= 1.0
            D[i, i + m:i + 2 * m] += 1.0
        return D.T @ D * DT**2 / (2.0 * (m * DT) ** 2 * T)

    forms = [form(int(m)) for m in ms]
    ref = np.array([[2.0 * np.trace(A @ R @ B @ R) for B in forms] for A in forms])
    scale = np.sqrt(np.outer(np.diag(ref), np.diag(ref)))
    # first the caches filled by other models that share components (other coefficients, another GM) ...
    nm._CONTRAST_CACHE.clear()
    nm.avar_covariance([("N", 3.0, None), ("GM", 0.1, 7.0), ("GM", 0.2, 1.0)], ms, n, DT)
    nm.avar_covariance([("LP", 0.5, tc_lp)], ms, n, DT)
    warm = nm.avar_covariance(comps, ms, n, DT)
    # ... then emptied
    nm._CONTRAST_CACHE.clear()
    cold = nm.avar_covariance(comps, ms, n, DT)
    assert np.max(np.abs(cold - ref) / scale) < 1e-4  # the tails' quadrature; measured 9e-6 (white alone: 4e-16)
    np.testing.assert_array_equal(warm, cold)


def _mc_check(samples, comps, ms, n):
    """Empirical mean, variances and lag-1 correlations of avar_hat vs eqs. 1-2, at 4.5 MC standard errors."""
    R = samples.shape[0]
    C = nm.avar_covariance(comps, ms, n, DT)
    mu = sum(nm.mean_avar(k, ms * DT, DT, tc, a) for k, a, tc in comps)
    sd = np.sqrt(np.diag(C))
    # means: standard error sd / sqrt(R)
    assert np.all(np.abs(samples.mean(0) - mu) < 4.5 * sd / math.sqrt(R)), (samples.mean(0) / mu)
    # variances: se of a sample variance from the sample's own 4th central moment
    dev = samples - samples.mean(0)
    var = np.mean(dev**2, axis=0)
    se_var = np.sqrt((np.mean(dev**4, axis=0) - var**2) / R)
    assert np.all(np.abs(var - sd**2) < 4.5 * se_var), var / sd**2
    # lag-1 correlations: se ~ (1 - rho^2) / sqrt(R) (Fisher), doubled for the skewed chi-square-like data
    emp = np.corrcoef(samples.T)
    rho = C / np.outer(sd, sd)
    for i in range(ms.size - 1):
        se = 2.0 * (1 - rho[i, i + 1] ** 2) / math.sqrt(R)
        assert abs(emp[i, i + 1] - rho[i, i + 1]) < 4.5 * se, (i, emp[i, i + 1], rho[i, i + 1])


def test_covariance_matches_monte_carlo_nbk():
    n = 2**12
    ms = 2 ** np.arange(0, 11)  # up to n/4
    N, B, K = 0.01, 0.003, 0.0005
    rng = np.random.default_rng(20261216)
    samples = np.array([oavar(simulate_noise(n, DT, GyroNoise(angle_random_walk=N, bias_instability=B, rate_random_walk=K), rng), ms) for _ in range(800)])
    _mc_check(samples, [("N", N**2, None), ("B", B**2, None), ("K", K**2, None)], ms, n)


def test_covariance_matches_monte_carlo_lowpass_and_gauss_markov():
    n = 2**12
    ms = 2 ** np.arange(0, 11)
    N, tf, sg, tc = 0.01, 0.02, 0.004, 0.5
    rng = np.random.default_rng(7)
    samples = []
    for _ in range(800):
        white = N / math.sqrt(DT) * rng.standard_normal(n + 400)
        y = first_order_lowpass(white, DT, tf)[400:] + gauss_markov(n, DT, sg, tc, rng)
        samples.append(oavar(y, ms))
    _mc_check(np.array(samples), [("LP", N**2, tf), ("GM", sg**2, tc)], ms, n)


# ---------------------------------------------------------------- simulator additions


def test_simulator_parts_have_their_stated_statistics():
    x = gauss_markov(400_000, DT, 0.5, 0.3, 1)
    # sd of a sample sd of an AR(1) with n_eff ~ n (1 - phi) / (1 + phi) ~ 6.6e3: ~0.9 %; 4 % is > 4 sd
    assert x.std() == pytest.approx(0.5, rel=0.04)
    assert np.corrcoef(x[:-1], x[1:])[0, 1] == pytest.approx(math.exp(-DT / 0.3), abs=3e-3)
    r = round_to_lsb(np.array([0.024, 0.026, -0.074]), 0.05)
    np.testing.assert_allclose(r, [0.0, 0.05, -0.05])
    step = first_order_lowpass(np.r_[np.zeros(5), np.ones(400)], DT, 0.1)
    assert step[5 + 10] == pytest.approx(1 - math.exp(-11 * DT / 0.1), rel=1e-12)  # discrete step response
    a = simulate_sensor(1000, DT, GyroNoise.from_datasheet(angle_random_walk=1.0), lowpass=0.02, lsb=0.05, bumps=[(0.01, 5.0)], rng=3)
    b = simulate_sensor(1000, DT, GyroNoise.from_datasheet(angle_random_walk=1.0), lowpass=0.02, lsb=0.05, bumps=[(0.01, 5.0)], rng=3)
    np.testing.assert_array_equal(a, b)
    assert np.allclose(a / 0.05, np.round(a / 0.05))


# ---------------------------------------------------------------- the estimator


def _terms(fit):
    return {s: fit.terms[s] for s in ("N", "B", "K")}


def test_recovers_ideal_nbk_within_stated_sigma():
    N, B, K = 0.6, 20.0, 50.0  # datasheet units
    y = simulate_noise(2**19, DT, GyroNoise.from_datasheet(angle_random_walk=N, bias_instability=B, rate_random_walk=K), 11)
    fit = fit_noise_terms(allan_deviation(y, DT), method="gmm")
    assert isinstance(fit, NoiseFit) and fit.method == "gmm" and fit.model is not None
    for s, true in (("N", N), ("B", B), ("K", K)):
        value, unc, _ = fit.terms[s].in_units("datasheet")
        # 3.5 stated sigma: validate/coverage.py measures the sigmas as calibrated (2-sigma coverage >= 90 %)
        assert unc is not None and abs(value - true) < 3.5 * unc, (s, value, unc)
    assert fit.p_value > 0.001 and fit.inflation == 1.0
    assert fit.candidates[0].name == fit.model and len(fit.candidates) >= 4
    # the curve: the model's Allan variance reproduces the data's to a few % where they are precise
    tau = np.asarray(fit.tau)
    rel = fit.predict(tau[:8]) / np.sqrt(fit.gmm.avar[:8]) - 1
    assert np.all(np.abs(rel) < 0.03)


def test_lowpass_and_rounding_are_modelled_and_n_is_right():
    # 1 deg/sqrt(h) through a 20 ms low-pass (2 samples), rounded to 0.05 deg/s: the truth of N is the white
    # level sqrt(N^2 + lsb^2 dt / 12)
    y = simulate_sensor(2**19, DT, GyroNoise.from_datasheet(angle_random_walk=1.0, bias_instability=10.0, rate_random_walk=0.0), lowpass=0.02, lsb=0.05, offset=0.37, rng=5)
    fit = fit_noise_terms(octave_avar(y, DT), method="gmm", n_samples=y.size, dt=DT)
    n_true = math.sqrt(1.0 + 0.05**2 * DT / 12 * 3600)
    value, unc, _ = fit.terms["N"].in_units("datasheet")
    assert "LP" in fit.model and fit.lowpass["time_constant"] == pytest.approx(0.02, rel=0.3)
    assert abs(value / n_true - 1) < 0.03  # issue 9's target; the stated sigma here is ~0.2 %
    assert "Q" not in fit.terms or fit.terms["Q"].value == 0.0  # rounding a rate is not angle quantisation
    # the NNLS fit of the same curve misses N by far more (the motivation of issue 9)
    with pytest.warns(GyrolabWarning, match="fits the Allan curve poorly"):
        old = fit_noise_terms(allan_deviation(y, DT), method="nnls", terms=("N", "B", "K"))
    assert abs(old.terms["N"].value * 60 / n_true - 1) > 0.03


def test_upper_limits_lie_above_a_small_true_k():
    # K = 2 deg/h/sqrt(h) on 1.5 h records is far below what they resolve; over 8 seeds each K is either
    # estimated with a sigma or bounded: an upper limit (one-sided 95 %) below the truth happens with
    # probability <= 5 % per seed, so 2 or more misses in 8 has probability < 6 %; we allow 1
    misses = limits = 0
    for seed in range(8):
        y = simulate_noise(2**19, DT, GyroNoise.from_datasheet(angle_random_walk=0.6, bias_instability=20.0, rate_random_walk=2.0), 300 + seed)
        fit = fit_noise_terms(octave_avar(y, DT), method="gmm", n_samples=y.size, dt=DT)
        k = fit.terms["K"]
        if k.upper_limit is not None:
            limits += 1
            misses += k.upper_limit_in("datasheet")[0] < 2.0
            # at the bound (value 0), or present but below 2 sigma (value and sigma kept beside the limit)
            assert (k.value == 0.0 or k.uncertainty is not None) and "upper_limit" in k.note
    assert limits >= 2 and misses <= 1


def test_coverage_of_b_over_seeds_is_calibrated():
    # 12 ideal records: the share with the truth inside 2 stated sigma; with a true 95 % coverage,
    # P(<= 8 of 12) = 0.2 %, so >= 9 fails only if the sigmas are too small; the old fit's sigmas
    # (2-sigma coverage 74-80 %, issue 9) would pass with probability ~35 %, mis-stated sigmas 2x too
    # small (coverage ~68 %) with ~10 %
    inside = 0
    for seed in range(12):
        y = simulate_noise(2**18, DT, GyroNoise.from_datasheet(angle_random_walk=1.0, bias_instability=10.0, rate_random_walk=0.0), 500 + seed)
        fit = fit_noise_terms(octave_avar(y, DT), method="gmm", n_samples=y.size, dt=DT)
        value, unc, _ = fit.terms["B"].in_units("datasheet")
        inside += unc is not None and abs(value - 10.0) <= 2 * unc
    assert inside >= 9


def test_a_clear_bump_is_selected_and_the_selection_weights_are_a_distribution():
    # a Gauss-Markov bump of 0.01 deg/s (36 deg/h), T_c 20 s, over B = 10 deg/h on 2^19 samples (1.5 h): its
    # noncentrality is far above the 9.2 a GM term must buy, so it is selected; T_c within 50 % (its stated
    # sigma here is ~15-25 %)
    noise = GyroNoise.from_datasheet(angle_random_walk=1.0, bias_instability=10.0, rate_random_walk=0.0)
    y = simulate_sensor(2**19, DT, noise, bumps=((0.01, 20.0),), rng=41)
    tau, avar = octave_avar(y, DT)
    g = fit_gmm(tau, avar, y.size, DT)
    assert "GM" in g.model
    gm = [c for c in g.components if c.kind == "GM"][0]
    assert gm.tc == pytest.approx(20.0, rel=0.5) and math.sqrt(gm.coefficient) == pytest.approx(0.01, rel=0.3)
    # the finalists' weights (G5) are a distribution with the selected model on top
    finals = [c for c in g.candidates if c.own_weights]
    assert sum(c.weight for c in finals) == pytest.approx(1.0, rel=1e-12)
    assert finals[0].name == g.model and finals[0].weight == max(c.weight for c in finals)
    assert all(c.weight == 0.0 for c in g.candidates if not c.own_weights)
    # each present term's sigma is the covariance's plus the model variance, which is >= 0
    checked = 0
    for kind in ("N", "B", "K"):
        idx = [k for k, c in enumerate(g.components) if c.kind == kind and (k, "a") in g.free]
        if len(idx) == 1 and not (kind == "N" and "LP" in g.model):
            j = g.free.index((idx[0], "a"))
            a, se = g.coefficient(kind)
            assert se**2 == pytest.approx(g.covariance[j, j] + g.model_variance.get(kind, 0.0), rel=1e-12)
            assert g.model_variance.get(kind, 0.0) >= 0.0
            checked += 1
    assert checked >= 1


@pytest.mark.parametrize("seed", [2, 6, 10])
def test_rounding_does_not_decide_the_finalists(seed):
    # N + B + K records (10 min at 100 Hz) whose third candidate under the common weights is the best with a
    # term at its bound, one penalty above it to 1e-15: without the rule's margin (gyrolab.gmm._TIE) rounding
    # decides whether it is a finalist (these seeds' finalists change when the Allan variances are scaled by
    # 1 +- 1e-13); with it, the same finalists and weights whatever the last bits
    noise = GyroNoise.from_datasheet(angle_random_walk=0.6, bias_instability=20.0, rate_random_walk=50.0)
    y = simulate_sensor(60_000, DT, noise, rng=seed)
    tau, avar = octave_avar(y, DT)
    seen = set()
    for eps in (0.0, 1e-13, -1e-13, 3e-13, -3e-13, 1e-12):
        g = fit_gmm(tau, avar * (1.0 + eps), y.size, DT)
        seen.add(tuple((c.name, round(c.weight, 9)) for c in g.candidates if c.own_weights))
    assert len(seen) == 1


def test_when_the_data_cannot_tell_a_bump_from_flicker_b_carries_the_model_uncertainty():
    # the exact expected octave Allan variance (no noise) of validate/coverage.py's bump set: N 1 deg/sqrt(h),
    # B 10 deg/h, K 20 deg/h/sqrt(h), GM 0.004 deg/s with T_c 20 s, 2^20 samples. Without the GM term the
    # curve is fitted with J ~ 8 (the bump's noncentrality), less than the 9.2 a GM term costs, so the no-GM
    # model is selected with B ~ 15 deg/h; the GM structure (B = 10 exactly) keeps a weight
    # w = 1 / (1 + exp((C_gm - C_sel) / 2)), and B's variance must grow by at least w (a_gm - a_sel)^2
    n = 2**20
    tau = 2.0 ** np.arange(19) * DT
    comps = [("N", (1.0 / 60) ** 2, None), ("B", (10.0 / 3600) ** 2, None), ("K", (20.0 / 3600**1.5) ** 2, None),
             ("GM", 0.004**2, 20.0)]
    avar = sum(nm.mean_avar(k, tau, DT, tc, a) for k, a, tc in comps)
    g = fit_gmm(tau, avar, n, DT, terms=("N", "B", "K", "GM"))
    truth = fit_gmm(tau, avar, n, DT, terms=("N", "B", "K", "GM"), min_gm=1)
    assert "GM" not in g.model and "GM" in truth.model
    assert truth.coefficient("B")[0] == pytest.approx((10.0 / 3600) ** 2, rel=0.02)  # exact data: the truth back
    a_sel, se = g.coefficient("B")
    assert math.sqrt(a_sel) * 3600 == pytest.approx(15.0, rel=0.05)
    w = {c.name: c.weight for c in g.candidates if c.own_weights}
    w_gm = max(v for k, v in w.items() if "GM" in k)
    assert 0.1 < w_gm < 0.5
    assert g.model_variance["B"] >= 0.9 * w_gm * (truth.coefficient("B")[0] - a_sel) ** 2
    # so the stated B, 1.5x the flicker truth, is within ~2 of its (widened) sigmas of it
    assert abs(a_sel - (10.0 / 3600) ** 2) < 2.5 * se


def test_min_gm_fits_the_known_structure_and_is_checked():
    # with min_gm=1 every candidate has the GM term: on a record without one, the GM fit's J can only be lower
    # than or equal to that of the no-GM structure's own fit plus the iteration's tolerance, and the model
    # says which structure was fitted (a GM term that ends at 0 is named as the smaller model)
    y = simulate_noise(2**17, DT, GyroNoise.from_datasheet(angle_random_walk=1.0, bias_instability=10.0,
                                                            rate_random_walk=0.0), 43)
    tau, avar = octave_avar(y, DT)
    g0 = fit_gmm(tau, avar, y.size, DT, terms=("N", "B", "K"), max_gm=0)
    g1 = fit_gmm(tau, avar, y.size, DT, terms=("N", "B", "K", "GM"), min_gm=1)
    assert "GM" not in g0.model
    assert g1.J <= g0.J + 0.5  # nested: the GM fit reaches at least the smaller model's J (weights differ a little)
    assert all("GM" in c.name or c.own_weights for c in g1.candidates)
    with pytest.raises(GyrolabError, match="min_gm"):
        fit_gmm(tau, avar, y.size, DT, min_gm=2, max_gm=1)
    with pytest.raises(GyrolabError, match="needs 'GM'"):
        fit_gmm(tau, avar, y.size, DT, terms=("N", "B"), min_gm=1)


def test_quantised_angle_gets_q_and_rounded_rate_does_not():
    rng = np.random.default_rng(9)
    n = 2**17
    # an angle quantised to q = 0.02 deg, differenced to a rate: white angle noise Q^2 = q^2/12 when the angle
    # sweeps many steps (a constant 1.37 deg/s, 0.0137 deg a sample, incommensurate with q); 3 Q^2 / tau^2 is
    # 4x the white rate's N^2 / tau at tau = dt, a slope of -0.87 between the first two points
    q = 0.02
    angle = np.cumsum(0.05 * math.sqrt(DT) * rng.standard_normal(n + 1) + 1.37 * DT)
    rate = np.diff(np.round(angle / q) * q) / DT
    fit = fit_noise_terms(octave_avar(rate, DT), method="gmm", n_samples=n, dt=DT)
    assert "Q" in fit.model
    # the quantisation error of this record is not exactly white (lag-1 correlation -0.07, which no candidate
    # has; the fit absorbs it partly into LP): Q came out 10 % high; 15 % still fails a Q that is not there
    assert fit.terms["Q"].value == pytest.approx(q / math.sqrt(12), rel=0.15)
    rounded = round_to_lsb(0.3 + 0.05 / math.sqrt(DT) * rng.standard_normal(n), 0.05)
    fit2 = fit_noise_terms(octave_avar(rounded, DT), method="gmm", n_samples=n, dt=DT)
    assert "Q" not in fit2.model


def test_quantisation_too_weak_to_steepen_the_curve_is_still_found():
    # issue 23's case: Q 17.3 arcsec under N 6 deg/sqrt(h) does not make the curve fall faster than tau^-3/4
    # (Q was once tried only then: it came out 0 and N 21 % high); Q is a candidate on every log now, kept
    # where it lowers the criterion, and the same records without quantisation keep Q at 0 (an upper limit)
    n = 2**20
    noise = GyroNoise.from_datasheet(angle_random_walk=6.0, bias_instability=10.0, rate_random_walk=5.0)
    step = 17.3 / 3600 * math.sqrt(12)  # [deg]: Q^2 = step^2 / 12
    for seed in range(3):
        rate = simulate_noise(n, DT, noise, np.random.default_rng(seed))
        angle = np.concatenate(([0.0], np.cumsum(rate) * DT))
        quantised = np.diff(np.round(angle / step) * step) / DT
        fit = fit_noise_terms(octave_avar(quantised, DT), method="gmm", n_samples=n, dt=DT)
        q, q_se, _ = fit.terms["Q"].in_units("datasheet")
        assert "Q" in fit.model and abs(q - 17.3) < 3 * q_se
        assert fit.terms["N"].in_units("datasheet")[0] == pytest.approx(6.0, rel=0.01)
        plain = fit_noise_terms(octave_avar(rate, DT), method="gmm", n_samples=n, dt=DT)
        assert "Q" not in plain.model and plain.terms["Q"].upper_limit is not None


@pytest.mark.parametrize("fs, fc, order, n, seed", [
    (1000.0, 20.0, 2, 2**19, 3),  # issue 23's MPU-6050 with its DLPF: once N+B+K+GM, p = 0, N "not seen"
    (1000.0, 50.0, 2, 2**19, 4),  # once N 0.090 +- 0.12, "not significant"
    (1000.0, 20.0, 1, 2**19, 5),  # a 1st-order (bilinear) filter, which LP's AR(1) is not either
    (100.0, 20.0, 2, 2**18, 6),  # a 2nd-order filter at another rate
])
def test_a_low_pass_of_any_order_is_found_where_the_curve_bends(fs, fc, order, n, seed):
    # white noise (and a little flicker) through a Butterworth low-pass of DC gain 1 (scipy.signal.butter): the
    # low-frequency white level is the simulated N. A 2nd-order filter misfits LP most at its hump, 10-20 samples
    # out; the fit leaves out the taus up to one octave past the first start that passes, and says so
    from scipy.signal import butter, lfilter

    dt = 1.0 / fs
    truth = 0.0949 if fs == 1000.0 else 1.0  # [deg/sqrt(h)]
    y = simulate_noise(n, dt, GyroNoise.from_datasheet(angle_random_walk=truth, bias_instability=1.0), seed)
    b, a = butter(order, fc, fs=fs)
    fit = fit_noise_terms(octave_avar(lfilter(b, a, y), dt), method="gmm", n_samples=n, dt=dt)
    value, unc, _ = fit.terms["N"].in_units("datasheet")
    assert "LP" in fit.model and fit.terms["N"].upper_limit is None  # seen, and significant
    # 3 stated sigmas (about 1 %): validate/sets.py (lp20, lp50) measures the sigma's coverage over seeds
    assert unc is not None and abs(value - truth) < 3.0 * unc and unc < 0.02 * truth, (value, unc)
    assert fit.p_value >= 0.01 and fit.inflation == 1.0
    assert fit.gmm.rolloff.startswith("excluded") and fit.tau_min > dt
    # the rejected full-range fit is a note with its J/dof and what was done
    note = next(n for n in fit.gmm.notes if n.startswith("the J test rejects"))
    assert "J/dof = " in note and "left out of the fit" in note and "bending below the -1/2 line" in note


def test_a_slow_low_pass_widens_the_lp_range_and_is_not_a_gauss_markov_term():
    # 2nd order at 5 Hz and 1 kHz: half the white plateau is reached at ~100 samples, beyond LP's default 10;
    # a Gauss-Markov term with N at 0 once took the whole white noise ("N not seen")
    from scipy.signal import butter, lfilter

    n, dt, truth = 2**20, 1e-3, 0.0949
    y = simulate_noise(n, dt, GyroNoise.from_datasheet(angle_random_walk=truth, bias_instability=1.0), 7)
    b, a = butter(2, 5.0, fs=1000.0)
    fit = fit_noise_terms(octave_avar(lfilter(b, a, y), dt), method="gmm", n_samples=n, dt=dt)
    value, unc, _ = fit.terms["N"].in_units("datasheet")
    assert "LP" in fit.model and "GM" not in fit.model
    assert abs(value - truth) < 3.0 * unc and unc < 0.05 * truth, (value, unc)  # 3 sigma, as above


def test_a_rejected_fit_of_a_quantised_log_is_noted_with_its_j_per_dof_and_what_was_done():
    # issue 23's quantised log (Q 17.3 arcsec under N 6) fitted without Q: the J test rejects N+B+K by far; the
    # note gives the model, J/dof and dof and says which taus were left out; with Q (the default) nothing is
    # rejected and no note is written
    n = 2**18
    noise = GyroNoise.from_datasheet(angle_random_walk=6.0, bias_instability=10.0, rate_random_walk=5.0)
    step = 17.3 / 3600 * math.sqrt(12)  # [deg]: Q^2 = step^2 / 12
    rate = simulate_noise(n, DT, noise, np.random.default_rng(0))
    angle = np.concatenate(([0.0], np.cumsum(rate) * DT))
    curve = octave_avar(np.diff(np.round(angle / step) * step) / DT, DT)
    without = fit_noise_terms(curve, method="gmm", n_samples=n, dt=DT, terms=("N", "B", "K"))
    (note,) = without.gmm.notes
    dof = int(note.split(" dof")[0].split(" on ")[-1])
    j_per_dof = float(note.split("J/dof = ")[1].split(" ")[0])
    assert note.startswith("the J test rejects the selected model N+B+K") and "left out of the fit" in note
    assert j_per_dof > 10 and dof >= 10 and without.tau_min > DT  # rejected by far, the short taus dropped
    default = fit_noise_terms(curve, method="gmm", n_samples=n, dt=DT)
    assert "Q" in default.model and default.p_value >= 0.01 and default.gmm.notes == ()


# ---------------------------------------------------------------- API and bad input


def test_arrays_route_and_errors():
    y = simulate_noise(2**14, DT, GyroNoise.from_datasheet(angle_random_walk=1.0, bias_instability=10.0), 1)
    tau, avar = octave_avar(y, DT)
    fit = fit_noise_terms((tau, avar), method="gmm", n_samples=y.size, dt=DT)
    same = fit_noise_terms(allan_deviation(y, DT), method="gmm")
    assert fit.terms["N"].value == pytest.approx(same.terms["N"].value, rel=1e-9)
    frame = fit.to_frame()
    assert "upper_limit" in frame.columns
    with pytest.raises(GyrolabError, match="n_samples"):
        fit_noise_terms((tau, avar), method="gmm")
    with pytest.raises(GyrolabError, match="unknown noise term"):
        fit_noise_terms((tau, avar), method="gmm", n_samples=y.size, dt=DT, terms=("N", "X"))
    with pytest.raises(InputError, match="whole multiples of dt"):
        fit_gmm(tau * 1.001, avar, y.size, DT)
    with pytest.raises(InputError, match="positive and finite"):
        fit_gmm(tau, -avar, y.size, DT)
    with pytest.raises(GyrolabError, match="rolloff"):
        fit_gmm(tau, avar, y.size, DT, rolloff="maybe")


# ---------------------------------------------------------------------------
# gyrolab fit: a published curve, made here by allantools from a simulated record (truth known)


def _allantools_curve(path, x, dt, unit_factor=1.0, digits=17):
    """allantools' overlapping ADEV at octave taus, written as a published curve would be (tau, adev)."""
    import allantools
    import pandas as pd

    taus, adev, _, _ = allantools.oadev(x, rate=1.0 / dt, data_type="freq", taus="octave")
    pd.DataFrame({"tau [s]": taus, "adev": adev * unit_factor}).to_csv(path, index=False,
                                                                      float_format=f"%.{digits}g")
    return taus, adev


def test_fit_command_recovers_the_truth_from_an_allantools_curve(tmp_path):
    import json

    from gyrolab.cli import main

    noise = GyroNoise(angle_random_walk=0.01, bias_instability=0.004, rate_random_walk=2e-4)
    n = 2**20
    x = simulate_noise(n, DT, noise, 31)
    _allantools_curve(tmp_path / "curve.csv", x, DT, digits=6)  # 6 digits, as tools print them
    out = tmp_path / "out"
    assert main(["fit", str(tmp_path / "curve.csv"), "--units", "deg/s", "--samples", str(n),
                 "--sample-rate", "100", "--out", str(out), "-q"]) == 0
    doc = json.loads((out / "terms.json").read_text())
    assert (out / "allan.png").stat().st_size > 0
    assert doc["fit"]["method"] == "gmm" and doc["input"]["samples"] == n
    truth = {"angle_random_walk": 60.0 * 0.01, "bias_instability": 3600.0 * 0.004,
             "rate_random_walk": 60.0 * 3600.0 * 2e-4}  # datasheet units (deg/sqrt(h), deg/h, deg/h/sqrt(h))
    for name, true in truth.items():
        e = doc["terms"][name]
        assert set(e) >= {"value", "uncertainty", "upper_limit", "unit", "datasheet", "si", "base"}
        # calibrated sigmas (make validate: >= 92 % inside 2 sigma); 3 terms at 4 sigma miss with p ~ 2e-4
        assert abs(e["value"] - true) <= 4.0 * e["uncertainty"], (name, e)


def test_a_curve_fits_as_the_record_it_came_from(tmp_path):
    # allantools' curve (printed to 17 digits) and gyrolab's own Allan result of the same record give the
    # same fit: the octave points agree to ~1e-15 (allantools' ADEV, checked in test_allan), so the terms
    # agree far below their uncertainty; and rad/s is the same curve times pi/180.
    from gyrolab.characterize import fit_curve, read_curve

    noise = GyroNoise(angle_random_walk=0.01, bias_instability=0.004, rate_random_walk=2e-4)
    n = 2**18
    x = simulate_noise(n, DT, noise, 32)
    _allantools_curve(tmp_path / "deg.csv", x, DT)
    _allantools_curve(tmp_path / "rad.csv", x, DT, unit_factor=math.pi / 180.0)
    direct = fit_noise_terms(allan_deviation(x, DT, taus="octave"), terms=("Q", "N", "B", "K", "GM"))
    for name, unit in (("deg.csv", "deg/s"), ("rad.csv", "rad/s")):
        curve = fit_curve(*read_curve(tmp_path / name), unit=unit, n_samples=n, sample_rate=100.0)
        assert curve.fit.model == direct.model
        for s in ("N", "B", "K"):
            a, b = curve.fit.terms[s], direct.terms[s]
            assert a.value == pytest.approx(b.value, rel=1e-6, abs=1e-12), s


def test_fit_command_refuses_what_it_cannot_fit(tmp_path, capsys):
    from gyrolab.cli import main

    x = simulate_noise(2**14, DT, GyroNoise(angle_random_walk=0.01), 33)
    _allantools_curve(tmp_path / "curve.csv", x, DT)
    # the wrong sample rate: tau = 0.01 s is 0.7 samples at 70 Hz
    assert main(["fit", str(tmp_path / "curve.csv"), "--units", "deg/s", "--samples", "16384",
                 "--sample-rate", "70", "--out", str(tmp_path / "o")]) == 2
    assert "is not a whole number of samples at 70 Hz" in capsys.readouterr().err
    assert main(["fit", str(tmp_path / "curve.csv"), "--units", "deg/s", "--samples", "16384",
                 "--sample-rate", "100", "--adev-column", "sigma", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "has no column 'sigma' for the adev" in err and "columns: tau [s], adev" in err
    (tmp_path / "bad.csv").write_text("tau,adev\n0.01,0.1\n0.02,x\n0.04,0.05\n0.08,0.03\n")
    assert main(["fit", str(tmp_path / "bad.csv"), "--units", "deg/s", "--samples", "16384",
                 "--sample-rate", "100", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.csv" in err and "column adev" in err and "data row 2 (after the header): 'x'" in err


def test_importing_the_estimators_loads_neither_numba_nor_scipy():
    # numba (0.2 s) and scipy (0.1-0.3 s a submodule) load at the first fit or spectrum, not at import: a
    # notebook or a command that imports gyrolab.gmm for its result types does not pay for them
    code = ("import sys, gyrolab.gmm, gyrolab.lines, gyrolab.noise_models, gyrolab.gmm_results; "
            "print(sorted(m for m in ('numba', 'scipy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"

"""Tests of gyrolab.tuning: noise terms -> Q, R, T_c of the paper's filter, and the Allan minimum.

Oracles: closed forms (IEEE Std 952-1997 Annex C: R = N^2/dt, Q = K^2 dt), a
numerical maximisation of the Gauss-Markov Allan deviation (El-Sheimy, Hou & Niu
2008) and AllanResults constructed by hand, whose minimum is known by inspection.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from gyrolab import GyrolabError
from gyrolab.allan import AllanResult, allan_deviation, fit_noise_terms
from gyrolab.simulate import GyroNoise, simulate_noise
from gyrolab.tuning import (
    MIN_CLUSTERS_AT_MINIMUM,
    Tuning,
    allan_minimum,
    flicker_correlation_time,
    noise_to_qr,
    qr_from_fit,
)

EPS = np.finfo(float).eps
GM_PEAK_TAU = 1.8926178601723587  # argmax of the GM Allan deviation in tau/T_c, checked below


def _result(m, deviation, n_samples, dt=1.0):
    """An AllanResult built by hand: its minimum is known by inspection."""
    m = np.asarray(m)
    dev = np.asarray(deviation, dtype=float)
    k = m.size
    return AllanResult(
        tau=m * dt, m=m, deviation=dev, ci_low=0.9 * dev, ci_high=1.1 * dev, edf=np.full(k, 10.0),
        alpha=np.zeros(k, dtype=int), alpha_source=("default",) * k, n_terms=n_samples - 2 * m + 1,
        dt=dt, n_samples=n_samples, overlapping=True, confidence=0.683,
    )


# ---------------------------------------------------------------- allan_minimum


def test_allan_minimum_needs_ten_clusters():
    # n = 1000: m <= 100 has >= 10 clusters. The lowest point overall is at m = 400 (2 clusters),
    # which the rule must skip; among m <= 100 the lowest is m = 50.
    res = _result([1, 10, 50, 100, 200, 400], [1.0, 0.3, 0.2, 0.25, 0.1, 0.05], n_samples=1000, dt=0.5)
    mn = allan_minimum(res)
    assert MIN_CLUSTERS_AT_MINIMUM == 10
    assert (mn.index, mn.tau, mn.deviation) == (2, 25.0, 0.2)
    assert (mn.ci_low, mn.ci_high) == (0.9 * 0.2, 1.1 * 0.2)
    assert mn.clusters == 20 and mn.tau_searched == 50.0
    # B = min / sqrt(2 ln 2 / pi) (IEEE Std 952 C.1.3); 2 ulp for the order of operations
    assert mn.bias_instability == pytest.approx(0.2 / math.sqrt(2 * math.log(2) / math.pi), rel=2 * EPS)


def test_allan_minimum_of_a_record_too_short_for_ten_clusters_takes_the_first_tau():
    res = _result([2, 4], [0.5, 0.1], n_samples=15)  # 7 and 3 clusters
    mn = allan_minimum(res)
    assert (mn.index, mn.tau, mn.clusters) == (0, 2.0, 7)


def _fit(n, k, b, tau=(0.5, 200.0), gauss_markov=(), lowpass=None):
    """A NoiseFit-shaped namespace: the attributes qr_from_fit reads."""
    terms = {s: SimpleNamespace(value=v, defined=True) for s, v in (("N", n), ("B", b), ("K", k))}
    return SimpleNamespace(angle_random_walk=n, rate_random_walk=k, bias_instability=b, tau=np.array(tau),
                           gauss_markov=gauss_markov, lowpass=lowpass, terms=terms)


def test_flicker_correlation_time_comes_from_the_fitted_terms():
    # tau* minimises N^2/tau + K^2 tau/3: d/dtau = 0 at tau* = sqrt(3) N / K (closed form), T_c = tau*/1.89
    n, k = 0.01, 2e-4
    tau_star = math.sqrt(3.0) * n / k  # 86.6 s, inside the fitted range
    found = minimize_scalar(lambda t: n * n / t + k * k * t / 3.0, bounds=(1.0, 1e4), method="bounded",
                            options={"xatol": 1e-9}).x
    assert found == pytest.approx(tau_star, rel=1e-6)  # independent check of the closed form
    assert flicker_correlation_time(_fit(n, k, 5e-3)) == pytest.approx(tau_star / GM_PEAK_TAU, rel=1e-12)
    # clipped to the fitted taus; without K the flicker floor runs to the longest one
    assert flicker_correlation_time(_fit(n, k, 5e-3, tau=(0.5, 50.0))) == pytest.approx(50.0 / GM_PEAK_TAU)
    assert flicker_correlation_time(_fit(n, 1e-9, 5e-3, tau=(0.5, 50.0))) == pytest.approx(50.0 / GM_PEAK_TAU)
    assert flicker_correlation_time(_fit(n, 0.0, 5e-3)) == pytest.approx(200.0 / GM_PEAK_TAU)
    assert flicker_correlation_time(_fit(n, 10.0, 5e-3)) == pytest.approx(0.5 / GM_PEAK_TAU)


def test_qr_from_fit_ignores_the_noisy_allan_minimum():
    # T_c no longer depends on where the scattered points bottom out (m = 50 or 400 here): the same fit on two
    # curves gives the same tuning.
    res1 = _result([1, 10, 50, 100, 200, 400], [1.0, 0.3, 0.2, 0.25, 0.1, 0.05], n_samples=1000, dt=0.5)
    res2 = _result([1, 10, 50, 100, 200, 400], [1.0, 0.3, 0.25, 0.2, 0.3, 0.4], n_samples=1000, dt=0.5)
    fit = _fit(0.01, 0.0, 5e-3)
    assert qr_from_fit(fit, res1) == qr_from_fit(fit, res2)  # a Tuning compares its numbers, not its curve
    tc = 200.0 / GM_PEAK_TAU
    assert qr_from_fit(fit, res1).correlation_time == pytest.approx(tc, rel=1e-15)
    assert qr_from_fit(fit, res1).source == (
        f"R = N^2/dt, Q = a Gauss-Markov stand-in for B (T_c = {tc:.3g} s from the fitted N and K)")


def test_qr_from_fit_adds_fitted_gauss_markov_terms_as_fitted():
    # Each GM term adds its exact increment variance sigma^2 (1 - exp(-2 dt / T_c)) (first-order GM, discrete)
    dt = 0.01
    gm = ({"sigma": 3e-3, "correlation_time": 40.0},)
    tuning = qr_from_fit(_fit(0.005, 1e-4, 0.0, gauss_markov=gm), _result([1, 2], [1.0, 0.5], 1000, dt))
    assert tuning.q == pytest.approx(1e-4**2 * dt + 3e-3**2 * (1.0 - math.exp(-2.0 * dt / 40.0)), rel=1e-12)
    assert tuning.r == pytest.approx(0.005**2 / dt, rel=2 * EPS)
    assert tuning.correlation_time is None and "T_c = 40 s" in tuning.source
    # a GM term alone gives a Q > 0 (no K, no B)
    alone = qr_from_fit(_fit(0.005, 0.0, 0.0, gauss_markov=gm), _result([1, 2], [1.0, 0.5], 1000, dt))
    assert alone.q == pytest.approx(3e-3**2 * -math.expm1(-2.0 * dt / 40.0), rel=1e-12)


# ------------------------------------------------------------------ qr_from_fit


def test_qr_from_a_fit_without_b_is_the_closed_form_exactly():
    # A seeded N + K record, fitted with N and K only: R = N^2/dt, Q = K^2 dt, no T_c. Exactly:
    # both sides are one correctly rounded product of the same doubles.
    dt = 0.01
    noise = GyroNoise(angle_random_walk=0.01, rate_random_walk=2e-4)
    x = simulate_noise(200_000, dt, noise, rng=8)
    res = allan_deviation(x, dt, taus="log", per_decade=8)
    fit = fit_noise_terms(res, "nnls", terms=("N", "K"))
    assert fit.bias_instability is None and fit.angle_random_walk > 0 and fit.rate_random_walk > 0
    tuning = qr_from_fit(fit, res)
    assert isinstance(tuning, Tuning)
    assert tuning.r == fit.angle_random_walk**2 / dt
    assert tuning.q == fit.rate_random_walk**2 * dt
    assert tuning.correlation_time is None
    assert tuning.source == "R = N^2/dt, Q = K^2 dt"
    # what it was derived from: the fit's terms in base units, the curve and its dt; no log named
    assert tuning.terms == {"N": fit.angle_random_walk, "K": fit.rate_random_walk}
    assert tuning.allan is res and tuning.dt == dt and (tuning.log, tuning.axis) == (None, None)


def test_qr_from_fit_adds_every_term_the_fit_found():
    dt = 0.1
    result = _result([10, 100, 1000, 10000], [0.01, 0.004, 0.003, 0.005], n_samples=100_000, dt=dt)
    fit = _fit(0.01, 2e-4, 5e-3, tau=(1.0, 1000.0))
    tuning = qr_from_fit(fit, result)
    # T_c = tau*/1.89, tau* = sqrt(3) N/K the minimum of the fitted N and K parts (El-Sheimy et al.'s GM peak)
    tc = math.sqrt(3.0) * 0.01 / 2e-4 / GM_PEAK_TAU
    assert tuning.correlation_time == pytest.approx(tc, rel=1e-12)
    q, r = noise_to_qr(0.01, dt, rate_random_walk=2e-4, bias_instability=5e-3, correlation_time=tc)
    assert (tuning.q, tuning.r) == (q, r)
    assert "K^2 dt" in tuning.source and "Gauss-Markov" in tuning.source
    with pytest.raises(GyrolabError, match="no angle random walk"):
        qr_from_fit(_fit(0.0, 2e-4, 0.0), result)


# ------------------------------------------------------------------ noise_to_qr


def test_noise_to_qr_closed_form():
    # N = 0.01 deg/sqrt(s) at dt = 0.1 s: R = N^2 / dt; K = 1e-3 deg/s/sqrt(s): Q = K^2 dt
    q, r = noise_to_qr(0.01, 0.1, rate_random_walk=1e-3)
    assert r == pytest.approx(1e-3, rel=2 * EPS)
    assert q == pytest.approx(1e-7, rel=2 * EPS)


def test_noise_to_qr_bias_instability():
    # Independent derivation of the Gauss-Markov stand-in: maximise the GM Allan
    # deviation (El-Sheimy et al. 2008) numerically, match it to the flicker
    # floor sqrt(2 ln 2 / pi) B (IEEE 952), use the exact GM increment variance.
    def gm_adev(u):  # unit variance, u = tau / T_c
        return math.sqrt((2 * u - 3 + 4 * math.exp(-u) - math.exp(-2 * u)) / u**2)

    opt = minimize_scalar(lambda u: -gm_adev(u), bounds=(0.5, 5), method="bounded", options={"xatol": 1e-10})
    peak = -opt.fun
    assert opt.x == pytest.approx(GM_PEAK_TAU, rel=1e-6)  # the 1.89 of T_c = tau_min / 1.89 (flat maximum)
    b, tc, dt = 0.005, 30.0, 0.1
    sigma = math.sqrt(2 * math.log(2) / math.pi) * b / peak
    q, r = noise_to_qr(0.01, dt, bias_instability=b, correlation_time=tc)
    # the optimiser finds the peak value to ~1e-12 (flat maximum, xatol 1e-10)
    assert q == pytest.approx(sigma**2 * (1 - math.exp(-2 * dt / tc)), rel=1e-9)
    q2, _ = noise_to_qr(0.01, dt, rate_random_walk=1e-3, bias_instability=b, correlation_time=tc)
    assert q2 == pytest.approx(q + 1e-7, rel=1e-12)  # terms add


def test_noise_to_qr_refuses_a_frozen_filter():
    with pytest.raises(GyrolabError, match="q comes out 0.*freeze"):
        noise_to_qr(0.01, 0.1)
    with pytest.raises(GyrolabError, match="correlation_time"):
        noise_to_qr(0.01, 0.1, bias_instability=0.005)
    with pytest.raises(GyrolabError, match="angle_random_walk must be a positive"):
        noise_to_qr(0.0, 0.1, rate_random_walk=1e-3)
    with pytest.raises(GyrolabError, match=r"dt must be a positive.*\[s\]"):
        noise_to_qr(0.01, -1.0, rate_random_walk=1e-3)
    with pytest.raises(GyrolabError, match="rate_random_walk must be a non-negative"):
        noise_to_qr(0.01, 0.1, rate_random_walk=-1.0)

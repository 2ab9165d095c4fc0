"""Tests of gyrolab.kalman, the paper's scalar filter (eqs. 7-12) and its RTS smoother.

Oracles: filterpy's KalmanFilter.batch_filter / rts_smoother, a plain per-step
implementation of eqs. 8-12 as the paper prints them, scipy's discrete algebraic
Riccati solver and frequency response, and closed forms.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from filterpy.kalman import predict as fp_predict
from filterpy.kalman import update as fp_update
from scipy.linalg import solve_discrete_are
from scipy.signal import freqz

from gyrolab import GyrolabError, InputError, _jit
from gyrolab.kalman import (
    equivalent_lowpass,
    kalman_filter,
    predict,
    rts_smoother,
    steady_state,
    update,
)

EPS = np.finfo(float).eps

# ------------------------------------------------------------------ test data

# name: (q/r, r [(deg/s)^2], n, signal, x0 [deg/s] or None, p0 [(deg/s)^2])
CASES = {
    # small q/r: the gain settles after ~15 200 steps, so n > that exercises the
    # settled-gain fast path; a static record at 30 deg/s and the paper's rate table.
    "static-30-q/r=1e-6": (1e-6, 1e-2, 20_000, "static", None, 1.0),
    "table-q/r=1e-6": (1e-6, 1e-2, 20_000, "table", 0.0, 1.0),
    # the report's kind of values, on a ramp
    "ramp-q/r=1e-2": (1e-2, 1e-2, 3_000, "ramp", None, 1.0),
    # q = r: the variance recursion ends in a floating-point 2-cycle
    "static-q/r=1": (1.0, 0.25, 2_000, "static", 25.0, 0.0),
    # large q/r: gain close to 1, filter follows the data
    "ramp-q/r=1e4": (1e4, 1e-2, 2_000, "ramp", None, 1.0),
}


def _signal(kind, n, seed):
    """Seeded rates of magnitude 1-60 deg/s with N(0, 0.5^2) noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)
    if kind == "static":
        true = np.full(n, 30.0)
    elif kind == "ramp":
        true = 1.0 + 59.0 * t / n
    else:  # "table": 0 -> 60 deg/s uniformly over the first half, then constant
        true = np.minimum(60.0 * t / (n // 2), 60.0)
    return true + rng.normal(0.0, 0.5, n)


def _case(name):
    ratio, r, n, kind, x0, p0 = CASES[name]
    y = _signal(kind, n, seed=sorted(CASES).index(name))
    return y, ratio * r, r, x0, p0


@functools.lru_cache(maxsize=None)
def _filterpy(name):
    """filterpy's filter and smoother on a case (cached: it is the slow part)."""
    y, q, r, x0, p0 = _case(name)
    kf = KalmanFilter(dim_x=1, dim_z=1)
    kf.x = np.array([[y[0] if x0 is None else x0]])
    kf.P = np.array([[p0]])
    kf.F = np.eye(1)
    kf.H = np.eye(1)
    kf.Q = np.array([[q]])
    kf.R = np.array([[r]])
    gains = []

    class _GainLog:  # batch_filter calls saver.save() after every update
        def save(self):
            gains.append(kf.K[0, 0])

    mu, cov, _, cov_p = kf.batch_filter(y, saver=_GainLog())
    xs, ps, gs, _ = kf.rts_smoother(mu, cov)
    return {
        "x": mu[:, 0, 0],
        "P": cov[:, 0, 0],
        "Pp": cov_p[:, 0, 0],
        "K": np.array(gains),
        "xs": xs[:, 0, 0],
        "Ps": ps[:, 0, 0],
        "G": gs[:, 0, 0],
    }


def _slow_path(y, q, r, x0, p0):
    """Eqs. 8-12 exactly as the paper prints them, one step at a time."""
    x, p = (y[0] if x0 is None else x0), p0
    out = {key: np.empty(y.size) for key in ("x", "P", "K", "Pp")}
    for i, yi in enumerate(y):
        x_pred = x  # (8), Phi = 1
        p_pred = p + q  # (10)
        k = p_pred / (p_pred + r)  # (11), C = 1
        x = x_pred + k * (yi - x_pred)  # (9)
        p = (1.0 - k) * p_pred  # (12)
        out["x"][i], out["P"][i], out["K"][i], out["Pp"][i] = x, p, k, p_pred
    return out


def _maxabs(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))))


# ------------------------------------------------------- reference implementations

# 1e-12 [deg/s] is the project's bound for agreement. The implementations differ
# only in rounding order (filterpy: Joseph-form covariance, K = P * inv(S); here:
# P = K R, and precomputed gains once they settle); such differences random-walk
# under the filter's damping and were measured at <= 3e-13 deg/s on these cases.
TOL = 1e-12


@pytest.mark.parametrize("name", list(CASES))
def test_filter_matches_filterpy(name):
    y, q, r, x0, p0 = _case(name)
    ref = _filterpy(name)
    res = kalman_filter(y, q, r, x0=x0, p0=p0)
    assert res.settle_index < y.size  # the settled-gain fast path was really taken
    assert _maxabs(res.estimate, ref["x"]) <= TOL
    assert _maxabs(res.variance, ref["P"]) <= TOL
    assert _maxabs(res.prior_variance, ref["Pp"]) <= TOL
    assert _maxabs(res.gain, ref["K"]) <= TOL
    # variances are small numbers, so also relatively: 1e-12 leaves room for the
    # two recursions stopping at neighbouring floating-point fixed points,
    # eps / (2K) = 6e-14 relative at q/r = 1e-6 (measured 3e-14).
    np.testing.assert_allclose(res.variance, ref["P"], rtol=1e-12, atol=0)


@pytest.mark.parametrize("name", list(CASES))
def test_smoother_matches_filterpy(name):
    y, q, r, x0, p0 = _case(name)
    ref = _filterpy(name)
    sm = rts_smoother(y, q, r, x0=x0, p0=p0)
    assert _maxabs(sm.estimate, ref["xs"]) <= TOL
    assert _maxabs(sm.variance, ref["Ps"]) <= TOL
    assert _maxabs(sm.gain, ref["G"]) <= TOL
    # relative, as above; the backward variance recursion contracts by G^2 per
    # step and stops at its own fixed point, measured 2e-13 relative at 1e-6.
    np.testing.assert_allclose(sm.variance, ref["Ps"], rtol=1e-12, atol=0)
    assert sm.gain[-1] == 0.0  # filterpy's convention: no later sample
    assert _maxabs(sm.filtered.estimate, ref["x"]) <= TOL


@pytest.mark.parametrize("n", [1, 2, 5])
@pytest.mark.parametrize("x0, p0", [(None, 1.0), (-3.0, 0.0), (2.0, 50.0)])
def test_short_records_match_filterpy(n, x0, p0):
    y = _signal("ramp", n, seed=n)
    q, r = 1e-4, 1e-2
    kf = KalmanFilter(dim_x=1, dim_z=1)
    kf.x = np.array([[y[0] if x0 is None else x0]])
    kf.P = np.array([[p0]])
    kf.H = np.eye(1)  # filterpy's default H is 0
    kf.Q = np.array([[q]])
    kf.R = np.array([[r]])
    mu, cov, _, _ = kf.batch_filter(y)
    xs, ps, _, _ = kf.rts_smoother(mu, cov)
    sm = rts_smoother(y, q, r, x0=x0, p0=p0)
    # a handful of steps: only last-place rounding can differ (4 ulp of 60)
    assert _maxabs(sm.filtered.estimate, mu[:, 0, 0]) <= 4 * np.spacing(60.0)
    assert _maxabs(sm.estimate, xs[:, 0, 0]) <= 4 * np.spacing(60.0)
    np.testing.assert_allclose(sm.variance, ps[:, 0, 0], rtol=4 * EPS, atol=0)


@pytest.mark.parametrize("name", ["table-q/r=1e-6", "ramp-q/r=1e-2", "ramp-q/r=1e4"])
def test_filter_matches_per_step_equations(name):
    y, q, r, x0, p0 = _case(name)
    slow = _slow_path(y, q, r, x0, p0)
    res = kalman_filter(y, q, r, x0=x0, p0=p0)
    for field, key in (("estimate", "x"), ("variance", "P"), ("gain", "K"), ("prior_variance", "Pp")):
        assert _maxabs(getattr(res, field), slow[key]) <= TOL, field  # TOL: see above


# ------------------------------------------------------- predict / update on floats


@pytest.mark.parametrize("name", list(CASES))
def test_predict_update_loop_reproduces_the_batch_filter(name):
    # A loop of the single steps is the filter written out by hand; it must give
    # kalman_filter's estimates and variances. 1e-14: the steps do the batch
    # path's operations in the same order (F = H = 1 multiply exactly), so only
    # the settled-gain fast path's floating-point 2-cycle can differ, by one ulp
    # of K R at every other sample (<= 1e-17 here) and, through eq. 9, by one
    # ulp of the estimate (<= 7e-15 at 60 deg/s).
    y, q, r, x0, p0 = _case(name)
    res = kalman_filter(y, q, r, x0=x0, p0=p0)
    x, p = (y[0] if x0 is None else x0), p0
    est, var = np.empty(y.size), np.empty(y.size)
    for i, z in enumerate(y.tolist()):
        x, p = predict(x, p, Q=q)
        x, p = update(x, p, z, r)
        est[i], var[i] = x, p
    assert _maxabs(est, res.estimate) <= 1e-14
    assert _maxabs(var, res.variance) <= 1e-14


@pytest.mark.parametrize("x, P, F, Q, z, R, H", [
    (0.0, 1.0, 1.0, 1e-4, 0.3, 1e-2, 1.0),     # the paper's Phi = C = 1
    (30.0, 0.25, 0.9, 0.5, 28.0, 2.0, 1.0),    # a decaying state
    (-3.0, 4.0, 1.0, 0.0, 1.0, 0.5, 2.5),      # a scaled measurement, no process noise
    (5.0, 1e-6, 1.1, 1e-3, 5.2, 1e3, -0.7),    # tiny prior variance, noisy measurement
])
def test_predict_and_update_agree_with_filterpy(x, P, F, Q, z, R, H):
    # filterpy's predict/update are the 1-D reference (given np.float64, as it
    # needs .ndim). Its update evaluates the Joseph form (1-KH)^2 P + K^2 R where
    # gyrolab takes K R / H: equal in exact arithmetic, so 8 ulp of each value.
    xp, pp = predict(x, P, F=F, Q=Q)
    xr, pr = fp_predict(np.float64(x), np.float64(P), F=F, Q=Q)
    assert xp == pytest.approx(float(np.squeeze(xr)), rel=8 * EPS, abs=0)
    assert pp == pytest.approx(float(np.squeeze(pr)), rel=8 * EPS, abs=0)
    xu, pu = update(xp, pp, z, R, H=H)
    xr, pr = fp_update(np.float64(xp), np.float64(pp), z, R, H=H)
    assert xu == pytest.approx(float(np.squeeze(xr)), rel=8 * EPS, abs=0)
    assert pu == pytest.approx(float(np.squeeze(pr)), rel=8 * EPS, abs=0)
    assert isinstance(xu, float) and isinstance(pu, float)


def test_update_without_information_and_bad_steps():
    # H = 0: the measurement says nothing about the state (K = 0)
    assert update(2.0, 3.0, 100.0, 1.0, H=0.0) == (2.0, 3.0)
    with pytest.raises(GyrolabError, match=r"R must be a positive.*\[\(deg/s\)\^2\]"):
        update(0.0, 1.0, 1.0, 0.0)
    with pytest.raises(GyrolabError, match=r"P must be a non-negative"):
        predict(0.0, -1.0)
    with pytest.raises(GyrolabError, match=r"z must be finite"):
        update(0.0, 1.0, math.nan, 1.0)


@pytest.mark.parametrize("q, step_at, n", [(1e-8, 16_000, 30_000), (1e-10, 142_000, 160_000)])
def test_settled_part_equals_stepping_eq9_with_the_same_gains(q, step_at, n):
    # A 60 deg/s step after the gain has settled (at ~15 200 / ~141 700
    # samples): the fast path must reproduce x_n = x_{n-1} + K_n (y_n - x_{n-1})
    # stepped with its own gains. The step's large innovations are where a
    # constant-coefficient IIR (scipy.signal.lfilter with fl(1 - K)) drifted off
    # by 1.2e-12 and 7.9e-12; the fast path must stay within rounding, hence TOL.
    r = 1e-2
    rng = np.random.default_rng(n)
    y = np.where(np.arange(n) < step_at, 0.0, 60.0) + rng.normal(0.0, 0.5, n)
    res = kalman_filter(y, q, r)
    assert res.settle_index < step_at
    x, ref = y[0], np.empty(n)
    for i, (yi, ki) in enumerate(zip(y.tolist(), res.gain.tolist())):
        x = x + ki * (yi - x)
        ref[i] = x
    assert _maxabs(res.estimate, ref) <= TOL


# ------------------------------------------------------------ steady state


@pytest.mark.parametrize("q, r", [(1e-8, 1e-2), (1e-4, 1e-2), (1e-2, 1e-2), (3.0, 0.5), (1e2, 1e-2)])
def test_steady_state_solves_the_riccati_equation(q, r):
    gain, prior, post = steady_state(q, r)
    # scipy's DARE with A = F^T = 1, B = H^T = 1 gives the steady prior variance
    dare = solve_discrete_are(np.eye(1), np.eye(1), np.array([[q]]), np.array([[r]]))[0, 0]
    # 1e-10: solve_discrete_are goes through a generalised eigenproblem
    # (Schur vectors), whose relative accuracy is ~1e-12 .. 1e-10, not eps.
    assert prior == pytest.approx(dare, rel=1e-10)
    assert gain == pytest.approx(prior / (prior + r), rel=2 * EPS)  # eq. 11, one division
    assert post == pytest.approx((1.0 - gain) * prior, rel=1e-12)  # eq. 12; 1 - K cancels for K -> 1


@pytest.mark.parametrize("ratio", [1e-6, 1e-4, 1e-2, 1.0, 1e4])
def test_gain_converges_to_steady_state(ratio):
    r = 1e-2
    q = ratio * r
    n = 20_000
    res = kalman_filter(np.zeros(n), q, r)
    k_ss = steady_state(q, r).gain
    s = res.settle_index
    assert s < n
    assert np.all(res.gain[s:] == res.gain[s])  # settled means constant
    # p0 = 1 > P_ss: the gain falls, up to the one-ulp wobble of a 2-cycle (q/r = 1)
    assert np.all(np.diff(res.gain[: s + 1]) <= np.spacing(res.gain[s]))
    # the recursion stops at its floating-point fixed point, within about
    # eps / (2 K) relative of the true limit (the contraction per step is
    # (1 - K)^2); 10 eps / K leaves a margin of 20.
    assert res.gain[-1] == pytest.approx(k_ss, rel=10 * EPS / k_ss)
    assert res.steady_gain == k_ss
    assert res.variance[-1] == pytest.approx(res.steady_variance, rel=10 * EPS / k_ss)
    # small q/r: K ~ sqrt(q/r) (first order of the closed form)
    if ratio <= 1e-4:
        assert k_ss == pytest.approx(math.sqrt(ratio), rel=2 * math.sqrt(ratio))


@pytest.mark.parametrize("q, r, p0", [(1e-4, 1e-2, 1.0), (1e-6, 1e-2, 1.0), (0.3, 2.0, 0.0)])
def test_first_step(q, r, p0):
    y = np.array([7.5, 8.0, 9.0])
    res = kalman_filter(y, q, r, p0=p0)
    # eqs. 10-11 from P_0 (exact: the same two roundings)
    assert res.prior_variance[0] == p0 + q
    assert res.gain[0] == pytest.approx((p0 + q) / (p0 + q + r), rel=EPS)
    # x0 = None: the first estimate is the first measurement (the paper's K_0 = 1)
    assert res.estimate[0] == y[0]
    assert res.x0 == y[0] and res.p0 == p0 and res.q == q and res.r == r
    res2 = kalman_filter(y, q, r, x0=0.0, p0=p0)
    assert res2.estimate[0] == pytest.approx(res2.gain[0] * y[0], rel=EPS)


def test_constant_input_stays_constant():
    # x + K (c - x) with x = c is exactly c at every step
    for c in (42.0, 59.99, -3.3):
        y = np.full(40_000, c)
        for q in (1e-8, 1e-4, 1e-2):  # q/r = 1e-6 .. 1, fast path from ~15 000 / 15 / 2 steps
            sm = rts_smoother(y, q, 1e-2)
            assert np.all(sm.filtered.estimate == c)
            assert np.all(sm.estimate == c)


def test_variances_do_not_depend_on_the_data():
    q, r = 1e-4, 1e-2
    a = rts_smoother(np.zeros(5000), q, r)
    b = rts_smoother(_signal("table", 5000, seed=9), q, r)
    for field in ("variance", "gain", "prior_variance"):
        assert np.array_equal(getattr(a.filtered, field), getattr(b.filtered, field))
    assert np.array_equal(a.variance, b.variance)
    assert np.array_equal(a.gain, b.gain)


def test_results_are_read_only():
    res = kalman_filter(np.ones(10), 1e-4, 1e-2)
    with pytest.raises(ValueError):
        res.estimate[0] = 0.0


# ----------------------------------------------------- statistics of the filter


def test_filter_and_smoother_errors_match_their_variances():
    # Seeded random walk of increment variance q observed with noise r: the
    # model eq. 7 exactly. The mean squared error of the settled filter should
    # be its steady posterior variance, the smoother's its mean variance.
    q, r, n = 1e-4, 1e-2, 200_000
    rng = np.random.default_rng(20240611)
    truth = 10.0 + np.cumsum(rng.normal(0.0, math.sqrt(q), n))
    y = truth + rng.normal(0.0, math.sqrt(r), n)
    sm = rts_smoother(y, q, r)
    body = slice(1_000, n - 1_000)  # away from both transients
    mse_f = np.mean((sm.filtered.estimate[body] - truth[body]) ** 2)
    mse_s = np.mean((sm.estimate[body] - truth[body]) ** 2)
    # errors are correlated over ~1/K = 10 samples, so ~20 000 independent
    # squares: relative standard error ~ sqrt(2 / 20 000) = 1 %; 5 % is 5 sigma.
    assert mse_f == pytest.approx(sm.filtered.steady_variance, rel=0.05)
    assert mse_s == pytest.approx(np.mean(sm.variance[body]), rel=0.05)
    assert np.mean(sm.variance[body]) < sm.filtered.steady_variance  # smoothing helps


# --------------------------------------------------------- equivalent low-pass


@pytest.mark.parametrize("q, r, dt", [(1e-4, 1e-2, 0.1), (1e-8, 1e-2, 0.01), (0.3, 0.1, 1.0)])
def test_equivalent_lowpass(q, r, dt):
    lp = equivalent_lowpass(q, r, dt)
    k = steady_state(q, r).gain
    assert lp.gain == k
    # impulse response K (1-K)^n decays by 1/e after tau / dt samples
    assert (1.0 - k) ** (lp.time_constant / dt) == pytest.approx(math.exp(-1.0), rel=1e-12)
    # |H|^2 = 1/2 at the cut-off, from scipy's frequency response of K / (1 - (1-K) z^-1)
    _, h = freqz([k], [1.0, -(1.0 - k)], worN=[2 * math.pi * lp.cutoff * dt])
    assert abs(h[0]) ** 2 == pytest.approx(0.5, rel=1e-9)  # freqz evaluates exp(-jw): ~1e-15
    # ramp: the settled filter reads s * ramp_lag low; measured on the filter itself
    s = 0.6  # the paper's rate table, 60 deg/s in 100 s [deg/s^2]
    n = max(20_000, int(40 / k))
    y = s * dt * np.arange(n)
    res = kalman_filter(y, q, r)
    lag_measured = (y[-1] - res.estimate[-1]) / s
    assert lag_measured == pytest.approx(lp.ramp_lag, rel=1e-9)  # settled: exp(-40) left


def test_equivalent_lowpass_without_cutoff():
    # K >= 2 (sqrt 2 - 1): less than 3 dB attenuation up to Nyquist
    lp = equivalent_lowpass(1e4, 1e-2, 0.1)
    assert lp.cutoff == math.inf
    assert lp.ramp_lag > 0.0 and lp.time_constant > 0.0


# ------------------------------------------------------------------ bad input


@pytest.mark.parametrize(
    "measurements, kwargs, error, message",
    [
        ([], {}, InputError, "measurements has 0 samples"),
        ([1.0, np.nan, 2.0], {}, InputError, "1 non-finite samples.*index 1"),
        ([1.0, np.inf], {}, InputError, "non-finite"),
        (np.ones((3, 2)), {}, InputError, "one-dimensional"),
        ([1.0, 2.0], {"q": 0.0}, GyrolabError,
         r"q must be a positive finite number \[\(deg/s\)\^2 per step\]"),
        ([1.0, 2.0], {"q": -1e-4}, GyrolabError, "q must be a positive.*freezes"),
        ([1.0, 2.0], {"r": 0.0}, GyrolabError, r"r must be a positive finite number \[\(deg/s\)\^2\]"),
        ([1.0, 2.0], {"r": np.nan}, GyrolabError, "r must be a positive.*N\\^2 / dt"),
        ([1.0, 2.0], {"p0": -1.0}, GyrolabError, "p0 must be a non-negative"),
        ([1.0, 2.0], {"x0": np.nan}, GyrolabError, "x0 must be finite.*pass None"),
        ([1.0, 2.0], {"x0": "zero"}, GyrolabError, "x0 must be a number"),
    ],
)
@pytest.mark.parametrize("func", [kalman_filter, rts_smoother])
def test_bad_input_raises_with_useful_message(func, measurements, kwargs, error, message):
    args = {"q": 1e-4, "r": 1e-2, **kwargs}
    with pytest.raises(error, match=message):
        func(measurements, **args)


def test_bad_steady_state_arguments():
    with pytest.raises(GyrolabError, match="q must be a positive"):
        steady_state(0.0, 1e-2)
    with pytest.raises(GyrolabError, match=r"dt must be a positive.*\[s\]"):
        equivalent_lowpass(1e-4, 1e-2, 0.0)


@pytest.mark.parametrize("q, r, p0", [(1e-3, 1.0, 1.0), (1e-9, 1.0, 10.0), (0.5, 1e-3, 0.0), (2e-6, 4e-4, 1.0)])
def test_interpreted_and_compiled_filter_agree_bit_for_bit(monkeypatch, q, r, p0):
    # Records under gyrolab._jit.COMPILE_FROM samples run the filter's loops as Python, longer
    # ones compiled: the same IEEE operations, so the two must agree exactly, not within a
    # tolerance (a difference would make a result depend on the record's length class).
    y = np.random.default_rng(11).standard_normal(3000) * 0.05 + 0.2
    runs = {}
    for label, threshold in (("compiled", 1), ("interpreted", 10**12)):
        monkeypatch.setattr(_jit, "COMPILE_FROM", threshold)
        kf = kalman_filter(y, q, r, p0=p0)
        sm = rts_smoother(y, q, r, p0=p0)
        runs[label] = (kf.estimate, kf.variance, kf.gain, kf.settle_index, sm.estimate, sm.variance)
    for a, b in zip(runs["compiled"], runs["interpreted"]):
        np.testing.assert_array_equal(a, b)

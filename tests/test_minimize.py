"""gyrolab._minimize, the GMM's compiled time-constant search, against the code it stands in for.

References: scipy.optimize itself (``minimize(method="Nelder-Mead")``, ``nnls``) on the same inputs, and
the fit's objective written with numpy and scipy (:func:`_numpy_objective`, the oracle: the design
columns from gyrolab.noise_models.mean_avar, whitened by a matrix product, scipy's NNLS on unit-norm
columns); gyrolab.gmm's one-sided 95 % point against scipy.special.ndtri.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.optimize import nnls as scipy_nnls
from scipy.special import ndtri

from gyrolab import _minimize, gmm, noise_models

DT = 0.01  # [s]


def _problem(rng, kinds, n=200_000):
    """A whitened fit problem as gyrolab.gmm builds it: octave cluster times, a model's Allan variances with
    noise, the whitening of that model's exact covariance (eq. 2), the fixed columns whitened."""
    ms = 2 ** np.arange(int(math.log2(n / 4)) + 1)
    prob = gmm._Problem(ms, np.ones(ms.size), n, DT)
    truth = [("N", 1e-4 * math.exp(rng.normal()), None), ("B", 1e-6 * math.exp(rng.normal()), None),
             ("K", 1e-9 * math.exp(rng.normal()), None), ("GM", 1e-5 * math.exp(rng.normal()),
                                                           10.0 ** rng.uniform(0.0, 2.0))]
    mean = sum(noise_models.mean_avar(k, prob.tau, DT, t, a) for k, a, t in truth)
    prob.v = mean * (1.0 + 0.05 * rng.standard_normal(ms.size))
    Wh = np.ascontiguousarray(gmm._whitener(prob.sigma(truth)))
    timed = [i for i, k in enumerate(kinds) if k in noise_models.TIMED_KINDS]
    design = np.zeros((ms.size, len(kinds)))
    for i, k in enumerate(kinds):
        if i not in timed:
            design[:, i] = noise_models.mean_avar(k, prob.tau, DT)
    system = (Wh @ design, Wh @ prob.v, Wh, prob.tau, DT, np.array(timed, dtype=np.int64),
              np.array([_minimize.CODES[kinds[i]] for i in timed], dtype=np.int64))
    bounds = [gmm._tc_bounds(kinds[i], prob) for i in timed]
    return prob, system, timed, np.array([b[0] for b in bounds]), np.array([b[1] for b in bounds])


def _numpy_objective(logtc, kinds, prob, Wh):
    """The oracle: (J, coefficients) of the fit's NNLS at time constants 10 ** logtc, with numpy and scipy."""
    columns, j = [], 0
    for k in kinds:
        tc = None
        if k in noise_models.TIMED_KINDS:
            tc, j = 10.0 ** float(logtc[j]), j + 1
        columns.append(noise_models.mean_avar(k, prob.tau, DT, tc))
    A = Wh @ np.column_stack(columns)
    scale = np.linalg.norm(A, axis=0)
    scale[scale == 0] = 1.0
    x, rnorm = scipy_nnls(A / scale, Wh @ prob.v, maxiter=50 * len(kinds))
    return rnorm**2, x / scale, np.linalg.cond(A / scale)


KINDS = [("N", "B", "K", "GM"), ("Q", "N", "B", "K", "GM"), ("LP", "B", "K", "GM"), ("N", "B", "K", "GM", "GM"),
         ("N", "B", "K")]


@pytest.mark.parametrize("kinds", KINDS)
def test_the_compiled_objective_is_the_numpy_one(kinds):
    # the same arithmetic up to the order of the sums (the whitening's products, QR against scipy's Givens
    # updates): a relative difference of a few eps times the unit-norm design's condition number and its
    # ~20 rows; measured at most 2e-12 relative on these problems, whose condition numbers reach 1e5, so
    # 1e-9 holds with room and would still catch a wrong column, kind code or scale (relative errors >= 1e-4)
    rng = np.random.default_rng(len(kinds) + 7 * kinds.count("GM") + 3 * ("LP" in kinds))
    for _ in range(8):
        prob, system, timed, lo, hi = _problem(rng, kinds)
        for _ in range(6):
            logtc = np.sort(rng.uniform(lo, hi))
            a, tcs = np.empty(len(kinds)), np.empty(len(timed))
            J, status = _minimize.objective(logtc, system[0].copy(), *system[1:], a, tcs)
            J_ref, a_ref, cond = _numpy_objective(logtc, kinds, prob, system[2])
            assert status == 0 and cond < 1e8
            assert np.array_equal(a > 0, a_ref > 0)  # the same active set
            assert abs(J - J_ref) <= 1e-9 * J_ref
            assert np.max(np.abs(a - a_ref) / np.where(a_ref > 0, a_ref, 1.0)) <= 1e-9
            assert tcs.tolist() == [10.0 ** float(v) for v in logtc]  # libm's pow (numpy's arrays' differs)


@pytest.mark.parametrize("kinds", [("N", "B", "K", "GM"), ("LP", "B", "K", "GM"), ("N", "B", "K", "GM", "GM")])
@pytest.mark.parametrize("xatol, fatol, maxiter", [(1e-4, 1e-9, 400), (1e-8, 1e-12, 30)])
def test_nelder_mead_visits_what_scipy_visits(kinds, xatol, fatol, maxiter):
    # scipy's Nelder-Mead on the same compiled objective (the point clipped to the bounds): the same points in
    # the same order, the same answer, bit for bit; starts inside, at a bound (clipped vertices tie), at 0 (the
    # 0.00025 step)
    rng = np.random.default_rng(maxiter + len(kinds))
    prob, system, timed, lo, hi = _problem(rng, kinds)
    a, tcs = np.empty(len(kinds)), np.empty(len(timed))

    def f(x):
        J, status = _minimize.objective(np.minimum(np.maximum(x, lo), hi), system[0].copy(), *system[1:], a, tcs)
        assert status == 0
        return J

    starts = [np.sort(rng.uniform(lo, hi)), hi.copy(), np.where(lo < 0, 0.0, lo)]
    for x0 in starts:
        seen = []
        res = minimize(lambda x: seen.append(x.copy()) or f(x), x0, method="Nelder-Mead",
                       options={"xatol": xatol, "fatol": fatol, "maxiter": maxiter})
        trace = np.full((len(seen) + 5, len(timed)), np.nan)
        x, fun, count, status = _minimize.nelder_mead(x0, lo, hi, xatol, fatol, maxiter, system[0].copy(),
                                                      *system[1:], trace)
        assert status == 0 and count == len(seen)
        assert np.array_equal(trace[:count], np.array(seen))  # every point evaluated, in order
        assert np.array_equal(x, res.x) and fun == res.fun


def _scaled_scipy(A, b):
    scale = np.linalg.norm(A, axis=0)
    scale[scale == 0] = 1.0
    x, rnorm = scipy_nnls(A / scale, b, maxiter=50 * A.shape[1])
    return x / scale, rnorm**2


def _assert_like_scipy(A, b):
    # the same active set and the same solution to rounding: the two solve the same passive least squares,
    # by one QR each (ours) or by one updated with Givens rotations (scipy): differences of a few eps times
    # the condition number (below 1e3 for these random systems), so 1e-9 relative
    x, rr = np.empty(A.shape[1]), None
    rr, status = _minimize.nnls_unit(A, b, x)
    x_ref, rr_ref = _scaled_scipy(A, b)
    assert status == 0
    assert np.array_equal(x > 0, x_ref > 0)
    assert np.all(np.abs(x - x_ref) <= 1e-9 * np.max(np.abs(x_ref), initial=0.0) + 1e-300)
    assert abs(rr - rr_ref) <= 1e-9 * rr_ref + 1e-25
    return x, rr


def test_nnls_is_scipys_on_random_systems():
    rng = np.random.default_rng(21)
    for _ in range(500):
        m, n = int(rng.integers(3, 40)), int(rng.integers(1, 7))
        A = rng.standard_normal((m, n)) * np.exp(3.0 * rng.standard_normal(n))  # columns of very unequal size
        _assert_like_scipy(A, rng.standard_normal(m))


def test_nnls_is_scipys_on_degenerate_systems():
    rng = np.random.default_rng(5)
    for _ in range(100):
        m, n = int(rng.integers(4, 30)), int(rng.integers(2, 7))
        A = rng.standard_normal((m, n))
        b = rng.standard_normal(m)
        equal = A.copy()
        equal[:, 1] = equal[:, 0]  # equal columns: equal duals, the first enters, the other is dependent
        x, _ = _assert_like_scipy(equal, A[:, 0] + rng.standard_normal(m) * 0.1)
        assert x[0] > 0.0 and x[1] == 0.0
        equal[:, 1] = equal[:, 0] * 3.0  # parallel: unit-norm columns equal to rounding, which decides which
        x, rr = np.empty(n), None  # enters (in scipy too): the same residual and the same combined coefficient
        rr, status = _minimize.nnls_unit(equal, A[:, 0], x)
        x_ref, rr_ref = _scaled_scipy(equal, A[:, 0])
        assert status == 0 and (x[0] == 0.0 or x[1] == 0.0)
        assert abs(x[0] + 3.0 * x[1] - (x_ref[0] + 3.0 * x_ref[1])) <= 1e-9 * abs(x_ref[0] + 3.0 * x_ref[1])
        assert abs(rr - rr_ref) <= 1e-9 * rr_ref + 1e-25
        zero = A.copy()
        zero[:, 0] = 0.0  # a column of 0 (scaled by 1) never enters
        assert _assert_like_scipy(zero, b)[0][0] == 0.0
        x, rr = _assert_like_scipy(np.abs(A), -np.abs(b))  # every dual negative: x = 0, the residual b's
        assert np.all(x == 0.0) and abs(rr - math.fsum(b * b)) <= 1e-14 * rr
        wide = rng.standard_normal((3, 6))  # more columns than rows: at most 3 passive
        assert np.sum(_assert_like_scipy(wide, rng.standard_normal(3))[0] > 0) <= 3


#: A whitened design met in a fit (white noise with its spikes replaced, 1.5 x 10^5 samples): its N column and a
#: Gauss-Markov column at the sample period, parallel to 1e-14, and two more. The duals of the two parallel columns
#: are rounding (4e-14, 1e-13): a solver that lets such a dual in swaps the two for ever.
_PARALLEL_DESIGN = np.array([
    [float.fromhex('0x1.5889163b2ed3dp+18'), float.fromhex('0x1.13f571fc58c67p+19'), float.fromhex('0x1.6279efb5ce22ap+8'), float.fromhex('0x1.13dba90fec5cfp+16')],
    [float.fromhex('0x1.f3f23dee9e0b7p+19'), float.fromhex('0x1.0bf2c8a728e00p+20'), float.fromhex('0x1.aca33523e0584p+11'), float.fromhex('0x1.904a4db0fb6b3p+17')],
    [float.fromhex('0x1.7255457f00a84p+21'), float.fromhex('0x1.9afb077883ef5p+20'), float.fromhex('0x1.877ddc6912e46p+13'), float.fromhex('0x1.2883690021248p+19')],
    [float.fromhex('0x1.ec6e8e5a0b594p+22'), float.fromhex('0x1.274bf0471542ap+21'), float.fromhex('0x1.3ac23f5867f80p+15'), float.fromhex('0x1.8a4612929c48ap+20')],
    [float.fromhex('0x1.f2eea2c0161e5p+23'), float.fromhex('0x1.9d4313e7baf9cp+21'), float.fromhex('0x1.df7a872eeb5d0p+16'), float.fromhex('0x1.8f7a720c148c0p+21')],
    [float.fromhex('0x1.5969a8d29f7eap+24'), float.fromhex('0x1.2201487638da6p+22'), float.fromhex('0x1.68818c725357dp+18'), float.fromhex('0x1.148f77db2b091p+22')],
    [float.fromhex('0x1.475eedcca9b3dp+24'), float.fromhex('0x1.9d64302d1d523p+22'), float.fromhex('0x1.0d26e37369700p+20'), float.fromhex('0x1.061d67b49b756p+22')],
    [float.fromhex('0x1.f08f1e092a793p+23'), float.fromhex('0x1.20f045a5601c2p+23'), float.fromhex('0x1.97a73ea604cc4p+21'), float.fromhex('0x1.8d94069c15011p+21')],
    [float.fromhex('0x1.5f99deefe045ep+23'), float.fromhex('0x1.8bfb5c82b8c16p+23'), float.fromhex('0x1.0981f9be27e66p+23'), float.fromhex('0x1.1983e4acb05c4p+21')],
    [float.fromhex('0x1.dea590d1caee3p+22'), float.fromhex('0x1.0962bd874b71cp+24'), float.fromhex('0x1.7f20c893fec26p+24'), float.fromhex('0x1.7f3c872a8f0d9p+20')],
    [float.fromhex('0x1.4bd621cdd3621p+22'), float.fromhex('0x1.697dcb0f9a32ep+24'), float.fromhex('0x1.dd359a8fd6a74p+25'), float.fromhex('0x1.09b0bac885bf7p+20')],
    [float.fromhex('0x1.d57f20942e57bp+21'), float.fromhex('0x1.faba68ab1b8b4p+24'), float.fromhex('0x1.af6b0b0e0a9ecp+27'), float.fromhex('0x1.77e904106ce92p+19')],
    [float.fromhex('0x1.4b32c3e9934b5p+21'), float.fromhex('0x1.63a9b67cac2d4p+25'), float.fromhex('0x1.105bf38ec1d1fp+29'), float.fromhex('0x1.092ded64b5899p+19')],
    [float.fromhex('0x1.d0c7e5bd9c09bp+20'), float.fromhex('0x1.006cf2b38ea91p+26'), float.fromhex('0x1.394a77bc94f62p+31'), float.fromhex('0x1.74226d64e14a2p+18')],
    [float.fromhex('0x1.3e5b2944e8f7fp+20'), float.fromhex('0x1.59080cd6c5f8fp+26'), float.fromhex('0x1.4982ef1f9fa24p+32'), float.fromhex('0x1.fdcb4e2cfe58ep+17')],
    [float.fromhex('0x1.de59618fc666ap+19'), float.fromhex('0x1.4599637d18d07p+27'), float.fromhex('0x1.441534905d920p+35'), float.fromhex('0x1.7eff878f574fap+17')]])
_PARALLEL_Y = np.array([
    float.fromhex('0x1.788107986e125p+7'), float.fromhex('0x1.1bc057a9cd80ep+7'), float.fromhex('0x1.8ccfae4a4957ap+6'),
    float.fromhex('0x1.188d92b581906p+6'), float.fromhex('0x1.7f6de062c88e0p+5'), float.fromhex('0x1.16fa56ca42a38p+5'),
    float.fromhex('0x1.80e728fd7b0fcp+4'), float.fromhex('0x1.f4a03190118e0p+3'), float.fromhex('0x1.c7844af8599dcp+3'),
    float.fromhex('0x1.0cd76b8106dfap+3'), float.fromhex('0x1.6725a95ae7fa4p+2'), float.fromhex('0x1.511bd91f54166p+2'),
    float.fromhex('0x1.7f08cdf070e76p+1'), float.fromhex('0x1.071919e009706p+1'), float.fromhex('0x1.bffc06950cae4p-1'),
    float.fromhex('0x1.620cb0597cc3bp-1')])


def test_nnls_does_not_cycle_on_columns_parallel_to_rounding():
    x = np.empty(4)
    rr, status = _minimize.nnls_unit(_PARALLEL_DESIGN, _PARALLEL_Y, x)
    x_ref, rr_ref = _scaled_scipy(_PARALLEL_DESIGN, _PARALLEL_Y)
    assert status == 0
    assert np.array_equal(x > 0, x_ref > 0) and np.allclose(x, x_ref, rtol=1e-9, atol=0)
    assert abs(rr - rr_ref) <= 1e-9 * rr_ref


def test_nnls_refuses_what_scipy_refuses():
    A = np.ones((4, 2))
    A[1, 1] = np.nan
    x = np.empty(2)
    assert _minimize.nnls_unit(A, np.ones(4), x)[1] == _minimize.NOT_FINITE
    assert _minimize.nnls_unit(np.ones((4, 2)), np.array([1.0, np.inf, 0.0, 0.0]), x)[1] == _minimize.NOT_FINITE
    with pytest.raises(ValueError, match="infs or NaNs"):
        _minimize.check(_minimize.NOT_FINITE)
    with pytest.raises(RuntimeError, match="Maximum number of iterations"):
        _minimize.check(_minimize.TOO_MANY)
    _minimize.check(0)


def test_the_one_sided_95_percent_point_is_the_normals():
    assert gmm._Z95 == float(ndtri(0.95))


def test_every_kernel_releases_the_gil_and_is_cached():
    # the axes of a log are fitted in threads side by side (gyrolab._threads): a kernel holding the GIL would
    # serialise them; and each is in numba's on-disk cache, which gyrolab._warmup fills at install
    kernels = [k for k in vars(_minimize).values() if hasattr(k, "targetoptions")]  # its own and ar1_mean_avar
    assert len(kernels) == 11
    assert all(k.targetoptions.get("nogil") and k._cache.__class__.__name__ == "FunctionCache" for k in kernels)

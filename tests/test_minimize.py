"""gyrolab._minimize against scipy.optimize, which it stands in for: the same answers, bit for bit.

The GMM's results must not depend on which of the two ran, so the reference is scipy itself
(``minimize(method="Nelder-Mead")`` and ``nnls``) on the same inputs, compared exactly; and
gyrolab.gmm's one-sided 95 % point against scipy.special.ndtri.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.optimize import nnls as scipy_nnls
from scipy.special import ndtri

from gyrolab import gmm
from gyrolab._minimize import nelder_mead, nnls


def _rosenbrock(x):
    return float(100.0 * (x[1] - x[0] ** 2) ** 2 + (1.0 - x[0]) ** 2)


def _bowl(x):  # a shallow 1-D valley with a flat floor, as J is in a time constant the curve barely shows
    return float(1.0 + (x[0] - 0.3) ** 4 + 1e-3 * np.cos(7.0 * x[0]))


@pytest.mark.parametrize("func, x0", [
    (_rosenbrock, [-1.2, 1.0]),
    (_rosenbrock, [0.0, 0.0]),  # a coordinate at 0: the simplex's 0.00025 step
    (_bowl, [2.0]),
    (lambda x: float(np.sum((x - np.array([1.0, -2.0, 0.5])) ** 2)), [0.0, 0.0, 0.0]),
])
@pytest.mark.parametrize("xatol, fatol, maxiter", [(1e-4, 1e-9, 400), (1e-8, 1e-12, 30)])
def test_nelder_mead_visits_what_scipy_visits(func, x0, xatol, fatol, maxiter):
    seen_ours, seen_scipy = [], []
    x, fun = nelder_mead(lambda x: seen_ours.append(x.copy()) or func(x), x0, xatol, fatol, maxiter)
    res = minimize(lambda x: seen_scipy.append(x.copy()) or func(x), np.array(x0, dtype=float),
                   method="Nelder-Mead", options={"xatol": xatol, "fatol": fatol, "maxiter": maxiter})
    assert np.array_equal(np.array(seen_ours), np.array(seen_scipy))  # every point evaluated, in order
    assert np.array_equal(x, res.x) and fun == res.fun


def test_nnls_equals_scipy_bit_for_bit_and_refuses_what_it_refuses():
    rng = np.random.default_rng(21)
    for _ in range(300):
        m, n = int(rng.integers(3, 25)), int(rng.integers(1, 7))
        A = rng.standard_normal((m, n)) * np.exp(3.0 * rng.standard_normal(n))  # columns of very unequal size
        if rng.random() < 0.2:
            A[:, 0] = 0.0  # a column that is all 0 (scaled by 1)
        b = rng.standard_normal(m)
        scale = np.linalg.norm(A, axis=0)
        scale[scale == 0] = 1.0
        x_ref, r_ref = scipy_nnls(A / scale, b, maxiter=50 * n)
        x, rr = nnls(A, b)
        assert np.array_equal(x, x_ref / scale) and rr == r_ref * r_ref
    A = np.ones((4, 2))
    A[1, 1] = np.nan
    with pytest.raises(ValueError):
        nnls(A, np.ones(4))
    with pytest.raises(ValueError):
        nnls(np.ones((4, 2)), np.array([1.0, np.inf, 0.0, 0.0]))


def test_the_one_sided_95_percent_point_is_the_normals():
    assert gmm._Z95 == float(ndtri(0.95))

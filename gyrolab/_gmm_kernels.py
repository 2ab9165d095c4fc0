"""Compiled kernel behind :func:`gyrolab.noise_models.avar_covariance` (private).

One pass over the quadrature nodes of every pair of cluster sizes: at each lag
the cross-covariance ``c_ab(k)`` of the two Allan filters' outputs is built from
the components' generalised covariances (the nine terms of eq. 2 in
:mod:`gyrolab.noise_models`) and ``weight * c^2`` is summed per pair. Pairs are
independent, so they are split over the cores. Compiled by numba with
``cache=True``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = []

#: Component codes understood by the kernel (R adds no variance and is never passed).
CODES = {"Q": 0, "N": 1, "B": 2, "K": 3, "GM": 4, "LP": 5}
_INV_2PI = 1.0 / (2.0 * math.pi)


@njit(cache=True)
def _e3(z):
    """exp(-z) - 1 + z - z^2/2 for z >= 0 (Taylor series below 0.1)."""
    if z < 0.1:
        return z * z * z * (-1.0 / 6.0 + z * (1.0 / 24.0 + z * (-1.0 / 120.0 + z * (1.0 / 720.0 + z * (
            -1.0 / 5040.0 + z / 40320.0)))))
    return math.expm1(-z) + z - 0.5 * z * z


@njit(cache=True)
def _g(code, a, h, dt, tc, pref, c1, phi):
    """Generalised covariance of one component at lag h (see gyrolab.noise_models)."""
    h = abs(h)
    if code == 1:
        return -0.5 * a * h
    if code == 2:
        if h > 0.0:
            return a * _INV_2PI * h * h * math.log(h)
        return 0.0
    if code == 3:
        return a * h * h * h / 12.0
    if code == 0:
        if h < 0.5 * dt:
            return a
        return 0.0
    return pref * ((h / dt) * c1 + 2.0 * phi * _e3(h / tc))


@njit(cache=True, parallel=True)
def pair_sums(k, w, offsets, tau_a, tau_b, dt, codes, coefs, tcs, prefs, c1s, phis):
    """sum over each pair's nodes of w * c_ab(k)^2; pair q owns nodes offsets[q]:offsets[q+1]."""
    npairs = offsets.shape[0] - 1
    out = np.zeros(npairs)
    for q in prange(npairs):
        ta = tau_a[q]
        tb = tau_b[q]
        norm = 1.0 / (2.0 * ta * tb)
        acc = 0.0
        for i in range(offsets[q], offsets[q + 1]):
            x = k[i] * dt
            c = 0.0
            for j in range(codes.shape[0]):
                for p in range(3):
                    ap = 1.0 if p != 1 else -2.0
                    for r in range(3):
                        ar = 1.0 if r != 1 else -2.0
                        c += ap * ar * _g(codes[j], coefs[j], x + r * tb - p * ta, dt, tcs[j], prefs[j],
                                          c1s[j], phis[j])
            c *= norm
            acc += w[i] * c * c
        out[q] = acc
    return out

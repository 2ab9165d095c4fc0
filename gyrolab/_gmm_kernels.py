"""Compiled kernels behind :func:`gyrolab.noise_models.avar_covariance` (private).

At every quadrature node of every pair of cluster sizes, the cross-covariance
``c_ab(k)`` of the two Allan filters' outputs for one noise component of unit
coefficient, built from its generalised covariance (the nine terms of eq. 2 in
:mod:`gyrolab.noise_models`): :func:`unit_contrasts`, the costly part, evaluated
once per component and time constant. A model's ``c_ab`` is their
coefficient-weighted sum, and :func:`pair_sums` sums ``weight * c^2`` per pair.
Pairs are independent, so they are split over the cores. Compiled by numba with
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
def _contrast(code, x, ta, tb, dt, tc, pref, c1, phi):
    """sum_pq alpha_p alpha_q G(x + q tb - p ta) for one component of unit coefficient (GM / LP: `pref`
    is the unit coefficient's), without catastrophic cancellation.

    Outside the overlap of the two filters (x <= -2 tb or x >= 2 ta) the finite-memory kinds give 0
    exactly, GM / LP give their exponential tail in closed form, and the flicker's h^2 ln|h| its
    asymptotic ``-2 ta^2 tb^2 / (2 pi x_c^2)`` beyond 64 spans (x_c = x + tb - ta; the next
    term is (span / x_c)^2 ~ 2e-4 smaller there).
    Inside, the nine terms are summed with the polynomial parts that contrasts annihilate removed
    in whichever form keeps the summands small.
    """
    inside = x > -2.0 * tb and x < 2.0 * ta
    span = 2.0 * (ta + tb)
    if code == 2:  # flicker
        xc = x + tb - ta
        if abs(xc) > 64.0 * span:
            return -_INV_2PI * 2.0 * ta * ta * tb * tb / (xc * xc)  # f''''(x_c) / 4! * sum alpha alpha delta^4
        scale = max(abs(xc), span)
        acc = 0.0
        for p in range(3):
            ap = 1.0 if p != 1 else -2.0
            for r in range(3):
                ar = 1.0 if r != 1 else -2.0
                h = abs(x + r * tb - p * ta)
                if h > 0.0:
                    acc += ap * ar * h * h * math.log(h / scale)
        return _INV_2PI * acc
    if code == 4 or code == 5:  # Gauss-Markov / low-passed white: pref * (|h|/dt c1 + 2 phi E(|h|/tc))
        if not inside:
            d = (x - 2.0 * ta) if x >= 2.0 * ta else (-x - 2.0 * tb)
            ea = -math.expm1(-ta / tc)
            eb = -math.expm1(-tb / tc)
            return pref * 2.0 * phi * math.exp(-d / tc) * ea * ea * eb * eb
        zmax = (abs(x) + span) / tc
        acc = 0.0
        for p in range(3):
            ap = 1.0 if p != 1 else -2.0
            for r in range(3):
                ar = 1.0 if r != 1 else -2.0
                h = abs(x + r * tb - p * ta)
                z = h / tc
                if zmax < 1.0:
                    e = _e3(z)  # exp(-z) - 1 + z - z^2/2: the series keeps the cubic part exact
                else:
                    e = math.exp(-z) + z  # the same up to -1 - z^2/2, which contrasts annihilate
                acc += ap * ar * ((h / dt) * c1 + 2.0 * phi * e)
        return pref * acc
    if not inside:
        return 0.0
    acc = 0.0
    for p in range(3):
        ap = 1.0 if p != 1 else -2.0
        for r in range(3):
            ar = 1.0 if r != 1 else -2.0
            h = abs(x + r * tb - p * ta)
            if code == 1:
                acc += ap * ar * (-0.5 * h)
            elif code == 3:
                acc += ap * ar * (h * h * h / 12.0)
            elif h < 0.5 * dt:  # Q
                acc += ap * ar
    return acc


@njit(cache=True, parallel=True)
def unit_contrasts(k, offsets, tau_a, tau_b, dt, code, tc, pref, c1, phi):
    """c_ab(k) of one component with coefficient 1 at every node; pair q owns nodes offsets[q]:offsets[q+1].

    c_ab is linear in the component's coefficient (its G is), so a model's c_ab is the
    coefficient-weighted sum of these: :func:`pair_sums` forms it.
    """
    npairs = offsets.shape[0] - 1
    out = np.empty(k.shape[0])
    for q in prange(npairs):
        ta = tau_a[q]
        tb = tau_b[q]
        norm = 1.0 / (2.0 * ta * tb)
        for i in range(offsets[q], offsets[q + 1]):
            out[i] = _contrast(code, k[i] * dt, ta, tb, dt, tc, pref, c1, phi) * norm
    return out


@njit(cache=True, parallel=True)
def pair_sums(w, offsets, table, rows, coefs):
    """sum over each pair's nodes of w * c_ab(k)^2, c_ab = sum_j coefs[j] * table[rows[j]] (rows of unit_contrasts).

    The components' contrasts are read where they are kept (rows of `table`), never copied together.
    """
    npairs = offsets.shape[0] - 1
    ncomp = rows.shape[0]
    out = np.zeros(npairs)
    for q in prange(npairs):
        acc = 0.0
        for i in range(offsets[q], offsets[q + 1]):
            c = 0.0
            for j in range(ncomp):
                c += coefs[j] * table[rows[j], i]
            acc += w[i] * c * c
        out[q] = acc
    return out


@njit(cache=True)
def ar1_mean_avar(tau, dt, tc, code, a):
    """Eq. 1 for GM (code 4) or LP (code 5) at each tau: (6 G(0) - 8 G(tau) + 2 G(2 tau)) / (2 tau^2)."""
    u = dt / tc
    phi = math.exp(-u)
    one_minus = -math.expm1(-u)
    if u < 1e-3:
        c1 = u * u * u / 3.0 - u**4 / 3.0 + 11.0 * u**5 / 60.0 - 13.0 * u**6 / 180.0
    else:
        c1 = -math.expm1(-2.0 * u) - 2.0 * u * phi
    if code == 4:
        pref = -0.5 * dt * dt * a / (one_minus * one_minus)
    else:
        pref = -0.5 * dt * a / (one_minus * (1.0 + phi))
    out = np.empty(tau.shape[0])
    for i in range(tau.shape[0]):
        t = tau[i]
        g1 = pref * ((t / dt) * c1 + 2.0 * phi * _e3(t / tc))
        g2 = pref * ((2.0 * t / dt) * c1 + 2.0 * phi * _e3(2.0 * t / tc))
        out[i] = (-8.0 * g1 + 2.0 * g2) / (2.0 * t * t)
    return out

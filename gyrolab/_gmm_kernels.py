"""Compiled kernels behind :func:`gyrolab.noise_models.avar_covariance` (private).

At every quadrature node of every pair of cluster sizes, the cross-covariance
``c_ab(k)`` of the two Allan filters' outputs for one noise component of unit
coefficient, built from its generalised covariance (the nine terms of eq. 2 in
:mod:`gyrolab.noise_models`): :func:`unit_contrasts`, the costly part, evaluated
once per component and time constant. A model's ``c_ab`` is their
coefficient-weighted sum, and :func:`pair_sums` sums ``weight * c^2`` per pair.
Pairs are independent, so they are split over the idle cores, or run serially with
the GIL released when a thread's share is one core (:class:`gyrolab._kernels.Twin`:
the axes of a log fitted in threads side by side), each pair by one thread: the same
bits either way. :func:`pair_nodes` builds a pair's quadrature nodes. Compiled by
numba with ``cache=True``; :func:`warm_twins` compiles both twins at install.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ._kernels import Twin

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


def _unit_contrasts_body(k, offsets, tau_a, tau_b, dt, code, tc, pref, c1, phi):
    npairs = offsets.shape[0] - 1
    out = np.empty(k.shape[0])
    for q in prange(npairs):
        ta = tau_a[q]
        tb = tau_b[q]
        norm = 1.0 / (2.0 * ta * tb)
        for i in range(offsets[q], offsets[q + 1]):
            out[i] = _contrast(code, k[i] * dt, ta, tb, dt, tc, pref, c1, phi) * norm
    return out


_unit_contrasts = Twin(_unit_contrasts_body)


def unit_contrasts(k, offsets, tau_a, tau_b, dt, code, tc, pref, c1, phi):
    """c_ab(k) of one component with coefficient 1 at every node; pair q owns nodes offsets[q]:offsets[q+1].

    c_ab is linear in the component's coefficient (its G is), so a model's c_ab is the
    coefficient-weighted sum of these: :func:`pair_sums` forms it. Parallel over the pairs on the
    idle cores, or serial with the GIL released (:class:`gyrolab._kernels.Twin`): the same bits.
    """
    return _unit_contrasts(k.shape[0], k, offsets, tau_a, tau_b, dt, code, tc, pref, c1, phi)


def _pair_sums_body(w, offsets, table, rows, coefs):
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


_pair_sums = Twin(_pair_sums_body)


def pair_sums(w, offsets, table, rows, coefs):
    """sum over each pair's nodes of w * c_ab(k)^2, c_ab = sum_j coefs[j] * table[rows[j]] (rows of unit_contrasts).

    The components' contrasts are read where they are kept (rows of `table`), never copied together.
    Each pair is summed by one thread, parallel or serial (:class:`gyrolab._kernels.Twin`): the same bits.
    """
    return _pair_sums(w.shape[0], w, offsets, table, rows, coefs)


@njit(cache=True, nogil=True)  # called from the axes' threads (mean_avar) and inside gyrolab._minimize's kernels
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


@njit(cache=True)
def _sorted_unique(x):
    """The distinct values of x, increasing (no NaN; -0.0 never occurs here)."""
    s = np.sort(x)
    out = np.empty(s.shape[0])
    n = 0
    for i in range(s.shape[0]):
        if n == 0 or s[i] != out[n - 1]:
            out[n] = s[i]
            n += 1
    return out[:n]


@njit(cache=True)
def _graded_edges(breaks, lo, hi, grade):
    """Panel edges on [lo, hi]: the breakpoints inside, plus points graded (x `grade`) towards each of them."""
    b = _sorted_unique(np.minimum(np.maximum(breaks, lo), hi))
    both = np.empty(b.shape[0] + 2)
    both[0] = lo
    both[1] = hi
    both[2:] = b
    b = _sorted_unique(both)
    extra = 0
    for i in range(b.shape[0] - 1):
        half = 0.5 * (b[i + 1] - b[i])
        g = 1.0
        while g < half:
            extra += 2
            g *= grade
    out = np.empty(b.shape[0] + extra)
    out[:b.shape[0]] = b
    j = b.shape[0]
    for i in range(b.shape[0] - 1):
        left, right = b[i], b[i + 1]
        half = 0.5 * (right - left)
        g = 1.0
        while g < half:
            out[j] = left + g
            out[j + 1] = right - g
            j += 2
            g *= grade
    return _sorted_unique(out)


@njit(cache=True)
def _geometric_edges(start, end, first, growth):
    """Edges from start to end (start < end) with widths first, growth first, growth^2 first, ... (40 at most)."""
    if end <= start:
        out = np.empty(1)
        out[0] = start
        return out
    pts = np.empty(42)
    n = 0
    acc = 0.0
    for i in range(41):
        p = start + acc
        if p < end:
            pts[n] = p
            n += 1
        if i < 40:
            acc += first * growth**i
    pts[n] = end
    return pts[:n + 1].copy()


@njit(cache=True)
def _gauss_nodes(edges, gl_x, gl_w, k, w, at):
    """Gauss-Legendre nodes and weights of the panels between `edges`, written to k, w from index `at`."""
    g = gl_x.shape[0]
    for p in range(edges.shape[0] - 1):
        a, b = edges[p], edges[p + 1]
        half = 0.5 * (b - a)
        mid = 0.5 * (a + b)
        for q in range(g):
            k[at] = mid + half * gl_x[q]
            w[at] = half * gl_w[q]
            at += 1
    return at


@njit(cache=True, nogil=True)
def pair_nodes(ma, mb, ta, tb, long_memory, exact_lags, gl_x, gl_w, grade, growth):
    """Lags k (real) and weights w * n_ab(k) with sum_nodes weight f(k) ~ sum_k n_ab(k) f(k), for one pair of
    cluster sizes ma <= mb whose sums have ta >= tb terms (see :func:`gyrolab.noise_models.CovarianceGrid.nodes`).

    The lags where the two filters overlap are summed exactly when the filters span at most `exact_lags`
    lags, else by Gauss-Legendre panels graded towards every kink; long-memory components add geometric
    panels along both tails, to the record's ends.
    """
    k_lo, k_hi = -(ta - 1), tb - 1
    c_lo, c_hi = max(-2 * mb, k_lo), min(2 * ma, k_hi)
    core_lo, core_hi = c_lo - 0.5, c_hi + 0.5
    g = gl_x.shape[0]
    if 2 * (ma + mb) <= exact_lags:
        core = np.empty(0)
        n_core = c_hi - c_lo + 1
    else:
        knots = np.empty(11)
        for p in range(3):
            for q in range(3):
                knots[3 * p + q] = p * ma - q * mb
        knots[9] = 0.0
        knots[10] = tb - ta
        core = _graded_edges(knots, core_lo, core_hi, grade)
        n_core = (core.shape[0] - 1) * g
    right = _geometric_edges(core_hi, k_hi + 0.5, max(1.0, float(ma)), growth) if long_memory else np.empty(0)
    left = _geometric_edges(-core_lo, -(k_lo - 0.5), max(1.0, float(mb)), growth) if long_memory else np.empty(0)
    n = n_core + max(right.shape[0] - 1, 0) * g + max(left.shape[0] - 1, 0) * g
    k = np.empty(n)
    w = np.empty(n)
    if core.shape[0] == 0:
        for i in range(n_core):
            k[i] = float(c_lo + i)
            w[i] = 1.0
        at = n_core
    else:
        at = _gauss_nodes(core, gl_x, gl_w, k, w, 0)
    if right.shape[0] > 1:
        at = _gauss_nodes(right, gl_x, gl_w, k, w, at)
    if left.shape[0] > 1:
        m = left.shape[0]
        flipped = np.empty(m)
        for i in range(m):
            flipped[i] = -left[m - 1 - i]
        at = _gauss_nodes(flipped, gl_x, gl_w, k, w, at)
    for i in range(n):
        x = k[i]
        if x >= 0:
            count = tb - x
        elif x >= tb - ta:
            count = float(tb)
        else:
            count = ta + x
        w[i] = w[i] * (count if count > 0.0 else 0.0)
    return k, w



def warm_twins():
    """Compile both twins of the covariance kernels into the cache (:mod:`gyrolab._warmup`): which one a call
    runs depends on the machine's load at that moment, so both must be ready."""
    k = np.arange(-4.0, 5.0)
    offsets = np.array([0, k.size], dtype=np.int64)
    tau = np.array([0.02])
    for code, tc, pref, c1, phi in ((1, 1.0, 0.0, 0.0, 0.0), (4, 0.05, -1.0, 0.1, 0.8)):
        for twin in (_unit_contrasts.parallel, _unit_contrasts.serial):
            table = twin(k, offsets, tau, tau, 0.01, code, tc, pref, c1, phi)
    rows = np.zeros(1, dtype=np.int64)
    for twin in (_pair_sums.parallel, _pair_sums.serial):
        twin(np.ones(k.size), offsets, np.ascontiguousarray(table[None, :]), rows, np.ones(1))

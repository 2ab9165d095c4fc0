"""The GMM fit's time-constant search compiled: Nelder-Mead over a non-negative least-squares objective (private).

For given time constants the minimum of the fit's criterion (G1 of :mod:`gyrolab.gmm`)
over non-negative coefficients is a non-negative least-squares problem in the
whitened space: a system of about 20-55 rows and at most 6 columns. The fit solves
hundreds of them per axis, inside Nelder-Mead runs over the log10 time constants,
so the whole run is one compiled call (numba, ``cache=True``, ``nogil=True``: the
axes of a log are fitted in threads side by side):

- :func:`objective`: the timed kinds' mean Allan variance columns
  (:func:`gyrolab._gmm_kernels.ar1_mean_avar`, eq. 1 of :mod:`gyrolab.noise_models`) at
  ``10 ** x``, whitened (``Wh @ column``) into the whitened design whose other
  columns are fixed, and the NNLS of the whitened data on it;
- :func:`nnls_unit`: Lawson & Hanson's NNLS (Solving Least Squares Problems, 1974,
  ch. 23) as ``scipy.optimize.nnls`` runs it, on columns scaled to unit norm: the
  same choice of the column that enters (the largest dual, the first of equal ones
  in scipy's order of the free set), the same test of its independence and sign,
  the same step back to the feasible set, the same iteration limit (50 per
  column); each least-squares solve on the passive set by a Householder QR of its
  columns (scipy updates one QR with Givens rotations instead: the same answer to
  rounding, ``tests/test_minimize.py`` compares them);
- :func:`nelder_mead`: Nelder & Mead's simplex with the coefficients, initial simplex,
  ordering and stopping rule of ``scipy.optimize.minimize(method="Nelder-Mead")``
  (reflection 1, expansion 2, contraction 1/2, shrink 1/2; a vertex moved by 5 % of
  each coordinate, or to 0.00025 where it is 0; a stable sort of the vertices by
  value), the same floating-point operations in the same order, on the objective
  at the point clipped to the bounds: given the same function values it visits the
  same points as scipy (``tests/test_minimize.py`` records them);
- :func:`grid`: the objective at each row of a table of points (the search's start).

Each returns a status: 0, or :data:`NOT_FINITE` where the whitened system holds an
inf or a NaN, or :data:`TOO_MANY` where NNLS reached its iteration limit;
:func:`check` raises scipy's errors for them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._gmm_kernels import CODES, ar1_mean_avar  # CODES: the kinds the objective takes (GM, LP)

__all__ = ["CODES", "NOT_FINITE", "TOO_MANY", "check", "grid", "nelder_mead", "nnls_unit", "objective"]

#: Status: the whitened system holds an inf or a NaN (scipy.optimize.nnls's ValueError).
NOT_FINITE = 1
#: Status: NNLS reached its iteration limit, 50 per column (scipy.optimize.nnls's RuntimeError).
TOO_MANY = 3

_RHO, _CHI, _PSI, _SIGMA = 1.0, 2.0, 0.5, 0.5  # reflection, expansion, contraction, shrink
_NONZDELT, _ZDELT = 0.05, 0.00025  # the initial simplex: 5 % of a coordinate, or 0.00025 where it is 0
_INITIAL, _REFLECT, _EXPAND, _OUTSIDE, _INSIDE, _SHRINK = range(6)  # the step a point evaluated belongs to


#: A free column's dual ``A_j . r`` counts as positive only above this many ulps of ``||b||`` per row: its
#: rounding error (unit columns, r = b - A x) is about m ulps of ||b||, and a column nearly parallel to a
#: passive one has a dual of that size, of either sign; entering, it pushes its twin out, which re-enters: a cycle.
_DUAL_TOL = 10 * 2.220446049250313e-16


def check(status):
    """Raise what scipy.optimize.nnls raises for a status of the kernels (nothing for 0)."""
    if status == NOT_FINITE:
        raise ValueError("array must not contain infs or NaNs")
    if status == TOO_MANY:
        raise RuntimeError("Maximum number of iterations reached.")


@njit(cache=True, nogil=True)
def _passive_solve(A, b, order, k, R, qb, z):
    """Least squares of b on the columns order[:k] of A by Householder QR: z[:k] the solution.

    Leaves R[:, :k] the triangular factor (above its diagonal) and qb = Q^T b. Returns the diagonal's
    last entry, the norm of column order[k-1]'s part orthogonal to the others (signed)."""
    m = A.shape[0]
    for c in range(k):
        j = order[c]
        for r in range(m):
            R[r, c] = A[r, j]
    for r in range(m):
        qb[r] = b[r]
    last = 0.0
    for c in range(k):
        norm2 = 0.0
        for r in range(c, m):
            norm2 += R[r, c] * R[r, c]
        norm = math.sqrt(norm2)
        if norm == 0.0:
            last = 0.0
            for r in range(c, m):
                R[r, c] = 0.0
            continue
        alpha = -norm if R[c, c] >= 0.0 else norm  # H x = alpha e_1, the sign that avoids cancellation
        v0 = R[c, c] - alpha  # the Householder vector (v0, R[c+1:, c]), H = I - 2 v v^T / |v|^2
        vnorm2 = -2.0 * alpha * v0  # |v|^2 = 2 |x| (|x| + |x_0|), without cancellation
        if vnorm2 > 0.0:
            for cc in range(c + 1, k):
                s = v0 * R[c, cc]
                for r in range(c + 1, m):
                    s += R[r, c] * R[r, cc]
                f = 2.0 * s / vnorm2
                R[c, cc] -= f * v0
                for r in range(c + 1, m):
                    R[r, cc] -= f * R[r, c]
            s = v0 * qb[c]
            for r in range(c + 1, m):
                s += R[r, c] * qb[r]
            f = 2.0 * s / vnorm2
            qb[c] -= f * v0
            for r in range(c + 1, m):
                qb[r] -= f * R[r, c]
        R[c, c] = alpha
        for r in range(c + 1, m):
            R[r, c] = 0.0
        last = alpha
    for c in range(k - 1, -1, -1):
        s = qb[c]
        for cc in range(c + 1, k):
            s -= R[c, cc] * z[cc]
        z[c] = s / R[c, c] if R[c, c] != 0.0 else 0.0
    return last


@njit(cache=True, nogil=True)
def _lawson_hanson(A, b, x, maxiter):
    """min ||A x - b|| over x >= 0 (A's columns of unit norm or 0), x filled; returns (||A x - b||^2, status)."""
    m, n = A.shape
    order = np.arange(n)  # order[:npass]: the passive set in the order its columns entered; the rest the free set
    R = np.empty((m, n))
    qb = np.empty(m)
    z = np.empty(n)
    w = np.empty(n)
    r = np.empty(m)
    for j in range(n):
        x[j] = 0.0
    npass = 0
    iteration = 0
    status = 0
    bnorm = 0.0
    for i in range(m):
        bnorm += b[i] * b[i]
    dual_floor = _DUAL_TOL * max(m, n) * math.sqrt(bnorm)
    while npass < min(m, n):
        for i in range(m):  # the residual of the current solution, and the dual on the free set
            s = b[i]
            for p in range(npass):
                j = order[p]
                s -= A[i, j] * x[j]
            r[i] = s
        for q in range(npass, n):
            j = order[q]
            s = 0.0
            for i in range(m):
                s += A[i, j] * r[i]
            w[j] = s
        found = False
        while True:  # the free column of the largest positive dual that is independent and would enter positive
            wmax = dual_floor  # a dual within rounding of 0 satisfies the optimality condition
            iz = -1
            for q in range(npass, n):
                j = order[q]
                if w[j] > wmax:
                    wmax = w[j]
                    iz = q
            if iz < 0:
                break
            j = order[iz]
            order[iz] = order[npass]
            order[npass] = j
            pivot = abs(_passive_solve(A, b, order, npass + 1, R, qb, z))
            unorm = 0.0
            for p in range(npass):
                unorm += R[p, npass] * R[p, npass]
            unorm = math.sqrt(unorm)
            if (unorm + 0.01 * pivot) - unorm > 0.0 and z[npass] > 0.0:
                found = True
                break
            order[npass] = order[iz]  # rejected: back where it was, its dual set to 0
            order[iz] = j
            w[j] = 0.0
        if not found:
            break
        npass += 1
        while True:  # step back towards the last feasible solution while a passive coefficient is not positive
            iteration += 1
            if iteration >= maxiter:
                status = 3
                break
            alpha = 2.0
            out = -1
            for p in range(npass):
                if z[p] <= 0.0:
                    k = order[p]
                    t = -x[k] / (z[p] - x[k])
                    if alpha > t:
                        alpha = t
                        out = p
            if alpha == 2.0:
                break
            for p in range(npass):
                k = order[p]
                x[k] = x[k] + alpha * (z[p] - x[k])
            while out >= 0:  # move it, and any other passive coefficient now <= 0, to the free set
                i = order[out]
                x[i] = 0.0
                for p in range(out, npass - 1):
                    order[p] = order[p + 1]
                npass -= 1
                order[npass] = i
                out = -1
                for p in range(npass):
                    if x[order[p]] <= 0.0:
                        out = p
                        break
            if npass > 0:
                _passive_solve(A, b, order, npass, R, qb, z)
        if status != 0:
            break
        for p in range(npass):
            x[order[p]] = z[p]
    rr = 0.0
    for i in range(m):
        s = -b[i]
        for j in range(n):
            s += A[i, j] * x[j]
        rr += s * s
    return rr, status


@njit(cache=True, nogil=True)
def nnls_unit(A, b, x):
    """min ||A x - b||^2 over x >= 0 with A's columns scaled to unit norm for the solve (a 0 column stays 0).

    Parameters
    ----------
    A : ndarray, shape (m, n)
        float64.
    b : ndarray, shape (m,)
        float64.
    x : ndarray, shape (n,)
        Filled with the solution.

    Returns
    -------
    rr : float
        The squared residual norm ``||A x - b||^2``.
    status : int
        0, :data:`NOT_FINITE` or :data:`TOO_MANY`.
    """
    m, n = A.shape
    As = np.empty((m, n))
    scale = np.empty(n)
    for j in range(n):
        s = 0.0
        for i in range(m):
            s += A[i, j] * A[i, j]
        scale[j] = math.sqrt(s) if s > 0.0 else 1.0
    finite = True
    for i in range(m):
        finite = finite and math.isfinite(b[i])
        for j in range(n):
            As[i, j] = A[i, j] / scale[j]
            finite = finite and math.isfinite(As[i, j])
    if not finite:
        return math.nan, NOT_FINITE
    rr, status = _lawson_hanson(As, b, x, 50 * n)
    for j in range(n):
        x[j] = x[j] / scale[j]
    return rr, status


@njit(cache=True, nogil=True)
def objective(logtc, WA, y, Wh, tau, dt, cols, codes, a, tcs):
    """The criterion (G1) minimised over non-negative coefficients at the log10 time constants `logtc`.

    Parameters
    ----------
    logtc : ndarray, shape (t,)
        log10 of the timed components' time constants [s].
    WA : ndarray, shape (L, c)
        The whitened design ``Wh @ design``: its columns `cols` (the timed components') are overwritten.
    y : ndarray, shape (L,)
        The whitened Allan variances ``Wh @ v``. [1]
    Wh : ndarray, shape (L, L)
        The whitening. [u^-2]
    tau : ndarray, shape (L,)
        Cluster times. [s]
    dt : float
        Sample period. [s]
    cols, codes : ndarray of int, shape (t,)
        Each timed component's column and kind (:data:`gyrolab._gmm_kernels.CODES`: GM or LP).
    a : ndarray, shape (c,)
        Filled with the coefficients.
    tcs : ndarray, shape (t,)
        Filled with the time constants ``10 ** logtc``. [s]

    Returns
    -------
    J : float
    status : int
    """
    L = tau.shape[0]
    for j in range(cols.shape[0]):
        tc = 10.0 ** logtc[j]
        tcs[j] = tc
        col = ar1_mean_avar(tau, dt, tc, codes[j], 1.0)
        i = cols[j]
        for r in range(L):
            s = 0.0
            for c in range(L):
                s += Wh[r, c] * col[c]
            WA[r, i] = s
    return nnls_unit(WA, y, a)


@njit(cache=True, nogil=True)
def grid(points, WA, y, Wh, tau, dt, cols, codes):
    """The objective at each row of `points` (log10 time constants); returns (values, status)."""
    out = np.empty(points.shape[0])
    a = np.empty(WA.shape[1])
    tcs = np.empty(cols.shape[0])
    for p in range(points.shape[0]):
        out[p], status = objective(points[p], WA, y, Wh, tau, dt, cols, codes, a, tcs)
        if status != 0:
            return out, status
    return out, 0


@njit(cache=True, nogil=True)
def _sort_simplex(sim, fsim):
    """Sort the vertices by value, equal values kept in their order (what numpy's argsort does for so few)."""
    n, N = sim.shape
    row = np.empty(N)
    for i in range(1, n):
        f = fsim[i]
        for j in range(N):
            row[j] = sim[i, j]
        k = i - 1
        while k >= 0 and fsim[k] > f:
            fsim[k + 1] = fsim[k]
            for j in range(N):
                sim[k + 1, j] = sim[k, j]
            k -= 1
        fsim[k + 1] = f
        for j in range(N):
            sim[k + 1, j] = row[j]


@njit(cache=True, nogil=True)
def _take(sim, fsim, x, f):
    """The worst vertex replaced by x, of value f."""
    n = fsim.shape[0] - 1
    for j in range(x.shape[0]):
        sim[n, j] = x[j]
    fsim[n] = f


@njit(cache=True, nogil=True)
def _point(out, c1, u, c2, v):
    """out = c1 u + c2 v, element by element (c2 < 0: ``c1 u - |c2| v``, the same rounding)."""
    for j in range(out.shape[0]):
        out[j] = c1 * u[j] + c2 * v[j]


@njit(cache=True, nogil=True)
def _value(x, lo, hi, WA, y, Wh, tau, dt, cols, codes, a, tcs, xc, trace, count):
    """The objective at x clipped to [lo, hi] (the point recorded in row `count` of `trace` if it has one)."""
    for j in range(x.shape[0]):
        if count < trace.shape[0]:
            trace[count, j] = x[j]
        xc[j] = min(max(x[j], lo[j]), hi[j])
    return objective(xc, WA, y, Wh, tau, dt, cols, codes, a, tcs)


@njit(cache=True, nogil=True)
def nelder_mead(x0, lo, hi, xatol, fatol, maxiter, WA, y, Wh, tau, dt, cols, codes, trace):
    """Minimise the objective at the point clipped to [lo, hi] by Nelder-Mead from x0 (scipy's rules).

    Stops once every vertex is within `xatol` of the best in every coordinate and every value within
    `fatol` of the best, or after `maxiter` iterations. Each point evaluated is written to a row of
    `trace` while it has rows (shape (0, t): none kept). Returns (best vertex, its value, points
    evaluated, status); a status other than 0 ends the run at once.

    Written as one loop that evaluates one point per pass, what it does with the value depending on
    the step it belongs to (the initial simplex, reflection, expansion, the outside or inside
    contraction, the shrink): one call of the objective in the code, compiled once.
    """
    N = x0.shape[0]
    a = np.empty(WA.shape[1])
    tcs = np.empty(N)
    xc = np.empty(N)
    sim = np.empty((N + 1, N))
    fsim = np.empty(N + 1)
    xbar, xr, pt = np.empty(N), np.empty(N), np.empty(N)
    for k in range(N + 1):
        for j in range(N):
            sim[k, j] = x0[j]
        if k > 0:
            sim[k, k - 1] = (1 + _NONZDELT) * x0[k - 1] if x0[k - 1] != 0 else _ZDELT
    for j in range(N):
        pt[j] = sim[0, j]
    step, k, count, iterations, fxr = _INITIAL, 0, 0, 1, 0.0
    while True:
        f, status = _value(pt, lo, hi, WA, y, Wh, tau, dt, cols, codes, a, tcs, xc, trace, count)
        count += 1
        if status != 0:
            return sim[0].copy(), math.nan, count, status
        shrink = False
        if step == _INITIAL or step == _SHRINK:  # vertex k's value, then the next vertex (shrunk)
            fsim[k] = f
            k += 1
            if k <= N:
                for j in range(N):
                    if step == _SHRINK:
                        sim[k, j] = sim[0, j] + _SIGMA * (sim[k, j] - sim[0, j])
                    pt[j] = sim[k, j]
                continue
        elif step == _REFLECT:
            fxr = f
            for j in range(N):
                xr[j] = pt[j]
            if fxr < fsim[0]:
                _point(pt, 1 + _RHO * _CHI, xbar, -_RHO * _CHI, sim[N])
                step = _EXPAND
                continue
            if fxr < fsim[N - 1]:
                _take(sim, fsim, xr, fxr)
            elif fxr < fsim[N]:
                _point(pt, 1 + _PSI * _RHO, xbar, -_PSI * _RHO, sim[N])
                step = _OUTSIDE
                continue
            else:
                _point(pt, 1 - _PSI, xbar, _PSI, sim[N])
                step = _INSIDE
                continue
        elif step == _EXPAND:
            if f < fxr:
                _take(sim, fsim, pt, f)
            else:
                _take(sim, fsim, xr, fxr)
        elif (f <= fxr) if step == _OUTSIDE else (f < fsim[N]):  # a contraction kept
            _take(sim, fsim, pt, f)
        else:
            shrink = True
        if shrink:
            for j in range(N):
                sim[1, j] = sim[0, j] + _SIGMA * (sim[1, j] - sim[0, j])
                pt[j] = sim[1, j]
            step, k = _SHRINK, 1
            continue
        if step != _INITIAL:
            iterations += 1
        _sort_simplex(sim, fsim)
        if iterations >= maxiter:
            break
        done = True
        for i in range(1, N + 1):
            for j in range(N):
                done = done and abs(sim[i, j] - sim[0, j]) <= xatol
            done = done and abs(fsim[0] - fsim[i]) <= fatol
        if done:
            break
        for j in range(N):  # the centroid of all but the worst, summed from the best on
            s = sim[0, j]
            for i in range(1, N):
                s += sim[i, j]
            xbar[j] = s / N
        _point(pt, 1 + _RHO, xbar, -_RHO, sim[N])
        step = _REFLECT
    best = fsim[0]
    for i in range(1, N + 1):  # numpy's min: NaN if any is
        if math.isnan(fsim[i]) or fsim[i] < best:
            best = fsim[i] if not math.isnan(best) else best
    return sim[0].copy(), best, count, 0

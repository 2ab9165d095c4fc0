"""The two small minimisers the GMM fit calls thousands of times, at the cost of their arithmetic (private).

The fit solves a few thousand systems of about 20 rows and at most 6 columns (a
non-negative least-squares problem at every time constant Nelder-Mead tries), where
scipy.optimize's argument checks and result objects cost more than the arithmetic:

- :func:`nnls`: ``scipy.optimize.nnls`` on unit-norm columns, its compiled solver
  called directly once the arrays are known to be what nnls would hand it (finite,
  C-ordered float64), with nnls's own errors; the same bits;
- :func:`nelder_mead`: Nelder & Mead's simplex with the coefficients, initial
  simplex, ordering and stopping rule of ``scipy.optimize.minimize(method=
  "Nelder-Mead")`` (reflection 1, expansion 2, contraction 1/2, shrink 1/2; a vertex
  moved by 5 % of each coordinate, or to 0.00025 where it is 0), the same
  floating-point operations in the same order: given the same function values it
  visits the same points (``tests/test_minimize.py`` compares both with scipy).
"""

from __future__ import annotations

import math

import numpy as np

from ._lazy import lazy_import

optimize = lazy_import("scipy.optimize")  # nnls's solver, at the first fit (0.2-0.3 s of imports)

__all__ = ["nelder_mead", "nnls"]

_RHO, _CHI, _PSI, _SIGMA = 1.0, 2.0, 0.5, 0.5  # reflection, expansion, contraction, shrink
_NONZDELT, _ZDELT = 0.05, 0.00025  # the initial simplex: 5 % of a coordinate, or 0.00025 where it is 0


_SOLVER = None  # scipy.optimize.nnls's compiled solver once looked up (False: scipy has none by that name)


def _compiled_nnls():
    """The solver scipy.optimize.nnls hands its checked arrays to, or False (then nnls itself is called)."""
    global _SOLVER
    if _SOLVER is None:
        _SOLVER = getattr(optimize._nnls, "_nnls", False)
    return _SOLVER


def nnls(A, b):
    """min ||A x - b||^2 over x >= 0 by scipy.optimize.nnls, the columns of A scaled to unit norm for the solve.

    Parameters
    ----------
    A : ndarray, shape (m, n)
        float64.
    b : ndarray, shape (m,)
        float64.

    Returns
    -------
    x : ndarray, shape (n,)
    rr : float
        The squared residual norm ``||A x - b||^2``.

    Raises
    ------
    ValueError
        A or b holds an inf or a NaN (nnls's own check).
    """
    scale = np.sqrt(np.add.reduce(A * A, axis=0))  # np.linalg.norm(A, axis=0), without its dispatch
    scale[scale == 0] = 1.0
    As = A / scale
    solver = _compiled_nnls()
    if not solver or not (As.flags.c_contiguous and b.dtype == np.float64 and b.ndim == 1):
        sol, rnorm = optimize.nnls(As, b, maxiter=50 * A.shape[1])
        return sol / scale, rnorm * rnorm
    # nnls's checks: finite values (a finite sum is the quick answer), and the iteration count
    if not math.isfinite(float(np.add.reduce(As.ravel())) + float(np.add.reduce(b))) and not (
            np.isfinite(As).all() and np.isfinite(b).all()):
        raise ValueError("array must not contain infs or NaNs")
    sol, rnorm, info = solver(As, b, 50 * A.shape[1])
    if info == 3:
        raise RuntimeError("Maximum number of iterations reached.")
    return sol / scale, rnorm * rnorm


def nelder_mead(func, x0, xatol, fatol, maxiter):
    """Minimise ``func`` from ``x0`` by Nelder-Mead's simplex (scipy.optimize's rules, see the module docstring).

    Parameters
    ----------
    func : callable
        ``func(x) -> float`` for x an ndarray of shape (N,) (a copy: it may keep or change it).
    x0 : array_like, shape (N,)
        Start.
    xatol, fatol : float
        Stop once every vertex is within xatol of the best in every coordinate and every
        function value within fatol of the best.
    maxiter : int
        Most iterations.

    Returns
    -------
    x : ndarray, shape (N,)
        The best vertex.
    fun : float
        Its function value.
    """
    x0 = np.asarray(x0, dtype=np.float64).flatten()
    N = len(x0)
    sim = np.empty((N + 1, N))
    sim[0] = x0
    for k in range(N):
        y = np.array(x0, copy=True)
        y[k] = (1 + _NONZDELT) * y[k] if y[k] != 0 else _ZDELT
        sim[k + 1] = y
    fsim = np.full((N + 1,), np.inf)
    for k in range(N + 1):
        fsim[k] = func(np.copy(sim[k]))
    ind = fsim.argsort()
    sim, fsim = sim[ind], fsim[ind]
    ind = fsim.argsort()
    sim, fsim = sim[ind], fsim[ind]
    iterations = 1
    while iterations < maxiter:
        if np.abs(sim[1:] - sim[0]).max() <= xatol and np.abs(fsim[0] - fsim[1:]).max() <= fatol:
            break
        xbar = np.add.reduce(sim[:-1], 0) / N
        xr = (1 + _RHO) * xbar - _RHO * sim[-1]
        fxr = func(np.copy(xr))
        shrink = False
        if fxr < fsim[0]:
            xe = (1 + _RHO * _CHI) * xbar - _RHO * _CHI * sim[-1]
            fxe = func(np.copy(xe))
            if fxe < fxr:
                sim[-1], fsim[-1] = xe, fxe
            else:
                sim[-1], fsim[-1] = xr, fxr
        elif fxr < fsim[-2]:
            sim[-1], fsim[-1] = xr, fxr
        elif fxr < fsim[-1]:  # outside contraction
            xc = (1 + _PSI * _RHO) * xbar - _PSI * _RHO * sim[-1]
            fxc = func(np.copy(xc))
            if fxc <= fxr:
                sim[-1], fsim[-1] = xc, fxc
            else:
                shrink = True
        else:  # inside contraction
            xcc = (1 - _PSI) * xbar + _PSI * sim[-1]
            fxcc = func(np.copy(xcc))
            if fxcc < fsim[-1]:
                sim[-1], fsim[-1] = xcc, fxcc
            else:
                shrink = True
        if shrink:
            for j in range(1, N + 1):
                sim[j] = sim[0] + _SIGMA * (sim[j] - sim[0])
                fsim[j] = func(np.copy(sim[j]))
        iterations += 1
        ind = fsim.argsort()
        sim, fsim = sim[ind], fsim[ind]
    return sim[0], float(np.min(fsim))

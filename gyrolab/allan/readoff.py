"""Classic slope read-offs of N, B and K from an Allan deviation curve (IEEE Std 952-1997 Annex C).

A cross-check of :func:`gyrolab.allan.fit.fit_noise_terms`: each term read where
the curve has its slope (-1/2 for N, 0 for B, +1/2 for K), with no stated
confidence.

Public API
----------
read_off_terms(result, tolerance=0.1) -> dict of ReadOff
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._validate import positive
from ..errors import GyrolabError
from ..units import FLICKER_FLOOR as _SQRT_2LN2_PI
from .deviation import AllanResult, readonly

__all__ = ["ReadOff", "read_off_terms"]


@dataclass(frozen=True, eq=False)
class ReadOff:
    """A noise term read off the Allan deviation curve by the classic slope method.

    Attributes
    ----------
    symbol : str
        "N", "B" or "K".
    value : float or None
        The term in base units (N [deg/sqrt(s)], B [deg/s], K [deg/s/sqrt(s)]
        for a rate in deg/s); None when the curve has no such slope region.
    taus : ndarray
        Cluster times whose points were used. [s]
    reason : str or None
        Why value is None, else None.
    """

    symbol: str
    value: float | None
    taus: np.ndarray
    reason: str | None


def read_off_terms(result, *, tolerance=0.1):
    """Classic slope read-offs of N, B and K from an Allan deviation curve (IEEE Std 952 Annex C).

    A cross-check of :func:`gyrolab.allan.fit.fit_noise_terms`. The local log-log slope at each
    point is the central difference over its neighbours (one-sided at the ends).

    - N: the points whose slope is within `tolerance` of -1/2; a line of slope
      -1/2 is fitted to them (log-space mean weighted by edf) and N is its value
      at tau = 1 s.
    - K: likewise with slope +1/2, read at tau = 3 s.
    - B: ``min(sigma) / sqrt(2 ln 2 / pi)`` (= min / 0.664) over the points whose
      slope is within `tolerance` of 0.

    These are read-offs, not bounds at any stated confidence. On an ideal
    curve all three lean high (the points of a slope region still carry some
    of the neighbouring terms, a few % for N and K; white and random-walk
    noise add to the floor), but the minimum of a noisy floor is the lowest of
    several chance values and often falls below the truth: B read this way can
    lie on either side of B. The uncertainties of :func:`gyrolab.allan.fit.fit_noise_terms`
    (method "gmm") are the calibrated statement.

    Parameters
    ----------
    result : AllanResult
    tolerance : float, default 0.1
        Largest distance of a local slope from the ideal one.

    Returns
    -------
    dict of str -> ReadOff
        Keys "N", "B", "K". A missing slope region gives ``value=None`` and a reason.
    """
    if not isinstance(result, AllanResult):
        raise GyrolabError(f"result must be an AllanResult from allan_deviation, got {type(result).__name__}")
    tolerance = positive(tolerance, "tolerance")
    pos = np.asarray(result.deviation) > 0
    tau = np.asarray(result.tau)[pos]
    dev = np.asarray(result.deviation)[pos]
    edf = np.asarray(result.edf)[pos]
    empty = np.zeros(0)
    if tau.size < 2:
        why = "fewer than 2 points with a non-zero deviation: no slope to read"
        return {s: ReadOff(s, None, empty, why) for s in ("N", "B", "K")}
    lt, ld = np.log(tau), np.log(dev)
    slope = np.gradient(ld, lt)
    out = {}
    for s, target, at in (("N", -0.5, 1.0), ("K", 0.5, 3.0)):
        sel = np.abs(slope - target) <= tolerance
        if not sel.any():
            out[s] = ReadOff(s, None, empty, f"no point with local slope {target:+.1f} +- {tolerance:g}")
            continue
        intercept = np.average(ld[sel] - target * lt[sel], weights=edf[sel])
        out[s] = ReadOff(s, float(np.exp(intercept) * at**target), readonly(tau[sel]), None)
    sel = np.abs(slope) <= tolerance
    if sel.any():
        out["B"] = ReadOff("B", float(dev[sel].min() / _SQRT_2LN2_PI), readonly(tau[sel]), None)
    else:
        out["B"] = ReadOff("B", None, empty, f"no flat region (local slope 0 +- {tolerance:g})")
    return {s: out[s] for s in ("N", "B", "K")}

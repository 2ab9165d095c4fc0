"""Noise terms -> the settings of the paper's filter: Q, R, the correlation time T_c.

The one place gyrolab turns an identified noise model (the Allan fit of eq. 14)
into the inputs of the scalar Kalman filter of :mod:`gyrolab.kalman` (eqs.
7-12): the report, the explorer and ``gyrolab characterize`` all call
:func:`qr_from_fit`, and all read the Allan minimum with
:func:`allan_minimum`, one rule.

- :func:`noise_to_qr`: R = N^2/dt, Q = K^2 dt (+ a Gauss-Markov stand-in for
  B), from terms in base units (rate in deg/s);
- :func:`allan_minimum`: the lowest Allan deviation over the cluster times with
  at least :data:`MIN_CLUSTERS_AT_MINIMUM` non-overlapping clusters, and the
  datasheet-style bias instability min / 0.664 (IEEE Std 952-1997, C.1.3);
- :func:`qr_from_fit`: Q and R from a :class:`gyrolab.allan.NoiseFit`, with
  ``T_c = tau_min / 1.89`` at that minimum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ._validate import nonnegative, positive
from .errors import GyrolabError
from .units import FLICKER_FLOOR

__all__ = [
    "MIN_CLUSTERS_AT_MINIMUM",
    "AllanMinimum",
    "FitTuning",
    "allan_minimum",
    "noise_to_qr",
    "qr_from_fit",
]

# Peak of the Allan deviation of a unit-variance first-order Gauss-Markov
# process, max over u = tau/T_c of sqrt((2u - 3 + 4 exp(-u) - exp(-2u)) / u**2)
# (the GM Allan variance of El-Sheimy, Hou & Niu 2008, Table 1), reached at
# u = 1.8926.
_GM_ADEV_PEAK = 0.6173642831444414
_GM_PEAK_TAU = 1.8926178601723587

#: The Allan minimum is searched over cluster times with at least this many
#: non-overlapping clusters (m <= n / 10): beyond, a point has so few degrees
#: of freedom that the lowest of them is mostly chance, and min/0.664 would
#: understate B.
MIN_CLUSTERS_AT_MINIMUM = 10


def noise_to_qr(angle_random_walk, dt, rate_random_walk=0.0, bias_instability=0.0,
                correlation_time=None):
    """Q and R of the paper's filter from identified gyro noise terms.

    Derivation (units: rate in deg/s, dt in s; IEEE Std 952-1997 Annex C
    definitions of N, K, B):

    - R, angle random walk: white rate noise of two-sided PSD N^2 averaged over
      one sample period dt has variance ``R = N^2 / dt``.
    - Q, rate random walk: a rate random walk of intensity K (the integral of
      white noise of PSD K^2) grows by ``K^2 dt`` in variance per sample, which
      is exactly eq. 7's random-walk state with ``Q_K = K^2 dt``.
    - Q, bias instability (optional): flicker noise has no exact
      finite-dimensional model. It is approximated by a first-order
      Gauss-Markov process of correlation time T_c (El-Sheimy, Hou & Niu,
      "Analysis and modeling of inertial sensors using Allan variance", IEEE
      Trans. Instrum. Meas. 57(1), 2008, whose Allan variance of a GM process
      is used here). Its Allan deviation peaks at ``0.6174 sigma`` at
      ``tau = 1.89 T_c``; matching that peak to the flicker floor
      ``sqrt(2 ln 2 / pi) B = 0.6643 B`` gives ``sigma = 1.0760 B``. The GM's
      exact discrete increment variance is
      ``Q_B = sigma^2 (1 - exp(-2 dt / T_c))`` (about ``2 sigma^2 dt / T_c``).
      The paper's state has Phi = 1, not ``exp(-dt / T_c)``, so this term
      only matches the GM on time scales below T_c; it is a tuning aid, not an
      exact model. A reasonable T_c is the cluster time of the Allan minimum
      divided by 1.89.

    ``Q = Q_K + Q_B``.

    Parameters
    ----------
    angle_random_walk : float
        N, > 0. [deg/s/sqrt(Hz)] = [deg/sqrt(s)]
    dt : float
        Sample period, > 0. [s]
    rate_random_walk : float
        K, >= 0. [deg/s/sqrt(s)]
    bias_instability : float
        B, >= 0; if > 0, `correlation_time` is required. [deg/s]
    correlation_time : float or None
        T_c of the Gauss-Markov stand-in for B, > 0. [s]

    Returns
    -------
    q : float
        Q, state increment variance per sample. [(deg/s)^2 per step]
    r : float
        R, measurement noise variance. [(deg/s)^2]

    Raises
    ------
    GyrolabError
        If an argument is out of range, if B > 0 without a correlation time,
        or if Q comes out 0 (no rate random walk and no bias instability): the
        filter needs Q > 0, otherwise its gain decays to 0 and it freezes on
        its first estimate.
    """
    n_arw = positive(angle_random_walk, "angle_random_walk", "deg/s/sqrt(Hz)")
    dt = positive(dt, "dt", "s")
    k_rrw = nonnegative(rate_random_walk, "rate_random_walk", "deg/s/sqrt(s)")
    b = nonnegative(bias_instability, "bias_instability", "deg/s")
    r = n_arw * n_arw / dt
    q = k_rrw * k_rrw * dt
    if b > 0.0:
        if correlation_time is None:
            raise GyrolabError(
                "bias_instability > 0 needs a correlation_time [s] for its Gauss-Markov stand-in; "
                f"take the cluster time of the Allan minimum divided by {_GM_PEAK_TAU:.2f}, "
                "or pass bias_instability=0"
            )
        tc = positive(correlation_time, "correlation_time", "s")
        sigma = b * FLICKER_FLOOR / _GM_ADEV_PEAK
        q += sigma * sigma * -math.expm1(-2.0 * dt / tc)
    elif correlation_time is not None:
        positive(correlation_time, "correlation_time", "s")
    if not q > 0.0:
        raise GyrolabError(
            "q comes out 0 (rate_random_walk = 0 and bias_instability = 0): a constant-rate model "
            "makes the Kalman gain decay to 0 and the filter freeze on its first estimate; pass the "
            "rate_random_walk, or the bias_instability with a correlation_time, of the Allan fit, "
            "or choose a positive q by hand"
        )
    return q, r


@dataclass(frozen=True)
class AllanMinimum:
    """The Allan minimum of a record (see :func:`allan_minimum`).

    Attributes
    ----------
    index : int
        Its position in the AllanResult's arrays.
    tau : float
        Its cluster time. [s]
    deviation : float
        sigma(tau) there. [rate unit, e.g. deg/s]
    ci_low, ci_high : float
        The confidence interval of that point. [rate unit]
    clusters : int
        Non-overlapping clusters at that tau, ``n // m``. [1]
    tau_searched : float
        The longest cluster time searched (the last with at least
        :data:`MIN_CLUSTERS_AT_MINIMUM` clusters). [s]
    """

    index: int
    tau: float
    deviation: float
    ci_low: float
    ci_high: float
    clusters: int
    tau_searched: float

    @property
    def bias_instability(self):
        """min(sigma) / sqrt(2 ln 2 / pi) = min / 0.664, the datasheet-style B (IEEE Std 952 C.1.3).

        An upper bound on B where other terms add at that tau. [rate unit,
        e.g. deg/s: base units]
        """
        return self.deviation / FLICKER_FLOOR


def allan_minimum(result):
    """The Allan minimum: the lowest sigma(tau) with at least 10 clusters.

    The one rule gyrolab uses for "the Allan minimum" (the report's T_c, the
    command line's min/0.664): the minimum over the cluster times with
    ``m * MIN_CLUSTERS_AT_MINIMUM <= n`` (at least 10 non-overlapping
    clusters). Beyond, a point has so few degrees of freedom that the lowest of
    them is mostly chance. If no tau qualifies (a record shorter than 10
    samples per cluster at the first tau) the first tau is taken.

    Parameters
    ----------
    result : gyrolab.allan.AllanResult
        Needs ``tau`` [s], ``m``, ``deviation``, ``ci_low``, ``ci_high``
        [rate unit] and ``n_samples``.

    Returns
    -------
    AllanMinimum
    """
    m = np.asarray(result.m)
    ok = m * MIN_CLUSTERS_AT_MINIMUM <= result.n_samples
    if not ok.any():
        ok[0] = True
    cand = np.flatnonzero(ok)
    k = int(cand[np.argmin(np.asarray(result.deviation)[cand])])
    return AllanMinimum(
        index=k,
        tau=float(result.tau[k]),
        deviation=float(result.deviation[k]),
        ci_low=float(result.ci_low[k]),
        ci_high=float(result.ci_high[k]),
        clusters=int(result.n_samples // max(int(m[k]), 1)),
        tau_searched=float(result.tau[cand[-1]]),
    )


class FitTuning(NamedTuple):
    """Q and R of the paper's filter derived from a noise-term fit (see :func:`qr_from_fit`).

    Attributes
    ----------
    q : float
        Q, state increment variance per sample. [(deg/s)^2 per step]
    r : float
        R, measurement noise variance. [(deg/s)^2]
    correlation_time : float or None
        T_c of the Gauss-Markov stand-in for B; None without B. [s]
    source : str
        How Q and R were derived, a sentence for a report.
    """

    q: float
    r: float
    correlation_time: float | None
    source: str


def qr_from_fit(fit, allan_result):
    """Q and R from a noise-term fit: :func:`noise_to_qr` with every term the fit found.

    ``R = N^2 / dt``; ``Q = K^2 dt`` plus, when the fit found bias instability,
    its Gauss-Markov stand-in with correlation time ``T_c = tau_min / 1.89``,
    tau_min the cluster time of the Allan minimum (:func:`allan_minimum`; see
    :func:`noise_to_qr`). This is the one place gyrolab turns identified noise
    into filter settings: the report, the explorer and ``gyrolab
    characterize`` all call it.

    Parameters
    ----------
    fit : gyrolab.allan.NoiseFit
        Weighted fit with N and any of B, K (base units: rate in deg/s).
    allan_result : gyrolab.allan.AllanResult
        The Allan deviation the fit was made on (gives dt and tau_min).

    Returns
    -------
    FitTuning
        ``q`` [(deg/s)^2 per step], ``r`` [(deg/s)^2], ``correlation_time``
        T_c [s] (None without B) and ``source``, a sentence for a report.

    Raises
    ------
    GyrolabError
        If the fit has no angle random walk (nothing to set R by), or neither K
        nor B (nothing to set Q by).
    """
    dt = float(allan_result.dt)
    n = fit.angle_random_walk
    k = fit.rate_random_walk or 0.0
    b = fit.bias_instability or 0.0
    if not n:
        raise GyrolabError("the fit finds no angle random walk, so R cannot be derived; pass q and r by hand")
    tc = allan_minimum(allan_result).tau / _GM_PEAK_TAU if b > 0 else None
    q, r = noise_to_qr(n, dt, rate_random_walk=k, bias_instability=b, correlation_time=tc)
    parts = ["K^2 dt"] if k > 0 else []
    if tc is not None:
        parts.append(f"a Gauss-Markov stand-in for B (T_c = {tc:.3g} s)")
    return FitTuning(q=q, r=r, correlation_time=tc, source="R = N^2/dt, Q = " + " + ".join(parts))

"""Noise terms -> the settings of the paper's filter: Q, R, the correlation time T_c.

The one place gyrolab turns an identified noise model (the Allan fit of eq. 14,
by default the efficient-GMM fit of :mod:`gyrolab.gmm`) into the inputs of the
scalar Kalman filter of :mod:`gyrolab.kalman` (eqs. 7-12), and the one type of
a filter tuning, :class:`Tuning`: the report, the explorer and ``gyrolab
characterize`` all call :func:`qr_from_fit`, and all read the Allan minimum
with :func:`allan_minimum`, one rule.

- :func:`qr_from_fit`: the rule, Q and R from a :class:`gyrolab.allan.NoiseFit`
  with every term the fit found (N, K, B, Gauss-Markov terms), every time
  constant taken from the fitted terms (:func:`flicker_correlation_time`), none
  from the noisy points of the curve; returns a :class:`Tuning`;
- :func:`noise_to_qr`: the formulas it applies, R = N^2/dt, Q = K^2 dt + the
  increments of fitted Gauss-Markov terms + a Gauss-Markov stand-in for B,
  from terms in base units (rate in deg/s), for a caller that holds the terms
  rather than a fit;
- :func:`allan_minimum`: the lowest Allan deviation over the cluster times with
  at least :data:`MIN_CLUSTERS_AT_MINIMUM` non-overlapping clusters, and the
  datasheet-style read-off min / 0.664 (IEEE Std 952-1997, C.1.3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._validate import nonnegative, positive
from .errors import GyrolabError
from .units import FLICKER_FLOOR

__all__ = [
    "MIN_CLUSTERS_AT_MINIMUM",
    "AllanMinimum",
    "Tuning",
    "allan_minimum",
    "flicker_correlation_time",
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
                correlation_time=None, gauss_markov=()):
    """Q and R of the paper's filter from identified gyro noise terms.

    The formulas; the rule that chooses the terms is :func:`qr_from_fit`, which
    passes every term a fit found. From a fit, call that instead: given N and K
    alone, this leaves out B's stand-in, which is most of Q on a log whose
    Allan floor shows B.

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
      exact model. :func:`flicker_correlation_time` gives T_c from the
      fitted terms.
    - Q, fitted first-order Gauss-Markov terms (``gauss_markov``, e.g. from
      the GMM fit): each adds its exact increment variance
      ``sigma^2 (1 - exp(-2 dt / T_c))``, with the same Phi = 1 caveat.

    ``Q = Q_K + Q_B + sum Q_GM``.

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
    gauss_markov : sequence of (float, float)
        Fitted first-order Gauss-Markov terms as (sigma [deg/s], T_c [s]),
        each > 0.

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
    for sigma, tc in gauss_markov:
        sigma = positive(sigma, "Gauss-Markov sigma", "deg/s")
        tc = positive(tc, "Gauss-Markov correlation time", "s")
        q += sigma * sigma * -math.expm1(-2.0 * dt / tc)
    if not q > 0.0:
        raise GyrolabError(
            "q comes out 0 (rate_random_walk = 0, bias_instability = 0, no Gauss-Markov term): a constant-rate model "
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
        """min(sigma) / sqrt(2 ln 2 / pi) = min / 0.664, the datasheet-style read-off of B (IEEE Std 952 C.1.3).

        A read-off, not a bound: other terms adding at that tau push it above
        B, the minimum of a noisy floor (the lowest of several chance values)
        pulls it below. [rate unit, e.g. deg/s: base units]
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


@dataclass(frozen=True)
class Tuning:
    """The paper's filter tuned from a noise-term fit: Q, R, T_c and what they were derived from.

    gyrolab's one type of a filter tuning. :func:`qr_from_fit` makes it (for
    ``gyrolab characterize`` and the explorer); :func:`gyrolab.paper.tuning_from_fit`
    adds overrides and names the log; the report's tuning node writes it
    (:func:`gyrolab.report.save_tuning`) and every notebook that filters reads
    it back (:func:`gyrolab.report.load_tuning`).

    Attributes
    ----------
    q : float
        Q, state increment variance per sample (eq. 7). [(deg/s)^2 per step]
    r : float
        R, measurement noise variance. [(deg/s)^2]
    correlation_time : float or None
        T_c of the Gauss-Markov stand-in for B; None without B. [s]
    source : str
        How Q and R were derived (and overridden), a sentence for a report.
    terms : dict
        IEEE Std 952 symbol -> value of each term the fit defines (eq. 14), in
        base units (rate in deg/s, e.g. N [deg/s/sqrt(Hz)], K [deg/s/sqrt(s)]).
    allan : gyrolab.allan.AllanResult
        The Allan deviation the terms were fitted to (eq. 13). Not compared:
        two tunings are equal when their numbers are.
    log : str or None
        The static log the terms come from, as it was named; None if not said.
    axis : str or None
        Its gyro axis; None if not said.
    """

    q: float
    r: float
    correlation_time: float | None
    source: str
    terms: dict
    allan: object = field(compare=False, repr=False)
    log: str | None = None
    axis: str | None = None

    @property
    def dt(self):
        """Sample period of the record, the Allan deviation's. [s]"""
        return float(self.allan.dt)


def flicker_correlation_time(fit):
    """T_c of the Gauss-Markov stand-in for a fitted bias instability B, from the fitted terms.

    A first-order Gauss-Markov process can stand in for flicker noise only
    over about a decade of tau; it is placed where the fitted flicker floor
    shows most, the minimum of the fitted white and random-walk parts
    ``N^2/tau + K^2 tau/3``, at ``tau* = sqrt(3) N / K``, clipped to the
    cluster times fitted (the longest one when K = 0). Its Allan peak is at
    ``1.89 T_c`` (:func:`noise_to_qr`), so ``T_c = tau* / 1.89``. Unlike the
    cluster time of the lowest Allan point, this moves smoothly with the
    fitted N and K, not with the chance scatter of the longest points.

    Parameters
    ----------
    fit : gyrolab.allan.NoiseFit
        With N (and K, if any) in base units; its ``tau`` [s] is the range fitted.

    Returns
    -------
    float
        T_c. [s]
    """
    n = fit.angle_random_walk or 0.0
    k = fit.rate_random_walk or 0.0
    lo, hi = float(fit.tau[0]), float(fit.tau[-1])
    tau_star = hi if not (k > 0 and n > 0) else min(max(math.sqrt(3.0) * n / k, lo), hi)
    return tau_star / _GM_PEAK_TAU


def qr_from_fit(fit, allan_result):
    """Q and R from a noise-term fit: :func:`noise_to_qr` with every term the fit found.

    - ``R = N^2 / dt``, N the fit's white level. When the fit models the
      sensor's low-pass (method "gmm", ``fit.lowpass``), N is the white level
      before the filter plus any added after it (e.g. rounding), the
      low-frequency level. The paper's filter has a bandwidth far below the
      low-pass's cutoff (its gain ~ sqrt(Q/R) << 1), so it sees the measurement
      noise's low-frequency spectral density, which a unity-gain low-pass
      leaves at N^2: ``N^2/dt`` is the variance of the white sequence with
      that density. The per-sample variance of low-passed noise
      (``N_f^2 / (2 T)`` for a time constant T > dt) is smaller and would make
      the filter trust each of its correlated samples too much.
    - ``Q = K^2 dt`` plus each fitted Gauss-Markov term's increment variance
      (sigma and T_c as fitted, ``fit.gauss_markov``) plus, when the fit found
      bias instability, its Gauss-Markov stand-in with T_c from
      :func:`flicker_correlation_time` (see :func:`noise_to_qr`).

    This is the one rule by which gyrolab turns identified noise into filter
    settings: the report, the explorer and ``gyrolab characterize`` all call
    it, and so should a user who has a fit (:func:`noise_to_qr` alone leaves
    out B and the Gauss-Markov terms unless they are passed).

    Parameters
    ----------
    fit : gyrolab.allan.NoiseFit
        A fit with N and any of B, K, Gauss-Markov terms (base units: rate in deg/s).
    allan_result : gyrolab.allan.AllanResult
        The Allan deviation the fit was made on (gives dt).

    Returns
    -------
    Tuning
        ``q`` [(deg/s)^2 per step], ``r`` [(deg/s)^2], ``correlation_time``
        T_c of B's stand-in [s] (None without B), ``source``, a sentence
        for a report, the fit's defined ``terms`` and `allan_result`; no
        ``log`` or ``axis``.

    Raises
    ------
    GyrolabError
        If the fit has no angle random walk (nothing to set R by), or none of
        K, B and a Gauss-Markov term (nothing to set Q by).
    """
    dt = float(allan_result.dt)
    n = fit.angle_random_walk
    k = fit.rate_random_walk or 0.0
    b = fit.bias_instability or 0.0
    if not n:
        raise GyrolabError("the fit finds no angle random walk, so R cannot be derived; pass q and r by hand")
    gms = tuple((g["sigma"], g["correlation_time"]) for g in fit.gauss_markov)
    tc = flicker_correlation_time(fit) if b > 0 else None
    q, r = noise_to_qr(n, dt, rate_random_walk=k, bias_instability=b, correlation_time=tc, gauss_markov=gms)
    parts = ["K^2 dt"] if k > 0 else []
    parts += [f"a fitted Gauss-Markov term (sigma = {sig:.3g} deg/s, T_c = {t:.3g} s)" for sig, t in gms]
    if tc is not None:
        parts.append(f"a Gauss-Markov stand-in for B (T_c = {tc:.3g} s from the fitted N and K)")
    r_part = "R = N^2/dt" + (" (N the low-frequency white level; the low-pass is modelled)" if fit.lowpass else "")
    return Tuning(q=q, r=r, correlation_time=tc, source=f"{r_part}, Q = " + " + ".join(parts),
                  terms={s: t.value for s, t in fit.terms.items() if t.defined}, allan=allan_result)

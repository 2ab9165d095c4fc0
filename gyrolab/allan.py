"""Allan deviation with confidence intervals, and the fit of its noise terms (eqs. 13-14).

The paper evaluates its Kalman filter with the non-overlapping Allan variance of
eq. 13 at eight cluster times and fits ``sigma^2(tau) = sum_{n=-2..2} A_n tau^n``
(eq. 14) by least squares. This module computes both, plus what the paper leaves
out: the overlapping estimator (the default), a confidence interval on every
point, the efficient-GMM fit of the noise model with calibrated uncertainties
(the default, :mod:`gyrolab.gmm`), a weighted non-negative least-squares fit,
and the noise terms in three unit systems.

Public API
----------
allan_deviation(rate, dt, taus="octave", ...) -> AllanResult
fit_noise_terms(result, method="gmm", ...) -> NoiseFit
read_off_terms(result) -> dict of ReadOff (classic slope read-offs, a cross-check)
log_taus(n_samples, dt, n_points) -> taus [s] (an n_points log grid)
greenhall_edf(alpha, m, n_phase, d=2, overlapping=True) -> edf (Greenhall & Riley 2004)
convert_term(symbol, value, system, rate_unit) -> (value, unit); UNITS, the table behind it
PAPER_TAUS, GyrolabWarning

Glossary (IEEE Std 952-1997, Annex C; rate in deg/s):
``quantization`` Q [deg], ``angle_random_walk`` N [deg/sqrt(s)] = [deg/s/sqrt(Hz)],
``bias_instability`` B [deg/s], ``rate_random_walk`` K [deg/s/sqrt(s)],
``rate_ramp`` R [deg/s^2].
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from ._lazy import lazy_import
from .units import FLICKER_FLOOR as _SQRT_2LN2_PI
from .units import RATE_UNITS as _RATE_UNITS
from .units import SYSTEMS as _SYSTEMS
from .units import UNITS, convert_term  # noqa: F401 (UNITS, convert_term re-exported)
from .units import term_factor as _factor
from ._validate import as_samples, choice, positive
from .errors import GyrolabError, InputError

_kernels = lazy_import("gyrolab._kernels")  # numba (0.3 s, 0.5 s more at the first call): only computing needs it
gmm = lazy_import("gyrolab.gmm")  # scipy.special: only fit_noise_terms(method="gmm") needs it
noise_models = lazy_import("gyrolab.noise_models")  # a line's Allan variance, for the fits that cannot model it
pd = lazy_import("pandas")  # only the to_frame tables need it (0.4 s)
special = lazy_import("scipy.special")  # only the confidence intervals need it (0.2 s)
optimize = lazy_import("scipy.optimize")  # only method="nnls" needs it (~0.5 s)

__all__ = [
    "PAPER_TAUS",
    "UNITS",
    "AllanResult",
    "GyrolabWarning",
    "NoiseFit",
    "NoiseTerm",
    "ReadOff",
    "allan_deviation",
    "convert_term",
    "fit_noise_terms",
    "greenhall_edf",
    "log_taus",
    "read_off_terms",
]

#: The cluster times of the paper's static experiment (section 5). [s]
PAPER_TAUS = (0.1, 0.2, 0.4, 1.0, 2.0, 4.0, 10.0, 50.0)

#: Fewest cluster means the lag-1 autocorrelation noise identification uses
#: (Riley & Greenhall 2004 recommend about 30).
NOISE_ID_MIN_POINTS = 30

_TAU_GRIDS = ("paper", "octave", "log")
_REL_TAU_TOL = 1e-6


class GyrolabWarning(UserWarning):
    """Something gyrolab changed or dropped on the caller's behalf (taus rounded or dropped, ...)."""


def _readonly(a, dtype=np.float64):
    arr = np.array(a, dtype=dtype)
    arr.flags.writeable = False
    return arr


# ---------------------------------------------------------------------------
# Allan deviation
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class AllanResult:
    """Allan deviation of one rate record, with confidence intervals.

    All arrays have one entry per cluster time kept, in increasing order.

    Attributes
    ----------
    tau : ndarray
        Cluster times ``m * dt``. [s]
    m : ndarray of int
        Cluster sizes. [samples]
    deviation : ndarray
        Allan deviation. [input rate unit, e.g. deg/s]
    ci_low, ci_high : ndarray
        Bounds of the two-sided confidence interval on the deviation at level
        `confidence` (chi-square with `edf` degrees of freedom, NIST SP 1065
        eq. 45). [input rate unit]
    edf : ndarray
        Equivalent degrees of freedom (Greenhall & Riley 2004).
    alpha : ndarray of int
        Power-law noise type used for the edf: rate PSD ~ f^alpha (2 white angle /
        quantisation, 1 flicker angle, 0 white rate = ARW, -1 flicker rate = bias
        instability, -2 random-walk rate = RRW).
    alpha_source : tuple of str
        How each alpha was found: ``"acf"`` (lag-1 autocorrelation at this tau),
        ``"nearest"`` (copied from the nearest identified tau), ``"slope"`` (local
        log-log slope of the curve) or ``"default"`` (0, nothing else possible).
    n_terms : ndarray of int
        Squared differences in each sum (overlapping: n - 2m + 1; non-overlapping: M - 1).
    dt : float
        Sample period. [s]
    n_samples : int
        Length of the rate record.
    overlapping : bool
        Whether the overlapping estimator was used.
    confidence : float
        Confidence level of ``ci_low``..``ci_high``.
    """

    tau: np.ndarray
    m: np.ndarray
    deviation: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    edf: np.ndarray
    alpha: np.ndarray
    alpha_source: tuple
    n_terms: np.ndarray
    dt: float
    n_samples: int
    overlapping: bool
    confidence: float

    @property
    def variance(self):
        """Allan variance ``deviation**2``. [input rate unit^2]"""
        return self.deviation**2

    def to_frame(self):
        """One row per tau: tau_s, adev, adev_lo, adev_hi, avar, edf, alpha, n_terms.

        Returns
        -------
        pandas.DataFrame
        """
        return pd.DataFrame(
            {
                "tau_s": self.tau,
                "adev": self.deviation,
                "adev_lo": self.ci_low,
                "adev_hi": self.ci_high,
                "avar": self.variance,
                "edf": self.edf,
                "alpha": self.alpha,
                "n_terms": self.n_terms,
            }
        )

    def __len__(self):
        return int(self.tau.size)


def log_taus(n_samples, dt, n_points=100):
    """Cluster times on a log grid with about `n_points` distinct cluster sizes.

    The cluster sizes m are log-spaced integers from 1 to ``n_samples // 2``
    (the longest cluster with two clusters in the record); because small m
    collide after rounding, the grid is made denser until `n_points` distinct
    sizes exist (or every m is used when there are fewer than `n_points`).

    Parameters
    ----------
    n_samples : int
        Length of the record the taus are for.
    dt : float
        Sample period. [s]
    n_points : int, default 100
        Number of distinct cluster sizes wanted.

    Returns
    -------
    ndarray
        Cluster times ``m * dt``, increasing. [s]
    """
    n_samples = _positive_int(n_samples, "n_samples")
    dt = positive(dt, "dt", "s")
    n_points = _positive_int(n_points, "n_points")
    return _log_sizes_exact(n_samples // 2, n_points) * dt


def _positive_int(value, name):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < 1:
        raise GyrolabError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _log_sizes(m_max, per_decade):
    if m_max < 1:
        return np.zeros(0, dtype=np.int64)
    decades = math.log10(m_max)
    num = max(2, int(math.ceil(per_decade * decades)) + 1)
    return np.unique(np.round(np.logspace(0.0, decades, num)).astype(np.int64))


def _log_sizes_exact(m_max, n_points):
    if m_max < 1:
        return np.zeros(0, dtype=np.int64)
    if n_points >= m_max:
        return np.arange(1, m_max + 1, dtype=np.int64)
    decades = math.log10(m_max)
    num = n_points
    while True:  # terminates: a dense enough grid hits every integer 1..m_max >= n_points
        ms = np.unique(np.round(np.logspace(0.0, decades, num)).astype(np.int64))
        if ms.size >= n_points:
            return ms
        num += max(1, (n_points - ms.size) // 2)


def _cluster_sizes(taus, n, dt, per_decade):
    """Cluster sizes m for the requested taus; warns about rounding and drops."""
    m_max = n // 2  # two clusters (one difference) at the least, for both estimators
    if isinstance(taus, str):
        choice(taus, _TAU_GRIDS, "taus")
        if taus == "octave":
            return 2 ** np.arange(m_max.bit_length(), dtype=np.int64)
        if taus == "log":
            return _log_sizes(m_max, _positive_int(per_decade, "per_decade"))
        requested = np.asarray(PAPER_TAUS, dtype=np.float64)
    else:
        try:
            requested = np.atleast_1d(np.asarray(taus, dtype=np.float64))
        except (TypeError, ValueError):
            raise GyrolabError(
                f"taus must be one of {', '.join(map(repr, _TAU_GRIDS))} or an array of cluster times [s], "
                f"got {taus!r}"
            ) from None
        if requested.ndim != 1 or requested.size == 0:
            raise GyrolabError(f"taus must be a non-empty 1-D array of cluster times [s], got shape {requested.shape}")
        bad = ~(np.isfinite(requested) & (requested > 0))
        if bad.any():
            raise GyrolabError(f"taus must be positive finite cluster times [s]; got {requested[bad][:5].tolist()}")
    ms = np.maximum(np.round(requested / dt), 1.0).astype(np.int64)
    changed = np.abs(ms * dt - requested) > _REL_TAU_TOL * requested
    if changed.any():
        pairs = ", ".join(
            f"{t:g} s -> {m * dt:g} s (m = {m})" for t, m in zip(requested[changed][:8], ms[changed][:8])
        )
        more = "" if changed.sum() <= 8 else f" and {changed.sum() - 8} more"
        warnings.warn(
            f"taus rounded to whole multiples of dt = {dt:g} s: {pairs}{more}",
            GyrolabWarning,
            stacklevel=3,
        )
    too_long = ms > m_max
    if too_long.any():
        dropped = ", ".join(f"{t:g}" for t in requested[too_long][:8])
        more = "" if too_long.sum() <= 8 else f" and {too_long.sum() - 8} more"
        record = n * dt
        if m_max >= 1:
            limit = f"tau <= {m_max * dt:g} s (m <= n/2 = {m_max})"
        else:
            limit = "at least 2 samples"
        warnings.warn(
            f"dropped taus {dropped}{more} s: each needs at least 2 clusters, i.e. {limit}, "
            f"and the record is only n*dt = {n} * {dt:g} s = {record:g} s long",
            GyrolabWarning,
            stacklevel=3,
        )
        ms = ms[~too_long]
    if ms.size == 0:
        raise InputError(
            f"no tau is short enough for a record of n*dt = {n} * {dt:g} s = {n * dt:g} s "
            f"(the longest usable tau is n/2 * dt = {m_max * dt:g} s)",
            "ask for shorter taus or record a longer log",
        )
    return np.unique(ms)


#: Public name of the cluster-size rule, for gyrolab.streaming (same taus, warnings and drops).
cluster_sizes = _cluster_sizes


def _noise_types(rho, d, ms, avar):
    """Integer noise type alpha per tau and how it was found (see allan_deviation's Notes)."""
    ok = d >= 0
    alpha = np.zeros(ms.size, dtype=np.int64)
    source = np.array(["default"] * ms.size, dtype=object)
    if ok.any():
        # allantools: alpha_int = int(-round(2 rho) - 2 d) (numpy rounds half to even)
        a = -np.round(2.0 * rho[ok]) - 2.0 * d[ok]
        alpha[ok] = np.clip(a, -2, 2).astype(np.int64)
        source[ok] = "acf"
        good = np.flatnonzero(ok)
        logm = np.log(ms.astype(np.float64))
        for k in np.flatnonzero(~ok):
            nearest = good[np.argmin(np.abs(logm[good] - logm[k]))]
            alpha[k] = alpha[nearest]
            source[k] = "nearest"
        return alpha, tuple(source)
    pos = np.flatnonzero(avar > 0)
    if pos.size >= 2:
        lt = np.log(ms[pos].astype(np.float64))
        lv = np.log(avar[pos])
        mu = np.gradient(lv, lt)
        alpha[pos] = np.clip(np.round(-mu - 1.0), -2, 2).astype(np.int64)
        source[pos] = "slope"
    return alpha, tuple(source)


# Greenhall & Riley (2004), "Uncertainty of stability variances based on finite
# differences", for the unmodified variances (filter factor F = m): the edf of a
# d-th difference variance of N phase points at averaging factor m, for power-law
# noise of type alpha (rate PSD ~ f^alpha), estimated with stride S (1, or m for
# the overlapping estimator). Its tables 2 and 3 give the large-M asymptotes.
_GREENHALL_JMAX = 100
_GREENHALL_TABLE2 = {  # (alpha, d) -> (a0, a1), unmodified variances
    (2, 1): (3.0 / 2.0, 1.0 / 2.0), (2, 2): (35.0 / 18.0, 1.0),
    (1, 1): (78.6, 25.2), (1, 2): (790.0, 410.0),
    (0, 1): (2.0 / 3.0, 1.0 / 6.0), (0, 2): (2.0 / 3.0, 1.0 / 3.0),
    (-1, 2): (0.852, 0.375), (-2, 2): (1.079, 0.368),
}
_GREENHALL_TABLE3 = {1: (6.0, 4.0), 2: (15.23, 12.0)}  # alpha = 1, d -> (b0, b1)


def _greenhall_sw(t, alpha):
    """Greenhall's eq. 7: the generalised autocovariance kernel sw(t) of noise type alpha."""
    t = np.asarray(t, dtype=np.float64)
    if alpha == 2:
        return -np.abs(t)
    if alpha == 0:
        return np.abs(t**3)
    if alpha == -2:
        return np.abs(t**5)
    power = {1: 2, -1: 4}[alpha]  # t^2 ln|t| and t^4 ln|t|, 0 at t = 0
    with np.errstate(divide="ignore", invalid="ignore"):
        out = t**power * np.log(np.abs(t))
    return np.where(t == 0.0, 0.0, out)


def _greenhall_sx(t, F, alpha):
    """Greenhall's eq. 8: sx(t), the kernel after the F-point averaging filter (F = inf: the limit)."""
    if F == math.inf:
        return _greenhall_sw(t, alpha + 2)
    a = 2 * _greenhall_sw(t, alpha)
    b = _greenhall_sw(t - 1.0 / F, alpha)
    c = _greenhall_sw(t + 1.0 / F, alpha)
    return F**2 * (a - b - c)


def _greenhall_sz(t, F, alpha, d):
    """Greenhall's eq. 9: sz(t), the kernel of the d-th difference (d = 1 or 2)."""
    sx = lambda u: _greenhall_sx(u, F, alpha)  # noqa: E731
    if d == 1:
        return 2 * sx(t) - sx(t - 1.0) - sx(t + 1.0)
    return 6 * sx(t) - 4 * sx(t - 1.0) - 4 * sx(t + 1.0) + sx(t - 2.0) + sx(t + 2.0)


def _greenhall_basic_sum(J, M, S, F, alpha, d):
    """Greenhall's eq. 10, the basic sum over lags j = 0 .. J of sz(j/S)^2."""
    first = float(_greenhall_sz(0.0, F, alpha, d)) ** 2
    second = (1 - float(J) / float(M)) * float(_greenhall_sz(float(J) / float(S), F, alpha, d)) ** 2
    j = np.arange(1, int(J), dtype=np.float64)
    third = float(np.sum(2 * (1.0 - j / float(M)) * _greenhall_sz(j / float(S), F, alpha, d) ** 2))
    return first + second + third


def greenhall_edf(alpha, m, n_phase, *, d=2, overlapping=True):
    """Equivalent degrees of freedom of an Allan-type variance (Greenhall & Riley 2004).

    The unmodified d-th difference variance (d = 2: the Allan variance of eq. 13,
    d = 1: the first-difference variance) of `n_phase` phase points at averaging
    factor `m`, for power-law noise of type `alpha`, overlapping (stride 1 sample)
    or not (stride m). Greenhall's cases 2-4: the exact basic sum (his eq. 10)
    for short records, his Table 2/3 asymptotes for long ones. NIST SP 1065
    section 5.3 describes the same algorithm; ``allantools.edf_greenhall`` with
    ``modified=False`` implements it too (the tests compare the two).

    Parameters
    ----------
    alpha : int
        Noise type, rate PSD ~ f^alpha: 2 white angle (or quantisation), 1
        flicker angle, 0 white rate (ARW), -1 flicker rate (bias instability),
        -2 random-walk rate (RRW). Needs ``alpha + 2 d > 1``.
    m : int
        Averaging factor (tau = m * dt). [samples]
    n_phase : int
        Phase points: one more than the rate samples. [samples]
    d : {1, 2}
        Difference order.
    overlapping : bool
        Overlapping estimator (NIST SP 1065 eq. 11) or non-overlapping (eq. 13).

    Returns
    -------
    float or None
        The edf; None where Greenhall's algorithm has no case (alpha = 2 with
        ceil(M/S) <= d, i.e. fewer than about d + 1 clusters).

    Raises
    ------
    GyrolabError
        For alpha, d or m out of range.
    """
    alpha, m, d = int(alpha), int(m), int(d)
    if d not in (1, 2) or alpha not in (-2, -1, 0, 1, 2) or alpha + 2 * d <= 1:
        raise GyrolabError(f"Greenhall's edf needs d in (1, 2), alpha in -2..2 and alpha + 2 d > 1; "
                           f"got alpha = {alpha}, d = {d}")
    if m < 1:
        raise GyrolabError(f"m must be a whole number >= 1 [samples], got {m}")
    F, S = m, (m if overlapping else 1)
    L = m / F + m * d  # length of the filter applied to the phase samples
    M = 1 + math.floor(S * (n_phase - L) / m)
    J = min(M, (d + 1) * S)
    r = M / S
    if alpha <= 0:  # case 2
        if J <= _GREENHALL_JMAX:
            f = m if m * (d + 1) <= _GREENHALL_JMAX else math.inf
            inv = _greenhall_basic_sum(J, M, S, f, alpha, d) / (float(_greenhall_sz(0.0, f, alpha, d)) ** 2 * M)
        elif r > d + 1:
            a0, a1 = _GREENHALL_TABLE2[alpha, d]
            inv = (1.0 / r) * (a0 - a1 / r)
        else:
            s_prime = _GREENHALL_JMAX / r
            inv = (_greenhall_basic_sum(_GREENHALL_JMAX, _GREENHALL_JMAX, s_prime, math.inf, alpha, d)
                   / (float(_greenhall_sz(0.0, math.inf, alpha, d)) ** 2 * _GREENHALL_JMAX))
    elif alpha == 1:  # case 3
        b0, b1 = _GREENHALL_TABLE3[d]
        if J <= _GREENHALL_JMAX:
            inv = _greenhall_basic_sum(J, M, S, m, 1, d) / (float(_greenhall_sz(0.0, m, 1, d)) ** 2 * M)
        elif r > d + 1:
            a0, a1 = _GREENHALL_TABLE2[1, d]
            inv = (1.0 / ((b0 + b1 * np.log(m)) ** 2 * r)) * (a0 - a1 / r)
        else:
            s_prime = _GREENHALL_JMAX / r
            inv = (_greenhall_basic_sum(_GREENHALL_JMAX, _GREENHALL_JMAX, s_prime, s_prime, 1, d)
                   / ((b0 + b1 * np.log(m)) ** 2 * _GREENHALL_JMAX))
    else:  # case 4, alpha = 2
        if math.ceil(r) <= d:
            return None
        a0 = math.comb(4 * d, 2 * d) / math.comb(2 * d, d) ** 2
        inv = (1.0 / M) * (a0 - (d / 2.0) / r)
    return 1.0 / float(inv)


def _fallback_edf(alpha, m, n, overlapping, n_terms):
    """Simple edf where Greenhall's algorithm has no case (alpha = 2, fewer than ~3 clusters)."""
    if overlapping:
        big_n = n + 1.0  # phase points
        return (big_n + 1.0) * (big_n - 2.0 * m) / (2.0 * (big_n - m))  # NIST SP 1065 Table 5, white PM
    return float(n_terms)


def _edfs(alpha, ms, n, overlapping, n_terms):
    edf = np.empty(ms.size)
    for k, (a, m) in enumerate(zip(alpha, ms)):
        value = greenhall_edf(a, m, n + 1, d=2, overlapping=overlapping)
        edf[k] = _fallback_edf(int(a), int(m), n, overlapping, n_terms[k]) if value is None else value
    return edf


def _chi2_bounds(dev, edf, confidence):
    # scipy.special, not scipy.stats: the same inverse of the regularised incomplete
    # gamma function (chi2.ppf(p, k) = 2 gammaincinv(k/2, p)), without the ~1 s that
    # importing scipy.stats costs every notebook process

    tail = 0.5 * (1.0 - confidence)
    lo = dev * np.sqrt(edf / (2.0 * special.gammainccinv(0.5 * edf, tail)))  # NIST SP 1065 eq. 45
    hi = dev * np.sqrt(edf / (2.0 * special.gammaincinv(0.5 * edf, tail)))
    return lo, hi


def allan_deviation(rate, dt, taus="octave", *, overlapping=True, per_decade=10, confidence=0.683):
    """Allan deviation of a rate record, with confidence intervals (eq. 13; NIST SP 1065 eq. 11).

    Parameters
    ----------
    rate : array_like, shape (n,)
        Angular rate samples, evenly spaced. [deg/s] (any unit works: the
        deviation comes out in the input's unit)
    dt : float
        Sample period. [s]
    taus : {"octave", "log", "paper"} or array_like, default "octave"
        Cluster times. ``"octave"``: m = 1, 2, 4, ... samples; ``"log"``:
        log-spaced distinct integers m with `per_decade` points per decade;
        ``"paper"``: :data:`PAPER_TAUS` (0.1 ... 50 s); or explicit cluster times
        [s]. Each tau is rounded to a whole number of samples m = round(tau/dt)
        >= 1 (a :class:`GyrolabWarning` says so when that moves tau by more than
        1e-6 relative) and duplicated m are merged. Taus that leave fewer than two
        clusters (m > n/2) are dropped with a warning. For a fixed number of
        points use :func:`log_taus`, e.g. ``taus=log_taus(n, dt, 100)``.
    overlapping : bool, default True
        True: the maximal-overlap estimator (NIST SP 1065 eq. 11), which uses
        every cluster start and so has a lower variance (more equivalent degrees
        of freedom) than the non-overlapping one from the same data; recommended.
        False: the paper's eq. 13, non-overlapping clusters, ``sigma^2 = 1/(2(M-1))
        sum_j (eta_{j+1} - eta_j)^2`` over M cluster means eta_j.
    per_decade : int, default 10
        Points per decade for ``taus="log"``.
    confidence : float, default 0.683
        Two-sided confidence level of ``ci_low``..``ci_high`` (0.683: 1 sigma).

    Returns
    -------
    AllanResult
        tau [s], deviation, ci_low, ci_high, edf, alpha, n_terms, ...

    Raises
    ------
    InputError
        Empty, too short, not 1-D, NaN or inf samples; no tau fits the record.
    GyrolabError
        dt <= 0, an unknown taus string, non-positive taus, confidence outside (0, 1).

    Notes
    -----
    Computation: the cumulative sum ``S`` of the mean-removed rate is formed once
    (removing the mean keeps ``S`` small, hence precise; the Allan variance does
    not change with a constant), then compiled kernels (numba, both cores) sum
    ``(S[i+2m] - 2 S[i+m] + S[i])**2`` with stride 1 (overlapping, ``n - 2m + 1``
    terms, block by block over i with every tau per block) or m
    (non-overlapping, ``M - 1`` terms, M = n // m); ``sigma^2 = sum / (2 m^2
    n_terms)``. Memory: one float64 array of n + 1 values besides the input (a
    float64 input is used in place; any other dtype is converted first).

    Confidence intervals: the equivalent degrees of freedom come from
    Greenhall & Riley's algorithm (:func:`greenhall_edf`, d = 2, N = n + 1
    phase points) for the noise type alpha at each tau, and the bounds from the
    chi-square distribution (NIST SP 1065 eq. 45). alpha is found by lag-1
    autocorrelation noise identification (Riley & Greenhall 2004; the algorithm
    of ``allantools.autocorr_noise_id(data_type="freq")``, computed in one pass
    from ``S``): the rate is averaged in non-overlapping clusters of m samples, a
    least-squares line is removed, and the series is differenced (at most twice)
    until ``rho = r1/(1 + r1) < 0.25``; ``alpha = -round(2 rho) - 2 d``, clipped
    to [-2, 2]. Where fewer than 30 cluster means exist (m > n/30) alpha is taken
    from the nearest tau that could be identified; if none could (n < 30 m for
    every m), from the local log-log slope of the curve, ``sigma^2 ~ tau^mu``,
    alpha = -mu - 1 rounded and clipped to [-2, 2]; failing that alpha = 0.
    Where Greenhall's algorithm has no case (alpha = 2 with fewer than about
    three clusters) the edf is NIST SP 1065 Table 5's white-PM formula
    ``(N+1)(N-2m)/(2(N-m))`` (overlapping) or ``n_terms`` (non-overlapping).
    ``alpha_source`` records which rule gave each alpha.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> res = allan_deviation(0.05 * rng.standard_normal(100_000), 0.01)
    >>> round(float(res.deviation[0] * np.sqrt(res.tau[0] / 0.01)), 2)  # white: sigma * sqrt(dt / tau)
    0.05
    """
    y = as_samples(rate, "rate", min_len=2)
    dt, overlapping, confidence = allan_options(dt, overlapping, confidence)
    n = y.size
    ms = _cluster_sizes(taus, n, dt, per_decade)
    if not math.isfinite(float(ms[-1]) * n * dt):
        raise GyrolabError(f"dt = {dt:g} s is too long: the cluster times (up to {float(ms[-1]):g} dt) and the log's "
                           "length exceed the float64 range; check the sample rate [Hz] and the time unit")

    S = np.empty(n + 1)
    _kernels.centred_cumsum(y, float(np.mean(y)), S)
    sums = _kernels.second_difference_sums(S, ms, overlapping)
    rho, d = _kernels.lag1_noise_id(S, ms, NOISE_ID_MIN_POINTS, 2)
    del S
    return allan_result(ms, sums, rho, d, n, dt, overlapping, confidence)


def allan_options(dt, overlapping, confidence):
    """`dt`, `overlapping` and `confidence` of :func:`allan_deviation`, checked.

    Returns
    -------
    (float, bool, float)

    Raises
    ------
    GyrolabError
        As :func:`allan_deviation` says.
    """
    dt = positive(dt, "dt", "s")
    if not isinstance(overlapping, (bool, np.bool_)):
        raise GyrolabError(f"overlapping must be True or False, got {overlapping!r}")
    try:
        confidence = float(confidence)
    except (TypeError, ValueError):
        raise GyrolabError(f"confidence must be a number in (0, 1), got {confidence!r}") from None
    if not 0.0 < confidence < 1.0:
        raise GyrolabError(f"confidence must be in (0, 1), e.g. 0.683 for 1 sigma or 0.95, got {confidence!r}")
    return dt, bool(overlapping), confidence


def allan_result(ms, sums, rho, d, n, dt, overlapping, confidence):
    """The :class:`AllanResult` from the sums of squared second differences and the noise identification.

    The second half of :func:`allan_deviation`, shared with
    :func:`gyrolab.streaming.streaming_allan`, which computes the same inputs
    from blocks of a record.

    Parameters
    ----------
    ms : ndarray of int
        Cluster sizes, increasing. [samples]
    sums : ndarray
        ``sum (S[i+2m] - 2 S[i+m] + S[i])**2`` per m (NIST SP 1065 eq. 11 or
        the paper's eq. 13 without the normalisation). [rate unit^2 samples^2]
    rho, d : ndarray
        Lag-1 noise identification per m (``_kernels.lag1_noise_id``; d = -1
        where undefined).
    n : int
        Record length. [samples]
    dt : float
        Sample period. [s]
    overlapping : bool
    confidence : float

    Returns
    -------
    AllanResult
    """
    n_terms = (n - 2 * ms + 1) if overlapping else (n // ms - 1)
    avar = sums / (2.0 * ms.astype(np.float64) ** 2 * n_terms)
    overflow = ~np.isfinite(avar)
    if overflow.any():
        # caught here, where it arises: the noise identification and the edf would fail on it obscurely
        raise GyrolabError(
            f"the Allan variance overflows the float64 range at tau = {float(ms[overflow][0]) * dt:g} s (sums of "
            "squared cluster differences exceed 1.8e308: samples near 1e150 or beyond); check the rate column and "
            "its unit, or remove the corrupt samples"
        )
    dev = np.sqrt(avar)

    alpha, source = _noise_types(rho, d, ms, avar)
    edf = _edfs(alpha, ms, n, bool(overlapping), n_terms)
    lo, hi = _chi2_bounds(dev, edf, confidence)
    return AllanResult(
        tau=_readonly(ms * dt),
        m=_readonly(ms, np.int64),
        deviation=_readonly(dev),
        ci_low=_readonly(lo),
        ci_high=_readonly(hi),
        edf=_readonly(edf),
        alpha=_readonly(alpha, np.int64),
        alpha_source=source,
        n_terms=_readonly(n_terms, np.int64),
        dt=dt,
        n_samples=int(n),
        overlapping=bool(overlapping),
        confidence=confidence,
    )


# ---------------------------------------------------------------------------
# Units
# ---------------------------------------------------------------------------

# ---------------------------------------------------------------------------
# Noise-term fit (eq. 14)
# ---------------------------------------------------------------------------

# symbol -> (name, power n of tau, c) with A_n = c * term^2 (IEEE Std 952-1997 Annex C)
_TERMS = {
    "Q": ("quantization", -2, 3.0),
    "N": ("angle_random_walk", -1, 1.0),
    "B": ("bias_instability", 0, _SQRT_2LN2_PI**2),  # 2 ln2 / pi
    "K": ("rate_random_walk", 1, 1.0 / 3.0),
    "R": ("rate_ramp", 2, 0.5),
}
_METHODS = ("gmm", "nnls", "ols")
_GMM_TERMS = ("Q", "N", "B", "K", "GM")  # gmm's default candidates


@dataclass(frozen=True)
class NoiseTerm:
    """One fitted noise term.

    Attributes
    ----------
    symbol : str
        IEEE Std 952 symbol: Q, N, B, K or R.
    name : str
        API name: quantization, angle_random_walk, bias_instability,
        rate_random_walk, rate_ramp.
    power : int
        n of the tau^n coefficient A_n it maps from (eq. 14).
    coefficient, coefficient_error : float
        A_n and its 1-sigma standard error. [rate unit^2 * s^-n]
    value : float or None
        The term in base units (see :data:`UNITS`); None when undefined (an OLS
        fit gave A_n < 0: no real term has a negative variance).
    uncertainty : float or None
        Its 1-sigma uncertainty in base units (delta method); None when the term
        is undefined or sits at the non-negativity bound (value 0).
    defined : bool
        False when A_n < 0.
    note : str
        Why a value or uncertainty is missing, else "".
    rate_unit : str
        Unit of the rate the fit was made on.
    upper_limit : float or None
        One-sided 95 % upper limit in base units, given (method "gmm") instead
        of an uncertainty when the term is absent from the selected model or at
        its bound, and beside value and uncertainty when the term is present
        but not significant (value below 2 sigma); None otherwise.
    """

    symbol: str
    name: str
    power: int
    coefficient: float
    coefficient_error: float | None
    value: float | None
    uncertainty: float | None
    defined: bool
    note: str
    rate_unit: str = "deg/s"
    upper_limit: float | None = None

    def in_units(self, system="datasheet"):
        """The term in another unit system (see :data:`UNITS`).

        Parameters
        ----------
        system : {"base", "datasheet", "si"}, default "datasheet"

        Returns
        -------
        (float or None, float or None, str)
            Value, 1-sigma uncertainty (None stays None) and unit.
        """
        choice(system, _SYSTEMS, "unit system")
        factor, unit = _factor(self.symbol, system, self.rate_unit)
        scale = (lambda v: None if v is None else factor * v)
        return scale(self.value), scale(self.uncertainty), unit

    def upper_limit_in(self, system="datasheet"):
        """The one-sided 95 % upper limit in a unit system, or None (see `upper_limit`).

        Parameters
        ----------
        system : {"base", "datasheet", "si"}, default "datasheet"

        Returns
        -------
        (float or None, str)
        """
        choice(system, _SYSTEMS, "unit system")
        factor, unit = _factor(self.symbol, system, self.rate_unit)
        return (None if self.upper_limit is None else factor * self.upper_limit), unit


@dataclass(frozen=True, eq=False)
class NoiseFit:
    """Result of :func:`fit_noise_terms`.

    Attributes
    ----------
    method : str
        "gmm", "nnls" or "ols".
    terms : dict of str -> NoiseTerm
        The fitted terms by symbol, in the order Q, N, B, K, R.
    coefficients : dict of int -> float
        A_n of eq. 14 for the fitted powers n. [rate unit^2 * s^-n]
    coefficient_errors : dict of int -> float or None
        Their 1-sigma standard errors (None at the NNLS bound).
    tau : ndarray
        Cluster times used. [s]
    chi2 : float
        Sum of squared weighted residuals (weights 1/standard error of sigma^2).
    dof : int
        Points used minus coefficients fitted (free ones, for NNLS).
    rate_unit : str
        Unit of the rate the fit was made on.
    model : str or None
        Method "gmm": the selected model, e.g. "LP+N+B+K+GM" (see
        :mod:`gyrolab.gmm`); None for the other methods.
    candidates : tuple of gyrolab.gmm.Candidate
        Method "gmm": every candidate model with its J, dof, p-value and
        selection criterion, the selected one first.
    gauss_markov : tuple of dict
        Method "gmm": the first-order Gauss-Markov terms of the selected model,
        each ``{"sigma", "sigma_uncertainty"}`` [rate unit] and
        ``{"correlation_time", "correlation_time_uncertainty"}`` [s].
    lowpass : dict or None
        Method "gmm": the modelled short-tau roll-off, ``{"time_constant",
        "time_constant_uncertainty"}`` [s] and ``{"white_after_filter"}``
        [rate unit * sqrt(s)], or None when not modelled.
    rolloff : str or None
        Method "gmm": how the short-tau roll-off was handled (modelled,
        excluded from tau_min on, or not needed).
    tau_min : float or None
        Method "gmm": the shortest cluster time fitted. [s]
    p_value : float or None
        Method "gmm": J test of the selected model (chi2 with dof degrees of freedom).
    inflation : float
        Factor the covariance was multiplied by (J/dof when the model is
        rejected at 1 %, method "gmm"; gyrolab.gmm.REJECT_LEVEL); 1 otherwise.
    gmm : gyrolab.gmm.GmmFit or None
        Method "gmm": the full estimator result.
    lines : tuple of dict
        Method "gmm": the spectral lines modelled, each ``{"kind"}`` ("SIN" a
        sinusoid, "OSC" a stochastic oscillator), ``{"frequency", "width"}``
        [Hz] (width: FWHM, 0 when unresolved), ``{"rms", "rms_uncertainty"}``
        (the Allan fit's) and ``{"spectral_rms"}`` (the spectrum's excess)
        [rate unit], ``{"peak_ratio", "p_value"}`` and a ``{"note"}``.
    excluded : tuple of dict
        Cluster-time ranges left out of the fit, each ``{"tau_min",
        "tau_max"}`` [s] and ``{"why"}``.
    """

    method: str
    terms: dict
    coefficients: dict
    coefficient_errors: dict
    tau: np.ndarray
    chi2: float
    dof: int
    rate_unit: str = "deg/s"
    model: str | None = None
    candidates: tuple = ()
    gauss_markov: tuple = ()
    lowpass: dict | None = None
    rolloff: str | None = None
    tau_min: float | None = None
    p_value: float | None = None
    inflation: float = 1.0
    gmm: object = None
    lines: tuple = ()
    excluded: tuple = ()

    def _value(self, symbol):
        term = self.terms.get(symbol)
        return None if term is None else term.value

    @property
    def quantization(self):
        """Q in base units [deg], or None if not fitted or undefined."""
        return self._value("Q")

    @property
    def angle_random_walk(self):
        """N in base units [deg/sqrt(s)] = [deg/s/sqrt(Hz)], or None if not fitted or undefined."""
        return self._value("N")

    @property
    def bias_instability(self):
        """B in base units [deg/s], or None if not fitted or undefined."""
        return self._value("B")

    @property
    def rate_random_walk(self):
        """K in base units [deg/s/sqrt(s)], or None if not fitted or undefined."""
        return self._value("K")

    @property
    def rate_ramp(self):
        """R in base units [deg/s^2], or None if not fitted or undefined."""
        return self._value("R")

    def predict_variance(self, tau):
        """Fitted Allan variance ``sum_n A_n tau^n`` (eq. 14); may be < 0 for an OLS fit.

        Parameters
        ----------
        tau : array_like
            Cluster times. [s]

        Returns
        -------
        ndarray
            [rate unit^2]
        """
        t = _positive_taus(tau)
        if self.gmm is not None:
            return self.gmm.mean(t)
        return sum(a * t**p for p, a in self.coefficients.items())

    def predict(self, tau):
        """Fitted Allan deviation at `tau`.

        Where an OLS fit's variance is negative the deviation does not exist:
        those entries are NaN and a :class:`GyrolabWarning` names the taus.

        Parameters
        ----------
        tau : array_like
            Cluster times. [s]

        Returns
        -------
        ndarray
            [rate unit]
        """
        var = np.atleast_1d(self.predict_variance(tau))
        neg = var < 0
        out = np.full(var.shape, np.nan)
        out[~neg] = np.sqrt(var[~neg])
        if neg.any():
            t = np.atleast_1d(_positive_taus(tau))
            warnings.warn(
                f"the {self.method} fit's Allan variance is negative at {neg.sum()} taus "
                f"({t[neg][0]:g} ... {t[neg][-1]:g} s): deviation set to NaN there; use method='gmm' or 'nnls'",
                GyrolabWarning,
                stacklevel=2,
            )
        return out

    def components(self, tau):
        """Every component of the fitted model, with its own Allan deviation curve, in the model's order.

        The one list the outputs draw and label (labels and colours by kind:
        :mod:`gyrolab.components`). Method "gmm": the components of the
        selected model, keyed as :meth:`gyrolab.gmm.GmmFit.component_means`
        keys them ("N", "B", "K", "GM1", "GM2", "LP", ...; the low-passed white
        noise LP is its own component, N then the white noise added after the
        filter); a term at its bound has a curve of zeros. Other methods: the
        fitted terms by symbol, a term with A_n < 0 (OLS) a curve of NaN.

        Parameters
        ----------
        tau : array_like
            Cluster times. [s]

        Returns
        -------
        dict of str -> (gyrolab.gmm.Component, ndarray)
            Key -> the component (kind, coefficient in base units: term^2 for
            Q, N, B, K, R, the variance of a GM term, the white level N_f^2 of
            LP; time constant tc [s]) and its deviation ``sqrt(E sigma^2(tau))``
            alone. [rate unit]
        """
        t = _positive_taus(tau)
        if self.gmm is not None:
            means = self.gmm.component_means(t)  # one key per component, in the order of the components
            return {key: (c, np.sqrt(np.maximum(v, 0.0)))
                    for (key, v), c in zip(means.items(), self.gmm.components, strict=True)}
        out = {}
        for s, term in self.terms.items():
            c = _TERMS[s][2]  # A_n = c * term^2
            error = None if term.coefficient_error is None else term.coefficient_error / c
            a = term.coefficient * t**term.power
            curve = np.sqrt(a) if term.coefficient >= 0 else np.full(t.shape, np.nan)
            out[s] = (gmm.Component(s, term.coefficient / c, error), curve)
        return out

    def predict_terms(self, tau):
        """Each component's own deviation curve, for plotting: :meth:`components` without the parameters.

        Terms with A_n < 0 (OLS) have no curve and are left out; the low-pass
        (method "gmm") is its own curve "LP", no longer inside "N".

        Parameters
        ----------
        tau : array_like
            Cluster times. [s]

        Returns
        -------
        dict of str -> ndarray
            By component key ("N", "B", "GM1", "LP", ...). [rate unit]
        """
        return {key: curve for key, (_, curve) in self.components(tau).items() if not np.isnan(curve).any()}

    def table(self, system="datasheet"):
        """The terms in one unit system: a DataFrame indexed by symbol.

        Parameters
        ----------
        system : {"datasheet", "si", "base"}
            Datasheet units (N [deg/sqrt(h)], B [deg/h], K [deg/h/sqrt(h)], ...),
            SI, or the rate record's base units (see :data:`UNITS`).

        Returns
        -------
        pandas.DataFrame
            Columns term, value, uncertainty (1 sigma), unit, note.
        """
        frame = self.to_frame()
        frame = frame[frame["system"] == choice(system, _SYSTEMS, "unit system")]
        return frame.set_index("symbol")[["term", "value", "uncertainty", "unit", "note"]]

    def to_frame(self):
        """Tidy table: one row per fitted term and unit system.

        Columns: term, symbol, system ("base", "datasheet", "si"), value,
        uncertainty (1 sigma), unit, defined, note, upper_limit (one-sided
        95 %, method "gmm", where the term is absent or at its bound). Missing
        values (undefined terms, uncertainties at the NNLS bound) are
        ``pd.NA`` with the reason in ``note``.

        Returns
        -------
        pandas.DataFrame
        """
        rows = []
        for term in self.terms.values():
            for system in _SYSTEMS:
                value, unc, unit = term.in_units(system)
                rows.append(
                    {
                        "term": term.name,
                        "symbol": term.symbol,
                        "system": system,
                        "value": value,
                        "uncertainty": unc,
                        "unit": unit,
                        "defined": term.defined,
                        "note": term.note,
                        "upper_limit": term.upper_limit_in(system)[0],
                    }
                )
        frame = pd.DataFrame(rows)
        for col in ("value", "uncertainty", "upper_limit"):
            frame[col] = pd.array(frame[col].tolist(), dtype="Float64")
        return frame


def _density_factor(tau):
    """Points per octave of a tau grid, at least 1 (see fit_noise_terms' Notes)."""
    if tau.size < 2:
        return 1.0
    octaves = math.log2(float(tau.max()) / float(tau.min())) + 1.0
    return max(1.0, tau.size / octaves)


def _positive_taus(tau):
    t = np.asarray(tau, dtype=np.float64)
    if not (np.all(np.isfinite(t)) and np.all(t > 0)):
        raise GyrolabError("tau must be positive finite cluster times [s]")
    return t


_IRLS_MAX_ITER = 200
_IRLS_RTOL = 1e-10
_POOR_FIT_CHI2 = 10.0  # chi2/dof above which the NNLS fit warns that the model does not describe the curve


def _weighted_nnls(X, avar, edf):
    """NNLS with weights 1/se(sigma^2), se^2 = 2 sigma^4 / edf, sigma^2 taken from the fit itself.

    The first pass uses the measured sigma^2; later passes the fitted curve, until
    the coefficients change by less than _IRLS_RTOL relative. Returns the
    coefficients, the final weights and whether it converged.
    """

    sigma2 = avar
    coef = None
    converged = False
    for _ in range(_IRLS_MAX_ITER):
        w = np.sqrt(edf / 2.0) / sigma2
        Xw = X * w[:, None]
        scale = np.linalg.norm(Xw, axis=0)
        sol, _ = optimize.nnls(Xw / scale, avar * w, maxiter=50 * X.shape[1])
        new = sol / scale
        model = X @ new
        if coef is not None and np.all(np.abs(new - coef) <= _IRLS_RTOL * np.abs(new)):
            coef = new
            converged = True
            break
        coef = new
        if not np.all(model > 0):
            break  # cannot weight by a curve that touches 0: keep this pass
        sigma2 = model
    return coef, np.sqrt(edf / 2.0) / sigma2, converged


def fit_noise_terms(result, method="gmm", *, terms=None, tau_range=None, rate_unit="deg/s",
                    n_samples=None, dt=None, lines=()):
    """Fit the noise terms Q, N, B, K, R to an Allan variance curve (eq. 14; IEEE Std 952-1997 Annex C).

    The model is ``sigma^2(tau) = sum_{n=-2..2} A_n tau^n`` with
    ``A_-2 = 3 Q^2``, ``A_-1 = N^2``, ``A_0 = (2 ln 2 / pi) B^2``, ``A_1 = K^2 / 3``,
    ``A_2 = R^2 / 2``.

    Parameters
    ----------
    result : AllanResult or (tau, avar)
        From :func:`allan_deviation` (its tau, deviation and edf are used), or
        for method "gmm" a published curve as two arrays: cluster times [s] and
        overlapping Allan variances [rate unit^2] (then `n_samples` and `dt`
        are required).
    method : {"gmm", "nnls", "ols"}, default "gmm"
        ``"gmm"`` (the default): the efficient generalized-method-of-moments estimator of
        :mod:`gyrolab.gmm` (full covariance of the Allan variances computed for
        the fitted model, iterated; model selection among roll-off and
        Gauss-Markov structures; one-sided 95 % upper limits for terms it does
        not see; see that module for the equations and docs/estimator.md's coverage table).
        ``"nnls"``: non-negative least squares
        (``scipy.optimize.nnls``) on the IEEE Std 952 basis ``3/tau^2, 1/tau,
        2 ln2/pi, tau/3, tau^2/2`` for Q^2, N^2, B^2, K^2, R^2, each point
        weighted by the inverse standard error of sigma^2,
        ``sqrt(edf/2) / sigma^2`` (relative-error weighting, as
        nmayorov/allan-variance does). The first pass uses the measured sigma^2;
        the weights are then re-evaluated on the fitted curve until the
        coefficients stop changing (this removes the pull towards points that
        happen to fall low, which weighting by the measured value has).
        ``"ols"``: the paper's ordinary least squares of sigma^2 on tau^n (numpy
        lstsq), unweighted; it can give A_n < 0, and the term of a negative A_n is
        then undefined (``value=None, defined=False``, with a note).
    terms : sequence of {"Q", "N", "B", "K", "R"} (and "GM" for "gmm"), optional
        The terms in the model, e.g. ``("N", "B", "K")`` for a gyro log without
        visible quantisation or ramp. Default: all five for "nnls" and
        "ols"; ``("Q", "N", "B", "K", "GM")`` for "gmm", which keeps Q only
        where it lowers the selection criterion (else an upper limit).
    tau_range : (float or None, float or None), optional
        Only fit points with tau in this closed range. [s]
    rate_unit : {"deg/s", "rad/s"}, default "deg/s"
        Unit of the rate the curve came from, for the unit conversions.
    n_samples : int, optional
        Length of the record (method "gmm" with plain arrays).
    dt : float, optional
        Its sample period (method "gmm" with plain arrays). [s]
    lines : sequence of gyrolab.lines.Line, optional
        Narrow spectral lines of the record (:func:`gyrolab.lines.find_lines`).
        Method "gmm" models each with its measured frequency and width (a
        ``SIN`` or ``OSC`` component of :mod:`gyrolab.noise_models`) and
        reports its rms amplitude (``NoiseFit.lines``); "nnls" and "ols",
        which cannot model them, leave out the cluster times a line spoils
        (where its Allan variance, from its spectral power, exceeds
        :data:`LINE_SPOIL` of the curve's) and say so in ``NoiseFit.excluded``.

    Returns
    -------
    NoiseFit
        Coefficients A_n with standard errors, and each term with its value and
        1-sigma uncertainty in base units (Q [deg], N [deg/sqrt(s)], B [deg/s],
        K [deg/s/sqrt(s)], R [deg/s^2] for deg/s), convertible with
        :meth:`NoiseTerm.in_units` / ``to_frame()``.

    Notes
    -----
    The rest of these notes is about "nnls" and "ols"; "gmm" replaces their
    points-per-octave approximation with the exact covariance of the Allan
    variances (:mod:`gyrolab.gmm`, :mod:`gyrolab.noise_models`).

    Weights: per-point weights from the measured sigma^2 pull the fit towards
    points that happen to fall low (a chi-square variable with few degrees of
    freedom is often far below its mean); on synthetic N + B + K records the
    spread of B was then 9 times its stated sigma. Re-evaluating the weights on
    the fitted curve removes that. When the model cannot describe the curve
    (e.g. a sensor's anti-alias filter flattens the shortest taus, as on the
    ADIS16405) the re-weighted fit can drift towards overestimating the long-tau
    points; such a fit has chi2/dof far above 1 and a :class:`GyrolabWarning`
    says so (above 10): restrict `tau_range` to where the model holds.

    Uncertainties: the covariance of the A_n follows from the per-point
    variances ``2 sigma^4 / edf``: ``(X^T W X)^-1`` for the NNLS fit (over
    the free coefficients; a term at the bound A_n = 0 gets no uncertainty) and
    the sandwich ``(X^T X)^-1 X^T V X (X^T X)^-1`` for OLS. A term's uncertainty
    follows by the delta method, e.g. ``sigma_N = sigma_A / (2 N)``. Allan
    variances at neighbouring taus come from the same data and are correlated,
    which the diagonal V ignores; so that a denser grid does not look more
    informative, the covariance is multiplied by the grid's points per octave
    (about one independent point per octave). They remain somewhat optimistic:
    on synthetic N + B + K records (2^20 samples, 40 seeds) the rms of
    (estimate - truth) / stated sigma was 1.25 / 1.46 / 1.70 (N / B / K) on the
    octave grid and 1.14 / 1.49 / 1.78 on ``taus="log"`` (10 per decade).
    """
    choice(method, _METHODS, "fit method")
    choice(rate_unit, _RATE_UNITS, "rate_unit")
    if method == "gmm":
        return _fit_gmm(result, terms, tau_range, rate_unit, n_samples, dt, lines)
    if not isinstance(result, AllanResult):
        raise GyrolabError(f"result must be an AllanResult from allan_deviation, got {type(result).__name__}")
    if terms is None:
        terms = tuple(_TERMS)
    if isinstance(terms, str):
        terms = tuple(terms)
    terms = tuple(terms)
    for s in terms:
        choice(s, tuple(_TERMS), "noise term")
    if not terms:
        raise GyrolabError("terms is empty; choose some of 'Q', 'N', 'B', 'K', 'R'")
    symbols = [s for s in _TERMS if s in terms]  # canonical order, duplicates merged

    tau = np.asarray(result.tau, dtype=np.float64)
    keep = _tau_window(tau, tau_range)
    excluded = _spoiled(tau, np.asarray(result.variance, dtype=np.float64), result.dt, tuple(lines), keep)
    for row in excluded:
        keep &= ~((tau >= row["tau_min"]) & (tau <= row["tau_max"]))
    avar = np.asarray(result.variance, dtype=np.float64)[keep]
    edf = np.asarray(result.edf, dtype=np.float64)[keep]
    tau = tau[keep]
    if tau.size < len(symbols):
        raise InputError(
            f"{tau.size} Allan points in tau_range={tau_range!r} for {len(symbols)} terms {tuple(symbols)}",
            "widen tau_range, use a denser tau grid (taus='log') or fit fewer terms",
        )
    if np.any(avar <= 0):
        raise InputError(
            f"the Allan variance is 0 at tau = {tau[avar <= 0][:5].tolist()} s (a constant record?)",
            "there is no noise to fit there; restrict tau_range",
        )

    powers = np.array([_TERMS[s][1] for s in symbols])
    cs = np.array([_TERMS[s][2] for s in symbols])
    basis = _finite_basis(tau, avar, symbols)
    if method == "nnls":
        X = basis
        sq, w, converged = _weighted_nnls(X, avar, edf)
        if not converged:
            warnings.warn(
                f"the re-weighted NNLS fit did not settle in {_IRLS_MAX_ITER} passes; "
                "its coefficients are from the last pass",
                GyrolabWarning,
                stacklevel=2,
            )
        coef = cs * sq
        free = sq > 0
        cov_a = np.full((len(symbols), len(symbols)), np.nan)
        if free.any():
            J = (X * w[:, None])[:, free]
            scale = np.linalg.norm(J, axis=0)
            inv = np.linalg.inv((J / scale).T @ (J / scale)) / np.outer(scale, scale)
            idx = np.flatnonzero(free)
            cov_a[np.ix_(idx, idx)] = inv * np.outer(cs[free], cs[free])
        resid = (avar - X @ sq) * w
        dof = int(tau.size - free.sum())
    else:
        X = tau[:, None] ** powers[None, :]
        scale = np.linalg.norm(X, axis=0)
        sol, *_ = np.linalg.lstsq(X / scale, avar, rcond=None)
        coef = sol / scale
        Xs = X / scale
        P = np.linalg.inv(Xs.T @ Xs)
        V = 2.0 * avar**2 / edf
        cov_a = (P @ (Xs.T * V) @ Xs @ P) / np.outer(scale, scale)
        resid = (avar - X @ coef) / np.sqrt(V)
        free = np.ones(len(symbols), dtype=bool)
        dof = int(tau.size - len(symbols))

    # Neighbouring Allan points share data: points closer than an octave are
    # strongly correlated, so a grid carries about one independent point per
    # octave. Count the grid's points as that many (scale the covariance by the
    # points per octave), so a denser grid does not shrink the uncertainty.
    cov_a = cov_a * _density_factor(tau)
    chi2 = float(resid @ resid)
    if method == "nnls" and dof > 0 and chi2 / dof > _POOR_FIT_CHI2:
        warnings.warn(
            f"the {'+'.join(symbols)} model fits the Allan curve poorly (chi2/dof = {chi2 / dof:.3g} over "
            f"{tau.size} points, about 1 expected): the curve has features the model lacks (e.g. a sensor's "
            "anti-alias filter at short tau, or a missing term); restrict tau_range or change terms",
            GyrolabWarning,
            stacklevel=2,
        )
    fitted = {}
    coefficients = {}
    coefficient_errors = {}
    for k, s in enumerate(symbols):
        name, p, c = _TERMS[s]
        a = float(coef[k])
        se = float(math.sqrt(cov_a[k, k])) if free[k] and cov_a[k, k] >= 0 else None
        coefficients[int(p)] = a
        coefficient_errors[int(p)] = se
        if a < 0:
            value = unc = None
            defined = False
            note = f"A_{p} = {a:.3g} < 0 (OLS): {name} undefined; use method='gmm' or 'nnls'"
        elif a == 0:
            value, unc, defined = 0.0, None, True
            note = "at the non-negativity bound A_n = 0: the data show no sign of this term"
        else:
            value = math.sqrt(a / c)
            unc = None if se is None else se / (2.0 * c * value)
            defined = True
            note = ""
        fitted[s] = NoiseTerm(s, name, int(p), a, se, value, unc, defined, note, rate_unit)
    return NoiseFit(
        method=method,
        terms=fitted,
        coefficients=coefficients,
        coefficient_errors=coefficient_errors,
        tau=_readonly(tau),
        chi2=chi2,
        dof=dof,
        rate_unit=rate_unit,
        excluded=excluded,
    )


#: A line spoils the cluster times where its Allan variance (eq. 5-6 of gyrolab.noise_models, with the
#: spectrum's power; less the white level an oscillator adds at long taus, which is white noise) exceeds
#: this fraction of the curve's: methods "nnls" and "ols" leave them out.
LINE_SPOIL = 0.01


def _spoiled(tau, avar, dt, lines, keep):
    """The cluster-time ranges the lines spoil (LINE_SPOIL), for the fits that cannot model lines: one
    ``{"tau_min", "tau_max", "why"}`` per line, from the shortest tau to the longest spoiled one."""
    out = []
    for line in lines:
        # the line's own shape, less the white level it adds at long taus (which is white noise: N's)
        own = noise_models.mean_avar(line.kind, tau, dt, line.shape, line.power) - line.power * (
            noise_models.line_white_level(line.shape, dt) / tau)
        share = np.abs(own) / avar
        bad = np.flatnonzero(keep & (share > LINE_SPOIL))
        if bad.size:
            out.append({"tau_min": float(tau[keep][0]), "tau_max": float(tau[bad[-1]]),
                        "why": f"the spectral line at {line.frequency:.4g} Hz adds more than {100 * LINE_SPOIL:g} % "
                               f"of the Allan variance up to tau = {tau[bad[-1]]:.3g} s, and this method cannot model "
                               "it (method 'gmm' can)"})
    return tuple(out)


def _tau_window(tau, tau_range):
    """The cluster times a fit uses: ``tau_range`` = (low, high) [s], either end None for open."""
    keep = np.ones(tau.size, dtype=bool)
    if tau_range is not None:
        try:
            lo, hi = tau_range
        except (TypeError, ValueError):
            raise GyrolabError(f"tau_range must be a pair (low, high) in s, got {tau_range!r}") from None
        if lo is not None:
            keep &= tau >= float(lo)
        if hi is not None:
            keep &= tau <= float(hi)
    return keep


def _finite_basis(tau, avar, symbols):
    """The IEEE Std 952 basis c_n tau^n of `symbols` (eq. 14), refused where it overflows float64.

    Caught here, where it arises (the solvers would fail with "array must not
    contain infs"): an absurd sample rate or time unit makes tau^n overflow.
    """
    powers = np.array([_TERMS[s][1] for s in symbols])
    cs = np.array([_TERMS[s][2] for s in symbols])
    with np.errstate(over="ignore", divide="ignore", under="ignore"):
        basis = cs[None, :] * tau[:, None] ** powers[None, :]  # IEEE Std 952 basis for term^2
        scaled = basis if avar is None else basis / avar[:, None]
    if not (np.isfinite(basis).all() and np.isfinite(scaled).all()):
        avar_text = "" if avar is None else (
            f", Allan variance from {float(np.min(avar)):.3g} to {float(np.max(avar)):.3g}")
        raise GyrolabError(
            f"the fit's basis tau^n overflows the float64 range (tau from {tau[0]:.3g} to {tau[-1]:.3g} s"
            f"{avar_text}); check the sample rate [Hz], "
            "the time unit and the rate's unit"
        )
    return basis


def _fit_gmm(result, terms, tau_range, rate_unit, n_samples, dt, lines=()):
    """fit_noise_terms(method="gmm"): gyrolab.gmm.fit_gmm, its result expressed as a NoiseFit."""
    if isinstance(result, AllanResult):
        if not result.overlapping:
            raise GyrolabError("method 'gmm' needs the overlapping Allan variance (allan_deviation(overlapping=True))")
        tau = np.asarray(result.tau, dtype=np.float64)
        avar = np.asarray(result.variance, dtype=np.float64)
        n_samples, dt = result.n_samples, result.dt
    else:
        try:
            tau, avar = (np.asarray(x, dtype=np.float64) for x in result)
        except (TypeError, ValueError):
            raise GyrolabError(
                f"result must be an AllanResult or a pair (tau [s], avar), got {type(result).__name__}"
            ) from None
        if n_samples is None or dt is None:
            raise GyrolabError("a curve given as arrays needs n_samples (the record's length) and dt [s]")
    terms = _GMM_TERMS if terms is None else (tuple(terms) if not isinstance(terms, str) else tuple(terms))
    for s in terms:
        choice(s, tuple(_TERMS) + ("GM",), "noise term")
    if not terms:
        raise GyrolabError("terms is empty; choose some of 'Q', 'N', 'B', 'K', 'R', 'GM' (with 'N')")
    if "N" not in terms:
        raise GyrolabError("method 'gmm' always fits N (white noise, possibly low-passed); include 'N' in terms")
    keep = _tau_window(tau, tau_range)
    pos = keep & (avar > 0)  # a zero variance gets gmm's own message
    if pos.any():
        _finite_basis(tau[pos], avar[pos], [s for s in _TERMS if s in terms])
    lines = tuple(lines)
    g = gmm.fit_gmm(tau[keep], avar[keep], n_samples, dt, terms=terms, lines=[line.shape for line in lines])
    coefficients, errors, fitted = {}, {}, {}
    kinds = {c.kind for c in g.components}
    for s in [s for s in _TERMS if s in terms]:  # every term asked for is in the result (Q with its limit if unseen)
        name, p, c = _TERMS[s]
        a, se = g.coefficient(s)
        if s == "R" and "R" not in kinds:
            continue
        ul = g.upper_limits.get(s)
        if a > 0:
            value = math.sqrt(a)
            unc = None if se is None else se / (2.0 * value)
            note = ""
            if se is None:
                note = "no uncertainty: the parameter is not identified by the curve"
            elif ul is not None:
                note = ("not significant (below 2 sigma): consistent with 0; see upper_limit "
                        "(one-sided 95 %)")
        else:
            value, unc = 0.0, None
            note = "not seen (at the bound 0 or absent from the selected model): see upper_limit (one-sided 95 %)"
        coefficients[int(p)] = c * a
        errors[int(p)] = None if se is None else c * se
        fitted[s] = NoiseTerm(s, name, int(p), c * a, errors[int(p)], value, unc, True, note, rate_unit,
                              None if ul is None else math.sqrt(ul))
    gms = []
    lowpass = None
    for comp in g.components:
        if comp.kind == "GM" and comp.coefficient > 0:
            sig = math.sqrt(comp.coefficient)
            gms.append({
                "sigma": sig,
                "sigma_uncertainty": None if comp.coefficient_error is None else comp.coefficient_error / (2 * sig),
                "correlation_time": comp.tc,
                "correlation_time_uncertainty": comp.tc_error,
            })
        if comp.kind == "LP" and comp.coefficient > 0:
            lowpass = {"time_constant": comp.tc, "time_constant_uncertainty": comp.tc_error,
                       "white_after_filter": math.sqrt(sum(c.coefficient for c in g.components if c.kind == "N"))}
    fitted_lines = [c for c in g.components if c.kind in ("SIN", "OSC")]
    line_rows = tuple(_line_row(line, comp) for line, comp in zip(lines, fitted_lines))
    return NoiseFit(
        method="gmm", terms=fitted, coefficients=coefficients, coefficient_errors=errors, tau=_readonly(g.tau),
        chi2=g.J, dof=g.dof, rate_unit=rate_unit, model=g.model, candidates=g.candidates,
        gauss_markov=tuple(gms), lowpass=lowpass, rolloff=g.rolloff, tau_min=g.tau_min, p_value=g.p_value,
        inflation=g.inflation, gmm=g, lines=line_rows,
    )


def _line_row(line, comp):
    """One line of NoiseFit.lines: what the spectrum measured and the rms amplitude the Allan fit gives it."""
    rms = math.sqrt(comp.coefficient) if comp.coefficient > 0 else 0.0
    unc = None
    if comp.coefficient > 0 and comp.coefficient_error is not None:
        unc = comp.coefficient_error / (2.0 * rms)
    return {
        "kind": comp.kind, "frequency": line.frequency, "width": line.width, "rms": rms, "rms_uncertainty": unc,
        "spectral_rms": math.sqrt(line.power), "peak_ratio": line.peak_ratio, "p_value": line.p_value,
        "note": "" if rms > 0 else "in the spectrum, but the Allan curve gives it no variance (at the bound 0)",
    }


# ---------------------------------------------------------------------------
# Slope read-offs (cross-check)
# ---------------------------------------------------------------------------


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

    A cross-check of :func:`fit_noise_terms`. The local log-log slope at each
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
    lie on either side of B. The uncertainties of :func:`fit_noise_terms`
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
        out[s] = ReadOff(s, float(np.exp(intercept) * at**target), _readonly(tau[sel]), None)
    sel = np.abs(slope) <= tolerance
    if sel.any():
        out["B"] = ReadOff("B", float(dev[sel].min() / _SQRT_2LN2_PI), _readonly(tau[sel]), None)
    else:
        out["B"] = ReadOff("B", None, empty, f"no flat region (local slope 0 +- {tolerance:g})")
    return {s: out[s] for s in ("N", "B", "K")}

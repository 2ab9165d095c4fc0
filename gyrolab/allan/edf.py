"""Equivalent degrees of freedom and confidence intervals of the Allan variance.

Greenhall & Riley (2004), "Uncertainty of stability variances based on finite
differences": the edf of an Allan-type variance for a power-law noise type
(:func:`greenhall_edf`), with NIST SP 1065's simple formula where the algorithm
has no case (:func:`edfs`), and the chi-square bounds of NIST SP 1065 eq. 45
(:func:`chi2_bounds`). :func:`gyrolab.allan.deviation.allan_result` applies them
to every point of a curve.

Public API
----------
greenhall_edf(alpha, m, n_phase, d=2, overlapping=True) -> edf
edfs(alpha, ms, n, overlapping, n_terms) -> edf per cluster size
chi2_bounds(dev, edf, confidence) -> (lo, hi)
"""

from __future__ import annotations

import functools
import math

import numpy as np

from .._lazy import lazy_import
from ..errors import GyrolabError

special = lazy_import("scipy.special")  # only the confidence intervals need it (0.2 s)

__all__ = ["chi2_bounds", "edfs", "greenhall_edf"]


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
    return _greenhall(alpha, m, int(n_phase), d, bool(overlapping))


@functools.lru_cache(maxsize=1 << 12)
def _greenhall(alpha, m, n_phase, d, overlapping):
    """:func:`greenhall_edf` of checked arguments, kept: the axes of a log (and the logs of a fleet) of one
    length ask for the same cluster sizes and, mostly, noise types."""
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


def edfs(alpha, ms, n, overlapping, n_terms):
    """The edf of each point of an Allan curve: :func:`greenhall_edf` (d = 2, n + 1 phase points), else the fallback.

    Where Greenhall's algorithm has no case (alpha = 2 with fewer than about three
    clusters) the edf is NIST SP 1065 Table 5's white-PM formula
    ``(N+1)(N-2m)/(2(N-m))`` (overlapping) or `n_terms` (non-overlapping).

    Parameters
    ----------
    alpha : ndarray of int
        Noise type at each cluster size (rate PSD ~ f^alpha).
    ms : ndarray of int
        Cluster sizes. [samples]
    n : int
        Length of the rate record. [samples]
    overlapping : bool
    n_terms : ndarray of int
        Squared differences in each sum.

    Returns
    -------
    ndarray
    """
    edf = np.empty(ms.size)
    for k, (a, m) in enumerate(zip(alpha, ms)):
        value = greenhall_edf(a, m, n + 1, d=2, overlapping=overlapping)
        edf[k] = _fallback_edf(int(a), int(m), n, overlapping, n_terms[k]) if value is None else value
    return edf


def chi2_bounds(dev, edf, confidence):
    """Two-sided chi-square confidence bounds on an Allan deviation (NIST SP 1065 eq. 45).

    Parameters
    ----------
    dev : ndarray
        Allan deviation. [rate unit]
    edf : ndarray
        Its equivalent degrees of freedom.
    confidence : float
        Two-sided level, in (0, 1).

    Returns
    -------
    (ndarray, ndarray)
        The lower and upper bounds. [rate unit]
    """
    # scipy.special, not scipy.stats: the same inverse of the regularised incomplete
    # gamma function (chi2.ppf(p, k) = 2 gammaincinv(k/2, p)), without the ~1 s that
    # importing scipy.stats costs every notebook process

    tail = 0.5 * (1.0 - confidence)
    lo = dev * np.sqrt(edf / (2.0 * special.gammainccinv(0.5 * edf, tail)))  # NIST SP 1065 eq. 45
    hi = dev * np.sqrt(edf / (2.0 * special.gammaincinv(0.5 * edf, tail)))
    return lo, hi

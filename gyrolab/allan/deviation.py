"""The Allan deviation of a rate record, with confidence intervals (eq. 13; NIST SP 1065 eq. 11).

The overlapping estimator (the default) or the paper's non-overlapping one of
eq. 13, at cluster times on a grid (octave, log, the paper's) or given; the
noise type at each cluster time by lag-1 autocorrelation (Riley & Greenhall
2004), from which :mod:`gyrolab.allan.edf` gives each point's degrees of freedom
and confidence interval. :class:`AllanResult` holds the curve and reads and
writes it as a table (:meth:`AllanResult.to_frame`, :meth:`AllanResult.to_csv`,
:meth:`AllanResult.read_csv`).

Public API
----------
allan_deviation(rate, dt, taus="octave", ...) -> AllanResult
log_taus(n_samples, dt, n_points) -> taus [s]
allan_options, allan_result, cluster_sizes: the halves of allan_deviation that
gyrolab.streaming shares; PAPER_TAUS, NOISE_ID_MIN_POINTS, GyrolabWarning
"""

from __future__ import annotations

import csv
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._lazy import lazy_import
from .._validate import as_samples, choice, positive
from ..errors import GyrolabError, InputError
from .edf import chi2_bounds, edfs

_kernels = lazy_import("gyrolab._kernels")  # numba (0.3 s, 0.5 s more at the first call): only computing needs it
pd = lazy_import("pandas")  # only the to_frame tables need it (0.4 s)

__all__ = [
    "NOISE_ID_MIN_POINTS",
    "PAPER_TAUS",
    "AllanResult",
    "GyrolabWarning",
    "allan_deviation",
    "allan_options",
    "allan_result",
    "cluster_sizes",
    "log_taus",
    "readonly",
]

#: The cluster times of the paper's static experiment (section 5). [s]
PAPER_TAUS = (0.1, 0.2, 0.4, 1.0, 2.0, 4.0, 10.0, 50.0)

#: Fewest cluster means the lag-1 autocorrelation noise identification uses
#: (Riley & Greenhall 2004 recommend about 30).
NOISE_ID_MIN_POINTS = 30
#: Kernel calls the overlapping sums of a long record are cut into (see _parts; the long cluster sizes, read
#: from memory, weigh twice). The noise identification is one call: it reads S once for all its short cluster
#: sizes (about 30 ms a 10^7-sample axis), and a second call would read it again.
_SUM_PARTS = 3

_TAU_GRIDS = ("paper", "octave", "log")
_REL_TAU_TOL = 1e-6


class GyrolabWarning(UserWarning):
    """Something gyrolab changed or dropped on the caller's behalf (taus rounded or dropped, ...)."""


def readonly(a, dtype=np.float64):
    """A read-only copy of `a` as `dtype`: the arrays of the package's frozen results cannot be changed in place.

    Parameters
    ----------
    a : array_like
    dtype : numpy dtype, default float64

    Returns
    -------
    ndarray
    """
    arr = np.array(a, dtype=dtype)
    arr.flags.writeable = False
    return arr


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

    #: Columns of the CSV that :meth:`to_csv` writes and :meth:`read_csv` reads, in this order: tau [s],
    #: adev, lo, hi [rate unit] (deviation, ci_low, ci_high), edf, m [samples], n_terms, alpha, alpha_source.
    CSV_COLUMNS = ("tau", "adev", "lo", "hi", "edf", "m", "n_terms", "alpha", "alpha_source")

    def to_csv(self, path):
        """Write the curve as a CSV file that :meth:`read_csv` reads back bit for bit.

        One row per tau, the columns :data:`CSV_COLUMNS`: the floats as ``repr``
        (the shortest text that reads back to the same float, so a fit of the
        curve read back gives the same numbers), the integers as integers, UTF-8
        with a header line. `dt`, `n_samples`, `overlapping` and `confidence` are
        not in the file: the caller keeps them (e.g. in a values file) and gives
        them to :meth:`read_csv`.

        Parameters
        ----------
        path : str or Path
            The file to write (replaced if it exists).

        Returns
        -------
        Path
            `path`.
        """
        columns = (self.tau, self.deviation, self.ci_low, self.ci_high, self.edf, self.m, self.n_terms, self.alpha)
        rows = [",".join([*(repr(float(v)) for v in row[:5]), *(str(int(v)) for v in row[5:]), source])
                for *row, source in zip(*columns, self.alpha_source)]
        path = Path(path)
        path.write_text(",".join(self.CSV_COLUMNS) + "\n" + "\n".join(rows) + "\n", encoding="utf-8")
        return path

    @classmethod
    def read_csv(cls, path, *, dt, n_samples, overlapping, confidence):
        """The curve :meth:`to_csv` wrote, with the four attributes the file does not hold.

        Parameters
        ----------
        path : str or Path
            A CSV file with the columns :data:`CSV_COLUMNS` (others are ignored).
        dt : float
            Sample period of the record. [s]
        n_samples : int
            Length of the record.
        overlapping : bool
            Whether the overlapping estimator was used.
        confidence : float
            Confidence level of the bounds lo..hi.

        Returns
        -------
        AllanResult

        Raises
        ------
        InputError
            If a column is missing or a value is not a number, naming the file.
        """
        path = Path(path)
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            missing = [name for name in cls.CSV_COLUMNS if name not in (reader.fieldnames or ())]
            if missing:
                raise InputError(f"not an Allan curve's CSV: no column {', '.join(missing)}",
                                 "pass a file AllanResult.to_csv wrote", file=path)
            rows = list(reader)
        col = {name: [row[name] for row in rows] for name in cls.CSV_COLUMNS}
        try:
            floats = {name: readonly(col[name]) for name in ("tau", "adev", "lo", "hi", "edf")}
            ints = {name: readonly(col[name], np.int64) for name in ("m", "n_terms", "alpha")}
        except (TypeError, ValueError) as e:
            raise InputError(f"a value of the Allan curve is not a number ({e})",
                             "pass a file AllanResult.to_csv wrote", file=path) from None
        return cls(
            tau=floats["tau"], m=ints["m"], deviation=floats["adev"], ci_low=floats["lo"],
            ci_high=floats["hi"], edf=floats["edf"], alpha=ints["alpha"],
            alpha_source=tuple(col["alpha_source"]), n_terms=ints["n_terms"],
            dt=float(dt), n_samples=int(n_samples), overlapping=bool(overlapping), confidence=float(confidence),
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



def allan_deviation(rate, dt, taus="octave", *, overlapping=True, per_decade=10, confidence=0.683, overwrite=False):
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
    overwrite : bool, default False
        Let the computation use `rate`'s memory, as scipy's ``overwrite_x``: a
        float64 `rate` that is a view with one element of its array before it
        (as gyrolab's readers allocate each axis) is turned into the cumulative
        sum ``S`` in place, which saves the n + 1 values of ``S``; `rate`'s
        values and that element are lost then. The same result either way.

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
    float64 input is used in place; any other dtype is converted first), none
    with `overwrite`.

    Confidence intervals: the equivalent degrees of freedom come from
    Greenhall & Riley's algorithm (:func:`gyrolab.allan.edf.greenhall_edf`, d = 2, N = n + 1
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

    S = _room_before(y) if overwrite else None
    if S is None:
        S = np.empty(n + 1)
        _kernels.centred_cumsum(y, float(np.mean(y)), S)
    else:
        _kernels.centred_cumsum_in_place(S, float(np.mean(y)))
    del y
    sums = np.concatenate([_kernels.second_difference_sums(S, part, overlapping)
                           for part in _parts(ms, np.where(ms > _kernels.BLOCK, 2.0, 1.0), n, _SUM_PARTS)])
    rho, d = _kernels.lag1_noise_id(S, ms, NOISE_ID_MIN_POINTS, 2)
    del S
    return allan_result(ms, sums, rho, d, n, dt, overlapping, confidence)


def _room_before(y):
    """``y`` with the element of its array before it (a view of n + 1 values, writeable), or None if it has none."""
    base = y.base
    if not (isinstance(base, np.ndarray) and base.dtype == np.float64 and base.ndim == 1
            and base.flags.c_contiguous and base.flags.writeable and y.flags.c_contiguous and y.flags.writeable):
        return None
    offset, rest = divmod(y.ctypes.data - base.ctypes.data, base.itemsize)
    if rest or offset < 1 or offset + y.size > base.size:
        return None
    return base[offset - 1:offset + y.size]


def _parts(ms, work, n, count):
    """`ms` cut into at most `count` consecutive parts of about equal `work` (one part for a short record).

    Each kernel call picks its threads when it starts (:func:`gyrolab._kernels.choose_threads`), so an
    axis computed in a thread of its own goes parallel for its remaining parts once the other axes' threads
    are done. Every cluster size's sums are the same bits in any part (they depend on its m alone).
    """
    if n < _kernels.PARALLEL_MIN_SAMPLES or count == 1 or ms.size < 2:
        return [ms]
    edges = np.searchsorted(np.cumsum(work) / np.sum(work), np.arange(1, count) / count)
    return [part for part in np.split(ms, np.unique(edges)) if part.size]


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
    edf = edfs(alpha, ms, n, bool(overlapping), n_terms)
    lo, hi = chi2_bounds(dev, edf, confidence)
    return AllanResult(
        tau=readonly(ms * dt),
        m=readonly(ms, np.int64),
        deviation=readonly(dev),
        ci_low=readonly(lo),
        ci_high=readonly(hi),
        edf=readonly(edf),
        alpha=readonly(alpha, np.int64),
        alpha_source=source,
        n_terms=readonly(n_terms, np.int64),
        dt=dt,
        n_samples=int(n),
        overlapping=bool(overlapping),
        confidence=confidence,
    )

"""Checks of a log before it is analysed: its timestamps, and spikes in its samples.

Allan variance assumes uniformly sampled data. A real log may have jittery
timestamps, dropped samples (gaps), stamps that go backwards or repeat, stamps
that come in bursts (a USB or BLE logger that stamps a batch of samples on
arrival), and single-sample spikes (bus glitches). This module measures all of
that and reports it; it never repairs anything silently.

- :func:`check_timing`: the sample rate as (intervals) / (time) over the
  gap-free segments, compared with ``1 / median(dt)`` and with the whole log's
  ``(n - 1) / span``; the jitter relative to the interval; gaps (intervals
  longer than 1.5 median intervals). Stamps that go backwards or repeat, and
  irregular stamps (bursts, or a spread of the intervals beyond
  :data:`JITTER_LIMIT`) are refused with an :class:`InputError` that gives the
  numbers, names the sample (and the file line, when known) and says what to
  do; an honest but jittery log is accepted with a note.
- :func:`find_outliers`: single-sample spikes, found robustly from the first
  difference (median absolute deviation, threshold ``k`` robust sigmas, default
  8), and :func:`replace_outliers`, which replaces exactly those samples by the
  median of their nearest good neighbours and says how many it replaced.

Gap policies (see :data:`GAP_POLICIES`): ``"refuse"`` (the default of the
command line: the user decides), ``"split"`` (cut the log at every gap and
analyse the longest gap-free segment), ``"ignore"`` (treat the samples as
contiguous, accepting the error that makes). Interpolating across a gap is not
offered: it would invent data whose noise is not the sensor's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._validate import positive
from .errors import GyrolabError, InputError

__all__ = [
    "GAP_POLICIES",
    "OUTLIER_POLICIES",
    "GAP_FACTOR",
    "JITTER_NOTE",
    "JITTER_LIMIT",
    "BURST_MIN_GAPS",
    "BURST_GAP_SHARE",
    "BURST_GAP_TIME",
    "OUTLIER_THRESHOLD",
    "RATE_TOLERANCE",
    "TimingReport",
    "OutlierReport",
    "check_timing",
    "find_outliers",
    "replace_outliers",
    "uniform_timing",
]

#: What to do with dropped samples: stop, analyse the longest gap-free segment,
#: or treat the samples as contiguous.
GAP_POLICIES = ("refuse", "split", "ignore")
#: What to do with spikes: leave them in, or replace each by the median of its
#: nearest good neighbours (reported, never silent).
OUTLIER_POLICIES = ("keep", "exclude")
#: An interval longer than this many median intervals is a gap (dropped samples).
GAP_FACTOR = 1.5
#: Jitter (RMS of the gap-free intervals about their mean, as a fraction of the
#: mean) above which an accepted log gets a note. [1]
JITTER_NOTE = 0.01
#: Jitter above which the stamps are refused as irregular. A Gaussian stamp
#: jitter of 5 % of the interval gives 7 %, millisecond stamps of a 300-400 Hz
#: logger 14-20 %, intervals alternating between 0.5 and 1.5 of their mean 50 %.
#: Since ``|median - mean| <= RMS``, it also bounds how far ``1 / median`` may
#: lie from the rate. [1]
JITTER_LIMIT = 0.25
#: Bursts: at least this many gaps, ...
BURST_MIN_GAPS = 3
#: ... in at least this share of the intervals, ... [1]
BURST_GAP_SHARE = 0.01
#: ... holding at least this share of the span: half as many samples would be
#: missing as present, lost in many pieces. A logger that stamps a batch of
#: samples on arrival makes 50-100 %; random drops of 10 % of the samples about
#: 18 %, which stays a matter for the gap policy. [1]
BURST_GAP_TIME = 1 / 3
#: Default spike threshold, in robust standard deviations of the first difference.
OUTLIER_THRESHOLD = 8.0
#: Largest relative difference accepted between a stated sample rate and the
#: one the timestamps give. [1]
RATE_TOLERANCE = 0.01

# 1 / Phi^-1(3/4): turns a median absolute deviation into a Gaussian sigma.
_MAD_TO_SIGMA = 1.482602218505602
# A logger that stamps batches of b samples repeats (b - 1) / b of its stamps, at least half; a few
# duplicated rows repeat far fewer. Only orders the two hints of a refusal.
_BATCHED_SHARE = 0.1
# What to do when the stamps, not the samples, are wrong (the command line's flags).
_DROP_STAMPS = "pass --time-column none --sample-rate HZ"


@dataclass(frozen=True)
class TimingReport:
    """What the timestamps of a log say about its sampling.

    Attributes
    ----------
    n_samples : int
        Number of samples (timestamps).
    sample_rate : float
        ``1 / dt``. [Hz]
    dt : float
        Sample interval: the time covered by the gap-free segments divided by
        their number of intervals, i.e. ``(n - 1) / span`` of each gap-free
        segment, pooled. Unlike the median it does not depend on whether an
        uneven set of intervals has an odd or even count. [s]
    duration : float
        Last stamp minus first stamp. [s]
    jitter_std : float
        Root mean square deviation of the intervals from `dt`, gaps excluded. [s]
    jitter_max : float
        Largest absolute deviation of an interval from `dt`, gaps excluded. [s]
    expected_rate : float or None
        The sample rate the user stated, if any. [Hz]
    gap_index : ndarray of int, shape (n_gaps,)
        Index of the first sample after each gap.
    gap_missing : ndarray of int, shape (n_gaps,)
        Estimated samples dropped in each gap, ``round(interval / dt) - 1``
        (at least 1).
    gap_seconds : ndarray of float, shape (n_gaps,)
        Length of each gap's interval. [s]
    gap_time : ndarray of float, shape (n_gaps,)
        Time of the last sample before each gap. [s]
    median_dt : float
        Median interval, gaps included; gaps are intervals longer than
        ``GAP_FACTOR * median_dt``. [s]
    notes : tuple of str
        What an accepted log's stamps showed that the user should know (jitter,
        a median away from the mean interval).
    """

    n_samples: int
    sample_rate: float
    dt: float
    duration: float
    jitter_std: float
    jitter_max: float
    expected_rate: float | None = None
    gap_index: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    gap_missing: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    gap_seconds: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gap_time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    median_dt: float | None = None
    notes: tuple = ()

    def __post_init__(self):
        if self.median_dt is None:  # stated rate, no stamps: the median is the interval
            object.__setattr__(self, "median_dt", self.dt)

    @property
    def n_gaps(self):
        """Number of gaps (intervals longer than ``GAP_FACTOR * median_dt``)."""
        return int(self.gap_index.size)

    @property
    def dropped_samples(self):
        """Estimated number of samples dropped in all gaps together."""
        return int(self.gap_missing.sum())

    @property
    def longest_gap_samples(self):
        """Samples dropped in the longest gap (0 when there is none)."""
        return int(self.gap_missing.max()) if self.gap_missing.size else 0

    @property
    def longest_gap_seconds(self):
        """Length of the longest gap's interval, 0 when there is none. [s]"""
        return float(self.gap_seconds.max()) if self.gap_seconds.size else 0.0

    @property
    def span_dt(self):
        """Mean interval of the whole log, ``span / (n - 1)``, gaps included (0 for one sample). [s]"""
        return self.duration / (self.n_samples - 1) if self.n_samples > 1 else 0.0

    def segments(self):
        """Gap-free runs of samples as ``(start, stop)`` index pairs (stop exclusive).

        Returns
        -------
        segments : ndarray of int, shape (n_gaps + 1, 2)
        """
        edges = np.concatenate([[0], self.gap_index, [self.n_samples]]).astype(np.int64)
        return np.column_stack([edges[:-1], edges[1:]])

    def longest_segment(self):
        """The longest gap-free run, ``(start, stop)`` (stop exclusive; the first if tied)."""
        seg = self.segments()
        k = int(np.argmax(seg[:, 1] - seg[:, 0]))
        return int(seg[k, 0]), int(seg[k, 1])

    def to_dict(self, max_listed=20):
        """A JSON-ready summary; at most `max_listed` gaps are listed one by one."""
        start, stop = self.longest_segment()
        order = np.argsort(self.gap_missing, kind="stable")[::-1][:max_listed]
        order = np.sort(order)
        return {
            "sample_rate_hz": self.sample_rate,
            "dt_s": self.dt,
            "dt_definition": "time covered by the gap-free segments divided by their number of intervals",
            "median_dt_s": self.median_dt,
            "span_dt_s": self.span_dt,
            "samples": self.n_samples,
            "duration_s": self.duration,
            "expected_rate_hz": self.expected_rate,
            "jitter": {
                "std_s": self.jitter_std,
                "max_abs_s": self.jitter_max,
                "std_fraction_of_dt": self.jitter_std / self.dt,
                "definition": "deviation of each sample interval from dt, gaps excluded",
            },
            "gaps": {
                "count": self.n_gaps,
                "dropped_samples": self.dropped_samples,
                "longest_samples": self.longest_gap_samples,
                "longest_s": self.longest_gap_seconds,
                "definition": f"an interval longer than {GAP_FACTOR} median intervals",
                "longest_gap_free_segment": {"start": start, "stop": stop, "samples": stop - start},
                "listed": [
                    {
                        "after_time_s": float(self.gap_time[i]),
                        "first_index_after": int(self.gap_index[i]),
                        "missing_samples": int(self.gap_missing[i]),
                        "interval_s": float(self.gap_seconds[i]),
                    }
                    for i in order
                ],
                "listed_note": (
                    f"the {min(max_listed, self.n_gaps)} longest of {self.n_gaps} gaps"
                    if self.n_gaps > max_listed
                    else "all gaps"
                ),
            },
            "notes": list(self.notes),
        }


def _where(line_of, index):
    return {} if line_of is None else {"line": line_of(index)}


def _intervals(median, n_intervals, span):
    """The interval numbers every time-stamp message quotes, as plain floats."""
    text = f"median interval {median:.6g} s, mean interval from the span {span / n_intervals:.6g} s"
    if median > 0 and span > 0:
        text += f" (ratio {span / n_intervals / median:.4g})"
    return text


def _percent(share):
    """A share as a plain percentage, e.g. ``0.0712 -> '7.12%'``, ``1e-5 -> '0.001%'``."""
    return f"{round(100 * share, 4):.3g}%"


def _drop_stamps_hint(n_intervals, span, why):
    """What to do when the stamps are wrong but the sensor sampled uniformly."""
    rate = f" (the span gives {n_intervals / span:.6g} Hz)" if span > 0 else ""
    return f"if {why} and the sensor samples uniformly, {_DROP_STAMPS}{rate}"


def check_timing(time, expected_rate=None, *, file=None, line_of=None, tolerance=RATE_TOLERANCE):
    """Measure the sampling of a log from its timestamps, refusing stamps that are not honest.

    With ``d`` the intervals between stamps, gaps are intervals longer than
    ``GAP_FACTOR * median(d)`` (dropped samples; what to do with them is the
    caller's gap policy). The sample interval `dt` is the time the gap-free
    segments cover divided by their number of intervals (the pooled
    ``(n - 1) / span`` of those segments), and the jitter is the RMS of the
    gap-free intervals about `dt`. The stamps are refused as irregular when

    - the jitter exceeds ``JITTER_LIMIT * dt`` (e.g. intervals alternating
      between two values), or
    - they come in bursts: at least ``BURST_MIN_GAPS`` gaps, in at least
      ``BURST_GAP_SHARE`` of the intervals, holding at least
      ``BURST_GAP_TIME`` of the span (e.g. a USB or BLE logger that stamps a
      batch of samples on arrival: the median interval is then a small fraction
      of the whole log's ``span / (n - 1)``).

    A jitter above ``JITTER_NOTE * dt``, or a median more than ``JITTER_NOTE``
    away from `dt` (quantised stamps), is accepted with a note.

    Parameters
    ----------
    time : array_like, shape (n,)
        Timestamps, increasing. [s]
    expected_rate : float, optional
        The sample rate the user stated. It must agree with the timestamps'
        within `tolerance`, else the input is inconsistent. [Hz]
    file : str or Path, optional
        The log's path, for messages.
    line_of : callable, optional
        ``line_of(i)`` gives the file line (1-based) of sample `i`, for messages.
    tolerance : float
        Relative tolerance on `expected_rate`. [1]

    Returns
    -------
    TimingReport
        Sample rate ``1 / dt``, the median and span intervals, jitter, the gaps,
        and notes.

    Raises
    ------
    InputError
        Fewer than 2 stamps, a non-finite stamp, a stamp not later than the one
        before, irregular stamps (each naming the first such sample and line and
        quoting the median interval, the span's mean interval and their ratio),
        or a stated rate that disagrees with the timestamps.
    """
    t = np.asarray(time, dtype=np.float64)
    if t.ndim != 1 or t.size < 2:
        raise InputError(
            f"the time column has {t.size} stamps, at least 2 are needed to infer a sample rate",
            "record a longer log",
            file=file,
        )
    finite = np.isfinite(t)
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        raise InputError(
            f"timestamp of sample {i} is {float(t[i])}",
            "every sample needs a finite time stamp; repair the log or drop the time column "
            "and give the sample rate",
            file=file,
            **_where(line_of, i),
        )
    n_int = t.size - 1
    span = float(t[-1] - t[0])
    d = np.diff(t)
    _refuse_not_increasing(t, d, span, file, line_of)
    median = _median_inplace(d)  # reorders d; recomputed in place below (one scratch array, not two)
    np.subtract(t[1:], t[:-1], out=d)
    gi = np.flatnonzero(d > GAP_FACTOR * median)
    # Gap-free segments: samples starts[k] .. ends[k]; their pooled (intervals) / (time) is the rate.
    starts = np.concatenate([[0], gi + 1])
    ends = np.concatenate([gi, [n_int]])
    covered = float(np.sum(t[ends] - t[starts]))
    n_regular = n_int - gi.size  # >= n_int / 2: the intervals up to the median are never gaps
    dt = covered / n_regular
    gap_seconds = d[gi].astype(np.float64)
    missing = np.maximum(np.rint(gap_seconds / dt).astype(np.int64) - 1, 1)
    # Jitter over the regular intervals, in place (no temporaries the size of the log).
    d -= dt
    d[gi] = 0.0
    jitter_std = float(np.sqrt(np.dot(d, d) / n_regular))
    jitter_max = float(max(d.max(), -d.min()))
    numbers = (
        f"{_intervals(median, n_int, span)}; gap-free segments: interval {dt:.6g} s, jitter "
        f"{_percent(jitter_std / dt)} (RMS), {gi.size} gap(s) in {n_int} intervals holding "
        f"{_percent(1.0 - covered / span)} of the span"
    )
    bursts = (
        gi.size >= BURST_MIN_GAPS and gi.size >= BURST_GAP_SHARE * n_int and covered <= (1 - BURST_GAP_TIME) * span
    )
    if bursts or jitter_std > JITTER_LIMIT * dt:
        if bursts:
            what, i = "the time stamps come in bursts: short intervals separated by long gaps", int(gi[0]) + 1
        else:
            i = int(np.argmax(np.abs(d) > JITTER_LIMIT * dt)) + 1
            what = f"the sample intervals scatter by more than {JITTER_LIMIT:.0%} of the interval"
        raise InputError(
            f"{what} ({numbers}; the first irregular interval ends at sample {i})",
            _drop_stamps_hint(n_int, span, "the logger stamps samples in batches or late (USB, BLE)")
            + "; if the samples really are this irregular, the log cannot be analysed as uniformly sampled",
            file=file,
            **_where(line_of, i),
        )
    notes = []
    if jitter_std > JITTER_NOTE * dt:
        notes.append(
            f"time stamps jitter by {_percent(jitter_std / dt)} of the sample interval (RMS, largest "
            f"{_percent(jitter_max / dt)}); analysed as uniform samples at {1.0 / dt:.6g} Hz"
        )
    if abs(median - dt) > JITTER_NOTE * dt:
        notes.append(
            f"the median interval ({median:.6g} s) is {_percent(median / dt - 1)} from the mean interval of the "
            f"gap-free segments ({dt:.6g} s), e.g. coarsely quantised stamps; the rate is taken from the mean"
        )
    rate = 1.0 / dt
    if expected_rate is not None:
        expected_rate = positive(expected_rate, "sample rate", "Hz")
        if abs(rate - expected_rate) > tolerance * expected_rate:
            raise InputError(
                f"the time stamps give a sample rate of {rate:.6g} Hz but {expected_rate:.6g} Hz "
                f"was stated (they differ by more than {tolerance:.0%})",
                "drop --sample-rate to use the time stamps, or pass --time-column none to ignore them",
                file=file,
            )
    return TimingReport(
        n_samples=int(t.size),
        sample_rate=rate,
        dt=dt,
        duration=span,
        jitter_std=jitter_std,
        jitter_max=jitter_max,
        expected_rate=expected_rate,
        gap_index=(gi + 1).astype(np.int64),
        gap_missing=missing,
        gap_seconds=gap_seconds,
        gap_time=t[gi].astype(np.float64),
        median_dt=median,
        notes=tuple(notes),
    )


def _refuse_not_increasing(t, d, span, file, line_of):
    """Raise InputError at the first stamp not later than the one before, with how many there are."""
    bad = d <= 0
    if not bad.any():
        return
    i = int(np.argmax(bad)) + 1
    del bad
    back = int(np.count_nonzero(d < 0))
    same = int(np.count_nonzero(d == 0))
    n_int = d.size
    kind = "repeats the one before" if d[i - 1] == 0 else "is earlier than the one before"
    median = float(np.median(d))  # a copy of the intervals: affordable on the way to a refusal
    counts = []
    if same:
        counts.append(f"{same} of the {n_int} stamps after the first ({_percent(same / n_int)}) repeat the one before")
    if back:
        counts.append(f"{back} of the {n_int} stamps after the first ({_percent(back / n_int)}) go backwards")
    if back:
        todo = "sort the log by time (gyrolab does not reorder samples); " + _drop_stamps_hint(
            n_int, span, "the stamps are wrong"
        )
    else:
        batches = _drop_stamps_hint(n_int, span, "the logger stamps samples in batches (USB, BLE)")
        duplicates = "if rows were duplicated, remove them (gyrolab does not drop samples)"
        todo = f"{batches}; {duplicates}" if same > _BATCHED_SHARE * n_int else f"{duplicates}; {batches}"
    raise InputError(
        f"timestamp of sample {i} ({float(t[i]):.15g} s) {kind} ({float(t[i - 1]):.15g} s); time must increase "
        f"({', '.join(counts)}; {_intervals(median, n_int, span)})",
        todo,
        file=file,
        **_where(line_of, i),
    )


def uniform_timing(n_samples, sample_rate):
    """The :class:`TimingReport` of a log without timestamps, sampled at a stated rate.

    Parameters
    ----------
    n_samples : int
        Number of samples.
    sample_rate : float
        Stated sample rate. [Hz]

    Returns
    -------
    TimingReport
        No jitter and no gaps (none can be seen without timestamps).
    """
    rate = positive(sample_rate, "sample rate", "Hz")
    return TimingReport(
        n_samples=int(n_samples),
        sample_rate=rate,
        dt=1.0 / rate,
        duration=(int(n_samples) - 1) / rate,
        jitter_std=0.0,
        jitter_max=0.0,
        expected_rate=rate,
    )


@dataclass(frozen=True)
class OutlierReport:
    """Single-sample spikes found in one series.

    Attributes
    ----------
    index : ndarray of int, shape (count,)
        Indices of the spike samples.
    threshold : float
        The threshold used, in robust standard deviations of the first difference. [1]
    scale : float
        That robust standard deviation, ``1.4826 * MAD(diff(x))``. [unit of x]
    excess : ndarray of float, shape (count,)
        How far each spike stands out: the smaller of its two differences
        (to the sample before and after), in units of `scale`. [1]
    """

    index: np.ndarray
    threshold: float
    scale: float
    excess: np.ndarray

    @property
    def count(self):
        """Number of spikes."""
        return int(self.index.size)


def find_outliers(x, threshold=OUTLIER_THRESHOLD):
    """Find single-sample spikes in a series.

    Sample ``i`` is a spike when it differs from both neighbours, in the same
    direction, by more than `threshold` robust standard deviations of the first
    difference: ``|x[i] - x[i-1]| > k s``, ``|x[i+1] - x[i]| > k s`` and the two
    differences have opposite signs, with ``s = 1.4826 * median(|d - median(d)|)``
    for ``d = diff(x)``. Differencing makes the test insensitive to slow drift
    (bias instability, random walk), the median makes ``s`` insensitive to the
    spikes themselves, and requiring both sides rejects steps (a genuine change
    of rate shows one large difference, a glitch two). With white Gaussian noise
    and k = 8 a false alarm has a probability below 1e-14 per sample. When the
    MAD is 0 (coarsely quantised, mostly constant data) ``s`` falls back to the
    standard deviation of ``d``. First and last samples are never flagged.

    Parameters
    ----------
    x : array_like, shape (n,)
        The series, e.g. an angular rate. [any unit]
    threshold : float
        k, in robust standard deviations. [1]

    Returns
    -------
    OutlierReport
    """
    k = positive(threshold, "outlier threshold", "robust standard deviations")
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 1:
        raise GyrolabError(f"find_outliers takes one series, got shape {x.shape}")
    empty = OutlierReport(np.zeros(0, dtype=np.int64), k, 0.0, np.zeros(0))
    if x.size < 3:
        return empty
    d = np.diff(x)
    work = d.copy()  # one scratch array, reused; medians by in-place selection
    med = _median_inplace(work)
    np.subtract(d, med, out=work)
    np.abs(work, out=work)
    scale = _MAD_TO_SIGMA * _median_inplace(work)
    if scale == 0.0:
        scale = float(np.std(d))
    if scale == 0.0:
        return OutlierReport(empty.index, k, 0.0, empty.excess)
    limit = k * scale
    np.abs(d, out=work)
    big = work > limit
    del work
    cand = np.flatnonzero(big[:-1] & big[1:])
    left, right = d[cand], d[cand + 1]
    keep = np.sign(left) != np.sign(right)
    idx = cand[keep]
    excess = np.minimum(np.abs(left[keep]), np.abs(right[keep])) / scale
    return OutlierReport((idx + 1).astype(np.int64), k, scale, excess)


def _median_inplace(a):
    """Median of `a`, reordering `a` (no copy)."""
    n = a.size
    k = n // 2
    if n % 2:
        a.partition(k)
        return float(a[k])
    a.partition([k - 1, k])
    return 0.5 * (float(a[k - 1]) + float(a[k]))


def replace_outliers(x, index, *, out=None):
    """Replace the given samples by the median of their nearest good neighbours.

    Each sample in `index` takes the median of the up-to-four samples at
    ``i-2, i-1, i+1, i+2`` that are not themselves in `index` (fewer at the
    ends). This is the ``--outliers exclude`` policy: one sample per spike is
    changed, the sampling stays uniform, and the caller reports how many.

    Parameters
    ----------
    x : array_like, shape (n,)
        The series. [any unit]
    index : array_like of int
        The samples to replace (e.g. ``find_outliers(x).index``).
    out : ndarray, optional
        Write into this array (may be `x` itself) instead of a copy.

    Returns
    -------
    ndarray, shape (n,)
        The series with those samples replaced.
    """
    x = np.asarray(x, dtype=np.float64)
    index = np.asarray(index, dtype=np.int64)
    y = x.copy() if out is None else out
    if index.size == 0:
        return y
    if index.min() < 0 or index.max() >= x.size:
        raise GyrolabError(f"outlier indices must lie in [0, {x.size}), got {index.min()}..{index.max()}")
    flagged = np.zeros(x.size, dtype=bool)
    flagged[index] = True
    for i in index:
        nb = [j for j in (i - 2, i - 1, i + 1, i + 2) if 0 <= j < x.size and not flagged[j]]
        if not nb:
            raise InputError(
                f"sample {int(i)} and all its neighbours are spikes; there is nothing to replace them with",
                "inspect the log: this is not an isolated glitch; use --outliers keep",
            )
        y[i] = float(np.median(x[nb]))
    return y

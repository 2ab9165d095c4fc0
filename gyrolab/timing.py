"""Checks of a log's timestamps before it is analysed.

Allan variance assumes uniformly sampled data. A real log may have jittery
timestamps, dropped samples (gaps), stamps that go backwards or repeat, and stamps
that come in bursts (a USB or BLE logger that stamps a batch of samples on
arrival). This module measures all of that and reports it; it never repairs anything silently. Each rule is written
once, here, and called by both paths: on an array in memory, and on the
statistics :mod:`gyrolab.streaming` gathers from the blocks of a log larger
than memory.

- :func:`judge_timing`: the verdict on the statistics of the stamps (the
  rate as (intervals) / (time) over the gap-free segments, compared with
  ``1 / median(dt)`` and with the whole log's ``(n - 1) / span``; the jitter
  relative to the interval; gaps, intervals longer than 1.5 median
  intervals). Stamps that go backwards or repeat, and irregular stamps
  (bursts, or a spread of the intervals beyond :data:`JITTER_LIMIT`) are
  refused with an :class:`InputError` that gives the numbers, names the
  sample (and the file line, when known) and says what to do; an honest but
  jittery log is accepted with a note. :func:`check_timing` is that verdict on
  an array of stamps.
Gap policies (see :data:`GAP_POLICIES`): ``"refuse"`` (the default of the
command line: the user decides), ``"split"`` (cut the log at every gap and
analyse the longest gap-free segment), ``"ignore"`` (treat the samples as
contiguous, accepting the error that makes). Interpolating across a gap is not
offered: it would invent data whose noise is not the sensor's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._medians import median_inplace
from ._validate import positive
from .errors import InputError

__all__ = [
    "GAP_POLICIES",
    "GAP_FACTOR",
    "JITTER_NOTE",
    "JITTER_LIMIT",
    "BURST_MIN_GAPS",
    "BURST_GAP_SHARE",
    "BURST_GAP_TIME",
    "RATE_TOLERANCE",
    "TimingReport",
    "check_timing",
    "judge_timing",
    "uniform_timing",
]

#: What to do with dropped samples: stop, analyse the longest gap-free segment,
#: or treat the samples as contiguous.
GAP_POLICIES = ("refuse", "split", "ignore")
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
#: Largest relative difference accepted between a stated sample rate and the
#: one the timestamps give. [1]
RATE_TOLERANCE = 0.01

# A logger that stamps batches of b samples repeats (b - 1) / b of its stamps, at least half; a few
# duplicated rows repeat far fewer. Only orders the two hints of a refusal.
_BATCHED_SHARE = 0.1
# What to do when the stamps, not the samples, are wrong (the command line's flags).
_DROP_STAMPS = "pass {@time_column=none} {@sample_rate=HZ}"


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


def _intervals(median, n_intervals, span, bound=0.0):
    """The interval numbers every time-stamp message quotes, as plain floats (with the median's bound, if any)."""
    within = f" (within {bound:.3g} s)" if bound else ""
    text = f"median interval {median:.6g} s{within}, mean interval from the span {span / n_intervals:.6g} s"
    if median > 0 and span > 0:
        text += f" (ratio {span / n_intervals / median:.4g})"
    return text


def _percent(share):
    """A share as a plain percentage, e.g. ``0.0712 -> '7.12%'``, ``1e-5 -> '0.001%'``."""
    return f"{round(100 * share, 4):.3g}%"


def _drop_stamps_hint(n_intervals, span, why):
    """What to do when the stamps are wrong but the sensor samples uniformly."""
    rate = f" (the span gives {n_intervals / span:.6g} Hz)" if span > 0 else ""
    return f"if {why} and the sensor samples uniformly, {_DROP_STAMPS}{rate}"


def check_timing(time, expected_rate=None, *, file=None, line_of=None, tolerance=RATE_TOLERANCE):
    """Measure the sampling of a log from its timestamps, refusing stamps that are not honest.

    The statistics of the stamps (median interval, gaps, the time the
    gap-free segments cover, the jitter) are computed exactly, with one
    scratch array of intervals, and judged by :func:`judge_timing`, the
    verdict :class:`gyrolab.streaming.TimingAccumulator` calls on the same
    statistics gathered block by block. With ``d`` the intervals between
    stamps, gaps are intervals longer than ``GAP_FACTOR * median(d)``
    (dropped samples; what to do with them is the caller's gap policy). The
    sample interval `dt` is the time the gap-free segments cover divided by
    their number of intervals (the pooled ``(n - 1) / span`` of those
    segments), and the jitter is the RMS of the gap-free intervals about
    `dt`. The stamps are refused as irregular when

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
        As :func:`judge_timing`; and `time` not one series.
    """
    t = np.asarray(time, dtype=np.float64)
    if t.ndim != 1:
        raise InputError(f"the time stamps have shape {t.shape}; one stamp per sample is needed", file=file)
    return judge_timing(_ArrayStamps(t), expected_rate, file=file, line_of=line_of, tolerance=tolerance)


def judge_timing(stamps, expected_rate=None, *, file=None, line_of=None, tolerance=RATE_TOLERANCE):
    """The verdict on a log's time stamps, from the statistics a pass over them gathered.

    The one home of the time-stamp rules (which intervals are gaps, the sample
    interval, the jitter, bursts, the stated-rate check) and of every message
    they give: :func:`check_timing` calls it on statistics computed exactly
    from an array, :class:`gyrolab.streaming.TimingAccumulator` on statistics
    gathered block by block. `stamps` answers these questions, in this order,
    each asked only when the verdict needs it:

    - ``n``: the number of stamps; ``first``, ``last``: the first and last
      stamp [s];
    - ``non_finite()``: None, or ``(i, value)`` of the first stamp that is not
      finite;
    - ``median()``: ``(median, bound)``, the median interval (every interval
      counted) and how far the exact one may lie from it [s];
    - ``not_increasing()``: None, or ``(i, stamp, before, backwards, repeats)``
      for the first stamp not later than the one before: its index, it and the
      stamp before [s], and how many intervals are negative and zero;
    - ``gaps(limit)``: ``(before, seconds, time, covered)`` for the intervals
      longer than `limit` [s]: the index of the sample before each, its length
      [s], the stamp before it [s], and the time the gap-free segments cover [s];
    - ``jitter(dt, before)``: ``(sum_squares, largest)``, the sum of the squared
      deviations from `dt` of the intervals that are not gaps [s^2] and the
      largest absolute one [s];
    - ``first_irregular(dt, limit)``: ``(lo, hi)``: the first interval that is
      no gap and lies farther than `limit` from `dt` ends at one of the samples
      ``lo..hi`` (``lo == hi`` when it is known exactly).

    Parameters
    ----------
    stamps : object
        The statistics, as above.
    expected_rate, file, line_of, tolerance
        As :func:`check_timing`.

    Returns
    -------
    TimingReport

    Raises
    ------
    InputError
        Fewer than 2 stamps, a non-finite stamp, a stamp not later than the one
        before, irregular stamps (each naming the first such sample and line and
        quoting the median interval, the span's mean interval and their ratio),
        or a stated rate that disagrees with the timestamps.
    """
    n = stamps.n
    if n < 2:
        raise InputError(
            f"the time column has {n} stamps, at least 2 are needed to infer a sample rate",
            "record a longer log",
            file=file,
        )
    bad = stamps.non_finite()
    if bad is not None:
        i, value = bad
        raise InputError(
            f"timestamp of sample {i} is {value}",
            "every sample needs a finite time stamp; repair the log or drop the time column "
            "and give the sample rate",
            file=file,
            **_where(line_of, i),
        )
    n_int = n - 1
    span = stamps.last - stamps.first
    median, bound = stamps.median()
    disorder = stamps.not_increasing()
    if disorder is not None:
        _refuse_not_increasing(*disorder, n_int, span, _intervals(median, n_int, span, bound), file, line_of)
    gi, gap_seconds, gap_time, covered = stamps.gaps(GAP_FACTOR * median)
    n_regular = n_int - gi.size  # >= n_int / 2: the intervals up to the median are never gaps
    dt = covered / n_regular
    missing = np.maximum(np.rint(gap_seconds / dt).astype(np.int64) - 1, 1)
    sum_squares, jitter_max = stamps.jitter(dt, gi)
    jitter_std = math.sqrt(sum_squares / n_regular)
    numbers = (
        f"{_intervals(median, n_int, span, bound)}; gap-free segments: interval {dt:.6g} s, jitter "
        f"{_percent(jitter_std / dt)} (RMS), {gi.size} gap(s) in {n_int} intervals holding "
        f"{_percent(1.0 - covered / span)} of the span"
    )
    bursts = (
        gi.size >= BURST_MIN_GAPS and gi.size >= BURST_GAP_SHARE * n_int and covered <= (1 - BURST_GAP_TIME) * span
    )
    if bursts or jitter_std > JITTER_LIMIT * dt:
        if bursts:
            what, lo = "the time stamps come in bursts: short intervals separated by long gaps", int(gi[0]) + 1
            hi = lo
        else:
            lo, hi = stamps.first_irregular(dt, JITTER_LIMIT * dt)
            what = f"the sample intervals scatter by more than {JITTER_LIMIT:.0%} of the interval"
        at = f"sample {lo}" if lo == hi else f"one of samples {lo}..{hi}"
        raise InputError(
            f"{what} ({numbers}; the first irregular interval ends at {at})",
            _drop_stamps_hint(n_int, span, "the logger stamps samples in batches or late (USB, BLE)")
            + "; if the samples really are this irregular, the log cannot be analysed as uniformly sampled",
            file=file,
            **_where(line_of, lo),
        )
    notes = []
    if jitter_std > JITTER_NOTE * dt:
        notes.append(
            f"time stamps jitter by {_percent(jitter_std / dt)} of the sample interval (RMS, largest "
            f"{_percent(jitter_max / dt)}); analysed as uniform samples at {1.0 / dt:.6g} Hz"
        )
    if abs(median - dt) > JITTER_NOTE * dt + bound:  # beyond what the median's bound may explain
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
                "drop {@sample_rate} to use the time stamps, or pass {@time_column=none} to ignore them",
                file=file,
            )
    return TimingReport(
        n_samples=int(n),
        sample_rate=rate,
        dt=dt,
        duration=span,
        jitter_std=jitter_std,
        jitter_max=jitter_max,
        expected_rate=expected_rate,
        gap_index=(gi + 1).astype(np.int64),
        gap_missing=missing,
        gap_seconds=gap_seconds,
        gap_time=gap_time,
        median_dt=median,
        notes=tuple(notes),
    )


def _refuse_not_increasing(i, stamp, before, back, same, n_int, span, intervals, file, line_of):
    """Raise InputError at the first stamp not later than the one before, with how many there are."""
    kind = "repeats the one before" if stamp == before else "is earlier than the one before"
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
        f"timestamp of sample {i} ({stamp:.15g} s) {kind} ({before:.15g} s); time must increase "
        f"({', '.join(counts)}; {intervals})",
        todo,
        file=file,
        **_where(line_of, i),
    )


class _ArrayStamps:
    """What :func:`judge_timing` asks, computed exactly from stamps in memory (one scratch array of intervals)."""

    def __init__(self, t):
        self.t = t
        self.n = int(t.size)
        self.first, self.last = (float(t[0]), float(t[-1])) if t.size else (0.0, 0.0)
        self.d = None

    def non_finite(self):
        finite = np.isfinite(self.t)
        if finite.all():
            return None
        i = int(np.flatnonzero(~finite)[0])
        return i, float(self.t[i])

    def median(self):
        t = self.t
        self.d = d = np.diff(t)
        median = median_inplace(d)  # reorders d; recomputed in place (one scratch array, not two)
        np.subtract(t[1:], t[:-1], out=d)
        return median, 0.0

    def not_increasing(self):
        t, d = self.t, self.d
        bad = d <= 0
        if not bad.any():
            return None
        i = int(np.argmax(bad)) + 1
        del bad
        return i, float(t[i]), float(t[i - 1]), int(np.count_nonzero(d < 0)), int(np.count_nonzero(d == 0))

    def gaps(self, limit):
        t, d = self.t, self.d
        gi = np.flatnonzero(d > limit)
        # Gap-free segments: samples starts[k] .. ends[k]; their pooled (intervals) / (time) is the rate.
        starts = np.concatenate([[0], gi + 1])
        ends = np.concatenate([gi, [d.size]])
        return gi, d[gi].astype(np.float64), t[gi].astype(np.float64), float(np.sum(t[ends] - t[starts]))

    def jitter(self, dt, before):
        d = self.d  # in place: no temporaries the size of the log
        d -= dt
        d[before] = 0.0
        return float(np.dot(d, d)), float(max(d.max(), -d.min()))

    def first_irregular(self, dt, limit):
        i = int(np.argmax(np.abs(self.d) > limit)) + 1  # d holds the deviations from dt, gaps 0 (jitter)
        return i, i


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

"""gyrolab.timing: time-stamp checks (rate, jitter, gaps, irregular stamps).

Every log here is built from its construction (a true rate, a known pattern of
intervals), so the expected rate is a closed form of that construction, never a
number the code under test produced.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from gyrolab.errors import InputError
from gyrolab.timing import (
    BURST_GAP_SHARE,
    JITTER_LIMIT,
    check_timing,
    uniform_timing,
)

RNG_SEED = 20240611
DT = 0.01  # true sample interval of every log below [s] (100 Hz)
DROP_STAMPS = "pass time_column='none' sample_rate=HZ"


def _stamps(intervals):
    """Time stamps [s] starting at 0 with the given intervals [s]."""
    return np.concatenate([[0.0], np.cumsum(intervals)])


def _span_rate(message):
    """The rate [Hz] a refusal quotes as 'the span gives R Hz'."""
    m = re.search(r"the span gives ([0-9.e+-]+) Hz", message)
    assert m, message
    return float(m.group(1))


def _refusal(t, **kw):
    with pytest.raises(InputError) as info:
        check_timing(t, **kw)
    text = str(info.value)
    assert "np." not in text and "float64" not in text  # numbers are plain floats
    return text


# ---------------------------------------------------------------------------
# regular logs, with and without gaps: behave as before


def test_check_timing_measures_rate_jitter_and_gaps():
    i = np.arange(10_000)
    jitter = np.where(i % 4 == 0, 1e-5, 0.0)  # intervals: 1/4 are dt - 1e-5, 1/4 dt + 1e-5, 1/2 exact
    t = i * DT + jitter
    keep = np.ones(i.size, dtype=bool)
    keep[[1000, 1001, 1002]] = False  # one gap of 3 dropped samples
    keep[5000] = False  # one gap of 1
    rep = check_timing(t[keep])
    # The rate is (intervals) / (time) over the gap-free segments: sample 0 is the only jittered segment
    # end (+1e-5 s), so the segments cover 9993 intervals in 99.93 s - 1e-5 s.
    assert rep.sample_rate == pytest.approx(9993 / (9993 * DT - 1e-5), rel=1e-9)
    assert rep.median_dt == pytest.approx(DT, rel=1e-9)  # the median interval is an exact one
    assert rep.n_gaps == 2 and rep.dropped_samples == 4 and rep.longest_gap_samples == 3
    assert rep.longest_gap_seconds == pytest.approx(0.04, rel=1e-9)  # samples 999 -> 1003, both unjittered
    # half the regular intervals deviate by 1e-5, half by 0: RMS 1e-5/sqrt(2); the 6 intervals the gaps
    # removed shift the proportions by < 1e-3, and dt differs from 0.01 s by 1e-9 s (1e-4 of 1e-5)
    assert rep.jitter_std == pytest.approx(1e-5 / math.sqrt(2), rel=1e-3)
    assert rep.jitter_max == pytest.approx(1e-5, rel=1e-3)
    assert [tuple(s) for s in rep.segments()] == [(0, 1000), (1000, 4997), (4997, 9996)]
    assert rep.longest_segment() == (4997, 9996)
    assert rep.notes == ()  # 0.07 % jitter: nothing to say


@pytest.mark.parametrize("seed", [RNG_SEED, RNG_SEED + 1])
def test_randomly_dropped_samples_are_gaps_not_irregular(seed):
    rng = np.random.default_rng(seed)
    n = 50_000
    keep = rng.random(n) > 0.02  # 2 % of the samples lost at random
    keep[[0, -1]] = True
    rep = check_timing(np.arange(n)[keep] * DT)
    runs = np.count_nonzero(np.diff(np.flatnonzero(keep)) > 1)  # runs of lost samples
    assert rep.n_gaps == runs and rep.dropped_samples == n - keep.sum()
    assert rep.sample_rate == pytest.approx(1 / DT, rel=1e-9)  # gap-free intervals are exact (float rounding)
    assert rep.span_dt == pytest.approx((n - 1) * DT / (keep.sum() - 1), rel=1e-12)


def test_one_long_pause_is_a_gap_not_irregular():
    i = np.arange(20_000)
    t = np.concatenate([i * DT, 1000.0 + i * DT])  # a pause of 800 s: more time missing than recorded
    rep = check_timing(t)
    assert rep.n_gaps == 1 and rep.sample_rate == pytest.approx(1 / DT, rel=1e-9)
    assert rep.longest_segment() == (0, 20_000)


def test_uniform_timing_has_no_jitter_or_gaps():
    rep = uniform_timing(1000, 50.0)
    assert rep.dt == 0.02 and rep.median_dt == 0.02 and rep.n_gaps == 0 and rep.notes == ()
    assert rep.duration == pytest.approx(19.98, rel=1e-12)


def test_stated_rate_must_agree_with_the_stamps():
    with pytest.raises(InputError, match=r"give a sample rate of 100 Hz but 120 Hz was stated"):
        check_timing(np.arange(100) * DT, expected_rate=120.0)
    rep = check_timing(np.arange(100) * DT, expected_rate=100.5)  # 0.5 % apart: within the 1 % tolerance
    assert rep.expected_rate == 100.5


# ---------------------------------------------------------------------------
# honest but imperfect clocks: accepted at the right rate, with a note


@pytest.mark.parametrize("seed", [RNG_SEED, RNG_SEED + 1])
def test_gaussian_stamp_jitter_of_5_percent_is_accepted_with_a_note(seed):
    n = 100_000
    t = np.arange(n) * DT + np.random.default_rng(seed).normal(0.0, 0.05 * DT, n)
    rep = check_timing(t)
    # No gaps (an interval of 1.5 dt is 7 sigma of the interval jitter), so the rate is (n - 1) / span;
    # the span's error is about sqrt(2) * 5e-4 s in 1000 s, so 1e-5 leaves a margin of 14.
    assert rep.n_gaps == 0
    assert rep.sample_rate == pytest.approx(1 / DT, rel=1e-5)
    # Interval = difference of two independent stamp errors: RMS sqrt(2) * 5 %; the RMS of 1e5 intervals
    # has a relative standard error below 1 % (neighbouring intervals are correlated), 3 % is 3 sigma.
    assert rep.jitter_std / rep.dt == pytest.approx(0.05 * math.sqrt(2), rel=0.03)
    assert len(rep.notes) == 1 and "jitter by 7." in rep.notes[0] and "of the sample interval" in rep.notes[0]
    assert rep.to_dict()["notes"] == list(rep.notes)


@pytest.mark.parametrize("seed", [RNG_SEED, RNG_SEED + 1])
def test_a_clock_running_1_percent_fast_is_accepted_at_its_own_rate(seed):
    n = 100_000
    fast = 1.01  # the logger's clock counts 1.01 s per second: every interval reads 1 % long
    t = fast * (np.arange(n) * DT + np.random.default_rng(seed).normal(0.0, 1e-3 * DT, n))
    rep = check_timing(t)
    # (n - 1) / span with a span error of about 1.4e-5 s in 1010 s: 1e-7 is a margin of 7
    assert rep.sample_rate == pytest.approx(1 / (fast * DT), rel=1e-7)
    assert rep.n_gaps == 0 and rep.notes == ()  # 0.14 % jitter: nothing to say


def test_millisecond_stamps_give_the_true_rate_not_one_over_the_median():
    # A 300 Hz logger stamping in whole milliseconds: intervals of 3, 3, 4 ms, median 3 ms (333 Hz).
    n = 30_001
    t = np.floor(np.arange(n) * 1000 / 300) / 1000
    rep = check_timing(t)
    assert rep.sample_rate == pytest.approx(300.0, rel=1e-9)  # 30000 intervals in exactly 100 s
    assert rep.median_dt == pytest.approx(0.003, rel=1e-9)
    assert any("median interval (0.003 s)" in note for note in rep.notes)


@pytest.mark.parametrize("count", [20_000, 20_001])
def test_mild_alternation_gives_the_same_rate_for_odd_and_even_counts(count):
    # Intervals alternate 0.85 dt, 1.15 dt (15 % spread, below the limit): accepted. The median is
    # 0.85 dt, dt or 1.15 dt depending on the count; the rate must be the count of intervals over the span.
    intervals = np.where(np.arange(count) % 2 == 0, 0.85 * DT, 1.15 * DT)
    rep = check_timing(_stamps(intervals))
    span = (count // 2) * 2 * DT + (count % 2) * 0.85 * DT  # closed form of the construction
    assert rep.sample_rate == pytest.approx(count / span, rel=1e-9)
    assert rep.jitter_std / rep.dt == pytest.approx(0.15, rel=1e-3)  # every interval is 15 % off (to 1/count)
    assert rep.n_gaps == 0 and rep.notes


# ---------------------------------------------------------------------------
# irregular stamps: refused with the numbers, where, and what to do


def test_batched_equal_stamps_are_refused_with_the_share_and_the_span_rate():
    # A true 100 Hz sensor whose logger stamps each batch of 8 samples with one time, every 80 ms.
    n = 8 * 2000
    t = (np.arange(n) // 8) * 8 * DT
    text = _refusal(t, file="imu.csv", line_of=lambda i: i + 2)
    assert text.startswith("imu.csv, line 3: timestamp of sample 1 (0 s) repeats the one before (0 s)")
    assert f"{7 * 2000} of the {n - 1} stamps after the first (87.5%) repeat the one before" in text
    assert "median interval 0 s" in text
    assert DROP_STAMPS in text and text.index(DROP_STAMPS) < text.index("duplicated")  # batching first
    # (n - 1) / span: 15999 intervals in 1999 * 80 ms
    assert _span_rate(text) == pytest.approx((n - 1) / (1999 * 8 * DT), rel=1e-5)


@pytest.mark.parametrize("seed", [RNG_SEED, RNG_SEED + 1])
def test_batched_near_equal_stamps_are_refused_as_bursts(seed):
    # As above, but the stamps of a batch are 50 us apart plus up to 10 us of noise (stamped on arrival).
    n = 8 * 2000
    i = np.arange(n)
    t = (i // 8) * 8 * DT + (i % 8) * 5e-5 + np.random.default_rng(seed).uniform(0.0, 1e-5, n)
    text = _refusal(t, file="imu.csv", line_of=lambda k: k + 2)
    # the first gap is the interval from sample 7 to sample 8 (file line 10)
    assert text.startswith("imu.csv, line 10: the time stamps come in bursts")
    median = float(re.search(r"median interval ([0-9.e+-]+) s", text).group(1))
    assert 5e-5 <= median <= 6e-5  # 50 us apart plus the difference of two noises in [0, 10 us]
    mean = float(re.search(r"mean interval from the span ([0-9.e+-]+) s", text).group(1))
    assert mean == pytest.approx(DT, rel=1e-3)  # 8 samples per 80 ms, to the last batch's 0.35 ms
    ratio = float(re.search(r"\(ratio ([0-9.e+-]+)\)", text).group(1))
    assert ratio == pytest.approx(mean / median, rel=1e-3)
    assert "1999 gap(s)" in text
    assert DROP_STAMPS in text and _span_rate(text) == pytest.approx(1 / DT, rel=1e-3)


def test_batches_spread_over_half_the_period_are_refused_as_bursts():
    # 8 samples stamped 40/7 ms apart, then a 40 ms pause: a 100 Hz sensor read out in bursts.
    n = 8 * 2000
    i = np.arange(n)
    t = (i // 8) * 8 * DT + (i % 8) * (4 * DT / 7)
    text = _refusal(t)
    assert "come in bursts" in text and DROP_STAMPS in text
    assert _span_rate(text) == pytest.approx((n - 1) / ((2000 - 1) * 8 * DT + 4 * DT), rel=1e-5)


@pytest.mark.parametrize("first", [0.005, 0.015])
@pytest.mark.parametrize("count", [10_000, 10_001])
def test_alternating_5_and_15_ms_is_refused_with_the_same_rate_for_odd_and_even_counts(count, first):
    other = 0.02 - first
    intervals = np.where(np.arange(count) % 2 == 0, first, other)
    text = _refusal(_stamps(intervals))
    # Refused whatever the median is (5, 10 or 15 ms): as bursts or as a 50 % spread of the intervals.
    assert "come in bursts" in text or f"scatter by more than {JITTER_LIMIT:.0%}" in text
    span = (count // 2) * 0.02 + (count % 2) * first  # closed form of the construction
    assert _span_rate(text) == pytest.approx(count / span, rel=1e-5)  # 6 digits printed
    assert _span_rate(text) == pytest.approx(100.0, rel=1e-3)  # odd or even: 100 Hz to 1/count
    assert DROP_STAMPS in text


def test_one_repeated_stamp_is_refused_as_a_duplicate_row_first():
    t = np.arange(100) * DT
    t[7] = t[6]
    text = _refusal(t, file="log.csv", line_of=lambda k: k + 2)
    assert text.startswith("log.csv, line 9: timestamp of sample 7 (0.06 s) repeats the one before (0.06 s)")
    assert "1 of the 99 stamps after the first (1.01%) repeat the one before" in text
    assert "median interval 0.01 s" in text
    assert text.index("duplicated") < text.index(DROP_STAMPS)  # 1 % is not batching: duplicates first


def test_a_backwards_stamp_is_refused_with_its_line():
    t = np.arange(100) * DT
    t[40] = t[38]
    text = _refusal(t, file="log.csv", line_of=lambda k: k + 2)
    assert re.match(r"log.csv, line 42: timestamp of sample 40 \(0.38 s\) is earlier than the one before \(0.39 s\)", text)
    assert "1 of the 99 stamps after the first (1.01%) go backwards" in text and "sort the log by time" in text and DROP_STAMPS in text


def test_a_non_finite_stamp_is_refused_as_a_plain_float():
    t = np.arange(10) * DT
    t[3] = np.nan
    text = _refusal(t, file="log.csv", line_of=lambda k: k + 2)
    assert text.startswith("log.csv, line 5: timestamp of sample 3 is nan")


def test_bursts_need_many_gaps_not_a_few_pauses():
    # Three pauses of 1000 s in 100 000 samples: 3 gaps in 0.003 % of the intervals hold 97 % of the span.
    # That is the gap policy's business, not a batching logger.
    t = np.arange(100_000) * DT
    for k in (25_000, 50_000, 75_000):
        t[k:] += 1000.0
    rep = check_timing(t)
    assert rep.n_gaps == 3 and 3 < BURST_GAP_SHARE * 100_000
    assert rep.sample_rate == pytest.approx(1 / DT, rel=1e-9)

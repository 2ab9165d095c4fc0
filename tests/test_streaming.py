"""gyrolab.streaming: Allan deviation and log checks from blocks equal the in-memory ones.

References: :func:`gyrolab.allan.allan_deviation` (itself checked against
allantools in test_allan) and :func:`gyrolab.timing.check_timing` (checked in
test_timing), on the same records; the spike check from blocks is tested in
test_spikes. Blocks are small and of odd sizes, so that many of them and the
carry-over across them are exercised; ``block_samples`` of the Allan passes is
small too, so that cluster sizes far beyond one window (the far reads and the
kept cluster edges) are exercised as well as those inside one.
"""

from __future__ import annotations

import os
import re
import warnings

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from gyrolab.allan import GyrolabWarning, allan_deviation
from gyrolab.errors import GyrolabError, InputError
from gyrolab.io import iter_imu_chunks, read_imu_log
from gyrolab.streaming import (
    MEDIAN_BITS,
    AllanSpool,
    TimingAccumulator,
    streaming_allan,
    streaming_moments,
    streaming_timing,
)
from gyrolab.timing import check_timing

SEED = 20261216
N = 1_000_000
DT = 0.01  # [s]


def _blocks(x, size):
    return (x[i : i + size] for i in range(0, x.size, size))


def _noise(kind, n=N, seed=SEED):
    rng = np.random.default_rng(seed)
    if kind == "white":
        return 3.0 + 0.05 * rng.standard_normal(n)  # with a bias: the mean is removed
    if kind == "random-walk":
        return np.cumsum(1e-3 * rng.standard_normal(n))
    # flicker: white noise shaped to a 1/f power spectrum in the frequency domain
    f = np.fft.rfftfreq(n)
    spec = np.fft.rfft(rng.standard_normal(n))
    spec[1:] /= np.sqrt(f[1:])
    spec[0] = 0.0
    return np.fft.irfft(spec, n)


def _assert_same_result(a, b):
    # 1e-9 relative (the target): the blocks change only the order of additions in the
    # mean and the sums; measured agreement is 1e-14 (white, flicker) to 1e-11 (random walk).
    np.testing.assert_array_equal(a.m, b.m)
    np.testing.assert_array_equal(a.n_terms, b.n_terms)
    np.testing.assert_array_equal(a.alpha, b.alpha)
    assert a.alpha_source == b.alpha_source
    for name in ("deviation", "ci_low", "ci_high", "edf"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=1e-9, atol=0, err_msg=name)
    assert (a.n_samples, a.overlapping, a.confidence) == (b.n_samples, b.overlapping, b.confidence)
    assert b.dt == pytest.approx(a.dt, rel=1e-12)  # equal, or from a streaming time-stamp check (rounding)


@pytest.mark.parametrize("kind", ["white", "flicker", "random-walk"])
@pytest.mark.parametrize("taus,overlapping", [
    ("octave", True), ("log", True), (np.array([0.01, 0.37, 10.0, 999.0, 4999.0]), False),
])
def test_streaming_allan_equals_allan_deviation(kind, taus, overlapping):
    y = _noise(kind)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GyrolabWarning)  # 0.37 s is rounded to 37 samples in both
        ref = allan_deviation(y, DT, taus, overlapping=overlapping)
        got = streaming_allan(_blocks(y, 77_777), DT, taus, overlapping=overlapping, block_samples=8192)
    assert (ref.alpha_source.count("acf"), got.m.max()) > (0, 8192)  # identified taus, and m beyond a window
    _assert_same_result(ref, got)


def test_streaming_allan_from_a_parquet_log_read_in_chunks(tmp_path):
    n = 200_000
    rate = _noise("white", n).astype(np.float32)
    path = tmp_path / "log.parquet"
    pq.write_table(pa.table({"t_us": np.arange(n, dtype=np.int64) * 10_000, "gyro_x [deg/s]": rate}), path,
                   row_group_size=30_000)
    whole = read_imu_log(path)
    ref = allan_deviation(whole.rate("x"), whole.dt, "log")
    timing = TimingAccumulator(file=path)

    def rates():  # one read of the file feeds the time-stamp check and the Allan pass
        for c in iter_imu_chunks(path, chunk_samples=12_345):
            timing.add(c.time)
            yield c.gyro["x"]

    got = streaming_allan(rates(), lambda: timing.report().dt, "log", block_samples=4096)
    assert timing.report().dt == pytest.approx(whole.dt, rel=1e-12)  # same covered time, other summation order
    _assert_same_result(ref, got)


def test_temporary_file_is_gone_after_an_error_or_interrupt(tmp_path):
    y = _noise("white", 50_000)
    y[31_234] = np.nan
    with pytest.raises(InputError, match=r"rate sample 31234 is nan"):
        streaming_allan(_blocks(y, 1000), DT, tmp_dir=tmp_path)
    assert os.listdir(tmp_path) == []

    def interrupted():
        yield y[:1000]
        assert os.listdir(tmp_path) == []  # unnamed while in use: nothing to leave behind
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        streaming_allan(interrupted(), DT, tmp_dir=tmp_path)
    assert os.listdir(tmp_path) == []


def test_spool_segment_allan_replacement_and_moments_equal_the_in_memory_ones():
    # The record is spooled once; a segment's Allan deviation (cumulative sum in place from the
    # segment's first slot), replaced samples and the moments equal numpy's on the same slice.
    y = _noise("flicker", 300_000)
    start, stop = 12_345, 250_001
    spikes = np.array([20_000, 20_002, 100_000]) - start  # in the segment's numbering, two close together
    with AllanSpool() as spool:
        for b in _blocks(y, 9_999):
            spool.add(b)
        np.testing.assert_array_equal(spool.read(start, start + 10), y[start:start + 10])
        seg = y[start:stop].copy()
        values = np.array([1.0, 2.0, 3.0])
        spool.replace(spikes + start, values)
        seg[spikes] = values
        n, mean, std, lo, hi = streaming_moments(spool.blocks(start, stop, 7_001))
        assert (n, lo, hi) == (seg.size, seg.min(), seg.max())
        # shifted sums in another order: rounding only (1e-12, the flicker record's mean is near 0)
        assert mean == pytest.approx(np.mean(seg), rel=1e-9, abs=1e-12 * np.std(seg))
        assert std == pytest.approx(np.std(seg), rel=1e-12)
        got = spool.allan(DT, "log", start=start, stop=stop, block_samples=4096)
        with pytest.raises(GyrolabError, match="cumulative sum"):
            spool.read(0, 1)  # consumed
    _assert_same_result(allan_deviation(seg, DT, "log"), got)


def test_segment_dt_is_check_timing_on_the_segment():
    t = _stamps(jitter=0.001)
    acc = TimingAccumulator()
    for b in _blocks(t, 5_555):
        acc.add(b)
    report = acc.report()
    edges = [0, *report.gap_index.tolist(), t.size]
    assert len(edges) > 10
    for start, stop in zip(edges[:-1], edges[1:]):  # every gap-free segment, the first and the last too
        if stop - start > 2:
            assert acc.segment_dt(start, stop) == check_timing(t[start:stop]).dt  # the same floats: equal
    with pytest.raises(GyrolabError, match="not the ends"):
        acc.segment_dt(edges[1] + 1, edges[2])


def test_too_short_record_is_refused():
    with pytest.raises(InputError, match="at least 2 are needed"):
        streaming_allan([np.ones(1)], DT)


# ---------------------------------------------------------------------------
# time stamps


def _stamps(n=200_000, jitter=0.003, n_gaps=40, seed=SEED):
    rng = np.random.default_rng(seed)
    d = DT * (1.0 + jitter * rng.standard_normal(n - 1))
    d[rng.choice(n - 1, n_gaps, replace=False)] *= rng.integers(2, 9, n_gaps)  # dropped samples
    return 1.7e9 + np.concatenate([[0.0], np.cumsum(d)])


def test_streaming_timing_equals_check_timing_but_for_a_bounded_median():
    t = _stamps()
    ref = check_timing(t - t[0])
    got = streaming_timing(_blocks(t - t[0], 999))
    assert got.n_samples == ref.n_samples
    np.testing.assert_array_equal(got.gap_index, ref.gap_index)
    np.testing.assert_array_equal(got.gap_missing, ref.gap_missing)
    np.testing.assert_array_equal(got.gap_seconds, ref.gap_seconds)
    np.testing.assert_array_equal(got.gap_time, ref.gap_time)
    # dt = covered / intervals: the covered time is span minus the gaps here, summed per segment
    # there, which differ by rounding (a few ulp of the span over n intervals).
    assert got.dt == pytest.approx(ref.dt, rel=1e-12)
    assert got.duration == ref.duration
    # jitter from sums about a provisional interval, moved to dt: cancellation of ~(dt - c)^2 terms only
    assert got.jitter_std == pytest.approx(ref.jitter_std, rel=1e-9)
    assert got.jitter_max == pytest.approx(ref.jitter_max, rel=1e-9)
    # the median is a bin of relative width 2^-MEDIAN_BITS; the stated bound holds
    assert abs(got.median_dt - ref.median_dt) <= 2.0 ** -(MEDIAN_BITS + 1) * ref.median_dt * (1 + 2.0 ** -MEDIAN_BITS)
    assert "0 interval(s) that close to the gap threshold" in got.notes[-1]


def _lines(i):
    return i + 2  # a CSV's header is line 1


def _refusals(t, size, **kw):
    """What check_timing and the streaming check (re-reading its stamps where it needs to) say of `t`."""
    with pytest.raises(InputError) as mem:
        check_timing(t, file="log.csv", line_of=_lines, **kw)
    with pytest.raises(InputError) as streamed:
        acc = TimingAccumulator(file="log.csv", line_of=_lines, stamps=lambda a, b: t[a:b], **kw)
        for b in _blocks(t, size):
            acc.add(b)
        acc.report()
    return str(mem.value), str(streamed.value)


def _but_the_median(text):
    """A time-stamp message without the numbers that follow from the median interval."""
    text = re.sub(r"median interval [0-9.e+-]+ s( \(within [0-9.e+-]+ s\))?", "median interval M s", text)
    return re.sub(r"\(ratio [0-9.e+-]+\)", "(ratio R)", text)


def _scattered(n=20_000, seed=SEED):
    # regular until sample 2345, then intervals of 0.6, 1.0 or 1.3 times 10 ms (35, 30, 35 %), each within 1 %:
    # median 10 ms, no gaps (1.3 < 1.5 medians), 28 % RMS; the first of them 0.5, irregular
    rng = np.random.default_rng(seed)
    spread = np.where(np.arange(n - 1) < 2_344, 1.0, rng.choice([0.6, 1.0, 1.3], n - 1, p=[0.35, 0.3, 0.35]))
    d = DT * spread * (1.0 + 0.01 * rng.uniform(-1, 1, n - 1))
    d[2_344] = 0.5 * DT
    return np.concatenate([[0.0], np.cumsum(d)])


def _refused_stamps():
    repeated = _stamps(n=10_000, n_gaps=0)
    repeated[5_001] = repeated[5_000]
    backwards = _stamps(n=10_000, n_gaps=0)
    backwards[7_000] = backwards[6_998]
    missing = _stamps(n=10_000, n_gaps=0)
    missing[4_321] = np.nan
    return {
        "bursts": (np.concatenate([k * 0.1 + np.arange(10) * 1e-3 for k in range(2000)]), "line 12: the time stamps "
                   "come in bursts", {}),  # 10 stamps per 100 ms: the first gap ends at sample 10
        "repeated": (repeated, "line 5003: timestamp of sample 5001 (1700000050.00334 s) repeats the one before", {}),
        "backwards": (backwards, "line 7002: timestamp of sample 7000 (", {}),
        "non-finite": (missing, "line 4323: timestamp of sample 4321 is nan", {}),
        "scattered": (_scattered(), "line 2347: the sample intervals scatter by more than 25%", {}),
        "stated rate": (_stamps(n=1000, n_gaps=0), "sample rate of 99.9", {"expected_rate": 50.0}),
    }


@pytest.mark.parametrize("case", ["bursts", "repeated", "backwards", "non-finite", "scattered", "stated rate"])
def test_streaming_timing_refuses_what_check_timing_refuses_in_the_same_words(case):
    # one verdict (gyrolab.timing.judge_timing) for both: the same message, file, line and numbers, but for the
    # median interval, which the streaming check bounds rather than computes (and says within what)
    t, expected, options = _refused_stamps()[case]
    mem, streamed = _refusals(t, 777, **options)
    assert expected in mem
    assert _but_the_median(streamed) == _but_the_median(mem)
    if "median interval" in mem:
        assert re.search(r"median interval [0-9.e+-]+ s \(within [0-9.e+-]+ s\)", streamed)


def test_a_scattered_log_is_located_exactly_when_the_stamps_can_be_read_again():
    t = _scattered()
    mem, _ = _refusals(t, 999)
    assert "the first irregular interval ends at sample 2345)" in mem
    with pytest.raises(InputError) as err:  # one pass only: the run of intervals it lies in
        streaming_timing(_blocks(t, 999), file="log.csv", line_of=_lines)
    lo, hi = map(int, re.search(r"ends at one of samples (\d+)\.\.(\d+)\)", str(err.value)).groups())
    assert lo <= 2_345 <= hi and hi - lo < 4096 + 999 and str(err.value).startswith(f"log.csv, line {lo + 2}: ")

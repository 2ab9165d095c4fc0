"""gyrolab.spikes: spikes found robustly, in memory and from blocks alike, and replaced by one rule.

The in-memory check (:func:`gyrolab.spikes.find_outliers`) is checked against
spikes placed at known samples of simulated noise; the block check
(:func:`gyrolab.spikes.streaming_outliers`) against the in-memory one on the
same records, in blocks of odd sizes, so that the carry-over across them is
exercised.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyrolab.errors import InputError
from gyrolab.spikes import find_outliers, replace_outliers, spike_replacements, streaming_outliers
from gyrolab.streaming import MEDIAN_BITS

RNG_SEED = 20240611
SEED = 20261216


def _blocks(x, size):
    return (x[i : i + size] for i in range(0, x.size, size))


# ---------------------------------------------------------------------------
# in memory

def test_find_outliers_finds_spikes_not_steps_or_drift():
    rng = np.random.default_rng(RNG_SEED)
    n = 1_000_000
    x = 0.05 * rng.standard_normal(n) + np.cumsum(2e-4 * rng.standard_normal(n))  # white + random walk
    x[500_000:] += 2.0  # a step of 28 sigma of the difference: a real change of rate, not a glitch
    spikes = [1234, 777_777, 999_000]
    x[spikes] += np.array([1.0, -2.0, 0.8])  # 16, 32 and 13 sigma of the difference
    rep = find_outliers(x)
    assert rep.index.tolist() == spikes
    assert rep.scale == pytest.approx(0.05 * math.sqrt(2), rel=0.01)  # MAD of the difference of white noise
    clean = 0.05 * np.random.default_rng(RNG_SEED + 1).standard_normal(n)
    assert find_outliers(clean).count == 0  # k = 8: false-alarm probability < 1e-14 per sample


def test_find_outliers_judges_the_first_and_last_samples():
    # issue 23: a spike at the first or last sample was never flagged. The edge rule: it differs from each of
    # the next (previous) two samples, in the same direction, by more than k robust sigmas.
    n = 100_000
    x = 0.05 * np.random.default_rng(RNG_SEED).standard_normal(n)  # robust sigma 0.05 sqrt(2) of the difference
    y = x.copy()
    y[[0, 2, n - 1]] += [1.0, -1.0, -1.0]  # 14 sigma; a spike at sample 2 does not hide the one at 0
    rep = find_outliers(y)
    assert rep.index.tolist() == [0, 2, n - 1]
    assert rep.excess[0] == min(abs(y[1] - y[0]), abs(y[2] - y[0])) / rep.scale
    assert rep.excess[-1] == min(abs(y[-1] - y[-2]), abs(y[-1] - y[-3])) / rep.scale
    y = x.copy()
    y[1] += 1.0  # next to the edge: the interior rule's, and sample 0 agrees with sample 2
    assert find_outliers(y).index.tolist() == [1]
    y = x.copy()
    y[1:] += 2.0  # a step after the first sample leaves it alone: one sample off the rest, a glitch
    assert find_outliers(y).index.tolist() == [0]
    y = x.copy()
    y[2:] += 2.0  # a step after the second: two samples agree, no spike
    assert find_outliers(y).count == 0


def test_find_outliers_on_quantised_data_falls_back_to_std():
    x = np.zeros(1000)
    x[::50] = 1.0 / 131  # one-count blips: the MAD of the difference is 0
    rep = find_outliers(x)
    assert rep.scale == pytest.approx(np.std(np.diff(x)), rel=1e-12)
    # std(diff) = 1 LSB * sqrt(2/50) = 0.2 LSB, so a one-LSB blip stands 5 "sigma" out: kept at k = 8,
    assert rep.count == 0
    # flagged at k = 3, the first sample too: it differs from samples 1 and 2 alike (the edge rule)
    assert find_outliers(x, threshold=3).index.tolist() == list(range(0, 1000, 50))
    assert find_outliers(np.full(100, 2.0)).count == 0  # constant: no scale, no spikes


def test_replace_outliers_uses_the_median_of_good_neighbours():
    x = np.array([1.0, 2.0, 3.0, 100.0, 5.0, 6.0, 7.0])
    y = replace_outliers(x, [3])
    assert y[3] == np.median([2.0, 3.0, 5.0, 6.0])
    assert x[3] == 100.0  # input untouched
    y = replace_outliers(x, [3, 4])
    assert y[3] == np.median([2.0, 3.0, 6.0]) and y[4] == np.median([3.0, 6.0, 7.0])


def test_spike_replacements_read_only_the_neighbours_and_refuse_a_run_of_spikes():
    x = np.arange(20.0)
    index = [0, 5, 6, 19]
    reads = []

    def read(lo, hi):
        reads.append((lo, hi))
        return x[lo:hi]

    values = spike_replacements(index, x.size, read)
    # 0: median(1, 2); 5: median(3, 4, 7); 6: median(4, 7, 8); 19: median(17, 18)
    assert values.tolist() == [1.5, 4.0, 7.0, 17.5] and max(hi - lo for lo, hi in reads) == 5
    np.testing.assert_array_equal(replace_outliers(x, index)[index], values)
    # sample 10's four neighbours are spikes too: refused (sample 8 and 9 still have a good neighbour)
    with pytest.raises(InputError, match="sample 10 and all its neighbours within two samples are spikes"):
        spike_replacements([8, 9, 10, 11, 12], x.size, lambda lo, hi: x[lo:hi])


# ---------------------------------------------------------------------------
# from blocks


def _spiky(n=300_000, seed=SEED):
    rng = np.random.default_rng(seed)
    x = 0.05 * rng.standard_normal(n) + np.cumsum(1e-4 * rng.standard_normal(n))
    at = rng.choice(np.arange(2, n - 2), 30, replace=False)
    x[at] += rng.choice([-1.0, 1.0], 30) * rng.uniform(1.0, 3.0, 30)  # 20-60 sigma glitches
    return x


@pytest.mark.parametrize("quantum", [0.0, 0.05])  # raw doubles; and coarse steps, a median many share
def test_streaming_outliers_equal_find_outliers(quantum):
    x = _spiky()
    if quantum:
        x = np.round(x / quantum) * quantum
    ref = find_outliers(x)
    got = streaming_outliers(lambda: _blocks(x, 4097))
    assert got.ambiguous == 0  # no difference near the limit: the flags must be find_outliers' own
    np.testing.assert_array_equal(got.report.index, ref.index)
    assert abs(got.report.scale - ref.scale) <= got.scale_bound
    # the stated relative bound: 2^-11 of the MAD and of the median of d (here ~0) together
    assert got.scale_bound <= 2.0 ** -(MEDIAN_BITS + 1) * 1.01 * (ref.scale + 1.4826 * abs(np.median(np.diff(x))))
    np.testing.assert_allclose(got.report.excess, ref.excess, rtol=2.0 ** -MEDIAN_BITS)


def test_streaming_outliers_on_integer_steps_and_the_std_fallback():
    x = np.zeros(10_000)
    x[::3] = 1.0  # differences -1, 0, 1: median 0 (exact: every value in its bin is 0), MAD 1
    x[5000] = 40.0
    ref = find_outliers(x)
    got = streaming_outliers(lambda: _blocks(x, 999))
    np.testing.assert_array_equal(got.report.index, ref.index)
    assert abs(got.report.scale - ref.scale) <= got.scale_bound <= 2.0 ** -(MEDIAN_BITS + 1) * ref.scale * 1.01
    y = np.zeros(10_000)
    y[[100, 7000]] = 9.0  # MAD 0: most differences are 0, so both fall back to std(diff(y))
    ref = find_outliers(y)
    got = streaming_outliers(lambda: _blocks(y, 999))
    np.testing.assert_array_equal(got.report.index, ref.index)
    assert (got.scale_bound, got.report.scale) == (0.0, pytest.approx(ref.scale, rel=1e-12))  # sums about d[0]


def _sized(x, sizes, size):
    """Blocks of the given first sizes, then of `size` (the carry-over at the edges exercised)."""
    start = 0
    for k in sizes:
        yield x[start:start + k]
        start += k
    yield from _blocks(x[start:], size)


@pytest.mark.parametrize("sizes", [(), (1,), (2,), (1, 1, 1)])
@pytest.mark.parametrize("n", [10_000, 10_001 + 998, 10_002 + 998])  # the last block of 999, 1 or 2 samples
def test_streaming_outliers_judge_the_first_and_last_samples_as_find_outliers(sizes, n):
    # spikes at both ends and one sample from each end: the edge rule and the interior one, whatever the blocks
    for at in ([0, n - 1], [1, n - 2], [0, 2, n - 3, n - 1]):
        x = 0.05 * np.random.default_rng(SEED).standard_normal(n)
        x[at] += np.array([1.0, -1.0, 1.0, -1.0][: len(at)])  # 14 robust sigma of the difference
        ref = find_outliers(x)
        got = streaming_outliers(lambda: _sized(x, sizes, 999))
        assert ref.index.tolist() == at and got.ambiguous == 0
        np.testing.assert_array_equal(got.report.index, ref.index)
        np.testing.assert_allclose(got.report.excess, ref.excess, rtol=2.0 ** -MEDIAN_BITS)

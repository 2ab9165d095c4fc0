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
import pandas as pd
import pytest

from gyrolab.characterize import characterize_path
from gyrolab import _jit
from gyrolab._medians import BRACKET_SAMPLE
from gyrolab.errors import GyrolabError, InputError
from gyrolab.simulate import GyroNoise, simulate_noise
from gyrolab.spikes import MAX_RUN, find_outliers, flag_spikes, replace_outliers, spike_replacements, streaming_outliers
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
    # issue 23: a spike at the first or last sample was never flagged. The edge rule: it lies more than k robust
    # sigmas from the median of the first (last) eleven samples.
    n = 100_000
    x = 0.05 * np.random.default_rng(RNG_SEED).standard_normal(n)  # robust sigma 0.05 sqrt(2) of the difference
    y = x.copy()
    y[[0, 2, n - 1]] += [1.0, -1.0, -1.0]  # 14 sigma; a spike at sample 2 does not hide the one at 0
    rep = find_outliers(y)
    assert rep.index.tolist() == [0, 2, n - 1]
    # at an edge the window is the first (last) eleven samples
    assert rep.excess[0] == abs(y[0] - np.median(y[:11])) / rep.scale
    assert rep.excess[-1] == abs(y[-1] - np.median(y[-11:])) / rep.scale
    y = x.copy()
    y[1] += 1.0  # next to the edge: the interior rule's, and sample 0 agrees with sample 2
    assert find_outliers(y).index.tolist() == [1]
    y = x.copy()
    y[1:] += 2.0  # a step after the first sample leaves it alone: one sample off the rest, a glitch
    assert find_outliers(y).index.tolist() == [0]
    y = x.copy()
    y[2:] += 2.0  # a step after the second: the first two are a glitch of two samples at the edge
    assert find_outliers(y).index.tolist() == [0, 1]
    y = x.copy()
    y[6:] += 2.0  # after the sixth: six samples agree, longer than a glitch (MAX_RUN 5): no spike
    assert MAX_RUN == 5 and find_outliers(y).count == 0
    y = x.copy()
    y[: n - 5] += 2.0  # the last five apart from the rest: a glitch at the end
    assert find_outliers(y).index.tolist() == list(range(n - 5, n))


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
    y = replace_outliers(x, [3, 4])  # a run of two: both take the median of the two samples on either side
    assert y[3] == y[4] == np.median([2.0, 3.0, 6.0, 7.0])


def test_spike_replacements_read_only_the_neighbours_and_refuse_a_run_of_spikes():
    x = np.arange(20.0)
    index = [0, 5, 6, 19]
    reads = []

    def read(lo, hi):
        reads.append((lo, hi))
        return x[lo:hi]

    values = spike_replacements(index, x.size, read)
    # 0: median(1, 2); the run 5..6: median(3, 4, 7, 8); 19: median(17, 18)
    assert values.tolist() == [1.5, 5.5, 5.5, 17.5] and max(hi - lo for lo, hi in reads) == 6
    np.testing.assert_array_equal(replace_outliers(x, index)[index], values)
    # a run of five is a glitch, replaced whole from its outside neighbours; six in a row are refused
    assert spike_replacements([8, 9, 10, 11, 12], x.size, lambda lo, hi: x[lo:hi]).tolist() == [10.0] * 5
    with pytest.raises(InputError, match=r"samples 8\.\.13 \(6 in a row\) are all spikes: longer than a glitch"):
        spike_replacements(list(range(8, 14)), x.size, lambda lo, hi: x[lo:hi])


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


# ---------------------------------------------------------------------------
# runs of glitches, from blocks as in memory


def _runs():
    """White noise with runs of 1-5 samples (and one of 6) of either sign and any size, at the edges, one sample
    from them, and across block borders; the samples expected flagged (a run of six is a step's plateau)."""
    n = 20_000
    x = 0.05 * np.random.default_rng(SEED).standard_normal(n)
    runs = {0: 2, 6: 1, 997: 5, 5_000: 3, 12_345: 4, 15_000: 6, n - 3: 3}
    for start, length in runs.items():
        x[start:start + length] += (1.0 if start % 2 else -1.0) * 10.0 ** (1 + length % 4)
    return x, [i for start, length in runs.items() if length <= MAX_RUN for i in range(start, start + length)]


def test_find_outliers_finds_runs_and_flag_spikes_the_same_in_any_blocks():
    x, expect = _runs()
    ref = find_outliers(x)
    assert ref.index.tolist() == expect
    for size in (1, 2, 7, 11, 12, 999):  # buffers that overlap by ten samples, whatever the blocks
        index, excess, ambiguous = flag_spikes(_blocks(x, size), ref.threshold * ref.scale, ref.scale)
        np.testing.assert_array_equal(index, ref.index)
        np.testing.assert_array_equal(excess, ref.excess)
        assert ambiguous == 0
    # a series shorter than a window: one window, all of it
    y = np.zeros(8)
    y[[0, 1]] = 1.0
    index, _, _ = flag_spikes([y[:3], y[3:]], 0.5, 0.1)
    assert index.tolist() == [0, 1]


@pytest.mark.parametrize("sizes", [(), (1, 2, 3)])
@pytest.mark.parametrize("size", [999, 4097])
def test_streaming_outliers_find_runs_as_find_outliers(sizes, size):
    x, expect = _runs()
    ref = find_outliers(x)
    got = streaming_outliers(lambda: _sized(x, sizes, size))
    assert got.ambiguous == 0
    np.testing.assert_array_equal(got.report.index, ref.index)
    np.testing.assert_allclose(got.report.excess, ref.excess, rtol=2.0 ** -MEDIAN_BITS)


def test_runs_are_not_found_in_smooth_or_coarse_noise():
    # a 2nd-order low-pass at a tenth of the sample rate (differences at lag 6 far above those at lag 1), and
    # output rounding to a fifth of the noise: no glitch in a million samples
    from gyrolab.simulate import first_order_lowpass, simulate_sensor

    noise = GyroNoise(angle_random_walk=0.01, bias_instability=0.003, rate_random_walk=1e-4)
    x = simulate_sensor(1_000_000, 0.001, noise, rng=SEED)
    smooth = first_order_lowpass(first_order_lowpass(x, 0.001, 0.008), 0.001, 0.008)  # 20 Hz, twice
    assert find_outliers(smooth).count == 0
    coarse = simulate_sensor(1_000_000, 0.01, noise, lsb=0.02, offset=0.3, rng=SEED)
    assert find_outliers(coarse).count == 0


# ---------------------------------------------------------------------------
# through characterize: both paths, the logs


def _write(path, gyro, dt=0.01):
    cols = {"t [s]": np.arange(gyro.shape[0]) * dt}
    cols.update({f"g{a} [deg/s]": gyro[:, k] for k, a in enumerate("xyz")})
    pd.DataFrame(cols).to_csv(path, index=False, float_format="%.17g")
    return path


def _both(path, **options):
    return [characterize_path(path, out_of_core=ooc, chunk_samples=7_001, **options) for ooc in (False, True)]


def test_a_glitch_of_two_samples_is_replaced_whole_alike(tmp_path):
    # issue 23: a 2-sample 1e4 deg/s glitch on 0.06 deg/sqrt(h) noise gave N 384 and no word
    n, dt = 200_000, 0.01
    noise = GyroNoise.from_datasheet(angle_random_walk=0.06)
    g = np.column_stack([simulate_noise(n, dt, noise, SEED + k) for k in range(3)])
    g[100_000:100_002, 0] += 1e4
    g[0, 1] += 50.0  # and a spike at the first sample (the edge case)
    path = _write(tmp_path / "glitch.csv", g)
    mem, ooc = _both(path, outliers="exclude")
    for c in (mem, ooc):
        assert c.outliers[("gyro", "x")].index.tolist() == [100_000, 100_001]
        assert c.outliers[("gyro", "y")].index.tolist() == [0]
        for axis in "xy":
            # the truth 0.06 deg/sqrt(h); 2e5 samples give N a sigma of 0.2 %, 2 % is ten of them
            assert c.axes[("gyro", axis)].term("N")[0] == pytest.approx(0.06, rel=0.02)
            assert c.axes[("gyro", axis)].term("Q") is None or not c.axes[("gyro", axis)].term("Q")[0] > 0
    a, b = mem.to_dict()["outliers"]["gyro"], ooc.to_dict()["outliers"]["gyro"]
    for axis in "xyz":  # the same spikes; the robust sigma out of core from a histogram, to 2^-10 relative
        sa, sb = a[axis].pop("robust_sigma_of_first_difference"), b[axis].pop("robust_sigma_of_first_difference")
        assert a[axis] == b[axis] and sb == pytest.approx(sa, rel=2.0 ** -MEDIAN_BITS)
    kept = characterize_path(path, out_of_core=False)
    assert any(note.startswith("gyro x: 2 spike sample(s) (single spikes, or glitches of up to 5 samples) found "
                               "and kept") for note in kept.notes)


def test_an_axis_constant_but_for_one_sample_is_dead_alike(tmp_path):
    # issue 23: it was analysed as live (N 0.000458 +- 0.8 %, Kalibr 1.3e-7)
    n, dt = 20_000, 0.01
    g = np.column_stack([simulate_noise(n, dt, GyroNoise.from_datasheet(angle_random_walk=0.6), SEED + k)
                         for k in range(3)])
    g[:, 2] = 0.0
    g[5_000, 2] = 0.01
    path = _write(tmp_path / "neardead.csv", g)
    for c in _both(path):
        assert ("gyro", "z") not in c.axes and ("gyro", "x") in c.axes
        assert c.dead[("gyro", "z")].others == 1
        assert c.to_dict()["dead_axes"]["gyro"]["z"]["samples_with_another_value"] == 1
        assert "gyro z is constant but for 1 sample(s) (0 deg/s in every other sample): a dead axis" in \
            " ".join(c.notes)
    g[:, :2] = 0.25
    g[[7, 9_000], 0] = -3.0  # every axis near-dead: refused as a dead log is
    path = _write(tmp_path / "alldead.csv", g)
    messages = []
    for ooc in (False, True):
        with pytest.raises(InputError) as err:
            characterize_path(path, out_of_core=ooc, chunk_samples=7_001)
        messages.append(str(err.value))
    assert messages[0] == messages[1]
    assert "every gyro axis is constant (x = 0.25 but for 2 sample(s), y = 0.25, z = 0 but for 1 sample(s)" in \
        messages[0]


# ---------------------------------------------------------------------------
# the compiled rule against a straightforward one, on random series

_MAD_TO_SIGMA = 1.482602218505602  # 1 / Phi^-1(3/4), as the rule states it


def _reference(x, threshold, bound_rel=0.0):
    """The rule as find_outliers' docstring states it, with numpy's medians and nothing skipped: the scale, the
    flags, their excess, and the samples within ``bound_rel * limit`` of the limit."""
    d = np.diff(x)
    med = np.median(d)
    scale = _MAD_TO_SIGMA * np.median(np.abs(d - med))
    if scale == 0.0:
        scale = float(np.std(d))
    if scale == 0.0:
        return scale, np.zeros(0, dtype=np.int64), np.zeros(0), 0
    width = 2 * MAX_RUN + 1
    if x.size < width:
        centre = np.full(x.size, np.median(x))
    else:  # the window of eleven centred on each sample, the first (last) eleven at the edges
        medians = np.median(np.lib.stride_tricks.sliding_window_view(x, width), axis=1)
        centre = medians[np.clip(np.arange(x.size) - MAX_RUN, 0, medians.size - 1)]
    dev = np.abs(x - centre)
    limit = threshold * scale
    hit = np.flatnonzero(dev > limit)
    ambiguous = int(np.count_nonzero(np.abs(dev - limit) <= bound_rel * limit)) if bound_rel else 0
    return float(scale), hit, dev[hit] / scale, ambiguous


def _random_series(rng, n):
    """Noise of one of several kinds, with spikes and glitches of up to seven samples, and perhaps ties,
    constant stretches or a step."""
    kind = int(rng.integers(6))
    x = rng.standard_normal(n) * float(rng.choice([1e-3, 1.0, 1e4])) + float(rng.choice([0.0, 3.0, -1e5]))
    if kind == 1:
        x = np.round(x * 4.0) / 4.0  # coarse steps: many differences tie, the medians among them
    elif kind == 2:
        x = np.cumsum(x)  # a random walk
    elif kind == 3:
        x = np.zeros(n)
        x[rng.choice(n, max(1, n // 50))] = 1.0  # mostly constant: the MAD is 0, the std taken
    elif kind == 4 and n > 20:
        x = np.round(x)
        x[rng.integers(n // 4, 3 * n // 4):] += 40.0  # a step
    elif kind == 5 and n > 40:
        for _ in range(3):  # constant stretches, some longer than a window
            a = int(rng.integers(n - 30))
            x[a:a + int(rng.integers(3, 30))] = x[a]
    spread = float(np.std(np.diff(x))) + 1e-3 if n > 1 else 1.0
    for _ in range(int(rng.integers(0, n // 20 + 2))):
        a, length = int(rng.integers(n)), int(rng.integers(1, 8))
        x[a:a + length] += float(rng.standard_normal()) * 30.0 * spread
    return x


@pytest.mark.parametrize("seed", range(6))
def test_find_outliers_and_flag_spikes_equal_the_straightforward_rule(seed):
    # find_outliers selects its medians from a bracket over the differences and takes a window's median only
    # where the window's range allows a distance that large: none of it may change a flag, an excess (bit for
    # bit: the same IEEE operations on the same medians) or the scale, on any series or in any blocks
    rng = np.random.default_rng(SEED + seed)
    sizes = [3, 4, 5, 10, 11, 12, 13, 30, 500, 4095, 4096, 9_000, 140_001, 300_000]
    for n in sizes:
        x = _random_series(rng, n)
        for threshold in (8.0, 3.0, 0.7):
            scale, hit, excess, _ = _reference(x, threshold)
            rep = find_outliers(x, threshold)
            assert rep.scale == scale, (n, threshold)
            np.testing.assert_array_equal(rep.index, hit)
            np.testing.assert_array_equal(rep.excess, excess)
            if scale == 0.0:
                continue
            # in blocks (the spool's path), some ending on a flagged sample or next to one, with a bound
            size = int(rng.choice([1, 2, 11, 12, 999, 4097, 1 << 18]))
            cut = [int(c) for c in hit[:3]] + [int(c) + 1 for c in hit[:3]]
            edges = sorted({0, x.size, *[c for c in cut if 0 < c < x.size],
                            *range(0, x.size, max(size, x.size // 200))})
            blocks = [x[a:b] for a, b in zip(edges[:-1], edges[1:])]
            _, _, _, ambiguous = _reference(x, threshold, 0.01)
            index, got_excess, got_ambiguous = flag_spikes(blocks, threshold * scale, scale, 0.01 * threshold * scale)
            np.testing.assert_array_equal(index, hit)
            np.testing.assert_array_equal(got_excess, excess)
            assert got_ambiguous == ambiguous
        # the replacements, by the rule's text: the median of the unflagged of a-2, a-1, b+1, b+2 of each run
        hit = find_outliers(x).index
        flagged = set(hit.tolist())
        runs = np.split(hit, np.flatnonzero(np.diff(hit) != 1) + 1) if hit.size else []
        if any(r.size > MAX_RUN for r in runs):
            continue
        expect = x.copy()
        for r in runs:
            near = [i for i in (r[0] - 2, r[0] - 1, r[-1] + 1, r[-1] + 2) if 0 <= i < n and i not in flagged]
            if not near:
                break
            expect[r] = np.median(x[near])
        else:
            np.testing.assert_array_equal(replace_outliers(x, hit), expect)


def test_a_series_built_against_the_bracket_sample_gets_the_same_medians():
    # find_outliers brackets each median from every (n // BRACKET_SAMPLE)-th difference; a series whose sampled
    # differences are all far out misses the bracket and is selected the slow way: the same scale and spikes
    n = 4 * BRACKET_SAMPLE + 1
    stride = (n - 1) // BRACKET_SAMPLE
    rng = np.random.default_rng(SEED)
    d = 0.01 * rng.standard_normal(n - 1)
    d[::stride] = 50.0  # every sampled difference, a quarter of them, is an outlier
    x = np.concatenate([[0.0], np.cumsum(d)])
    x[[1000, 77_777]] += 5.0
    for y in (x, -x, np.round(x, 1)):
        scale, hit, excess, _ = _reference(y, 8.0)
        rep = find_outliers(y)
        assert rep.scale == scale
        np.testing.assert_array_equal(rep.index, hit)
        np.testing.assert_array_equal(rep.excess, excess)


def test_interpreted_and_compiled_spike_rule_agree_bit_for_bit(monkeypatch):
    # records under gyrolab._jit.COMPILE_FROM samples run the rule's kernels as Python: the same operations
    x = _random_series(np.random.default_rng(SEED), 3000)
    x[[0, 700, 701, 2999]] += 50.0
    runs = {}
    for label, threshold in (("compiled", 1), ("interpreted", 10**12)):
        monkeypatch.setattr(_jit, "COMPILE_FROM", threshold)
        rep = find_outliers(x, 3.0)
        runs[label] = (rep.scale, rep.index, rep.excess, streaming_outliers(lambda: _blocks(x, 700)).report.index)
    assert runs["compiled"][0] == runs["interpreted"][0]
    for a, b in zip(runs["compiled"][1:], runs["interpreted"][1:]):
        np.testing.assert_array_equal(a, b)


def test_find_outliers_refuses_a_nan_naming_the_sample():
    x = np.zeros(100)
    x[[10, 20]] = [1.0, np.nan]
    with pytest.raises(GyrolabError, match="sample 20 is nan"):
        find_outliers(x)


def test_the_rule_gives_the_same_in_threads_as_alone():
    # the coordinator runs the axes in threads: the kernels release the GIL and share no state, so each
    # axis's flags must be its own whatever runs beside it
    from concurrent.futures import ThreadPoolExecutor

    rng = np.random.default_rng(SEED)
    axes = [_random_series(rng, 200_000) for _ in range(4)]
    alone = [find_outliers(a, 3.0) for a in axes]
    blocks = [streaming_outliers(lambda a=a: _blocks(a, 65_536), 3.0) for a in axes]
    with ThreadPoolExecutor(3) as pool:
        together = list(pool.map(lambda a: find_outliers(a, 3.0), axes * 2))
        streamed = list(pool.map(lambda a: streaming_outliers(lambda: _blocks(a, 65_536), 3.0), axes))
    for ref, got in zip(alone * 2, together):
        assert got.scale == ref.scale
        np.testing.assert_array_equal(got.index, ref.index)
        np.testing.assert_array_equal(got.excess, ref.excess)
    for ref, got in zip(blocks, streamed):
        np.testing.assert_array_equal(got.report.index, ref.report.index)
        assert (got.report.scale, got.ambiguous) == (ref.report.scale, ref.ambiguous)

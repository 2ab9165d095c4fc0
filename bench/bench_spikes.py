"""Benchmark: the spike rule (:func:`gyrolab.spikes.find_outliers`) on 10^7 samples against scipy's median filter.

Run with ``python -m bench spikes`` (or ``make bench``). gyrolab's side is the whole rule on one
axis: the exact robust scale (median and MAD of the first difference) and the Hampel test of
every sample against the median of the eleven around it; also the same rule from blocks of
2^18 samples (:func:`gyrolab.spikes.streaming_outliers`, the out-of-core path: three passes
with histograms), and three axes in two threads (the kernels release the GIL). The reference is
what a user writes with scipy: ``np.median`` for the scale and
``scipy.ndimage.median_filter(x, size=11, mode="nearest")`` for the moving median (its edge
rule differs from gyrolab's first and last eleven, so only the interior flags are compared).
Prints absolute times (median of REPEATS, after a warm-up call so that numba's cache is
loaded), their ratio, the load average and os.cpu_count(); issue 21's aim is <= 0.1 s per
10^7-sample axis.
"""

from __future__ import annotations

import os
import statistics
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

N_SAMPLES = 10_000_000
DT = 0.01  # [s]
SEED = 20261222
REPEATS = 5  # gyrolab's calls; scipy's (about a second each) get 3
REPEATS_SCIPY = 3
N_SPIKES = 50


def _axis(seed=SEED):
    """White noise 0.05 deg/s + a random walk, a 1/131 deg/s LSB, and N_SPIKES glitches of 1-3 samples."""
    rng = np.random.default_rng(seed)
    x = 0.05 * rng.standard_normal(N_SAMPLES) + np.cumsum(1e-4 * np.sqrt(DT) * rng.standard_normal(N_SAMPLES))
    x = np.round(x * 131.0) / 131.0 + 0.3
    for at in rng.choice(N_SAMPLES - 3, N_SPIKES, replace=False):
        x[at:at + int(rng.integers(1, 4))] += float(rng.choice([-1.0, 1.0])) * rng.uniform(1.0, 5.0)
    x.flags.writeable = False  # as a log's arrays are handed out
    return x


def _timed(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def _scipy_rule(x, threshold=8.0):
    from scipy.ndimage import median_filter

    d = np.diff(x)
    scale = 1.482602218505602 * np.median(np.abs(d - np.median(d)))
    med = median_filter(x, size=11, mode="nearest")
    return np.flatnonzero(np.abs(x - med) > threshold * scale)


def main():
    from gyrolab.spikes import MAX_RUN, find_outliers, streaming_outliers

    print("bench_spikes: the spike rule on one axis, gyrolab vs numpy + scipy.ndimage.median_filter")
    print(f"  os.cpu_count() = {os.cpu_count()}, load average before = {os.getloadavg()[0]:.2f} "
          "(other processes share the cores)")
    x = _axis()
    find_outliers(x[:1 << 18])  # numba's cache loaded
    t_mem, rep = _timed(lambda: find_outliers(x), REPEATS)
    blocks = lambda: (x[i:i + (1 << 18)] for i in range(0, x.size, 1 << 18))  # noqa: E731
    t_blocks, got = _timed(lambda: streaming_outliers(blocks), REPEATS)
    t_ref, ref = _timed(lambda: _scipy_rule(x), REPEATS_SCIPY)
    interior = rep.index[(rep.index >= MAX_RUN) & (rep.index < x.size - MAX_RUN)]
    ref = ref[(ref >= MAX_RUN) & (ref < x.size - MAX_RUN)]
    per = 1e7 / x.size
    print(f"  data: n = {x.size:.0e} samples, float64, {rep.count} samples flagged (glitches of 1-3 samples)")
    print(f"  gyrolab find_outliers (in memory):        {t_mem * per:.3f} s per 10^7 samples")
    print(f"  gyrolab streaming_outliers (2^18 blocks): {t_blocks * per:.3f} s per 10^7 samples "
          f"(same flags: {np.array_equal(got.report.index, rep.index)}, ambiguous {got.ambiguous})")
    print(f"  numpy medians + scipy median_filter:      {t_ref * per:.3f} s per 10^7 samples")
    print(f"  ratio scipy / gyrolab: {t_ref / t_mem:.1f}x in memory, {t_ref / t_blocks:.1f}x from blocks; "
          f"interior flags equal: {np.array_equal(interior, ref)}")
    axes = [x, _axis(SEED + 1), _axis(SEED + 2)]
    t_serial, _ = _timed(lambda: [find_outliers(a) for a in axes], REPEATS)
    with ThreadPoolExecutor(2) as pool:
        t_threads, _ = _timed(lambda: list(pool.map(find_outliers, axes)), REPEATS)
    print(f"  three axes: {t_serial:.3f} s one after another, {t_threads:.3f} s in two threads "
          f"({t_serial / t_threads:.2f}x; load average now {os.getloadavg()[0]:.2f})")


if __name__ == "__main__":
    main()

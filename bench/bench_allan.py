"""Benchmark: gyrolab.allan.allan_deviation against allantools.oadev on 10^7 samples.

Run with ``python -m bench`` (all benchmarks) or ``python -m bench.bench_allan``.
Prints absolute times of both sides (best of a few repeats, same process), their
ratio, the largest relative difference of the deviations, the peak extra memory
of each side as a multiple of the input array's size, and os.cpu_count().

Peak memory is traced with tracemalloc, which sees numpy's allocations (gyrolab
allocates its cumulative-sum array with numpy on purpose) but not numba's own
small work arrays (partial sums, about 8 bytes * taus * n / 8192: ~1 MB here).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
import tracemalloc

import numpy as np

N_SAMPLES = 10_000_000
DT = 0.01  # sample period [s]
SEED = 20240611
REPEATS = 5  # gyrolab side; allantools (7 s a call on the log grid) gets 3
REPEATS_ALLANTOOLS = 3


def _data(n=N_SAMPLES, seed=SEED):
    """Bias 3 deg/s + white 0.05 deg/s + a little random walk (K ~ 1e-4 deg/s/sqrt(s)), built in place."""
    rng = np.random.default_rng(seed)
    walk = rng.standard_normal(n)
    np.cumsum(walk, out=walk)
    walk *= 1e-4 * np.sqrt(DT)
    y = rng.standard_normal(n)
    y *= 0.05
    y += 3.0
    y += walk
    return y


def _best_interleaved(fns, repeats):
    """Best wall time of each fn, the repeats taken in turn so that all see the same machine load."""
    best = [float("inf")] * len(fns)
    outs = [None] * len(fns)
    for r in range(max(repeats)):
        for k, fn in enumerate(fns):
            if r < repeats[k]:
                t0 = time.perf_counter()
                outs[k] = fn()
                best[k] = min(best[k], time.perf_counter() - t0)
    return best, outs


def _peak_memory(fn):
    """Peak memory traced during fn() above what was allocated before it. [bytes]"""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        before, _ = tracemalloc.get_traced_memory()
        fn()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak - before


def main():
    import allantools

    from gyrolab import _kernels
    from gyrolab.allan import allan_deviation, log_taus
    from gyrolab.allan.edf import chi2_bounds, edfs

    print("bench_allan: overlapping Allan deviation, gyrolab vs allantools.oadev")
    print(f"  os.cpu_count() = {os.cpu_count()}, numba threads = {_numba_threads()}, "
          f"load average before = {os.getloadavg()[0]:.2f} (other processes share the cores)")
    t0 = time.perf_counter()
    allan_deviation(np.random.default_rng(0).standard_normal(4096), 0.01, taus="octave")
    first = time.perf_counter() - t0
    hits = sum(sum(k.stats.cache_hits.values()) for k in _kernels_list(_kernels))
    misses = sum(sum(k.stats.cache_misses.values()) for k in _kernels_list(_kernels))
    print(f"  first call (numba {'cache load' if misses == 0 else 'compile'}; cache hits {hits}, "
          f"misses {misses}): {first:.2f} s")
    print(f"  compile from a cold cache (fresh process, empty NUMBA_CACHE_DIR): {_cold_compile():.1f} s")

    y = _data()
    nbytes = y.nbytes
    print(f"  data: n = {y.size:.0e} samples, dt = {DT} s, input {nbytes / 1e6:.0f} MB "
          f"(bias 3 deg/s + white + random walk, seed {SEED})")
    grids = {
        "octave": "octave",
        "log-100": log_taus(y.size, DT, 100),
    }
    for label, taus in grids.items():
        res = allan_deviation(y, DT, taus=taus)
        tau = res.tau
        (t_full, t_core, t_at), (_, _, ref) = _best_interleaved(
            [
                lambda: allan_deviation(y, DT, taus=taus),
                lambda: _core(y, DT, res.m),
                lambda: allantools.oadev(y, rate=1.0 / DT, data_type="freq", taus=tau),
            ],
            [REPEATS, REPEATS, REPEATS_ALLANTOOLS],
        )
        ref_m, ref_dev = np.round(ref[0] / DT), ref[1]
        same = np.isin(res.m, ref_m)  # match on m: m * dt and m / rate can differ in the last bit
        ref_dev = ref_dev[np.isin(ref_m, res.m)]
        rel = np.max(np.abs(res.deviation[same] / ref_dev - 1.0))
        mem_g = _peak_memory(lambda: allan_deviation(y, DT, taus=taus)) / nbytes
        mem_a = _peak_memory(lambda: allantools.oadev(y, rate=1.0 / DT, data_type="freq", taus=tau)) / nbytes
        print(f"  [{label}: {tau.size} taus, {tau[0]:g} .. {tau[-1]:g} s]")
        print(f"    gyrolab with CI (default call) {t_full:8.3f} s   ratio allantools/gyrolab {t_at / t_full:6.1f}x")
        print(f"    gyrolab without CI             {t_core:8.3f} s   ratio allantools/gyrolab {t_at / t_core:6.1f}x")
        print(f"    allantools.oadev               {t_at:8.3f} s")
        dropped = "" if same.all() else f" (over {same.sum()} taus: allantools drops results of a single difference)"
        print(f"    max relative difference of the deviations: {rel:.2e}{dropped}")
        print(f"    peak extra memory / input size: gyrolab {mem_g:.2f}x, allantools {mem_a:.2f}x")
    # the CI's own cost, split (the noise identification is the rest of "with CI" less "without CI")
    res = allan_deviation(y, DT, taus=grids["log-100"])
    alpha = res.alpha
    (t_edf, t_chi), _ = _best_interleaved(
        [
            lambda: edfs(alpha, res.m, y.size, True, res.n_terms),
            lambda: chi2_bounds(res.deviation, res.edf, 0.683),
        ],
        [REPEATS] * 2,
    )
    print(f"  load average after = {os.getloadavg()[0]:.2f}")
    print(f"  CI cost on the log-100 grid: Greenhall edf {t_edf:.3f} s, chi-square bounds {t_chi:.4f} s")
    _kernel_cpu(y)


def _kernel_cpu(y):
    """CPU time of each Allan kernel on one thread (the serial twins) on the grid of ``gyrolab characterize``.

    ``time.process_time`` of one call, best of 7 (other processes share the cores: the best is the least
    disturbed), on 10^7 and 10^6 samples; and one read of S (numpy's sum) as the memory's floor: the
    overlapping sums of the m > BLOCK read about one new stream of S per m from memory, the m <= BLOCK
    run from the caches.
    """
    import numba

    from gyrolab import _kernels
    from gyrolab.allan import NOISE_ID_MIN_POINTS, cluster_sizes

    def best(fn, repeats=7):
        times = []
        for _ in range(repeats):
            t0 = time.process_time()
            fn()
            times.append(time.process_time() - t0)
        return min(times)

    print("  one thread, CPU time of one call (best of 7), taus of gyrolab characterize (log, 10 per decade):")
    previous = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        for n in (y.size, y.size // 10):
            S = np.empty(n + 1)
            _kernels.centred_cumsum(y[:n], float(np.mean(y[:n])), S)
            ms = cluster_sizes("log", n, DT, 10)
            short, long_ = ms[ms <= _kernels.BLOCK], ms[ms > _kernels.BLOCK]
            t_short = best(lambda: _kernels.second_difference_sums(S, short, True))
            t_long = best(lambda: _kernels.second_difference_sums(S, long_, True))
            t_id = best(lambda: _kernels.lag1_noise_id(S, ms, NOISE_ID_MIN_POINTS, 2))
            t_read = best(lambda: S.sum())
            terms_long = float(np.sum(n + 1 - 2 * long_))
            print(f"    n = {n:.0e}: overlapping sums {short.size} m <= {_kernels.BLOCK} {t_short:.3f} s "
                  f"({t_short / np.sum(n + 1 - 2 * short) * 1e9:.2f} ns a term), {long_.size} m > {_kernels.BLOCK} "
                  f"{t_long:.3f} s ({terms_long * 8 / t_long / 1e9:.1f} GB/s of new streams); noise "
                  f"identification {t_id:.3f} s ({t_id / np.sum(n // ms[n // ms >= NOISE_ID_MIN_POINTS]) * 1e9:.2f} "
                  f"ns a cluster mean); one read of S {t_read * 1e3:.1f} ms ({S.nbytes / t_read / 1e9:.1f} GB/s)")
    finally:
        numba.set_num_threads(previous)


def _core(y, dt, ms):
    """The deviation alone (what allantools.oadev computes): cumsum + the streaming kernel."""
    from gyrolab import _kernels

    S = np.empty(y.size + 1)
    _kernels.centred_cumsum(y, float(np.mean(y)), S)
    sums = _kernels.second_difference_sums(S, ms, True)
    n_terms = y.size - 2 * ms + 1
    return np.sqrt(sums / (2.0 * ms.astype(np.float64) ** 2 * n_terms))


def _cold_compile():
    """Wall time of a fresh interpreter's first allan_deviation call with an empty numba cache. [s]"""
    code = (
        "import time, numpy as np; from gyrolab.allan import allan_deviation; t = time.perf_counter(); "
        "allan_deviation(np.random.default_rng(0).standard_normal(4096), 0.01); print(time.perf_counter() - t)"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def _kernels_list(mod):
    twins = (mod._overlapping_sums, mod._nonoverlapping_sums, mod._noise_id)
    return [mod.centred_cumsum] + [k for t in twins for k in (t.parallel, t.serial)]


def _numba_threads():
    import numba

    return numba.get_num_threads()


if __name__ == "__main__":
    main()

"""Threads under contention, and the command line's start-up (issue 10, item 11).

1. The overlapping Allan sums on 2^21 samples (``_kernels.second_difference_sums``,
   a 10-per-decade tau grid) with one thread, with every thread and numba's
   static split (the behaviour before ``_kernels.parallel_threads``), and with
   gyrolab's choice (idle cores, dynamic chunks), each on a quiet machine and
   while another process spins on one core. The promise: gyrolab's choice is
   never slower than one thread. Times are medians of 7 calls.
2. Start-up: the wall time of ``gyrolab --help`` and of importing the library
   the characterize command uses, each a fresh process (median of 5).
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time

import numba
import numpy as np

from gyrolab import _kernels

N = 1 << 21
REPEATS = 7


def _sums_time(S, ms, mode):
    def call():
        if mode == "gyrolab":
            return _kernels.second_difference_sums(S, ms, True)
        previous = numba.get_num_threads()
        numba.set_num_threads(1 if mode == "one thread" else numba.config.NUMBA_NUM_THREADS)
        try:
            ms64 = np.ascontiguousarray(ms, dtype=np.int64)
            return _kernels._overlapping_sums.parallel(S, ms64, S.shape[0] - 2 * ms64)
        finally:
            numba.set_num_threads(previous)

    call()  # compiled and warm
    times = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        call()
        times.append(time.perf_counter() - t)
    return statistics.median(times), max(times)


def _spinner():
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def _startup(args):
    times = []
    for _ in range(5):
        t = time.perf_counter()
        subprocess.run([sys.executable, *args], check=True, stdout=subprocess.DEVNULL)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main():
    rng = np.random.default_rng(0)
    y = rng.standard_normal(N)
    S = np.empty(N + 1)
    _kernels.centred_cumsum(y, float(np.mean(y)), S)
    ms = np.unique(np.geomspace(1, N // 2, 64).astype(np.int64))
    print(f"overlapping Allan sums, {N} samples, {ms.size} cluster sizes; median (max) of {REPEATS} calls [s]")
    modes = ("one thread", "all threads, static", "gyrolab")
    for load in ("quiet", "one core busy"):
        spinner = _spinner() if load != "quiet" else None
        try:
            time.sleep(0.5 if spinner else 0.0)
            res = {m: _sums_time(S, ms, m) for m in modes}
            chosen = _kernels.choose_threads(N)
        finally:
            if spinner is not None:
                spinner.kill()
                spinner.wait()
        cells = "  ".join(f"{m}: {med:.3f} ({mx:.3f})" for m, (med, mx) in res.items())
        ratio = res["gyrolab"][0] / res["one thread"][0]
        print(f"  {load:<14} {cells}  gyrolab chose {chosen} thread(s); gyrolab / one thread = {ratio:.2f}")
    print("start-up, fresh process, median of 5 [s]")
    print(f"  gyrolab --help:                {_startup(['-m', 'gyrolab.cli', '--help']):.2f}")
    print(f"  import gyrolab.characterize:   {_startup(['-c', 'import gyrolab.characterize']):.2f}")


if __name__ == "__main__":
    main()

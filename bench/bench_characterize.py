"""Benchmark: ``gyrolab characterize`` on a 3-axis log of 10^7 samples per axis.

What is measured (one run of this module, same machine, both sides in it):

1. ``gyrolab characterize`` end to end (read, timing check, spikes, overlapping
   Allan deviation on a log grid with confidence intervals, fit, Kalman and
   Kalibr values, all four output files), on the log as Parquet and as CSV;
   each in a fresh subprocess, so that its peak memory (``VmHWM``, the peak
   resident set size) can be compared with the same process's peak after its
   imports. The peak is quoted as a multiple of the rate data's size,
   3 axes x 8 bytes x 10^7 = 240 MB (goal: < 4x); the time column (another
   80 MB) is part of the peak.
2. Reading the CSV alone (:func:`gyrolab.io.read_imu_log`), in this process.
3. The Allan part: :func:`gyrolab.allan.allan_deviation` (with its
   confidence intervals) on the three axes vs ``allantools.oadev`` (no
   confidence intervals) on the same cluster times (goal: gyrolab >= 5x faster).

Times are the best of a few repeats (``REPEATS``; allantools once, it takes
tens of seconds and its spread is small relative to the ratio). The CSV
(~0.7 GB of text) is skipped with a note when less than 5 GB are free.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench import PEAK_KB_SOURCE

N_SAMPLES = 10**7
SAMPLE_RATE = 100.0
REPEATS = 2
MIN_FREE_BYTES = 5 * 10**9

_CHILD = PEAK_KB_SOURCE + r"""
import json, resource, sys, time
import numpy, pandas, pyarrow, pyarrow.parquet, pyarrow.csv, matplotlib, yaml, scipy.optimize
from matplotlib.figure import Figure
import gyrolab.cli, gyrolab.characterize, gyrolab.io, gyrolab.allan, gyrolab.kalman, gyrolab.timing, gyrolab.kalibr, gyrolab.tuning, gyrolab.plotting

gyrolab.allan.allan_deviation(numpy.random.default_rng(0).standard_normal(4096), 0.01, taus="log")
base = peak_kb()
argv = json.loads(sys.argv[1])
t0 = time.perf_counter()
status = gyrolab.cli.main(argv) if argv else 0
seconds = time.perf_counter() - t0
print(json.dumps({"status": status, "seconds": seconds, "base_kb": base, "peak_kb": peak_kb()}))
"""


def _child(argv):
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, json.dumps(argv)], capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _best(fn, repeats=REPEATS):
    best = float("inf")
    value = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        value = fn()
        best = min(best, time.perf_counter() - t0)
    return best, value


def _end_to_end(log, out, label, data_bytes):
    runs = [_child(["characterize", str(log), "--out", str(out), "--quiet"]) for _ in range(REPEATS)]
    if any(r["status"] != 0 for r in runs):
        raise RuntimeError(f"gyrolab characterize failed on {log}")
    seconds = min(r["seconds"] for r in runs)
    delta = max(r["peak_kb"] - r["base_kb"] for r in runs) * 1024
    print(
        f"characterize {label:8s}: {seconds:7.2f} s end to end (best of {REPEATS}); peak memory "
        f"{delta / 1e6:7.1f} MB above the imports = {delta / data_bytes:.2f} x the rate data (goal < 4x)"
    )
    return seconds, delta


def main():
    import numpy as np

    from gyrolab.cli import main as cli_main

    print(f"os.cpu_count() = {os.cpu_count()}; {N_SAMPLES:.0e} samples x 3 axes at {SAMPLE_RATE:g} Hz")
    data_bytes = 3 * 8 * N_SAMPLES
    tmp = Path(tempfile.mkdtemp(prefix="gyrolab-bench-"))
    try:
        free = shutil.disk_usage(tmp).free
        parquet = tmp / "log.parquet"
        t0 = time.perf_counter()
        cli_main(["simulate", str(parquet), "--samples", str(N_SAMPLES), "--sample-rate", str(SAMPLE_RATE), "-q"])
        print(f"wrote the Parquet log ({parquet.stat().st_size / 1e6:.0f} MB) in {time.perf_counter() - t0:.1f} s")

        _end_to_end(parquet, tmp / "out_parquet", "Parquet", data_bytes)

        if free < MIN_FREE_BYTES:
            print(f"CSV skipped: only {free / 1e9:.1f} GB free in {tmp} (needs 5 GB)")
        else:
            csv = tmp / "log.csv"
            t0 = time.perf_counter()
            cli_main(["simulate", str(csv), "--samples", str(N_SAMPLES), "--sample-rate", str(SAMPLE_RATE), "-q"])
            print(f"wrote the CSV log ({csv.stat().st_size / 1e9:.2f} GB) in {time.perf_counter() - t0:.1f} s")
            _end_to_end(csv, tmp / "out_csv", "CSV", data_bytes)
            from gyrolab.io import read_imu_log

            seconds, _ = _best(lambda: read_imu_log(csv))
            print(f"reading the CSV alone (read_imu_log): {seconds:7.2f} s (best of {REPEATS})")
            csv.unlink()

        # The Allan part, in this process, same data and same cluster times.
        import allantools

        from gyrolab.allan import allan_deviation
        from gyrolab.io import read_imu_log

        log = read_imu_log(parquet)
        allan_deviation(np.random.default_rng(0).standard_normal(4096), log.dt, taus="log")  # numba cache
        axes = list(log.gyro.values())
        g_time, results = _best(lambda: [allan_deviation(x, log.dt, taus="log") for x in axes])
        taus = results[0].tau
        t0 = time.perf_counter()
        ref = [allantools.oadev(x, rate=1.0 / log.dt, data_type="freq", taus=taus) for x in axes]
        a_time = time.perf_counter() - t0
        worst = 0.0
        for res, (t_ref, dev_ref, _, _) in zip(results, ref):
            k = len(t_ref)  # allantools drops m = n/2, which gyrolab keeps
            worst = max(worst, float(np.max(np.abs(dev_ref / res.deviation[:k] - 1.0))))
        print(
            f"Allan part, 3 axes, {taus.size} log-spaced taus: gyrolab allan_deviation (with confidence "
            f"intervals) {g_time:.2f} s (best of {REPEATS}); allantools.oadev {a_time:.2f} s (once); "
            f"ratio {a_time / g_time:.1f}x (goal >= 5x); max relative difference {worst:.1e}"
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()

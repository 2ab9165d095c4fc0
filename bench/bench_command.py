"""Benchmark: the whole ``gyrolab characterize`` command as a user runs it, against allantools in the same run.

What is measured (issue 21), each run a fresh process timed from outside, so
that the interpreter's start, the imports and the first compiled call count
as they do for a user:

1. ``gyrolab characterize LOG --columns gx,gy,gz --units deg/s --sample-rate
   100 --no-plot`` on a 3-axis float32 Parquet log of 10^7 samples per axis
   (written here, seeded), against the script a user writes with allantools
   instead: read the Parquet file, ``allantools.oadev`` per axis on octave
   cluster times (no fit, no checks, no confidence intervals). Wall time
   (min / median / max of ``REPEATS``), values per second and the peak
   resident memory of the process (``VmHWM``), the latter also as a multiple
   of the rate data in float64 (3 x 8 x 10^7 bytes).
2. The same command on a 10^6 x 3 log (a fleet's typical log), and the work
   per log inside a warm process (imports done, kernels compiled), which is
   what a fleet worker pays per log: :func:`gyrolab.characterize.characterize_path`
   and the output files, best of ``REPEATS``.
3. A 10^8 x 1 log out of core (``--out-of-core``), once; skipped with a note
   when the disk has less than :data:`MIN_FREE_BYTES` free.
4. Where the time and the memory of (1) go: the wall clock of each stage of
   one run, from the analysis's progress messages (the axes are computed in
   threads, which a profile of the main thread would not see), the peak
   resident memory during each stage (Linux), and the threads it used.

Targets of issue 21 on a 2-core machine: (1) <= 1.5 s and >= 5x the
allantools script; (2) <= 0.25 s of work per log; peak memory <= 2x the
float64 data. This module reports the figures; it asserts nothing.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench import PEAK_KB_SOURCE

SAMPLE_RATE = 100.0
BIG = 10**7
FLEET = 10**6
HUGE = 10**8
REPEATS = 3
SEED = 21
MIN_FREE_BYTES = 3 * 10**9

# Runs a command in this interpreter and leaves the process's peak resident memory in $GYROLAB_BENCH_PEAK.
_WRAP = PEAK_KB_SOURCE + r"""
import os, runpy, sys

kind, argv = sys.argv[1], sys.argv[2:]
try:
    if kind == "module":
        sys.argv = argv
        runpy.run_module(argv[0], run_name="__main__", alter_sys=True)
    else:
        sys.argv = ["script", *argv[1:]]
        exec(compile(argv[0], "<baseline>", "exec"), {"__name__": "__main__"})
except SystemExit as stop:
    if stop.code not in (0, None):
        raise
finally:
    with open(os.environ["GYROLAB_BENCH_PEAK"], "w") as out:
        out.write(str(peak_kb()))
"""

# What a user writes with allantools: read the log, the overlapping Allan deviation of each axis.
_ALLANTOOLS = r"""
import sys
import numpy as np
import pyarrow.parquet as pq
import allantools
table = pq.read_table(sys.argv[1], columns=["gx", "gy", "gz"])
for name in ("gx", "gy", "gz"):
    x = table.column(name).to_numpy().astype(np.float64)
    allantools.oadev(x, rate=float(sys.argv[2]), data_type="freq", taus="octave")
"""

# The stages of one run, timed: the wall clock at each progress message of the analysis (the axes run in
# threads, which a profiler of the main thread would not see), the peak resident memory since the message
# before (Linux: VmHWM, reset at each message through /proc/self/clear_refs; None elsewhere), and the threads
# the analysis used.
_TIMELINE = r"""
import json, sys, time
t0 = time.perf_counter()


def peak_mb():
    try:
        with open("/proc/self/status") as f:
            kb = next(int(line.split()[1]) for line in f if line.startswith("VmHWM"))
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return kb / 1024
    except (OSError, StopIteration, ValueError):
        return None


import gyrolab.cli
from gyrolab.characterize import characterize_path, pipeline, write_outputs
marks = [("start", 0.0, None), ("imports done", time.perf_counter() - t0, peak_mb())]
threads = []  # what each set of the axes' calls was given (the idle cores at that moment)
run_all = pipeline.run_all
pipeline.run_all = lambda calls, n: threads.append(n) or run_all(calls, n)
path, out = sys.argv[1], sys.argv[2]
char = characterize_path(path, read_options={"columns": ["gx", "gy", "gz"], "units": "deg/s",
                                             "sample_rate": float(sys.argv[3])},
                         progress=lambda message: marks.append((message, time.perf_counter() - t0, peak_mb())))
marks.append(("output files", time.perf_counter() - t0, peak_mb()))
write_outputs(char, out, plot=False)
marks.append(("end", time.perf_counter() - t0, peak_mb()))
print(json.dumps({"marks": marks, "threads": threads}))
"""

#: Stage name -> the first words of the progress message that starts it (the stage ends where the next starts).
STAGES = {
    "imports": "start",
    "memory plan": "imports done",
    "read the log": "reading",
    "timing check": "read ",
    "spikes and steps": "outliers:",
    "moments, Allan, fit": "Allan deviation and fit:",
    "results": "collecting results",
    "output files": "output files",
}


def _write_log(path, n, axes, seed):
    """A float32 Parquet log of `n` samples per axis: white noise and a little rate random walk [deg/s]."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    rng = np.random.default_rng(seed)
    columns = {}
    for name in axes:
        white = rng.standard_normal(n, dtype=np.float32) * np.float32(0.01)
        walk = np.cumsum(rng.standard_normal(n, dtype=np.float32) * np.float32(1e-5), dtype=np.float32)
        columns[name] = pa.array(white + walk)
    pq.write_table(pa.table(columns), path)


def _timed(kind, argv, tmp, out=None):
    """Run `argv` in a fresh interpreter through the wrapper: (wall seconds, peak resident bytes).

    `out`, the command's output folder, is removed first (untimed), so that every run writes a new one.
    """
    if out is not None:
        shutil.rmtree(out, ignore_errors=True)
    peak = tmp / "peak"
    env = {**os.environ, "GYROLAB_BENCH_PEAK": str(peak)}
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", _WRAP, kind, *argv], env=env, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    seconds = time.perf_counter() - t0
    return seconds, int(peak.read_text()) * 1024


def _repeat(kind, argv, tmp, out=None, repeats=REPEATS):
    runs = [_timed(kind, argv, tmp, out) for _ in range(repeats)]
    seconds = sorted(s for s, _ in runs)
    return seconds, max(p for _, p in runs)


def _spread(seconds):
    return f"{seconds[0]:6.2f} / {statistics.median(seconds):6.2f} / {seconds[-1]:6.2f} s"


def _command(log, out, *extra):
    return ["gyrolab", "characterize", str(log), "--columns", "gx,gy,gz", "--units", "deg/s",
            "--sample-rate", f"{SAMPLE_RATE:g}", "--no-plot", "--quiet", "--out", str(out), *extra]


def _end_to_end(tmp):
    log = tmp / "big.parquet"
    _write_log(log, BIG, ("gx", "gy", "gz"), SEED)
    values = 3 * BIG
    float64_bytes = 8 * values
    print(f"{BIG:.0e} x 3 float32 Parquet log: {log.stat().st_size / 1e6:.0f} MB; float64 data {float64_bytes / 1e6:.0f} MB")
    out = tmp / "out-big"
    _timed("module", _command(log, out), tmp, out)  # the first run fills the OS file cache and numba's cache
    g_seconds, g_peak = _repeat("module", _command(log, out), tmp, out)
    a_seconds, a_peak = _repeat("script", [_ALLANTOOLS, str(log), f"{SAMPLE_RATE:g}"], tmp)
    g_med, a_med = statistics.median(g_seconds), statistics.median(a_seconds)
    print(f"gyrolab characterize  (min / median / max of {REPEATS}): {_spread(g_seconds)}; "
          f"{values / g_med / 1e6:5.1f} M values/s; peak {g_peak / 1e6:5.0f} MB = {g_peak / float64_bytes:.2f} x the float64 data")
    print(f"allantools script     (min / median / max of {REPEATS}): {_spread(a_seconds)}; "
          f"{values / a_med / 1e6:5.1f} M values/s; peak {a_peak / 1e6:5.0f} MB")
    print(f"ratio (medians): gyrolab is {a_med / g_med:.2f} x the allantools script (target >= 5x; "
          f"target wall <= 1.5 s)")
    return log


def _fleet_log(tmp):
    import numpy as np

    log = tmp / "fleet.parquet"
    _write_log(log, FLEET, ("gx", "gy", "gz"), SEED + 1)
    out = tmp / "out-fleet"
    _timed("module", _command(log, out), tmp, out)
    seconds, peak = _repeat("module", _command(log, out), tmp, out)
    print(f"{FLEET:.0e} x 3, whole command: {_spread(seconds)}; peak {peak / 1e6:.0f} MB")

    from gyrolab.characterize import characterize_path, write_outputs

    options = {"columns": ["gx", "gy", "gz"], "units": "deg/s", "sample_rate": SAMPLE_RATE}
    work = []
    for i in range(REPEATS + 1):  # the first call compiles and warms the caches, as a worker's first log does
        target = tmp / f"warm-{i}"
        t0 = time.perf_counter()
        write_outputs(characterize_path(log, read_options=options), target, plot=False)
        work.append(time.perf_counter() - t0)
        shutil.rmtree(target)
    warm = sorted(work[1:])
    print(f"{FLEET:.0e} x 3, work per log in a warm process (a fleet worker): {_spread(warm)} "
          f"(first call {work[0]:.2f} s; target <= 0.25 s); {3 * FLEET / np.median(warm) / 1e6:.1f} M values/s")


def _out_of_core(tmp):
    if shutil.disk_usage(tmp).free < MIN_FREE_BYTES:
        print(f"{HUGE:.0e} x 1 out of core: skipped, less than {MIN_FREE_BYTES / 1e9:.0f} GB free in {tmp}")
        return
    log = tmp / "huge.parquet"
    _write_log(log, HUGE, ("gx",), SEED + 2)
    argv = ["gyrolab", "characterize", str(log), "--columns", "gx", "--units", "deg/s", "--sample-rate",
            f"{SAMPLE_RATE:g}", "--no-plot", "--quiet", "--out-of-core", "--out", str(tmp / "out-huge")]
    seconds, peak = _timed("module", argv, tmp)
    print(f"{HUGE:.0e} x 1 out of core ({log.stat().st_size / 1e6:.0f} MB float32 Parquet): {seconds:.1f} s once; "
          f"{HUGE / seconds / 1e6:.1f} M values/s; peak {peak / 1e6:.0f} MB")
    log.unlink()


def _stages(log, tmp):
    out = subprocess.run([sys.executable, "-c", _TIMELINE, str(log), str(tmp / "out-profile"), f"{SAMPLE_RATE:g}"],
                         check=True, capture_output=True, text=True)
    found = json.loads(out.stdout.strip().splitlines()[-1])
    marks = found["marks"]
    total = marks[-1][1]
    print(f"stages of one run ({BIG:.0e} x 3, threads for the axes' calls {found['threads']}; wall clock from the "
          f"interpreter's start of the imports, {total:.2f} s in all):")
    starts = []
    for stage, words in STAGES.items():
        at = next((t for message, t, _ in marks if message.startswith(words)), None)
        if at is not None:
            starts.append((at, stage))
    starts.append((total, "end"))
    starts.sort()
    print(f"  {'stage':<20s} {'wall':>8s} {'share':>7s}  peak RSS during it")
    for (at, stage), (end, _) in zip(starts[:-1], starts[1:]):
        peaks = [p for _, t, p in marks if at < t <= end and p is not None]  # each mark: the peak since the last
        peak = f"{max(peaks):6.0f} MB" if peaks else "     -"
        print(f"  {stage:<20s} {end - at:6.2f} s {(end - at) / total:6.1%}  {peak}")


def main():
    print(f"os.cpu_count() = {os.cpu_count()}; logs at {SAMPLE_RATE:g} Hz, seed {SEED}")
    tmp = Path(tempfile.mkdtemp(prefix="gyrolab-bench-command-"))
    try:
        big = _end_to_end(tmp)
        _stages(big, tmp)
        big.unlink()
        _fleet_log(tmp)
        _out_of_core(tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()

"""Benchmark: ``gyrolab characterize`` out of core on a long log: peak memory end to end, and speed against in memory.

Run with ``python -m bench`` (all benchmarks) or ``python -m bench.bench_streaming``
(``--samples 1e7`` for a quicker look; the default is the issue's target).

What is measured, each ``gyrolab characterize`` a child process (the command
line end to end: reading, checks, Allan deviation, fit, the four output files
with allan.png), whose peak resident memory is its own ``ru_maxrss`` from
``os.wait4`` (the rusage of that one child):

- the logs: Parquet files in a temporary folder (deleted afterwards, with the
  outputs), three gyro axes ``g{x,y,z} [deg/s]`` of float32 samples (white
  0.05 deg/s + a bias + a small random walk, seeded) and an int64 time column
  ``t_us`` (10 ms steps), in row groups of 2^20 rows, written by pyarrow row
  group by row group (never the whole log in memory);
- the long log (``--samples``, default 10^8 samples: 1.2 GB of float32 rates,
  2 GB on disk with the stamps) with ``--max-memory 600``: the automatic choice
  must take the out-of-core path, and its peak RSS is the issue's target
  (<= 600 MB);
- a smaller log (``--memory-samples``, default 10^7) both ways: in memory
  (``--max-memory`` far above it) and ``--out-of-core``; their samples per
  second (samples x axes / wall time) give the ratio, in one run.

The machine is shared: times are noisy; the ratio is measured in one run.
The out-of-core runs need ``8 (axes + 1)`` bytes per sample of temporary disk
(3.2 GB at 10^8 samples), freed when each run ends.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SEED = 20261216
DT_US = 10_000  # sample period [us]
ROW_GROUP = 1 << 20
AXES = 3
TARGET_MB = 600

_WRITE = r"""
import sys, numpy as np, pyarrow as pa, pyarrow.parquet as pq
path, n, seed, dt_us, group = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
rng = np.random.default_rng(seed)
axes = "xyz"
schema = pa.schema([("t_us", pa.int64())] + [(f"g{a} [deg/s]", pa.float32()) for a in axes])
walk = np.zeros(len(axes))
with pq.ParquetWriter(path, schema) as w:
    for a in range(0, n, group):
        k = min(group, n - a)
        cols = {"t_us": np.arange(a, a + k, dtype=np.int64) * dt_us}
        for j, axis in enumerate(axes):
            steps = np.cumsum(rng.standard_normal(k)) * 1e-5 + walk[j]
            walk[j] = steps[-1]
            cols[f"g{axis} [deg/s]"] = (0.5 + 0.05 * rng.standard_normal(k) + steps).astype(np.float32)
        w.write_table(pa.table(cols, schema=schema), row_group_size=group)
"""


#: The ``gyrolab`` command, run by this interpreter (the venv's entry point may not be on PATH).
_CLI = "import sys; from gyrolab.cli import main; sys.exit(main(sys.argv[1:]))"


def _characterize(log, out, env, *flags):
    """Run ``gyrolab characterize`` as a child; (wall seconds, peak RSS [MB], its JSON's processing block)."""
    cmd = [sys.executable, "-c", _CLI, "characterize", str(log), "--out", str(out), "--quiet", *flags]
    start = time.perf_counter()
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    _, status, usage = os.wait4(child.pid, 0)  # the rusage of this child alone
    seconds = time.perf_counter() - start
    child.returncode = os.waitstatus_to_exitcode(status)
    err = child.stderr.read().decode()
    child.stdout.close()
    child.stderr.close()
    if child.returncode:
        raise SystemExit(f"gyrolab characterize failed ({child.returncode}):\n{err}")
    doc = json.loads((Path(out) / "characterization.json").read_text())
    return seconds, usage.ru_maxrss * 1024 / 1e6, doc["processing"]


def _line(label, n, seconds, rss, processing):
    return (f"{label:<28} n={n:>11,} x {AXES} axes  {seconds:7.1f} s  {n * AXES / seconds / 1e6:6.2f} M samples/s  "
            f"peak RSS {rss:6.0f} MB  ({processing['mode']})")


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m bench.bench_streaming", description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=float, default=1e8, help="samples of the long log (1e8: the target)")
    parser.add_argument("--memory-samples", type=float, default=1e7, help="samples of the in-memory comparison")
    parser.add_argument("--repeat", type=int, default=1, help="runs of the comparison on the smaller log")
    args = parser.parse_args([] if argv is None and __name__ != "__main__" else argv)
    big, small = int(args.samples), int(args.memory_samples)
    with tempfile.TemporaryDirectory(prefix="gyrolab-bench-") as tmp:
        tmp = Path(tmp)
        (tmp / "spool").mkdir()
        env = {**os.environ, "TMPDIR": str(tmp / "spool")}  # the children's spools: in the folder removed at the end
        logs = {}
        for n in sorted({big, small}):
            start = time.perf_counter()
            logs[n] = tmp / f"log{n}.parquet"
            subprocess.run([sys.executable, "-c", _WRITE, str(logs[n]), str(n), str(SEED), str(DT_US),
                            str(ROW_GROUP)], check=True)
            print(f"wrote {n:,} samples x {AXES} float32 gyro axes + int64 t_us "
                  f"({logs[n].stat().st_size / 1e6:.0f} MB Parquet) in {time.perf_counter() - start:.1f} s",
                  flush=True)
        ratios = []
        for k in range(args.repeat):
            mem = _characterize(logs[small], tmp / f"mem{k}", env, "--max-memory", "1e9")
            print(_line("in memory", small, *mem), flush=True)
            ooc = _characterize(logs[small], tmp / f"ooc{k}", env, "--out-of-core")
            print(_line("out of core, same log", small, *ooc), flush=True)
            ratios.append(mem[0] / ooc[0])
        ratios.sort()
        print(f"out of core / in memory, samples per second: min {ratios[0]:.2f}, median "
              f"{ratios[len(ratios) // 2]:.2f} (of {len(ratios)}); peak RSS {ooc[1]:.0f} MB vs {mem[1]:.0f} MB")
        if big != small:
            long = _characterize(logs[big], tmp / "long", env, "--max-memory", str(TARGET_MB))
            print(_line("out of core, long log", big, *long), flush=True)
            verdict = "meets" if long[1] <= TARGET_MB and long[2]["mode"] == "out-of-core" else "MISSES"
            print(f"long log: peak RSS {long[1]:.0f} MB end to end through the command line, {verdict} the "
                  f"target <= {TARGET_MB} MB; its rates alone would be {8 * AXES * big / 1e6:.0f} MB as float64")


if __name__ == "__main__":
    main(sys.argv[1:])

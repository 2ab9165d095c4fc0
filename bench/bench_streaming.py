"""Benchmark: a long log characterised out of core (chunked read + streaming Allan + checks) against in memory.

Run with ``python -m bench`` (all benchmarks, default sizes) or
``python -m bench.bench_streaming --samples 100000000`` (the issue's target).

What is measured, each in a fresh subprocess whose peak resident memory is
``resource.getrusage(RUSAGE_SELF).ru_maxrss`` at its end:

- the log: a Parquet file in a temporary folder (deleted afterwards), one gyro
  axis ``gyro_x [deg/s]`` of float32 samples (white 0.05 deg/s + a bias + a
  small random walk, seeded) and an int64 time column ``t_us`` (10 ms steps;
  ``--no-time``: none, read at a stated 100 Hz), row groups of 2^20 rows,
  written by pyarrow block by block;
- streaming: ``iter_imu_chunks`` (2^18 samples per block) feeding
  ``streaming_allan`` (log taus, 10 per decade, as ``gyrolab characterize``)
  and a ``TimingAccumulator`` (whose dt the Allan pass takes) in one read of
  the file, then
  ``streaming_outliers`` (three more reads);
- in memory, on the size that fits (``--memory-samples``): ``read_imu_log``
  (with its ``check_timing``), ``allan_deviation`` (same taus) and
  ``find_outliers`` on the same kind of file.

Printed: seconds per stage, samples per second of the whole, and the peak RSS
[MB] of each run; the streaming run at the in-memory size too, for the ratio.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SEED = 20261216
DT_US = 10_000  # sample period [us]
ROW_GROUP = 1 << 20

_WRITE = r"""
import sys, numpy as np, pyarrow as pa, pyarrow.parquet as pq
path, n, seed, dt_us, group = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
with_time = sys.argv[6] == "1"
rng = np.random.default_rng(seed)
fields = [("t_us", pa.int64())] if with_time else []
schema = pa.schema(fields + [("gyro_x [deg/s]", pa.float32())])
walk = 0.0
with pq.ParquetWriter(path, schema) as w:
    for a in range(0, n, group):
        k = min(group, n - a)
        steps = np.cumsum(rng.standard_normal(k)) * 1e-5 + walk
        walk = float(steps[-1])
        rate = (0.5 + 0.05 * rng.standard_normal(k) + steps).astype(np.float32)
        cols = {"t_us": np.arange(a, a + k, dtype=np.int64) * dt_us} if with_time else {}
        cols["gyro_x [deg/s]"] = rate
        w.write_table(pa.table(cols, schema=schema), row_group_size=group)
"""

_STREAM = r"""
import json, resource, sys, time
from gyrolab.io import iter_imu_chunks
from gyrolab.streaming import TimingAccumulator, streaming_allan, streaming_outliers
path, tmp, with_time = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
opts = {} if with_time else {"sample_rate": 100.0}
t0 = time.perf_counter()
timing = TimingAccumulator(file=path)
def rates():
    for c in iter_imu_chunks(path, chunk_samples=1 << 18, **opts):
        if c.time is not None:
            timing.add(c.time)
        yield c.gyro["x"]
res = streaming_allan(rates(), (lambda: timing.report().dt) if with_time else 1e-2, "log", tmp_dir=tmp)
rep = timing.report() if with_time else None
t1 = time.perf_counter()
out = streaming_outliers(lambda: (c.gyro["x"] for c in iter_imu_chunks(path, chunk_samples=1 << 18, **opts)))
t2 = time.perf_counter()
print(json.dumps({"n": res.n_samples, "allan_timing_s": t1 - t0, "outliers_s": t2 - t1, "taus": len(res),
                  "dt": rep.dt if rep else 1e-2, "spikes": out.report.count, "ambiguous": out.ambiguous,
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

_MEMORY = r"""
import json, resource, sys, time
from gyrolab.allan import allan_deviation
from gyrolab.io import read_imu_log
from gyrolab.timing import find_outliers
path, with_time = sys.argv[1], sys.argv[2] == "1"
t0 = time.perf_counter()
log = read_imu_log(path, **({} if with_time else {"sample_rate": 100.0}))
res = allan_deviation(log.rate("x"), log.dt, "log")
t1 = time.perf_counter()
out = find_outliers(log.rate("x"))
t2 = time.perf_counter()
print(json.dumps({"n": res.n_samples, "allan_timing_s": t1 - t0, "outliers_s": t2 - t1, "taus": len(res),
                  "dt": log.dt, "spikes": out.count,
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def _run(code, *args):
    done = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, check=False)
    if done.returncode:
        raise SystemExit(f"benchmark subprocess failed:\n{done.stderr}")
    lines = done.stdout.strip().splitlines()
    return json.loads(lines[-1]) if lines else None


def _line(label, r):
    total = r["allan_timing_s"] + r["outliers_s"]
    return (f"{label:<34} n={r['n']:>11,}  read+allan+timing {r['allan_timing_s']:7.1f} s  outliers "
            f"{r['outliers_s']:6.1f} s  {r['n'] / total / 1e6:6.2f} M samples/s  peak RSS {r['rss_mb']:7.0f} MB")


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m bench.bench_streaming", description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=float, default=2e7, help="samples of the long log (1e8: the target)")
    parser.add_argument("--memory-samples", type=float, default=1e7, help="samples of the in-memory comparison")
    parser.add_argument("--no-time", action="store_true", help="no time column (gyro_x only, read at 100 Hz)")
    args = parser.parse_args([] if argv is None and __name__ != "__main__" else argv)
    big, small = int(args.samples), int(args.memory_samples)
    with_time = "0" if args.no_time else "1"
    what = "float32 gyro_x" + ("" if args.no_time else " + int64 t_us")
    with tempfile.TemporaryDirectory(prefix="gyrolab-bench-") as tmp:
        tmp = Path(tmp)
        for n in sorted({big, small}):
            start = time.perf_counter()
            _run(_WRITE, tmp / f"log{n}.parquet", n, SEED, DT_US, ROW_GROUP, with_time)
            size = (tmp / f"log{n}.parquet").stat().st_size / 1e6
            print(f"wrote {n:,} samples ({size:.0f} MB Parquet: {what}) in "
                  f"{time.perf_counter() - start:.1f} s", flush=True)
        mem = _run(_MEMORY, tmp / f"log{small}.parquet", with_time)
        print(_line("in memory", mem), flush=True)
        same = _run(_STREAM, tmp / f"log{small}.parquet", tmp, with_time)
        print(_line("streaming, same log", same), flush=True)
        ratio = (same["allan_timing_s"] + same["outliers_s"]) / (mem["allan_timing_s"] + mem["outliers_s"])
        print(f"streaming / in memory, time: {ratio:.2f}; peak RSS: {same['rss_mb'] / mem['rss_mb']:.2f}")
        if big != small:
            long = _run(_STREAM, tmp / f"log{big}.parquet", tmp, with_time)
            print(_line("streaming, long log", long), flush=True)
            print(f"peak RSS of the long log {long['rss_mb']:.0f} MB (target <= 600 MB at 1e8 samples); "
                  f"float64 rate alone would be {8 * big / 1e6:.0f} MB")


if __name__ == "__main__":
    main(sys.argv[1:])

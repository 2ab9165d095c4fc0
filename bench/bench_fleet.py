"""Benchmark: a fleet of logs on Dask against a serial loop over the same logs.

What is measured (one run of this module, same machine, every side in it):

1. A serial loop: :func:`gyrolab.fleet.run_log` on each log in turn, in this
   process (what a shell loop over ``gyrolab characterize`` computes, without
   its start-up); the Allan kernels use numba's threads, as a single run does.
2. :func:`gyrolab.fleet.run_fleet` on the embedded local cluster with
   ``--workers`` (default 2) single-threaded worker processes, cluster start-up
   included (goal: >= 1.7x the serial loop on 2 cores).
3. A rerun of the finished fleet (every log up to date: hashed, not recomputed),
   as a fraction of the first run.
4. The per-log overhead of the Dask path: a few logs on a one-worker cluster
   (its numba threads one per core, as a single run's) against the serial loop
   over the same logs, with the cluster's start-up counted separately (goal:
   <= 10 %).
5. From the fleet's measured cost per log, what 10,000 logs would take on N
   workers.

Options (``python -m bench.bench_fleet --help``) set the sizes; the default
(64 logs x 10^6 samples, 3 gyro axes, Parquet) takes a few minutes on 2 cores.
Plots are off (``--no-plot``) so the numbers are the analysis'; allan.png adds
about half a second per log. The machine may be shared: absolute times are
noisy, the ratios within one run less so.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DEFAULTS = {"logs": 64, "samples": 10**6, "workers": 2, "overhead_logs": 6}
SAMPLE_RATE = 100.0


def _write_logs(folder, n_logs, n_samples, seed=0):
    """n_logs Parquet logs of white rate noise plus a random walk, seeded [deg/s]; returns their paths."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    folder.mkdir(parents=True, exist_ok=True)
    t = np.arange(n_samples, dtype=np.float64) / SAMPLE_RATE
    paths = []
    for i in range(n_logs):
        rng = np.random.default_rng(seed + i)
        cols = {"t [s]": t}
        for axis in "xyz":
            cols[f"g{axis} [deg/s]"] = 0.01 * rng.standard_normal(n_samples) + np.cumsum(
                1e-5 * rng.standard_normal(n_samples))
        path = folder / f"imu_{i:04d}.parquet"
        pq.write_table(pa.table(cols), path)
        paths.append(path)
    return paths


def _tasks(paths, out, options):
    from gyrolab.fleet import LogTask

    return [LogTask(name=p.name, path=str(p.resolve()), out_dir=str((out / p.name).resolve()), read_options={},
                    options=options, plot=False, fingerprint={}) for p in paths]


def _serial(paths, out, options):
    from gyrolab.fleet import run_log

    t0 = time.perf_counter()
    for task in _tasks(paths, out, options):
        if run_log(task).status != "ok":
            raise RuntimeError(f"{task.path} failed")
    return time.perf_counter() - t0


def main(argv=()):
    """Run the benchmark; `argv` the options (none: the defaults, as ``make bench`` runs it)."""
    parser = argparse.ArgumentParser(prog="python -m bench.bench_fleet", description=__doc__.splitlines()[0])
    parser.add_argument("--logs", type=int, default=DEFAULTS["logs"], help="logs in the fleet (default 64)")
    parser.add_argument("--samples", type=int, default=DEFAULTS["samples"], help="samples per log (default 10^6)")
    parser.add_argument("--workers", type=int, default=DEFAULTS["workers"], help="workers of the cluster (default 2)")
    parser.add_argument("--overhead-logs", type=int, default=DEFAULTS["overhead_logs"],
                        help="logs of the per-log overhead measurement (default 6)")
    args = parser.parse_args(list(argv))

    from distributed import Client, LocalCluster

    from gyrolab.fleet import run_fleet, run_log

    cores = os.cpu_count()
    print(f"os.cpu_count() = {cores}; {args.logs} logs x {args.samples:.0e} samples x 3 gyro axes at "
          f"{SAMPLE_RATE:g} Hz (Parquet), --per-decade 10, no plots; the machine may be shared: times are noisy")
    tmp = Path(tempfile.mkdtemp(prefix="gyrolab-bench-fleet-"))
    options = {}
    try:
        t0 = time.perf_counter()
        paths = _write_logs(tmp / "logs", args.logs, args.samples)
        size = sum(p.stat().st_size for p in paths)
        print(f"wrote {args.logs} logs ({size / 1e9:.2f} GB) in {time.perf_counter() - t0:.1f} s")
        run_log(_tasks(paths[:1], tmp / "warm", options)[0])  # numba's cache, imports: not part of either side

        serial = _serial(paths, tmp / "serial", options)
        print(f"serial loop (run_log in this process): {serial:7.1f} s = {serial / args.logs:.2f} s per log "
              f"{_load()}")

        t0 = time.perf_counter()
        first = run_fleet(paths, tmp / "fleet", options=options, plot=False, workers=args.workers)
        fleet = time.perf_counter() - t0
        if first.failed:
            raise RuntimeError(f"{len(first.failed)} logs failed: {first.failed[0].message}")
        print(f"fleet, embedded cluster, {args.workers} workers (start-up included): {fleet:7.1f} s; "
              f"speed-up {serial / fleet:.2f}x over the serial loop (goal >= 1.7x on 2 cores) {_load()}")

        t0 = time.perf_counter()
        again = run_fleet(paths, tmp / "fleet", options=options, plot=False, workers=args.workers)
        rerun = time.perf_counter() - t0
        print(f"rerun of the finished fleet ({len(again.skipped)} of {args.logs} up to date): {rerun:.2f} s = "
              f"{100 * rerun / fleet:.1f} % of the first run")

        k = max(1, min(args.overhead_logs, args.logs))
        subset = paths[:k]
        serial_before = _serial(subset, tmp / "serial-k", options)
        t0 = time.perf_counter()
        cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address=None, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
        client = Client(cluster)
        client.run(lambda: None)
        startup = time.perf_counter() - t0
        try:
            # the first task pays the worker's imports of gyrolab and numba's cache: once per worker
            run_fleet(paths[-1:], tmp / "warm-worker", options=options, plot=False, client=client)
            t0 = time.perf_counter()
            run_fleet(subset, tmp / "one-worker", options=options, plot=False, client=client)
            dask_one = time.perf_counter() - t0
        finally:
            client.close()
            cluster.close()
        serial_after = _serial(subset, tmp / "serial-k2", options)
        serial_k = 0.5 * (serial_before + serial_after)  # the serial loop before and after: drift of the load
        print(f"per-log overhead of the Dask path ({k} logs, 1 worker vs the serial loop run before and after it): "
              f"{dask_one / k:.2f} s vs {serial_before / k:.2f} s and {serial_after / k:.2f} s per log = "
              f"{100 * (dask_one / serial_k - 1):+.1f} % (goal <= 10 %); cluster start-up {startup:.1f} s once")

        per_log = fleet * args.workers / args.logs  # worker-seconds per log, start-up amortised over the fleet
        print(f"measured cost: {per_log:.2f} worker-seconds per log of {args.samples:.0e} samples; 10,000 such logs "
              "would take about " + ", ".join(f"{_clock(10_000 * per_log / n)} on {n} workers" for n in (2, 8, 32, 128))
              + " (the workers' cores wholly given to the fleet, logs on a shared file system)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _load():
    """The 1-minute load average: on a shared machine, more than the cores means the sides competed."""
    return f"[load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores]"


def _clock(seconds):
    h, rest = divmod(int(round(seconds)), 3600)
    return f"{h} h {rest // 60:02d} min"


if __name__ == "__main__":
    main(sys.argv[1:])

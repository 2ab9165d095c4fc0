"""Benchmark: a fleet of logs on Dask against a serial loop over the same logs, and the ceiling of the speed-up.

What is measured (one run of this module, same machine, every side in it; with
``--repeat R`` the speed-up sides run R times, interleaved, and min/median are
printed):

1. A serial loop: :func:`gyrolab.fleet.run_log` on each log in turn, in this
   process (what a shell loop over ``gyrolab characterize`` computes, without
   its start-up). Its Allan and GMM kernels use numba's threads on the idle
   cores, and pyarrow decodes with its thread pool, as a single run does: the
   serial loop already uses both cores for part of each log.
2. The same loop with every library held to one thread (a child process with
   ``NUMBA_NUM_THREADS=1`` and ``OMP_NUM_THREADS=1``, warmed before timing):
   a log's cost on one core, the unit of work of a single-threaded worker.
3. The ceiling. Twice (1) over (2) is the Amdahl bound of two one-thread
   workers: perfect scaling, no start-up, no contention. And two plain
   processes that run :func:`gyrolab.fleet.run_log` as the fleet's workers do
   (numba on one thread), started and warmed first, then timed together over
   half of the logs each: the fleet without Dask (no start-up, no scheduler),
   the cores' shared caches and memory bus included.
4. :func:`gyrolab.fleet.run_fleet` on the embedded local cluster with
   ``--workers`` (default 2) single-threaded worker processes, start-up
   included (goal: >= 1.7x the serial loop on 2 cores), and where its wall time
   goes: until the first log starts on a worker, the first log's extra cost in
   each fresh worker (imports, numba's cache), the workers' busy time, the gaps
   between a worker's logs (a round trip through the scheduler and the client),
   and the end (the last log's imbalance, fleet.* written, the cluster stopped).
5. A rerun of the finished fleet (every log up to date: hashed, not
   recomputed), as a fraction of the first run.
6. The per-log overhead of the Dask path: 16 logs through
   :func:`gyrolab.fleet.run_fleet` on a one-worker embedded cluster (its
   libraries on every core, as a single run's), the marginal cost of a log in
   the worker (its second half of logs, with the gaps between them, timed in
   the worker), against the serial loop over the same logs (goal: <= 10 %);
   what the call costs once whatever its number of logs (start-up, the
   worker's first logs, the resume check, fleet.*) is reported apart. Measured
   in every repetition, right after the fleet.
7. From the fleet's measured cost per log, what 10,000 logs would take on N
   workers.

Options (``python -m bench.bench_fleet --help``) set the sizes; the default
(64 logs x 10^6 samples, 3 gyro axes, Parquet) takes a few minutes on 2 cores.
Plots are off (``--no-plot``) so the numbers are the analysis'; allan.png adds
about half a second per log. The machine may be shared: absolute times are
noisy, the ratios within one run less so (the load average is printed beside
each side).

What earlier runs on 2 cores showed for the embedded cluster's settings
(gyrolab/fleet/cluster.py states the rules; the numbers live here):

- workers forked from Dask's preloaded fork server instead of spawned: a fleet
  of 8 logs 4.1-4.2 s instead of 4.7-5.7 s (4 runs each, interleaved, other jobs
  loading the machine), its first log starting 1.19-1.27 s after the call
  instead of 1.28-1.53 s;
- ``FORKSERVER_PRELOAD`` added to Dask's preload: on 16 logs in 3 fresh
  processes each way, a fresh worker's first log 0.28-0.31 s longer than the
  others instead of 0.46-0.64 s, the fleet 3.25-3.64 s instead of 3.50-3.88 s;
- Dask's ``MALLOC_TRIM_THRESHOLD_`` unset: with it a log took 1.5-16 % longer,
  with 4.4x the minor page faults (8 logs, 3 runs each);
- Dask's statistical profiler off: on the GMM fit it cost about 5 % (0.041 vs
  0.039 s per fit, two workers each way);
- a retry beside other logs made an innocent log share a worker's second death
  in about 1 of 40 runs of the worker-death test: retries now run alone.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DEFAULTS = {"logs": 64, "samples": 10**6, "workers": 2, "overhead_logs": 16, "repeat": 1}
SAMPLE_RATE = 100.0
ROOT = Path(__file__).resolve().parents[1]
#: Environment variable naming the folder where :func:`timed_run_log` records each log's times.
TIMELINE = "GYROLAB_BENCH_FLEET_TIMELINE"
#: Every library on one thread: numba's kernels, pyarrow's and any OpenMP pool.
ONE_THREAD = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}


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


def _tasks(paths, out, options, threads=None):
    from gyrolab.fleet import LogTask

    return [LogTask(name=p.name, path=str(p.resolve()), out_dir=str((out / p.name).resolve()), read_options={},
                    options=options, plot=False, fingerprint={}, threads=threads) for p in paths]


def _serial(paths, out, options, threads=None):
    from gyrolab.fleet import run_log

    t0 = time.perf_counter()
    for task in _tasks(paths, out, options, threads):
        if run_log(task).status != "ok":
            raise RuntimeError(f"{task.path} failed")
    return time.perf_counter() - t0


def timed_run_log(task):
    """:func:`gyrolab.fleet.run_log`, recording the log's start and end (wall clock), its process's CPU time and minor page faults."""
    from gyrolab.fleet import run_log

    faults, cpu, start = resource.getrusage(resource.RUSAGE_SELF).ru_minflt, time.process_time(), time.time()
    result = run_log(task)
    record = {"pid": os.getpid(), "start": start, "end": time.time(), "cpu": time.process_time() - cpu,
              "faults": resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults}
    with open(Path(os.environ[TIMELINE]) / f"{os.getpid()}.jsonl", "a", encoding="utf-8") as f:
        f.write(json.dumps(record) + "\n")
    return result


# A child process of the ceiling measurements: warm (imports, numba's cache), say "ready", wait for "go" on
# stdin, then run its logs in turn (run_log with the given numba threads, 0: numba's default) and print the
# seconds they took.
_CHILD = r"""
import sys, time
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from bench.bench_fleet import _serial
threads = int(sys.argv[2]) or None
out, warm, paths = Path(sys.argv[3]), Path(sys.argv[4]), [Path(p) for p in sys.argv[5:]]
_serial([warm], out / "warm", {}, threads)
print("ready", flush=True)
sys.stdin.readline()
print(_serial(paths, out, {}, threads), flush=True)
"""


def _children(groups, out, warm, env, threads=None):
    """Run each group of logs in a warmed child process, all started together; wall seconds until all are done."""
    procs = []
    for k, group in enumerate(groups):
        procs.append(subprocess.Popen(
            [sys.executable, "-c", _CHILD, str(ROOT), str(threads or 0), str(out / f"child{k}"), str(warm),
             *map(str, group)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env={**os.environ, **env}))
    try:
        for p in procs:
            if p.stdout.readline().strip() != "ready":
                raise RuntimeError("a benchmark child failed while warming up")
        t0 = time.perf_counter()
        for p in procs:
            p.stdin.write("go\n")
            p.stdin.flush()
        for p in procs:
            float(p.stdout.readline())
            p.wait()
        return time.perf_counter() - t0
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()


def _fleet(paths, out, options, workers, timeline):
    """run_fleet on the embedded cluster with the timing task: (wall seconds, result, where the time went)."""
    from gyrolab.fleet import run_fleet

    shutil.rmtree(timeline, ignore_errors=True)
    timeline.mkdir(parents=True)
    os.environ[TIMELINE] = str(timeline)  # the workers inherit it when they are spawned
    t0 = time.time()
    result = run_fleet(paths, out, options=options, plot=False, workers=workers, task=timed_run_log)
    t1 = time.time()
    if result.failed:
        raise RuntimeError(f"{len(result.failed)} logs failed: {result.failed[0].message}")
    by_worker = {}
    for f in timeline.glob("*.jsonl"):
        for line in f.read_text(encoding="utf-8").splitlines():
            r = json.loads(line)
            by_worker.setdefault(r["pid"], []).append(r)
    logs = sorted((r for rs in by_worker.values() for r in rs), key=lambda r: r["start"])
    steady = [r["end"] - r["start"] for rs in by_worker.values() for r in sorted(rs, key=lambda r: r["start"])[1:]]
    median = float(np.median(steady)) if steady else 0.0
    firsts, gaps, ends = [], [], []
    for rs in by_worker.values():
        rs.sort(key=lambda r: r["start"])
        firsts.append(rs[0]["end"] - rs[0]["start"] - median)
        gaps += [b["start"] - a["end"] for a, b in zip(rs, rs[1:])]
        ends.append(t1 - rs[-1]["end"])
    parts = {
        "first log starts": logs[0]["start"] - t0,
        "first extra": float(np.mean(firsts)),
        "median log": median,
        "median log CPU": float(np.median([r["cpu"] for r in logs])),
        "median log faults": float(np.median([r["faults"] for r in logs])),
        "gaps per log": float(np.mean(gaps)) if gaps else 0.0,
        "end": min(ends),
        "imbalance": max(ends) - min(ends),
        "busy": sum(r["end"] - r["start"] for r in logs) / max(1, len(by_worker)),
        "records": logs,
    }
    return t1 - t0, result, parts


def _overhead(paths, tmp, options):
    """The per-log overhead of the Dask path: (its per-log cost / the serial loop's - 1, the call's fixed cost [s]).

    The per-log cost is the marginal one, that of a long fleet: the time from the end of the worker's
    log k/2 to the end of its last, over the k/2 logs in between (the logs and the gaps between them).
    A fresh worker's first logs take longer (its imports, numba's cache, its heap and caches filling:
    about the first five, here); that is a cost per call, not per log, and it is in the fixed cost.
    """
    k = len(paths)
    serial_before = _serial(paths, tmp / "serial-k", options)
    total, _, parts = _fleet(paths, tmp / "one-worker", options, 1, tmp / "timeline-one")
    serial_after = _serial(paths, tmp / "serial-k2", options)
    serial_k = 0.5 * (serial_before + serial_after) / k  # the serial loop before and after: drift of the load
    ends = [r["end"] for r in parts["records"]]
    h = k // 2
    dask_log = (ends[-1] - ends[h - 1]) / (k - h)
    fixed = total - k * dask_log
    print(f"  per-log cost of the Dask path ({k} logs on a 1-worker embedded cluster, its libraries on every "
          f"core as a single run's; logs {h + 1}-{k} of the worker, with the gaps between them): {dask_log:.3f} s "
          f"vs the serial loop's {serial_before / k:.3f} s before and {serial_after / k:.3f} s after it = "
          f"{100 * (dask_log / serial_k - 1):+.1f} % (goal <= 10 %); the fleet's fixed cost per call "
          f"{fixed:.2f} s of its {total:.2f} s (cluster start-up, the worker's first logs: imports, numba's "
          f"cache, its caches filling; the resume check, fleet.* written) {_load()}", flush=True)
    return dask_log / serial_k - 1, fixed


def _stats(values):
    values = sorted(values)
    return f"min {values[0]:.2f}x, median {values[len(values) // 2]:.2f}x" if len(values) > 1 else f"{values[0]:.2f}x"


def main(argv=()):
    """Run the benchmark; `argv` the options (none: the defaults, as ``make bench`` runs it)."""
    parser = argparse.ArgumentParser(prog="python -m bench.bench_fleet", description=__doc__.splitlines()[0])
    parser.add_argument("--logs", type=int, default=DEFAULTS["logs"], help="logs in the fleet (default 64)")
    parser.add_argument("--samples", type=int, default=DEFAULTS["samples"], help="samples per log (default 10^6)")
    parser.add_argument("--workers", type=int, default=DEFAULTS["workers"], help="workers of the cluster (default 2)")
    parser.add_argument("--overhead-logs", type=int, default=DEFAULTS["overhead_logs"],
                        help="logs of the per-log overhead measurement (default 16)")
    parser.add_argument("--repeat", type=int, default=DEFAULTS["repeat"],
                        help="runs of the speed-up sides, interleaved (default 1)")
    args = parser.parse_args(list(argv))

    from gyrolab.fleet import run_fleet, run_log

    cores = os.cpu_count()
    n = args.logs
    print(f"os.cpu_count() = {cores}; {n} logs x {args.samples:.0e} samples x 3 gyro axes at "
          f"{SAMPLE_RATE:g} Hz (Parquet), --per-decade 10, no plots; the machine may be shared: times are noisy")
    tmp = Path(tempfile.mkdtemp(prefix="gyrolab-bench-fleet-"))
    options = {}
    try:
        t0 = time.perf_counter()
        paths = _write_logs(tmp / "logs", n, args.samples)
        size = sum(p.stat().st_size for p in paths)
        print(f"wrote {n} logs ({size / 1e9:.2f} GB) in {time.perf_counter() - t0:.1f} s")
        run_log(_tasks(paths[:1], tmp / "warm", options)[0])  # numba's cache, imports: not part of either side

        sides = {"serial": [], "one": [], "pair": [], "fleet": [], "overhead": []}
        half = (n + 1) // 2
        for k in range(args.repeat):
            serial = _serial(paths, tmp / f"serial{k}", options)
            sides["serial"].append(serial)
            print(f"serial loop (run_log in this process, numba and pyarrow threads as a single run's): "
                  f"{serial:7.1f} s = {serial / n:.3f} s per log {_load()}", flush=True)
            one = _children([paths], tmp / f"one{k}", paths[-1], ONE_THREAD)
            sides["one"].append(one)
            print(f"serial loop, every library on one thread (a warmed child process): {one:7.1f} s = "
                  f"{one / n:.3f} s per log; the serial loop's threads gain {one / serial:.2f}x {_load()}", flush=True)
            pair = _children([paths[:half], paths[half:]], tmp / f"pair{k}", paths[-1], {}, threads=1)
            sides["pair"].append(pair)
            print(f"two warmed processes running run_log as the workers do (numba on one thread), half of the logs "
                  f"each, no start-up, no scheduler: {pair:7.1f} s = {serial / pair:.2f}x the serial loop; the "
                  f"Amdahl bound of two one-thread workers (twice the serial loop over the one-thread loop) "
                  f"{2 * serial / one:.2f}x {_load()}", flush=True)
            fleet, first, parts = _fleet(paths, tmp / f"fleet{k}", options, args.workers, tmp / f"timeline{k}")
            sides["fleet"].append(fleet)
            print(f"fleet, embedded cluster, {args.workers} workers (start-up included): {fleet:7.1f} s; "
                  f"speed-up {serial / fleet:.2f}x over the serial loop (goal >= 1.7x on 2 cores); the two plain "
                  f"processes took {100 * pair / fleet:.0f} % of its time {_load()}", flush=True)
            print(f"  where the fleet's {fleet:.1f} s went: first log starts on a worker at "
                  f"{parts['first log starts']:.2f} s (cluster start-up), the first log's extra in a fresh worker "
                  f"{parts['first extra']:.2f} s (imports, numba's cache), each worker busy "
                  f"{parts['busy']:.1f} s (median log {parts['median log']:.3f} s wall, "
                  f"{parts['median log CPU']:.3f} s CPU, {parts['median log faults']:.0f} minor page faults), "
                  f"gaps between a worker's logs "
                  f"{1000 * parts['gaps per log']:.0f} ms per log, the end {parts['end']:.2f} s after the last log "
                  f"(fleet.* written, cluster stopped) plus {parts['imbalance']:.2f} s of the other worker idle before it", flush=True)
            sides["overhead"].append(_overhead(paths[:max(4, min(args.overhead_logs, n))], tmp / f"overhead{k}",
                                               options))

        serial, fleet, one, pair = (float(np.median(sides[k])) for k in ("serial", "fleet", "one", "pair"))
        if args.repeat > 1:
            ratios = {k: [a / b for a, b in zip(sides["serial"], sides[k])] for k in ("fleet", "pair")}
            amdahl = [2 * a / b for a, b in zip(sides["serial"], sides["one"])]
            print(f"over {args.repeat} runs: fleet speed-up {_stats(ratios['fleet'])}; two plain processes "
                  f"{_stats(ratios['pair'])}; the Amdahl bound {_stats(amdahl)}")
        overheads = sorted(100 * o for o, _ in sides["overhead"])
        fixed = float(np.median([f for _, f in sides["overhead"]]))
        print(f"per-log overhead of the Dask path over {args.repeat} run(s): "
              + ", ".join(f"{o:+.1f} %" for o in overheads)
              + f"; median {overheads[len(overheads) // 2]:+.1f} % (goal <= 10 %); fixed cost per call {fixed:.2f} s")

        t0 = time.perf_counter()
        again = run_fleet(paths, tmp / f"fleet{args.repeat - 1}", options=options, plot=False, workers=args.workers,
                          task=timed_run_log)
        rerun = time.perf_counter() - t0
        print(f"rerun of the finished fleet ({len(again.skipped)} of {n} up to date): {rerun:.2f} s = "
              f"{100 * rerun / fleet:.1f} % of the first run")

        per_log = fleet * args.workers / n  # worker-seconds per log, start-up amortised over the fleet
        print(f"measured cost: {per_log:.2f} worker-seconds per log of {args.samples:.0e} samples; 10,000 such logs "
              "would take about " + ", ".join(f"{_clock(10_000 * per_log / w)} on {w} workers" for w in (2, 8, 32, 128))
              + " (the workers' cores wholly given to the fleet, logs on a shared file system)")
        verdict = "meets" if serial / fleet >= 1.7 else "misses"
        print(f"summary (medians): the fleet {verdict} the 1.7x aim at {serial / fleet:.2f}x. The ceiling: the serial "
              f"loop's own threads already make it {one / serial:.2f}x faster than one core, so two one-thread "
              f"workers can gain at most {2 * serial / one:.2f}x (Amdahl: perfect scaling, no start-up); two plain "
              f"processes doing the workers' work, without Dask, gained {serial / pair:.2f}x here")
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

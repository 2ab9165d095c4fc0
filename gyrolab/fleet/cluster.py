"""Dask for a fleet: the embedded local cluster, and running the logs' tasks on any cluster with one retry.

The embedded cluster (:func:`embedded_cluster`) is one single-threaded worker
process per core at most (:func:`worker_count`: no more than the cores and the
logs), bound to 127.0.0.1, without a dashboard, its workers forked
from a server that has imported the libraries a log needs
(:data:`FORKSERVER_PRELOAD`), Dask's messages kept off the terminal
(:mod:`gyrolab.fleet.dasklog`); it leaves the calling process's environment as
it found it (:func:`restore_environ`). :func:`run_on` runs the tasks on it or
on an existing cluster: a log that fails, or whose worker dies, fails alone,
retried once.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import multiprocessing
import os
import signal
import sys
import uuid

from .._lazy import lazy_import
from ..errors import GyrolabError, ParameterText
from .dasklog import LOG_FILE_VARIABLE, PRELOAD, DaskLogs, hold, release, start_resource_tracker
from .tasks import LogResult, error_row, one_line

# Deferred (gyrolab._lazy): the command line imports the fleet for every run, and a single log should not
# import Dask.
dask = lazy_import("dask")
distributed = lazy_import("distributed")

__all__ = ["FORKSERVER_PRELOAD", "START_METHOD", "available_cores", "check_main_importable", "close_cluster",
           "embedded_cluster", "restore_environ", "run_on", "worker_count"]

_SIGMASK = hasattr(signal, "pthread_sigmask")

#: How the embedded cluster starts its worker processes (see embedded_cluster); "spawn" where there is no forkserver.
START_METHOD = "forkserver"


def _failure(task, exc):
    """A LogResult for a task that Dask gave up on (the worker died twice, or an unexpected error)."""
    kind = type(exc).__name__
    if kind == "KilledWorker":
        message = ("its worker died on both attempts (out of memory, or a crash in a reader?); run it alone "
                   f"with 'gyrolab characterize {task.path}' to see why")
    else:
        message = f"unexpected {kind} (after one retry): {one_line(exc)}; please report it with the log"
    return LogResult(task.name, task.path, "error", message, None, [error_row(task.name, task.path, message, None)])


def available_cores():
    """The cores this process may run on (its CPU affinity where the system has one, else all)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def worker_count(workers, logs):
    """How many worker processes the embedded cluster starts for `logs` logs: (count, note or None).

    One per core by default; never more than the cores (each worker runs one
    log at a time, whose compiled kernels already take the worker's share of
    the cores: more workers only share the same cores and add a process's
    memory each) nor than the logs (a worker beyond them would have nothing to
    do). A `workers` asked for and lowered comes with a note that says so.

    Parameters
    ----------
    workers : int or None
        Asked for (None: one per core).
    logs : int
        Logs to run.

    Returns
    -------
    (int, gyrolab.errors.ParameterText or None)
    """
    cores = available_cores()
    count = max(1, min(workers or cores, cores, logs))
    if workers is None or count >= workers:
        return count, None
    bounds = []
    if workers > cores:
        bounds.append(f"the {cores} core{'s' * (cores != 1)}")
    if workers > logs:
        bounds.append(f"the {logs} log{'s' * (logs != 1)}")
    return count, ParameterText(f"{{@workers={workers}}} lowered to {count}: no more worker processes than "
                                f"{' or '.join(bounds)}")


def embedded_cluster(workers, *, log_file=None):
    """A local cluster of `workers` single-threaded worker processes on 127.0.0.1, no dashboard.

    At most one worker per core (:func:`available_cores`; :func:`worker_count`
    says so when it lowers a count). Dask's messages, the calling process's and
    the workers', go to `log_file` (appended) or nowhere, until
    :func:`close_cluster` (:mod:`gyrolab.fleet.dasklog`).

    Returns (cluster, client, environ). A Dask nanny sets variables in the
    calling process before it starts a worker (``distributed.nanny.pre-spawn-environ``,
    ``PYTHONHASHSEED``, ``__DASK_PARENT_PID``) and leaves them set; `environ`
    holds their values from before, and :func:`restore_environ` puts them back
    when the fleet ends, so that what the process starts later (a notebook's
    subprocesses, say) does not inherit ``OMP_NUM_THREADS=1``.
    """
    # A worker that dies running a task makes the task suspicious; with no failure allowed, Dask gives
    # it up at once (KilledWorker) and run_on retries it once, alone: "retried once". Read by the
    # scheduler when it is created, so set around the creation.
    # distributed is imported before the configuration is set: its import adds its defaults to Dask's
    # configuration, and a dask.config.set entered before that would remove them all on exit (every
    # later lookup of a distributed.* key then fails: KeyError 'distributed').
    local_cluster = distributed.LocalCluster
    workers = max(1, min(workers, available_cores()))
    keys = [*dask.config.get("distributed.nanny.pre-spawn-environ"), "PYTHONHASHSEED", "__DASK_PARENT_PID"]
    environ = {k: os.environ.get(k) for k in keys}
    config = {
        "distributed.scheduler.allowed-failures": 0,
        # Not Dask's MALLOC_TRIM_THRESHOLD_: glibc reads it once, when a process starts, and set at all it
        # also fixes the mmap threshold at 128 KiB, so that every array of a log is a fresh mapping whose
        # pages fault in one by one; and a worker holds no data between logs, so trimming has nothing to
        # return (bench/bench_fleet.py counts each log's page faults).
        "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
        # Nor its statistical profiler: it samples a worker's task thread every 10 ms for the dashboard,
        # which the embedded cluster does not have, and slows Python-heavy work (the GMM fit) for nothing.
        "distributed.worker.profile.enabled": False,
    }
    fork_server = START_METHOD in multiprocessing.get_all_start_methods()
    if fork_server:
        # Worker processes forked from a server that has imported distributed, numpy and pandas once (Dask's
        # own preload; gyrolab adds FORKSERVER_PRELOAD), instead of each spawned afresh and importing them
        # itself, which delays every worker's first log. Nothing of gyrolab is preloaded (a worker imports
        # it, so a session that edits gyrolab gets its edits), and nothing runs numba there (OpenMP's
        # threads do not survive a fork: a forked child of a process that ran a parallel kernel is
        # terminated). A worker restarted after a death is spawned as before. The server lives as long as
        # this process and forks with the environment it started with: the workers are given this call's
        # environment (env below), so that a TMPDIR or NUMBA_NUM_THREADS set since reaches them.
        config["distributed.worker.multiprocessing-method"] = START_METHOD
    logs = DaskLogs(log_file).start()
    cluster = None
    try:
        with dask.config.set(config):
            start_resource_tracker()  # its warning at exit about a killed worker's semaphores: not on the terminal
            if fork_server:
                _start_forkserver()
            # No dashboard; the scheduler's small HTTP server (health, metrics) on a free port of 127.0.0.1
            # rather than 8787, which another cluster may hold. Each worker runs PRELOAD's dask_setup as it
            # starts: its stderr to the log file (LOG_FILE_VARIABLE, "" for none), Ctrl-C left to this process.
            env = {**os.environ, LOG_FILE_VARIABLE: "" if log_file is None else os.path.abspath(log_file)}
            cluster = local_cluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                    dashboard_address=None, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                                    silence_logs=logging.ERROR, env=env,
                                    preload=[*dask.config.get("distributed.worker.preload"), PRELOAD])
        client = distributed.Client(cluster)
    except BaseException:
        try:
            if cluster is not None:
                cluster.close()
        finally:
            logs.stop()
            restore_environ(environ)
        raise
    hold(client, logs)
    return cluster, client, environ


#: Imported once by the fork server besides Dask's own preload, instead of by every worker at its first log:
#: the third-party modules a log needs (gyrolab itself is not preloaded: a session that edits it gets its
#: edits).
FORKSERVER_PRELOAD = ("numba", "scipy.special", "scipy.optimize", "pyarrow.parquet", "yaml")


def _start_forkserver():
    """Start the fork server the embedded cluster's workers come from, now, with its preload.

    Called with the cluster's configuration set and before the cluster is
    created, so that the server imports its modules while the scheduler starts.
    Its environment is the one the first worker's nanny would have given it
    (Dask's ``pre-spawn-environ``: one BLAS thread, read when numpy loads); a
    server already running (an earlier fleet of this process) is kept.
    """
    from multiprocessing import forkserver

    from distributed.versions import optional_packages, required_packages  # Dask's own preload

    for key, value in dask.config.get("distributed.nanny.pre-spawn-environ").items():
        if value is not None:
            os.environ.setdefault(key, str(value))  # as the nanny does next, and restore_environ undoes
    context = distributed.utils.get_mp_context()  # Dask's context; sets Dask's preload list, once
    context.set_forkserver_preload([*required_packages, *optional_packages, *FORKSERVER_PRELOAD])
    # Started with SIGINT blocked, which the server and every worker it forks inherit: a terminal's Ctrl-C
    # reaches every process of the command, and would end the server in the middle of its imports (a
    # traceback) or a worker in a task (another); only the calling process takes it, and stops the cluster.
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT}) if _SIGMASK else None
    try:
        forkserver.ensure_running()
    finally:
        if blocked is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)


def check_main_importable():
    """Refuse, in one line, an embedded cluster that could not start: a main script its workers cannot re-read.

    Python starts a worker process (spawned, or forked from the fork server) by
    re-importing the main script from its path; a script read from stdin
    (``python - < script.py``) has the path ``<stdin>``, and every worker would
    fail to start with a traceback of Dask's ("Nanny failed to start").
    """
    main_path = getattr(sys.modules.get("__main__"), "__file__", None)
    if main_path and not os.path.exists(main_path):
        raise GyrolabError(
            f"the embedded Dask cluster cannot start from a main script at {main_path!r}: its worker processes "
            "re-import the main script from its path; run the script from a file (python script.py), a notebook "
            "or the gyrolab command, or give an existing cluster (client= or scheduler=)")


def restore_environ(environ):
    """Put the calling process's environment variables back as `environ` has them (None: unset)."""
    for key, value in environ.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


def run_on(client, tasks, on_result, task_function):
    """Run `tasks` on the cluster, at most one per worker thread at a time; {name: LogResult}.

    Submitting no more tasks than the cluster has threads keeps each worker to the
    task it runs, and the results waiting to be collected stay few. A task whose
    worker died, or that raised, is retried once, and alone: after the other
    logs, with nothing else in flight. Dask counts a worker's death against every
    task the worker holds, so a retry beside other logs could make an innocent
    log share a second death; alone, a death implicates the log that caused it
    and no other.

    A scheduler that stops answering meanwhile (it was stopped, or its machine
    or the network went away) ends the fleet with one line
    (:class:`gyrolab.errors.GyrolabError`): the logs finished are in their
    folders, and a rerun resumes from them.
    """
    try:
        return _run_on(client, tasks, on_result, task_function)
    except (OSError, TimeoutError, concurrent.futures.CancelledError, asyncio.CancelledError) as exc:
        address = getattr(getattr(client, "scheduler", None), "address", None) or "the scheduler"
        raise GyrolabError(f"the Dask scheduler at {address} stopped answering while the fleet ran "
                           f"({type(exc).__name__}: {one_line(exc) or 'no detail'}); the logs finished so far are "
                           "in their folders, and a rerun resumes from them") from None


def _run_on(client, tasks, on_result, task_function):
    """run_on's work (see there), with Dask's errors for a lost scheduler left to run_on to say."""
    pending = list(reversed(list(enumerate(tasks))))
    futures = {}
    run = uuid.uuid4().hex[:12]  # keys unique to this run: a shared scheduler may hold another fleet's
    again = []  # (index, task) of the first attempts that failed

    def submit(i, t, attempt):
        f = client.submit(task_function, t, key=f"gyrolab-log-{run}-{i}-{attempt}", pure=False)
        futures[f] = (i, t)
        return f

    def threads():
        # asked each time: workers come and go. Only running workers count: one still starting (or
        # closing) takes no task, and a task handed out for it would wait on another worker, where a
        # death would implicate it too.
        return max(1, sum(client.sync(client.scheduler.ncores_running).values()))

    first = [submit(*pending.pop(), 0) for _ in range(min(len(pending), threads()))]
    # the client's own loop: it need not be the default client (connect_scheduler's is not)
    running, in_flight = distributed.as_completed(first, loop=client.loop), len(first)
    results = {}
    for future in running:
        i, task = futures.pop(future)
        in_flight -= 1
        # the next log goes out before this one's result is fetched: its worker waits for one round trip
        # (worker, scheduler, client, scheduler, worker) instead of two
        while pending and in_flight < threads():
            running.add(submit(*pending.pop(), 0))
            in_flight += 1
        if future.status == "finished":
            result = future.result()
            results[task.name] = result
            on_result(result)
        else:
            again.append((i, task))
        future.release()
    for i, task in again:  # one at a time, nothing else in flight
        future = submit(i, task, 1)
        for _ in distributed.as_completed([future], loop=client.loop):  # until it ends, however it ends
            pass
        futures.pop(future)
        result = future.result() if future.status == "finished" else _failure(task, future.exception())
        future.release()
        results[task.name] = result
        on_result(result)
    return results


def close_cluster(client, cluster):
    """Close a client and the embedded cluster behind it (either may be None); then Dask's logging is given back."""
    try:
        try:
            if client is not None:
                client.close()
        finally:
            if cluster is not None:
                cluster.close()
    finally:
        if client is not None:
            release(client)  # what Dask logs while the cluster closes is kept off the terminal too

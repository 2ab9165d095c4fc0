"""A fleet run from start to end: the options checked once, the logs run on Dask, the fleet's files written.

:func:`run_fleet` checks every option before any log runs, finds the logs and
their names (:mod:`gyrolab.fleet.discovery`), skips those up to date and runs
the others, one task per log (:mod:`gyrolab.fleet.tasks`), on the embedded
cluster or a given one (:mod:`gyrolab.fleet.cluster`), pools replicates
(:mod:`gyrolab.fleet.replicates`), compares the units
(:mod:`gyrolab.fleet.limits`) and writes fleet.csv, fleet.parquet and
fleet.html (:func:`write_fleet_outputs`).
"""

from __future__ import annotations

import functools
import json
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from .. import __version__
from .._lazy import lazy_import
from .._validate import positive
from ..characterize import check_options, check_outputs
from ..errors import GyrolabError, NamesParameters, OptionError
from ..io.options import option_values
from ..outputs import OutputError, OutputFolder, check_output_folder, fitting_name
from .cluster import (available_cores, check_main_importable, close_cluster, embedded_cluster, restore_environ,
                      run_on, worker_count)
from .discovery import FLEET_FILES, assign_groups, find_logs, inside, log_names
from .limits import compare, read_spec
from .page import render as render_page
from .progress import FleetProgress
from .replicates import pooled_rows
from .scheduler import CONNECT_TIMEOUT, check_connect_timeout, connect_scheduler, parse_scheduler
from .table import COLUMNS, to_frame
from .tasks import RUN_FILE, LogResult, LogTask, error_row, one_line, run_log, up_to_date

pd = lazy_import("pandas")

__all__ = ["FleetResult", "check_fleet_folder", "check_read_options", "run_fleet", "write_fleet_outputs"]


def check_read_options(read_options):
    """Refuse the reading options that are wrong whatever the log (OptionError, one line), before any log runs.

    The single log's checks (:func:`gyrolab.io.options.option_values`), so that a value no log could take (an unknown unit, a
    rate or sensitivity that is not a positive number, a column list of no or more than three columns
    or naming one twice, a negative ``skip_rows``, an unknown delimiter) is said once for the whole
    fleet in the words ``gyrolab characterize LOG`` says it; what depends on the log (a column it does
    not have, an option that does not apply to its format) stays that log's failure, said with its name.

    Parameters
    ----------
    read_options : dict
        Keyword arguments of :func:`gyrolab.io.read_imu_log`.

    Raises
    ------
    OptionError
        Naming the parameter (the command line says its flag).
    """
    option_values(**read_options)


@dataclass(frozen=True, eq=False)
class FleetResult:
    """What :func:`run_fleet` did.

    Attributes
    ----------
    out : Path
    results : list of LogResult
        In the order of the logs.
    table : pandas.DataFrame
        fleet.csv's content (:data:`gyrolab.fleet.COLUMNS`).
    groups : dict
        Log name -> unit (None: in no group).
    notes : list of str
    written : list of Path
        The fleet's files.
    seconds : float
        Wall time. [s]
    """

    out: Path
    results: list
    table: pd.DataFrame
    groups: dict
    notes: list = field(default_factory=list)
    written: list = field(default_factory=list)
    seconds: float = 0.0

    @property
    def failed(self):
        """The results that failed."""
        return [r for r in self.results if r.status != "ok"]

    @property
    def skipped(self):
        """The results found up to date."""
        return [r for r in self.results if r.skipped]


def run_fleet(logs, out, *, read_options=None, options=None, plot=True, force=False, workers=None,
              scheduler=None, client=None, group_by=None, manifest=None, spec=None, progress=None,
              parameter_names=None, task=run_log, out_of_core=None, memory_limit=None, connect_timeout=None,
              dask_log=False):
    """Characterise many logs with the same options, on Dask, and compare them.

    Parameters
    ----------
    logs : sequence of str or Path
        Log files, ROS 2 bag folders, folders of logs, glob patterns
        (:func:`gyrolab.fleet.find_logs`).
    out : str or Path
        Output folder: ``OUT/<log name>/`` per log (:func:`gyrolab.fleet.log_names`), and
        :data:`gyrolab.fleet.FLEET_FILES`.
    read_options : dict, optional
        Keyword arguments of :func:`gyrolab.io.read_imu_log`, for every log.
    options : dict, optional
        Keyword arguments of :func:`gyrolab.characterize.characterize`, for
        every log; checked once, first.
    plot : bool
        Write each log's allan.png.
    force : bool
        Recompute logs that are up to date (:func:`gyrolab.fleet.up_to_date`).
    workers : int, optional
        Worker processes of the embedded local cluster (default: one per core).
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:port``, ``tls://...``
        with Dask's own security configuration) instead of the embedded cluster;
        checked before any log is looked at, and connected to with the checks of
        :func:`gyrolab.fleet.scheduler.connect_scheduler`.
    connect_timeout : float, optional
        Seconds the connection to `scheduler` may take; default
        :data:`gyrolab.fleet.scheduler.CONNECT_TIMEOUT`. [s]
    dask_log : bool
        Keep Dask's own messages (the calling process's, the embedded
        workers') in ``OUT/dask.log`` (appended) rather than drop them; they are
        never on the terminal (:mod:`gyrolab.fleet.dasklog`).
    client : distributed.Client, optional
        A client to use as it is (left open); instead of `workers`/`scheduler`.
    group_by, manifest : optional
        Replicate runs of one unit (:func:`gyrolab.fleet.assign_groups`).
    spec : str or Path, optional
        Spec limits (:func:`gyrolab.fleet.read_spec`).
    progress : FleetProgress, optional
        Updated as logs finish.
    parameter_names : dict, optional
        Parameter -> the caller's name for it in error messages.
    task : callable, optional
        What runs per log on a worker, given a :class:`gyrolab.fleet.LogTask` and returning a
        :class:`gyrolab.fleet.LogResult`: :func:`gyrolab.fleet.run_log` (a wrapper may add to it; the tests
        pass one that kills its worker).
    out_of_core : bool or None
        Read every log out of core (True), none (False), or each by its size
        against `memory_limit` (None, default): see
        :func:`gyrolab.characterize.characterize_path`. Part of the options a
        rerun must match (the two paths' characterization.json differ in its
        ``processing`` block and to rounding): a rerun that asks otherwise
        redoes the logs.
    memory_limit : float, optional
        Memory budget of one log [bytes]; default
        :data:`gyrolab.characterize.MEMORY_FRACTION` of its worker's memory
        limit (Dask's), so that a fleet of big logs stays in bounded memory per worker.
        A rerun with another explicit budget and the automatic choice redoes the logs.

    Returns
    -------
    FleetResult

    Raises
    ------
    GyrolabError
        Before any log is run: a bad option, spec, manifest, pattern or path,
        or an output folder gyrolab may not write (:func:`check_fleet_folder`;
        a log's folder of another log still there). Found while a log runs, the
        same refusal is that log's failure (its row, not retried); a rerun with
        other options redoes the logs whose options changed.
    """
    start = time.perf_counter()
    out = Path(out)
    options = dict(options or {})
    read_options = dict(read_options or {})
    settings = check_options(**options)  # a bad option is said once, not once per log
    check_read_options(read_options)  # so is a reading option no log could take
    if out_of_core not in (None, True, False):
        raise OptionError("out_of_core", f"{{@out_of_core}} must be True, False or None, got {out_of_core!r}")
    if memory_limit is not None:
        positive(memory_limit, "memory_limit", "bytes")
    limits = read_spec(spec) if spec is not None else {}
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise OptionError("workers", f"{{@workers}} must be a whole number >= 1, got {workers!r}")
    if scheduler is not None and client is not None:
        raise OptionError("scheduler", "give {@scheduler} or a client, not both")
    if scheduler is not None:
        parse_scheduler(scheduler)  # a malformed address is said before any log is looked at
    connect_timeout = CONNECT_TIMEOUT if connect_timeout is None else check_connect_timeout(connect_timeout)
    if client is None and scheduler is None:
        check_main_importable()
    paths = find_logs(logs, exclude=out)
    names = [fitting_name(n) for n in log_names(paths)]  # a name too long for the file system: cut, with a hash
    check_fleet_folder(out, paths, names, plot=plot)
    groups, notes = assign_groups(names, [str(p) for p in paths], group_by=group_by, manifest=manifest)
    notes = list(notes)
    # OUT is made by the first write into it: a run refused, or whose scheduler cannot be reached, leaves none

    # as run.json will hold it (JSON: tuples become lists), so that a rerun compares like with like
    fingerprint = json.loads(json.dumps({
        "gyrolab_version": __version__,
        "characterize": asdict(settings),
        "read": dict(sorted(read_options.items())),
        "plot": bool(plot),
        "memory": _memory_choice(out_of_core, memory_limit),
    }))
    embedded = client is None and scheduler is None
    n_workers, lowered = worker_count(workers, len(paths))  # no more than the cores and the logs, said if lowered
    if embedded and lowered is not None:
        notes.append(lowered)
    threads = max(1, available_cores() // n_workers) if embedded else None
    log_file = out / "dask.log" if dask_log else None
    tasks = [LogTask(name=n, path=os.path.abspath(p), out_dir=os.path.abspath(out / n),
                     read_options=read_options, options=options, plot=plot, fingerprint=fingerprint,
                     parameter_names=parameter_names, threads=threads, out_of_core=out_of_core,
                     memory_limit=memory_limit) for n, p in zip(names, paths)]
    progress = progress or FleetProgress(enabled=False)
    progress.begin(len(tasks))
    results = {}
    todo = []
    cluster = own = environ = None
    # The embedded cluster starts (worker processes and their imports) in the background as soon as one log is
    # known to need running, while the resume checks of the others go on.
    background = ThreadPoolExecutor(max_workers=1, thread_name_prefix="gyrolab-cluster")
    starting = None

    def need(t, unchecked):
        nonlocal starting
        todo.append(t)
        if embedded and starting is None:
            starting = background.submit(embedded_cluster, min(n_workers, len(todo) + unchecked), log_file=log_file)

    try:
        try:
            if scheduler is not None:  # before the resume checks: an unreachable scheduler is said at once
                own = connect_scheduler(scheduler, connect_timeout=connect_timeout, log_file=log_file)
            if force:
                for t in tasks:
                    _check_not_another_logs(t)
                    need(t, 0)
            else:
                # Hashing is I/O and hashlib releases the GIL: a few threads check the logs side by side.
                with ThreadPoolExecutor(max_workers=min(8, len(tasks))) as pool:
                    for k, (t, r) in enumerate(zip(tasks, pool.map(up_to_date, tasks))):
                        if r is None:
                            _check_not_another_logs(t)
                            need(t, len(tasks) - k - 1)
                        else:
                            results[t.name] = r
                            progress.update(r)
            progress.draw()
            # largest first: the logs that finish last are then short ones, not a long log started when the
            # other workers were about to run out of work (its wait would be the fleet's)
            todo.sort(key=_log_bytes, reverse=True)
            if todo:
                # a refusal found while a log runs (a file in its folder that is not gyrolab's) is its failure,
                # said in its row; only a crash is retried
                job = functools.partial(_refusal_as_failure, task)
                if client is not None:
                    results.update(run_on(client, todo, progress.update, job))
                else:
                    if embedded:
                        cluster, own, environ = starting.result()
                        own.wait_for_workers(len(cluster.workers), timeout=60)  # every worker running first
                    results.update(run_on(own, todo, progress.update, job))
        except BaseException:
            if starting is not None and cluster is None:
                try:
                    cluster, own, environ = starting.result()  # started meanwhile: stopped here
                except Exception:
                    pass
            close_cluster(own, cluster)
            own = cluster = None
            raise
        finally:
            progress.close()  # the bar's line ends before anything else is said, also on an interrupt
        # the cluster stops while the fleet's tables are written
        closing = background.submit(close_cluster, own, cluster) if own is not None else None
        ordered = [results[t.name] for t in tasks]
        rows = [dict(r, group=groups[res.name] or "") for res in ordered for r in res.rows]
        rows += pooled_rows(rows, groups)
        table = to_frame(rows)
        compare(table, groups, limits)
        result = FleetResult(out=out, results=ordered, table=table, groups=groups, notes=notes,
                             seconds=time.perf_counter() - start)
        written = write_fleet_outputs(result, limits, fingerprint)
        if closing is not None:
            closing.result()
    finally:
        background.shutdown(wait=True)  # also on an error: no cluster outlives the call
        if environ is not None:
            restore_environ(environ)  # after the cluster: a worker restarted after a death sets them again
    return replace(result, written=written, seconds=time.perf_counter() - start)


def _log_bytes(task):
    """Bytes of a log on disk (a bag folder's files summed), 0 if unreadable: the order in which logs are run."""
    path = Path(task.path)
    try:
        if path.is_dir():
            return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
        return path.stat().st_size
    except OSError:
        return 0


def _memory_choice(out_of_core, memory_limit):
    """The part of a rerun's fingerprint that says how a log was read: in memory, out of core, or by its size.

    The two paths do not write the same files: characterization.json's
    ``processing`` block names the path and why (``mode``, ``reason``: "asked
    for" or the automatic choice), out of core adds its passes and the bounds of
    its two histogram medians, and the numbers agree to 1e-9, not bit for bit
    (tests/test_outofcore.py). So a rerun that asks for the other path, or for
    the automatic choice against another explicit budget, redoes the log. The
    budget is left out when the path is asked for (it then changes nothing),
    and when it is the default (a share of each worker's memory, which depends
    on the machine, not on the options).
    """
    budget = None if out_of_core is not None or memory_limit is None else float(memory_limit)
    return {"out_of_core": out_of_core, "memory_limit": budget}


def _fleet_before_manifests(folder):
    """Whether `folder` holds a fleet.csv of a gyrolab from before output manifests (its header is fleet.csv's)."""
    path = Path(folder) / "fleet.csv"
    if path.is_symlink() or not path.is_file():
        return False
    try:
        with open(path, encoding="utf-8") as f:
            header = f.readline().rstrip("\r\n")
    except (OSError, UnicodeDecodeError):
        return False
    return header.split(",")[:7] == list(COLUMNS[:7])


def check_fleet_folder(out, paths, names, *, plot=True):
    """Refuse, with one line and before any log runs, a fleet's output folder gyrolab may not write into.

    Refused: `out` a file, a log or inside one (a bag folder), the folder of
    a log or above it (the logs would mix with the fleet's files); a fleet
    file (:data:`gyrolab.fleet.FLEET_FILES`) in `out` that gyrolab did not
    write there; a log's folder ``out/<name>`` that is not a folder, or holds
    a ``run.json`` or an output that is not the one its manifest lists
    (edited, or put there by hand). Nothing is written.

    Parameters
    ----------
    out : Path
    paths : list of Path
        The logs.
    names : list of str
        Their folder names in `out`.
    plot : bool
        Whether each log's allan.png will be written.

    Raises
    ------
    OptionError
        `out` and the logs overlap (naming the parameter ``out``).
    gyrolab.outputs.OutputError
        Anything else above, naming the file.
    """
    real = out.resolve()
    for p in paths:
        if real == p.resolve() or (p.is_dir() and inside(out, p)):
            raise OptionError("out", f"{out}: the output folder is (inside) the log {p}; choose another {{@out}}")
        if p.resolve().parent == real:
            raise OptionError("out", f"{out}: is the folder of the log {p}; a fleet writes a folder per log and "
                                     "fleet.csv, .parquet, .html, which would mix with the logs: choose an {@out} "
                                     "outside the logs' folders")
        if inside(p, out):
            raise OptionError("out", f"{p}: the log lies inside the output folder {out}, where the fleet writes; "
                                     "choose an {@out} outside the logs' folders")
    check_output_folder(out, FLEET_FILES, inputs=paths, adopt=_fleet_before_manifests)
    for name, p in zip(names, paths):
        folder = out / name
        try:
            check_output_folder(folder, [RUN_FILE], inputs=[p])
            check_outputs(folder, plot=plot, inputs=[p])
        except OutputError as exc:
            raise OutputError(f"{exc} (the folder of the log {p})") from None


def _check_not_another_logs(task):
    """Refuse a log's folder whose run.json records another log (a fleet of other logs in the same OUT)."""
    try:
        record = json.loads((Path(task.out_dir) / RUN_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    recorded = (record.get("input") or {}).get("path") if isinstance(record, dict) else None
    # a log moved since (its old path gone) is the same log; another one still there is not
    if isinstance(recorded, str) and recorded != task.path and os.path.lexists(recorded):
        raise OutputError(
            f"{Path(task.out_dir) / RUN_FILE}: holds the run of another log, {recorded}, whose files are not "
            f"{task.path}'s; choose another output folder for this fleet, or remove that log's folder")


def _refusal_as_failure(task_function, task):
    """Run `task_function` on `task`; a refusal it raises (GyrolabError, OSError) is the log's failure, not a crash.

    A crash (any other exception, a worker's death) propagates, so that the
    fleet retries the log once; a refusal would only be said again.
    """
    try:
        return task_function(task)
    except (GyrolabError, OSError) as exc:
        names = task.parameter_names
        if isinstance(exc, NamesParameters) and names:
            message = one_line(exc.named(names))
        elif isinstance(exc, OSError) and exc.filename is not None:
            message = one_line(f"{exc.filename}: {exc.strerror or exc}; check the path and its permissions")
        else:
            message = one_line(exc)
        return LogResult(task.name, task.path, "error", message, None,
                         [error_row(task.name, task.path, message, None)])


def write_fleet_outputs(result, limits, fingerprint):
    """Write fleet.csv, fleet.parquet and fleet.html into ``result.out`` as one set; returns their paths.

    Through a :class:`gyrolab.outputs.OutputFolder` (the three files swapped
    in together, listed in the folder's manifest): a file of those names that
    gyrolab did not write there is refused (:class:`gyrolab.outputs.OutputError`),
    and a failure (a full disk) leaves the previous three and no temporary file.
    """
    out = result.out
    with OutputFolder(out, writer=f"gyrolab characterize (fleet) {__version__}", replace_all=False,
                      adopt=_fleet_before_manifests) as tx:
        result.table.to_csv(tx.path("fleet.csv"), index=False)
        result.table.to_parquet(tx.path("fleet.parquet"), index=False)
        tx.write_text("fleet.html", render_page(result, limits, fingerprint))
    return [out / name for name in FLEET_FILES]

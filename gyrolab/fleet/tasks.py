"""One log of a fleet: its task, what a worker does with it, and whether an earlier run still holds.

A :class:`LogTask` is everything a worker needs (small, picklable);
:func:`run_log` characterises the log as a single run would and records the
run in ``run.json`` (:data:`RUN_FILE`); :func:`up_to_date` finds a log whose
inputs and options have not changed since, so that a rerun skips it. Each
returns a :class:`LogResult` with the log's rows of fleet.csv (:func:`rows_of`).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

from .. import __version__
from .._lazy import lazy_import
from ..characterize import MEMORY_FRACTION, OUTPUT_FILES, characterize_path, write_outputs
from ..errors import GyrolabError
from ..io import file_sha256
from ..outputs import OutputFolder

# Deferred (gyrolab._lazy): only a worker running a log needs them.
distributed = lazy_import("distributed")
numba = lazy_import("numba")
pa = lazy_import("pyarrow")

__all__ = ["RUN_FILE", "LogResult", "LogTask", "error_row", "one_line", "rows_of", "run_log", "up_to_date",
           "worker_memory_budget"]

#: What each log's folder records about its run (input SHA-256, options, the rows).
RUN_FILE = "run.json"


@dataclass(frozen=True)
class LogTask:
    """Everything a worker needs to characterise one log (picklable, small).

    Attributes
    ----------
    name : str
        The log's folder name in OUT (:func:`gyrolab.fleet.log_names`).
    path : str
        The log, absolute (workers of a remote cluster see the same file system).
    out_dir : str
        Its output folder, absolute.
    read_options : dict
        Keyword arguments of :func:`gyrolab.io.read_imu_log`.
    options : dict
        Keyword arguments of :func:`gyrolab.characterize.characterize`.
    plot : bool
        Write allan.png.
    fingerprint : dict
        What a rerun must match to skip the log (see :func:`up_to_date`).
    parameter_names : dict, optional
        Parameter -> the caller's name for it, for error messages (the CLI's flags).
    threads : int, optional
        Threads of the task's compiled kernels (numba) and of its Parquet
        decoding (pyarrow): the cores of the worker's share, as a single run on
        them would use. None leaves the libraries' defaults, which in a Dask
        worker are all cores for numba but one for pyarrow (Dask sets
        ``OMP_NUM_THREADS=1`` in its workers, and pyarrow sizes its pool by it).
    out_of_core : bool or None
        As :func:`gyrolab.characterize.characterize_path` (None: chosen by the memory budget).
    memory_limit : float, optional
        Memory budget of the log [bytes]; None: :data:`gyrolab.characterize.MEMORY_FRACTION` of
        the worker's memory limit (Dask's), else of the memory available.
    """

    name: str
    path: str
    out_dir: str
    read_options: dict
    options: dict
    plot: bool
    fingerprint: dict
    parameter_names: dict | None = None
    threads: int | None = None
    out_of_core: bool | None = None
    memory_limit: float | None = None


@dataclass(frozen=True)
class LogResult:
    """What became of one log.

    Attributes
    ----------
    name, path : str
    status : {"ok", "error"}
    message : str
        One line: why it failed; empty when it did not.
    input_sha256 : str or None
    rows : list of dict
        Its rows of fleet.csv (:data:`gyrolab.fleet.COLUMNS`), one per sensor, axis and term.
    seconds : float
        Wall time of the task (0 when skipped). [s]
    skipped : bool
        Up to date from an earlier run (not recomputed).
    """

    name: str
    path: str
    status: str
    message: str
    input_sha256: str | None
    rows: list
    seconds: float = 0.0
    skipped: bool = False


def one_line(text):
    return " ".join(str(text).split())


def _message(exc, names):
    named = getattr(exc, "named", None)
    return one_line(named(names) if (names and callable(named)) else str(exc))


def _finite(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def rows_of(char, name, path):
    """The fleet.csv rows of one characterisation: one per sensor, axis and fitted term.

    ``value`` and ``uncertainty`` are in the sensor's reporting units (gyro:
    datasheet units, deg/sqrt(h), deg/h, ...; accelerometer: SI), exactly the
    numbers of characterization.json. ``upper_limit`` is the fit's upper limit of
    a term it did not resolve, where the estimator gives one (read with
    ``getattr``: estimators without it leave it empty).
    """
    rows = []
    for a in char.axes.values():
        for sym, term in a.fit.terms.items():
            value, unc, unit = a.term(sym)
            limit = _finite(getattr(term, "upper_limit", None))
            if limit is not None:
                limit = _finite(a.sensor.in_system(sym, limit)[0])
            rows.append({
                "log": name, "kind": "log", "group": "", "path": path, "sensor": a.sensor.key, "axis": a.axis,
                "term": sym, "term_name": a.sensor.names[sym], "value": value, "uncertainty": unc,
                "upper_limit": limit, "unit": unit, "status": "ok", "message": "",
                "input_sha256": char.log.sha256, "samples": char.samples, "sample_rate_hz": 1.0 / char.dt,
            })
    return rows


def error_row(name, path, message, sha):
    return {"log": name, "kind": "log", "group": "", "path": path, "status": "error", "message": message,
            "input_sha256": sha}


def _write_run_record(out, record, *, replace_all):
    """Write ``run.json`` through the folder's transaction (:class:`gyrolab.outputs.OutputFolder`).

    With `replace_all` (a failed log) the commit also removes the outputs of an
    earlier run, so that no stale file is taken for this run's, but only those
    the manifest lists as gyrolab's and unchanged: a user's file is never touched.
    """
    with OutputFolder(out, writer="gyrolab characterize (fleet)", replace_all=replace_all) as tx:
        tx.write_text(RUN_FILE, json.dumps(record, indent=2, allow_nan=False) + "\n")


def run_log(task):
    """Characterise one log as a single run would, write its outputs and ``run.json``; the fleet's task.

    A :class:`gyrolab.errors.GyrolabError` (bad input, an option that does not
    fit this log) or an :class:`OSError` is this log's failure: it comes back as
    a result with status ``"error"`` and its one-line message, and the folder
    keeps only ``run.json`` saying so (earlier outputs gyrolab wrote are removed, so that no
    stale file is taken for this run's). Anything else is a bug or a crash and
    propagates, so that the fleet retries the task once, alone, and then reports it.

    Parameters
    ----------
    task : LogTask

    Returns
    -------
    LogResult
    """
    start = time.perf_counter()
    out = Path(task.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if task.threads:
        numba.set_num_threads(max(1, min(task.threads, numba.config.NUMBA_NUM_THREADS)))
        pa.set_cpu_count(task.threads)
    sha, files = None, {}
    try:
        # in memory, or out of core when the log would not fit this worker's share of memory
        limit = task.memory_limit if task.memory_limit is not None else worker_memory_budget()
        char = characterize_path(task.path, read_options=task.read_options, out_of_core=task.out_of_core,
                                 memory_limit=limit, **task.options)
        sha, files = char.log.sha256, dict(char.log.files)
        write_outputs(char, out, plot=task.plot)
    except (GyrolabError, OSError) as exc:
        message = _message(exc, task.parameter_names)
        if sha is None:
            sha = _sha_or_none(task.path)
        record = {"status": "error", "message": message, "input": {"sha256": sha, "files": files},
                  "options": task.fingerprint}
        _write_run_record(out, record, replace_all=True)
        return LogResult(task.name, task.path, "error", message, sha, [error_row(task.name, task.path, message, sha)],
                         time.perf_counter() - start)
    rows = rows_of(char, task.name, task.path)
    seconds = time.perf_counter() - start
    record = {
        "status": "ok", "message": "", "gyrolab_version": __version__,
        "input": {"path": task.path, "sha256": sha, "files": files},
        "options": task.fingerprint, "outputs": [f for f in OUTPUT_FILES if (out / f).exists()],
        "seconds": seconds, "rows": rows,
    }
    _write_run_record(out, record, replace_all=False)
    return LogResult(task.name, task.path, "ok", "", sha, rows, seconds)


def _sha_or_none(path):
    """SHA-256 of a log that failed (for its row), None if it cannot be read."""
    try:
        return file_sha256(path) if Path(path).exists() else None
    except OSError:
        return None


def worker_memory_budget():
    """Memory one log may take on this Dask worker [bytes]: MEMORY_FRACTION of its memory limit, else None.

    None (not on a worker, or a worker without a limit) leaves the default of
    :func:`gyrolab.characterize.memory_plan`: a share of the memory available.
    """
    try:
        worker = distributed.get_worker()
    except (ImportError, ValueError):
        return None
    manager = getattr(worker, "memory_manager", None)
    limit = getattr(manager, "memory_limit", None) or getattr(worker, "memory_limit", None)
    if not limit:
        return None
    return MEMORY_FRACTION * limit / max(1, int(getattr(worker, "nthreads", 1) or 1))


def _current_sha(path, files):
    """SHA-256 of each file a log was read from, now; None if one is missing."""
    path = Path(path)
    if path.is_dir():
        return {"": file_sha256(path)}
    now = {}
    for name in files:
        p = path if name == path.name else path.parent / name
        if not p.is_file():
            return None
        now[name] = file_sha256(p)
    return now


def up_to_date(task):
    """The earlier result of `task`'s log if its outputs are complete and its inputs and options unchanged.

    Up to date means: ``run.json`` in the log's folder says it succeeded with
    the same options (:attr:`LogTask.fingerprint`: the checked options, the
    reading options, the plot flag, the memory choice and the gyrolab
    version), every output file it lists is there, and every file the log was
    read from (a raw log's meta file too; a bag folder's every file) has the
    SHA-256 it had.

    Returns
    -------
    LogResult or None
        The stored result (``skipped=True``), or None when the log must run.
    """
    out = Path(task.out_dir)
    try:
        record = json.loads((out / RUN_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("status") != "ok" or record.get("options") != task.fingerprint:
        return None
    outputs = record.get("outputs") or []
    if not outputs or not all((out / f).is_file() for f in outputs):
        return None
    stored = record.get("input") or {}
    files = stored.get("files") or {}
    try:
        now = _current_sha(task.path, files)
    except OSError:
        return None
    if now is None:
        return None
    if "" in now:
        if now[""] != stored.get("sha256"):
            return None
    elif now != files:
        return None
    rows = [dict(r, log=task.name, path=task.path) for r in record.get("rows") or []]
    return LogResult(task.name, task.path, "ok", "", stored.get("sha256"), rows, 0.0, skipped=True)

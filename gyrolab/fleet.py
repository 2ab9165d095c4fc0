"""Characterise a fleet of IMU logs on Dask: one task per log, a tidy table and an HTML comparison.

``gyrolab characterize LOG LOG ...`` (or a folder, or a glob) runs :func:`run_fleet`:

- every log is characterised by the library, as a single run would be
  (:func:`gyrolab.characterize.characterize_path`: in memory, or out of core
  when the log would not fit its worker's share of memory;
  :func:`gyrolab.characterize.write_outputs`), one Dask task per log
  (:func:`run_log`), into ``OUT/<log name>/``, with ``run.json`` recording the
  input's SHA-256 and the options; a rerun with the same options skips the logs
  whose inputs have not changed (:func:`up_to_date`);
- on an embedded local cluster (one single-threaded worker process per core,
  bound to 127.0.0.1, no dashboard) or on an existing cluster given by its
  scheduler's address; a log that fails, or whose worker dies, fails alone
  (retried once);
- ``OUT/fleet.csv`` and ``OUT/fleet.parquet`` (:data:`COLUMNS`: one row per
  log, sensor, axis and noise term; a failed log is one row with its message),
  and ``OUT/fleet.html``: the terms across units, each unit's deviation from the
  fleet median, units outside a spec (:func:`read_spec`) or far from the fleet
  (robust z-score, :data:`ROBUST_Z_LIMIT`) flagged, links to each log's outputs;
- replicate runs of one unit (:func:`assign_groups`) pooled by an
  inverse-variance weighted mean with a chi-square test of their agreement
  (:func:`pool_runs`).
"""

from __future__ import annotations

import csv
import glob
import html
import json
import logging
import math
import multiprocessing
import os
import re
import sys
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from urllib.parse import quote

import numpy as np
import yaml

from . import __version__
from ._lazy import lazy_import
from .characterize import (
    ACCEL,
    GYRO,
    MEMORY_FRACTION,
    OUTPUT_FILES,
    OptionError,
    atomic_write_text,
    characterize_path,
    check_options,
    write_outputs,
)
from .errors import GyrolabError, InputError
from ._validate import positive
from .io import ACCEL_UNITS, GYRO_UNITS, PARQUET_SUFFIXES, ROS_SUFFIXES, TEXT_SUFFIXES, TIME_UNITS, file_sha256
from .io.table import unit_option
from .io.rawlog import meta_path
from .outputs import OutputFolder
from .units import NAMES

# Deferred (gyrolab._lazy): the command line imports this module for every run (is_single_log), and a
# single log should not pay for Dask (about a second), numba, pandas or scipy.special.
dask = lazy_import("dask")
distributed = lazy_import("distributed")
numba = lazy_import("numba")
pd = lazy_import("pandas")
pa = lazy_import("pyarrow")
special = lazy_import("scipy.special")  # only when replicates are pooled

__all__ = [
    "COLUMNS",
    "FLEET_FILES",
    "ROBUST_Z_LIMIT",
    "AGREEMENT_P",
    "RUN_FILE",
    "START_METHOD",
    "FleetProgress",
    "FleetResult",
    "LogResult",
    "LogTask",
    "PooledEstimate",
    "assign_groups",
    "check_read_options",
    "find_logs",
    "is_single_log",
    "log_names",
    "pool_runs",
    "read_spec",
    "rows_of",
    "run_fleet",
    "run_log",
    "up_to_date",
    "write_fleet_outputs",
]

#: The columns of fleet.csv / fleet.parquet, in order.
COLUMNS = (
    "log", "kind", "group", "path", "sensor", "axis", "term", "term_name", "value", "uncertainty",
    "upper_limit", "unit", "status", "message", "input_sha256", "samples", "sample_rate_hz",
    "runs", "between_run_std", "chi2", "dof", "p_value", "fleet_median", "deviation", "robust_z", "flags",
)
#: The fleet's own files in OUT (no log may take these names).
FLEET_FILES = ("fleet.csv", "fleet.parquet", "fleet.html")
#: What each log's folder records about its run (input SHA-256, options, the rows).
RUN_FILE = "run.json"
#: A unit is "far from the fleet" when |0.6745 (x - median) / MAD| exceeds this (Iglewicz & Hoaglin 1993).
ROBUST_Z_LIMIT = 3.5
#: Fewest units for a robust z-score (a median and MAD of fewer say little).
MIN_UNITS_FOR_Z = 5
#: Replicate runs "agree within their uncertainties" when the chi-square test's p-value is at least this.
AGREEMENT_P = 0.05

#: How the embedded cluster starts its worker processes (see _embedded_cluster); "spawn" where there is no forkserver.
START_METHOD = "forkserver"

_GLOB_CHARS = re.compile(r"[*?\[]")
_SENSORS = {GYRO.key: GYRO, ACCEL.key: ACCEL}


# ---------------------------------------------------------------------------
# which logs, and their names


def _log_suffix(path):
    suffixes = [s.lower() for s in path.suffixes]
    last = suffixes[-1] if suffixes else ""
    if last == ".gz" and len(suffixes) >= 2:
        return suffixes[-2] in TEXT_SUFFIXES
    return last in TEXT_SUFFIXES or last in PARQUET_SUFFIXES or last in ROS_SUFFIXES


def _is_bag_folder(path):
    return path.is_dir() and (path / "metadata.yaml").is_file()


def _inside(path, folder):
    if folder is None:
        return False
    try:
        path.resolve().relative_to(folder.resolve())
    except ValueError:
        return False
    return True


def _logs_in_folder(folder, exclude):
    """The logs under `folder`: files with a log suffix and ROS 2 bag folders, sorted, recursively."""
    found = []
    for dirpath, dirnames, filenames in os.walk(folder):
        here = Path(dirpath)
        keep = []
        for d in sorted(dirnames):
            sub = here / d
            if d.startswith(".") or d.endswith(".gyrolab") or _inside(sub, exclude):
                continue  # hidden folders, single-run output folders and the fleet's own output
            if _is_bag_folder(sub):
                found.append(sub)
            else:
                keep.append(d)
        dirnames[:] = keep
        for name in sorted(filenames):
            p = here / name
            if name.startswith(".") or not _log_suffix(p):
                continue
            if name.endswith(".reference.csv") and meta_path(here / (name[:-len(".reference.csv")] + ".csv")).is_file():
                continue  # a raw log's reference file: the log is its <stem>.csv
            found.append(p)
    return sorted(found)


def is_single_log(specs):
    """Whether `specs` (the command line's LOG arguments) name one log: a file or a ROS 2 bag folder.

    One log is characterised as a single run (outputs straight into OUT); a
    folder of logs, a glob pattern or several arguments make a fleet. A single
    path that does not exist counts as one log (its reader says so).
    """
    if len(specs) != 1:
        return False
    p = Path(specs[0])
    if p.exists():
        return p.is_file() or _is_bag_folder(p)
    return not _GLOB_CHARS.search(str(specs[0]))


def find_logs(specs, *, exclude=None):
    """The logs that `specs` name: files, ROS 2 bag folders, folders of logs, glob patterns.

    Parameters
    ----------
    specs : sequence of str or Path
        Each a log file, a ROS 2 bag folder (holding ``metadata.yaml``), a
        folder (every log under it, recursively: files ending in a suffix
        :func:`gyrolab.io.detect_format` knows, and bag folders; hidden entries,
        ``*.gyrolab`` output folders and a raw log's ``.reference.csv`` are
        left out), or a glob pattern (``logs/*.parquet``, ``**`` recursive)
        that the shell did not expand.
    exclude : Path, optional
        A folder whose contents are never taken (the fleet's output folder).

    Returns
    -------
    list of Path
        In the order given (a folder's logs sorted), each once (by resolved path).

    Raises
    ------
    GyrolabError
        A path that does not exist, a pattern or folder that holds no log.
    """
    found = []
    for spec in specs:
        p = Path(spec)
        if p.exists():
            matches = [p]
        elif _GLOB_CHARS.search(str(spec)):
            matches = [Path(m) for m in sorted(glob.glob(str(spec), recursive=True))]
            if not matches:
                raise GyrolabError(f"{spec}: the pattern matches no file; check it (quote it to let gyrolab expand it)")
        else:
            raise GyrolabError(f"{spec}: no such file or folder; check the path")
        for m in matches:
            if m.is_dir() and not _is_bag_folder(m):
                logs = _logs_in_folder(m, exclude)
                if not logs and p.exists():
                    raise GyrolabError(
                        f"{m}: the folder holds no log (.csv, .tsv, .txt, .dat, .parquet, .bag, .db3, .mcap or a "
                        "ROS 2 bag folder); check the path"
                    )
                found.extend(logs)
            elif _log_suffix(m) or _is_bag_folder(m) or p.exists():
                found.append(m)  # named explicitly: its reader judges it
    seen, unique = set(), []
    for m in found:
        key = m.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(m)
    if not unique:
        raise GyrolabError(f"{' '.join(str(s) for s in specs)}: no log found; check the paths")
    return unique


def log_names(paths):
    """Distinct folder names for `paths`: the file name, with parent folders prepended where names collide.

    ``a/imu.csv`` and ``b/imu.csv`` become ``a--imu.csv`` and ``b--imu.csv``; a
    log named like one of the fleet's own files (:data:`FLEET_FILES`) is treated
    as colliding. A name depends only on the logs it collides with, so a rerun
    of the same fleet finds its folders again. Names are compared case-blind
    (for case-insensitive file systems).

    Parameters
    ----------
    paths : sequence of Path

    Returns
    -------
    list of str
    """
    parts = [Path(os.path.abspath(p)).parts[1:] for p in paths]  # without the root
    depth = [1] * len(paths)

    def name(i):
        return "--".join(parts[i][-depth[i]:])

    reserved = {f.lower() for f in FLEET_FILES}
    while True:
        names = [name(i) for i in range(len(paths))]
        counts = {}
        for n in names:
            counts[n.lower()] = counts.get(n.lower(), 0) + 1
        grow = [i for i, n in enumerate(names)
                if (counts[n.lower()] > 1 or n.lower() in reserved) and depth[i] < len(parts[i])]
        if not grow:
            break
        for i in grow:
            depth[i] += 1
    taken, out = set(), []
    for n in names:  # still equal after every parent was used: a numbered suffix, in order given
        unique, k = n, 2
        while unique.lower() in taken or unique.lower() in reserved:
            unique, k = f"{n}-{k}", k + 1
        taken.add(unique.lower())
        out.append(unique)
    return out


# ---------------------------------------------------------------------------
# one log: the task


@dataclass(frozen=True)
class LogTask:
    """Everything a worker needs to characterise one log (picklable, small).

    Attributes
    ----------
    name : str
        The log's folder name in OUT (:func:`log_names`).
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
        Its rows of fleet.csv (:data:`COLUMNS`), one per sensor, axis and term.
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


def _one_line(text):
    return " ".join(str(text).split())


def _message(exc, names):
    named = getattr(exc, "named", None)
    return _one_line(named(names) if (names and callable(named)) else str(exc))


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


def _error_row(name, path, message, sha):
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
        limit = task.memory_limit if task.memory_limit is not None else _worker_memory_budget()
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
        return LogResult(task.name, task.path, "error", message, sha, [_error_row(task.name, task.path, message, sha)],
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


def _worker_memory_budget():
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


#: Field delimiters a text table may be given (``--delimiter``), as gyrolab.io.table names them.
_DELIMITER_NAMES = (",", "tab", "\t", ";", "|", "whitespace", "space", " ")


def check_read_options(read_options):
    """Refuse the reading options that are wrong whatever the log (GyrolabError, one line), before any log runs.

    A value no log could take (an unknown unit, a rate or sensitivity that is
    not a positive number, a ``--columns`` list of no or more than three
    columns or naming one twice, a negative ``--skip-rows``, an unknown
    delimiter) is a usage error of the whole fleet, said once; what depends on
    the log (a column it does not have, an option that does not apply to its
    format) stays that log's failure.

    Parameters
    ----------
    read_options : dict
        Keyword arguments of :func:`gyrolab.io.read_imu_log`.

    Raises
    ------
    GyrolabError
        Naming the option by its command-line flag.
    """
    o = read_options
    for name, unit in (("sample_rate", "Hz"), ("sensitivity", "LSB/(deg/s)"), ("accel_sensitivity", "LSB/g")):
        if o.get(name) is not None:
            positive(o[name], _flag(name), unit)
    for name, units in (("units", GYRO_UNITS), ("accel_units", ACCEL_UNITS), ("time_unit", TIME_UNITS)):
        if o.get(name) is not None:
            unit_option(o[name], tuple(units), _flag(name))
    for name, most in (("columns", 3), ("accel_columns", 3)):
        value = o.get(name)
        if value is None:
            continue
        cols = [c.strip() for c in value.split(",") if c.strip()] if isinstance(value, str) else list(value)
        if name == "accel_columns" and [str(c).lower() for c in cols] == ["none"]:
            continue
        if not 1 <= len(cols) <= most:
            raise GyrolabError(f"{_flag(name)} takes 1 to {most} columns separated by commas, got {value!r}")
        if len(set(map(str, cols))) != len(cols):
            raise GyrolabError(f"{_flag(name)} names the same column twice: {value!r}")
    skip = o.get("skip_rows")
    if skip is not None and (isinstance(skip, bool) or not isinstance(skip, int) or skip < 0):
        raise GyrolabError(f"--skip-rows must be a whole number >= 0, got {skip!r}")
    delimiter = o.get("delimiter")
    if delimiter is not None and delimiter not in _DELIMITER_NAMES:
        raise GyrolabError(f"unknown --delimiter {delimiter!r}; choose one of ',', 'tab', ';', '|', 'whitespace'")


def _flag(name):
    return "--" + name.replace("_", "-")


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


# ---------------------------------------------------------------------------
# the cluster


def _failure(task, exc):
    """A LogResult for a task that Dask gave up on (the worker died twice, or an unexpected error)."""
    kind = type(exc).__name__
    if kind == "KilledWorker":
        message = ("its worker died on both attempts (out of memory, or a crash in a reader?); run it alone "
                   f"with 'gyrolab characterize {task.path}' to see why")
    else:
        message = f"unexpected {kind} (after one retry): {_one_line(exc)}; please report it with the log"
    return LogResult(task.name, task.path, "error", message, None, [_error_row(task.name, task.path, message, None)])


class FleetProgress:
    """A one-line progress bar of the fleet on a terminal: done, failed, remaining, time left.

    Parameters
    ----------
    enabled : bool
        Draw at all (the CLI: stderr is a terminal and neither --quiet nor --no-progress).
    stream : file, optional
        Default ``sys.stderr``.
    """

    width = 24

    def __init__(self, enabled, stream=None):
        self.enabled = bool(enabled)
        self.stream = stream or sys.stderr
        self.begin(0)

    def begin(self, total):
        """Start counting a fleet of `total` logs (:func:`run_fleet` calls it)."""
        self.total = total
        self.start = time.perf_counter()
        self.done = self.failed = self.skipped = self.computed = 0

    def update(self, result):
        """Count one finished log (a :class:`LogResult`) and redraw."""
        if result.status == "ok":
            self.done += 1
        else:
            self.failed += 1
        if result.skipped:
            self.skipped += 1
        else:
            self.computed += 1
        self.draw()

    def line(self):
        """The bar as text."""
        finished = self.done + self.failed
        remaining = self.total - finished
        elapsed = time.perf_counter() - self.start
        if remaining == 0:
            left = "done"
        elif self.computed:
            left = f"{_clock(elapsed / self.computed * remaining)} left"
        else:
            left = "time left unknown"
        filled = int(self.width * finished / max(self.total, 1))
        bar = "#" * filled + "." * (self.width - filled)
        skipped = f" ({self.skipped} up to date)" if self.skipped else ""
        return (f"gyrolab: fleet [{bar}] {self.done} done{skipped}, {self.failed} failed, {remaining} remaining, "
                f"{_clock(elapsed)} elapsed, {left}")

    def draw(self):
        if self.enabled:
            self.stream.write("\r" + self.line() + "\033[K")
            self.stream.flush()

    def close(self):
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def _clock(seconds):
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def _embedded_cluster(workers):
    """A local cluster of `workers` single-threaded worker processes on 127.0.0.1, no dashboard.

    Returns (cluster, client, environ). A Dask nanny sets variables in the
    calling process before it starts a worker (``distributed.nanny.pre-spawn-environ``,
    ``PYTHONHASHSEED``, ``__DASK_PARENT_PID``) and leaves them set; `environ`
    holds their values from before, and :func:`_restore_environ` puts them back
    when the fleet ends, so that what the process starts later (a notebook's
    subprocesses, say) does not inherit ``OMP_NUM_THREADS=1``.
    """
    # A worker that dies running a task makes the task suspicious; with no failure allowed, Dask gives
    # it up at once (KilledWorker) and _run_on retries it once, alone: "retried once". Read by the
    # scheduler when it is created, so set around the creation.
    # distributed is imported before the configuration is set: its import adds its defaults to Dask's
    # configuration, and a dask.config.set entered before that would remove them all on exit (every
    # later lookup of a distributed.* key then fails: KeyError 'distributed').
    local_cluster = distributed.LocalCluster
    keys = [*dask.config.get("distributed.nanny.pre-spawn-environ"), "PYTHONHASHSEED", "__DASK_PARENT_PID"]
    environ = {k: os.environ.get(k) for k in keys}
    config = {
        "distributed.scheduler.allowed-failures": 0,
        # Not Dask's MALLOC_TRIM_THRESHOLD_: glibc reads it once, when a process starts, and set at all it
        # also fixes the mmap threshold at 128 KiB, so that every array of a log is a fresh mapping whose
        # pages fault in one by one. A worker holds no data between logs (nothing for the trimming to
        # return); with it a log took 1.5-16 % longer (4.4x the minor page faults; 8 logs, 3 runs each).
        "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
        # Nor its statistical profiler: it samples a worker's task thread every 10 ms for the dashboard,
        # which the embedded cluster does not have; on the GMM fit (Python-heavy) it cost about 5 %
        # (0.041 vs 0.039 s per fit, two workers each way).
        "distributed.worker.profile.enabled": False,
    }
    fork_server = START_METHOD in multiprocessing.get_all_start_methods()
    if fork_server:
        # Worker processes forked from a server that has imported distributed, numpy and pandas once (Dask's
        # own preload; gyrolab adds FORKSERVER_PRELOAD), instead of each spawned afresh and importing them
        # itself: on 2 cores a fleet of 8 logs took 4.1-4.2 s instead of 4.7-5.7 s (4 runs each, interleaved,
        # other jobs loading the machine; its first log started 1.19-1.27 s after the call instead of
        # 1.28-1.53 s). Nothing of gyrolab is preloaded (a worker imports it, so a session that edits gyrolab
        # gets its edits), and nothing runs numba there (OpenMP's threads do not survive a fork: a forked
        # child of a process that ran a parallel kernel is terminated). A worker restarted after a death is spawned as before. The server lives as
        # long as this process and forks with the environment it started with: the workers are given this
        # call's environment (env below), so that a TMPDIR or NUMBA_NUM_THREADS set since reaches them.
        config["distributed.worker.multiprocessing-method"] = START_METHOD
    try:
        with dask.config.set(config):
            if fork_server:
                _start_forkserver()
            # No dashboard; the scheduler's small HTTP server (health, metrics) on a free port of 127.0.0.1
            # rather than 8787, which another cluster may hold.
            cluster = local_cluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                    dashboard_address=None, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                                    silence_logs=logging.ERROR, env=dict(os.environ))
    except BaseException:
        _restore_environ(environ)
        raise
    return cluster, distributed.Client(cluster), environ


#: Imported once by the fork server besides Dask's own preload, instead of by every worker at its first log:
#: the third-party modules a log needs (gyrolab itself is not preloaded: a session that edits it gets its
#: edits). Measured on 2 cores, a fleet of 16 logs in 3 fresh processes each way: a fresh worker's first
#: log 0.28-0.31 s longer than the others instead of 0.46-0.64 s, the fleet 3.25-3.64 s instead of 3.50-3.88 s.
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
            os.environ.setdefault(key, str(value))  # as the nanny does next, and _restore_environ undoes
    context = distributed.utils.get_mp_context()  # Dask's context; sets Dask's preload list, once
    context.set_forkserver_preload([*required_packages, *optional_packages, *FORKSERVER_PRELOAD])
    forkserver.ensure_running()


def _check_main_importable():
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


def _restore_environ(environ):
    """Put the calling process's environment variables back as `environ` has them (None: unset)."""
    for key, value in environ.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


def _run_on(client, tasks, on_result, task_function):
    """Run `tasks` on the cluster, at most one per worker thread at a time; {name: LogResult}.

    Submitting no more tasks than the cluster has threads keeps each worker to the
    task it runs, and the results waiting to be collected stay few. A task whose
    worker died, or that raised, is retried once, and alone: after the other
    logs, with nothing else in flight. Dask counts a worker's death against every
    task the worker holds, so a retry beside other logs could make an innocent
    log share a second death (seen in about 1 of 40 runs of the worker-death
    test); alone, a death implicates the log that caused it and no other.
    """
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
    running, in_flight = distributed.as_completed(first), len(first)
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
        distributed.wait(future)
        futures.pop(future)
        result = future.result() if future.status == "finished" else _failure(task, future.exception())
        future.release()
        results[task.name] = result
        on_result(result)
    return results


# ---------------------------------------------------------------------------
# replicates


@dataclass(frozen=True)
class PooledEstimate:
    """Replicate runs of one unit pooled into one estimate of a term.

    Attributes
    ----------
    value : float
        Inverse-variance weighted mean, sum(w_i x_i) / sum(w_i), w_i = 1/u_i^2.
    uncertainty : float
        Its standard uncertainty, 1 / sqrt(sum w_i).
    runs : int
        Runs pooled (those with a finite value and a positive uncertainty).
    between_run_std : float
        Sample standard deviation of the pooled runs' values (ddof 1; NaN for one run).
    chi2 : float
        sum w_i (x_i - value)^2: whether the runs agree within their stated
        uncertainties, chi-square with `dof` degrees of freedom if they do.
    dof : int
        runs - 1.
    p_value : float
        P(chi-square_dof >= chi2); NaN for one run.
    """

    value: float
    uncertainty: float
    runs: int
    between_run_std: float
    chi2: float
    dof: int
    p_value: float

    @property
    def consistent(self):
        """Whether the runs agree (p-value >= :data:`AGREEMENT_P`); None for one run."""
        return None if self.runs < 2 else bool(self.p_value >= AGREEMENT_P)


def pool_runs(values, uncertainties):
    """Pool replicate estimates of one term: inverse-variance weighted mean and chi-square test.

    Parameters
    ----------
    values, uncertainties : sequence of float
        Each run's estimate and its 1-sigma uncertainty (same unit). Runs with a
        missing or non-finite value, or without a positive finite uncertainty,
        are left out (they cannot be weighted).

    Returns
    -------
    PooledEstimate or None
        None when no run can be weighted.
    """
    x = np.asarray([np.nan if v is None else v for v in values], dtype=float)
    u = np.asarray([np.nan if v is None else v for v in uncertainties], dtype=float)
    keep = np.isfinite(x) & np.isfinite(u) & (u > 0)
    x, u = x[keep], u[keep]
    if x.size == 0:
        return None
    w = 1.0 / u**2
    mean = float(np.sum(w * x) / np.sum(w))
    unc = float(1.0 / np.sqrt(np.sum(w)))
    n = int(x.size)
    chi2 = float(np.sum(w * (x - mean) ** 2))
    dof = n - 1
    spread = float(np.std(x, ddof=1)) if n > 1 else math.nan
    p = float(special.chdtrc(dof, chi2)) if dof > 0 else math.nan  # P(chi-square_dof >= chi2)
    return PooledEstimate(mean, unc, n, spread, chi2, dof, p)


def _read_manifest(path):
    """``log,unit`` rows of a manifest CSV: {log: unit}."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", "check the manifest's path", file=path) from None
    reader = csv.reader(text.splitlines())
    header = next(reader, None)
    if header is None or [h.strip().lower() for h in header[:2]] != ["log", "unit"]:
        raise InputError("the first line must be the header 'log,unit'", "one row per log: its name or path, "
                         "then its unit", file=path, line=1)
    out = {}
    for line, row in enumerate(reader, start=2):
        if not row or not any(c.strip() for c in row):
            continue
        if len(row) < 2 or not row[0].strip() or not row[1].strip():
            raise InputError("needs a log and a unit", "write 'log,unit', e.g. 'imu_017.csv,unit17'", file=path,
                             line=line)
        out[row[0].strip()] = row[1].strip()
    return out


def assign_groups(names, paths, *, group_by=None, manifest=None):
    """The unit of each log, for pooling replicates; logs in no group stand alone.

    Parameters
    ----------
    names : sequence of str
        The logs' names (:func:`log_names`).
    paths : sequence of str or Path
        Their paths, as given.
    group_by : str, optional
        A regular expression searched (``re.search``) in each log's path as
        given (so it can match a folder or a file name): the unit is its first
        group if it has one, else the whole match. A log it does not match is in
        no group.
    manifest : str or Path, optional
        A CSV with the header ``log,unit``; ``log`` is a log's name, its file
        name or its path as given.

    Returns
    -------
    (dict, list of str)
        Name -> unit (or None), and notes (manifest rows that match no log).

    Raises
    ------
    GyrolabError
        Both given, or a bad regular expression.
    """
    if group_by is not None and manifest is not None:
        raise OptionError("group_by", "{@group_by} and {@manifest} both say which logs are one unit; give one of them")
    groups = {n: None for n in names}
    notes = []
    if group_by is not None:
        try:
            pattern = re.compile(group_by)
        except re.error as exc:
            raise OptionError("group_by", f"{{@group_by}} {group_by!r} is not a regular expression ({exc})") from None
        for n, p in zip(names, paths):
            m = pattern.search(Path(p).as_posix())
            if m:
                groups[n] = m.group(1) if pattern.groups and m.group(1) else m.group(0)
    elif manifest is not None:
        table = _read_manifest(manifest)
        used = set()
        for n, p in zip(names, paths):
            for key in (n, Path(p).name, str(p), Path(p).as_posix()):
                if key in table:
                    groups[n] = table[key]
                    used.add(key)
                    break
        unused = [k for k in table if k not in used]
        if unused:
            notes.append(f"manifest rows that match no log of this run: {', '.join(unused)}")
    return groups, notes


def _pooled_rows(rows, groups):
    """One row per unit, sensor, axis and term from its runs' rows (units with two or more runs)."""
    members = {}
    for n, g in groups.items():
        if g is not None:
            members.setdefault(g, []).append(n)
    out = []
    for g, logs in members.items():
        runs = [r for r in rows if r["log"] in logs and r["status"] == "ok"]
        keys = {}
        for r in runs:
            keys.setdefault((r["sensor"], r["axis"], r["term"]), []).append(r)
        for (sensor, axis, term), rs in keys.items():
            pooled = pool_runs([r["value"] for r in rs], [r["uncertainty"] for r in rs])
            base = {"log": g, "kind": "unit", "group": g, "path": "", "sensor": sensor, "axis": axis, "term": term,
                    "term_name": rs[0]["term_name"], "unit": rs[0]["unit"], "status": "ok",
                    "input_sha256": "", "runs": len(rs)}
            if pooled is None:
                out.append({**base, "message": f"none of the {len(rs)} runs has a value with an uncertainty"})
                continue
            left_out = len(rs) - pooled.runs
            message = f"pooled {pooled.runs} of {len(rs)} runs ({', '.join(sorted(r['log'] for r in rs))})"
            if left_out:
                message += f"; {left_out} without a value and uncertainty left out"
            if pooled.runs > 1:
                message += (f"; chi2 = {pooled.chi2:.3g} on {pooled.dof} dof, p = {pooled.p_value:.3g}: "
                            + ("the runs agree" if pooled.consistent else "the runs disagree")
                            + " within their stated uncertainties")
            out.append({**base, "value": pooled.value, "uncertainty": pooled.uncertainty, "message": message,
                        "runs": pooled.runs, "between_run_std": pooled.between_run_std, "chi2": pooled.chi2,
                        "dof": pooled.dof, "p_value": pooled.p_value})
    return out


# ---------------------------------------------------------------------------
# spec limits and the comparison across units


def read_spec(path):
    """Read a spec file: limits per sensor and noise term, in the units of fleet.csv.

    The file is YAML: a mapping of sensor (``gyro``, ``accel``) to a mapping of
    term symbol (``Q``, ``N``, ``B``, ``K``, ``R``) to either a number (the
    largest value allowed) or ``{min: ..., max: ...}`` (either or both)::

        gyro:
          N: 0.3             # deg/sqrt(h)
          B: {max: 10}       # deg/h
        accel:
          N: {max: 0.002}    # m/s/sqrt(s)

    Returns
    -------
    dict
        ``{(sensor, term): (min or None, max or None)}``.

    Raises
    ------
    InputError
        Naming the file and what is wrong.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", "check the spec file's path", file=path) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise InputError(f"is not valid YAML ({getattr(exc, 'problem', None) or exc})",
                         "see the README, Fleets, for the spec file's form", file=path,
                         line=None if mark is None else mark.line + 1) from None
    if not isinstance(data, dict) or not data:
        raise InputError("must map sensors (gyro, accel) to their limits", "e.g. 'gyro: {N: 0.3, B: {max: 10}}'",
                         file=path)
    limits = {}
    for sensor, terms in data.items():
        if sensor not in _SENSORS:
            raise InputError(f"unknown sensor {sensor!r}", f"use one of {', '.join(_SENSORS)}", file=path)
        if not isinstance(terms, dict):
            raise InputError(f"{sensor}: must map term symbols to limits", "e.g. 'N: 0.3' or 'B: {max: 10}'",
                             file=path)
        for term, limit in terms.items():
            if term not in NAMES:
                raise InputError(f"{sensor}: unknown term {term!r}", f"use one of {', '.join(NAMES)}", file=path)
            if isinstance(limit, dict):
                extra = set(limit) - {"min", "max"}
                if extra or not limit:
                    raise InputError(f"{sensor} {term}: a limit has 'min' and/or 'max', got {sorted(limit)}",
                                     "e.g. '{max: 10}'", file=path)
                lo, hi = limit.get("min"), limit.get("max")
            else:
                lo, hi = None, limit
            for what, v in (("min", lo), ("max", hi)):
                if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
                    raise InputError(f"{sensor} {term}: {what} must be a finite number, got {v!r}",
                                     "in the units of fleet.csv", file=path)
            if lo is not None and hi is not None and lo > hi:
                raise InputError(f"{sensor} {term}: min {lo} is above max {hi}", "swap them", file=path)
            limits[(sensor, term)] = (None if lo is None else float(lo), None if hi is None else float(hi))
    return limits


def _compare(frame, groups, spec):
    """Fill fleet_median, deviation, robust_z and flags of every ok row, in place.

    The fleet is its units: each group's pooled row, and each log in no group.
    Per sensor, axis and term: the median of the units' values, each row's
    deviation from it, and its robust z = 0.6745 (x - median) / MAD (with at least
    :data:`MIN_UNITS_FOR_Z` units and MAD > 0); flagged beyond
    :data:`ROBUST_Z_LIMIT`, and outside the spec's limits.
    """
    grouped = {n for n, g in groups.items() if g is not None}
    ok = frame["status"] == "ok"
    unit_level = ok & ((frame["kind"] == "unit") | ~frame["log"].isin(grouped))
    flags = [[] for _ in range(len(frame))]
    for key, idx in frame[ok].groupby(["sensor", "axis", "term"]).groups.items():
        values = frame.loc[idx, "value"].astype(float)
        fleet = frame.loc[idx[unit_level[idx].to_numpy()], "value"].astype(float).dropna()
        if fleet.empty:
            continue
        median = float(np.median(fleet))
        mad = float(np.median(np.abs(fleet - median)))
        frame.loc[idx, "fleet_median"] = median
        frame.loc[idx, "deviation"] = values - median
        if fleet.size >= MIN_UNITS_FOR_Z and mad > 0:
            z = 0.6745 * (values - median) / mad
            frame.loc[idx, "robust_z"] = z
            for i, zi in zip(idx, z):
                if math.isfinite(zi) and abs(zi) > ROBUST_Z_LIMIT:
                    flags[frame.index.get_loc(i)].append(f"far from the fleet (robust z {zi:+.1f})")
    if spec:
        for pos, (sensor, term, value, status) in enumerate(
                zip(frame["sensor"], frame["term"], frame["value"], frame["status"])):
            limit = spec.get((sensor, term))
            if status != "ok" or limit is None or value is None or not math.isfinite(float(value)):
                continue
            lo, hi = limit
            if hi is not None and value > hi:
                flags[pos].append(f"above spec max {hi:g}")
            if lo is not None and value < lo:
                flags[pos].append(f"below spec min {lo:g}")
    frame["flags"] = ["; ".join(f) for f in flags]


def _frame(rows):
    frame = pd.DataFrame([{c: r.get(c) for c in COLUMNS} for r in rows], columns=list(COLUMNS))
    for c in ("value", "uncertainty", "upper_limit", "sample_rate_hz", "between_run_std", "chi2", "p_value",
              "fleet_median", "deviation", "robust_z"):
        frame[c] = pd.to_numeric(frame[c], errors="coerce").astype("float64")
    for c in ("samples", "runs", "dof"):
        frame[c] = pd.array(frame[c].where(frame[c].notna(), None), dtype="Int64")
    for c in ("log", "kind", "group", "path", "sensor", "axis", "term", "term_name", "unit", "status", "message",
              "input_sha256", "flags"):
        frame[c] = frame[c].where(frame[c].notna(), "").astype(str)
    return frame


# ---------------------------------------------------------------------------
# the fleet


@dataclass(frozen=True, eq=False)
class FleetResult:
    """What :func:`run_fleet` did.

    Attributes
    ----------
    out : Path
    results : list of LogResult
        In the order of the logs.
    table : pandas.DataFrame
        fleet.csv's content (:data:`COLUMNS`).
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
              parameter_names=None, task=run_log, out_of_core=None, memory_limit=None):
    """Characterise many logs with the same options, on Dask, and compare them.

    Parameters
    ----------
    logs : sequence of str or Path
        Log files, ROS 2 bag folders, folders of logs, glob patterns
        (:func:`find_logs`).
    out : str or Path
        Output folder: ``OUT/<log name>/`` per log (:func:`log_names`), and
        :data:`FLEET_FILES`.
    read_options : dict, optional
        Keyword arguments of :func:`gyrolab.io.read_imu_log`, for every log.
    options : dict, optional
        Keyword arguments of :func:`gyrolab.characterize.characterize`, for
        every log; checked once, first.
    plot : bool
        Write each log's allan.png.
    force : bool
        Recompute logs that are up to date (:func:`up_to_date`).
    workers : int, optional
        Worker processes of the embedded local cluster (default: one per core).
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:port``, ``tls://...``
        with Dask's own security configuration) instead of the embedded cluster.
    client : distributed.Client, optional
        A client to use as it is (left open); instead of `workers`/`scheduler`.
    group_by, manifest : optional
        Replicate runs of one unit (:func:`assign_groups`).
    spec : str or Path, optional
        Spec limits (:func:`read_spec`).
    progress : FleetProgress, optional
        Updated as logs finish.
    parameter_names : dict, optional
        Parameter -> the caller's name for it in error messages.
    task : callable, optional
        What runs per log on a worker, given a :class:`LogTask` and returning a
        :class:`LogResult`: :func:`run_log` (a wrapper may add to it; the tests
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
        Before any log is run: a bad option, spec, manifest, pattern or path.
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
    if client is None and scheduler is None:
        _check_main_importable()
    paths = find_logs(logs, exclude=out)
    for p in paths:
        if out.resolve() == p.resolve() or (p.is_dir() and _inside(out, p)):
            raise GyrolabError(f"{out}: the output folder is (inside) the log {p}; choose another --out")
    names = log_names(paths)
    groups, notes = assign_groups(names, [str(p) for p in paths], group_by=group_by, manifest=manifest)
    out.mkdir(parents=True, exist_ok=True)

    # as run.json will hold it (JSON: tuples become lists), so that a rerun compares like with like
    fingerprint = json.loads(json.dumps({
        "gyrolab_version": __version__,
        "characterize": asdict(settings),
        "read": dict(sorted(read_options.items())),
        "plot": bool(plot),
        "memory": _memory_choice(out_of_core, memory_limit),
    }))
    embedded = client is None and scheduler is None
    n_workers = workers or os.cpu_count() or 1
    threads = max(1, (os.cpu_count() or 1) // n_workers) if embedded else None
    tasks = [LogTask(name=n, path=os.path.abspath(p), out_dir=os.path.abspath(out / n),
                     read_options=read_options, options=options, plot=plot, fingerprint=fingerprint,
                     parameter_names=parameter_names, threads=threads, out_of_core=out_of_core,
                     memory_limit=memory_limit) for n, p in zip(names, paths)]
    progress = progress or FleetProgress(enabled=False)
    progress.begin(len(tasks))
    results = {}
    todo = []
    cluster = own = environ = None
    # The embedded cluster starts (worker processes spawned, their imports: a second or so) in the background as
    # soon as one log is known to need running, while the resume checks of the others go on.
    background = ThreadPoolExecutor(max_workers=1, thread_name_prefix="gyrolab-cluster")
    starting = None

    def need(t, unchecked):
        nonlocal starting
        todo.append(t)
        if embedded and starting is None:
            starting = background.submit(_embedded_cluster, min(n_workers, len(todo) + unchecked))

    try:
        try:
            if force:
                for t in tasks:
                    need(t, 0)
            else:
                # Hashing is I/O and hashlib releases the GIL: a few threads check the logs side by side.
                with ThreadPoolExecutor(max_workers=min(8, len(tasks))) as pool:
                    for k, (t, r) in enumerate(zip(tasks, pool.map(up_to_date, tasks))):
                        if r is None:
                            need(t, len(tasks) - k - 1)
                        else:
                            results[t.name] = r
                            progress.update(r)
            progress.draw()
            # largest first: the logs that finish last are then short ones, not a long log started when the
            # other workers were about to run out of work (its wait would be the fleet's)
            todo.sort(key=_log_bytes, reverse=True)
            if todo:
                if client is not None:
                    results.update(_run_on(client, todo, progress.update, task))
                else:
                    if embedded:
                        cluster, own, environ = starting.result()
                        own.wait_for_workers(len(cluster.workers), timeout=60)  # every worker running first
                    else:
                        own = distributed.Client(scheduler)
                    results.update(_run_on(own, todo, progress.update, task))
        except BaseException:
            if starting is not None and cluster is None:
                try:
                    cluster, own, environ = starting.result()  # started meanwhile: stopped here
                except Exception:
                    pass
            _close(own, cluster)
            own = cluster = None
            raise
        finally:
            progress.close()  # the bar's line ends before anything else is said, also on an interrupt
        # the cluster stops (a few tenths of a second) while the fleet's tables are written
        closing = background.submit(_close, own, cluster) if own is not None else None
        ordered = [results[t.name] for t in tasks]
        rows = [dict(r, group=groups[res.name] or "") for res in ordered for r in res.rows]
        rows += _pooled_rows(rows, groups)
        table = _frame(rows)
        _compare(table, groups, limits)
        result = FleetResult(out=out, results=ordered, table=table, groups=groups, notes=notes,
                             seconds=time.perf_counter() - start)
        written = write_fleet_outputs(result, limits, fingerprint)
        if closing is not None:
            closing.result()
    finally:
        background.shutdown(wait=True)  # also on an error: no cluster outlives the call
        if environ is not None:
            _restore_environ(environ)  # after the cluster: a worker restarted after a death sets them again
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


def _close(client, cluster):
    """Close a client and the embedded cluster behind it (either may be None)."""
    try:
        if client is not None:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()


def write_fleet_outputs(result, limits, fingerprint):
    """Write fleet.csv, fleet.parquet and fleet.html into ``result.out``; returns their paths."""
    out = result.out
    written = []
    path = out / "fleet.csv"
    tmp = path.with_name(".fleet.csv.tmp")
    result.table.to_csv(tmp, index=False)
    os.replace(tmp, path)
    written.append(path)
    path = out / "fleet.parquet"
    tmp = path.with_name(".fleet.parquet.tmp")
    result.table.to_parquet(tmp, index=False)
    os.replace(tmp, path)
    written.append(path)
    path = out / "fleet.html"
    atomic_write_text(path, _html(result, limits, fingerprint))
    written.append(path)
    return written


# ---------------------------------------------------------------------------
# fleet.html


_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em; color: #222; max-width: 80em; }
table { border-collapse: collapse; font-size: 0.9em; margin: 0.5em 0 1.5em; }
th, td { border-bottom: 1px solid #ddd; padding: 0.2em 0.6em; text-align: right; }
th { background: #f4f4f4; } td.l, th.l { text-align: left; }
tr.flag td { background: #fdecea; } tr.unit td { font-weight: 600; } tr.run td.l:first-child { padding-left: 1.5em; }
.err { color: #b00020; } .note { color: #555; font-size: 0.9em; }
svg text { font-size: 10px; fill: #444; }
"""


def _fmt(v, digits=4):
    if v is None or (isinstance(v, float) and not math.isfinite(v)) or v is pd.NA:
        return ""
    return f"{v:.{digits}g}"


_LINK_LABELS = {"characterization.json": "json", "allan.csv": "csv", "allan.png": "plot", "kalibr_imu.yaml": "kalibr"}


def _links(out, name):
    base = quote(name)
    return " ".join(f'<a href="{base}/{quote(f)}">{_LINK_LABELS.get(f, html.escape(f))}</a>'
                    for f in OUTPUT_FILES if (out / name / f).is_file())


def _strip_svg(values, median, limit, flagged, labels, unit):
    """A strip plot of one term on one axis across the units: dots, the median, the spec limits."""
    width, height, pad = 560, 46, 24
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return ""
    edges = list(finite) + [median] + [v for v in (limit or (None, None)) if v is not None]
    lo, hi = min(edges), max(edges)
    if hi == lo:
        lo, hi = lo - 1.0 if lo == 0 else lo * 0.9, hi + 1.0 if hi == 0 else hi * 1.1
    span = hi - lo

    def x(v):
        return pad + (width - 2 * pad) * (v - lo) / span

    parts = [f'<svg width="{width}" height="{height}" role="img" aria-label="distribution across units">',
             f'<line x1="{pad}" x2="{width - pad}" y1="20" y2="20" stroke="#bbb"/>',
             f'<line x1="{x(median):.1f}" x2="{x(median):.1f}" y1="8" y2="32" stroke="#1f77b4" stroke-width="2">'
             f'<title>fleet median {median:.4g} {html.escape(unit)}</title></line>']
    for v in (limit or (None, None)):
        if v is not None:
            parts.append(f'<line x1="{x(v):.1f}" x2="{x(v):.1f}" y1="4" y2="36" stroke="#d62728" '
                         f'stroke-dasharray="3,2"><title>spec limit {v:g}</title></line>')
    for v, bad, label in zip(values, flagged, labels):
        if math.isfinite(v):
            colour = "#d62728" if bad else "#333"
            parts.append(f'<circle cx="{x(v):.1f}" cy="20" r="3.5" fill="{colour}" fill-opacity="0.6">'
                         f'<title>{html.escape(label)}: {v:.4g}</title></circle>')
    parts.append(f'<text x="{pad}" y="44">{lo:.3g}</text>'
                 f'<text x="{width - pad}" y="44" text-anchor="end">{hi:.3g} {html.escape(unit)}</text></svg>')
    return "".join(parts)


def _html(result, limits, fingerprint):
    t = result.table
    n_logs = len(result.results)
    failed = result.failed
    units = sorted({g for g in result.groups.values() if g is not None})
    singles = [n for n, g in result.groups.items() if g is None]
    e = html.escape
    out = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>gyrolab fleet</title>",
           f"<style>{_CSS}</style></head><body>",
           f"<h1>gyrolab fleet: {n_logs} log(s)</h1>",
           f"<p>{n_logs - len(failed)} characterised ({len(result.skipped)} up to date from an earlier run), "
           f"<span class='err'>{len(failed)} failed</span>; {len(units) + len(singles)} unit(s): "
           f"{len(units)} with replicate runs pooled, {len(singles)} single log(s). gyrolab {e(__version__)}, "
           f"options {e(json.dumps(fingerprint['characterize']))}.</p>",
           "<p class='note'>Values are the fitted noise terms (eq. 14) of each log's characterization.json: gyro in "
           "datasheet units, accelerometer in SI; uncertainties 1 sigma from the fit (optimistic: neighbouring "
           "Allan points are correlated). The fleet is its units (a pooled unit, or a log in no group); per "
           "sensor, axis and term, <em>deviation</em> is the value minus the fleet median, and a unit is "
           f"<em>far from the fleet</em> when its robust z = 0.6745 (x &minus; median) / MAD exceeds "
           f"{ROBUST_Z_LIMIT:g} in magnitude (Iglewicz &amp; Hoaglin), computed with at least "
           f"{MIN_UNITS_FOR_Z} units. Replicates are pooled by the inverse-variance weighted mean; they "
           f"<em>agree</em> when the chi-square test of their spread gives p &ge; {AGREEMENT_P:g}.</p>"]
    for note in result.notes:
        out.append(f"<p class='note'>note: {e(note)}</p>")
    if failed:
        out.append("<h2>Failed logs</h2><table><tr><th class='l'>log</th><th class='l'>message</th></tr>")
        for r in failed:
            out.append(f"<tr><td class='l'>{e(r.name)}</td><td class='l err'>{e(r.message)}</td></tr>")
        out.append("</table>")
    # plain records from here: filtering a DataFrame per unit would make the page quadratic in the fleet
    ok = [r for r in t.to_dict("records") if r["status"] == "ok"]
    flagged = [r for r in ok if r["flags"]]
    out.append(f"<h2>Flagged</h2><p>{len(flagged)} value(s) outside the spec or far from the fleet"
               + (" (no spec given)" if not limits else "") + ".</p>")
    if flagged:
        out.append("<table><tr><th class='l'>log / unit</th><th class='l'>sensor</th><th class='l'>axis</th>"
                   "<th class='l'>term</th><th>value</th><th class='l'>unit</th><th class='l'>flags</th></tr>")
        for r in flagged:
            out.append(f"<tr class='flag'><td class='l'>{e(r['log'])}</td><td class='l'>{e(r['sensor'])}</td>"
                       f"<td class='l'>{e(r['axis'])}</td><td class='l'>{e(r['term'])}</td><td>{_fmt(r['value'])}</td>"
                       f"<td class='l'>{e(r['unit'])}</td><td class='l'>{e(r['flags'])}</td></tr>")
        out.append("</table>")
    blocks = {}
    for r in ok:
        blocks.setdefault((r["sensor"], r["term"]), {}).setdefault(r["axis"], []).append(r)
    links = {}
    for (sensor, term), axes in blocks.items():
        first = next(iter(axes.values()))[0]
        out.append(f"<h2>{e(sensor)} {e(term)}: {e(first['term_name'].replace('_', ' '))} [{e(first['unit'])}]</h2>")
        limit = limits.get((sensor, term))
        if limit:
            out.append(f"<p class='note'>spec: min {_fmt(limit[0]) or '-'}, max {_fmt(limit[1]) or '-'}</p>")
        for axis, rows in axes.items():
            level = [r for r in rows if r["kind"] == "unit" or not r["group"]]
            median = [r["fleet_median"] for r in rows if math.isfinite(r["fleet_median"])]
            if median:
                out.append(f"<p>axis {e(axis)}</p>" + _strip_svg(
                    [r["value"] for r in level], median[0], limit, [bool(r["flags"]) for r in level],
                    [r["log"] for r in level], first["unit"]))
        out.append("<table><tr><th class='l'>log / unit</th><th class='l'>axis</th><th>value</th><th>&plusmn; 1&sigma;</th>"
                   "<th>upper limit</th><th>deviation</th><th>deviation [%]</th><th>robust z</th>"
                   "<th class='l'>flags</th><th class='l'>outputs / runs</th></tr>")
        for axis, rows in axes.items():
            # unit by unit: a log in no group, or a unit's pooled row followed by its runs
            by_unit = {}
            for r in rows:
                by_unit.setdefault(r["group"] or r["log"], []).append(r)
            for members in by_unit.values():
                members.sort(key=lambda r: r["kind"] != "unit")
                for r in members:
                    cls = ("unit" if r["kind"] == "unit" else ("run" if r["group"] else "")) + (
                        " flag" if r["flags"] else "")
                    dev_pct = (100.0 * r["deviation"] / r["fleet_median"]
                               if math.isfinite(r["deviation"]) and r["fleet_median"] else math.nan)
                    if r["kind"] == "unit":
                        what = e(r["message"])
                    else:
                        if r["log"] not in links:
                            links[r["log"]] = _links(result.out, r["log"])
                        what = links[r["log"]] + (f" <span class='note'>(unit {e(r['group'])})</span>"
                                                  if r["group"] else "")
                    out.append(
                        f"<tr class='{cls.strip()}'><td class='l'>{e(r['log'])}</td><td class='l'>{e(r['axis'])}</td>"
                        f"<td>{_fmt(r['value'])}</td><td>{_fmt(r['uncertainty'], 2)}</td>"
                        f"<td>{_fmt(r['upper_limit'])}</td><td>{_fmt(r['deviation'], 3)}</td><td>{_fmt(dev_pct, 3)}</td>"
                        f"<td>{_fmt(r['robust_z'], 2)}</td><td class='l'>{e(r['flags'])}</td><td class='l'>{what}</td></tr>")
        out.append("</table>")
    out.append("<p class='note'>Tables: <a href='fleet.csv'>fleet.csv</a>, <a href='fleet.parquet'>fleet.parquet</a> "
               "(one row per log, sensor, axis and term).</p></body></html>")
    return "\n".join(out) + "\n"

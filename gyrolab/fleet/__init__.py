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

One idea per module:

- :mod:`gyrolab.fleet.discovery`: which logs, and their folder names in OUT;
- :mod:`gyrolab.fleet.tasks`: one log's task, its run on a worker, ``run.json`` and the resume check;
- :mod:`gyrolab.fleet.cluster`: the embedded Dask cluster and running the tasks with one retry;
- :mod:`gyrolab.fleet.progress`: the progress bar;
- :mod:`gyrolab.fleet.replicates`: units of replicate runs and their pooled estimates;
- :mod:`gyrolab.fleet.limits`: spec limits and the comparison across units;
- :mod:`gyrolab.fleet.table`: fleet.csv's columns and types;
- :mod:`gyrolab.fleet.page`: fleet.html (drawn with :mod:`gyrolab.page`, the report's renderer);
- :mod:`gyrolab.fleet.run`: :func:`run_fleet`, from the options to the fleet's files (an output folder
  it may not write refused first, :func:`check_fleet_folder`).

Importing the package imports no Dask, numba, pandas or scipy.special (each is
deferred, :mod:`gyrolab._lazy`): the command line imports it for every run
(:func:`is_single_log`), and a single log does not need them.
"""

from __future__ import annotations

from .cluster import FORKSERVER_PRELOAD, START_METHOD
from .discovery import FLEET_FILES, assign_groups, find_logs, is_single_log, log_names
from .limits import MIN_UNITS_FOR_Z, ROBUST_Z_LIMIT, read_spec
from .progress import FleetProgress
from .replicates import AGREEMENT_P, PooledEstimate, pool_runs
from .run import FleetResult, check_fleet_folder, check_read_options, run_fleet, write_fleet_outputs
from .table import COLUMNS
from .tasks import RUN_FILE, LogResult, LogTask, rows_of, run_log, up_to_date

__all__ = [
    "COLUMNS",
    "FLEET_FILES",
    "ROBUST_Z_LIMIT",
    "MIN_UNITS_FOR_Z",
    "AGREEMENT_P",
    "RUN_FILE",
    "START_METHOD",
    "FORKSERVER_PRELOAD",
    "FleetProgress",
    "FleetResult",
    "LogResult",
    "LogTask",
    "PooledEstimate",
    "assign_groups",
    "check_fleet_folder",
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

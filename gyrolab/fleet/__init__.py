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

Importing the package imports none of its modules: each name is imported from its module at its first
use, so the command line, which asks every run's arguments :func:`is_single_log`, imports the discovery
alone, and a single log none of the fleet's machinery (Dask, asyncio, the cluster, the page). The modules
themselves defer Dask, numba, pandas and scipy.special (:mod:`gyrolab._lazy`).
"""

from __future__ import annotations

import importlib

#: Each name of the package, by the module that defines it: imported at its first use (PEP 562), so that the
#: command line's question whether its arguments are one log (:func:`is_single_log`) imports only the discovery.
_LAZY = {
    "AGREEMENT_P": "replicates",
    "COLUMNS": "table",
    "FLEET_FILES": "discovery",
    "FORKSERVER_PRELOAD": "cluster",
    "FleetProgress": "progress",
    "FleetResult": "run",
    "LogResult": "tasks",
    "LogTask": "tasks",
    "MIN_UNITS_FOR_Z": "limits",
    "PooledEstimate": "replicates",
    "ROBUST_Z_LIMIT": "limits",
    "RUN_FILE": "tasks",
    "START_METHOD": "cluster",
    "assign_groups": "discovery",
    "check_fleet_folder": "run",
    "check_read_options": "run",
    "find_logs": "discovery",
    "is_single_log": "discovery",
    "log_names": "discovery",
    "pool_runs": "replicates",
    "read_spec": "limits",
    "rows_of": "tasks",
    "run_fleet": "run",
    "run_log": "tasks",
    "up_to_date": "tasks",
    "write_fleet_outputs": "run",
}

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


def __getattr__(name):
    if name not in _LAZY:
        raise AttributeError(f"module 'gyrolab.fleet' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)

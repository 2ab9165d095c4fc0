"""Shared test helpers: seeded simulated logs written in the project's raw-log format."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from gyrolab.io.rawlog import make_meta, write_raw_log
from gyrolab.simulate import simulate_log


def _write_simulated(folder, name, true_rate, dt, *, bias, temperature, acceleration, noise, seed,
                     commanded=None):
    """Simulate a log (:func:`gyrolab.simulate.simulate_log`) and write it as ``folder/name.csv`` [+ meta, reference].

    Parameters
    ----------
    true_rate : array_like, shape (n, 3)
        True rate. [deg/s]
    dt : float
        Sample period. [s]
    bias, temperature, acceleration, noise, seed
        As for :func:`gyrolab.simulate.simulate_log` ([deg/s], [degC], [g]; `seed` its rng).
    commanded : array_like, shape (n,), optional
        A rate table's commanded rate, written as the log's reference. [deg/s]

    Returns
    -------
    Path
        The ``.csv`` file.
    """
    sim = simulate_log(np.asarray(true_rate, dtype=float), dt, bias=bias, temperature=temperature,
                       acceleration=acceleration, noise=noise, rng=seed)
    meta = make_meta(dt, description=name, provenance={"generator": "tests (simulated)", "seed": seed},
                     reference=commanded is not None)
    reference = None
    if commanded is not None:
        reference = pd.DataFrame({"t_us": sim.frame["t_us"], "commanded_rate_dps": commanded})
    write_raw_log(folder / name, sim.frame, meta, reference, read_only=False)
    return folder / f"{name}.csv"


@pytest.fixture(scope="session")
def write_simulated_log():
    """The function that writes a seeded simulated raw log (see :func:`_write_simulated`)."""
    return _write_simulated


@pytest.fixture(scope="module")
def client():
    """A Dask client on two worker threads in this process (a fleet's tests): fast to start, and run_log is the
    same function a worker process runs."""
    from distributed import Client, LocalCluster  # only the fleet's tests pay for Dask

    # no dashboard, and the scheduler's and workers' own HTTP servers (health, metrics) on free ports of
    # 127.0.0.1, not on every interface (8787 and others), which they take even with dashboard_address=None
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None,
                           scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}, worker_dashboard_address="127.0.0.1:0")
    c = Client(cluster)
    try:
        yield c
    finally:
        c.close()
        cluster.close()

"""The compiled kernels' sharing rules: threads, the covariance's table of contrasts, the noise ID's second pass."""

from __future__ import annotations

import allantools
import numba
import numpy as np
import pytest

from gyrolab import _gmm_kernels, _kernels, noise_models
from gyrolab.allan import NOISE_ID_MIN_POINTS


def test_threads_never_exceed_the_callers_setting():
    previous = numba.get_num_threads()
    try:
        numba.set_num_threads(1)  # a fleet worker's share
        assert _kernels.choose_threads(10**8) == 1
        with _kernels.parallel_threads(10**8):
            assert numba.get_num_threads() == 1
    finally:
        numba.set_num_threads(previous)


def test_idle_cores_count_other_processes_and_this_ones_work_not_its_spinning_pools(monkeypatch):
    import threading

    # a 4-core CPU set; 3 runnable tasks on the machine, 2 of them this process's threads (the caller and a
    # thread pool spin-waiting): one other process's task takes a core
    monkeypatch.setattr(_kernels.os, "sched_getaffinity", lambda pid: {0, 1, 2, 3})
    monkeypatch.setattr(_kernels, "_runnable", lambda: 3)
    monkeypatch.setattr(_kernels, "_running_threads", lambda: 2)
    assert _kernels.idle_cores() == 3
    entered, leave = threading.Event(), threading.Event()

    def at_work():  # another thread of this process at work, runnable or waiting for the GIL
        with _kernels.working():
            entered.set()
            leave.wait()

    worker = threading.Thread(target=at_work)
    worker.start()
    try:
        entered.wait()
        assert _kernels.idle_cores() == 2
        with _kernels.working():  # the caller's own work is not a load on itself
            assert _kernels.idle_cores() == 2
        monkeypatch.setattr(_kernels, "_runnable", lambda: None)  # no /proc: no other process counted
        assert _kernels.idle_cores() == 3
    finally:
        leave.set()
        worker.join()
    assert _kernels.idle_cores() == 4


def test_running_threads_sees_a_thread_that_computes():
    import hashlib
    import threading

    stop = threading.Event()
    data = bytes(1 << 22)

    def hash_until_stopped():  # hashlib releases the GIL: this thread stays runnable while the test reads /proc
        while not stop.is_set():
            hashlib.sha256(data).digest()

    worker = threading.Thread(target=hash_until_stopped, daemon=True)
    worker.start()
    try:
        seen = max(_kernels._running_threads() for _ in range(50))
    finally:
        stop.set()
        worker.join()
    assert seen >= 2  # the caller and the hashing thread


def _fresh(grid, components):
    """Eq. 2's pair sums from a fresh stack of the components' unit contrasts (no table reused)."""
    lm = any(kind in noise_models._LONG_MEMORY for kind, _, _ in components)
    _, w, offsets, _, _, (pa, pb) = grid.nodes(lm)
    stack = np.array([grid.unit_contrast(kind, tc, lm) for kind, _, tc in components])
    coefs = np.array([a for _, a, _ in components])
    sums = _gmm_kernels.pair_sums(w, offsets, stack, np.arange(len(components)), coefs)
    return 2.0 * sums / (grid.terms[pa] * grid.terms[pb]), (pa, pb)


def test_covariance_from_the_table_equals_a_fresh_stack_bit_for_bit():
    ms = np.unique(np.round(np.logspace(0, 4, 25)).astype(np.int64))
    grid = noise_models.CovarianceGrid(ms, 40_000, 0.01)
    models = [
        [("N", 1e-6, None), ("B", 1e-8, None), ("K", 1e-8, None)],
        [("Q", 1e-11, None), ("N", 1e-6, None), ("B", 2e-8, None), ("K", 1e-8, None)],
        [("N", 1e-6, None), ("K", 1e-8, None), ("GM", 5e-8, 31.0)],
        [("N", 1e-6, None), ("K", 1e-8, None), ("GM", 5e-8, 32.0)],
        [("K", 1e-8, None), ("N", 1e-6, None)],
        [("Q", 1e-11, None), ("N", 1e-6, None), ("B", 1e-8, None), ("K", 1e-8, None), ("GM", 5e-8, 3.0),
         ("LP", 1e-6, 0.05)],
    ]
    rng = np.random.default_rng(5)
    for model in [models[i] for i in rng.integers(len(models), size=30)]:  # rows replaced, reused, reordered
        expected, (pa, pb) = _fresh(grid, model)
        assert np.array_equal(grid.covariance(model)[pa, pb], expected), model


def _cumsum(y):
    S = np.empty(y.size + 1)
    _kernels.centred_cumsum(y, float(np.mean(y)), S)
    return S


def test_noise_id_second_pass_matches_allantools():
    # a doubly integrated white noise is redder than a rate random walk: d = 2 at every tau, the
    # sums of the second pass; allantools' autocorr_noise_id is the independent reference
    rng = np.random.default_rng(9)
    y = np.cumsum(np.cumsum(rng.standard_normal(3000)))
    ms = np.array([1, 2, 3, 5, 8, 13, 21, 34, 55, 89], dtype=np.int64)
    rho, d = _kernels.lag1_noise_id(_cumsum(y), ms, NOISE_ID_MIN_POINTS, 2)
    for m, r, dd in zip(ms, rho, d):
        _, _, ref_d, ref_rho = allantools.autocorr_noise_id(y, int(m), data_type="freq")
        assert dd == ref_d == 2
        # the same sums in one pass each: equal to ~1e-12 (cancellation in the detrend expansion), as in test_allan
        assert r == pytest.approx(ref_rho, abs=1e-9)

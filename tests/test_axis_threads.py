"""The axes of a record computed side by side (gyrolab._threads, gyrolab._kernels.Twin): the same outcome as one
after the other, bit for bit, whatever the number of threads; warnings kept per axis; the first failing axis
(in order) reported."""

import json
import threading
import time
import warnings
from functools import partial
from pathlib import Path

import numpy as np
import pytest

from gyrolab import _kernels, _threads
from gyrolab.characterize import characterize, pipeline, records
from gyrolab.allan import GyrolabWarning
from gyrolab.errors import InputError
from gyrolab.io import ImuLog
from gyrolab.timing import uniform_timing


def test_serial_and_parallel_twins_give_the_same_bits():
    # each twin adds the same blocks' partial sums in the same order: equal, not merely close
    rng = np.random.default_rng(3)
    y = rng.standard_normal(1 << 18) + np.cumsum(rng.standard_normal(1 << 18)) * 1e-3
    S = np.empty(y.size + 1)
    _kernels.centred_cumsum(y, float(np.mean(y)), S)
    ms = np.unique(np.round(np.logspace(0, np.log10(y.size / 4), 40)).astype(np.int64))
    count = S.shape[0] - 2 * ms
    assert np.array_equal(_kernels._overlapping_sums.parallel(S, ms, count),
                          _kernels._overlapping_sums.serial(S, ms, count))
    assert np.array_equal(_kernels._nonoverlapping_sums.parallel(S, ms), _kernels._nonoverlapping_sums.serial(S, ms))
    n = S.shape[0] - 1
    big_m = n // ms
    ok = big_m >= 30
    ks = np.flatnonzero(ok)
    item_k = np.repeat(ks, 1).astype(np.int64)
    j0 = np.full(ks.size, 3, dtype=np.int64)
    j1 = big_m[ks].astype(np.int64)
    par = _kernels._noise_id.parallel(S, ms, item_k, j0, j1, ok, 2)
    ser = _kernels._noise_id.serial(S, ms, item_k, j0, j1, ok, 2)
    assert np.array_equal(par[0], ser[0], equal_nan=True) and np.array_equal(par[1], ser[1])


def test_the_allan_kernels_called_in_parts_give_the_bits_of_one_call(monkeypatch):
    from gyrolab.allan import allan_deviation, deviation

    rng = np.random.default_rng(3)
    n = _kernels.PARALLEL_MIN_SAMPLES + 12_345  # long enough to be cut into parts
    y = rng.standard_normal(n) + 1e-3 * np.cumsum(rng.standard_normal(n))
    ms = deviation._cluster_sizes("log", n, 0.01, 10)
    parts = deviation._parts(ms, np.where(ms > _kernels.BLOCK, 2.0, 1.0), n, 3)
    assert len(parts) == 3 and np.array_equal(np.concatenate(parts), ms)
    for overlapping in (True, False):
        with monkeypatch.context() as m:  # cut in three, whatever the module's own choice
            m.setattr(deviation, "_SUM_PARTS", 3)
            cut = allan_deviation(y, 0.01, taus="log", overlapping=overlapping)
        with monkeypatch.context() as m:
            m.setattr(deviation, "_SUM_PARTS", 1)
            whole = allan_deviation(y, 0.01, taus="log", overlapping=overlapping)
        for name in ("deviation", "edf", "alpha", "ci_low", "ci_high"):
            assert np.array_equal(getattr(cut, name), getattr(whole, name)), name


def test_run_all_keeps_the_order_of_the_calls():
    def call(i, pause):
        time.sleep(pause)
        return i, threading.current_thread().name

    out = _threads.run_all([lambda i=i, p=p: call(i, p) for i, p in enumerate([0.05, 0.0, 0.02, 0.0])], 2)
    assert [i for i, _ in out] == [0, 1, 2, 3]
    assert len({name for _, name in out}) == 2  # two threads did the work


def test_run_all_raises_what_the_first_failing_call_raised():
    def fail(message, pause):
        time.sleep(pause)
        raise ValueError(message)

    # the second call fails first in time; the first call's error is the one reported
    calls = [lambda: fail("first", 0.05), lambda: fail("second", 0.0), lambda: 3]
    with pytest.raises(ValueError, match="first"):
        _threads.run_all(calls, 3)


def test_warnings_go_to_the_list_of_the_thread_that_raised_them():
    def noisy(label, notes):
        def compute():
            for k in range(3):
                warnings.warn(f"{label} {k}", GyrolabWarning)
                time.sleep(0.005)
            return label
        return _threads.noting_warnings(label, notes, compute)

    lists = [[], [], []]
    labels = ["x", "y", "z"]
    out = _threads.run_all([lambda i=i: noisy(labels[i], lists[i]) for i in range(3)], 3)
    assert out == labels
    for label, notes in zip(labels, lists):
        assert notes == [f"{label}: {label} {k}" for k in range(3)]


def _log(n=300_000, seed=5, accel=False):
    rng = np.random.default_rng(seed)
    gyro = {a: 0.01 * rng.standard_normal(n) + 1e-5 * np.cumsum(rng.standard_normal(n)) for a in "xyz"}
    gyro["y"][[1000, 50_000, 200_000]] += 2.0  # spikes: notes and outlier records on one axis
    gyro["z"] = np.full(n, 0.125)  # a dead axis: its note in its place
    acc = {}
    if accel:  # a second sensor: its axes share the threads with the gyro's; a bias step to split at
        acc = {a: 0.002 * rng.standard_normal(n) + 9.81 * (a == "z") for a in "xyz"}
        acc["x"][n // 3:] += 0.05
    return ImuLog(path=Path("threads.csv"), format="csv", sha256="", gyro=gyro, timing=uniform_timing(n, 100.0),
                  accel=acc)


def _as_json(char):
    return json.dumps(char.to_dict(), sort_keys=True, default=str)


@pytest.mark.parametrize("outliers, accel, steps", [("keep", False, "note"), ("exclude", False, "note"),
                                                    ("keep", True, "split")])
def test_characterize_in_threads_is_the_same_as_one_after_the_other(monkeypatch, outliers, accel, steps):
    # the threads given by the front end, not by the machine's idle cores, so that a one-core machine runs
    # the threaded path too; and the threads that worked on each set of calls counted
    log = _log(accel=accel)
    monkeypatch.setattr(pipeline._Whole, "axis_threads", staticmethod(lambda n: 1))
    one = characterize(log, outliers=outliers, steps=steps)
    assert not accel or any("split at" in note for note in one.notes)
    monkeypatch.setattr(pipeline._Whole, "axis_threads", staticmethod(lambda n: 3))
    ran_on = []  # per set of calls, the threads its calls ran on
    real = _threads.run_all

    def recorded(calls, threads):
        names = set()
        ran_on.append(names)

        def call_noting_thread(call):
            names.add(threading.current_thread().name)
            return call()

        return real([partial(call_noting_thread, call) for call in calls], threads)

    monkeypatch.setattr(pipeline, "run_all", recorded)
    many = characterize(log, outliers=outliers, steps=steps)
    # both sets of calls ran in the worker threads (run_all's one-thread path would run them on the main thread)
    assert len(ran_on) == 2 and all(names and "MainThread" not in names for names in ran_on)
    assert _as_json(many) == _as_json(one)
    assert many.notes == one.notes and any("spike" in note for note in one.notes)


def test_an_axis_that_fails_is_reported_as_without_threads(monkeypatch):
    # y fails at once, x later: x's error is the one reported (it is the first axis), as one after the other
    from gyrolab.errors import GyrolabError

    log = _log()
    log.gyro["z"] = log.gyro["y"] * 0.5
    first = {log.gyro["x"][0]: "x", log.gyro["y"][0]: "y"}
    real = records.ArrayAxis.allan

    def allan(self, *args):
        name = first.get(self.x[0])
        if name == "x":
            time.sleep(0.2)
        if name:
            raise GyrolabError(f"{name} broke")
        return real(self, *args)

    monkeypatch.setattr(records.ArrayAxis, "allan", allan)
    errors = []
    for cores in (1, 3):
        monkeypatch.setattr(pipeline._Whole, "axis_threads", staticmethod(lambda n, cores=cores: cores))
        with pytest.raises(InputError) as exc:
            characterize(log)
        errors.append(str(exc.value))
    assert errors[0] == errors[1] and "gyro x: x broke" in errors[0]


def test_ignoring_a_category_in_one_thread_keeps_the_others_warnings():
    # catch_warnings with an "ignore" filter in one thread would drop the other thread's GyrolabWarnings
    def quiet():
        return _threads.ignoring_warnings(GyrolabWarning, lambda: [warnings.warn("dropped", GyrolabWarning),
                                                                   time.sleep(0.05)])

    def loud(notes):
        def compute():
            time.sleep(0.01)
            warnings.warn("kept", GyrolabWarning)
        return _threads.noting_warnings("y", notes, compute)

    notes = []
    _threads.run_all([quiet, lambda: loud(notes)], 2)
    assert notes == ["y: kept"]
    with pytest.warns(RuntimeWarning, match="raised again"):  # another category passes through
        _threads.ignoring_warnings(GyrolabWarning, lambda: warnings.warn("raised again", RuntimeWarning))


def test_no_module_an_axis_runs_enters_catch_warnings():
    # the rule of gyrolab._threads: catch_warnings swaps module-wide state, which the other axes' threads share
    root = Path(_threads.__file__).parent
    axis_code = ["spikes.py", "steps.py", "_medians.py", "gmm.py", "gmm_results.py", "noise_models.py", "lines.py",
                 "tuning.py", "kalibr.py", "streaming.py", "timing.py", "units.py", "_kernels.py", "_gmm_kernels.py",
                 "_minimize.py", "_lines_kernels.py"]
    files = [root / f for f in axis_code] + sorted((root / "allan").glob("*.py")) + sorted(
        (root / "characterize").glob("*.py"))
    offenders = [f.name for f in files if f.exists() and "catch_warnings" in f.read_text(encoding="utf-8")]
    assert offenders == []


def test_mean_std_is_numpys_bit_for_bit():
    # numpy is the reference: the kernel repeats its pairwise summation, so equal, not close; every branch
    # of it (under 8 terms, up to 128, the halves above) and offsets far from zero (the mean's rounding)
    rng = np.random.default_rng(11)
    sizes = [1, 2, 7, 8, 9, 15, 16, 127, 128, 129, 1000, 4097, 65_537, 1_000_003]
    for n in sizes:
        for scale, offset in ((1.0, 0.0), (1e-3, 250.0), (1e3, -3.5)):
            x = rng.standard_normal(n) * scale + offset
            mean, std = _kernels.mean_std(x)
            assert mean == float(np.mean(x)) and std == float(np.std(x)), (n, scale, offset)
    view = rng.standard_normal(1001)[::2]  # not contiguous: numpy's own
    assert _kernels.mean_std(view) == (float(np.mean(view)), float(np.std(view)))

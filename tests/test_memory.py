"""What the analysis of a log read whole holds in memory: its Allan pass turns an axis the analysis owns into
the cumulative sum in place (allan_deviation's overwrite), and never touches an array it was handed."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gyrolab.allan import allan_deviation
from gyrolab.characterize import characterize, characterize_path
from gyrolab.cli import main
from gyrolab.io import read_imu_log


def _record(n, seed=4):
    rng = np.random.default_rng(seed)
    return 0.3 + rng.standard_normal(n) + 1e-3 * np.cumsum(rng.standard_normal(n))


@pytest.mark.parametrize("n", [500, 300_000])  # below and above the length from which the kernels go parallel
def test_overwrite_gives_the_same_bits_and_uses_the_room_before_the_rate(n):
    y = _record(n)
    buf = np.empty(n + 1)
    buf[0] = 7.0
    rate = buf[1:]
    rate[:] = y
    want = allan_deviation(y, 0.01, taus="log")
    got = allan_deviation(rate, 0.01, taus="log", overwrite=True)
    for name in ("tau", "deviation", "ci_low", "ci_high", "edf", "alpha"):
        assert np.array_equal(getattr(got, name), getattr(want, name)), name
    # the buffer now holds S = cumsum(y - mean) with S[0] = 0: the rate's values are gone, as documented
    assert buf[0] == 0.0 and np.allclose(buf[1:], np.cumsum(y - y.mean()), rtol=0, atol=1e-9 * n)


def test_overwrite_leaves_an_array_without_room_as_it_was():
    y = _record(2000)
    strided = np.empty(2 * y.size + 1)[1::2]  # an element before it, but not contiguous
    strided[:] = y
    for rate in (y.copy(), y.astype(np.float32), strided):
        before = rate.copy()
        allan_deviation(rate, 0.01, taus="log", overwrite=True)
        assert np.array_equal(rate, before)
    read_only = np.empty(2001)[1:]
    read_only[:] = y
    read_only.flags.writeable = False
    allan_deviation(read_only, 0.01, overwrite=True)
    assert np.array_equal(read_only, y)


@pytest.fixture(scope="module")
def parquet_log(tmp_path_factory):
    log = tmp_path_factory.mktemp("mem") / "sim.parquet"
    assert main(["simulate", str(log), "--samples", "200000", "--sample-rate", "100", "--arw", "0.5",
                 "--bias-instability", "10", "--rrw", "50", "--accel-noise-density", "0.002", "--seed", "11",
                 "-q"]) == 0
    return log


def test_the_reader_leaves_room_before_each_rate_axis(parquet_log, tmp_path):
    text_log = tmp_path / "sim.csv"  # a table with no count of its rows: its blocks joined
    assert main(["simulate", str(text_log), "--samples", "3000", "--accel-noise-density", "0.002", "-q"]) == 0
    for path in (parquet_log, text_log):
        log = read_imu_log(path)
        for x in list(log.gyro.values()) + list(log.accel.values()):
            assert x.base is not None and x.base.size == x.size + 1 and x.ctypes.data == x.base.ctypes.data + 8


def test_a_log_read_by_characterize_path_gives_what_a_users_log_gives_and_a_users_log_is_untouched(
        parquet_log, monkeypatch):
    from gyrolab import _kernels

    in_place = []
    kernel = _kernels.centred_cumsum_in_place
    monkeypatch.setattr(_kernels, "centred_cumsum_in_place", lambda *a: in_place.append(1) or kernel(*a))
    log = read_imu_log(parquet_log)
    kept = {(k, a): x.copy() for k, d in (("gyro", log.gyro), ("accel", log.accel)) for a, x in d.items()}
    theirs = characterize(log).to_dict()
    assert all(np.array_equal(x, (log.gyro if k == "gyro" else log.accel)[a]) for (k, a), x in kept.items())
    assert not in_place
    ours = characterize_path(parquet_log).to_dict()  # its own log: overwritten by the Allan passes
    assert len(in_place) == len(kept) == 6
    for d in (theirs, ours):
        d.pop("processing")
    assert json.dumps(ours, sort_keys=True, default=str) == json.dumps(theirs, sort_keys=True, default=str)


def test_spikes_replaced_in_an_own_log_give_what_a_users_log_gives(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    rng = np.random.default_rng(8)
    n = 150_000
    columns = {name: 0.01 * rng.standard_normal(n) for name in ("gx", "gy", "gz")}
    for x in columns.values():
        x[rng.choice(n, 20, replace=False)] += 5.0  # spikes of 500 sigma
    path = tmp_path / "spiky.parquet"
    pq.write_table(pa.table(columns), path)
    read = {"columns": ["gx", "gy", "gz"], "units": "deg/s", "sample_rate": 100.0}
    theirs = characterize(read_imu_log(path, **read), outliers="exclude").to_dict()
    ours = characterize_path(path, read_options=read, outliers="exclude").to_dict()
    assert sum(a["count"] for a in theirs["outliers"]["gyro"].values()) >= 60
    assert all(a["replaced"] for a in theirs["outliers"]["gyro"].values())
    for d in (theirs, ours):
        d.pop("processing")
    assert json.dumps(ours, sort_keys=True, default=str) == json.dumps(theirs, sort_keys=True, default=str)

"""gyrolab.io.iter_imu_chunks: a log read in blocks equals read_imu_log's arrays exactly, for every format.

The reference is ``read_imu_log`` (which test_io checks against independent
writers); the blocks are small (a few to a few hundred samples) so that many of
them, and the carry-over of the first time stamp across them, are exercised.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from gyrolab.errors import GyrolabError, InputError
from gyrolab.io import iter_imu_chunks, read_imu_log, write_imu_bag
from gyrolab.units import STANDARD_GRAVITY

SEED = 20261216


def _rates(n, seed=SEED):
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, 0.05, (n, 3)) + np.array([-3.3, 1.1, -0.5])


def _assert_chunks_equal_whole(path, chunk_samples, **options):
    whole = read_imu_log(path, **options)
    chunks = list(iter_imu_chunks(path, chunk_samples=chunk_samples, **options))
    assert len(chunks) == -(-whole.n_samples // chunk_samples)  # all blocks full but the last
    assert [c.start for c in chunks] == list(range(0, whole.n_samples, chunk_samples))
    for axis, values in whole.gyro.items():
        np.testing.assert_array_equal(np.concatenate([c.gyro[axis] for c in chunks]), values)
    assert set(chunks[0].accel) == set(whole.accel)
    for axis, values in whole.accel.items():
        np.testing.assert_array_equal(np.concatenate([c.accel[axis] for c in chunks]), values)
    if whole.timestamps is None:
        assert all(c.time is None for c in chunks)
    else:
        np.testing.assert_array_equal(np.concatenate([c.time for c in chunks]), whole.timestamps)
    return whole, chunks


def test_csv_with_integer_ns_epoch_stamps_units_in_header_and_preamble(tmp_path):
    n = 1003
    g = np.radians(_rates(n))
    a = np.tile([9.7, 0.1, -0.2], (n, 1)) + 0.01 * np.random.default_rng(1).standard_normal((n, 3))
    t_ns = 1403636579758555392 + np.arange(n, dtype=np.int64) * 5_000_000
    header = "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1]," \
             "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"
    rows = [f"{t_ns[i]}," + ",".join(repr(float(v)) for v in np.r_[g[i], a[i]]) for i in range(n)]
    path = tmp_path / "data.csv"
    path.write_text("# logger v2\nrate: 200\n" + header + "\n" + "\n".join(rows) + "\n")
    whole, _ = _assert_chunks_equal_whole(path, 64)
    assert whole.inferred["time_unit"] == "ns"


@pytest.mark.parametrize("suffix", [".csv", ".tsv.gz"])
def test_csv_with_float_seconds_and_counts(tmp_path, suffix):
    n = 777
    counts = np.round(_rates(n) * 131.0)
    t = 12.5 + np.arange(n) * 0.01
    frame = pd.DataFrame({"time_s": t, "gx": counts[:, 0], "gy": counts[:, 1], "gz": counts[:, 2]})
    path = tmp_path / f"log{suffix}"
    frame.to_csv(path, sep="\t" if "tsv" in suffix else ",", index=False)
    _assert_chunks_equal_whole(path, 100, units="counts", sensitivity=131.0)


def test_csv_without_time_at_a_stated_rate(tmp_path):
    g = _rates(300)
    path = tmp_path / "rates.csv"
    pd.DataFrame({"gyro_x [deg/s]": g[:, 0]}).to_csv(path, index=False)
    _assert_chunks_equal_whole(path, 7, sample_rate=100.0)


def test_parquet_float32_by_batches_with_timestamp_and_int_stamps(tmp_path):
    n = 5000
    g = _rates(n).astype(np.float32)
    stamps = pd.date_range("2024-01-01", periods=n, freq="10ms").as_unit("ns")
    table = pa.table({
        "time": pa.array(stamps.to_numpy(), type=pa.timestamp("ns")),
        "t_us": np.arange(n, dtype=np.int64) * 10_000 + 10**15,
        "gx [rad/s]": g[:, 0], "gy [rad/s]": g[:, 1], "gz [rad/s]": g[:, 2],
        "note": ["x"] * n,
    })
    path = tmp_path / "log.parquet"
    pq.write_table(table, path, row_group_size=1500)  # batches cross row groups
    _assert_chunks_equal_whole(path, 333, time_column="time")
    _assert_chunks_equal_whole(path, 1024, time_column="t_us")


@pytest.mark.parametrize("name", ["imu.bag", "imu.mcap", "bag_sqlite"])
def test_ros_bags_message_by_message(tmp_path, name):
    n = 260
    t = np.arange(n) * 0.005
    a = np.tile([0.0, 0.0, STANDARD_GRAVITY], (n, 1))
    path = write_imu_bag(tmp_path / name, t, _rates(n), a)
    _assert_chunks_equal_whole(path, 50)
    _assert_chunks_equal_whole(path, 50, time_column="receive")


def test_bad_cells_are_named_in_the_block_that_holds_them(tmp_path):
    g = _rates(500)
    lines = ["t [s],gx [deg/s]"] + [f"{0.01 * i!r},{float(g[i, 0])!r}" for i in range(500)]
    lines[1 + 321] = "3.21,nan"
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    blocks = iter_imu_chunks(path, chunk_samples=100)
    for _ in range(3):  # the first three blocks are fine
        next(blocks)
    with pytest.raises(InputError, match=r"line 323, column gx \[deg/s\]: is 'nan'"):
        next(blocks)


def test_options_are_checked_as_read_imu_log_checks_them(tmp_path):
    path = write_imu_bag(tmp_path / "imu.bag", np.arange(10) * 0.01, _rates(10))
    with pytest.raises(GyrolabError, match="option units does not apply"):
        iter_imu_chunks(path, units="deg/s")
    with pytest.raises(GyrolabError, match="chunk_samples must be an integer >= 2"):
        iter_imu_chunks(path, chunk_samples=1)

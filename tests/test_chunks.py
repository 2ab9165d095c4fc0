"""gyrolab.io.iter_imu_chunks: a log read in blocks equals read_imu_log's arrays exactly, for every format.

The reference is ``read_imu_log`` (which test_io checks against independent
writers); the blocks are small (a few to a few hundred samples) so that many of
them, and the carry-over of the first time stamp across them, are exercised.
"""

from __future__ import annotations

import collections
import gzip
import hashlib
import os
import re
import sys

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
        "t_s": 1.7e9 + np.arange(n) * 0.01,  # float epoch seconds: differenced in float64, as the whole read does
        "gx [rad/s]": g[:, 0], "gy [rad/s]": g[:, 1], "gz [rad/s]": g[:, 2],
        "note": ["x"] * n,
    })
    path = tmp_path / "log.parquet"
    pq.write_table(table, path, row_group_size=1500)  # batches cross row groups
    _assert_chunks_equal_whole(path, 333, time_column="time")
    _assert_chunks_equal_whole(path, 1024, time_column="t_us")
    whole, _ = _assert_chunks_equal_whole(path, 700, time_column="t_s")
    t_s = table.column("t_s").to_numpy()
    np.testing.assert_array_equal(whole.timestamps, t_s - t_s[0])  # relative_time's rule, the one reference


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


# ---------------------------------------------------------------------------
# one reader: every read fault refused alike in blocks and whole, and the same bytes hashed (issue 22 item 4)

_HEADER = "t [s],gx [deg/s],gy [deg/s],gz [deg/s]\n"


def _rows(n=3000):
    g = _rates(n).tolist()
    return [f"{0.01 * i!r},{g[i][0]!r},{g[i][1]!r},{g[i][2]!r}" for i in range(n)]


def _text(rows):
    return (_HEADER + "\n".join(rows) + "\n").encode()


def _edited(k, edit):
    rows = _rows()
    rows[k] = edit(rows[k])
    return _text(rows)


def _gz_cut(data):
    packed = gzip.compress(data)
    return packed[: len(packed) * 2 // 3]


def _gz_crc(data):
    packed = bytearray(gzip.compress(data))
    packed[-8] ^= 0xFF  # the CRC-32 of the trailer: the data decompress, the check fails
    return bytes(packed)


def _parquet(path, **columns):
    n = 3000
    table = {"t [s]": np.arange(n) * 0.01, "gx [deg/s]": _rates(n)[:, 0], **columns}
    pq.write_table(pa.table(table), path, row_group_size=1000)
    return path


def _corrupt_page(path):
    _parquet(path)
    data = bytearray(path.read_bytes())
    for k in range(len(data) // 3, len(data) // 3 + 2000):  # inside the column chunks, not the footer
        data[k] ^= 0x5A
    path.write_bytes(bytes(data))
    return path


# (file name, its bytes or a writer, read options, the message expected: file, line, column and what)
FAULTS = {
    "truncated gz": ("log.csv.gz", lambda: _gz_cut(_text(_rows())), {},
                     r"log\.csv\.gz: ends before its end-of-stream marker"),
    "CRC-damaged gz": ("log.csv.gz", lambda: _gz_crc(_text(_rows())), {},
                       r"log\.csv\.gz: is a damaged gzip file \(CRC check failed"),
    "bad cell mid-file": ("log.csv", lambda: _edited(2500, lambda r: r.rsplit(",", 1)[0] + ",oops"), {},
                          r"log\.csv, line 2502, column gz \[deg/s\]: is not a number: 'oops'"),
    "NaN cell mid-file": ("log.csv", lambda: _edited(2500, lambda r: r.rsplit(",", 1)[0] + ",nan"), {},
                          r"log\.csv, line 2502, column gz \[deg/s\]: is 'nan'"),
    "row with a field too many": ("log.csv", lambda: _edited(2600, lambda r: r + ",0.5"), {},
                                  r"log\.csv, line 2602: has 5 fields where the header has 4"),
    "row with a field too few": ("log.csv", lambda: _edited(2600, lambda r: r.rsplit(",", 1)[0]), {},
                                 r"log\.csv, line 2602: has 3 fields where the header has 4"),
    "empty file": ("log.csv", lambda: b"", {}, r"log\.csv: is empty"),
    "wrong column": ("log.csv", lambda: _text(_rows()), {"columns": "gq"},
                     r"log\.csv: gyro column 'gq' is not among the columns"),
    "Parquet null mid-file": ("log.parquet", lambda p: _parquet(p, **{"gy [deg/s]": pa.array(
        [None if i == 2200 else 0.1 * i for i in range(3000)])}), {},
        r"log\.parquet, column gy \[deg/s\]: has an empty \(null\) value at row 2200"),
    "Parquet damaged page": ("log.parquet", _corrupt_page, {}, r"log\.parquet: is not a readable Parquet file"),
}


def _write_fault(tmp_path, name, content):
    path = tmp_path / name
    if name.endswith(".parquet"):
        content(path)
    else:
        path.write_bytes(content())
    return path


def _message_in_blocks(path, options):
    with pytest.raises(InputError) as caught:
        for _ in iter_imu_chunks(path, chunk_samples=1000, **options):  # three blocks: the fault is in the third
            pass
    return str(caught.value)


@pytest.mark.parametrize("fault", list(FAULTS))
def test_a_read_fault_is_refused_alike_in_blocks_and_whole(tmp_path, fault):
    name, content, options, expected = FAULTS[fault]
    path = _write_fault(tmp_path, name, content)
    with pytest.raises(InputError) as whole:
        read_imu_log(path, **options)
    assert re.search(expected, str(whole.value)), str(whole.value)
    assert _message_in_blocks(path, options) == str(whole.value)


def test_stamps_that_turn_decimal_later_are_read_whole_and_refused_in_blocks(tmp_path):
    """Integer ns stamps read as int64 (exact); one decimal stamp after the first block: read_imu_log reads the
    table again with float stamps, and the blocks, which cannot take back what they gave, say so."""
    rows = [f"{10**15 + i * 10_000_000}," + r.split(",", 1)[1] for i, r in enumerate(_rows())]
    rows[2900] = "1000029000000000.5," + rows[2900].split(",", 1)[1]
    path = tmp_path / "log.csv"
    path.write_text("t_ns,gx [deg/s],gy [deg/s],gz [deg/s]\n" + "\n".join(rows) + "\n")
    log = read_imu_log(path)
    stamps = np.array([float(r.split(",")[0]) for r in rows])  # the float64 reading of every stamp
    np.testing.assert_array_equal(log.timestamps, (stamps - stamps[0]) * 1e-9)
    assert _message_in_blocks(path, {}).startswith(f"{path}: has integer time stamps that turn decimal after "
                                                   "sample 2000")


_OPENED = None  # while a test counts: the real paths opened


def _audit(event, args):
    if event == "open" and _OPENED is not None and isinstance(args[0], (str, bytes, os.PathLike)):
        _OPENED.append(os.path.realpath(os.fsdecode(args[0])))


sys.addaudithook(_audit)  # a hook cannot be removed: it counts only while _OPENED is a list


@pytest.mark.parametrize("kind", ["csv", "csv.gz", "parquet", "bag", "mcap"])
def test_both_paths_open_the_file_once_and_hash_the_bytes_read(tmp_path, kind):
    """ImuLog.sha256 and the blocks' files() are sha256sum's (a .gz's compressed bytes), on one open each."""
    global _OPENED
    n = 3000
    if kind in ("bag", "mcap"):
        path = write_imu_bag(tmp_path / f"imu.{kind}", np.arange(n) * 0.01, _rates(n))
    elif kind == "parquet":
        path = _parquet(tmp_path / "log.parquet")
    else:
        path = tmp_path / f"log.{kind}"
        data = _text(_rows(n))
        path.write_bytes(gzip.compress(data) if kind.endswith("gz") else data)
    sha = hashlib.sha256(path.read_bytes()).hexdigest()  # hashlib on the bytes: what `sha256sum FILE` prints
    _OPENED = []
    try:
        log = read_imu_log(path)
        whole_opens, _OPENED[:] = collections.Counter(_OPENED), []
        blocks = iter_imu_chunks(path, chunk_samples=1000)
        assert sum(len(c) for c in blocks) == n
        block_files = blocks.files()
        blocks.close()
        block_opens = collections.Counter(_OPENED)
    finally:
        _OPENED = None
    assert log.sha256 == sha and log.files == {path.name: sha}
    assert block_files == (sha, {path.name: sha})
    assert whole_opens[os.path.realpath(path)] == 1 and block_opens[os.path.realpath(path)] == 1, (whole_opens,
                                                                                                   block_opens)


@pytest.mark.parametrize("kind", ["csv", "parquet"])
def test_a_table_written_to_while_its_blocks_are_read_is_refused(tmp_path, kind):
    """The hash is of the bytes read, so a file that grows between two blocks is refused once they end."""
    if kind == "parquet":
        path = _parquet(tmp_path / "log.parquet")
    else:
        path = tmp_path / "log.csv"
        path.write_bytes(_text(_rows()))
    blocks = iter_imu_chunks(path, chunk_samples=1000)
    next(blocks)
    with open(path, "ab") as f:  # another program appends (a logger still recording)
        f.write(b"29.99,0.1,0.2,0.3\n")
    with pytest.raises(InputError, match=r"log\.(csv|parquet): changed while it was being read"):
        for _ in blocks:
            pass

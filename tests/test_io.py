"""gyrolab.io: every input format from files written here (timing and spike checks: test_timing.py).

Each format is checked by writing known numbers with an independent writer
(numpy/pandas text, pyarrow Parquet, gyrolab.io.rawlog raw logs, rosbags' own ROS 1,
ROS 2 and MCAP writers) and reading them back through ``read_imu_log``.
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
from gyrolab.io import (
    ImuLog,
    detect_format,
    file_sha256,
    read_imu_log,
    write_imu_bag,
)
from gyrolab.simulate import GyroNoise
from gyrolab.units import STANDARD_GRAVITY

RNG_SEED = 20240611


def _rates(n=500, seed=RNG_SEED):
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, 0.05, (n, 3)) + np.array([-3.3, 1.1, -0.5])


def _write_text(path, text):
    path.write_text(text, encoding="utf-8")
    return path


def _table_text(header, rows, delim=","):
    lines = [delim.join(header)]
    lines += [delim.join(repr(float(v)) if not isinstance(v, str) else v for v in row) for row in rows]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------
# text tables


def test_csv_with_units_in_header_round_trips_exactly(tmp_path):
    g = _rates()
    t = np.arange(len(g)) * 0.01
    path = _write_text(
        tmp_path / "log.csv",
        _table_text(["t [s]", "gx [deg/s]", "gy [deg/s]", "gz [deg/s]"], np.column_stack([t, g])),
    )
    log = read_imu_log(path)
    assert log.format == "csv"
    assert log.axes == ("x", "y", "z")
    # repr() round-trips float64 exactly, and deg/s needs no conversion: bit-identical
    for k, axis in enumerate("xyz"):
        np.testing.assert_array_equal(log.gyro[axis], g[:, k])
    assert log.sample_rate == pytest.approx(100.0, rel=1e-9)  # float stamps i*0.01: rounding ~1e-15
    assert log.inferred["gyro_unit"] == "deg/s" and log.inferred["time_unit"] == "s"
    assert log.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert log.accel == {}


def test_rad_per_s_and_counts_are_converted(tmp_path):
    g = _rates()
    t = np.arange(len(g)) * 0.01
    rad = _write_text(tmp_path / "rad.csv", _table_text(["t", "wx", "wy", "wz"], np.column_stack([t, np.radians(g)])))
    log = read_imu_log(rad, units="rad/s", time_unit="s")
    np.testing.assert_allclose(log.gyro["x"], g[:, 0], rtol=1e-14)  # radians/degrees round trip: 1 ulp-ish

    counts = np.rint(g * 131.0).astype(int)
    text = "gx,gy,gz\n" + "\n".join(",".join(str(v) for v in row) for row in counts) + "\n"
    cpath = _write_text(tmp_path / "counts.csv", text)
    log = read_imu_log(cpath, units="counts", sensitivity=131.0, sample_rate=100.0)
    np.testing.assert_allclose(log.gyro["y"], counts[:, 1] / 131.0, rtol=0, atol=0)  # one division: exact
    assert log.timestamps is None and log.sample_rate == 100.0
    assert log.inferred["time_source"].startswith("stated sample rate")
    np.testing.assert_allclose(log.time, np.arange(len(g)) / 100.0, rtol=1e-15, atol=0)  # k / rate, within 1 ulp


@pytest.mark.parametrize("delim,name", [("\t", "tab"), (";", ";"), ("|", "|"), (" ", "whitespace")])
def test_delimiters_are_detected(tmp_path, delim, name):
    g = _rates(200)
    t = np.arange(len(g)) * 0.005
    path = _write_text(tmp_path / "log.txt", _table_text(["t_s", "gx", "gy", "gz"], np.column_stack([t, g]), delim))
    log = read_imu_log(path, units="deg/s")
    assert log.inferred["delimiter"] == name
    np.testing.assert_array_equal(log.gyro["z"], g[:, 2])
    assert log.sample_rate == pytest.approx(200.0, rel=1e-9)  # float stamps: rounding only


def test_mpu6050_shaped_csv_preamble_is_skipped(tmp_path):
    """The shape of a real MPU-6050 logger file: 4 preamble lines, then ax..gz int16 counts, no time."""
    rng = np.random.default_rng(RNG_SEED)
    acc = rng.integers(-800, 800, (300, 3)) + np.array([2600, -600, 14700])
    gyr = rng.integers(-20, 20, (300, 3)) + np.array([-430, 140, -65])
    pre = "Fs,100\nLogging Type,1\nInitialization time,-1\nWaiting time,-1\n"
    body = "ax,ay,az,gx,gy,gz\n" + "\n".join(",".join(map(str, r)) for r in np.column_stack([acc, gyr])) + "\n"
    path = _write_text(tmp_path / "mpu.csv", pre + body)
    log = read_imu_log(path, units="counts", sensitivity=131, sample_rate=100,
                       accel_units="counts", accel_sensitivity=16384)
    assert log.inferred["header_line"] == 5
    np.testing.assert_allclose(log.gyro["x"], gyr[:, 0] / 131.0, rtol=0, atol=0)  # one division: exact
    np.testing.assert_allclose(log.accel["z"], acc[:, 2] * STANDARD_GRAVITY / 16384.0, rtol=1e-15)  # one mul+div
    # without sample_rate the error quotes the preamble's Fs line
    with pytest.raises(GyrolabError, match=r"preamble says 'Fs,100'.*pass sample_rate=100\)"):
        read_imu_log(path, units="counts", sensitivity=131)
    # without accel_units the accelerometer is skipped, and a note says so
    log = read_imu_log(path, units="counts", sensitivity=131, sample_rate=100)
    assert log.accel == {} and any("accelerometer columns ax, ay, az" in n for n in log.inferred["notes"])


def test_skip_rows_and_headerless_numbered_columns(tmp_path):
    g = _rates(100)
    pre = "logger v2\nsomething: 1, 2\n"
    path = _write_text(tmp_path / "log.csv", pre + _table_text(["gx", "gy", "gz"], g))
    log = read_imu_log(path, units="deg/s", sample_rate=50, skip_rows=2)
    np.testing.assert_array_equal(log.gyro["y"], g[:, 1])
    bare = _write_text(tmp_path / "bare.csv", "\n".join(",".join(repr(float(v)) for v in r) for r in g) + "\n")
    log = read_imu_log(bare, columns="3", units="deg/s", sample_rate=50)
    np.testing.assert_array_equal(next(iter(log.gyro.values())), g[:, 2])
    with pytest.raises(InputError, match="has no header line"):
        read_imu_log(bare, units="deg/s", sample_rate=50)


def test_euroc_style_header_and_nanosecond_epoch_stamps(tmp_path):
    """EuRoC's imu0/data.csv header; ns epoch stamps keep their integer precision (differenced first)."""
    n = 400
    g = np.radians(_rates(n))
    a = np.tile([9.7, 0.1, -0.2], (n, 1))
    t_ns = 1403636579758555392 + np.arange(n, dtype=np.int64) * 5_000_000
    header = "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1]," \
             "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"
    rows = [f"{t_ns[i]}," + ",".join(repr(float(v)) for v in np.r_[g[i], a[i]]) for i in range(n)]
    path = _write_text(tmp_path / "data.csv", header + "\n" + "\n".join(rows) + "\n")
    log = read_imu_log(path)
    assert log.inferred["time_unit"] == "ns" and log.inferred["gyro_unit"] == "rad/s"
    # integer ns stamps 5 ms apart: float64 of t_ns itself would carry 256 ns steps; differenced first, exact
    assert log.timing.jitter_max < 1e-12  # only the float rounding of i * 5e-3 remains
    assert log.sample_rate == pytest.approx(200.0, rel=1e-12)  # same rounding
    np.testing.assert_allclose(log.accel["x"], a[:, 0], rtol=0)  # m/s^2 in, m/s^2 out
    np.testing.assert_allclose(log.gyro["z"], np.degrees(g[:, 2]), rtol=1e-15)  # one multiplication


def test_integer_microsecond_time_column_and_single_axis(tmp_path):
    g = _rates(300)[:, 2]
    t_us = np.arange(300) * 2500
    text = "t_us,gyro_z [deg/s]\n" + "\n".join(f"{t},{float(v)!r}" for t, v in zip(t_us, g)) + "\n"
    log = read_imu_log(_write_text(tmp_path / "z.csv", text))
    assert log.axes == ("z",)
    assert log.dt == pytest.approx(2.5e-3, rel=1e-12)  # 2500 us exactly, scaled once
    np.testing.assert_array_equal(log.gyro["z"], g)


def test_gzip_text_is_read(tmp_path):
    import gzip

    g = _rates(100)
    text = _table_text(["t [s]", "gx [deg/s]", "gy [deg/s]", "gz [deg/s]"], np.column_stack([np.arange(100) * 0.01, g]))
    path = tmp_path / "log.csv.gz"
    with gzip.open(path, "wt") as f:
        f.write(text)
    log = read_imu_log(path)
    np.testing.assert_array_equal(log.gyro["x"], g[:, 0])


# ---------------------------------------------------------------------------
# Parquet and raw logs


def test_parquet_selects_columns_and_reads_timestamp_type(tmp_path):
    g = _rates(1000)
    stamps = pd.date_range("2024-01-01", periods=1000, freq="10ms").as_unit("ns")
    table = pa.table({
        "time": pa.array(stamps.to_numpy(), type=pa.timestamp("ns")),
        "gx [deg/s]": g[:, 0], "gy [deg/s]": g[:, 1], "gz [deg/s]": g[:, 2],
        "note": ["x"] * 1000,
    })
    path = tmp_path / "log.parquet"
    pq.write_table(table, path, row_group_size=300)  # several row groups: chunked columns
    log = read_imu_log(path, time_column="time")
    assert log.format == "parquet"
    np.testing.assert_array_equal(log.gyro["y"], g[:, 1])
    assert log.sample_rate == pytest.approx(100.0, rel=1e-12)  # integer ns stamps, differenced exactly
    with pytest.raises(InputError, match=r"column 'gq' is not among the columns"):
        read_imu_log(path, columns="gx [deg/s],gy [deg/s],gq", time_column="time")


def _raw_log(write, folder, stem="raw", n=400, dt=0.01, rate_table=False):
    """A simulated raw log: warming die, 1 g on z, and (rate_table) a 10 deg/s^2 ramp on x as the reference."""
    t = np.arange(n) * dt
    true = np.zeros((n, 3))
    if rate_table:
        true[:, 0] = 10.0 * t
    return write(folder, stem, true, dt, bias=[-3.34, 1.09, -0.5], temperature=25.0 + 2.0 * t / t[-1],
                 acceleration=[0.0, 0.0, 1.0], noise=GyroNoise.from_datasheet(angle_random_walk=0.6), seed=RNG_SEED,
                 commanded=true[:, 0] if rate_table else None)


def test_raw_log_is_read_in_physical_units(tmp_path, write_simulated_log):
    path = _raw_log(write_simulated_log, tmp_path)
    counts = pd.read_csv(path)  # the file's integers, read independently of gyrolab
    log = read_imu_log(path)
    assert isinstance(log, ImuLog) and log.format == "gyrolab-raw-log"
    np.testing.assert_array_equal(log.gyro["x"], counts["gx"].to_numpy() / 131.0)  # one division: exact
    np.testing.assert_array_equal(log.rate("y"), counts["gy"].to_numpy() / 131.0)
    # counts / 256 LSB/g, then * 9.80665 (CGPM 1901): the same two roundings
    np.testing.assert_array_equal(log.accel["z"], counts["az"].to_numpy() / 256.0 * 9.80665)
    np.testing.assert_allclose(log.accel_g("z"), counts["az"].to_numpy() / 256.0, rtol=2e-16)  # back: 1 rounding
    assert set(log.files) == {"raw.csv", "raw.meta.json"}
    assert log.dt == 0.01 and log.sample_rate == 100.0  # the meta file's period, exactly
    assert log.meta["provenance"] == {"generator": "tests (simulated)", "seed": RNG_SEED}
    with pytest.raises(GyrolabError, match="does not apply to a gyrolab-raw-log"):
        read_imu_log(path, units="deg/s")


def test_raw_log_carries_temperature_and_reference_equal_to_its_files(tmp_path, write_simulated_log):
    path = _raw_log(write_simulated_log, tmp_path, stem="table", rate_table=True)
    counts = pd.read_csv(path)
    ref = np.loadtxt(tmp_path / "table.reference.csv", delimiter=",", skiprows=1)
    log = read_imu_log(path)
    # MPU-3000/3050 register map: T [degC] = 35 + (raw + 13200) / 280; the same three operations as the reader
    np.testing.assert_array_equal(log.temperature, 35.0 + (counts["temp"].to_numpy() + 13200.0) / 280.0)
    assert 24.9 < log.temperature[0] < 25.1 and 26.9 < log.temperature[-1] < 27.1  # 25 -> 27 degC, 1/280 degC steps
    np.testing.assert_array_equal(log.reference, ref[:, 1])  # the file's decimals, parsed the same way
    np.testing.assert_allclose(log.reference, 10.0 * np.arange(400) * 0.01, rtol=0, atol=5e-7)  # 6 decimals
    assert set(log.files) == {"table.csv", "table.meta.json", "table.reference.csv"}
    seg = log.segment(100, 200)  # every channel is cut alike
    np.testing.assert_array_equal(seg.temperature, log.temperature[100:200])
    np.testing.assert_array_equal(seg.reference, log.reference[100:200])
    # logs of other formats have neither
    csv = _write_text(tmp_path / "plain.csv", _table_text(["t [s]", "gx [deg/s]"], np.column_stack(
        [np.arange(10) * 0.01, np.zeros(10)])))
    plain = read_imu_log(csv)
    assert plain.temperature is None and plain.reference is None and plain.meta == {}
    with pytest.raises(InputError, match="no accelerometer axis 'x'; the log has none"):
        plain.accel_g("x")


# ---------------------------------------------------------------------------
# ROS bags and MCAP, written with rosbags' writers


@pytest.mark.parametrize("name,fmt", [
    ("imu.bag", "ros1-bag"), ("bag_sqlite", "ros2-bag"), ("bag_mcap", "ros2-bag"),
    ("imu.mcap", "mcap"), ("imu.db3", "ros2-bag"),
])
def test_ros_formats_round_trip(tmp_path, name, fmt):
    n = 250
    t = np.arange(n) * 0.005
    g = _rates(n)
    a = np.tile([0.0, 0.0, STANDARD_GRAVITY], (n, 1))
    path = write_imu_bag(tmp_path / name, t, g, a, storage="mcap" if "mcap" in name else "sqlite3")
    assert detect_format(path) == fmt
    log = read_imu_log(path)
    assert log.topic == "/imu" and log.n_samples == n
    np.testing.assert_allclose(log.gyro["y"], g[:, 1], rtol=1e-14)  # deg -> rad -> deg: 2 roundings
    np.testing.assert_array_equal(log.accel["z"], a[:, 2])  # float64 carried as is
    assert log.sample_rate == pytest.approx(200.0, rel=1e-9)  # ns stamps rounded from float s
    assert log.inferred["time_source"] == "header.stamp"


def _bag_with_topics(path, topics, *, zero_header=False):
    """A ROS 1 bag written directly with rosbags: Imu messages on `topics`, plus a String topic."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    T = store.types
    Imu, Header, Time = T["sensor_msgs/msg/Imu"], T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    V3, Quat, String = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"], T["std_msgs/msg/String"]
    z9 = np.zeros(9)
    with Writer(path) as w:
        conns = {tp: w.add_connection(tp, "sensor_msgs/msg/Imu", typestore=store) for tp in topics}
        other = w.add_connection("/status", "std_msgs/msg/String", typestore=store)
        for i in range(200):
            ns = 5_000_000_000 + i * 10_000_000
            stamp = Time(sec=0, nanosec=0) if zero_header else Time(sec=ns // 10**9, nanosec=ns % 10**9)
            for k, (tp, c) in enumerate(conns.items()):
                msg = Imu(
                    header=Header(seq=i, stamp=stamp, frame_id="imu"), orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=z9, angular_velocity=V3(x=0.001 * i, y=float(k), z=0.0),
                    angular_velocity_covariance=z9, linear_acceleration=V3(x=0.0, y=0.0, z=9.8),
                    linear_acceleration_covariance=z9,
                )
                w.write(c, ns, store.serialize_ros1(msg, "sensor_msgs/msg/Imu"))
            w.write(other, ns, store.serialize_ros1(String(data="ok"), "std_msgs/msg/String"))
    return path


def test_ros_topic_choice_and_receive_time_fallback(tmp_path):
    two = _bag_with_topics(tmp_path / "two.bag", ["/imu0", "/imu1"])
    with pytest.raises(InputError, match=r"several sensor_msgs/msg/Imu topics: /imu0, /imu1; choose one with topic$"):
        read_imu_log(two)
    log = read_imu_log(two, topic="/imu1")
    np.testing.assert_array_equal(log.gyro["y"], np.degrees(np.ones(200)))  # y = topic number 1 rad/s
    with pytest.raises(InputError, match=r"topic '/status' carries std_msgs/msg/String"):
        read_imu_log(two, topic="/status")
    zero = _bag_with_topics(tmp_path / "zero.bag", ["/imu"], zero_header=True)
    log = read_imu_log(zero)
    assert log.inferred["time_source"] == "bag receive time"
    assert any("header.stamp is zero" in n for n in log.inferred["notes"])
    assert log.sample_rate == pytest.approx(100.0, rel=1e-9)  # receive stamps 10 ms apart


def test_reading_never_modifies_the_input(tmp_path):
    n = 200
    path = write_imu_bag(tmp_path / "bag", np.arange(n) * 0.01, _rates(n))
    before = file_sha256(path)
    read_imu_log(path)
    assert file_sha256(path) == before
    assert sorted(p.name for p in path.iterdir()) == ["bag.db3", "metadata.yaml"]  # no -wal/-shm files left


def test_file_sha256_of_a_folder_is_its_manifest_hash(tmp_path):
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "a.txt").write_bytes(b"alpha")
    (tmp_path / "d" / "b.txt").write_bytes(b"beta")
    manifest = "".join(
        f"{hashlib.sha256(data).hexdigest()}  {name}\n" for name, data in (("a.txt", b"alpha"), ("b.txt", b"beta"))
    )
    assert file_sha256(tmp_path / "d") == hashlib.sha256(manifest.encode()).hexdigest()


# ---------------------------------------------------------------------------
# each input opened once: read, row-checked and hashed in one pass (issue 10)

_OPENS = None  # while a test counts: the paths opened (audit events "open": open(), io.open, os.open)


def _audit(event, args):
    if event == "open" and _OPENS is not None and isinstance(args[0], (str, bytes, os.PathLike)):
        _OPENS.append(os.path.realpath(os.fsdecode(args[0])))


sys.addaudithook(_audit)  # a hook cannot be removed: it counts only while _OPENS is a list


def _opens_while(fn):
    """(fn()'s result, {real path: number of opens}) of the opens Python made while fn ran."""
    global _OPENS
    _OPENS = []
    try:
        value = fn()
        return value, collections.Counter(_OPENS)
    finally:
        _OPENS = None


def _rows_text(n=30000, seed=RNG_SEED):
    """Rows 't,gx,gy,gz' as text (repr: the floats read back exactly)."""
    rates = _rates(n, seed)
    return [",".join(repr(float(v)) for v in (i * 0.01, *rates[i])) for i in range(n)]


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()  # hashlib on the bytes: what `sha256sum FILE` prints


@pytest.mark.parametrize("kind", ["csv", "csv.gz", "whitespace", "parquet"])
def test_a_table_is_opened_once_and_its_hash_is_of_its_bytes(tmp_path, kind):
    """One open per input, and log.sha256 = SHA-256 of the file's bytes (a .gz's compressed ones)."""
    rows = _rows_text()
    if kind == "whitespace":
        path = _write_text(tmp_path / "log.txt", "t_s gx gy gz\n" + "\n".join(r.replace(",", "  ") for r in rows) + "\n")
        options = {"units": "deg/s"}
    elif kind == "parquet":
        path = tmp_path / "log.parquet"
        values = np.array([[float(c) for c in r.split(",")] for r in rows])
        pq.write_table(pa.table({name: values[:, k] for k, name in enumerate(["t [s]", "gx [deg/s]", "gy [deg/s]",
                                                                             "gz [deg/s]"])}), path)
        options = {}
    else:
        text = "t [s],gx [deg/s],gy [deg/s],gz [deg/s]\n" + "\n".join(rows) + "\n"
        path = tmp_path / f"log.{kind}"
        if kind == "csv.gz":
            with gzip.open(path, "wt", encoding="utf-8") as f:
                f.write(text)
        else:
            _write_text(path, text)
        options = {}
    log, opens = _opens_while(lambda: read_imu_log(path, **options))
    assert opens[os.path.realpath(path)] == 1, opens
    assert log.sha256 == _sha(path) and log.files == {path.name: log.sha256}
    np.testing.assert_array_equal(log.gyro["x"], np.array([float(r.split(",")[1]) for r in rows]))


def test_a_raw_log_opens_each_of_its_files_once(tmp_path, write_simulated_log):
    path = _raw_log(write_simulated_log, tmp_path, stem="table", rate_table=True)
    log, opens = _opens_while(lambda: read_imu_log(path))
    files = ["table.csv", "table.meta.json", "table.reference.csv"]
    assert {name: opens[os.path.realpath(tmp_path / name)] for name in files} == dict.fromkeys(files, 1), opens
    assert log.files == {name: _sha(tmp_path / name) for name in files}


@pytest.mark.parametrize("row", [2, 3700, 17001, 29998, 29999])
@pytest.mark.parametrize("gz", [False, True])
def test_a_ragged_row_anywhere_is_named_by_its_line(tmp_path, row, gz):
    """The row check runs on the blocks pandas reads (256 KiB): a row with a field too many or too few is
    found wherever it falls (in the head sniffed, in later blocks, the last row without its newline)."""
    rows = _rows_text()
    rows[row] = rows[row] + ",0.5" if row % 2 == 0 else rows[row].rsplit(",", 1)[0]
    text = "# a preamble line\nt [s],gx [deg/s],gy [deg/s],gz [deg/s]\n" + "\n".join(rows)
    text += "" if row == len(rows) - 1 else "\n"
    path = tmp_path / ("log.csv.gz" if gz else "log.csv")
    if gz:
        with gzip.open(path, "wt", encoding="utf-8") as f:
            f.write(text)
    else:
        _write_text(path, text)
    fields = 5 if row % 2 == 0 else 3
    with pytest.raises(InputError, match=rf"line {row + 3}: has {fields} fields where the header has 4"):
        read_imu_log(path)


def test_error_lines_count_blank_lines_without_reading_the_file_again(tmp_path):
    """Blank lines noted in the one pass: a bad time stamp after them is named by its true line."""
    rows = _rows_text(3000)
    rows[2000] = repr(float(rows[2000].split(",")[0]) - 5.0) + "," + rows[2000].split(",", 1)[1]
    lines = ["t [s],gx [deg/s],gy [deg/s],gz [deg/s]", *rows[:10], "", *rows[10:500], "   ", *rows[500:]]
    path = _write_text(tmp_path / "log.csv", "\n".join(lines) + "\n")
    truth = lines.index(rows[2000]) + 1  # the 1-based line of the stamp that goes back
    assert truth == 1 + 2000 + 1 + 2  # by hand: the header, 2000 rows before it, itself, two blank lines
    global _OPENS
    _OPENS = []
    try:
        with pytest.raises(InputError, match=rf"line {truth}: timestamp of sample 2000 "):
            read_imu_log(path)
        assert collections.Counter(_OPENS)[os.path.realpath(path)] == 1
    finally:
        _OPENS = None


def test_a_bad_cell_is_named_by_line_and_column_on_the_same_open(tmp_path):
    rows = _rows_text(5000)
    rows[4321] = rows[4321].rsplit(",", 1)[0] + ",oops"
    path = _write_text(tmp_path / "log.csv", "t [s],gx [deg/s],gy [deg/s],gz [deg/s]\n" + "\n".join(rows) + "\n")
    global _OPENS
    _OPENS = []
    try:
        with pytest.raises(InputError, match=r"line 4323, column gz \[deg/s\]: is not a number: 'oops'"):
            read_imu_log(path)
        assert collections.Counter(_OPENS)[os.path.realpath(path)] == 1
    finally:
        _OPENS = None


@pytest.mark.parametrize("suffix", [".bag", ".mcap"])
def test_a_ros1_bag_or_mcap_file_is_opened_once(tmp_path, suffix):
    """rosbags opens the file; its hash is read through that descriptor (no second open), = hashlib's."""
    path = tmp_path / f"imu{suffix}"
    n = 300
    rng = np.random.default_rng(RNG_SEED)
    write_imu_bag(path, np.arange(n) * 0.01, rng.normal(0, 0.01, (n, 3)), rng.normal(0, 0.1, (n, 3)))
    log, opens = _opens_while(lambda: read_imu_log(path))
    assert opens[os.path.realpath(path)] == 1, opens
    assert log.sha256 == _sha(path)


# ---------------------------------------------------------------------------
# messages name the library's parameters, and a caller says its own names


def _gyro_csv(tmp_path, header=("t [s]", "gx [deg/s]", "gy [deg/s]", "gz [deg/s]"), name="log.csv"):
    g = _rates(300)
    return _write_text(tmp_path / name, _table_text(list(header), np.column_stack([np.arange(300) * 0.01, g])))


def _bag(tmp_path):
    return write_imu_bag(tmp_path / "imu.bag", np.arange(300) * 0.01, _rates(300))


#: (id, log builder, read_imu_log options, error type, parameter, library wording, the same said with flags)
NAMED_OPTIONS = [
    ("skip_rows negative", _gyro_csv, {"skip_rows": -1}, GyrolabError, "skip_rows",
     "skip_rows must be a whole number >= 0, got -1", "--skip-rows must be a whole number >= 0, got -1"),
    ("skip_rows past the end", _gyro_csv, {"skip_rows": 1000}, InputError, None,
     "has no line after the 1000 skipped; lower skip_rows", "has no line after the 1000 skipped; lower --skip-rows"),
    ("unknown delimiter", _gyro_csv, {"delimiter": "#"}, GyrolabError, "delimiter",
     "unknown delimiter '#'; choose one of", "unknown --delimiter '#'; choose one of"),
    ("unknown unit", _gyro_csv, {"units": "furlongs/fortnight"}, GyrolabError, "units",
     "unknown unit 'furlongs/fortnight' for units; choose one of deg/s, rad/s, counts",
     "unknown unit 'furlongs/fortnight' for --units; choose one of deg/s, rad/s, counts"),
    ("zero sample rate", _gyro_csv, {"sample_rate": 0}, GyrolabError, "sample_rate",
     "sample_rate must be a positive finite number [Hz], got 0", "--sample-rate must be a positive finite number [Hz]"),
    ("unit not stated", lambda p: _gyro_csv(p, ("t [s]", "gx", "gy", "gz")), {}, GyrolabError, "units",
     "pass units='deg/s', rad/s or counts (with sensitivity in LSB/(deg/s))",
     "pass --units deg/s, rad/s or counts (with --sensitivity in LSB/(deg/s))"),
    ("units contradict the header", _gyro_csv, {"units": "rad/s"}, GyrolabError, "units",
     "units='rad/s' contradicts the header, which says the gyro columns are in deg/s; leave units out",
     "--units rad/s contradicts the header, which says the gyro columns are in deg/s; leave --units out"),
    ("counts without sensitivity", lambda p: _gyro_csv(p, ("t [s]", "gx", "gy", "gz")), {"units": "counts"},
     GyrolabError, "sensitivity", "no sensitivity was given; pass sensitivity in [LSB/(deg/s)]",
     "no sensitivity was given; pass --sensitivity in [LSB/(deg/s)]"),
    ("four gyro columns", _gyro_csv, {"columns": "1,2,3,4"}, GyrolabError, "columns",
     "columns takes 1 to 3 gyro columns, got 4", "--columns takes 1 to 3 gyro columns, got 4"),
    ("time unit contradicts", _gyro_csv, {"time_unit": "ms"}, GyrolabError, "time_unit",
     "time_unit='ms' contradicts the time column's name, which says s; leave time_unit out",
     "--time-unit ms contradicts the time column's name, which says s; leave --time-unit out"),
    ("no time, no rate", _gyro_csv, {"time_column": "none"}, GyrolabError, "sample_rate",
     "and no sample rate was given; pass sample_rate in Hz, or name the time column with time_column",
     "and no sample rate was given; pass --sample-rate in Hz, or name the time column with --time-column"),
    ("accel units without accel columns", _gyro_csv, {"accel_units": "g"}, GyrolabError, "accel_units",
     "accel_units/accel_sensitivity given but no accelerometer columns were found; name them with accel_columns",
     "--accel-units/--accel-sensitivity given but no accelerometer columns were found; name them with --accel-columns"),
    ("topic for a table", _gyro_csv, {"topic": "/imu"}, GyrolabError, "topic",
     "topic applies to ROS bags and MCAP files only", "--topic applies to ROS bags and MCAP files only"),
    ("table options for a bag", _bag, {"units": "deg/s", "skip_rows": 1}, GyrolabError, "units",
     "option units, skip_rows does not apply to a ros1-bag", "option --units, --skip-rows does not apply to a ros1-bag"),
    ("bag time column unknown", _bag, {"time_column": "wall"}, GyrolabError, "time_column",
     "unknown time_column for a ROS bag 'wall'", "unknown --time-column for a ROS bag 'wall'"),
    ("bag without stamps or rate", _bag, {"time_column": "none"}, GyrolabError, "sample_rate",
     "time_column='none' needs sample_rate in Hz", "--time-column none needs --sample-rate in Hz"),
    ("axes repeated", _gyro_csv, {"axes": "xx"}, InputError, None,
     "axes 'xx' names no axis or one twice", "--axes 'xx' names no axis or one twice"),
]


def _flags(names):
    return {n: "--" + n.replace("_", "-") for n in names}


@pytest.mark.parametrize("build, options, kind, parameter, library, caller", [c[1:] for c in NAMED_OPTIONS],
                         ids=[c[0] for c in NAMED_OPTIONS])
def test_errors_name_the_library_parameter_and_a_caller_says_its_own(tmp_path, build, options, kind, parameter,
                                                                     library, caller):
    path = build(tmp_path)
    with pytest.raises(kind) as exc:
        read_imu_log(path, **options)
    error = exc.value
    assert library in str(error) and "--" not in str(error)
    if parameter is not None:
        assert error.parameter == parameter
    assert parameter is None or parameter in error.parameters
    assert caller in error.named(_flags(error.parameters))


def test_notes_and_time_source_name_parameters_too(tmp_path):
    g = _rates(300)
    path = _write_text(tmp_path / "acc.csv", _table_text(["gx [deg/s]", "gy [deg/s]", "gz [deg/s]", "ax", "ay", "az"],
                                                         np.column_stack([g, g])))
    log = read_imu_log(path, sample_rate=100)
    note = next(n for n in log.inferred["notes"] if n.startswith("accelerometer columns"))
    assert note.endswith("(pass accel_units='m/s^2', g or counts with accel_sensitivity)")
    assert note.named(_flags(note.parameters)).endswith("(pass --accel-units m/s^2, g or counts with --accel-sensitivity)")
    assert log.inferred["time_source"] == "stated sample rate (sample_rate)"
    assert log.inferred["time_source"].named({"sample_rate": "--sample-rate"}) == "stated sample rate (--sample-rate)"


def test_no_reader_or_explorer_module_spells_a_command_line_flag():
    """Only the command line spells its flags: a library message names the parameter ({@name}, gyrolab.errors)."""
    import ast
    from pathlib import Path

    import gyrolab

    root = Path(gyrolab.__file__).parent
    flag = re.compile(r"(?<![\w-])--[a-z][a-z-]*")
    spelt = []
    for path in sorted([*root.glob("io/*.py"), *root.glob("explore*.py")]):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and flag.search(node.value):
                spelt.append(f"{path.relative_to(root.parent)}, line {node.lineno}: {flag.search(node.value).group()}")
    assert spelt == []


def test_a_log_whose_name_leaves_no_room_for_a_meta_file_is_a_plain_table(tmp_path):
    # a 250-byte stem: '<stem>.meta.json' would be 260 bytes, over the 255 a name may have, so asking the
    # file system about it fails (ENAMETOOLONG); such a log has no meta file and is read as a table
    path = tmp_path / ("a" * 250 + ".csv")
    rows = "\n".join(f"{i * 0.01},{0.01 * (i % 7)},{0.02 * (i % 5)},{0.03 * (i % 3)}" for i in range(200))
    path.write_text("t [s],gx [deg/s],gy [deg/s],gz [deg/s]\n" + rows + "\n")
    assert detect_format(path) == "csv"
    log = read_imu_log(path)
    assert log.n_samples == 200 and log.gyro["x"][3] == pytest.approx(0.03)


# ---------------------------------------------------------------------------
# a table's temperature column, read with the rates (temperature_column)

def _thermal_table(tmp_path, header, kind="csv", n=3000, bad=None):
    """A table t, gx, gy, gz [deg/s], temperature (the numbers 20 + k / 1000, k = row, as text by repr);
    `bad` = (row, text) writes that text in the temperature cell of that row."""
    rates = _rates(n)
    temp = 20.0 + np.arange(n) / 1000.0
    if kind == "parquet":
        path = tmp_path / "warm.parquet"
        pq.write_table(pa.table({"t [s]": np.arange(n) * 0.01, "gx [deg/s]": rates[:, 0], "gy [deg/s]": rates[:, 1],
                                 "gz [deg/s]": rates[:, 2], header: temp}), path)
        return path, rates, temp
    lines = [f"t [s],gx [deg/s],gy [deg/s],gz [deg/s],{header}"]
    for k in range(n):
        cell = bad[1] if bad is not None and k == bad[0] else repr(float(temp[k]))
        lines.append(",".join(repr(float(v)) for v in (k * 0.01, *rates[k])) + f",{cell}")
    return _write_text(tmp_path / "warm.csv", "\n".join(lines) + "\n"), rates, temp


@pytest.mark.parametrize("kind", ["csv", "parquet"])
def test_the_temperature_column_comes_with_the_rates_in_one_read(tmp_path, kind):
    """read_thermal_log opens the table once (the audit hook counts opens), and its rates and time are those
    read_imu_log reads (the same reader); the temperature is the numbers written, exactly."""
    from gyrolab.thermal_log import read_thermal_log

    path, rates, temp = _thermal_table(tmp_path, "temp_C", kind)
    tlog, opens = _opens_while(lambda: read_thermal_log(path, temperature_column="temp_C"))
    assert opens[os.path.realpath(path)] == 1, opens
    np.testing.assert_array_equal(tlog.temperature, temp)
    plain = read_imu_log(path)
    for axis in "xyz":
        np.testing.assert_array_equal(tlog.log.gyro[axis], plain.gyro[axis])
    np.testing.assert_array_equal(tlog.log.time, plain.time)
    assert plain.temperature is None and "temperature_column" not in plain.inferred  # not asked for: not read
    assert tlog.source == "temp_C" and tlog.log.inferred["temperature_unit"] == "degC"
    assert tlog.log.sha256 == _sha(path)


@pytest.mark.parametrize("header, expected", [
    ("temp [degC]", lambda x: x), ("temperature (C)", lambda x: x), ("T [°C]", lambda x: x),
    ("temp_degC", lambda x: x),
    ("temp [K]", lambda x: x - 273.15), ("temp_K", lambda x: x - 273.15),
    ("temp [degF]", lambda x: (x - 32.0) * 5.0 / 9.0), ("temperature (°F)", lambda x: (x - 32.0) * 5.0 / 9.0),
])
def test_a_bracketed_temperature_unit_is_read_and_kelvin_and_fahrenheit_converted(tmp_path, header, expected):
    """The header's unit decides: degC as it is; K and degF converted (the closed forms, to 1e-12 relative:
    a subtraction and a product in float64), with a note naming the column and the rule."""
    from gyrolab.thermal_log import read_thermal_log

    path, _, temp = _thermal_table(tmp_path, header, n=500)
    bare = re.sub(r"\s*[\[(].*$", "", header)
    tlog = read_thermal_log(path, temperature_column=bare)
    np.testing.assert_allclose(tlog.temperature, expected(temp), rtol=1e-12, atol=0)
    notes = [str(n) for n in tlog.log.inferred["notes"]]
    converted = expected(100.0) != 100.0
    assert any("converted to degC" in n and header in n for n in notes) == converted
    assert read_thermal_log(path, temperature_column=5).source == header  # by number: the same column


def test_a_units_row_states_the_temperature_unit(tmp_path):
    from gyrolab.thermal_log import read_thermal_log

    text = "t,gx,gy,gz,temp\ns,deg/s,deg/s,deg/s,K\n" + "".join(f"{k * 0.01},0.1,0.2,0.3,{300 + k}\n" for k in range(200))
    tlog = read_thermal_log(_write_text(tmp_path / "u.csv", text), temperature_column="temp")
    np.testing.assert_allclose(tlog.temperature, 300.0 + np.arange(200) - 273.15, rtol=1e-12)


def test_temperature_column_refusals_name_file_line_column_and_parameter(tmp_path):
    from gyrolab.errors import OptionError
    from gyrolab.io.options import reader_options
    from gyrolab.thermal_log import read_thermal_log

    path, _, _ = _thermal_table(tmp_path, "temp_C", n=300, bad=(99, "abc"))
    with pytest.raises(InputError) as e:
        read_thermal_log(path, temperature_column="temp_C")
    assert str(e.value).startswith(f"{path}, line 101, column temp_C: is not a number") and "\n" not in str(e.value)  # header = 1
    path, _, _ = _thermal_table(tmp_path, "temp_C", n=300, bad=(250, ""))
    with pytest.raises(InputError, match="line 252, column temp_C: is empty"):
        read_thermal_log(path, temperature_column="temp_C")
    path, _, _ = _thermal_table(tmp_path, "temp [V]", n=50)
    with pytest.raises(InputError, match=r"column temp \[V\]: unit 'V' in the header is not a temperature unit"):
        read_thermal_log(path, temperature_column="temp")
    for column, what in (("gx [deg/s]", "gyro rate column"), ("t", "time column"), (2, "gyro rate column")):
        with pytest.raises(OptionError, match=what) as e:
            read_thermal_log(path, temperature_column=column)
        assert e.value.parameter == "temperature_column"
    with pytest.raises(InputError, match="temperature column 'tmp' is not among the columns"):
        read_thermal_log(path, temperature_column="tmp")
    for fmt, why in (("ros1-bag", "has no temperature"), ("mcap", "has no temperature"),
                     ("gyrolab-raw-log", "brings its own"), ("px4-ulog", "brings its own"),
                     ("ardupilot-dataflash", "brings its own")):
        with pytest.raises(OptionError, match=why) as e:
            reader_options(path, fmt, temperature_column="temp")
        assert e.value.parameter == "temperature_column"


def test_a_null_temperature_in_parquet_is_named_by_row_and_column(tmp_path):
    from gyrolab.thermal_log import read_thermal_log

    path = tmp_path / "n.parquet"
    n = 100
    temp = pa.array([20.0 + k if k != 40 else None for k in range(n)], pa.float64())
    pq.write_table(pa.table({"t [s]": np.arange(n) * 0.01, "gx [deg/s]": np.zeros(n), "temp [degC]": temp}), path)
    with pytest.raises(InputError, match=r"column temp \[degC\]: has an empty \(null\) value at row 40"):
        read_thermal_log(path, temperature_column="temp")


def test_blocks_carry_the_temperature_column_as_the_whole_read(tmp_path):
    from gyrolab.io import iter_imu_chunks

    path, _, temp = _thermal_table(tmp_path, "temp [degC]", n=1000)
    with iter_imu_chunks(path, chunk_samples=300, temperature_column="temp") as blocks:
        parts = [c.temperature for c in blocks]
    assert [p.size for p in parts] == [300, 300, 300, 100]
    np.testing.assert_array_equal(np.concatenate(parts), temp)

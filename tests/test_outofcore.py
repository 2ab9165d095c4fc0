"""gyrolab.characterize.characterize_path: the out-of-core path gives the in-memory path's result.

Reference: ``characterize(read_imu_log(path))``, the in-memory path (itself
checked against allantools, closed forms and simulated truths in
test_characterize, test_allan and test_gmm), on the same log. The logs have
what the paths must treat alike: a gap (``gaps="split"``: the longest
gap-free segment, which here does not start at sample 0), spikes
(``outliers="exclude"``: replaced from their neighbours), a dead (constant)
gyro axis and accelerometer axes; they are read in small, odd-sized blocks
so that many blocks and the carry-over across them are exercised.

Tolerances: the Allan deviation to 1e-9 relative (the issue's figure; the
streaming sums add in another order, measured 1e-13 here), and every other
number of characterization.json too (the fit, read-offs, tuning and Kalibr
values are smooth functions of the Allan points and the moments; measured
1e-13); except two values that come from histograms of exact counts
(gyrolab.streaming): the median interval of the timing report and each
axis's robust sigma of the spike check, which must lie within the bounds the
JSON's ``processing`` states (2^-11 relative).
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from gyrolab.characterize import (
    OptionError,
    characterize,
    characterize_path,
    memory_plan,
    write_outputs,
)
from gyrolab.cli import main
from gyrolab.errors import InputError
from gyrolab.io import read_imu_log, write_imu_bag
from gyrolab.simulate import GyroNoise, simulate_noise

SEED = 20261216
DT = 0.01  # [s]
REL = 1e-9  # see the module's docstring
OPTIONS = {"gaps": "split", "outliers": "exclude"}
SPIKES = {0: (21_000, 27_123), 1: (25_500,)}  # gyro axis -> samples (of the whole log) given a spike


def _signals(n, seed=SEED):
    """Time [s] with a gap, gyro (n, 3) [deg/s] with spikes and a dead z axis, accelerometer (n, 3) [m/s^2]."""
    rng = np.random.default_rng(seed)
    noise = GyroNoise.from_datasheet(angle_random_walk=0.6, bias_instability=20.0, rate_random_walk=50.0)
    gyro = np.column_stack([simulate_noise(n + 10, DT, noise, rng) for _ in range(3)])
    gyro[:, 2] = 0.25  # dead: every sample the same
    for axis, samples in SPIKES.items():
        for i in samples:
            gyro[i, axis] += 6.0  # about 40 robust sigma of the first difference
    t = np.arange(n + 10) * DT
    keep = np.ones(n + 10, dtype=bool)
    keep[10_000:10_010] = False  # 10 dropped samples: the longest gap-free segment is the second one
    accel = np.array([0.0, 0.0, 9.81]) + 0.02 * rng.standard_normal((n + 10, 3))
    return t[keep], gyro[keep], accel[keep]


def _frame(n):
    t, g, a = _signals(n)
    return pd.DataFrame({"t [s]": t, "gx [deg/s]": g[:, 0], "gy [deg/s]": g[:, 1], "gz [deg/s]": g[:, 2],
                         "ax [m/s^2]": a[:, 0], "ay [m/s^2]": a[:, 1], "az [m/s^2]": a[:, 2]})


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """The same signals as a CSV, a Parquet file (float32 rates), a ROS 1 bag and an MCAP file (ROS 2)."""
    root = tmp_path_factory.mktemp("ooc")
    frame = _frame(60_000)
    csv = root / "log.csv"
    frame.to_csv(csv, index=False, float_format="%.17g")
    parquet = root / "log.parquet"
    table = pa.table({c: (frame[c].to_numpy().astype(np.float32) if c != "t [s]" else frame[c].to_numpy())
                      for c in frame.columns})
    pq.write_table(table, parquet, row_group_size=7_000)
    small = _frame(40_000)
    bag = write_imu_bag(root / "log.bag", small["t [s]"].to_numpy(),
                        small[["gx [deg/s]", "gy [deg/s]", "gz [deg/s]"]].to_numpy(),
                        small[["ax [m/s^2]", "ay [m/s^2]", "az [m/s^2]"]].to_numpy())
    mcap = write_imu_bag(root / "log.mcap", small["t [s]"].to_numpy(),
                         small[["gx [deg/s]", "gy [deg/s]", "gz [deg/s]"]].to_numpy(),
                         small[["ax [m/s^2]", "ay [m/s^2]", "az [m/s^2]"]].to_numpy())
    return {"csv": csv, "parquet": parquet, "bag": bag, "mcap": mcap}


def _compare(mem, ooc, bounds, path=""):
    """Every value of the in-memory JSON equals the out-of-core one (see the module's docstring)."""
    if isinstance(mem, dict):
        assert set(mem) == set(ooc), path
        for k in mem:
            _compare(mem[k], ooc[k], bounds, f"{path}/{k}")
    elif isinstance(mem, list):
        assert len(mem) == len(ooc), path
        for i, (a, b) in enumerate(zip(mem, ooc)):
            _compare(a, b, bounds, f"{path}[{i}]")
    elif isinstance(mem, float) and isinstance(ooc, float):
        bound = bounds(path)
        if bound is None:
            assert math.isclose(mem, ooc, rel_tol=REL, abs_tol=1e-300), (path, mem, ooc)
        else:
            assert abs(mem - ooc) <= bound, (path, mem, ooc, bound)
    else:
        assert mem == ooc, (path, mem, ooc)


def _assert_same(mem, ooc, stamps=True):
    a, b = mem.to_dict(), ooc.to_dict()
    assert a["processing"]["mode"] == "in-memory" and b["processing"]["mode"] == "out-of-core"
    proc = b["processing"]
    # the streaming timing check says its median's bound in one more note; nothing else differs
    streaming = [n for n in b["notes"] if n.startswith("streaming check")]
    assert len(streaming) == int(stamps) and [n for n in b["notes"] if n not in streaming] == a["notes"]
    assert b["sampling"]["notes"] == a["sampling"]["notes"] + streaming
    for doc in (a, b):
        del doc["processing"], doc["notes"], doc["sampling"]["notes"]

    def bounds(path):
        if path == "/sampling/median_dt_s":
            return proc["timing_median_bound_s"]
        if path.endswith("robust_sigma_of_first_difference"):
            _, _, sensor, axis, _ = path.split("/")
            return proc["spike_robust_sigma_bound"][f"{sensor} {axis}"]
        return None

    _compare(a, b, bounds)


@pytest.mark.parametrize("kind", ["csv", "parquet", "bag", "mcap"])
def test_out_of_core_equals_in_memory(logs, kind):
    path = logs[kind]
    mem = characterize(read_imu_log(path), **OPTIONS)
    ooc = characterize_path(path, out_of_core=True, chunk_samples=4_099, **OPTIONS)
    # what the log must exercise: a split that does not start at 0, spikes replaced, a dead axis, accelerometer
    assert ooc.gaps.segment[0] > 0 and ooc.samples == ooc.gaps.segment[1] - ooc.gaps.segment[0]
    assert ooc.outliers[("gyro", "x")].count >= 1 and ooc.outliers[("gyro", "x")].replaced
    np.testing.assert_array_equal(ooc.outliers[("gyro", "x")].index, mem.outliers[("gyro", "x")].index)
    np.testing.assert_array_equal(ooc.outliers[("gyro", "x")].time, mem.outliers[("gyro", "x")].time)
    assert set(ooc.dead) == {("gyro", "z")} == set(mem.dead)
    assert set(ooc.axes) == set(mem.axes) and ("accel", "y") in ooc.axes
    for key, a in mem.axes.items():
        b = ooc.axes[key]
        np.testing.assert_array_equal(a.allan.m, b.allan.m)
        np.testing.assert_allclose(b.allan.deviation, a.allan.deviation, rtol=REL, atol=0)
        np.testing.assert_allclose(b.allan.ci_low, a.allan.ci_low, rtol=REL, atol=0)
        assert a.fit.model == b.fit.model
    t_mem, t_ooc = mem.log.timing, ooc.log.timing
    np.testing.assert_array_equal(t_mem.gap_index, t_ooc.gap_index)
    assert t_mem.n_samples == t_ooc.n_samples and mem.dt == ooc.dt
    assert mem.log.sha256 == ooc.log.sha256 and mem.log.files == ooc.log.files
    assert mem.log.inferred == ooc.log.inferred
    _assert_same(mem, ooc)


def test_the_outputs_of_both_paths_agree(logs, tmp_path):
    path = logs["csv"]
    mem = characterize_path(path, out_of_core=False, **OPTIONS)
    ooc = characterize_path(path, out_of_core=True, chunk_samples=10_007, **OPTIONS)
    write_outputs(mem, tmp_path / "mem", plot=False)
    written = write_outputs(ooc, tmp_path / "ooc", plot=True)
    kalibr = {"kalibr_imu.yaml"} if "accelerometer_noise_density" in ooc.kalibr else set()  # Kalibr needs both
    assert {p.name for p in written} == {"characterization.json", "allan.csv", "allan.png"} | kalibr
    a = pd.read_csv(tmp_path / "mem" / "allan.csv")
    b = pd.read_csv(tmp_path / "ooc" / "allan.csv")
    pd.testing.assert_frame_equal(a, b, rtol=1e-8)  # written with 10 significant digits
    doc = json.loads((tmp_path / "ooc" / "characterization.json").read_text())
    assert doc["processing"]["mode"] == "out-of-core" and doc["processing"]["reason"] == "asked for"
    assert (tmp_path / "ooc" / "allan.png").stat().st_size > 10_000


def test_axes_and_a_stated_rate_without_stamps(tmp_path):
    frame = _frame(30_000).drop(columns=["t [s]"])
    path = tmp_path / "notime.csv"
    frame.to_csv(path, index=False, float_format="%.17g")
    read = {"sample_rate": 100.0}
    mem = characterize(read_imu_log(path, **read, axes="xz"), outliers="exclude")
    ooc = characterize_path(path, read_options=read, axes="xz", out_of_core=True, chunk_samples=999,
                            outliers="exclude")
    assert ooc.log.inferred["axes_selected"] == ["x", "z"] == mem.log.inferred["axes_selected"]
    assert set(ooc.axes) == {("gyro", "x"), ("accel", "x"), ("accel", "z")}
    _assert_same(mem, ooc, stamps=False)


def test_the_automatic_choice_follows_the_memory_budget(logs):
    path = logs["parquet"]
    small = characterize_path(path, memory_limit=1 << 20, **OPTIONS)  # 1 MiB: nothing fits
    big = characterize_path(path, memory_limit=1 << 40, **OPTIONS)
    assert small.processing["mode"] == "out-of-core" and "exceeds the memory budget" in small.processing["reason"]
    assert big.processing["mode"] == "in-memory" and "fits the memory budget" in big.processing["reason"]
    # the Parquet footer's row count is exact
    assert small.processing["estimated_samples"] == pq.ParquetFile(path).metadata.num_rows
    plan = memory_plan(logs["csv"], memory_limit=1 << 40)
    # a CSV's row count from the size of its lines: within a few per cent of the truth here
    assert abs(plan["estimated_samples"] / 60_000 - 1) < 0.05
    with pytest.raises(OptionError, match="memory_limit"):
        memory_plan(path, memory_limit=-5)


def test_raw_logs_are_read_whole(tmp_path, write_simulated_log):
    n = 3_000
    path = write_simulated_log(tmp_path, "raw", np.zeros((n, 3)), DT, bias=[0.1, -0.2, 0.3],
                               temperature=np.full(n, 25.0), acceleration=[0.0, 0.0, 1.0],
                               noise=GyroNoise.from_datasheet(angle_random_walk=0.6), seed=3)
    with pytest.raises(OptionError, match="raw log is read whole"):
        characterize_path(path, out_of_core=True)
    char = characterize_path(path, memory_limit=1 << 20)  # over the budget, but read whole: said so
    assert char.processing["mode"] == "in-memory" and "raw log is read whole" in char.processing["reason"]
    assert "exceeds the memory budget" in char.processing["reason"]


def test_command_line_out_of_core_and_max_memory(logs, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["characterize", str(logs["parquet"]), "--out", str(out), "--gaps", "split", "--no-plot",
                 "--max-memory", "1", "--quiet"]) == 0
    doc = json.loads((out / "characterization.json").read_text())
    assert doc["processing"]["mode"] == "out-of-core" and "exceeds the memory budget" in doc["processing"]["reason"]
    assert main(["characterize", str(logs["parquet"]), "--out", str(tmp_path / "b"), "--max-memory", "-3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--max-memory" in err[0]


def test_gaps_refused_alike(logs):
    # the default policy: the same one-line refusal (count, dropped samples, the line of the first gap)
    messages = []
    for ooc in (False, True):
        with pytest.raises(InputError) as err:
            characterize_path(logs["csv"], out_of_core=ooc)
        messages.append(str(err.value))
    # the first gap ends at sample 10000: line 10002 (the header is line 1)
    assert messages[0] == messages[1] and "line 10002" in messages[0] and "gap(s)" in messages[0]


def test_gaps_ignored_and_saturated_counts_alike(tmp_path):
    # a log in counts (int16, 131 LSB/(deg/s)) whose x axis sits at full scale for a while, and a gap
    # treated as contiguous: the same saturation note and the same result on both paths
    t, g, _ = _signals(30_000)
    counts = np.clip(np.rint(g * 131.0), -32768, 32767)
    counts[5_000:5_050, 0] = 32767  # pinned: clipped readings
    path = tmp_path / "counts.csv"
    pd.DataFrame({"t [s]": t, "gx": counts[:, 0], "gy": counts[:, 1]}).to_csv(path, index=False)
    read = {"units": "counts", "sensitivity": 131.0}
    mem = characterize(read_imu_log(path, **read), gaps="ignore")
    ooc = characterize_path(path, read_options=read, out_of_core=True, chunk_samples=3_001, gaps="ignore")
    assert any("50 sample(s) at the int16 full scale" in n for n in ooc.notes)
    assert ooc.gaps.policy == "ignore" and ooc.samples == t.size
    _assert_same(mem, ooc)


# ---------------------------------------------------------------------------
# ROS 1 bags in bounded memory: read chunk by chunk, in rosbags' own order


def test_a_ros1_bag_is_read_chunk_by_chunk_in_rosbags_order(tmp_path):
    # gyrolab reads a ROS 1 bag by its chunks, not through rosbags' index of every message (about 170 bytes
    # a message: bench/bench_ros.py measures the memory). Reference: rosbags' own indexed reader on the
    # same bag, message for message. The bag has what the order depends on: many small chunks that overlap
    # in time (stamps written out of order), lz4 compression, two publishers of /imu with equal stamps
    # (ties: rosbags orders them by connection, then by chunk and position) and a second topic in between.
    from rosbags.rosbag1 import Reader, Writer
    from rosbags.typesys import Stores, get_typestore

    from gyrolab.io.ros import open_imu_topic

    store = get_typestore(Stores.ROS1_NOETIC)
    types = store.types
    rng = np.random.default_rng(SEED)
    path = tmp_path / "mixed.bag"
    n = 3000
    stamps = 10**9 + np.arange(n, dtype=np.int64) * 10_000_000
    order = np.argsort(np.arange(n) + rng.normal(0.0, 40.0, n))  # locally shuffled: chunks overlap in time
    writer = Writer(path)
    writer.set_compression(Writer.CompressionFormat.LZ4)
    writer.chunk_threshold = 4096  # about 15 messages a chunk
    with writer:
        imu_a = writer.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=store, callerid="/a")
        imu_b = writer.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=store, callerid="/b")
        other = writer.add_connection("/other", "std_msgs/msg/String", typestore=store)
        for k, i in enumerate(order):
            ns = int(stamps[i])
            t = types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
            both = (imu_b, imu_a) if i % 14 == 0 else (imu_a, imu_b)  # a tie, in either order in the chunk
            for conn in both if i % 7 == 0 else ((imu_a,) if k % 2 else (imu_b,)):
                w = rng.standard_normal(3)
                msg = types["sensor_msgs/msg/Imu"](
                    header=types["std_msgs/msg/Header"](seq=k, stamp=t, frame_id="imu"),
                    orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=np.zeros(9),
                    angular_velocity=types["geometry_msgs/msg/Vector3"](x=w[0], y=w[1], z=w[2]),
                    angular_velocity_covariance=np.zeros(9),
                    linear_acceleration=types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=9.8),
                    linear_acceleration_covariance=np.zeros(9),
                )
                writer.write(conn, ns, store.serialize_ros1(msg, "sensor_msgs/msg/Imu"))
            if k % 5 == 0:
                writer.write(other, ns, store.serialize_ros1(types["std_msgs/msg/String"](data=str(k)),
                                                             "std_msgs/msg/String"))

    with Reader(path) as stock:
        assert len(stock.chunk_infos) > 100
        imu = [c for c in stock.connections if c.topic == "/imu"]
        expected = [(c.id, t, bytes(d)) for c, t, d in stock.messages(connections=imu)]
        everything = [(c.id, t, bytes(d)) for c, t, d in stock.messages()]
        counts = {c.id: c.msgcount for c in stock.connections}
        # the stamps really are out of order across chunks, and ties across the two publishers exist
        assert sum(a.end_time > b.start_time for a, b in zip(stock.chunk_infos, stock.chunk_infos[1:])) > 50
    assert len({t for _, t, _ in expected}) < len(expected)

    reader, topic, conns, _ = open_imu_topic(path, "ros1-bag", "/imu", None, None)
    try:
        chunked = reader.readers[0]
        assert type(chunked) is not Reader and not chunked.indexes  # no index of every message kept
        assert {c.id: c.msgcount for c in chunked.connections} == counts
        assert [(c.id, t, bytes(d)) for c, t, d in reader.messages(connections=conns)] == expected
        assert [(c.id, t, bytes(d)) for c, t, d in chunked.messages()] == everything
    finally:
        reader.close()


# ---------------------------------------------------------------------------
# issue 23: spikes at the edges and in runs, and refused stamps, judged alike by both paths



def _spiky_log(tmp_path, spikes, n=30_000):
    """A CSV of _signals (spikes of its own at 20990 and 27113) with spikes added on gyro x at the given samples
    (of the log as read)."""
    t, g, a = _signals(n)
    g[spikes, 0] += 6.0 * (-1.0) ** np.arange(len(spikes))  # alternating: a run of them is a run of spikes
    path = tmp_path / "spiky.csv"
    pd.DataFrame({"t [s]": t, "gx [deg/s]": g[:, 0], "gy [deg/s]": g[:, 1], "ax [m/s^2]": a[:, 0]}).to_csv(
        path, index=False, float_format="%.17g")
    return path


def _both(path):
    mem = characterize(read_imu_log(path), **OPTIONS)
    ooc = characterize_path(path, out_of_core=True, chunk_samples=4_099, **OPTIONS)
    return mem, ooc


def test_spikes_at_the_edges_of_the_segment_alike(tmp_path):
    # the analysed segment runs from sample 10000 (after the gap) to the last: spikes on both of its edges
    n = 30_000
    mem, ooc = _both(_spiky_log(tmp_path, [10_000, n - 1], n))
    assert ooc.gaps.segment == (10_000, n)
    assert mem.outliers[("gyro", "x")].index.tolist() == [10_000, 20_990, 27_113, n - 1]  # and _signals' own
    _assert_same(mem, ooc)


def test_a_run_of_spikes_is_replaced_alike(tmp_path):
    # three alternating spikes near the segment's start: replaced in memory; out of core each was replaced from
    # a window of five samples, refused for a spike at the window's edge ("sample 4 and all its neighbours")
    mem, ooc = _both(_spiky_log(tmp_path, [10_002, 10_003, 10_004]))
    assert mem.outliers[("gyro", "x")].index.tolist()[:3] == [10_002, 10_003, 10_004]
    _assert_same(mem, ooc)


def test_spikes_that_cannot_be_replaced_are_refused_alike_naming_the_file_and_axis(tmp_path):
    path = _spiky_log(tmp_path, list(range(12_000, 12_006)))  # six in a row: longer than a glitch (five at most)
    messages = []
    for ooc in (False, True):
        with pytest.raises(InputError) as err:
            characterize_path(path, out_of_core=ooc, chunk_samples=4_099, **OPTIONS)
        messages.append(str(err.value))
    assert messages[0] == messages[1]
    assert messages[0].startswith(f"{path}: gyro x: samples 2000..2005 (6 in a row) are all spikes: longer than")


def test_scattered_stamps_are_refused_alike_naming_the_line(tmp_path):
    # from sample 2345 on, intervals of 0.6, 1.0 or 1.3 times 10 ms: 28 % RMS, no gaps
    n = 20_000
    rng = np.random.default_rng(SEED)
    spread = np.where(np.arange(n - 1) < 2_344, 1.0, rng.choice([0.6, 1.0, 1.3], n - 1, p=[0.35, 0.3, 0.35]))
    d = DT * spread * (1.0 + 0.01 * rng.uniform(-1, 1, n - 1))
    d[2_344] = 0.5 * DT
    path = tmp_path / "scattered.csv"
    pd.DataFrame({"t [s]": np.concatenate([[0.0], np.cumsum(d)]), "gx [deg/s]": rng.standard_normal(n)}).to_csv(
        path, index=False, float_format="%.17g")
    messages = []
    for ooc in (False, True):
        with pytest.raises(InputError) as err:
            characterize_path(path, out_of_core=ooc, chunk_samples=4_099, **OPTIONS)
        # the numbers that follow from the median interval, which the streaming check bounds
        text = re.sub(r"median interval [0-9.e+-]+ s( \(within [0-9.e+-]+ s\))?", "median interval M s",
                      str(err.value))
        messages.append(re.sub(r"\(ratio [0-9.e+-]+\)", "(ratio R)", text))
    assert messages[0] == messages[1]
    assert messages[0].startswith(f"{path}, line 2347: the sample intervals scatter by more than 25%")
    assert "the first irregular interval ends at sample 2345)" in messages[0]


def test_a_bag_whose_header_stamps_do_not_increase_is_refused_alike_in_its_own_words(tmp_path):
    # one front end, one verdict on the stamps: a ROS bag's refusal names header.stamp and the receive time
    # as the way out on both paths (the in-memory reader said so; the block path said "timestamp of sample")
    n = 3_000
    t = np.arange(n) * DT
    t[1_800] = t[1_799]  # a stamp that repeats the one before (the bag is in receive order, = header.stamp here)
    path = write_imu_bag(tmp_path / "back.bag", t, np.random.default_rng(SEED).normal(0.0, 0.1, (n, 3)))
    messages = []
    for ooc in (False, True):
        with pytest.raises(InputError) as err:
            characterize_path(path, out_of_core=ooc, chunk_samples=1_000)
        messages.append(re.sub(r"median interval [0-9.e+-]+ s( \(within [0-9.e+-]+ s\))?", "median interval M s",
                               str(err.value)))
    assert messages[0] == messages[1]
    assert messages[0].startswith(f"{path}: header.stamp of message 1800 (17.99 s) repeats the one before")
    assert messages[0].endswith("pass time_column='receive' to use the bag's receive times instead")

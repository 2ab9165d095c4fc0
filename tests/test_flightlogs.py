"""Flight controllers' logs: PX4 ULog (``.ulg``) and ArduPilot DataFlash (``.bin``) read back exactly.

The logs are written here byte by byte from the formats' specifications (ULog: the 16-byte header,
then flag bits, format, subscription and data messages, https://docs.px4.io/main/en/dev_log/ulog_file_format.html;
DataFlash: ``A3 95 <type>`` messages, the first ones ``FMT`` messages stating the others' layouts, as
ArduPilot's AP_Logger writes them), not with the readers' libraries, so the readers (pyulog, pymavlink)
are checked against an independent writer. The values written are float32 (as both formats store
them), so the expected values are those float32 numbers in float64, converted to deg/s: equal exactly.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import struct
import subprocess
import sys
import threading

import numpy as np
import pytest

pytest.importorskip("pyulog")
pytest.importorskip("pymavlink")

from gyrolab import cli  # noqa: E402
from gyrolab.errors import InputError, OptionError  # noqa: E402
from gyrolab.io import detect_format, iter_imu_chunks, read_imu_log  # noqa: E402
from gyrolab.thermal_log import read_thermal_log  # noqa: E402

# --------------------------------------------------------------------------- ULog, by its specification

GYRO_FIELDS = ("uint64_t timestamp;uint64_t timestamp_sample;uint32_t device_id;float x;float y;float z;"
               "float temperature;uint32_t error_count;uint8_t[3] clip_counter;uint8_t samples;")
GYRO_STRUCT = struct.Struct("<QQIffffI3BB")
ACCEL_FIELDS = "uint64_t timestamp;uint64_t timestamp_sample;uint32_t device_id;float x;float y;float z;float temperature;"
ACCEL_STRUCT = struct.Struct("<QQIffff")


def _ulog_message(kind, payload):
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def write_ulog(path, instances, accel=None):
    """A ULog with ``sensor_gyro`` instances (multi_id -> dict of stamps [us], x, y, z [rad/s], temperature
    [degC]) and optionally ``sensor_accel`` ones (same keys, x, y, z [m/s^2]); messages interleaved in time."""
    out = bytearray(b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 0))
    out += _ulog_message("B", bytes(16) + struct.pack("<3Q", 0, 0, 0))  # flag bits: no flags, nothing appended
    out += _ulog_message("I", b"\x0echar[4] sys_name" + b"PX4\x00")
    out += _ulog_message("F", ("sensor_gyro:" + GYRO_FIELDS).encode())
    if accel:
        out += _ulog_message("F", ("sensor_accel:" + ACCEL_FIELDS).encode())
    streams = []
    for msg_id, (multi_id, d) in enumerate(sorted(instances.items())):
        out += _ulog_message("A", struct.pack("<BH", multi_id, msg_id) + b"sensor_gyro")
        for k, t in enumerate(d["stamps"]):
            body = GYRO_STRUCT.pack(int(t), int(t), 2621474 + multi_id, d["x"][k], d["y"][k], d["z"][k],
                                    d["temperature"][k], 0, 0, 0, 0, 1)
            streams.append((int(t), msg_id, body))
    for msg_id, (multi_id, d) in enumerate(sorted((accel or {}).items()), start=len(instances)):
        out += _ulog_message("A", struct.pack("<BH", multi_id, msg_id) + b"sensor_accel")
        for k, t in enumerate(d["stamps"]):
            body = ACCEL_STRUCT.pack(int(t), int(t), 1, d["x"][k], d["y"][k], d["z"][k], d["temperature"][k])
            streams.append((int(t), msg_id, body))
    for _, msg_id, body in sorted(streams, key=lambda s: (s[0], s[1])):
        out += _ulog_message("D", struct.pack("<H", msg_id) + body)
    path.write_bytes(bytes(out))
    return path


# --------------------------------------------------------------------------- DataFlash, by its specification

FMT_STRUCT = struct.Struct("<BB4s16s64s")
IMU_TYPE = 77
IMU_FORMAT, IMU_COLUMNS = "QBffffffIIfBBHH", "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz"
IMU_STRUCT = struct.Struct("<" + IMU_FORMAT)


def _fmt(mtype, name, fmt, columns, length):
    return b"\xa3\x95\x80" + FMT_STRUCT.pack(mtype, length, name.encode(), fmt.encode(), columns.encode())


def write_dataflash(path, instances):
    """A DataFlash log of IMU messages (instance -> dict of stamps [us], x, y, z [rad/s], ax, ay, az [m/s^2],
    temperature [degC]), the instances' messages interleaved in time."""
    out = bytearray(_fmt(0x80, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns", 89))
    out += _fmt(IMU_TYPE, "IMU", IMU_FORMAT, IMU_COLUMNS, 3 + IMU_STRUCT.size)
    rows = []
    for i, d in instances.items():
        for k, t in enumerate(d["stamps"]):
            rows.append((int(t), i, IMU_STRUCT.pack(int(t), i, d["x"][k], d["y"][k], d["z"][k], d["ax"][k],
                                                    d["ay"][k], d["az"][k], 0, 0, d["temperature"][k], 1, 1,
                                                    1000, 1000)))
    for _, _, body in sorted(rows, key=lambda r: (r[0], r[1])):
        out += bytes([0xA3, 0x95, IMU_TYPE]) + body
    path.write_bytes(bytes(out))
    return path


# --------------------------------------------------------------------------- the values written

def series(seed, n, *, rate=100.0, t0=15.0, t1=45.0, slope=0.0, noise=0.05):
    """Stamps [us] at `rate` [Hz] (from an arbitrary boot time), rates [rad/s] as float32 with a bias of
    `slope` (deg/s)/degC about 25 degC and white noise `noise` [deg/s], a linear temperature ramp, and
    accelerations [m/s^2] near 1 g, all float32."""
    rng = np.random.default_rng(seed)
    temperature = np.linspace(t0, t1, n).astype(np.float32)
    bias = slope * (temperature.astype(np.float64) - 25.0)
    d = {"stamps": 5_000_000 + np.arange(n, dtype=np.int64) * int(round(1e6 / rate)), "temperature": temperature}
    for axis in "xyz":
        d[axis] = np.radians(bias + noise * rng.standard_normal(n)).astype(np.float32)
    for axis, g in zip(("ax", "ay", "az"), (0.0, 0.0, -9.80665)):
        d[axis] = (g + 0.02 * rng.standard_normal(n)).astype(np.float32)
    return d


def expected_gyro(d):
    return {a: np.degrees(d[a].astype(np.float64)) for a in "xyz"}


def expected_time(d):
    return (d["stamps"] - d["stamps"][0]).astype(np.float64) * 1e-6


# --------------------------------------------------------------------------- reading back

def test_ulog_read_back_exactly_with_temperature_and_accel(tmp_path):
    d = series(1, 3000)
    acc = {k: d[k] for k in ("stamps", "temperature")} | {a: d["a" + a] for a in "xyz"}
    path = write_ulog(tmp_path / "flight.ulg", {0: d}, accel={0: acc})
    assert detect_format(path) == "px4-ulog"
    log = read_imu_log(path)
    for axis, values in expected_gyro(d).items():
        np.testing.assert_array_equal(log.gyro[axis], values)
        np.testing.assert_array_equal(log.accel[axis], acc[axis].astype(np.float64))
    np.testing.assert_array_equal(log.temperature, d["temperature"].astype(np.float64))
    np.testing.assert_array_equal(log.time, expected_time(d))
    assert log.sample_rate == pytest.approx(100.0)
    assert log.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert log.inferred["multi_id"] == 0 and log.inferred["device_id"] == 2621474 and log.inferred["time_source"].startswith("sensor_gyro.timestamp_sample")


def test_dataflash_read_back_exactly_with_temperature_and_accel(tmp_path):
    d = series(2, 3000)
    path = write_dataflash(tmp_path / "flight.bin", {0: d})
    assert detect_format(path) == "ardupilot-dataflash"
    log = read_imu_log(path)
    for axis, values in expected_gyro(d).items():
        np.testing.assert_array_equal(log.gyro[axis], values)
        np.testing.assert_array_equal(log.accel[axis], d["a" + axis].astype(np.float64))
    np.testing.assert_array_equal(log.temperature, d["temperature"].astype(np.float64))
    np.testing.assert_array_equal(log.time, expected_time(d))
    assert log.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("kind", ["ulog", "dataflash"])
def test_blocks_concatenated_are_the_whole_read(tmp_path, kind):
    d = series(3, 1000)
    path = (write_ulog(tmp_path / "f.ulg", {0: d}) if kind == "ulog"
            else write_dataflash(tmp_path / "f.bin", {0: d}))
    whole = read_imu_log(path)
    with iter_imu_chunks(path, chunk_samples=300) as blocks:
        parts = list(blocks)
        sha, _ = blocks.files()
    assert [p.start for p in parts] == [0, 300, 600, 900]
    for axis in "xyz":
        np.testing.assert_array_equal(np.concatenate([p.gyro[axis] for p in parts]), whole.gyro[axis])
    np.testing.assert_array_equal(np.concatenate([p.temperature for p in parts]), whole.temperature)
    np.testing.assert_array_equal(np.concatenate([p.time for p in parts]), whole.time)
    assert sha == whole.sha256


@pytest.mark.parametrize("kind", ["ulog", "dataflash"])
def test_several_instances_refused_unless_one_is_chosen(tmp_path, kind):
    a, b = series(4, 500), series(5, 500)
    path = (write_ulog(tmp_path / "f.ulg", {0: a, 1: b}) if kind == "ulog"
            else write_dataflash(tmp_path / "f.bin", {0: a, 1: b}))
    with pytest.raises(InputError) as info:
        read_imu_log(path)
    assert "2" in str(info.value) and "instances" in str(info.value) and str(path) in str(info.value)
    assert "\n" not in str(info.value)
    log = read_imu_log(path, topic="1")
    np.testing.assert_array_equal(log.gyro["y"], expected_gyro(b)["y"])
    with pytest.raises(InputError, match="no .* instance 2"):
        read_imu_log(path, topic="2")
    with pytest.raises(OptionError):
        read_imu_log(path, topic="gyro")


def _message_ends(data, kind):
    """The offsets [bytes] where each message of a log written here ends, from the format's own framing
    (ULog: a 16-byte file header, then 2-byte size + 1-byte type + body; DataFlash: A3 95 <type> + the
    length its FMT message states), and how many gyro messages end at or before each."""
    ends, gyros = [], []
    n = 0
    if kind == "ulog":
        at = 16
        while at < len(data):
            size, mtype = struct.unpack_from("<HB", data, at)
            at += 3 + size
            n += mtype == ord("D")
            ends.append(at)
            gyros.append(n)
    else:
        lengths = {0x80: 89, IMU_TYPE: 3 + IMU_STRUCT.size}
        at = 0
        while at < len(data):
            mtype = data[at + 2]
            at += lengths[mtype]
            n += mtype == IMU_TYPE
            ends.append(at)
            gyros.append(n)
    return ends, gyros


@pytest.mark.parametrize("kind", ["ulog", "dataflash"])
def test_a_log_cut_mid_message_is_read_up_to_its_last_whole_message(tmp_path, kind):
    """A log cut off at any byte after its first few gyro messages (a vehicle that lost power while logging)
    gives exactly the messages that end before the cut, and one note naming the bytes dropped and the offset
    they start at: the messages' own framing (_message_ends) is the reference."""
    d = series(6, 400)
    path = (write_ulog(tmp_path / "f.ulg", {0: d}) if kind == "ulog"
            else write_dataflash(tmp_path / "f.bin", {0: d}))
    full = path.read_bytes()
    ends, gyros = _message_ends(full, kind)
    assert ends[-1] == len(full) and gyros[-1] == 400
    body = 3 + (2 + GYRO_STRUCT.size if kind == "ulog" else IMU_STRUCT.size)
    # inside the last message's body, its header, part of its header; in the middle; just after a few messages
    cuts = [len(full) - 7, len(full) - body + 3, len(full) - body + 2, len(full) - body + 1, len(full) // 2 + 5,
            ends[gyros.index(3)] + 10]
    for cut in cuts:
        path.write_bytes(full[:cut])
        last = max(e for e in ends if e <= cut)  # where the last whole message ends
        n = gyros[ends.index(last)]
        log = read_imu_log(path)
        assert log.n_samples == n, cut
        for axis, values in expected_gyro(d).items():
            np.testing.assert_array_equal(log.gyro[axis], values[:n])
        np.testing.assert_array_equal(log.temperature, d["temperature"][:n].astype(np.float64))
        np.testing.assert_array_equal(log.time, expected_time(d)[:n])
        notes = [str(x) for x in log.inferred["notes"]]
        said = [x for x in notes if "cut short" in x]
        assert len(said) == 1 and f"the last {cut - last} bytes, from byte {last} of {cut}, were dropped" in said[0]
        assert log.sha256 == hashlib.sha256(full[:cut]).hexdigest()  # the file's bytes, all of them
    path.write_bytes(full)
    assert not any("cut short" in str(x) for x in read_imu_log(path).inferred["notes"])  # a whole log: no note


@pytest.mark.parametrize("kind", ["ulog", "dataflash"])
def test_a_log_cut_before_its_first_gyro_message_or_with_a_bad_header_is_refused(tmp_path, kind):
    d = series(6, 50)
    path = (write_ulog(tmp_path / "f.ulg", {0: d}) if kind == "ulog"
            else write_dataflash(tmp_path / "f.bin", {0: d}))
    full = path.read_bytes()
    ends, gyros = _message_ends(full, kind)
    first = ends[gyros.index(1)] - (3 + (2 + GYRO_STRUCT.size if kind == "ulog" else IMU_STRUCT.size))
    for cut in (ends[0] + 5, first + 4):  # inside the definitions; inside the first gyro message
        path.write_bytes(full[:cut])
        with pytest.raises(InputError) as info:
            read_imu_log(path)
        message = str(info.value)
        assert message.startswith(str(path)) and "\n" not in message
        assert "cut short" in message and f" of {cut}" in message and "at byte " in message
    path.write_bytes(b"XXXX" + full[4:])  # a bad header: not the format
    with pytest.raises(InputError, match="is not a"):
        read_imu_log(path)


def test_a_ulog_damaged_mid_file_is_not_taken_for_a_cut_one(tmp_path):
    """Damaged bytes at a message boundary in the middle whose size runs past the end of the file (0xffff, a
    type no ULog message has) look to the parser like a log cut there: refused, naming the byte offset, not
    read as half a log."""
    d = series(12, 400)
    path = write_ulog(tmp_path / "f.ulg", {0: d})
    full = bytearray(path.read_bytes())
    ends, _ = _message_ends(bytes(full), "ulog")
    at = ends[len(ends) // 2]
    full[at:at + 3] = b"\xff\xff\x07"
    path.write_bytes(bytes(full))
    with pytest.raises(InputError) as info:
        read_imu_log(path)
    message = str(info.value)
    assert message.startswith(f"{path}: is damaged at byte {at} of {len(full)}") and "\n" not in message
    # a data size no format has: the parser then reads on from a wrong boundary, and is stopped where the
    # bytes it takes for a header claim more than the file holds (within a message or two of the damage)
    full[at:at + 3] = struct.pack("<HB", 2 + GYRO_STRUCT.size + 1, ord("D"))
    path.write_bytes(bytes(full))
    with pytest.raises(InputError, match=r"is damaged at byte (\d+) ") as info:
        read_imu_log(path)
    where = int(re.search(r"is damaged at byte (\d+) ", str(info.value)).group(1))
    assert at <= where <= at + 2 * (3 + 2 + GYRO_STRUCT.size)


def test_thermal_says_the_cut_in_one_note(tmp_path, capsys):
    d = series(11, 6000, slope=0.01)
    path = write_dataflash(tmp_path / "f.bin", {0: d})
    path.write_bytes(path.read_bytes()[:-20])
    assert cli.main(["thermal", str(path), "--out", str(tmp_path / "t"), "--no-plot"]) == 0
    printed = [line for line in capsys.readouterr().out.splitlines() if "cut short" in line]
    assert len(printed) == 1 and printed[0].startswith("note: the file ends inside a message")
    body = json.loads((tmp_path / "t" / "thermal.json").read_text())
    assert body["log"]["samples"] == 5999 and any("cut short" in n for n in body["log"]["notes"])


def test_not_a_flight_log_and_no_gyro_refused(tmp_path):
    for name in ("junk.ulg", "junk.bin"):
        path = tmp_path / name
        path.write_bytes(b"time,gx\n0,1\n" * 50)
        with pytest.raises(InputError, match="is not a"):
            read_imu_log(path)
    empty = tmp_path / "empty.bin"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match="is empty"):
        read_imu_log(empty)
    no_gyro = tmp_path / "nogyro.ulg"
    no_gyro.write_bytes(b"ULog\x01\x12\x35\x01" + bytes(8) + _ulog_message("B", bytes(40))
                        + _ulog_message("F", ("sensor_accel:" + ACCEL_FIELDS).encode()))
    with pytest.raises(InputError, match="no sensor_gyro"):
        read_imu_log(no_gyro)


def test_table_options_refused_for_a_flight_log(tmp_path):
    path = write_dataflash(tmp_path / "f.bin", {0: series(7, 200)})
    with pytest.raises(OptionError) as info:
        read_imu_log(path, units="deg/s")
    assert info.value.parameter == "units"


# --------------------------------------------------------------------------- the commands, end to end

@pytest.mark.parametrize("kind", ["ulog", "dataflash"])
def test_characterize_and_thermal_end_to_end(tmp_path, capsys, kind):
    slope = 0.01  # the simulated bias's temperature coefficient [(deg/s)/degC]
    d = series(8, 12_000, slope=slope)
    path = (write_ulog(tmp_path / "f.ulg", {0: d}) if kind == "ulog"
            else write_dataflash(tmp_path / "f.bin", {0: d}))
    out = tmp_path / "char"
    assert cli.main(["characterize", str(path), "--out", str(out), "--no-plot", "-q"]) == 0
    body = json.loads((out / "characterization.json").read_text())
    assert hashlib.sha256(path.read_bytes()).hexdigest() in json.dumps(body)
    therm = tmp_path / "therm"
    assert cli.main(["thermal", str(path), "--out", str(therm), "--no-plot", "-q"]) == 0
    fit = json.loads((therm / "thermal.json").read_text())
    assert read_thermal_log(path).temperature.size == 12_000
    x = fit["thermal"]["axes"]["x"]
    # the slope at 25 degC within 5 of its stated sigmas of the truth (white noise 0.05 deg/s over 12000
    # samples and 30 degC: a sigma of about 1e-4 (deg/s)/degC as stated, so a slope 5 % off fails)
    assert abs(x["slope_at_25degC_dps_per_degC"] - slope) < 5 * x["slope_at_25degC_sigma_dps_per_degC"]
    assert x["slope_at_25degC_sigma_dps_per_degC"] < 0.05 * slope
    assert fit["log"]["format"] == ("px4-ulog" if kind == "ulog" else "ardupilot-dataflash")
    assert fit["log"]["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()


_WITHOUT_THE_EXTRA = """
import sys
sys.modules["pyulog"] = sys.modules["pymavlink"] = None
from gyrolab.cli import main
for log in sys.argv[1:3]:
    print(main(["characterize", log, "--out", sys.argv[3] + "/" + log[-3:], "--no-plot", "-q"]), file=sys.stderr)
"""


def test_without_the_extra_a_flight_log_says_what_to_install_in_one_line(tmp_path):
    d = series(9, 200)
    ulg, binary = write_ulog(tmp_path / "f.ulg", {0: d}), write_dataflash(tmp_path / "f.bin", {0: d})
    done = subprocess.run([sys.executable, "-c", _WITHOUT_THE_EXTRA, str(ulg), str(binary), str(tmp_path)],
                          capture_output=True, text=True, timeout=300)
    assert done.stderr.splitlines() == [
        "gyrolab: error: a PX4 ULog needs pyulog, which is not installed: pip install 'gyrolab[flight]'", "2",
        "gyrolab: error: an ArduPilot DataFlash log needs pymavlink, which is not installed: "
        "pip install 'gyrolab[flight]'", "2",
    ]


def test_unmatched_accel_and_missing_temperature_are_notes(tmp_path, capsys):
    d = series(10, 2000)
    d["temperature"] = np.full(2000, np.nan, dtype=np.float32)  # a driver that reports no temperature
    acc = {k: d[k][:1500] for k in ("stamps", "temperature")} | {a: d["a" + a][:1500] for a in "xyz"}
    path = write_ulog(tmp_path / "f.ulg", {0: d}, accel={0: acc})
    log = read_imu_log(path)
    assert log.accel == {} and log.temperature is None
    notes = " ".join(log.inferred["notes"])
    assert "accelerometer was left out" in notes and "temperature is NaN in every message" in notes
    assert cli.main(["thermal", str(path), "--out", str(tmp_path / "t"), "--no-plot", "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "records no temperature" in err[0] and str(path) in err[0]


# --------------------------------------------------------------------------- what the libraries print

def _characterize(path, out, capfd):
    """`gyrolab characterize PATH` (its summary and notes printed): (exit status, characterization.json, stdout,
    stderr), both streams as the process's file descriptors received them."""
    capfd.readouterr()
    status = cli.main(["characterize", str(path), "--out", str(out), "--no-plot", "--per-decade", "5"])
    printed = capfd.readouterr()
    body = json.loads((out / "characterization.json").read_text()) if status == 0 else None
    return status, body, printed.out, printed.err


def test_damaged_bytes_inside_a_dataflash_log_are_one_note_and_nothing_of_pymavlinks_on_our_output(tmp_path, capfd):
    """25 bytes that start no message between two messages in the middle: pymavlink's compiled indexer
    writes a 'bad header' line for each to the process's standard error (its Python part a 'Skipped'
    line); none reaches gyrolab's stdout or stderr, every message is read (it finds the next header),
    and one note says 25 bytes from that byte, on the terminal and in the JSON."""
    d = series(13, 4000)
    path = write_dataflash(tmp_path / "f.bin", {0: d})
    full = path.read_bytes()
    ends, _ = _message_ends(full, "dataflash")
    at = ends[len(ends) // 2]
    path.write_bytes(full[:at] + b"\x11" * 25 + full[at:])
    status, body, out, err = _characterize(path, tmp_path / "o", capfd)
    assert status == 0 and err == "", err
    assert "bad header" not in out and "Skipped" not in out
    said = f"pymavlink skipped 25 byte(s) that start no message, in 1 stretch(es) from byte {at} of {len(full) + 25}"
    assert [line for line in out.splitlines() if "pymavlink" in line] == [
        f"note: {said} (damaged bytes: any message they held is lost)"]
    assert sum(said in n for n in body["notes"]) == 1, body["notes"]
    log = read_imu_log(path)
    for axis, values in expected_gyro(d).items():
        np.testing.assert_array_equal(log.gyro[axis], values)  # the messages after the damage are all there


def test_a_dataflash_message_of_an_undefined_type_mid_file_says_how_much_was_not_read(tmp_path, capfd):
    """A header A3 95 naming a type no FMT message defines, in the middle: pymavlink's indexer stops there
    (the rest of the file is not indexed). The log is the messages before it, and the note says where it
    stopped and how many bytes were not read, rather than only that bytes were skipped."""
    d = series(14, 4000)
    path = write_dataflash(tmp_path / "f.bin", {0: d})
    full = path.read_bytes()
    ends, gyros = _message_ends(full, "dataflash")
    k = len(ends) // 2
    damaged = full[:ends[k]] + b"\xa3\x95\xee" + full[ends[k]:]
    path.write_bytes(damaged)
    status, body, out, err = _characterize(path, tmp_path / "o", capfd)
    assert status == 0 and err == "" and "unknown msg type" not in out, err
    stop = (f"stopped at byte {ends[k]} of {len(damaged)}, a message of type 0xee that no FMT message defines "
            f"(damaged bytes): the last {len(damaged) - ends[k]} bytes were not read")
    notes = [n for n in body["notes"] if n.startswith("pymavlink")]
    assert notes == [f"pymavlink {stop}"]  # the stop alone: the bytes it stopped at are no skipped stretch
    assert read_imu_log(path).n_samples == gyros[k]  # the IMU messages before the stop


def test_a_ulog_with_data_of_no_subscription_is_a_note_and_pyulogs_warning_stays_off_stdout(tmp_path, capfd):
    """A data message of a message id nothing subscribed, in the middle: pyulog prints a warning with
    Python's print on stdout; it is the corruption note, not a line of gyrolab's output."""
    d = series(15, 400)
    path = write_ulog(tmp_path / "f.ulg", {0: d})
    full = path.read_bytes()
    ends, _ = _message_ends(full, "ulog")
    at = ends[len(ends) // 2]
    path.write_bytes(full[:at] + _ulog_message("D", struct.pack("<H", 7) + b"\x11" * 8) + full[at:])
    status, body, out, err = _characterize(path, tmp_path / "o", capfd)
    assert status == 0 and err == "", err
    assert not any(line.startswith("Warning") for line in out.splitlines()), out
    notes = [n for n in body["notes"] if "pyulog" in n]
    assert len(notes) == 1 and "no subscription found for message id 7" in notes[0], body["notes"]
    assert [line for line in out.splitlines() if "pyulog" in line] == [f"note: {notes[0]}"]


def test_a_capture_in_a_reading_thread_keeps_the_librarys_lines_and_passes_another_threads_on(capfd):
    """The read runs in a thread while the main thread goes on (characterize.pipeline reads while numba
    starts): what the library prints there (Python's print; a compiled write to descriptor 2) is the
    capture's, what the main thread prints meanwhile, by print or on descriptor 1, still reaches the
    terminal, and the streams are given back."""
    from gyrolab.io.flight import captured_output

    before = sys.stdout, sys.stderr
    opened, written, got = threading.Event(), threading.Event(), {}

    def read():
        with captured_output(re.compile(r"bad header 0x[0-9a-f]{4} at \d+")) as lines:
            print("the library's print")
            os.write(2, b"bad header 0x1111 at 5\n")  # as pymavlink's compiled indexer writes it
            opened.set()
            written.wait(30)
        got["lines"] = lines

    reader = threading.Thread(target=read)
    reader.start()
    assert opened.wait(30)
    print("the main thread's line", flush=True)  # while the capture is open
    os.write(1, b"a line on descriptor 1\n")
    written.set()
    reader.join(30)
    out, err = capfd.readouterr()
    assert got["lines"] == ["the library's print", "bad header 0x1111 at 5"]
    assert "the main thread's line\n" in out and "a line on descriptor 1\n" in out, out
    assert "bad header" not in out + err and "library's" not in out + err
    assert (sys.stdout, sys.stderr) == before


def test_two_captures_in_two_threads_each_take_their_own_threads_prints_and_end_in_any_order(capsys):
    from gyrolab.io.flight import captured_output

    before = sys.stdout
    a_open, b_open, a_closed, got = threading.Event(), threading.Event(), threading.Event(), {}

    def first():
        with captured_output() as lines:
            print("A1")
            a_open.set()
            b_open.wait(30)
            print("A2")  # B's capture stands above A's now: A's print still A's
        got["A"] = lines
        a_closed.set()  # A ends while B's is open: out of turn

    def second():
        a_open.wait(30)
        with captured_output() as lines:
            print("B1")
            b_open.set()
            a_closed.wait(30)
            print("B2")
        got["B"] = lines

    threads = [threading.Thread(target=f) for f in (first, second)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert got == {"A": ["A1", "A2"], "B": ["B1", "B2"]}
    assert sys.stdout is before  # neither capture is left in place
    print("after")
    assert capsys.readouterr().out == "after\n"


_ENDS_MID_CAPTURE = """
import os, re, sys, threading, time
from gyrolab.io.flight import captured_output
opened = threading.Event()
def read():
    with captured_output(re.compile(r"bad header 0x[0-9a-f]{4} at [0-9]+")):
        os.write(2, b"bad header 0x1111 at 5\\n")
        opened.set()
        time.sleep(60)
threading.Thread(target=read, daemon=True).start()
opened.wait(30)
print("gyrolab: error: interrupted; previous outputs kept", file=sys.stderr)
print("the summary")
sys.exit(130)
"""


def test_a_process_that_ends_while_a_reading_thread_captures_still_says_its_last_lines():
    # Ctrl-C while pymavlink indexes in the reading thread (a daemon): the command's last lines, written
    # while descriptors 1 and 2 point at the capture's files, reach the terminal when the process ends
    done = subprocess.run([sys.executable, "-c", _ENDS_MID_CAPTURE], capture_output=True, text=True, timeout=120)
    assert done.returncode == 130
    assert done.stdout == "the summary\n" and done.stderr == "gyrolab: error: interrupted; previous outputs kept\n"


@pytest.mark.parametrize("printed, said", [
    # the compiled indexer's lines (one per byte), two stretches: 3 bytes from 100, 2 from 500
    (["bad header 0x1111 at 100", "bad header 0x1111 at 101", "bad header 0x11a3 at 102",
      "bad header 0x0000 at 500", "bad header 0x00a3 at 501", "Skipped 3 bad bytes in log at offset 100, type=x"],
     "pymavlink skipped 5 byte(s) that start no message, in 2 stretch(es) from byte 100 of 9000"),
    # its Python indexer's ('0x%02x 0x%02x'), and a line of neither kind quoted
    (["bad header 0x11 0x11 at 7", "DFFormat: Unsupported format char: 'X' in message FOO"],
     "pymavlink skipped 1 byte(s) that start no message, in 1 stretch(es) from byte 7 of 9000 (damaged bytes: "
     "any message they held is lost); printed \"DFFormat: Unsupported format char: 'X' in message FOO\""),
    (["Skipped 4 bad bytes in log at offset 60, type=(1, 2, 3) (prev=77)"],
     "pymavlink skipped 4 byte(s) that start no message, from byte 60 of 9000"),
    ([], None),
])
def test_the_damage_note_counts_what_pymavlink_printed(printed, said):
    from gyrolab.io.dataflash import damage_note

    note = damage_note(printed, 9000)
    assert note == said if said is None else note.startswith(said), note

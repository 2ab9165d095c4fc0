"""The raw log format (gyrolab.io.rawlog) and the committed logs (gyrolab.experiments, data/).

Round trip, the reader's error for every malformed case (file, line, column and
message asserted), immutability, and byte-for-byte regeneration of data/raw.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import stat

import numpy as np
import pandas as pd
import pytest

from gyrolab import experiments, paths
from gyrolab.errors import GyrolabError, InputError
from gyrolab.io import file_sha256
from gyrolab.io.rawlog import COLUMNS, FORMAT_ID, make_meta, read_raw_log, write_raw_log

DT = 0.1


def _frame(n=6):
    k = np.arange(n)
    return pd.DataFrame({
        "t_us": k * 100_000,
        "gx": -437 + k, "gy": 151 - k, "gz": np.full(n, -49),
        "ax": np.zeros(n, int), "ay": np.ones(n, int), "az": np.full(n, 256),
        "temp": -16000 + 280 * k,  # 25, 26, 27, ... degC
    })


def _meta(reference=False):
    return make_meta(DT, description="unit test", reference=reference,
                     provenance={"generator": "tests/test_rawlog.py", "seed": 1})


def _reference(frame):
    return pd.DataFrame({"t_us": frame["t_us"], "commanded_rate_dps": 0.6 * frame["t_us"] / 1e6})


@pytest.fixture
def log(tmp_path):
    frame = _frame()
    write_raw_log(tmp_path / "run", frame, _meta(reference=True), _reference(frame), read_only=False)
    return tmp_path / "run"


# -------------------------------------------------------------- round trip


def test_round_trip(tmp_path):
    frame = _frame()
    meta = _meta(reference=True)
    written = write_raw_log(tmp_path / "run", frame, meta, _reference(frame))
    assert sorted(p.name for p in written) == ["run.csv", "run.meta.json", "run.reference.csv"]
    raw = read_raw_log(tmp_path / "run.csv")
    assert raw.format == "gyrolab-raw-log" and raw.path.name == "run.csv"
    assert raw.meta == meta
    assert raw.n_samples == 6 and raw.dt == DT  # the meta file's period exactly, not a median of differences
    assert raw.timing.jitter_std == 0.0 and raw.timing.n_gaps == 0
    np.testing.assert_array_equal(raw.time, frame["t_us"].to_numpy() / 1e6)
    for axis in "xyz":  # counts / sensitivity, one division each: exact
        np.testing.assert_array_equal(raw.rate(axis), frame[f"g{axis}"].to_numpy() / 131.0)
        np.testing.assert_array_equal(raw.accel[axis], frame[f"a{axis}"].to_numpy() / 256.0 * 9.80665)  # m/s^2
    np.testing.assert_allclose(raw.accel_g("z"), 1.0, rtol=2e-16)  # 256 LSB/g; m/s^2 and back: one rounding
    # MPU-3050: T = 35 + (raw + 13200) / 280, so -16000 -> 25 degC and each 280 LSB is 1 degC
    np.testing.assert_allclose(raw.temperature, 25.0 + np.arange(6), rtol=0, atol=1e-12)
    np.testing.assert_allclose(raw.reference, 0.06 * np.arange(6), rtol=0, atol=1e-12)  # 6 decimals written
    assert set(raw.files) == {"run.csv", "run.meta.json", "run.reference.csv"}
    # the stem works as well as the .csv path
    np.testing.assert_array_equal(read_raw_log(tmp_path / "run").rate("x"), raw.rate("x"))
    with pytest.raises(InputError, match="no gyro axis 'w'; the log has x, y, z"):
        raw.rate("w")


def test_stated_sample_rate_is_checked_or_replaces_the_stamps(log):
    assert read_raw_log(log, sample_rate=10.0).timing.expected_rate == 10.0
    with pytest.raises(InputError, match="sample rate"):
        read_raw_log(log, sample_rate=11.0)  # 10 % off the meta file's 10 Hz
    unstamped = read_raw_log(log, sample_rate=20.0, time_column="none")
    assert unstamped.timestamps is None and unstamped.dt == 0.05
    np.testing.assert_array_equal(unstamped.time, np.arange(6) * 0.05)
    with pytest.raises(GyrolabError, match="time_column='none' needs sample_rate in Hz"):
        read_raw_log(log, time_column="none")


def test_files_are_exact_text(tmp_path):
    frame = _frame(2)
    write_raw_log(tmp_path / "run", frame, _meta())
    csv = (tmp_path / "run.csv").read_bytes()
    assert csv == b"t_us,gx,gy,gz,ax,ay,az,temp\n0,-437,151,-49,0,1,256,-16000\n100000,-436,150,-49,0,1,256,-15720\n"
    text = (tmp_path / "run.meta.json").read_text()
    meta = json.loads(text)
    assert text.endswith("}\n") and text == json.dumps(meta, sort_keys=True, indent=2) + "\n"
    assert str(tmp_path) not in text  # no absolute paths
    assert meta["format"] == FORMAT_ID and meta["reference"] is None
    assert set(meta["columns"]) == set(COLUMNS)
    assert all({"unit", "description"} <= set(v) for v in meta["columns"].values())


def test_written_logs_are_read_only_and_never_overwritten(tmp_path):
    frame = _frame()
    paths_written = write_raw_log(tmp_path / "run", frame, _meta())
    for p in paths_written:
        assert stat.S_IMODE(os.stat(p).st_mode) == 0o444
    with pytest.raises(InputError, match=r"run\.csv: exists already; raw data are immutable"):
        write_raw_log(tmp_path / "run", frame, _meta())
    # one existing file blocks the whole log: nothing else is written
    (tmp_path / "other.meta.json").write_text("{}")
    with pytest.raises(InputError, match=r"other\.meta\.json: exists already"):
        write_raw_log(tmp_path / "other", frame, _meta())
    assert not (tmp_path / "other.csv").exists()


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda f: f.assign(gx=f.gx.astype(float)), "frame column 'gx' has dtype float64, expected integers"),
        (lambda f: f.drop(columns="temp"), r"missing \['temp'\]"),
        (lambda f: f.assign(gy=40000), r"40000 is outside the int16 range -32768..32767 \(row 0\)"),
        (lambda f: f.assign(t_us=f.t_us * 2),
         r"t_us steps by 200000 us .* \(row 1\), but the sample period is 100000 us"),
    ],
)
def test_writer_checks_the_frame(tmp_path, change, match):
    with pytest.raises(InputError, match=match):
        write_raw_log(tmp_path / "run", change(_frame()), _meta())
    assert not list(tmp_path.iterdir())


def test_writer_checks_reference_agrees_with_meta(tmp_path):
    frame = _frame()
    with pytest.raises(InputError, match="meta\\['reference'\\] and the reference argument disagree"):
        write_raw_log(tmp_path / "run", frame, _meta(reference=False), _reference(frame))
    with pytest.raises(InputError, match="disagree"):
        write_raw_log(tmp_path / "run", frame, _meta(reference=True))


# --------------------------------------------------------- malformed files


def _edit_csv(stem, edit):
    path = stem.with_name(stem.name + ".csv")
    lines = path.read_text().split("\n")
    path.write_bytes(edit(lines) if callable(edit) else edit)


def _set_line(number, text):
    def edit(lines):
        lines[number - 1] = text
        return "\n".join(lines).encode()
    return edit


CSV_CASES = [
    ("missing column", _set_line(1, "t_us,gx,gy,gz,ax,ay,az"), r"run\.csv, line 1: missing column 'temp'"),
    ("unexpected column", _set_line(1, "t_us,gx,gy,gz,ax,ay,az,tmp"),
     r"run\.csv, line 1, column 8: unexpected column 'tmp'; the columns are t_us,gx"),
    ("repeated column", _set_line(1, "t_us,gx,gx,gz,ax,ay,az,temp"),
     r"line 1, column 3: column name 'gx' appears twice \(columns 2 and 3\)"),
    ("non-integer cell", _set_line(4, "300000,-434,1.5,-49,0,1,256,-15160"),
     r"run\.csv, line 4, column gy: '1\.5' is not an integer; a raw log holds integers only"),
    ("spaces", _set_line(4, "300000, -434,148,-49,0,1,256,-15160"), r"line 4, column gx: ' -434' is not an integer"),
    ("empty cell", _set_line(3, "100000,-436,,-49,0,1,256,-15720"), r"line 3, column gy: an empty cell"),
    ("bad sign", _set_line(3, "100000,-436,1-50,-49,0,1,256,-15720"), r"line 3, column gy: '1-50' is not an integer"),
    ("outside int16", _set_line(3, "100000,-436,150,40000,0,1,256,-15720"),
     r"line 3, column gz: 40000 is outside the int16 range -32768\.\.32767"),
    ("huge", _set_line(5, "400000,-433,147,-49,0,1,256,99999999999999999999999"),
     r"line 5, column temp: 99999999999999999999999 is far outside the int16 range"),
    ("ragged row", _set_line(5, "400000,-433,147,-49,0,1,256"), r"line 5: 7 fields, expected 8 \(t_us,gx"),
    ("blank line", _set_line(5, ""), r"line 5: empty line"),
    ("time goes back", _set_line(4, "100000,-434,148,-49,0,1,256,-15160"),
     r"line 4, column t_us: t_us goes from 100000 to 100000: time must increase"),
    ("time gap", _set_line(4, "400000,-434,148,-49,0,1,256,-15160"),
     r"line 4, column t_us: t_us steps by 300000 us from 100000 to 400000, but the sample period is 100000 us; "
     r".*dropped samples"),
    ("negative time", _set_line(2, "-100000,-437,151,-49,0,1,256,-16000"), r"line 2, column t_us: t_us is -100000"),
    ("non-ASCII", "t_us,gx,gy,gz,ax,ay,az,temp\n0,-437,151,-49,0,1,256,-16000\n1°\n".encode(),
     r"line 3: byte 0xc2 is not ASCII"),
    ("stray CR", b"t_us,gx,gy,gz,ax,ay,az,temp\r0,1,2,3,4,5,6,7\n", r"line 1: stray carriage return"),
    ("empty file", b"", r"run\.csv: the file is empty"),
    ("header only", b"t_us,gx,gy,gz,ax,ay,az,temp\n", r"run\.csv: the file has a header but no data rows"),
]


@pytest.mark.parametrize("name, edit, match", CSV_CASES, ids=[c[0] for c in CSV_CASES])
def test_malformed_csv(log, name, edit, match):
    _edit_csv(log, edit)
    with pytest.raises(InputError, match=match):
        read_raw_log(log)


def test_crlf_line_ends_are_accepted(log):
    path = log.with_name("run.csv")
    path.write_bytes(path.read_bytes().replace(b"\n", b"\r\n"))
    assert read_raw_log(log).n_samples == 6


def _edit_meta(stem, change):
    path = stem.with_name(stem.name + ".meta.json")
    meta = json.loads(path.read_text())
    change(meta)
    path.write_text(json.dumps(meta))


META_CASES = [
    ("wrong format", lambda m: m.update(format="gyrolab-raw-log/0"),
     r"run\.meta\.json: format is 'gyrolab-raw-log/0', this reader reads 'gyrolab-raw-log/1'"),
    ("no format", lambda m: m.pop("format"), r"run\.meta\.json: the meta data has no 'format'"),
    ("no sensitivity", lambda m: m["sensors"]["gyro"].pop("sensitivity_lsb_per_dps"),
     r"the meta data has no 'sensors\.gyro\.sensitivity_lsb_per_dps'"),
    ("bad period", lambda m: m.update(sample_period_s=-0.1),
     r"'sample_period_s' is -0\.1, expected a positive finite number \[s\]"),
    ("period not whole us", lambda m: m.update(sample_period_s=1e-7), r"not a whole number of microseconds"),
    ("period disagrees", lambda m: m.update(sample_period_s=0.05),
     r"run\.csv, line 3, column t_us: t_us steps by 100000 us .* the sample period is 50000 us"),
    ("column undescribed", lambda m: m["columns"].pop("az"), r"'columns\.az' is missing"),
    ("no provenance", lambda m: m.update(provenance={}), r"'provenance' must be an object with at least a 'generator'"),
]


@pytest.mark.parametrize("name, change, match", META_CASES, ids=[c[0] for c in META_CASES])
def test_malformed_meta(log, name, change, match):
    _edit_meta(log, change)
    with pytest.raises(InputError, match=match):
        read_raw_log(log)


def test_meta_file_missing_or_not_json(log):
    meta = log.with_name("run.meta.json")
    meta.write_text('{\n  "format": ,\n}\n')
    with pytest.raises(InputError, match=r"run\.meta\.json, line 2, column 13: not valid JSON \(Expecting value\)"):
        read_raw_log(log)
    meta.unlink()
    with pytest.raises(InputError, match=r"run\.meta\.json: the meta file is missing; every raw log needs"):
        read_raw_log(log)


def test_missing_log(tmp_path):
    with pytest.raises(InputError, match=r"nothere\.csv: no such raw log"):
        read_raw_log(tmp_path / "nothere.csv")


def test_reference_file_cases(log):
    ref = log.with_name("run.reference.csv")
    good = ref.read_text()
    ref.write_text(good.replace("0.120000", "fast"))
    where = r"run\.reference\.csv, line 4, column "
    with pytest.raises(InputError, match=where + r"commanded_rate_dps: 'fast' is not a number"):
        read_raw_log(log)
    ref.write_text(good.replace("200000,", "200001,"))
    with pytest.raises(InputError, match=where + r"t_us: t_us is 200001 where the log has 200000"):
        read_raw_log(log)
    ref.write_text("\n".join(good.split("\n")[:-2]) + "\n")
    with pytest.raises(InputError, match=r"run\.reference\.csv: 5 rows but the log has 6 samples"):
        read_raw_log(log)
    ref.unlink()
    with pytest.raises(InputError, match=r"run\.reference\.csv: the reference file is missing"):
        read_raw_log(log)
    ref.write_text(good)
    _edit_meta(log, lambda m: m.update(reference=None))
    with pytest.raises(InputError, match=r"run\.reference\.csv: a reference file lies beside a log whose meta"):
        read_raw_log(log)


# ------------------------------------------------------------ committed data


def test_committed_logs_match_their_checksums():
    assert experiments.verify() == []


def test_committed_logs_read_and_match_their_params():
    for stem in experiments.EXPERIMENTS:
        raw = experiments.load(stem)
        params = experiments.load_params(stem)
        assert raw.n_samples == params["n_samples"] and raw.dt == params["sample_period_s"]
        assert raw.meta["provenance"]["parameters"] == params
        assert (raw.reference is not None) == (stem == "ratetable")
        # (no check of mode 444 here: git stores 644, so a fresh clone has writable files)
    total = sum(p.stat().st_size for p in paths.RAW_DIR.iterdir())
    assert total < 6e6  # the brief's budget for data/raw


def test_regeneration_is_byte_for_byte(tmp_path):
    written = experiments.regenerate(tmp_path, ["static_short"])
    assert sorted(p.name for p in written) == ["static_short.csv", "static_short.meta.json"]
    sums = experiments.read_sums()
    for p in written:
        assert file_sha256(p) == sums[p.name], p.name
    assert experiments.verify(tmp_path, stems=["static_short"]) == []


def test_verify_names_the_differing_file(tmp_path, capsys):
    for p in paths.RAW_DIR.iterdir():
        shutil.copy(p, tmp_path / p.name)
    target = tmp_path / "static_short.csv"
    os.chmod(target, 0o644)
    target.write_bytes(target.read_bytes().replace(b"\n0,", b"\n1,", 1))
    (tmp_path / "notes.txt").write_text("x")
    problems = experiments.verify(tmp_path)
    assert len(problems) == 2
    assert re.search(r"static_short\.csv: sha256 [0-9a-f]{64} differs from SHA256SUMS's", problems[0])
    assert "notes.txt: not listed in SHA256SUMS" in problems[1]
    assert experiments.main(["verify", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "static_short.csv: sha256" in err and "verify: 2 problem(s)" in err
    (tmp_path / "ratetable.meta.json").unlink()
    assert any("ratetable.meta.json: missing" in p for p in experiments.verify(tmp_path))


def test_regenerate_never_writes_into_data_raw(capsys):
    with pytest.raises(GyrolabError, match="regenerate never writes there"):
        experiments.regenerate(paths.RAW_DIR)
    assert experiments.main(["regenerate", str(paths.RAW_DIR)]) == 2
    assert "regenerate never writes there" in capsys.readouterr().err

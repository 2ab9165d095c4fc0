"""The ``gyrolab`` command line: bad input, outputs checked against simulated truth, the entry point.

Most runs call :func:`gyrolab.cli.main` in-process (fast); one runs the
installed console script in a subprocess to prove the entry point works.
"""

from __future__ import annotations

import inspect
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from gyrolab.cli import main
from cli_run import run_cli as _run
from gyrolab.io import file_sha256, write_imu_bag

SEED = 7




def _csv(path, header, rows):
    lines = [",".join(header)] + [",".join(str(v) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _good_rows(n=300, dt=0.01, seed=SEED):
    rng = np.random.default_rng(seed)
    g = rng.normal(0.0, 0.05, (n, 3))
    return [[repr(i * dt)] + [repr(float(v)) for v in g[i]] for i in range(n)]


HEADER = ["t [s]", "gx [deg/s]", "gy [deg/s]", "gz [deg/s]"]


# ---------------------------------------------------------------------------
# builders of bad inputs: each returns (path, extra argv)


def _missing(tmp):
    return tmp / "nope.csv", []


def _empty(tmp):
    p = tmp / "empty.csv"
    p.write_bytes(b"")
    return p, []


def _blank_lines(tmp):
    p = tmp / "blank.csv"
    p.write_text("\n\n  \n", encoding="utf-8")
    return p, []


def _binary(tmp):
    p = tmp / "bin.csv"
    p.write_bytes(bytes(range(256)) * 4)
    return p, []


def _no_header(tmp):
    rows = [r[1:] for r in _good_rows()]
    p = tmp / "noheader.csv"
    p.write_text("\n".join(",".join(r) for r in rows) + "\n", encoding="utf-8")
    return p, ["--units", "deg/s", "--sample-rate", "100"]


def _header_only(tmp):
    return _csv(tmp / "headeronly.csv", HEADER, []), []


def _unknown_column(tmp):
    return _csv(tmp / "log.csv", HEADER, _good_rows()), ["--columns", "gx [deg/s],gy [deg/s],gq"]


def _no_gyro_columns(tmp):
    return _csv(tmp / "log.csv", ["t [s]", "temp", "pressure"], [r[:3] for r in _good_rows()]), []


def _ambiguous_columns(tmp):
    rows = [r + [r[1]] for r in _good_rows()]
    return _csv(tmp / "log.csv", HEADER + ["gyro_x [deg/s]"], rows), []


def _non_numeric(tmp):
    rows = _good_rows()
    rows[5][2] = "abc"  # data row 5 is file line 7 (header on line 1)
    return _csv(tmp / "log.csv", HEADER, rows), []


def _non_numeric_first_row(tmp):
    rows = _good_rows()
    rows[0][2] = "abc"  # the first data row: it must not be taken for the header
    return _csv(tmp / "log.csv", HEADER, rows), []


def _nan_cell(tmp):
    rows = _good_rows()
    rows[10][1] = "nan"
    return _csv(tmp / "log.csv", HEADER, rows), []


def _empty_cell(tmp):
    rows = _good_rows()
    rows[3][3] = ""
    return _csv(tmp / "log.csv", HEADER, rows), []


def _ragged_row(tmp):
    rows = _good_rows()
    rows[20] = rows[20] + ["1.0"]
    return _csv(tmp / "log.csv", HEADER, rows), []


def _time_backwards(tmp):
    rows = _good_rows()
    rows[50][0] = repr(0.2)
    return _csv(tmp / "log.csv", HEADER, rows), []


def _time_duplicate(tmp):
    rows = _good_rows()
    rows[60][0] = rows[59][0]
    return _csv(tmp / "log.csv", HEADER, rows), []


def _gaps(tmp):
    rows = _good_rows()
    del rows[100:103]
    return _csv(tmp / "log.csv", HEADER, rows), []


def _unknown_unit(tmp):
    return _csv(tmp / "log.csv", ["t [s]", "gx", "gy", "gz"], _good_rows()), ["--units", "furlongs/fortnight"]


def _unknown_header_unit(tmp):
    return _csv(tmp / "log.csv", ["t [s]", "gx [rpm]", "gy [rpm]", "gz [rpm]"], _good_rows()), []


def _unit_not_stated(tmp):
    return _csv(tmp / "log.csv", ["t [s]", "gx", "gy", "gz"], _good_rows()), []


def _units_contradict_header(tmp):
    return _csv(tmp / "log.csv", HEADER, _good_rows()), ["--units", "rad/s"]


def _counts_without_sensitivity(tmp):
    rows = [[r[0], "12", "-3", "5"] for r in _good_rows()]
    return _csv(tmp / "log.csv", ["t [s]", "gx", "gy", "gz"], rows), ["--units", "counts"]


def _zero_rate(tmp):
    return _csv(tmp / "log.csv", ["gx [deg/s]", "gy [deg/s]", "gz [deg/s]"], [r[1:] for r in _good_rows()]), [
        "--sample-rate", "0"]


def _negative_rate(tmp):
    return _csv(tmp / "log.csv", ["gx [deg/s]", "gy [deg/s]", "gz [deg/s]"], [r[1:] for r in _good_rows()]), [
        "--sample-rate", "-100"]


def _no_time_no_rate(tmp):
    return _csv(tmp / "log.csv", ["gx [deg/s]", "gy [deg/s]", "gz [deg/s]"], [r[1:] for r in _good_rows()]), []


def _conflicting_rate(tmp):
    return _csv(tmp / "log.csv", HEADER, _good_rows()), ["--sample-rate", "200"]


def _time_unit_unknown(tmp):
    return _csv(tmp / "log.csv", ["time", "gx [deg/s]", "gy [deg/s]", "gz [deg/s]"], _good_rows()), []


def _too_short(tmp):
    return _csv(tmp / "log.csv", HEADER, _good_rows(50)), []


def _constant_gyro(tmp):
    rows = [[r[0], "0.5", "0.5", "0.5"] for r in _good_rows()]
    return _csv(tmp / "log.csv", HEADER, rows), []


def _unsupported_suffix(tmp):
    p = tmp / "log.xlsx"
    p.write_bytes(b"PK\x03\x04 not really")
    return p, []


def _parquet_missing_column(tmp):
    p = tmp / "log.parquet"
    pq.write_table(pa.table({"t [s]": np.arange(300) * 0.01, "gx [deg/s]": np.zeros(300)}), p)
    return p, ["--columns", "gx [deg/s],gy [deg/s]"]


def _parquet_null(tmp):
    p = tmp / "log.parquet"
    gx = pa.array([0.1] * 150 + [None] + [0.2] * 149, type=pa.float64())
    pq.write_table(pa.table({"t [s]": np.arange(300) * 0.01, "gx [deg/s]": gx}), p)
    return p, []


def _parquet_corrupt(tmp):
    p = tmp / "log.parquet"
    p.write_text("this is not parquet\n", encoding="utf-8")
    return p, []


def _bag_corrupt(tmp):
    p = tmp / "log.bag"
    p.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 64)
    return p, []


def _bag_no_imu(tmp):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    String = store.types["std_msgs/msg/String"]
    p = tmp / "noimu.bag"
    with Writer(p) as w:
        c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        for i in range(10):
            w.write(c, 10**9 + i, store.serialize_ros1(String(data="hi"), "std_msgs/msg/String"))
    return p, []


def _two_imu_bag(tmp, name):
    """A ROS 2 bag folder with two Imu topics, written with rosbags' writer."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types
    z9 = np.zeros(9)
    p = tmp / name
    with Writer(p, version=9) as w:
        conns = [w.add_connection(t, "sensor_msgs/msg/Imu", typestore=store) for t in ("/imu_a", "/imu_b")]
        for i in range(20):
            ns = 10**9 + i * 10**7
            msg = T["sensor_msgs/msg/Imu"](
                header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=i * 10**7),
                                                frame_id="imu"),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=z9,
                angular_velocity=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                angular_velocity_covariance=z9,
                linear_acceleration=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=9.8),
                linear_acceleration_covariance=z9,
            )
            for c in conns:
                w.write(c, ns, store.serialize_cdr(msg, "sensor_msgs/msg/Imu"))
    return p


def _bag_two_imu(tmp):
    return _two_imu_bag(tmp, "two"), []


def _bag_unknown_topic(tmp):
    return _two_imu_bag(tmp, "two"), ["--topic", "/imu_c"]


def _bag_with_units(tmp):
    p = write_imu_bag(tmp / "imu.bag", np.arange(300) * 0.01, np.zeros((300, 3)))
    return p, ["--units", "deg/s"]


def _topic_for_csv(tmp):
    return _csv(tmp / "log.csv", HEADER, _good_rows()), ["--topic", "/imu"]


def _raw_log_bad_meta(tmp):
    p = _csv(tmp / "raw.csv", ["t_us", "gx", "gy", "gz", "ax", "ay", "az", "temp"],
             [[i * 10000, 1, 2, 3, 4, 5, 6, 7] for i in range(300)])
    (tmp / "raw.meta.json").write_text('{"format": "gyrolab-raw-log/1",\n  oops}\n', encoding="utf-8")
    return p, []


def _bad_option(tmp):
    return _csv(tmp / "log.csv", HEADER, _good_rows()), ["--frobnicate"]


def _bad_gap_policy(tmp):
    return _csv(tmp / "log.csv", HEADER, _good_rows()), ["--gaps", "interpolate"]


def _negative_sensitivity(tmp):
    rows = [[r[0], "12", "-3", "5"] for r in _good_rows()]
    return _csv(tmp / "log.csv", ["t [s]", "gx", "gy", "gz"], rows), ["--units", "counts", "--sensitivity", "-131"]


def _bad_terms(tmp):
    return _csv(tmp / "log.csv", HEADER, _good_rows()), ["--terms", "N,X"]


def _bad_per_decade(tmp):
    return _csv(tmp / "log.csv", HEADER, _good_rows()), ["--per-decade", "0"]


def _bad_fit(tmp):
    return _csv(tmp / "log.csv", HEADER, _good_rows()), ["--fit", "lsq"]


def _bad_tau_range(tmp):
    return _csv(tmp / "log.csv", HEADER, _good_rows()), ["--fit-tau-min", "5", "--fit-tau-max", "2"]


def _bad_threshold(tmp):
    return _csv(tmp / "log.csv", HEADER, _good_rows()), ["--outlier-threshold", "-1"]


#: (id, builder, fragments the one-line message must contain)
BAD_INPUTS = [
    ("missing file", _missing, ["nope.csv", "no such file or folder", "check the path"]),
    ("empty file", _empty, ["empty.csv", "is empty"]),
    ("only blank lines", _blank_lines, ["has no lines with content"]),
    ("binary file", _binary, ["is not a text file"]),
    ("no header", _no_header, ["has no header line naming the columns", "--columns 2,3,4"]),
    ("header only", _header_only, ["has no row of numbers"]),
    ("unknown column", _unknown_column, ["gyro column 'gq' is not among the columns", "'gx [deg/s]'"]),
    ("no gyro columns", _no_gyro_columns, ["no gyro rate columns recognised", "--columns"]),
    ("ambiguous columns", _ambiguous_columns, ["several columns look like the gyro x axis", "--columns"]),
    ("non-numeric cell", _non_numeric, ["log.csv, line 7, column gy [deg/s]: is not a number: 'abc'"]),
    ("non-numeric first row", _non_numeric_first_row, ["log.csv, line 2, column gy [deg/s]: is not a number: 'abc'"]),
    ("NaN cell", _nan_cell, ["line 12, column gx [deg/s]: is 'nan'", "never interpolates"]),
    ("empty cell", _empty_cell, ["line 5, column gz [deg/s]: is empty"]),
    ("ragged row", _ragged_row, ["line 22: has 5 fields where the header has 4"]),
    ("time goes backwards", _time_backwards, ["line 52: timestamp of sample 50", "is earlier than the one before"]),
    ("duplicate timestamps", _time_duplicate, ["line 62: timestamp of sample 60", "repeats the one before"]),
    ("gaps, refused", _gaps, ["line 102: 1 gap(s) in the time stamps: 3 dropped sample(s)", "--gaps split"]),
    ("unknown --units", _unknown_unit, ["unknown unit 'furlongs/fortnight' for --units", "deg/s, rad/s, counts"]),
    ("unknown unit in header", _unknown_header_unit, ["unit 'rpm' in the header is not one gyrolab knows"]),
    ("gyro unit not stated", _unit_not_stated, ["the unit of the gyro columns (gx, gy, gz) is not stated", "--units"]),
    ("--units contradicts header", _units_contradict_header, ["--units rad/s contradicts the header"]),
    ("counts without sensitivity", _counts_without_sensitivity, ["no sensitivity was given", "--sensitivity"]),
    ("negative sensitivity", _negative_sensitivity, ["--sensitivity must be a positive finite number"]),
    ("zero sample rate", _zero_rate, ["--sample-rate must be a positive finite number [Hz], got 0.0"]),
    ("negative sample rate", _negative_rate, ["--sample-rate must be a positive finite number [Hz], got -100.0"]),
    ("no time, no rate", _no_time_no_rate, ["has no time column", "pass --sample-rate in Hz"]),
    ("time and rate conflict", _conflicting_rate, ["give a sample rate of 100 Hz but 200 Hz was stated"]),
    ("time unit unknown", _time_unit_unknown, ["the unit of the time column 'time' is not stated", "--time-unit"]),
    ("too short", _too_short, ["has 50 samples", "needs at least 100"]),
    ("constant gyro", _constant_gyro, ["every gyro axis is constant"]),
    ("unsupported suffix", _unsupported_suffix, ["unsupported file type '.xlsx'"]),
    ("Parquet missing column", _parquet_missing_column, ["gyro column 'gy [deg/s]' is not among the columns"]),
    ("Parquet null value", _parquet_null, ["column gx [deg/s]: has an empty (null) value at row 150"]),
    ("Parquet corrupt", _parquet_corrupt, ["is not a readable Parquet file"]),
    ("bag corrupt", _bag_corrupt, ["is not a readable ros1-bag"]),
    ("bag without Imu", _bag_no_imu, ["has no sensor_msgs/msg/Imu topic", "/chatter (std_msgs/msg/String)"]),
    ("bag, several Imu topics", _bag_two_imu, ["several sensor_msgs/msg/Imu topics: /imu_a, /imu_b", "--topic"]),
    ("bag, unknown topic", _bag_unknown_topic, ["has no topic '/imu_c'"]),
    ("--units for a bag", _bag_with_units, ["--units does not apply to a ros1-bag"]),
    ("--topic for a CSV", _topic_for_csv, ["--topic applies to ROS bags and MCAP files only"]),
    ("raw log, bad meta JSON", _raw_log_bad_meta, ["raw.meta.json", "not valid JSON"]),
    ("unknown option", _bad_option, ["unrecognized arguments: --frobnicate", "--help"]),
    ("bad --gaps", _bad_gap_policy, ["argument --gaps: invalid choice: 'interpolate'"]),
    ("bad --terms", _bad_terms, ["unknown noise term in --terms 'X'"]),
    # options the library checks (gyrolab.characterize.OptionError), said with this command's flags
    ("bad --per-decade", _bad_per_decade, ["--per-decade must be a whole number >= 1, got 0"]),
    ("bad --fit", _bad_fit, ["unknown fit method --fit 'lsq'; choose one of 'gmm', 'nnls', 'ols'"]),
    ("--fit-tau-min above max", _bad_tau_range, ["--fit-tau-min (5 s) must be below --fit-tau-max (2 s)"]),
    ("bad --outlier-threshold", _bad_threshold, ["--outlier-threshold must be a positive finite number"]),
]


def _fingerprint(path):
    if not path.exists():
        return None
    return file_sha256(path) if path.is_file() else {p.name: file_sha256(p) for p in sorted(path.rglob("*"))
                                                      if p.is_file()}


@pytest.mark.parametrize("builder,fragments", [b[1:] for b in BAD_INPUTS], ids=[b[0] for b in BAD_INPUTS])
def test_bad_input_gives_one_clear_line_and_status_2(tmp_path, capsys, builder, fragments):
    path, extra = builder(tmp_path)
    before = _fingerprint(path)
    status, out, err = _run(["characterize", path, "--out", tmp_path / "out", "--no-plot", *extra], capsys)
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err  # exactly one line on stderr
    assert lines[0].startswith("gyrolab: error: ")
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    assert _fingerprint(path) == before  # the input is never modified
    assert not (tmp_path / "out" / "characterization.json").exists()  # nothing half-written


# ---------------------------------------------------------------------------
# the terminal table


def test_the_table_prints_the_typed_result(tmp_path, capsys):
    from gyrolab.characterize import characterize
    from gyrolab.io import read_imu_log

    log = tmp_path / "sim.csv"
    assert main(["simulate", str(log), "--samples", "20000", "--accel-noise-density", "0.002", "-q"]) == 0
    status, out, err = _run(["characterize", log, "--out", tmp_path / "o", "--no-plot"], capsys)
    assert status == 0, err
    char = characterize(read_imu_log(log))
    lines = out.splitlines()
    assert "ARW N [deg/sqrt(h)]" in lines[1] and "min/0.664 [deg/h]" in lines[1]
    assert any("VRW [m/s^2/sqrt(Hz)]" in line for line in lines)
    for (sensor, axis), a in char.axes.items():
        row = next(line for line in lines if line.startswith(("g" if sensor == "gyro" else "a") + axis + " "))
        value, unc, _ = a.term("N")
        assert f"{value:.4g} +- {unc:.2g}" in row
        assert f"{a.sensor.in_system('B', a.minimum.bias_instability)[0]:.4g}" in row
        assert row.split()[-1] == str(char.outliers[(sensor, axis)].count)


# ---------------------------------------------------------------------------
# help, simulate, entry point


@pytest.mark.parametrize("command,needles", [
    ("characterize", ["[Hz]", "[LSB/(deg/s)]", "[LSB/g]", "--gaps", "--outliers", "--topic", "m/s^2"]),
    ("simulate", ["[deg/sqrt(h)]", "[deg/h]", "[deg/h/sqrt(h)]", "[m/s^2/sqrt(Hz)]", "[Hz]"]),
])
def test_help_explains_every_option_with_its_unit(capsys, command, needles):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for needle in needles:
        assert needle in text


def test_simulate_refuses_to_overwrite(tmp_path, capsys):
    path = tmp_path / "x.csv"
    path.write_text("keep me\n", encoding="utf-8")
    status, _, err = _run(["simulate", path, "--samples", "100"], capsys)
    assert status == 2 and "exists; pass --force" in err
    assert path.read_text() == "keep me\n"


def test_installed_console_script(tmp_path):
    exe = shutil.which("gyrolab") or str(Path(sys.executable).with_name("gyrolab"))
    log = tmp_path / "s.csv"
    assert main(["simulate", str(log), "--samples", "3000", "-q"]) == 0  # in-process: one process start less
    ok = subprocess.run([exe, "characterize", str(log), "--out", str(tmp_path / "o"), "--no-plot"],
                        capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert "ARW N [deg/sqrt(h)]" in ok.stdout
    bad = subprocess.run([exe, "characterize", str(tmp_path / "missing.csv")], capture_output=True, text=True)
    assert bad.returncode == 2
    assert bad.stderr.count("\n") == 1 and bad.stderr.startswith("gyrolab: error: ")
    assert "Traceback" not in bad.stderr


# ---------------------------------------------------------------------------
# the library behind the commands, the one flag table, the extras


def test_simulate_from_python_writes_what_the_command_writes(tmp_path, capsys):
    from gyrolab.simulate_files import write_simulated_log

    argv = ["--samples", "2000", "--seed", "5", "--units", "counts", "--bias", "0.5,-0.2,0.1", "--axes", "xz",
            "--accel-noise-density", "0.002", "-q"]
    assert main(["simulate", str(tmp_path / "cli.csv"), *argv]) == 0
    files = write_simulated_log(tmp_path / "py.csv", n_samples=2000, seed=5, units="counts", bias=(0.5, -0.2, 0.1),
                                axes="xz", accel_noise_density=0.002)
    assert (files.log, files.truth) == (tmp_path / "py.csv", tmp_path / "py.truth.json")
    assert (files.samples, files.sample_rate, files.axes) == (2000, 100.0, ("x", "z"))
    assert files.log.read_bytes() == (tmp_path / "cli.csv").read_bytes()
    assert files.truth.read_bytes() == (tmp_path / "cli.truth.json").read_bytes()


def test_a_refused_simulation_names_the_parameter_in_python_and_the_flag_on_the_command_line(tmp_path, capsys):
    from gyrolab.characterize import OptionError
    from gyrolab.simulate_files import write_simulated_log

    with pytest.raises(OptionError) as exc:
        write_simulated_log(tmp_path / "x.csv", n_samples=100, duration=10.0)
    assert str(exc.value) == "give n_samples or duration, not both"
    status, _, err = _run(["simulate", tmp_path / "x.csv", "--samples", "100", "--duration", "10"], capsys)
    assert status == 2 and err == "gyrolab: error: give --samples or --duration, not both\n"
    assert list(tmp_path.iterdir()) == []


def test_every_library_parameter_set_by_a_flag_is_in_the_one_table():
    from gyrolab.characterize import characterize
    from gyrolab.cli import FLAGS
    from gyrolab.io import read_imu_log
    from gyrolab.simulate_files import write_simulated_log

    def params(f, *leave_out):
        return set(inspect.signature(f).parameters) - set(leave_out)

    assert params(write_simulated_log, "out") <= set(FLAGS)
    assert params(read_imu_log, "path") <= set(FLAGS)
    assert params(characterize, "log", "axes", "progress") - {"fit_tau_range"} <= set(FLAGS)
    # the flags whose name is not the parameter's
    assert (FLAGS["method"], FLAGS["n_samples"], FLAGS["angle_random_walk"], FLAGS["unit"]) == (
        "--fit", "--samples", "--arw", "--units")
    assert (FLAGS["fit_tau_range[0]"], FLAGS["memory_limit"]) == ("--fit-tau-min", "--max-memory")


# Run in a fresh interpreter with the optional packages made unimportable (None in sys.modules).
_WITHOUT_EXTRAS = """
import sys
for name in ("dask", "distributed", "rosbags", "papermill", "nbformat", "nbconvert"):
    sys.modules[name] = None
from gyrolab.cli import main
try:
    main(["--help"])
except SystemExit:
    pass
print("imported at --help:", sorted(m for m in sys.modules if m.partition(".")[0] in {
    "dask", "distributed", "rosbags", "papermill", "nbformat", "nbconvert", "pandas", "numba", "scipy",
    "matplotlib", "pyarrow"} and sys.modules[m] is not None))
log, out = sys.argv[1:3]
print("one log:", main(["characterize", log, "--out", out + "/one", "--no-plot", "-q"]))
for argv in (["characterize", log, log + ".copy", "--out", out + "/fleet", "--no-plot"],
             ["simulate", out + "/x.bag", "--samples", "100"],
             ["report", "--log", log, "--out", out + "/report"]):
    print(main(argv), file=sys.stderr)
"""


def test_the_analysis_imports_numba_only_when_it_runs():
    # numba's import (0.3 s) is paid in characterize_path while the log is read in another thread
    # (pipeline._read_while_warming), not before the read starts
    code = ("import sys\nimport gyrolab.cli\nfrom gyrolab.characterize import characterize_path, write_outputs\n"
            "print(sorted(m for m in ('numba', 'llvmlite', 'scipy') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert done.stdout.strip() == "[]", done.stderr


def test_the_command_leaves_with_its_status_after_every_exit_handler(tmp_path):
    # gyrolab.__main__ skips the interpreter's teardown (os._exit) once the other exit handlers have run: those
    # registered during the run (here by a patched cli.main), and, where one was registered before the command
    # started, it leaves the exit to Python
    during = ("import atexit, sys\nimport gyrolab.cli as cli\nreal = cli.main\n"
              "cli.main = lambda argv: atexit.register(print, 'ran') and real(argv)\n"
              "from gyrolab.__main__ import main\nsys.exit(main(sys.argv[1:]))")
    before = ("import atexit, sys\natexit.register(print, 'ran')\n"
              "from gyrolab.__main__ import main\nsys.exit(main(sys.argv[1:]))")
    for code in (during, before):
        missing = subprocess.run([sys.executable, "-c", code, "characterize", str(tmp_path / "none.csv")],
                                 capture_output=True, text=True, timeout=120)
        assert missing.returncode == 2 and missing.stdout == "ran\n", missing
        assert missing.stderr.startswith("gyrolab: error: ")
        done = subprocess.run([sys.executable, "-c", code, "--version"], capture_output=True, text=True,
                              timeout=120)
        assert done.returncode == 0 and done.stdout.startswith("gyrolab "), done


def test_asking_whether_the_arguments_are_one_log_imports_none_of_the_fleets_machinery():
    code = ("import sys\nfrom gyrolab.fleet import is_single_log\nis_single_log(['a.csv'])\n"
            "print(sorted(m for m in ('asyncio', 'gyrolab.fleet.cluster', 'gyrolab.fleet.tasks', 'gyrolab.characterize')"
            " if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert done.stdout.strip() == "[]", done.stderr


def test_the_default_fit_does_not_import_scipy_optimize(tmp_path):
    # the GMM's search is compiled (gyrolab._minimize): scipy.optimize's 0.1-0.2 s of imports would be paid
    # on the way to the first axis for nothing
    log = tmp_path / "s.parquet"
    assert main(["simulate", str(log), "--samples", "20000", "-q"]) == 0
    code = ("import sys\nfrom gyrolab.characterize import characterize_path\n"
            f"characterize_path({str(log)!r})\nprint('scipy.optimize' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert done.stdout.strip() == "False", done.stderr


def test_without_the_extras_one_log_works_and_what_needs_one_says_so_in_one_line(tmp_path):
    log = tmp_path / "s.csv"
    assert main(["simulate", str(log), "--samples", "3000", "-q"]) == 0
    shutil.copy(log, tmp_path / "s.csv.copy")
    done = subprocess.run([sys.executable, "-c", _WITHOUT_EXTRAS, str(log), str(tmp_path)],
                          capture_output=True, text=True, timeout=300)
    assert done.stdout.splitlines()[-2:] == ["imported at --help: []", "one log: 0"], done.stderr
    assert done.stderr.splitlines() == [
        "gyrolab: error: a fleet of logs needs Dask, which is not installed: pip install 'gyrolab[fleet]'", "2",
        "gyrolab: error: a ROS bag needs rosbags, which is not installed: pip install 'gyrolab[ros]'", "2",
        "gyrolab: error: the report needs papermill, which is not installed: pip install 'gyrolab[report]'", "2",
    ]
    assert not any((tmp_path / "fleet").rglob("*")) and not (tmp_path / "x.bag").exists()  # nothing written

"""The text reader's head (gyrolab.io.sniff, .columns, .rows, .parquet): what it accepts and how it refuses.

Each table is written here from known numbers (``repr`` of each float, which a
float parse reads back exactly, and gyro columns in deg/s, whose factor is 1),
so every case that is read compares the arrays for equality, through the
whole-file reader and the block reader (which plans from the same head). A
refusal is checked for its one line: what was found, and the library's
parameter (never a flag) it names.
"""

from __future__ import annotations

import gzip
import re

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from gyrolab.errors import InputError
from gyrolab.io import estimated_samples, iter_imu_chunks, read_imu_log

RNG_SEED = 20261222
N = 300
HEADER = ["t [s]", "gx [deg/s]", "gy [deg/s]", "gz [deg/s]"]
HEADER_LINE = ",".join(HEADER)


def _samples(n=N):
    rng = np.random.default_rng(RNG_SEED)
    return np.arange(n) * 0.01, rng.normal(0.0, 0.05, (n, 3)) + np.array([-3.3, 1.1, -0.5])


def _rows(extra=(), n=N, delim=","):
    """The data lines: t, gx, gy, gz (repr), then the `extra` fields (text) on every line."""
    t, g = _samples(n)
    return [delim.join([repr(float(t[k])), *(repr(float(v)) for v in g[k]), *extra]) for k in range(n)]


def _text(lines, newline="\n"):
    return newline.join(lines) + newline


def _long_preamble(lines, rows=N):
    return _text([f"# logger comment {k}: gain 1, filter off" for k in range(lines)] + [HEADER_LINE] + _rows(n=rows))


def _long_name_header():
    # one column named by 96 kB of text: the header line is longer than the 64 kB first read
    return _text([",".join(HEADER + ["notes " + "x" * 96_000])] + _rows(extra=["0"]))


def _wide_header():
    # 8800 extra columns of 10-character names: a 96 kB header line, rows of 17 kB
    extra = [f"extra_{k:04d}" for k in range(8800)]
    return _text([",".join(HEADER + extra)] + _rows(extra=["0"] * 8800, n=60))


#: (id, the table's text, its suffix, read_imu_log options, a note the reader must give or None)
ACCEPTED = [
    ("skip_rows past 400 lines", _long_preamble(1000), ".csv", {"skip_rows": 1000},
     "1000 preamble line(s) before the header were skipped"),
    ("skip_rows past 64 kB", _long_preamble(5000), ".csv", {"skip_rows": 5000}, None),
    ("a 2000-line preamble, detected", _long_preamble(2000), ".csv", {},
     "2000 preamble line(s) before the header were skipped"),
    ("3 rows after a 1000-line preamble", _long_preamble(1000, rows=3), ".csv", {}, None),
    ("96 kB column name", _long_name_header(), ".csv", {}, None),
    ("96 kB header line, 8800 columns", _wide_header(), ".csv", {}, None),
    ("96 kB header line, gzip", _long_name_header(), ".csv.gz", {}, None),
    ("RFC 4180 quoted header with a comma",
     _text(['"t [s]","gx [deg/s]","gy [deg/s]","gz [deg/s]","temp, degC"'] + _rows(extra=["25.0"])), ".csv", {}, None),
    ("quoted cell holding the delimiter",
     _text([",".join(HEADER + ["comment"])] + _rows(extra=['"ok, steady"'])), ".csv", {}, None),
    ("a text column", _text([HEADER_LINE + ",status"] + _rows(extra=["OK"])), ".csv", {}, None),
    ("a text column, no header, skip_rows", _text(["# v2"] + _rows(extra=["OK"])), ".csv",
     {"skip_rows": 1, "columns": "2,3,4", "units": "deg/s", "time_column": "1", "time_unit": "s"}, None),
    ("every field quoted", _text(['"' + '","'.join(HEADER) + '"'] + ['"' + r.replace(",", '","') + '"' for r in _rows()]),
     ".csv", {}, None),
    ("CR-only line endings", _text([HEADER_LINE] + _rows(), "\r"), ".csv", {}, None),
    ("CR-only line endings, whitespace", _text(["t_s gx_dps gy_dps gz_dps"] + _rows(delim="  "), "\r"), ".txt", {}, None),
    ("CR-only line endings, preamble and skip_rows",
     _text(["# exported", "# by a logger", HEADER_LINE] + _rows(), "\r"), ".csv", {"skip_rows": 2}, None),
    ("CR-only line endings, gzip", _text([HEADER_LINE] + _rows(), "\r"), ".csv.gz", {}, None),
    ("CRLF line endings", _text([HEADER_LINE] + _rows(), "\r\n"), ".csv", {}, None),
    ("a delimiter ending every row", _text([HEADER_LINE] + [r + "," for r in _rows()]), ".csv", {}, None),
    ("a delimiter ending the header", _text([HEADER_LINE + ","] + _rows()), ".csv", {}, None),
    ("a delimiter ending every line, skip_rows", _text(["# v2", ";".join(HEADER) + ";"] + [r + ";" for r in _rows(delim=";")]),
     ".csv", {"skip_rows": 1}, None),
    ("a delimiter ending every row, and a units row",
     _text(["time,gx,gy,gz", "s,deg/s,deg/s,deg/s"] + [r + "," for r in _rows()]), ".csv", {}, "units row"),
    ("units row under the header", _text(["time,gx,gy,gz", "s,deg/s,deg/s,deg/s"] + _rows()), ".csv", {},
     "line 2 is a units row under the header (s, deg/s, deg/s, deg/s)"),
    ("units row in brackets, a unit gyrolab does not read, tabs",
     _text(["time\tgx\tgy\tgz\ttemp", "[s]\t[deg/s]\t[deg/s]\t[deg/s]\tdegC"] + _rows(extra=["25.0"], delim="\t")),
     ".tsv", {}, "line 2 is a units row under the header"),
    ("units row after a preamble, skip_rows",
     _text(["Device: MPU-6050", "Fs,100", "time,gx,gy,gz", "s,dps,dps,dps"] + _rows()), ".csv", {"skip_rows": 2},
     "line 4 is a units row under the header"),
    # pandas counts skiprows past a blank CR-only line otherwise than past an LF one (a row was lost): rows.LfStream
    ("units row and a blank line, CR-only",
     _text(["time,gx,gy,gz", "s,deg/s,deg/s,deg/s", ""] + _rows(), "\r"), ".csv", {}, "units row"),
]


def _truth(text):
    """The samples a table of ACCEPTED was written from: as many as it has data lines (those starting with a digit)."""
    return _samples(sum(1 for line in re.split(r"\r\n|\r|\n", text) if line.lstrip('"')[:1].isdigit()))


def _write(tmp_path, text, suffix):
    path = tmp_path / f"log{suffix}"
    data = text.encode("utf-8")
    path.write_bytes(gzip.compress(data) if suffix.endswith(".gz") else data)
    return path


@pytest.mark.parametrize("text, suffix, options, note", [c[1:] for c in ACCEPTED], ids=[c[0] for c in ACCEPTED])
def test_a_table_the_reader_should_accept_is_read_exactly(tmp_path, text, suffix, options, note):
    path = _write(tmp_path, text, suffix)
    t, g = _truth(text)
    log = read_imu_log(path, **options)
    assert list(log.gyro) == (["x", "y", "z"] if "columns" not in options else ["col2", "col3", "col4"])
    for k, axis in enumerate(log.gyro):
        np.testing.assert_array_equal(log.gyro[axis], g[:, k])  # repr round-trips: exact
    np.testing.assert_array_equal(log.timestamps, t)
    if note is not None:
        assert any(note in str(n) for n in log.inferred["notes"]), log.inferred["notes"]


@pytest.mark.parametrize("text, suffix, options", [c[1:4] for c in ACCEPTED], ids=[c[0] for c in ACCEPTED])
def test_the_block_reader_reads_the_same_numbers(tmp_path, text, suffix, options):
    path = _write(tmp_path, text, suffix)
    t, g = _truth(text)
    chunks = list(iter_imu_chunks(path, chunk_samples=64, **options))
    assert len(chunks[0].gyro) == 3
    for k, axis in enumerate(chunks[0].gyro):
        np.testing.assert_array_equal(np.concatenate([c.gyro[axis] for c in chunks]), g[:, k])


def _one_long_line(tmp_path):
    path = tmp_path / "log.csv"
    with open(path, "wb") as f:  # 64 MB of numbers and commas, no line break
        for _ in range(64):
            f.write(b"0.25," * 200_000)
    return path


def _long_second_line(tmp_path):
    path = tmp_path / "log.csv"
    with open(path, "wb") as f:  # a header, then 20 MB of numbers and commas without a line break
        f.write((HEADER_LINE + "\n").encode())
        for _ in range(20):
            f.write(b"0.25," * 200_000)
    return path


def _plain_table(tmp_path):
    return _write(tmp_path, _text([HEADER_LINE] + _rows()), ".csv")


def _header_only(tmp_path):
    return _write(tmp_path, _text([HEADER_LINE, "n/a,n/a,n/a,n/a"]), ".csv")


def _units_contradict(tmp_path):
    return _write(tmp_path, _text(["t [s],gx [rad/s],gy [rad/s],gz [rad/s]", "s,deg/s,deg/s,deg/s"] + _rows()), ".csv")


#: (id, log builder, options, the one line's fragments, the same said with the command line's flags or None)
REFUSED = [
    ("a 64 MB single line", _one_long_line, {},
     ["log.csv: has no line break in its first 16 MiB (line 1 is at least 16777216 bytes long)",
      "ending in LF, CRLF or CR"], None),
    ("a 20 MB second line", _long_second_line, {},
     # the 16 MiB read less line 1 and its line break
     [f"log.csv, line 2: is at least {(1 << 24) - len(HEADER_LINE) - 1} bytes long "
      "(no line break in the 16 MiB after line 1)"], None),
    ("skip_rows past the end", _plain_table, {"skip_rows": 1000},
     ["has no line after the 1000 skipped; lower skip_rows: it has 301 lines"],
     "has no line after the 1000 skipped; lower --skip-rows: it has 301 lines"),
    ("skip_rows onto blank lines", lambda p: _write(p, _text([HEADER_LINE] + _rows() + [""] * 5), ".csv"),
     {"skip_rows": 301}, ["has no line after the 301 skipped; lower skip_rows: lines 302-306 are blank"], None),
    ("a header and no numbers", _header_only, {},
     ["has no row of numbers in the 2 lines read (none splits into 4 numbers by ',')", "skip_rows"], None),
    ("rows of 4 and 5 fields", lambda p: _write(p, _text([HEADER_LINE] + [
        r + (",1.0" if k % 2 else "") for k, r in enumerate(_rows(n=30))]), ".csv"), {},
     ["the delimiter could not be detected (the last 20 of the 31 lines read do not split into the same number of "
      "fields by any delimiter; by ',' into 4 to 5)", "delimiter"], None),
    ("skip_rows onto a units row", lambda p: _write(p, _text(["# v2", "time,gx,gy,gz", "s,deg/s,deg/s,deg/s"] + _rows()),
                                                   ".csv"), {"skip_rows": 2},
     ["log.csv, line 3: the line after the 2 skipped is a units row (s, deg/s, deg/s, deg/s), under the header "
      "line 2; pass skip_rows=1 (the lines before the header), or leave skip_rows out"],
     "pass --skip-rows 1 (the lines before the header), or leave --skip-rows out"),
    ("a header of 3 names over rows of 4", lambda p: _write(p, _text(["t [s],gx [deg/s],gy [deg/s]"] + _rows()), ".csv"),
     {}, ["has no header line naming the columns (line 1, above the first row of numbers, has 3 fields by ',', "
          "the rows 4)"], None),
    ("no header line", lambda p: _write(p, _text(_rows()), ".csv"), {},
     ["has no header line naming the columns (line 1, its first, is a row of numbers)"], None),
    ("skip_rows past the header", _plain_table, {"skip_rows": 1},
     ["has no header line naming the columns (line 2, the first after the 1 skipped, is a row of numbers; lower "
      "skip_rows if the header is above it)"], "lower --skip-rows if the header is above it"),
    ("a units row contradicting the header", _units_contradict, {},
     ["column gx [rad/s]: the units row under the header says 'deg/s', the header's name says 'rad/s'"], None),
]


@pytest.mark.parametrize("build, options, fragments, flagged", [c[1:] for c in REFUSED], ids=[c[0] for c in REFUSED])
def test_a_refusal_says_what_was_found(tmp_path, build, options, fragments, flagged):
    path = build(tmp_path)
    with pytest.raises(InputError) as info:
        read_imu_log(path, **options)
    message = str(info.value)
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, message
    assert "--" not in message  # a library message names parameters, never flags
    if flagged is not None:
        assert flagged in info.value.named({"skip_rows": "--skip-rows"})


# ---------------------------------------------------------------------------
# Parquet struct columns


def _struct_parquet(tmp_path, gyro_struct="angular_velocity", fields=("x", "y", "z")):
    t, g = _samples()
    table = pa.table({
        "header": pa.StructArray.from_arrays(
            [pa.StructArray.from_arrays([pa.array((t // 1).astype(np.int64)), pa.array(((t % 1) * 1e9).astype(np.int64))],
                                        names=["sec", "nanosec"]), pa.array(["imu"] * N)],
            names=["stamp", "frame_id"]),
        "t": t,
        gyro_struct: pa.StructArray.from_arrays([pa.array(g[:, k]) for k in range(3)], names=list(fields)),
    })
    path = tmp_path / "imu.parquet"
    pq.write_table(table, path)
    return path


STRUCTS = [
    ("fields found by their names", "angular_velocity", ("x", "y", "z"), {}, ["x", "y", "z"]),
    ("fields named by dotted path", "imu", ("p", "q", "r"), {"columns": "imu.p,imu.q,imu.r"},
     ["imu.p", "imu.q", "imu.r"]),
]


@pytest.mark.parametrize("struct, fields, options, keys", [c[1:] for c in STRUCTS], ids=[c[0] for c in STRUCTS])
def test_parquet_struct_fields_are_columns_by_dotted_path(tmp_path, struct, fields, options, keys):
    path = _struct_parquet(tmp_path, struct, fields)
    t, g = _samples()
    log = read_imu_log(path, units="deg/s", time_unit="s", time_column="t", **options)
    assert log.inferred["gyro_columns"] == [f"{struct}.{f}" for f in fields]
    for k, key in enumerate(keys):
        np.testing.assert_array_equal(log.gyro[key], g[:, k])


def test_parquet_struct_fields_are_listed_when_none_is_recognised(tmp_path):
    path = _struct_parquet(tmp_path, "imu", ("p", "q", "r"))
    with pytest.raises(InputError) as info:
        read_imu_log(path, units="deg/s", time_unit="s")
    # the advice names columns the reader can take: the fields' dotted paths
    assert "'imu.p', 'imu.q', 'imu.r'" in str(info.value) and "columns" in str(info.value)


# ---------------------------------------------------------------------------
# a column that states a rate unit under a name that is not a gyro axis's


#: (id, the column's name, the columns the note advises, whether that advice reads it: one unit for all)
NOTED = [
    ("a name with no axis", "yaw [deg/s]", "gx,gy,yaw", True),
    ("a rate in rad/s, a name with a space", "rot z (rad/s)", "2,3,4", False),
    ("a name of letters beyond ASCII", "ωy2 [deg/s]", "gx,gy,ωy2", True),
]


@pytest.mark.parametrize("name, columns, readable", [c[1:] for c in NOTED], ids=[c[0] for c in NOTED])
def test_an_unrecognised_rate_column_is_named_in_a_note(tmp_path, name, columns, readable):
    t, g = _samples()
    lines = [",".join(["t [s]", "gx [deg/s]", "gy [deg/s]", name, "temp [degC]"])]
    lines += [",".join([repr(float(t[k])), *(repr(float(v)) for v in g[k]), "25.0"]) for k in range(N)]
    path = _write(tmp_path, _text(lines), ".csv")
    log = read_imu_log(path)
    assert list(log.gyro) == ["x", "y"]
    notes = [str(n) for n in log.inferred["notes"] if name in str(n)]
    assert len(notes) == 1 and "not named as a gyro axis: left out" in notes[0], log.inferred["notes"]
    assert "temp" not in notes[0]  # a temperature states no rate unit
    assert f"columns='{columns}'" in notes[0]
    if readable:  # the note's advice reads the column
        taken = read_imu_log(path, columns=columns)
        np.testing.assert_array_equal(taken.gyro[name], g[:, 2])


@pytest.mark.parametrize("name", ["ωz [deg/s]", "Ωz [deg/s]", "omega_z [deg/s]"])
def test_omega_names_a_gyro_axis(tmp_path, name):
    t, g = _samples()
    lines = [",".join(["t [s]", "ωx [deg/s]", "ωy [deg/s]", name])] + _rows()
    log = read_imu_log(_write(tmp_path, _text(lines), ".csv"))
    assert list(log.gyro) == ["x", "y", "z"]
    np.testing.assert_array_equal(log.gyro["z"], g[:, 2])
    assert not [n for n in log.inferred["notes"] if "left out" in str(n)]


def test_a_cr_only_table_is_sized_as_its_lf_twin(tmp_path):
    """The memory plan's row estimate counts CR-only lines as it counts LF ones (the same bytes but the breaks)."""
    lf = _write(tmp_path, _text([HEADER_LINE] + _rows(n=5000)), ".csv")
    (tmp_path / "cr").mkdir()
    cr = _write(tmp_path / "cr", _text([HEADER_LINE] + _rows(n=5000), "\r"), ".csv")
    assert estimated_samples(cr, "csv") == estimated_samples(lf, "csv")
    assert abs(estimated_samples(lf, "csv") - 5001) < 0.02 * 5001  # the mean line length of a uniform table

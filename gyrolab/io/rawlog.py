"""The project's raw log format: what the logger writes to the SD card.

A raw log is two (or three) files with the same stem in one folder:

``<stem>.csv``
    A header row, then integers only, one row per sample, columns
    :data:`COLUMNS` = ``t_us,gx,gy,gz,ax,ay,az,temp``:

    - ``t_us``: time since logging start [us]. The SD logger is timer-driven,
      so time stamps are exact multiples of the sample period and Allan
      analysis needs no resampling; the reader checks it.
    - ``gx, gy, gz``: MPU-3050 gyro output per axis [LSB] (int16,
      131 LSB/(deg/s) at +-250 deg/s).
    - ``ax, ay, az``: accelerometer output per axis [LSB] (int16). The
      MPU-3050 has no accelerometer of its own; it reads an external one on
      its auxiliary I2C bus, here an Analog Devices ADXL345 in
      full-resolution mode (256 LSB/g, 13 bits at +-16 g).
    - ``temp``: the MPU-3050's die temperature sensor [LSB] (int16;
      datasheet: ``T[degC] = 35 + (raw + 13200) / 280``).

``<stem>.meta.json``
    The format id (:data:`FORMAT_ID`), the sensor constants needed to
    convert counts to physical units, the sample period, each column's unit
    and description, and the provenance (for a simulated log: the generator,
    its algorithm version, the seed and every parameter with its unit).
    JSON with sorted keys and a trailing newline; no creation time stamps and
    no absolute paths, so a log regenerates byte for byte.

``<stem>.reference.csv`` (rate-table runs only)
    ``t_us,commanded_rate_dps``: the table's commanded rate at each sample
    [deg/s], the reference against which accuracy is judged. Present exactly
    when the meta file's ``reference`` entry is not null.

Raw data is immutable: :func:`write_raw_log` refuses to overwrite and, by
default, leaves the files read-only; :func:`read_raw_log` only reads, and
returns the log as a :class:`gyrolab.io.ImuLog` in physical units with its
temperature, meta data and reference (``gyrolab.io.read_imu_log`` calls it).
The sensor constants the meta file records (:class:`gyrolab.model.GyroSpec`,
:class:`gyrolab.model.AccelSpec`, :class:`gyrolab.model.Thermometer`) live in
:mod:`gyrolab.model`.
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import re
from dataclasses import dataclass, replace
from io import StringIO
from pathlib import Path

import numpy as np

from .._lazy import lazy_import
from ..errors import GyrolabError, InputError, OptionError, ParameterText
from ..model import ADXL345, MPU3050, MPU3050_THERMOMETER, Thermometer, sample_period_us
from ..timing import check_timing, uniform_timing
from ..units import STANDARD_GRAVITY
from .imulog import ImuLog

pd = lazy_import("pandas")  # only the writer (write_raw_log takes DataFrames) needs it; reading uses numpy

__all__ = [
    "FORMAT_ID",
    "COLUMNS",
    "REFERENCE_COLUMNS",
    "has_meta",
    "make_meta",
    "write_raw_log",
    "read_raw_log",
    "meta_path",
]

#: The format id every ``.meta.json`` carries; bumped on incompatible changes.
FORMAT_ID = "gyrolab-raw-log/1"
#: The columns of a raw log's ``.csv``, in the order the logger writes them.
COLUMNS = ("t_us", "gx", "gy", "gz", "ax", "ay", "az", "temp")
#: The columns of a rate-table run's ``.reference.csv``.
REFERENCE_COLUMNS = ("t_us", "commanded_rate_dps")

_INT16 = (-32768, 32767)
_AXES = ("x", "y", "z")


def _column_meta(spec, accel, thermometer):
    gyro = f"{spec.name} {{}}-axis angular rate output, {spec.sensitivity:g} LSB/(deg/s), +-{spec.full_scale:g} deg/s"
    acc = f"{accel.name}: {{}}-axis specific force, {accel.sensitivity:g} LSB/g"
    columns = {
        "t_us": {
            "unit": "us",
            "description": "time since logging start; exact multiples of the sample period (timer-driven logger)",
        },
        "temp": {
            "unit": "LSB",
            "description": (
                f"{thermometer.name}; T[degC] = {thermometer.offset:g} + (raw + {thermometer.count_offset:g})"
                f" / {thermometer.sensitivity:g}"
            ),
        },
    }
    for axis in _AXES:
        columns[f"g{axis}"] = {"unit": "LSB", "description": gyro.format(axis)}
        columns[f"a{axis}"] = {"unit": "LSB", "description": acc.format(axis)}
    return columns


def make_meta(dt, *, description, provenance, reference=False, spec=MPU3050, accel=ADXL345,
              thermometer=MPU3050_THERMOMETER):
    """Build the content of a raw log's ``.meta.json``.

    Parameters
    ----------
    dt : float
        Sample period, a whole number of microseconds. [s]
    description : str
        What was recorded, under which conditions.
    provenance : dict
        Where the data come from. A simulated log gives ``generator``,
        ``algorithm_version``, ``seed`` and ``parameters`` (every parameter
        with its unit); a recorded one gives at least ``generator``.
    reference : bool
        Whether the log has a ``.reference.csv`` (rate-table runs).
    spec : GyroSpec
        The gyro's constants.
    accel : AccelSpec
        The accelerometer's constants.
    thermometer : Thermometer
        The temperature sensor's conversion.

    Returns
    -------
    meta : dict
        Plain JSON-ready data; :func:`write_raw_log` checks and writes it.
    """
    meta = {
        "format": FORMAT_ID,
        "description": str(description),
        "sample_period_s": float(dt),
        "sensors": {
            "gyro": {
                "part": spec.name,
                "sensitivity_lsb_per_dps": float(spec.sensitivity),
                "full_scale_dps": float(spec.full_scale),
            },
            "accelerometer": {
                "part": accel.name,
                "sensitivity_lsb_per_g": float(accel.sensitivity),
                "count_min_lsb": int(accel.count_min),
                "count_max_lsb": int(accel.count_max),
            },
            "temperature": {
                "part": thermometer.name,
                "conversion": "T[degC] = offset_degC + (raw + count_offset_lsb) / sensitivity_lsb_per_degC",
                "offset_degC": float(thermometer.offset),
                "count_offset_lsb": float(thermometer.count_offset),
                "sensitivity_lsb_per_degC": float(thermometer.sensitivity),
            },
        },
        "columns": _column_meta(spec, accel, thermometer),
        "reference": None,
        "provenance": provenance,
    }
    if reference:
        meta["reference"] = {
            "description": "the rate table's commanded rate about the sensor's x axis, the reference for accuracy",
            "columns": {
                "t_us": {"unit": "us", "description": "time since logging start, the same as the log's"},
                "commanded_rate_dps": {"unit": "deg/s", "description": "commanded table rate"},
            },
        }
    return meta


# ---------------------------------------------------------------- meta checks


def _get(meta, dotted, file, kind):
    node = meta
    for i, key in enumerate(dotted.split(".")):
        if not isinstance(node, dict) or key not in node:
            raise InputError(
                f"the meta data has no '{dotted}'",
                f"add it ({kind}); see gyrolab.io.rawlog.make_meta for the layout",
                file=file,
            )
        node = node[key]
    return node


def _get_number(meta, dotted, file, unit, *, positive=True):
    value = _get(meta, dotted, file, f"a number [{unit}]")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or (
        positive and value <= 0
    ):
        want = "a positive finite number" if positive else "a finite number"
        raise InputError(f"'{dotted}' is {value!r}, expected {want} [{unit}]", "correct the meta file", file=file)
    return float(value)


@dataclass(frozen=True)
class _Format:
    """The checked numbers of a meta file (private)."""

    dt: float
    period_us: int
    gyro_sensitivity: float
    accel_sensitivity: float
    thermometer: Thermometer
    has_reference: bool


def _check_meta(meta, file):
    if not isinstance(meta, dict):
        raise InputError(
            f"the meta data is a {type(meta).__name__}, expected a JSON object",
            "see gyrolab.io.rawlog.make_meta for the layout",
            file=file,
        )
    fmt = meta.get("format")
    if fmt is None:
        raise InputError(
            "the meta data has no 'format'",
            f"a raw log's meta file starts with \"format\": \"{FORMAT_ID}\"",
            file=file,
        )
    if fmt != FORMAT_ID:
        raise InputError(
            f"format is {fmt!r}, this reader reads {FORMAT_ID!r}",
            "convert the log to this format or read it with the gyrolab version that wrote it",
            file=file,
        )
    dt = _get_number(meta, "sample_period_s", file, "s")
    period_us = sample_period_us(dt, "'sample_period_s'", file=file)
    gyro = _get_number(meta, "sensors.gyro.sensitivity_lsb_per_dps", file, "LSB/(deg/s)")
    acc = _get_number(meta, "sensors.accelerometer.sensitivity_lsb_per_g", file, "LSB/g")
    therm = Thermometer(
        name=str(_get(meta, "sensors.temperature.part", file, "the sensor's name")),
        offset=_get_number(meta, "sensors.temperature.offset_degC", file, "degC", positive=False),
        count_offset=_get_number(meta, "sensors.temperature.count_offset_lsb", file, "LSB", positive=False),
        sensitivity=_get_number(meta, "sensors.temperature.sensitivity_lsb_per_degC", file, "LSB/degC"),
    )
    columns = _get(meta, "columns", file, "one entry per column")
    for name in COLUMNS:
        entry = columns.get(name) if isinstance(columns, dict) else None
        if not isinstance(entry, dict) or "unit" not in entry or "description" not in entry:
            raise InputError(
                f"'columns.{name}' is missing or lacks 'unit' and 'description'",
                "describe every column with its unit",
                file=file,
            )
    provenance = _get(meta, "provenance", file, "where the data come from")
    if not isinstance(provenance, dict) or "generator" not in provenance:
        raise InputError(
            "'provenance' must be an object with at least a 'generator'",
            "say which logger or simulator wrote the data",
            file=file,
        )
    reference = _get(meta, "reference", file, "null, or the reference file's description")
    if reference is not None and not isinstance(reference, dict):
        raise InputError(
            f"'reference' is {reference!r}, expected null or an object",
            "use null for logs without a commanded-rate reference",
            file=file,
        )
    return _Format(dt, period_us, gyro, acc, therm, reference is not None)


# ------------------------------------------------------------------ csv parsing


def _decode(raw, file):
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise InputError(
            f"byte {raw[exc.start]:#04x} is not ASCII",
            "a raw log holds a header and integers only; was the file saved by a spreadsheet?",
            file=file,
            line=line,
        ) from None
    if "\r" in text:
        text = text.replace("\r\n", "\n")
        if "\r" in text:
            line = text[: text.index("\r")].count("\n") + 1
            raise InputError("stray carriage return", "use \\n (or \\r\\n) line ends", file=file, line=line)
    return text


def _split_lines(text, file):
    if not text:
        raise InputError("the file is empty", f"a raw log starts with the header row {','.join(COLUMNS)}", file=file)
    lines = text.split("\n")
    if lines[-1] == "":
        lines.pop()
    return lines


def _parse_header(line, expected, file):
    names = line.split(",")
    seen = {}
    for i, name in enumerate(names, start=1):
        if name in seen:
            raise InputError(
                f"column name {name!r} appears twice (columns {seen[name]} and {i})",
                "each column once",
                file=file,
                line=1,
                column=i,
            )
        seen[name] = i
        if name not in expected:
            raise InputError(
                f"unexpected column {name!r}",
                f"the columns are {','.join(expected)}",
                file=file,
                line=1,
                column=i,
            )
    for name in expected:
        if name not in seen:
            raise InputError(
                f"missing column {name!r}",
                f"the header must name {','.join(expected)}",
                file=file,
                line=1,
            )
    return names


def _parse_body(lines, names, file, *, integer):
    """Parse data rows into an (n, ncols) array, locating any bad cell (private)."""
    ncol = len(names)
    body = lines[1:]
    if not body:
        raise InputError("the file has a header but no data rows", "record at least one sample", file=file)
    fields = np.fromiter((line.count(",") for line in body), dtype=np.int64, count=len(body))
    bad = np.flatnonzero(fields != ncol - 1)
    if bad.size:
        row = int(bad[0])
        if body[row] == "":
            raise InputError("empty line", "remove blank lines inside the log", file=file, line=row + 2)
        raise InputError(
            f"{fields[row] + 1} fields, expected {ncol} ({','.join(names)})",
            "every row has one value per column",
            file=file,
            line=row + 2,
        )
    text = "\n".join(body)
    pattern = r"[^0-9,\n-]" if integer else r"[^0-9,\n.eE+-]"
    match = re.search(pattern, text)
    if match is None:
        try:
            values = np.loadtxt(
                StringIO(text), delimiter=",", dtype=np.int64 if integer else np.float64, ndmin=2, comments=None
            )
        except (ValueError, OverflowError):
            values = None
        if values is not None and values.shape == (len(body), ncol):
            return values
    _raise_bad_cell(body, names, file, integer)
    raise AssertionError("unreachable: _raise_bad_cell always raises")  # pragma: no cover


_INT_CELL = re.compile(r"-?[0-9]+")
_FLOAT_CELL = re.compile(r"[-+]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?")


def _raise_bad_cell(body, names, file, integer):
    pattern = _INT_CELL if integer else _FLOAT_CELL
    for row, line in enumerate(body):
        for col, cell in enumerate(line.split(",")):
            if pattern.fullmatch(cell):
                if integer and not -(2**63) <= int(cell) < 2**63:
                    raise InputError(
                        f"{cell} is far outside the int16 range",
                        "raw counts are int16 (-32768..32767)",
                        file=file,
                        line=row + 2,
                        column=names[col],
                    )
                continue
            what = "an empty cell" if cell == "" else f"{cell!r} is not {'an integer' if integer else 'a number'}"
            hint = (
                "a raw log holds integers only (counts and microseconds)"
                if integer
                else "the commanded rate is a decimal number [deg/s]"
            )
            raise InputError(what, hint, file=file, line=row + 2, column=names[col])
    raise InputError(  # pragma: no cover - the fast path only fails on a bad cell
        "the data rows could not be parsed", "check the file by hand", file=file
    )


def _where(file, row, column):
    """InputError location of data row `row` (0-based): a file's line, or a frame's row (private)."""
    if file is None:
        return {"what_suffix": f" (row {row})", "where": {"column": column}}
    return {"what_suffix": "", "where": {"file": file, "line": row + 2, "column": column}}


def _check_time(t_us, period_us, file):
    loc = _where(file, 0, "t_us")
    if t_us[0] < 0:
        raise InputError(
            f"t_us is {t_us[0]}, negative" + loc["what_suffix"],
            "time counts from the start of logging",
            **loc["where"],
        )
    step = np.diff(t_us)
    bad = np.flatnonzero(step != period_us)
    if not bad.size:
        return
    i = int(bad[0])
    loc = _where(file, i + 1, "t_us")
    if step[i] <= 0:
        raise InputError(
            f"t_us goes from {t_us[i]} to {t_us[i + 1]}" + loc["what_suffix"] + ": time must increase from row to row",
            "the log is out of order or has a repeated sample; it is not a valid raw log",
            **loc["where"],
        )
    raise InputError(
        f"t_us steps by {step[i]} us from {t_us[i]} to {t_us[i + 1]}" + loc["what_suffix"]
        + f", but the sample period is {period_us} us",
        "the logger is timer-driven, so a different step means dropped samples or a wrong "
        "sample_period_s; split the log at the gap (gyrolab never resamples silently)",
        **loc["where"],
    )


def _check_int16(values, names, file):
    for col, name in enumerate(names):
        if name == "t_us":
            continue
        column = values[:, col]
        out = np.flatnonzero((column < _INT16[0]) | (column > _INT16[1]))
        if out.size:
            row = int(out[0])
            loc = _where(file, row, name)
            raise InputError(
                f"{column[row]} is outside the int16 range -32768..32767" + loc["what_suffix"],
                "raw counts are int16; a value beyond is a corrupt or converted file",
                **loc["where"],
            )


def _read_table(path, expected, *, integer):
    """(names, values, SHA-256 of the bytes parsed): the file opened and read once."""
    file = path
    with open(path, "rb") as handle:
        raw = handle.read()
    lines = _split_lines(_decode(raw, file), file)
    names = _parse_header(lines[0], expected, file)
    values = _parse_body(lines, names, file, integer=integer)
    return names, values, hashlib.sha256(raw).hexdigest()


# --------------------------------------------------------------------- reading


def _stem_of(path):
    path = Path(path)
    name = path.name
    for suffix in (".reference.csv", ".meta.json", ".csv"):
        if name.endswith(suffix):
            return path.with_name(name[: -len(suffix)])
    return path


#: The last meta file :func:`is_raw_meta` read whole, {str(path): (its stat signature, its bytes)}, so that
#: detecting a raw log and reading it open the meta file once.
_META_READ = {}
_META_CACHED_BYTES = 1 << 20


def _signature(st):
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


def _meta_bytes(path):
    """The bytes of the meta file: those :func:`is_raw_meta` read, if the file is unchanged since, else read now."""
    hit = _META_READ.pop(str(path), None)
    if hit is not None and hit[0] == _signature(os.stat(path)):
        return hit[1]
    with open(path, "rb") as handle:
        return handle.read()


def _read_meta(path):
    """(the meta file's JSON, SHA-256 of its bytes)."""
    if not path.is_file():
        raise InputError(
            "the meta file is missing",
            "every raw log needs its <stem>.meta.json beside the <stem>.csv",
            file=path,
        )
    raw = _meta_bytes(path)
    try:
        meta = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 ({exc.reason})", "save the meta file as UTF-8 JSON", file=path) from None
    except json.JSONDecodeError as exc:
        raise InputError(
            f"not valid JSON ({exc.msg})", "fix the JSON syntax", file=path, line=exc.lineno, column=exc.colno
        ) from None
    return meta, hashlib.sha256(raw).hexdigest()


def is_raw_meta(path):
    """Whether `path` is meant as a gyrolab raw-log meta file.

    It is when it names the format (``gyrolab-raw-log``) anywhere in its first
    MiB, so that a damaged meta file of a raw log is still reported as such; a
    ``<stem>.meta.json`` of another program beside a ``<stem>.csv`` is not one,
    and the CSV is then read as a plain table.

    Parameters
    ----------
    path : str or pathlib.Path

    Returns
    -------
    bool
    """
    try:
        with open(path, "rb") as f:
            st = os.fstat(f.fileno())
            head = f.read(_META_CACHED_BYTES + 1)
    except OSError:
        return True  # unreadable: the raw-log reader says why
    _META_READ.clear()
    if len(head) <= _META_CACHED_BYTES:  # the whole file: kept for read_raw_log, which then need not open it again
        _META_READ[str(path)] = (_signature(st), head)
    return FORMAT_ID.split("/")[0].encode() in head[:_META_CACHED_BYTES]


def meta_path(path):
    """The meta file that makes `path` a raw log: ``<stem>.meta.json`` beside ``<stem>.csv``.

    Parameters
    ----------
    path : str or pathlib.Path
        A ``<stem>.csv`` or ``<stem>.meta.json``.

    Returns
    -------
    pathlib.Path
        The meta file's path (which may not exist: then `path` is no raw log).
    """
    path = Path(path)
    if path.name.endswith(".meta.json"):
        return path
    return path.with_name(path.stem + ".meta.json")


def has_meta(path):
    """Whether the meta file :func:`meta_path` names exists beside `path`.

    A ``<stem>.csv`` whose name leaves no room for ``.meta.json`` (the file system's limit on a
    name, 255 bytes on most) cannot have one: False, where asking the file system would fail.
    """
    try:
        return meta_path(path).is_file()
    except OSError as exc:
        if exc.errno == errno.ENAMETOOLONG:
            return False
        raise


def read_raw_log(path, *, sample_rate=None, time_column=None):
    """Read a raw log (``.csv`` + ``.meta.json`` [+ ``.reference.csv``]) into an ImuLog.

    Every check the format implies is made, and the first failure raised
    with its file, line and column: missing, unexpected or repeated columns,
    ragged rows, empty or non-integer cells, counts outside int16, time that
    does not increase by exactly the sample period, a missing or malformed
    meta file, a wrong format id, a missing or inconsistent reference file.
    The files are opened for reading only.

    Counts become physical units with the meta file's constants: gyro
    ``counts / sensitivity`` [deg/s], accelerometer ``counts / sensitivity``
    [g] times :data:`gyrolab.units.STANDARD_GRAVITY` [m/s^2], temperature by
    the meta file's conversion [degC]. The sample period is the meta file's
    exactly: the time stamps are checked to step by exactly that many
    microseconds, so there is no jitter to measure.

    Parameters
    ----------
    path : str or pathlib.Path
        The log's ``.csv`` file, its ``.meta.json`` or its stem (the path
        without extension).
    sample_rate : float, optional
        A stated sample rate, checked against the meta file's (within
        :data:`gyrolab.timing.RATE_TOLERANCE`), or used with
        ``time_column="none"``. [Hz]
    time_column : {"t_us", "none"}, optional
        ``"none"`` ignores the time stamps (then `sample_rate` is required).

    Returns
    -------
    gyrolab.io.ImuLog
        Format ``"gyrolab-raw-log"``, with :attr:`~gyrolab.io.ImuLog.temperature`,
        :attr:`~gyrolab.io.ImuLog.meta` and, for a rate-table run,
        :attr:`~gyrolab.io.ImuLog.reference` filled in.

    Raises
    ------
    InputError
        On any malformed file, naming the file, line and column.
    """
    stem = _stem_of(path)
    csv_path = stem.with_name(stem.name + ".csv")
    meta_file = stem.with_name(stem.name + ".meta.json")
    ref_path = stem.with_name(stem.name + ".reference.csv")
    if not csv_path.is_file():
        raise InputError(
            "no such raw log",
            f"give the path of an existing <stem>.csv or its stem (looked for {csv_path.name})",
            file=csv_path,
        )
    meta, meta_sha = _read_meta(meta_file)
    fmt = _check_meta(meta, meta_file)

    names, values, csv_sha = _read_table(csv_path, COLUMNS, integer=True)
    _check_int16(values, names, csv_path)
    t_us = values[:, names.index("t_us")]
    _check_time(t_us, fmt.period_us, csv_path)

    reference = None
    files = {csv_path.name: csv_sha, meta_file.name: meta_sha}  # each file's hash from the bytes parsed
    if fmt.has_reference:
        if not ref_path.is_file():
            raise InputError(
                "the reference file is missing",
                f"the meta file announces a reference; put {ref_path.name} beside the log",
                file=ref_path,
            )
        reference, files[ref_path.name] = _read_reference(ref_path, t_us)
    elif ref_path.exists():
        raise InputError(
            "a reference file lies beside a log whose meta file has \"reference\": null",
            "describe the reference in the meta file, or move the stray file away",
            file=ref_path,
        )

    def column(name):
        return values[:, names.index(name)].astype(np.float64)

    gyro = {axis: column(f"g{axis}") / fmt.gyro_sensitivity for axis in _AXES}
    accel = {axis: column(f"a{axis}") / fmt.accel_sensitivity * STANDARD_GRAVITY for axis in _AXES}
    inferred = {
        "format": "gyrolab-raw-log",
        "notes": [],
        "gyro_columns": ["gx", "gy", "gz"],
        "gyro_unit": "counts (converted with the sensitivity in the meta file)",
        "accel_columns": ["ax", "ay", "az"],
        "accel_unit": "counts (converted with the sensitivity in the meta file)",
    }

    def line_of(row):
        return row + 2  # one header line and no blank lines (the format's rule)

    if time_column is not None and str(time_column).lower() == "none":
        if sample_rate is None:
            raise OptionError("sample_rate", f"{csv_path}: {{@time_column=none}} needs {{@sample_rate}} in Hz")
        stamps = None
        timing = uniform_timing(len(t_us), sample_rate)
        inferred.update(time_column=None, time_source=ParameterText("stated sample rate ({@sample_rate})"))
    else:
        if time_column is not None and str(time_column) not in ("t_us", "1"):
            raise OptionError("time_column", f"{csv_path}: a raw log's time column is t_us; leave {{@time_column}} out")
        stamps = t_us.astype(np.float64) / 1e6
        stamps = stamps - stamps[0]
        # The stamps step by exactly the period (checked above): the period is the meta file's, not the
        # median of differences of rounded floats, and there is no jitter. check_timing still compares
        # a stated sample rate with the stamps.
        timing = replace(
            check_timing(stamps, sample_rate, file=csv_path, line_of=line_of),
            dt=fmt.dt, sample_rate=1.0 / fmt.dt, jitter_std=0.0, jitter_max=0.0,
        )
        inferred.update(time_column="t_us", time_unit="us", time_source="time column")
    return ImuLog(
        path=csv_path, format="gyrolab-raw-log", sha256=files[csv_path.name], gyro=gyro, accel=accel,
        timestamps=stamps, timing=timing, temperature=fmt.thermometer.to_celsius(column("temp")),
        reference=reference, meta=meta, inferred=inferred, files=files, line_of=line_of,
    )


def _read_reference(path, t_us):
    names, values, sha = _read_table(path, REFERENCE_COLUMNS, integer=False)
    ref_t = values[:, names.index("t_us")]
    rate = values[:, names.index("commanded_rate_dps")]
    if not np.isfinite(rate).all():
        row = int(np.flatnonzero(~np.isfinite(rate))[0])
        raise InputError(
            "the commanded rate is not finite", "give a number [deg/s]", file=path, line=row + 2,
            column="commanded_rate_dps",
        )
    if ref_t.size != t_us.size:
        raise InputError(
            f"{ref_t.size} rows but the log has {t_us.size} samples",
            "the reference gives the commanded rate at every sample of the log",
            file=path,
        )
    mismatch = np.flatnonzero(ref_t != t_us)
    if mismatch.size:
        row = int(mismatch[0])
        raise InputError(
            f"t_us is {ref_t[row]:g} where the log has {t_us[row]}",
            "the reference's time stamps must be the log's",
            file=path,
            line=row + 2,
            column="t_us",
        )
    return rate, sha


# --------------------------------------------------------------------- writing


def _frame_values(frame):
    if not isinstance(frame, pd.DataFrame):
        raise GyrolabError(
            f"frame must be a pandas DataFrame with columns {','.join(COLUMNS)}, got {type(frame).__name__}"
        )
    missing = [c for c in COLUMNS if c not in frame.columns]
    extra = [c for c in frame.columns if c not in COLUMNS]
    if missing or extra:
        raise InputError(
            f"frame has columns {list(frame.columns)}; missing {missing}, unexpected {extra}",
            f"give exactly {','.join(COLUMNS)}",
        )
    cols = []
    for name in COLUMNS:
        column = frame[name]
        if not pd.api.types.is_integer_dtype(column.dtype):
            raise InputError(
                f"frame column {name!r} has dtype {column.dtype}, expected integers",
                "quantise to counts first (gyrolab.model.rate_to_counts)",
                column=name,
            )
        cols.append(column.to_numpy(dtype=np.int64))
    values = np.column_stack(cols)
    if values.shape[0] < 1:
        raise InputError("frame has no rows", "a raw log holds at least one sample")
    return values


def _format_table(header, rows_text):
    return ",".join(header) + "\n" + rows_text


def write_raw_log(stem_path, frame, meta, reference=None, *, read_only=True):
    """Write a raw log: ``<stem>.csv``, ``<stem>.meta.json`` [, ``<stem>.reference.csv``].

    The data are checked as :func:`read_raw_log` would check them, so every
    written log reads back. Raw data are immutable: if any of the files
    exists, nothing is written.

    Parameters
    ----------
    stem_path : str or pathlib.Path
        The log's path without extension (a trailing ``.csv`` is dropped). Its
        folder must exist.
    frame : pandas.DataFrame
        Integer columns :data:`COLUMNS`: ``t_us`` [us], counts [LSB].
    meta : dict
        The meta data (:func:`make_meta`); written as JSON with sorted keys,
        two-space indentation and a trailing newline.
    reference : pandas.DataFrame, optional
        ``t_us`` [us] (the log's) and ``commanded_rate_dps`` [deg/s], written
        with 6 decimals (1e-6 deg/s, far below one gyro count). Required
        exactly when ``meta["reference"]`` is not None.
    read_only : bool
        Leave the written files read-only (mode 0444).

    Returns
    -------
    paths : tuple of pathlib.Path
        The files written.

    Raises
    ------
    InputError
        If a file exists already, or the data or meta data are malformed.
    """
    stem = _stem_of(stem_path)
    csv_path = stem.with_name(stem.name + ".csv")
    meta_path = stem.with_name(stem.name + ".meta.json")
    ref_path = stem.with_name(stem.name + ".reference.csv")
    if not stem.parent.is_dir():
        raise InputError("the folder does not exist", "create it first", file=stem.parent)

    fmt = _check_meta(meta, None)
    values = _frame_values(frame)
    _check_int16(values, COLUMNS, None)
    _check_time(values[:, 0], fmt.period_us, None)
    try:
        meta_text = json.dumps(meta, sort_keys=True, indent=2, allow_nan=False) + "\n"
    except (TypeError, ValueError) as exc:
        raise InputError(
            f"the meta data cannot be written as JSON ({exc})", "use plain numbers, strings, lists and dicts"
        ) from None

    files = [(csv_path, _format_table(COLUMNS, _int_rows(values)))]
    if fmt.has_reference != (reference is not None):
        raise InputError(
            "meta['reference'] and the reference argument disagree",
            "give a reference frame exactly when the meta data describe one (make_meta(reference=True))",
        )
    if reference is not None:
        files.append((ref_path, _reference_text(reference, values[:, 0])))
    files.append((meta_path, meta_text))

    for path, _ in files:
        if path.exists():
            raise InputError(
                "exists already; raw data are immutable",
                "write to a new stem, or remove the old log by hand if it really must go",
                file=path,
            )
    written = []
    try:
        for path, text in files:
            with open(path, "x", encoding="ascii", newline="\n") as handle:
                written.append(path)
                handle.write(text)
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        raise
    if read_only:
        for path in written:
            os.chmod(path, 0o444)
    return tuple(written)


def _int_rows(values):
    return "".join(",".join(map(str, row)) + "\n" for row in values.tolist())


def _reference_text(reference, t_us):
    if not isinstance(reference, pd.DataFrame) or list(reference.columns) != list(REFERENCE_COLUMNS):
        raise InputError(
            "reference must be a DataFrame with columns t_us,commanded_rate_dps",
            "give the commanded rate [deg/s] at each sample's t_us",
        )
    ref_t = reference["t_us"].to_numpy()
    if ref_t.shape != t_us.shape or not np.array_equal(ref_t, t_us):
        raise InputError("reference t_us differ from the log's", "give the commanded rate at every sample of the log")
    rate = reference["commanded_rate_dps"].to_numpy(dtype=np.float64)
    if not np.isfinite(rate).all():
        raise InputError("reference commanded_rate_dps has non-finite values", "give finite rates [deg/s]")
    rows = "".join(f"{t},{r + 0.0:.6f}\n" for t, r in zip(t_us.tolist(), rate.tolist()))
    return _format_table(REFERENCE_COLUMNS, rows)

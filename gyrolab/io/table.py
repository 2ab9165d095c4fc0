"""Text tables (CSV, TSV, ... optionally gzip-compressed) and Parquet files: the column-finding reader.

- text tables (``.csv``, ``.tsv``, ``.txt``, ``.dat``, optionally ``.gz``
  compressed): a header line naming the columns (quoted as RFC 4180 has it),
  any delimiter (comma, tab, semicolon, bar or whitespace, detected), lines
  ending in LF, CRLF or CR, optional preamble lines before the header
  (detected: the header is the line just before the first all-numeric row
  with the same number of fields; or say ``skip_rows``) and an optional units
  row under the header (``s,deg/s``), read as the header's units
  (:mod:`gyrolab.io.sniff`);
- Parquet (``.parquet``, ``.pq``): only the needed columns are read; a struct
  column's fields are columns named by their dotted path (``angular_velocity.x``).

Columns are found by their usual names or named explicitly
(:class:`gyrolab.io.columns.Columns`). A unit written in the header is used;
otherwise the unit must be given: gyrolab never guesses whether numbers are
deg/s or rad/s. Gyro rates come out in deg/s, accelerations in m/s^2 (a ``g``
is :data:`gyrolab.units.STANDARD_GRAVITY`), time in s from the first sample,
and a temperature column, read only when named (``temperature_column``), in degC.
Use :func:`gyrolab.io.read_imu_log`, which checks the options
(:mod:`gyrolab.io.options`) and dispatches here.

This module plans a table from its head (:func:`plan_table`: the columns, units
and scale factors); :mod:`gyrolab.io.chunks` reads it in blocks by that plan (the
table read whole is their concatenation). The rooms it uses, one idea each: :mod:`gyrolab.io.sniff` (the head's lines, delimiter and header
line), :mod:`gyrolab.io.columns` (what each column is), :mod:`gyrolab.io.source`
(the one open of the file, its hash), :mod:`gyrolab.io.rows` (a text table's
rows parsed and checked), :mod:`gyrolab.io.parquet` (a Parquet file's columns).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._lazy import lazy_import
from ..errors import GyrolabError, InputError, OptionError, ParameterText
from ..units import STANDARD_GRAVITY
from .columns import TEMPERATURE_UNITS, Columns, header_columns
from .imulog import owned_float64
from .options import ACCEL_UNITS, DELIMITERS, GYRO_UNITS, TIME_UNITS, canonical_unit, delimiter_option, unit_option
from .parquet import parquet_file
from .sniff import detect_delimiter, find_header, header_gap, preamble_rate_hint, sniff_lines

pa = lazy_import("pyarrow")  # only a Parquet log needs pyarrow

__all__ = [
    "GYRO_UNITS",
    "ACCEL_UNITS",
    "TIME_UNITS",
    "TEXT_SUFFIXES",
    "PARQUET_SUFFIXES",
    "canonical_unit",
    "unit_option",
    "TablePlan",
    "plan_table",
]

#: Suffixes of text tables (each may be followed by ``.gz``).
TEXT_SUFFIXES = frozenset({".csv", ".tsv", ".txt", ".dat"})
#: Suffixes of Parquet files.
PARQUET_SUFFIXES = frozenset({".parquet", ".pq"})


def _rate_factor(kind, unit, sensitivity, cols, idx, path):
    """Factor turning the stored numbers into deg/s (gyro) or m/s^2 (accel)."""
    if kind == "gyro":
        table, base, sopt = GYRO_UNITS, "LSB/(deg/s)", "sensitivity"
    else:
        table, base, sopt = ACCEL_UNITS, "LSB/g", "accel_sensitivity"
    if unit == "counts":
        if sensitivity is None:
            raise OptionError(
                sopt,
                f"{path}: the {kind} columns are raw counts but no sensitivity was given; "
                f"pass {{@{sopt}}} in [{base}] (from the datasheet, e.g. 131 for an MPU-6050 at +-250 deg/s"
                + (")" if kind == "gyro" else "; 16384 for an MPU-6050 at +-2 g)"),
            )
        # counts / sensitivity (as gyrolab.model.counts_to_rate), then * g0 for an accelerometer
        return (1.0 if kind == "gyro" else STANDARD_GRAVITY, sensitivity)
    if sensitivity is not None:
        raise OptionError(
            sopt, f"{path}: {{@{sopt}}} applies to raw counts only, but the {kind} unit is {unit}; leave it out"
        )
    return (table[unit], 1.0)


@dataclass(frozen=True, eq=False)
class TablePlan:
    """What :func:`plan_table` found in a table's head: where the columns are and how to scale them.

    The one column detection behind the table's one reader
    (:func:`gyrolab.io.chunks.iter_chunks`: in blocks, or whole as their concatenation).

    Attributes
    ----------
    path : Path
    fmt : {"csv", "parquet"}
    delimiter : str or None
        The field delimiter of a text table (``" "`` for whitespace); None for Parquet.
    skip : int or None
        Lines before the first data line that the CSV reader skips; None for Parquet.
    gyro_index, accel_index : list of int
        0-based column indices of the gyro and accelerometer axes, in output order.
    gyro_axes, accel_axes : list of str
        Their keys in :attr:`gyrolab.io.ImuLog.gyro` and ``.accel``.
    time_index : int or None
        The time column, None without one.
    time_unit : str or None
        Its unit, a key of :data:`TIME_UNITS`.
    temperature_index : int or None
        The temperature column, when one was asked for (``temperature_column``), else None.
    temperature_factor : tuple or None
        ``(offset, factor)`` turning its numbers into degC, ``(x + offset) * factor``
        (:data:`gyrolab.io.columns.TEMPERATURE_UNITS`).
    inferred : dict
        What was found or assumed (becomes :attr:`gyrolab.io.ImuLog.inferred`).
    sample_rate : float or None
        The stated sample rate. [Hz]
    """

    path: object
    fmt: str
    delimiter: str | None
    skip: int | None
    columns: object
    parquet: object
    gyro_index: list
    gyro_axes: list
    gyro_factor: tuple
    accel_index: list
    accel_axes: list
    accel_factor: tuple | None
    time_index: int | None
    time_unit: str | None
    inferred: dict
    sample_rate: float | None
    temperature_index: int | None = None
    temperature_factor: tuple | None = None

    @property
    def used(self):
        """The column indices read: gyro, accelerometer, then time and temperature (those the table has)."""
        return (self.gyro_index + self.accel_index + ([self.time_index] if self.time_index is not None else [])
                + ([self.temperature_index] if self.temperature_index is not None else []))

    @property
    def names(self):
        """The header name of each column, by index (numbers as text for a table without header)."""
        return self.columns.raw

    def csv_dtypes(self):
        """The dtype pandas reads each used column with: float64, int64 for ns/us stamps (keeps epoch ns exact)."""
        dtypes = {i: np.float64 for i in self.used}
        if self.time_index is not None and self.time_unit in ("ns", "us"):
            dtypes[self.time_index] = np.int64
        return dtypes

    def convert(self, frame, out=None):
        """Scale the columns of `frame` (popped from it) into gyro [deg/s] and accel [m/s^2] dicts.

        Parameters
        ----------
        frame : dict of int to ndarray
            Used column index -> the numbers read.
        out : callable, optional
            ``out(kind, axis)`` ("gyro" or "accel"): the float64 array to write
            that axis into, or None for a new one.

        Returns
        -------
        gyro, accel : dict of str to ndarray of float64
        """
        out = out or (lambda kind, axis: None)
        gyro = {axis: _scaled(frame, i, self.gyro_factor, out("gyro", axis))
                for axis, i in zip(self.gyro_axes, self.gyro_index)}
        accel = {axis: _scaled(frame, i, self.accel_factor, out("accel", axis))
                 for axis, i in zip(self.accel_axes, self.accel_index)}
        return gyro, accel

    def temperature(self, frame, out=None):
        """The temperature column of `frame` (popped from it) in degC, float64 (written into `out` when given)."""
        offset, factor = self.temperature_factor
        arr = _scaled(frame, self.temperature_index, (1.0, 1.0), out)
        if offset != 0.0:
            arr += offset
        if factor != 1.0:
            arr *= factor
        return arr


def plan_table(path, fmt, *, columns, units, sensitivity, time_unit, accel_columns, accel_units,
               accel_sensitivity, skip_rows, delimiter, sample_rate, time_column, temperature_column=None,
               source=None):
    """Find the columns, units and scale factors of a text table or Parquet file from its head.

    The options are those of :func:`gyrolab.io.read_imu_log`, already checked
    there (units canonical, sensitivities and rate positive). A text table's
    head is read (:func:`gyrolab.io.sniff.sniff_lines`); a Parquet file's schema.

    Parameters
    ----------
    path : Path
        The file.
    fmt : {"csv", "parquet"}
        Its format (:func:`gyrolab.io.detect_format`).

    temperature_column : str or int, optional
        The temperature column, by name or 1-based number; not read when omitted.
    source : optional
        The file, already open (:func:`gyrolab.io.chunks.iter_chunks` passes its
        one open of the file); opened here when omitted.

    Returns
    -------
    TablePlan
    """
    inferred = {"format": fmt, "notes": []}
    if fmt == "csv":
        lines, _ = sniff_lines(path, source, skip_rows=skip_rows)
        if not any(s.strip() for _, s in lines):
            raise InputError("has no lines with content", "give a log with a header line and samples", file=path)
        if delimiter is not None:
            delim = delimiter_option(delimiter)
        else:
            delim = detect_delimiter(lines, path)
        header_line, data_line, nfields = find_header(lines, delim, path, skip_rows)
        if header_line is None:
            cols = Columns([str(i + 1) for i in range(nfields)], path, numbered=True)
            skip = data_line - 1
        else:
            cols = header_columns(lines, delim, header_line, data_line, path)
            skip = data_line - 1  # the header, and a units row under it
        inferred.update(
            delimiter=DELIMITERS[delim],
            header_line=header_line,
            preamble=[s for n, s in lines if (header_line or 0) > n and s.strip()][:20],
        )
        if header_line is not None and header_line > 1:
            inferred["notes"].append(f"{header_line - 1} preamble line(s) before the header were skipped")
    else:
        pq = parquet_file(path, source)
        cols = Columns(pq.schema_arrow.names, path, numbered=False)
        skip = None
        delim = None

    # gyro columns
    if columns is None and cols.numbered:
        raise InputError(
            "has no header line naming the columns" + header_gap(lines, delim, data_line, skip_rows),
            "add one (e.g. 't [s],gx [deg/s],gy [deg/s],gz [deg/s]'), or give the gyro columns by number "
            "(e.g. {@columns=2,3,4}) with {@units} and {@sample_rate} or {@time_column}",
            file=path,
        )
    if columns is None:
        detected = cols.find_gyro()
        if not detected:
            raise InputError(
                "no gyro rate columns recognised" + ("" if cols.numbered else f" among {cols.listing()}"),
                "name them with {@columns} (e.g. {@columns=gx,gy,gz}, or by number)",
                file=path,
            )
        g_idx = list(detected.values())
        g_axes = list(detected)
    else:
        columns = _as_list(columns)  # 1 to 3, each spelt once (io.options.option_values)
        g_idx = [cols.resolve(c, "gyro") for c in columns]
        if len(set(g_idx)) != len(g_idx):
            raise OptionError("columns", f"{{@columns}} names the same column twice: {columns}")
        g_axes = cols.axis_keys(g_idx)
    header_units = {cols.unit_of(i, ("deg/s", "rad/s", "counts")) for i in g_idx}
    header_units.discard(None)
    if len(header_units) > 1:
        raise InputError(
            f"the gyro columns state different units in the header: {sorted(header_units)}",
            "convert them to one unit", file=path,
        )
    header_unit = header_units.pop() if header_units else None
    if units is None and header_unit is None:
        raise OptionError(
            "units",
            f"{path}: the unit of the gyro columns ({', '.join(cols.raw[i] for i in g_idx)}) is not stated; "
            "pass {@units=deg/s}, rad/s or counts (with {@sensitivity} in LSB/(deg/s))",
        )
    if units is not None and header_unit is not None and units != header_unit:
        raise OptionError(
            "units",
            f"{path}: {{@units={units}}} contradicts the header, which says the gyro columns are in {header_unit}; "
            "leave {@units} out or fix the header",
        )
    g_unit = units or header_unit
    g_factor = _rate_factor("gyro", g_unit, sensitivity, cols, g_idx, path)

    # temperature column: read only when asked for
    k_idx = k_factor = None
    if temperature_column is not None:
        k_idx = cols.resolve(temperature_column, "temperature")
        if k_idx in g_idx:
            raise OptionError("temperature_column", f"{path}: {{@temperature_column={temperature_column}}} is the "
                                                    f"gyro rate column {cols.raw[k_idx]!r}; name the temperature "
                                                    "column")

    # time column
    t_idx = None
    t_unit = None
    if time_column is not None and str(time_column).lower() == "none":
        inferred["notes"].append(ParameterText("time column ignored ({@time_column=none})"))
    elif time_column is not None:
        t_idx = cols.resolve(time_column, "time")
    else:
        t_idx = cols.find_time(exclude=k_idx)
    if t_idx is not None:
        if t_idx in g_idx:
            raise GyrolabError(f"{path}: column {cols.raw[t_idx]!r} is given both as time and as a gyro column")
        if t_idx == k_idx:
            raise OptionError("temperature_column", f"{path}: {{@temperature_column={temperature_column}}} is the "
                                                    f"time column {cols.raw[t_idx]!r}; name the temperature column")
        header_t = cols.unit_of(t_idx, ("s", "ms", "us", "ns"))
        if fmt == "parquet":
            if pa.types.is_timestamp(pq.schema_arrow.field(cols.raw[t_idx]).type):
                if time_unit is not None:
                    raise OptionError(
                        "time_unit",
                        f"{path}: the time column {cols.raw[t_idx]!r} is a Parquet timestamp, which carries its "
                        "unit; leave {@time_unit} out",
                    )
                header_t = "ns"  # load_parquet turns timestamps into integer ns
        if time_unit is not None and header_t is not None and time_unit != header_t:
            raise OptionError(
                "time_unit",
                f"{path}: {{@time_unit={time_unit}}} contradicts the time column's name, which says {header_t}; "
                "leave {@time_unit} out",
            )
        t_unit = time_unit or header_t
        if t_unit is None:
            raise OptionError(
                "time_unit",
                f"{path}: the unit of the time column {cols.raw[t_idx]!r} is not stated; "
                "pass {@time_unit=s}, ms, us or ns (or {@time_column=none} and {@sample_rate})",
            )
    elif sample_rate is None:
        hint = preamble_rate_hint(inferred.get("preamble", []))
        raise OptionError(
            "sample_rate",
            f"{path}: the log has no time column"
            + ("" if cols.numbered else f" (none of {cols.listing()} is named t, time, timestamp or stamp)")
            + " and no sample rate was given; pass {@sample_rate} in Hz"
            + hint
            + ", or name the time column with {@time_column}",
        )

    if k_idx is not None:  # its unit once it is known to be neither a rate nor the time
        k_unit = cols.temperature_unit(k_idx)
        k_factor = TEMPERATURE_UNITS[k_unit]
        if k_unit != "degC":
            rule = "T - 273.15" if k_unit == "K" else "(T - 32) x 5/9"
            inferred["notes"].append(f"the temperature column {cols.raw[k_idx]!r} is in {k_unit}: converted to "
                                     f"degC ({rule})")

    # accelerometer columns
    a_idx, a_axes, a_factor, a_unit = [], [], None, None
    if accel_columns is not None and [str(c).lower() for c in _as_list(accel_columns)] == ["none"]:
        pass
    else:
        if accel_columns is None:
            detected = cols.find_accel()
            detected = {a: i for a, i in detected.items() if i not in g_idx and i not in (t_idx, k_idx)}
            a_idx, a_axes = list(detected.values()), list(detected)
        else:
            accel_columns = _as_list(accel_columns)
            a_idx = [cols.resolve(c, "accelerometer") for c in accel_columns]
            a_axes = cols.axis_keys(a_idx)
            clash = set(a_idx) & (set(g_idx) | {t_idx, k_idx})
            if clash:
                raise GyrolabError(
                    f"{path}: column {cols.raw[min(clash)]!r} is given both as accelerometer and as gyro, time "
                    "or temperature"
                )
        if a_idx:
            header_a = {cols.unit_of(i, ("m/s^2", "g", "counts")) for i in a_idx} - {None}
            if len(header_a) > 1:
                raise InputError(f"the accelerometer columns state different units: {sorted(header_a)}", file=path)
            header_a = header_a.pop() if header_a else None
            if accel_units is not None and header_a is not None and accel_units != header_a:
                raise OptionError(
                    "accel_units",
                    f"{path}: {{@accel_units={accel_units}}} contradicts the header ({header_a}); leave it out",
                )
            a_unit = accel_units or header_a
            if a_unit is None:
                inferred["notes"].append(ParameterText(
                    f"accelerometer columns {', '.join(cols.raw[i] for i in a_idx)} found but their unit is "
                    "not stated: skipped (pass {@accel_units=m/s^2}, g or counts with {@accel_sensitivity})"
                ))
                a_idx, a_axes = [], []
            else:
                a_factor = _rate_factor("accelerometer", a_unit, accel_sensitivity, cols, a_idx, path)
        elif accel_units is not None or accel_sensitivity is not None:
            raise OptionError(
                "accel_units" if accel_units is not None else "accel_sensitivity",
                f"{path}: {{@accel_units}}/{{@accel_sensitivity}} given but no accelerometer columns were found; "
                "name them with {@accel_columns}",
            )

    inferred["notes"].extend(cols.notes)
    inferred.update(
        gyro_columns=[cols.raw[i] for i in g_idx],
        gyro_unit=g_unit,
        gyro_sensitivity_lsb_per_dps=sensitivity,
        time_column=None if t_idx is None else cols.raw[t_idx],
        time_unit=t_unit,
        time_source="time column" if t_idx is not None else ParameterText("stated sample rate ({@sample_rate})"),
        accel_columns=[cols.raw[i] for i in a_idx],
        accel_unit=a_unit,
        accel_sensitivity_lsb_per_g=accel_sensitivity if a_idx else None,
    )
    if k_idx is not None:  # only when asked for: a log read without it describes itself as before
        inferred.update(temperature_column=cols.raw[k_idx], temperature_unit=k_unit)
    return TablePlan(
        path=path, fmt=fmt, delimiter=delim, skip=skip, columns=cols, parquet=pq if fmt == "parquet" else None,
        gyro_index=g_idx, gyro_axes=g_axes, gyro_factor=g_factor, accel_index=a_idx, accel_axes=a_axes,
        accel_factor=a_factor, time_index=t_idx, time_unit=t_unit, inferred=inferred, sample_rate=sample_rate,
        temperature_index=k_idx, temperature_factor=k_factor,
    )


def _as_list(value):
    if isinstance(value, str):
        return [v.strip() for v in value.split(",") if v.strip()]
    return list(value)


def _scaled(frame, i, factor, out=None):
    """Column i as float64 in gyrolab's unit, scaled in place: ``x / div * mul`` (no extra copies); into `out`."""
    mul, div = factor
    if out is None:
        arr = owned_float64(frame.pop(i))
    else:
        arr = out
        arr[...] = frame.pop(i)
    if div != 1.0:
        arr /= div
    if mul != 1.0:
        arr *= mul
    return arr

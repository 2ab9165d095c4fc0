"""Text tables (CSV, TSV, ... optionally gzip-compressed) and Parquet files: the column-finding reader.

- text tables (``.csv``, ``.tsv``, ``.txt``, ``.dat``, optionally ``.gz``
  compressed): a header line naming the columns, any delimiter (comma, tab,
  semicolon, bar or whitespace, detected), optional preamble lines before the
  header (detected: the header is the line just before the first all-numeric
  row with the same number of fields; or say ``skip_rows``);
- Parquet (``.parquet``, ``.pq``): only the needed columns are read.

Columns are found by their usual names (``gx``, ``gyro_x``, ``w_RS_S_x``,
``angular_velocity.x`` ...; time: ``t``, ``time``, ``timestamp``, ``stamp``,
optionally with a unit suffix ``_s``, ``_ms``, ``_us``, ``_ns``) or named
explicitly. A unit written in the header (``gx [deg/s]``, ``#timestamp [ns]``)
is used; otherwise the unit must be given: gyrolab never guesses whether
numbers are deg/s or rad/s. Gyro rates come out in deg/s, accelerations in
m/s^2 (a ``g`` is :data:`gyrolab.units.STANDARD_GRAVITY`), time in s from the
first sample. Use :func:`gyrolab.io.read_imu_log`, which checks the options
and dispatches here. ``pyarrow`` is imported by the Parquet code only: it costs
start-up time that only a Parquet log needs.
"""

from __future__ import annotations

import contextlib
import gzip
import hashlib
import math
import os
import re
import zlib
from dataclasses import dataclass

import numpy as np

from .._lazy import lazy_import
from ..errors import GyrolabError, InputError
from ..timing import check_timing, uniform_timing
from ..units import STANDARD_GRAVITY
from .imulog import ImuLog, owned_float64, relative_time

pd = lazy_import("pandas")  # 0.4 s: only a text table's reader needs it (raw logs are read with numpy)
pa = lazy_import("pyarrow")  # only a Parquet log needs pyarrow
pq = lazy_import("pyarrow.parquet")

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
    "read_table",
]

#: Gyro input units and their factor to deg/s (``counts`` needs a sensitivity).
GYRO_UNITS = {"deg/s": 1.0, "rad/s": 180.0 / math.pi, "counts": None}
#: Accelerometer input units and their factor to m/s^2 (``counts`` needs a sensitivity [LSB/g]).
ACCEL_UNITS = {"m/s^2": 1.0, "g": STANDARD_GRAVITY, "counts": None}
#: Time units and their factor to s.
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
#: Suffixes of text tables (each may be followed by ``.gz``).
TEXT_SUFFIXES = frozenset({".csv", ".tsv", ".txt", ".dat"})
#: Suffixes of Parquet files.
PARQUET_SUFFIXES = frozenset({".parquet", ".pq"})
_SNIFF_BYTES = 1 << 16  # small: a freed buffer above 128 kB would raise glibc's mmap threshold
_SNIFF_LINES = 400
_DELIMITERS = {",": ",", "\t": "tab", ";": ";", "|": "|", " ": "whitespace"}

_UNIT_ALIASES = {
    "deg/s": {"deg/s", "degs^-1", "deg/sec", "dps", "degree/s", "degrees/s", "degps", "deg.s^-1", "°/s"},
    "rad/s": {"rad/s", "rads^-1", "rad/sec", "radps", "rad.s^-1"},
    "counts": {"counts", "count", "lsb", "raw", "adc", "digits"},
    "m/s^2": {"m/s^2", "m/s2", "ms^-2", "m/s/s", "mps2", "m.s^-2", "m/s²", "m/sec^2"},
    "g": {"g", "gee", "g0"},
    "s": {"s", "sec", "secs", "second", "seconds"},
    "ms": {"ms", "msec", "millisecond", "milliseconds"},
    "us": {"us", "µs", "μs", "usec", "microsecond", "microseconds"},
    "ns": {"ns", "nsec", "nanosecond", "nanoseconds"},
}
_GYRO_WORDS = {"g", "gyr", "gyro", "gyros", "gyroscope", "w", "omega", "angular", "angvel", "rate"}
_ACCEL_WORDS = {"a", "acc", "accel", "accelerometer", "acceleration", "linear", "lin"}
_TIME_WORDS = {"t", "time", "timestamp", "stamp", "ts", "timestamps"}
# Unit suffixes after the axis letter of a rate column's name ('gyro_x_dps', 'accel_x_g').
_SUFFIX_UNITS = {
    "dps": "deg/s", "degps": "deg/s", "degs": "deg/s", "rads": "rad/s", "radps": "rad/s",
    "g": "g", "mps2": "m/s^2", "ms2": "m/s^2", "lsb": "counts", "raw": "counts", "counts": "counts",
}


def canonical_unit(text, kinds):
    """Map a unit spelling to its canonical name among `kinds`, or None.

    Parameters
    ----------
    text : str
        A unit as written in a header or an option (``"deg/s"``, ``"dps"``, ``"°/s"``, ...).
    kinds : iterable of str
        The canonical units to consider (keys of the alias table).

    Returns
    -------
    str or None
    """
    key = text.strip().lower().replace(" ", "").replace("°", "deg").replace("²", "^2").replace("**", "^")
    for kind in kinds:
        if key in _UNIT_ALIASES[kind] or key == kind:
            return kind
    return None


def unit_option(value, allowed, option):
    """The canonical name of a unit given as an option.

    Parameters
    ----------
    value : str
        The unit as the user spelt it (``"deg/s"``, ``"dps"``, ``"rad/s"``, ...).
    allowed : tuple of str
        The canonical units accepted.
    option : str
        The option's name, for the error message.

    Returns
    -------
    str
        One of `allowed`.

    Raises
    ------
    GyrolabError
        If `value` is no spelling of an allowed unit.
    """
    canon = canonical_unit(str(value), allowed)
    if canon is None:
        raise GyrolabError(
            f"unknown unit {value!r} for {option}; choose one of {', '.join(allowed)}"
        )
    return canon


def _open_text(path):
    if path.suffix.lower() == ".gz":
        return gzip.open(path, "rb")
    return open(path, "rb")


def _sniff_lines(path, source=None):
    """The first lines of a text file as (line number, text) pairs, and whether it ended.

    Read from `source` (a :class:`_TextSource` of the file, which keeps the
    bytes for the parse that follows) when given, else from a new open of `path`.
    """
    with contextlib.nullcontext(source) if source is not None else _open_text(path) as f:
        try:
            if source is not None:
                raw, more = source.read_head(_SNIFF_BYTES)
            else:
                raw = f.read(_SNIFF_BYTES)
                more = bool(f.read(1))
        except (EOFError, gzip.BadGzipFile, zlib.error) as exc:
            raise _damaged_gzip(path, exc) from None
        except OSError as exc:
            raise InputError(f"cannot be read ({exc})", "check that it is an uncorrupted file", file=path) from None
    if not raw:
        raise InputError("is empty", "give a log with a header line and samples", file=path)
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")) or _looks_utf16(raw):
        raise InputError(
            "is UTF-16 text (every other byte is NUL), which gyrolab does not read",
            "save it as UTF-8 (e.g. `iconv -f UTF-16 -t UTF-8 LOG > LOG.utf8.csv`, or 'CSV UTF-8' in a "
            "spreadsheet program)",
            file=path,
        )
    if b"\x00" in raw:
        raise InputError(
            "is not a text file (it contains NUL bytes)",
            "give a CSV/text table, or use the right suffix for a binary format (.parquet, .bag, .mcap)",
            file=path,
        )
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        if more and exc.start >= len(raw) - 4:
            text = raw[: exc.start].decode("utf-8-sig")
        else:
            try:
                text = raw.decode("latin-1")
            except UnicodeDecodeError:  # pragma: no cover - latin-1 decodes any byte
                raise InputError("is not UTF-8 text", "save it as UTF-8", file=path) from None
    lines = text.splitlines()
    if more and lines:
        lines = lines[:-1]  # the last line may be cut in the middle
    return [(i + 1, s) for i, s in enumerate(lines[:_SNIFF_LINES])], not more and len(lines) <= _SNIFF_LINES


def _looks_utf16(raw):
    """UTF-16 without a byte-order mark: ASCII text with a NUL in every other byte."""
    head = raw[:512]
    if len(head) < 8:
        return False
    even, odd = head[0::2], head[1::2]
    return (odd.count(0) > 0.9 * len(odd) and even.count(0) == 0) or (even.count(0) > 0.9 * len(even) and odd.count(0) == 0)


_DECIMAL_COMMA = re.compile(r"^[-+]?\d+,\d+$")


def _decimal_comma_hint(lines):
    """A sentence if the table writes numbers with decimal commas (``0,01;1,5``), else ''."""
    for _, line in lines[-20:]:
        cells = [c.strip() for c in re.split(r"[;\t|]", line) if c.strip()]
        if len(cells) >= 2 and all(_DECIMAL_COMMA.match(c) for c in cells):
            return f": its numbers use decimal commas (e.g. {cells[0]!r}), and gyrolab reads decimal points"
    return ""


def _split(line, delim):
    cells = line.split() if delim == " " else line.split(delim)
    return [c.strip().strip('"').strip("'").strip() for c in cells]


def _is_number(cell):
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _detect_delimiter(lines, path):
    tail = [s for _, s in lines if s.strip()][-20:]
    for delim in (",", "\t", ";", "|", " "):
        counts = {len(_split(s, delim)) for s in tail}
        if len(counts) == 1 and counts.pop() >= 2:
            return delim
    if all(len(_split(s, d)) == 1 for s in tail for d in (",", "\t", ";", "|", " ")):
        return ","  # a single column
    raise InputError(
        "the delimiter could not be detected (its last lines read do not split into the same number of fields)",
        "pass --delimiter (',', 'tab', ';', '|' or 'whitespace'), and check that every row has the same columns",
        file=path,
    )


def _find_header(lines, delim, path, skip_rows):
    """Locate the header: (header line number or None, first data line number, number of fields)."""
    body = [(n, s) for n, s in lines if s.strip()]
    if skip_rows is not None:
        if isinstance(skip_rows, bool) or not isinstance(skip_rows, int) or skip_rows < 0:
            raise GyrolabError(f"--skip-rows must be a whole number >= 0, got {skip_rows!r}")
        body = [(n, s) for n, s in body if n > skip_rows]
        if not body:
            raise InputError(f"has no line after the {skip_rows} skipped", "lower --skip-rows", file=path)
        n, s = body[0]
        cells = _split(s, delim)
        if all(_is_number(c) for c in cells if c != ""):
            return None, n, len(cells)
        nxt = body[1][0] if len(body) > 1 else n + 1
        return n, nxt, len(cells)
    nfields = len(_split(body[-1][1], delim))
    first = None
    for k, (n, s) in enumerate(body):
        cells = _split(s, delim)
        if len(cells) == nfields and any(cells) and all(_is_number(c) for c in cells if c != ""):
            first = k
            break
    if first is None:
        comma = _decimal_comma_hint(lines)
        raise InputError(
            "has no row of numbers in its first lines" + comma,
            "give a table with a header line and numeric rows (or --skip-rows to skip a long preamble)"
            if not comma else "export the table with decimal points (e.g. `sed 's/,/./g'` on a ';'-delimited file)",
            file=path,
        )
    if first > 0:
        n, s = body[first - 1]
        cells = _split(s, delim)
        if len(cells) == nfields and not all(_is_number(c) for c in cells if c != ""):
            if first > 1 and any(_is_number(c) for c in cells):
                # A row of numbers with a bad cell, right after the real header line?
                hn, hs = body[first - 2]
                names = _split(hs, delim)
                if len(names) == nfields and not any(_is_number(c) for c in names):
                    bad = next(k for k, c in enumerate(cells) if c == "" or not _is_number(c))
                    raise InputError(
                        "is empty" if cells[bad] == "" else f"is not a number: {cells[bad]!r}",
                        "repair or remove that row (gyrolab never interpolates silently)",
                        file=path, line=n, column=names[bad],
                    )
            return n, body[first][0], nfields
    return None, body[first][0], nfields


def _split_unit(name):
    """'gx [deg/s]' -> ('gx', 'deg/s'); 'gx' -> ('gx', None)."""
    m = re.match(r"^(.*?)\s*[\[(]([^\])]*)[\])]\s*$", name)
    if m:
        return m.group(1).strip(), m.group(2).strip()
    return name.strip(), None


def _tokens(name):
    spaced = re.sub(r"(?<=[a-z])(?=[A-Z])", "_", name)
    return [t for t in re.split(r"[^0-9a-zA-Zµμ]+", spaced.lower()) if t]


def _axis_of(name, words, exclude=frozenset()):
    """The axis letter if `name` looks like a rate column of that kind, else None."""
    toks = _tokens(name)
    if not toks or any(t in exclude for t in toks[:-1]):
        return None
    last = toks[-1]
    if last in ("x", "y", "z"):
        return last if any(t in words for t in toks[:-1]) else None
    if len(toks) == 1 and len(last) >= 2 and last[-1] in "xyz" and last[:-1] in words:
        return last[-1]
    if len(toks) >= 2 and last[-1] in "xyz" and last[:-1] in words:
        return last[-1]
    return None


def _time_unit_of(name):
    """(is a time column, unit or None) from a bare column name."""
    toks = _tokens(name)
    if not toks or toks[0] not in _TIME_WORDS:
        return False, None
    rest = toks[1:]
    if not rest:
        return True, None
    if len(rest) == 1:
        unit = canonical_unit(rest[0], ("s", "ms", "us", "ns"))
        if unit is not None:
            return True, unit
    return False, None


class _Columns:
    """Names of a table's columns and where they are (private)."""

    def __init__(self, names, path, numbered):
        self.raw = list(names)
        self.path = path
        self.numbered = numbered
        self.bare = []
        self.stem = []  # the name without a unit suffix, for recognising axes
        self.unit = []
        for raw in self.raw:
            bare, unit = _split_unit(raw.lstrip("#").strip().strip('"').strip("'"))
            stem = bare
            toks = _tokens(bare)
            if unit is None and len(toks) >= 3 and toks[-2] in ("x", "y", "z") and toks[-1] in _SUFFIX_UNITS:
                unit = _SUFFIX_UNITS[toks[-1]]  # 'gyro_x_dps', 'accel_x_g'
                stem = "_".join(toks[:-1])
            self.bare.append(bare)
            self.stem.append(stem)
            self.unit.append(unit)
        seen = {}
        for i, b in enumerate(self.raw):
            if b in seen and not numbered:
                raise InputError(
                    f"column name {b!r} appears twice (columns {seen[b] + 1} and {i + 1})",
                    "rename one of them in the header",
                    file=path,
                )
            seen[b] = i

    def listing(self):
        return ", ".join(repr(r) for r in self.raw) if not self.numbered else f"{len(self.raw)} unnamed columns"

    def resolve(self, spec, what):
        """Index of the column named or numbered `spec`."""
        text = str(spec).strip()
        if text.isdigit():
            k = int(text)
            if not 1 <= k <= len(self.raw):
                raise InputError(
                    f"{what} column number {k} is out of range (the table has {len(self.raw)} columns)",
                    "columns are numbered from 1",
                    file=self.path,
                    column=k,
                )
            return k - 1
        if self.numbered:
            raise InputError(
                f"{what} column {text!r} named, but the table has no header line",
                "add a header line, or give the columns by number (1-based), e.g. --columns 4,5,6",
                file=self.path,
            )
        for i, (raw, bare) in enumerate(zip(self.raw, self.bare)):
            if text in (raw, bare, raw.lstrip("#").strip()):
                return i
        lowered = [i for i, b in enumerate(self.bare) if b.lower() == text.lower()]
        if len(lowered) == 1:
            return lowered[0]
        raise InputError(
            f"{what} column {text!r} is not among the columns",
            f"the columns are {self.listing()}",
            file=self.path,
        )

    def find_rates(self, words, kind, exclude):
        """Auto-detected {axis: index} for gyro or accel columns."""
        found = {}
        for i, stem in enumerate(self.stem):
            axis = _axis_of(stem, words, exclude)
            if axis is not None:
                found.setdefault(axis, []).append(i)
        for axis, idx in found.items():
            if len(idx) > 1:
                names = ", ".join(repr(self.raw[i]) for i in idx)
                option = "--columns" if kind == "gyro" else "--accel-columns"
                raise InputError(
                    f"several columns look like the {kind} {axis} axis: {names}",
                    f"name the ones to use with {option}",
                    file=self.path,
                )
        return {a: found[a][0] for a in sorted(found)}

    def find_time(self):
        hits = [i for i, b in enumerate(self.bare) if _time_unit_of(b)[0]]
        if len(hits) > 1:
            raise InputError(
                f"several columns look like time: {', '.join(repr(self.raw[i]) for i in hits)}",
                "name the one to use with --time-column (or 'none' to use --sample-rate)",
                file=self.path,
            )
        return hits[0] if hits else None

    def unit_of(self, i, kinds):
        """Canonical unit from the header of column i (None when it states none)."""
        unit = self.unit[i]
        if unit is None:
            if "s" in kinds:
                return _time_unit_of(self.bare[i])[1]
            return None
        canon = canonical_unit(unit, kinds)
        if canon is None:
            raise InputError(
                f"unit {unit!r} in the header is not one gyrolab knows (expected one of {', '.join(kinds)})",
                "fix the header, or rename the column and give the unit as an option",
                file=self.path,
                column=self.raw[i],
            )
        return canon


def _axis_names(cols, indices, detected):
    """Axis keys for explicitly named columns: the axis letter when recognisable."""
    if detected:
        return list(detected)
    names = []
    for i in indices:
        axis = _axis_of(cols.stem[i], _GYRO_WORDS | _ACCEL_WORDS)
        names.append(axis if axis is not None else (cols.raw[i] if not cols.numbered else f"col{i + 1}"))
    if len(set(names)) != len(names):
        names = [cols.raw[i] if not cols.numbered else f"col{i + 1}" for i in indices]
    return names


def _rate_factor(kind, unit, sensitivity, cols, idx, path):
    """Factor turning the stored numbers into deg/s (gyro) or m/s^2 (accel)."""
    if kind == "gyro":
        table, base, opt, sopt = GYRO_UNITS, "LSB/(deg/s)", "--units", "--sensitivity"
    else:
        table, base, opt, sopt = ACCEL_UNITS, "LSB/g", "--accel-units", "--accel-sensitivity"
    if unit == "counts":
        if sensitivity is None:
            raise GyrolabError(
                f"{path}: the {kind} columns are raw counts but no sensitivity was given; "
                f"pass {sopt} in [{base}] (from the datasheet, e.g. 131 for an MPU-6050 at +-250 deg/s"
                + (")" if kind == "gyro" else "; 16384 for an MPU-6050 at +-2 g)")
            )
        # counts / sensitivity (as gyrolab.model.counts_to_rate), then * g0 for an accelerometer
        return (1.0 if kind == "gyro" else STANDARD_GRAVITY, sensitivity)
    if sensitivity is not None:
        raise GyrolabError(f"{path}: {sopt} applies to raw counts only, but the {kind} unit is {unit}; leave it out")
    return (table[unit], 1.0)


@dataclass(frozen=True, eq=False)
class TablePlan:
    """What :func:`plan_table` found in a table's head: where the columns are and how to scale them.

    The one column detection behind both :func:`read_table` (the whole table)
    and :func:`gyrolab.io.chunks.iter_imu_chunks` (the table in blocks).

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

    @property
    def used(self):
        """The column indices read: gyro, accelerometer, then time."""
        return self.gyro_index + self.accel_index + ([self.time_index] if self.time_index is not None else [])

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

    def line_locator(self):
        """A callable giving the 1-based file line of a data row (text tables; None for Parquet rows)."""
        if self.fmt == "csv":
            return _CsvLines(self.path, self.skip)
        return lambda row: None

    def raise_bad_cell(self, used=None):
        """Scan a text table for its first bad row or cell and raise the InputError naming it (if any)."""
        _scan_for_bad_cell(self.path, self.delimiter, self.skip, self.used if used is None else used, self.columns)

    def ragged(self):
        """Whether a row of the text table has another number of fields than the header (see ``_ragged``)."""
        return _ragged(self.path, self.delimiter, self.skip, len(self.columns.raw))

    def convert(self, frame):
        """Scale the columns of `frame` (popped from it) into gyro [deg/s] and accel [m/s^2] dicts.

        Parameters
        ----------
        frame : dict of int to ndarray
            Used column index -> the numbers read.

        Returns
        -------
        gyro, accel : dict of str to ndarray of float64
        """
        gyro = {axis: _scaled(frame, i, self.gyro_factor) for axis, i in zip(self.gyro_axes, self.gyro_index)}
        accel = {axis: _scaled(frame, i, self.accel_factor) for axis, i in zip(self.accel_axes, self.accel_index)}
        return gyro, accel


def plan_table(path, fmt, *, columns, units, sensitivity, time_unit, accel_columns, accel_units,
               accel_sensitivity, skip_rows, delimiter, sample_rate, time_column, source=None):
    """Find the columns, units and scale factors of a text table or Parquet file from its head.

    The options are those of :func:`gyrolab.io.read_imu_log`, already checked
    there (units canonical, sensitivities and rate positive). A text table's
    first 64 kB are read; a Parquet file's schema.

    Parameters
    ----------
    path : Path
        The file.
    fmt : {"csv", "parquet"}
        Its format (:func:`gyrolab.io.detect_format`).

    source : optional
        The file, already open (:func:`read_table` passes its one open of
        the file); opened here when omitted.

    Returns
    -------
    TablePlan
    """
    inferred = {"format": fmt, "notes": []}
    if fmt == "csv":
        lines, _ = _sniff_lines(path, source)
        if not any(s.strip() for _, s in lines):
            raise InputError("has no lines with content", "give a log with a header line and samples", file=path)
        if delimiter is not None:
            names = {"tab": "\t", "whitespace": " ", "space": " "}
            delim = names.get(delimiter, delimiter)
            if delim not in _DELIMITERS:
                raise GyrolabError(
                    f"unknown --delimiter {delimiter!r}; choose one of ',', 'tab', ';', '|', 'whitespace'"
                )
        else:
            delim = _detect_delimiter(lines, path)
        header_line, data_line, nfields = _find_header(lines, delim, path, skip_rows)
        if header_line is None:
            cols = _Columns([str(i + 1) for i in range(nfields)], path, numbered=True)
            skip = data_line - 1
        else:
            header_text = dict(lines)[header_line]
            cols = _Columns(_split(header_text, delim), path, numbered=False)
            skip = header_line
        inferred.update(
            delimiter=_DELIMITERS[delim],
            header_line=header_line,
            preamble=[s for n, s in lines if (header_line or 0) > n and s.strip()][:20],
        )
        if header_line is not None and header_line > 1:
            inferred["notes"].append(f"{header_line - 1} preamble line(s) before the header were skipped")
    else:
        pq = _parquet_file(path, source)
        cols = _Columns(pq.schema_arrow.names, path, numbered=False)
        skip = None
        delim = None

    # gyro columns
    if columns is None and cols.numbered:
        raise InputError(
            "has no header line naming the columns",
            "add one (e.g. 't [s],gx [deg/s],gy [deg/s],gz [deg/s]'), or give the gyro columns by number "
            "(e.g. --columns 2,3,4) with --units and --sample-rate or --time-column",
            file=path,
        )
    if columns is None:
        detected = cols.find_rates(_GYRO_WORDS, "gyro", _ACCEL_WORDS - {"a"})
        if not detected:
            raise InputError(
                "no gyro rate columns recognised" + ("" if cols.numbered else f" among {cols.listing()}"),
                "name them with --columns (e.g. --columns gx,gy,gz, or by number)",
                file=path,
            )
        g_idx = list(detected.values())
        g_axes = list(detected)
    else:
        columns = _as_list(columns)
        if not 1 <= len(columns) <= 3:
            raise GyrolabError(f"--columns takes 1 to 3 gyro columns, got {len(columns)}: {columns}")
        g_idx = [cols.resolve(c, "gyro") for c in columns]
        if len(set(g_idx)) != len(g_idx):
            raise GyrolabError(f"--columns names the same column twice: {columns}")
        g_axes = _axis_names(cols, g_idx, None)
    header_units = {cols.unit_of(i, ("deg/s", "rad/s", "counts")) for i in g_idx}
    header_units.discard(None)
    if len(header_units) > 1:
        raise InputError(
            f"the gyro columns state different units in the header: {sorted(header_units)}",
            "convert them to one unit", file=path,
        )
    header_unit = header_units.pop() if header_units else None
    if units is None and header_unit is None:
        raise GyrolabError(
            f"{path}: the unit of the gyro columns ({', '.join(cols.raw[i] for i in g_idx)}) is not stated; "
            "pass --units deg/s, rad/s or counts (with --sensitivity in LSB/(deg/s))"
        )
    if units is not None and header_unit is not None and units != header_unit:
        raise GyrolabError(
            f"{path}: --units {units} contradicts the header, which says the gyro columns are in {header_unit}; "
            "leave --units out or fix the header"
        )
    g_unit = units or header_unit
    g_factor = _rate_factor("gyro", g_unit, sensitivity, cols, g_idx, path)

    # time column
    t_idx = None
    t_unit = None
    if time_column is not None and str(time_column).lower() == "none":
        inferred["notes"].append("time column ignored (--time-column none)")
    elif time_column is not None:
        t_idx = cols.resolve(time_column, "time")
    else:
        t_idx = cols.find_time()
    if t_idx is not None:
        if t_idx in g_idx:
            raise GyrolabError(f"{path}: column {cols.raw[t_idx]!r} is given both as time and as a gyro column")
        header_t = cols.unit_of(t_idx, ("s", "ms", "us", "ns"))
        if fmt == "parquet":
            if pa.types.is_timestamp(pq.schema_arrow.field(cols.raw[t_idx]).type):
                if time_unit is not None:
                    raise GyrolabError(
                        f"{path}: the time column {cols.raw[t_idx]!r} is a Parquet timestamp, which carries its "
                        "unit; leave --time-unit out"
                    )
                header_t = "ns"  # _load_parquet turns timestamps into integer ns
        if time_unit is not None and header_t is not None and time_unit != header_t:
            raise GyrolabError(
                f"{path}: --time-unit {time_unit} contradicts the time column's name, which says {header_t}; "
                "leave --time-unit out"
            )
        t_unit = time_unit or header_t
        if t_unit is None:
            raise GyrolabError(
                f"{path}: the unit of the time column {cols.raw[t_idx]!r} is not stated; "
                "pass --time-unit s, ms, us or ns (or --time-column none and --sample-rate)"
            )
    elif sample_rate is None:
        hint = _preamble_rate_hint(inferred.get("preamble", []))
        raise GyrolabError(
            f"{path}: the log has no time column"
            + ("" if cols.numbered else f" (none of {cols.listing()} is named t, time, timestamp or stamp)")
            + " and no sample rate was given; pass --sample-rate in Hz"
            + hint
            + ", or name the time column with --time-column"
        )

    # accelerometer columns
    a_idx, a_axes, a_factor, a_unit = [], [], None, None
    if accel_columns is not None and [str(c).lower() for c in _as_list(accel_columns)] == ["none"]:
        pass
    else:
        if accel_columns is None:
            detected = cols.find_rates(_ACCEL_WORDS, "accelerometer", _GYRO_WORDS - {"g", "rate"})
            detected = {a: i for a, i in detected.items() if i not in g_idx and i != t_idx}
            a_idx, a_axes = list(detected.values()), list(detected)
        else:
            accel_columns = _as_list(accel_columns)
            a_idx = [cols.resolve(c, "accelerometer") for c in accel_columns]
            a_axes = _axis_names(cols, a_idx, None)
            clash = set(a_idx) & (set(g_idx) | {t_idx})
            if clash:
                raise GyrolabError(
                    f"{path}: column {cols.raw[min(clash)]!r} is given both as accelerometer and as gyro or time"
                )
        if a_idx:
            header_a = {cols.unit_of(i, ("m/s^2", "g", "counts")) for i in a_idx} - {None}
            if len(header_a) > 1:
                raise InputError(f"the accelerometer columns state different units: {sorted(header_a)}", file=path)
            header_a = header_a.pop() if header_a else None
            if accel_units is not None and header_a is not None and accel_units != header_a:
                raise GyrolabError(
                    f"{path}: --accel-units {accel_units} contradicts the header ({header_a}); leave it out"
                )
            a_unit = accel_units or header_a
            if a_unit is None:
                inferred["notes"].append(
                    f"accelerometer columns {', '.join(cols.raw[i] for i in a_idx)} found but their unit is "
                    "not stated: skipped (pass --accel-units m/s^2, g or counts with --accel-sensitivity)"
                )
                a_idx, a_axes = [], []
            else:
                a_factor = _rate_factor("accelerometer", a_unit, accel_sensitivity, cols, a_idx, path)
        elif accel_units is not None or accel_sensitivity is not None:
            raise GyrolabError(
                f"{path}: --accel-units/--accel-sensitivity given but no accelerometer columns were found; "
                "name them with --accel-columns"
            )

    inferred.update(
        gyro_columns=[cols.raw[i] for i in g_idx],
        gyro_unit=g_unit,
        gyro_sensitivity_lsb_per_dps=sensitivity,
        time_column=None if t_idx is None else cols.raw[t_idx],
        time_unit=t_unit,
        time_source="time column" if t_idx is not None else "stated sample rate (--sample-rate)",
        accel_columns=[cols.raw[i] for i in a_idx],
        accel_unit=a_unit,
        accel_sensitivity_lsb_per_g=accel_sensitivity if a_idx else None,
    )
    return TablePlan(
        path=path, fmt=fmt, delimiter=delim, skip=skip, columns=cols, parquet=pq if fmt == "parquet" else None,
        gyro_index=g_idx, gyro_axes=g_axes, gyro_factor=g_factor, accel_index=a_idx, accel_axes=a_axes,
        accel_factor=a_factor, time_index=t_idx, time_unit=t_unit, inferred=inferred, sample_rate=sample_rate,
    )


def read_table(path, fmt, **options):
    """Read a text table or Parquet file into an ImuLog.

    The file is opened once (:class:`_TextSource`, :class:`_BinarySource`):
    a text table's head is sniffed, its rows parsed by pandas, their field
    counts checked (the ragged-row check) and its SHA-256 computed from the
    same bytes in one pass (a ``.gz``'s hash is of its compressed bytes, as
    ``sha256sum`` gives it); a Parquet file is hashed and parsed through the
    same descriptor.

    Parameters
    ----------
    path : Path
        The file.
    fmt : {"csv", "parquet"}
        Its format (:func:`gyrolab.io.detect_format`).
    **options
        Those of :func:`plan_table`.

    Returns
    -------
    ImuLog
        Gyro [deg/s], accelerometer [m/s^2] when its unit is known, timestamps
        [s] when the table has a time column; no temperature or reference.
    """
    with _open_source(path, fmt) as source:
        plan = plan_table(path, fmt, **options, source=source)
        if fmt == "csv":
            try:
                frame, line_of = _load_csv(plan, plan.csv_dtypes(), source)
            except (EOFError, gzip.BadGzipFile, zlib.error) as exc:
                raise _damaged_gzip(path, exc) from None
        else:
            frame, line_of = _load_parquet(path, plan.parquet, plan.used, plan.columns, plan.time_index)
        sha = source.sha256()
        source.check_unchanged()
    n = len(frame[plan.gyro_index[0]])
    if n == 0:
        raise InputError("has a header but no samples", "give a log with samples", file=path)
    gyro, accel = plan.convert(frame)
    time = None
    if plan.time_index is not None:
        raw_t = frame.pop(plan.time_index)
        time = relative_time(raw_t, TIME_UNITS[plan.time_unit])
        timing = check_timing(time, plan.sample_rate, file=path, line_of=line_of)
    else:
        timing = uniform_timing(n, plan.sample_rate)
    return ImuLog(
        path=path, format=fmt, sha256=sha, gyro=gyro, accel=accel, timestamps=time, timing=timing,
        inferred=plan.inferred, files={path.name: sha}, line_of=line_of,
    )


def _damaged_gzip(path, exc):
    """The InputError of a gzip file that ends early or fails its check (EOFError, BadGzipFile, zlib.error)."""
    what = ("ends before its end-of-stream marker (cut short while copying or recording?)"
            if isinstance(exc, EOFError) else f"is a damaged gzip file ({exc})")
    return InputError(what, "copy it again, or test it with `gzip -t`", file=path)


def _preamble_rate_hint(preamble):
    for line in preamble:
        m = re.match(r"^\s*(fs|sample[ _]?rate|rate|frequency|freq|odr)\s*[,;:=\t ]\s*([0-9.eE+-]+)", line, re.I)
        if m and _is_number(m.group(2)):
            return f" (the preamble says {line.strip()!r}: if that is the rate in Hz, pass --sample-rate {m.group(2)})"
    return ""


def _as_list(value):
    if isinstance(value, str):
        return [v.strip() for v in value.split(",") if v.strip()]
    return list(value)


def _scaled(frame, i, factor):
    """Column i as float64 in gyrolab's unit, scaled in place: ``x / div * mul`` (no extra copies)."""
    mul, div = factor
    arr = owned_float64(frame.pop(i))
    if div != 1.0:
        arr /= div
    if mul != 1.0:
        arr *= mul
    return arr


# ------------------------------------------------------------------ the one open of an input file

#: Bytes per read from the file (and per block the row check counts).
_READ_BYTES = 1 << 20


def _open_source(path, fmt):
    """The one open of a table: a :class:`_TextSource` (text tables) or a :class:`_BinarySource` (Parquet)."""
    return _TextSource(path) if fmt == "csv" else _BinarySource(path)


class _Hashing:
    """A binary file that feeds every byte read through it to a hashlib digest (read, readinto, readline)."""

    def __init__(self, raw, digest):
        self.raw = raw
        self.digest = digest

    def _seen(self, data):
        if self.digest is not None:
            self.digest.update(data)
        return data

    def read(self, n=-1):
        return self._seen(self.raw.read(n))

    def readline(self, limit=-1):
        return self._seen(self.raw.readline(limit))

    def readinto(self, b):
        n = self.raw.readinto(b)
        if n:
            self._seen(memoryview(b)[:n])
        return n

    def drain(self):
        """Read (and hash) what is left of the file."""
        while self.read(_READ_BYTES):
            pass


class _BinarySource:
    """An input file opened once, for reading only: its descriptor, its state when opened, its hash.

    Used as a context manager (closes the file). :meth:`check_unchanged`
    refuses a file that another program changed while it was read.
    """

    def __init__(self, path):
        self.path = path
        try:
            self.raw = open(path, "rb")  # the one open of the file
        except OSError as exc:
            raise InputError(f"cannot be opened ({exc.strerror or exc})", "check the path and its permissions",
                             file=path) from None
        self.opened = os.fstat(self.raw.fileno())
        self.digest = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.raw.close()

    def sha256(self):
        """SHA-256 of the file's bytes [64 hex digits] (read through the same descriptor)."""
        if self.digest is None:
            self.digest = hashlib.sha256()
            self.raw.seek(0)
            while chunk := self.raw.read(_READ_BYTES):
                self.digest.update(chunk)
        return self.digest.hexdigest()

    def check_unchanged(self):
        """Raise an InputError if the file was written to since it was opened (size or mtime)."""
        now = os.fstat(self.raw.fileno())
        if (now.st_mtime_ns, now.st_size) != (self.opened.st_mtime_ns, self.opened.st_size):
            raise InputError("changed while it was being read", "read it again once the program writing it is "
                             "done (or copy it first)", file=self.path)


class _TextSource(_BinarySource):
    """A text table (optionally ``.gz``) opened once: sniffed, parsed, row-checked and hashed in one pass.

    The head that :func:`plan_table` sniffs is kept and handed to pandas
    again (:meth:`stream`), the rest read once from the file; every byte read
    from the disk goes through the SHA-256 (the compressed bytes of a
    ``.gz``). A second parse (pandas retrying with other dtypes) or the scan
    for a bad cell rewinds the same descriptor (:meth:`restart`, :meth:`lines`).
    """

    def __init__(self, path):
        super().__init__(path)
        self.gz = path.suffix.lower() == ".gz"
        self.complete = False  # whether the digest has seen the whole file
        self.restart()

    def restart(self):
        """Rewind to the file's first byte, with a new digest."""
        self.raw.seek(0)
        self.digest = hashlib.sha256()
        self.complete = False
        self.hashing = _Hashing(self.raw, self.digest)
        self.text = gzip.GzipFile(fileobj=self.hashing, mode="rb") if self.gz else self.hashing
        self.head = b""

    def read_head(self, nbytes):
        """The first `nbytes` of the text (decompressed), kept for :meth:`stream`, and whether more follow."""
        raw = self.text.read(nbytes)
        extra = self.text.read(1)
        self.head = raw + extra
        return raw, bool(extra)

    def stream(self, check=None):
        """A binary stream of the whole text for pandas: the kept head, then the rest of the file.

        Parameters
        ----------
        check : _RowCheck, optional
            Fed every byte handed out (the ragged-row check in the same pass).
        """
        if self.head is None:  # a second parse: from the start again
            self.restart()
        head, self.head = self.head, None
        return _Replay(head, self.text, check)

    def sha256(self):
        """SHA-256 of the file's bytes as on disk [64 hex digits] (what the parse read, and a ``.gz`` trailer)."""
        if not self.complete:
            self.hashing.drain()
            self.complete = True
        return self.digest.hexdigest()

    @contextlib.contextmanager
    def lines(self):
        """The text from its first line (decompressed, binary, iterable by lines) on the same descriptor."""
        self.head = None  # what :meth:`stream` kept is no longer where the file is
        self.raw.seek(0)
        if self.gz:
            with gzip.GzipFile(fileobj=self.raw, mode="rb") as f:
                yield f
        else:
            yield self.raw


class _Replay:
    """The head already read, then the rest of a stream: what pandas reads (``read``), fed to a row check."""

    def __init__(self, head, rest, check):
        self.head = head
        self.rest = rest
        self.check = check
        self.closed = False

    def readable(self):
        return True

    def read(self, n=-1):
        if self.head:
            if n is None or n < 0 or n >= len(self.head):
                data, self.head = self.head, b""
            else:
                data, self.head = self.head[:n], self.head[n:]
        else:
            data = self.rest.read(_READ_BYTES if n is None or n < 0 else n)
        if self.check is not None:
            self.check.feed(data)
        return data

    def close(self):
        self.closed = True


class _RowCheck:
    """The field counts of a text table's rows, checked as its bytes go past (the ragged-row check).

    pandas drops surplus fields silently when it is given ``usecols``, so the
    rows are checked here: per block of whole lines the delimiter bytes and
    the newlines are counted (``bytes.count``); only a block whose counts do
    not add up is looked at line by line (vectorised). The first `skip` lines
    (preamble and header) are not checked. A row short of fields is caught
    here too, or, if a surplus row in the same block cancels it out, by the
    empty cell pandas gives it (when that column is read). Whitespace-delimited
    tables are not checked (pandas splits them itself). Quoted fields holding
    the delimiter would be reported as ragged rows.

    Attributes
    ----------
    bad : int or None
        The line of the first ragged row, counted from the first line after the skipped ones (1).
    blanks : list of int or None
        The lines of blank lines, counted so too (None where the counts
        cannot tell: whitespace delimiter, a single column).
    """

    def __init__(self, delim, skip, nfields):
        self.code = None if delim == " " else delim.encode()
        self.expected = nfields - 1
        self.skip_lines = skip
        self.skip = skip  # lines still to skip
        self.carry = b""
        self.done = 0  # lines (after the skipped ones) counted so far
        self.bad = None
        self.blanks = [] if self.code is not None and self.expected > 0 else None
        self.scratch = np.empty(0, dtype=bool)

    def feed(self, data):
        """Count the lines of `data` (bytes; empty at the end of the file), continuing those of the previous call."""
        if self.code is None or self.bad is not None:
            return
        if not data:  # end of file: the last line, without its newline
            tail, self.carry = self.carry, b""
            if tail:
                self._block(tail, 0, len(tail))
            return
        start = 0
        if self.skip or self.carry:
            # the skipped lines, then the line begun in the previous call: short, joined to their ends
            buf = self.carry + data
            while self.skip:
                nl = buf.find(b"\n", start)
                if nl < 0:
                    self.carry = buf[start:]
                    return
                start = nl + 1
                self.skip -= 1
            nl = buf.find(b"\n", start)
            if nl < 0:
                self.carry = buf[start:]
                return
            if start < len(self.carry):
                self._block(buf, start, nl + 1)
                start = nl + 1
            start -= len(self.carry)  # back to an offset in data
            self.carry = b""
        end = data.rfind(b"\n", start) + 1
        if end <= start:
            self.carry = data[start:]
            return
        self.carry = data[end:]
        self._block(data, start, end)

    def _block(self, buf, start, end):
        """Check the whole lines ``buf[start:end]`` (the last may lack its newline only at the end of the file)."""
        # numpy, into one reused scratch array: ten times bytes.count's speed, no copy of the block
        if self.scratch.size < end - start:
            self.scratch = np.empty(end - start, dtype=bool)
        arr = np.frombuffer(buf, dtype=np.uint8, count=end - start, offset=start)
        eq = self.scratch[: arr.size]
        lines = int(np.count_nonzero(np.equal(arr, 10, out=eq))) + (buf[end - 1] != 10)
        if int(np.count_nonzero(np.equal(arr, self.code[0], out=eq))) != self.expected * lines:
            self._lines(bytes(buf[start:end]))
        self.done += lines

    def _lines(self, region):
        """Line-by-line look at one block of whole lines: blank lines noted, the first ragged one kept."""
        arr = np.frombuffer(region, dtype=np.uint8)
        nl = np.flatnonzero(arr == 10)
        if nl.size == 0 or nl[-1] != arr.size - 1:
            nl = np.append(nl, arr.size)
        dl = np.flatnonzero(arr == self.code[0])
        counts = np.diff(np.searchsorted(dl, nl), prepend=0)
        starts = np.concatenate([[0], nl[:-1] + 1])
        for k in np.flatnonzero(counts != self.expected):
            line = self.done + int(k) + 1
            if region[starts[k]: nl[k]].strip():
                self.bad = line
                return
            if self.blanks is not None:
                self.blanks.append(line)

    def line_locator(self, path):
        """A callable giving the 1-based file line of a data row, from the blank lines seen (or a scan of `path`)."""
        if self.blanks is None:
            return _CsvLines(path, self.skip_lines)
        return _KnownLines(self.skip_lines, tuple(self.blanks))


class _KnownLines:
    """Data row index -> 1-based file line, from the blank lines the row check saw (no second read)."""

    def __init__(self, skip, blanks):
        self.skip = skip
        self.blanks = blanks  # counted from the first line after the skipped ones, ascending

    def __call__(self, row):
        line = row + 1
        for b in self.blanks:
            if b <= line:
                line += 1
            else:
                break
        return self.skip + line


def _load_csv(plan, dtypes, source):
    """Read the used columns of a text table with `dtypes` from its open `source`; {index: ndarray}, a line locator."""
    path, delim, skip, used, cols, t_idx = plan.path, plan.delimiter, plan.skip, plan.used, plan.columns, plan.time_index
    check = _RowCheck(delim, skip, len(cols.raw))
    stream = source.stream(check)
    # Every column gets its dtype (pandas' type inference costs memory). Integer ns/us stamps are
    # read as int64, so that epoch nanoseconds keep their precision (float64 would round to 256 ns).
    try:
        df = pd.read_csv(
            stream,
            sep=r"\s+" if delim == " " else delim,
            header=None,
            skiprows=skip,
            usecols=sorted(used),
            dtype=dtypes,
            engine="c",
            skip_blank_lines=True,
            compression=None,
        )
    except (ValueError, pd.errors.ParserError) as exc:
        with source.lines() as f:
            _scan_for_bad_cell(path, delim, skip, used, cols, f)
        if dtypes.get(t_idx) is np.int64:  # stamps with decimals: read them as float64 instead
            return _load_csv(plan, {**dtypes, t_idx: np.float64}, source)
        raise InputError(f"could not be parsed ({exc})", "check the rows after the header", file=path) from None
    except pd.errors.EmptyDataError:
        raise InputError("has a header but no samples", "give a log with samples", file=path) from None
    check.feed(b"")  # the last line, if it has no newline
    if check.bad is not None:
        with source.lines() as f:  # the first problem in file order (a bad cell may come before)
            _scan_for_bad_cell(path, delim, skip, used, cols, f)
        raise InputError(f"has another number of fields than the header ({len(cols.raw)})",
                         "every row needs one value per column; repair or remove that row", file=path,
                         line=check.bad + skip)
    line_of = check.line_locator(path)
    frame = {i: df[i].to_numpy() for i in sorted(used)}
    del df
    for i, arr in frame.items():
        if arr.dtype.kind in "iuf" and not arr.flags.writeable:
            # pandas hands out read-only views of its blocks; with the DataFrame gone these arrays are
            # their blocks' only users, so they may be written (scaled in place) instead of copied.
            try:
                arr.flags.writeable = True
            except ValueError:
                frame[i] = np.array(arr, copy=True)
    for i in sorted(used):
        arr = frame[i]
        if arr.dtype.kind not in "iuf":
            with source.lines() as f:
                _scan_for_bad_cell(path, delim, skip, [i], cols, f)
            raise InputError("is not numeric", "check its cells", file=path, column=cols.raw[i])
        if arr.dtype.kind == "f" and not np.isfinite(arr).all():
            with source.lines() as f:
                _scan_for_bad_cell(path, delim, skip, used, cols, f)
            row = int(np.flatnonzero(~np.isfinite(arr))[0])
            raise InputError(
                "has an empty, NaN or infinite cell",
                "repair or remove that row (gyrolab never interpolates silently)",
                file=path, line=line_of(row), column=cols.raw[i],
            )
    return frame, line_of


def _ragged(path, delim, skip, nfields):
    """Whether a non-blank line after the first `skip` has other than `nfields` fields (see :class:`_RowCheck`).

    For :func:`gyrolab.io.chunks.iter_imu_chunks`, which reads the table in
    blocks with its own reader; :func:`read_table` checks in its one pass.
    """
    check = _RowCheck(delim, skip, nfields)
    if check.code is None:
        return False
    with _open_text(path) as f:
        while (data := f.read(_READ_BYTES)) and check.bad is None:
            check.feed(data)
        check.feed(b"")
    return check.bad is not None


class _CsvLines:
    """Maps a data row index to its 1-based line in the file (scans the file when asked)."""

    def __init__(self, path, skip):
        self.path = path
        self.skip = skip

    def __call__(self, row):
        k = -1
        with _open_text(self.path) as f:
            for n, line in enumerate(f, 1):
                if n <= self.skip or not line.strip():
                    continue
                k += 1
                if k == row:
                    return n
        return None


def _scan_for_bad_cell(path, delim, skip, used, cols, f=None):
    """Find the first bad row/cell of the used columns and raise an InputError naming it.

    Reads `f` (the text, binary, from its first line) when given, else opens `path`.
    """
    with contextlib.nullcontext(f) if f is not None else _open_text(path) as f:
        _scan_lines(f, path, delim, skip, used, cols)


def _scan_lines(f, path, delim, skip, used, cols):
    nfields = len(cols.raw)
    for n, raw in enumerate(f, 1):
        if n <= skip:
            continue
        line = raw.decode("utf-8", errors="replace").rstrip("\r\n")
        if not line.strip():
            continue
        cells = _split(line, delim)
        if len(cells) != nfields:
            raise InputError(
                f"has {len(cells)} fields where the header has {nfields}",
                "every row needs one value per column; repair or remove that row",
                file=path, line=n,
            )
        for i in used:
            cell = cells[i].strip().strip('"')
            try:
                v = float(cell)
            except ValueError:
                what = "is empty" if cell == "" else f"is not a number: {cell!r}"
                raise InputError(
                    what,
                    "repair or remove that row (gyrolab never interpolates silently)",
                    file=path, line=n, column=cols.raw[i],
                ) from None
            if not math.isfinite(v):
                raise InputError(
                    f"is {cell!r}",
                    "repair or remove that row (gyrolab never interpolates silently)",
                    file=path, line=n, column=cols.raw[i],
                )


def _parquet_file(path, source=None):
    """The pyarrow ParquetFile of `path`, read through `source` (its one open) when given."""
    try:
        return pq.ParquetFile(source.raw if source is not None else path)
    except Exception as exc:  # pyarrow raises ArrowInvalid, OSError, ... on a bad file
        if isinstance(exc, (MemoryError, KeyboardInterrupt)):
            raise
        raise InputError(
            f"is not a readable Parquet file ({type(exc).__name__}: {exc})",
            "check that it was written completely, or give it the suffix of its real format",
            file=path,
        ) from None


def _load_parquet(path, pq, used, cols, t_idx):
    frame = {}
    for i in sorted(used):
        name = cols.raw[i]
        # One column at a time: the Arrow copy of a column is freed before the next is read.
        col = pq.read(columns=[name]).column(name)
        typ = col.type
        if pa.types.is_timestamp(typ):
            unit_ns = {"s": 10**9, "ms": 10**6, "us": 10**3, "ns": 1}[typ.unit]
            col = col.cast(pa.int64())
            if i != t_idx:
                raise InputError("is a timestamp, not a rate", "name the rate columns with --columns", file=path, column=name)
            arr = col.to_numpy() * unit_ns
        elif pa.types.is_integer(typ) or pa.types.is_floating(typ):
            if col.null_count:
                row = int(np.flatnonzero(col.is_null().to_numpy(zero_copy_only=False))[0])
                raise InputError(
                    f"has an empty (null) value at row {row} (0-based)",
                    "repair or remove that row (gyrolab never interpolates silently)",
                    file=path, column=name,
                )
            arr = col.to_numpy()
            if len(col.chunks) <= 1 or not arr.flags.owndata:
                arr = np.array(arr, copy=True)  # own the data, so the Arrow buffers can go
            if arr.dtype.kind == "f" and not np.isfinite(arr).all():
                row = int(np.flatnonzero(~np.isfinite(arr))[0])
                raise InputError(
                    f"has a NaN or infinite value at row {row} (0-based)",
                    "repair or remove that row (gyrolab never interpolates silently)",
                    file=path, column=name,
                )
        else:
            raise InputError(
                f"is of type {typ}, not a number",
                "store rates and times as numbers", file=path, column=name,
            )
        frame[i] = arr
        del col
        pa.default_memory_pool().release_unused()
    return frame, (lambda row: None)

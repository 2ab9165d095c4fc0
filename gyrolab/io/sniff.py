"""A text table's head: its first lines read as text, its field delimiter, its header line and a units row.

The table reader (:func:`gyrolab.io.table.plan_table`) sniffs the head of a text
table (``.gz`` decompressed) here: the first 64 kB, or more (doubling, up to
16 MiB) until it holds 24 whole lines after the ``skip_rows`` skipped (or after
its first line of numbers), so a long header line or a long preamble is read
whole; a table with a line among those that does not end within 16 MiB is
refused, saying which and how long. Encodings gyrolab does not read are
refused (UTF-16, binary). Lines end with LF, CRLF or CR alone (old Mac
exports), as pandas reads them. Fields may be quoted as RFC 4180 has it
(``"temp, degC"``: the delimiter inside quotes is part of the name). The
delimiter is the one that splits the last lines read into the same number of
fields (comma, tab, semicolon, bar, whitespace), and the header is the line
just before the first row of numbers with that number of fields (text allowed
in the columns that hold text in the last line read: a status, a comment), or
the line after ``skip_rows`` preamble lines.

A units row is a line between the header and the first row of numbers, as many
spreadsheet and logger exports write (``time,gx`` then ``s,deg/s``): a line with
the header's number of fields, none a number, at least one a unit gyrolab
knows (``s``, ``ms``, ``deg/s``, ``rad/s``, ``m/s^2``, ``g``, ``counts`` ...,
bare or in brackets). Its units are taken as if written in the header
(``time [s]``, ``gx [deg/s]``: :func:`gyrolab.io.columns.header_columns`), and
``inferred["notes"]`` says so.
"""

from __future__ import annotations

import contextlib
import csv
import gzip
import re
import zlib

from ..errors import InputError
from .options import ACCEL_UNITS, DELIMITERS, GYRO_UNITS, TIME_UNITS, canonical_unit

__all__ = [
    "open_text",
    "sniff_lines",
    "split_fields",
    "is_number",
    "detect_delimiter",
    "find_header",
    "units_row",
    "fitted",
    "header_gap",
    "line_breaks",
    "damaged_gzip",
    "preamble_rate_hint",
]

_SNIFF_BYTES = 1 << 16  # small: a freed buffer above 128 kB would raise glibc's mmap threshold
_MAX_HEAD_BYTES = 1 << 24  # the most read to find the head's lines [bytes]
_SNIFF_LINES = 400
_LINES_AFTER = 24  # whole lines wanted after the skipped ones: a header, a units row, 20 rows for the delimiter
#: A line break as pandas reads one: LF, CRLF or a CR alone.
_LINE_BREAK = re.compile(r"\r\n|\r|\n")


def open_text(path):
    """A text table opened for reading as bytes (decompressed when its suffix is ``.gz``)."""
    if path.suffix.lower() == ".gz":
        return gzip.open(path, "rb")
    return open(path, "rb")


def sniff_lines(path, source=None, skip_rows=None):
    """The first lines of a text file as (line number, text) pairs, and whether it ended.

    Read from `source` (a :class:`gyrolab.io.source.TextSource` of the file, which keeps the
    bytes for the parse that follows) when given, else from a new open of `path`. The
    first 64 kB are read, or more (doubling, up to 16 MiB) until they hold 24 whole
    lines after the `skip_rows` skipped (without `skip_rows`: after the first line of
    numbers) or the file ends; the lines kept run 400 past those.

    Raises
    ------
    InputError
        If the file is empty, not UTF-8 (or Latin-1) text, or a line among those wanted
        does not end within 16 MiB; or if it ends within the `skip_rows` skipped (saying
        how many lines it has).
    """
    skip = skip_rows if isinstance(skip_rows, int) and not isinstance(skip_rows, bool) and skip_rows > 0 else 0
    size = _SNIFF_BYTES
    with contextlib.nullcontext(source) if source is not None else open_text(path) as f:
        while True:
            raw, more = _read_head(path, f, source, size)
            lines = _decoded_lines(path, raw, more)
            start = skip if skip_rows is not None else _first_numbers(lines)
            if not more or len(lines) >= start + _LINES_AFTER or size >= _MAX_HEAD_BYTES:
                break
            size *= 2
    cut = len(raw) - 1 - max(raw.rfind(b"\n"), raw.rfind(b"\r"))  # the bytes of the line left unfinished
    if more and not lines:
        raise InputError(
            f"has no line break in its first {_mib(len(raw))} (line 1 is at least {len(raw)} bytes long)",
            "a text table has one sample per line (ending in LF, CRLF or CR): check that this is one",
            file=path,
        )
    if more and len(lines) < start + _LINES_AFTER and cut >= _MAX_HEAD_BYTES // 2:
        raise InputError(
            f"is at least {cut} bytes long (no line break in the {_mib(cut)} after line {len(lines)})",
            "a text table has one sample per line (ending in LF, CRLF or CR): repair or remove that line",
            file=path, line=len(lines) + 1,
        )
    if skip and len(lines) <= skip:
        found = (f"it has {len(lines)} lines" if not more
                 else f"its first {_mib(len(raw))}, the most gyrolab reads for a preamble, hold {len(lines)} lines")
        raise InputError(f"has no line after the {skip} skipped",
                         f"lower {{@skip_rows}}: {found}", file=path)
    keep = max(_SNIFF_LINES, min(start, len(lines)) + _SNIFF_LINES)
    return [(i + 1, s) for i, s in enumerate(lines[:keep])], not more and len(lines) <= keep


_NUMBERS_LINE = re.compile(r"[,;\t| ]+")


def _first_numbers(lines):
    """The index of the first line whose fields (split at any delimiter) are half or more numbers; len(lines) if
    none is (a row of samples may hold a text field or two: a status, a comment)."""
    for k, line in enumerate(lines):
        cells = [c.strip('"\'') for c in _NUMBERS_LINE.split(line.strip()) if c.strip('"\'')]
        if cells and 2 * sum(is_number(c) for c in cells) >= len(cells):
            return k
    return len(lines)


def _mib(nbytes):
    """A byte count as a reader says it: '64 KiB', '16 MiB'."""
    return f"{nbytes / (1 << 20):.3g} MiB" if nbytes >= 1 << 20 else f"{nbytes / 1024:.0f} KiB"


def _read_head(path, f, source, size):
    """The first `size` bytes of the text (decompressed) and whether more follow."""
    try:
        if source is not None:
            if size > _SNIFF_BYTES:
                source.restart()  # a longer head: read again from the first byte (the digest starts again too)
            return source.read_head(size)
        f.seek(0)
        raw = f.read(size)
        return raw, bool(f.read(1))
    except (EOFError, gzip.BadGzipFile, zlib.error) as exc:
        raise damaged_gzip(path, exc) from None
    except OSError as exc:
        raise InputError(f"cannot be read ({exc})", "check that it is an uncorrupted file", file=path) from None


def _decoded_lines(path, raw, more):
    """The whole lines of the head `raw` (the last, perhaps cut, left out when `more` follows)."""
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
    lines = _LINE_BREAK.split(text)
    if more or lines[-1] == "":
        lines = lines[:-1]  # a line cut at the end of the head, or the empty rest after the last line break
    return lines


def line_breaks(head):
    """The byte a text's lines end with, from its first line break: ``b"\\r"`` for CR alone, else ``b"\\n"``.

    None while `head` (bytes) holds no line break that tells (none, or a CR as its last byte).
    """
    cr, lf = head.find(b"\r"), head.find(b"\n")
    if cr < 0 or (0 <= lf < cr):
        return b"\n" if lf >= 0 else None
    if cr + 1 == len(head):
        return None
    return b"\n" if head[cr + 1: cr + 2] == b"\n" else b"\r"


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


_WHITESPACE_FIELD = re.compile(r'"[^"]*"|\S+')
_KNOWN_UNITS = (*GYRO_UNITS, *ACCEL_UNITS, *TIME_UNITS)


def split_fields(line, delim):
    """The fields of one line, stripped of blanks and quotes (`delim` ``" "``: any run of whitespace).

    A field in double quotes may hold the delimiter (RFC 4180: ``"temp, degC"`` is one field).
    """
    if '"' not in line:
        cells = line.split() if delim == " " else line.split(delim)
    elif delim == " ":
        cells = _WHITESPACE_FIELD.findall(line)
    else:
        cells = next(csv.reader([line], delimiter=delim, skipinitialspace=True))
    return [c.strip().strip('"').strip("'").strip() for c in cells]


def units_row(cells):
    """Whether a line's fields (below a header) are a units row: none a number, one at least a unit gyrolab knows.

    A unit may stand bare (``deg/s``) or in brackets (``[deg/s]``, ``(s)``); empty fields and units gyrolab
    does not read (``degC``) may stand beside them.
    """
    if any(is_number(c) for c in cells if c != ""):
        return False
    return any(canonical_unit(c.strip("[]()").strip(), _KNOWN_UNITS) is not None for c in cells if c != "")


def is_number(cell):
    """Whether a field reads as a number (``float`` accepts it: also ``nan`` and ``inf``)."""
    try:
        float(cell)
    except ValueError:
        return False
    return True


def detect_delimiter(lines, path):
    """The delimiter that splits the last lines read into the same number (>= 2) of fields; ',' for one column.

    When none splits all of the last 20 so (a table of a few rows after a long preamble), the one that
    splits the longest run of lines at the end so, if that run holds two lines or more.
    """
    tail = [s for _, s in lines if s.strip()][-20:]
    runs = {}
    for delim in (",", "\t", ";", "|", " "):
        counts = [len(split_fields(s, delim)) for s in tail]
        if len(set(counts)) == 1 and counts[0] >= 2:
            return delim
        run = next((k for k, c in enumerate(reversed(counts)) if c != counts[-1]), len(counts))
        runs[delim] = run if counts[-1] >= 2 else 0
    if all(len(split_fields(s, d)) == 1 for s in tail for d in (",", "\t", ";", "|", " ")):
        return ","  # a single column
    best = max(runs, key=runs.get)  # the first of the longest
    if runs[best] >= 2:
        return best
    counts = sorted({len(split_fields(s, ",")) for s in tail})
    raise InputError(
        f"the delimiter could not be detected (the last {len(tail)} of the {len(lines)} lines read do not split "
        f"into the same number of fields by any delimiter; by ',' into {counts[0]} to {counts[-1]})",
        "pass {@delimiter} (',', 'tab', ';', '|' or 'whitespace'), and check that every row has the same columns",
        file=path,
    )


def find_header(lines, delim, path, skip_rows):
    """Locate the header: (header line number or None, first data line number, number of fields).

    The first data line is past a units row under the header (:func:`units_row`), if there is one.
    """
    body = [(n, s) for n, s in lines if s.strip()]
    if skip_rows is not None:  # a whole number >= 0 (io.options.skip_rows_option)
        body = [(n, s) for n, s in body if n > skip_rows]
        if not body:
            last = lines[-1][0] if lines else 0
            raise InputError(f"has no line after the {skip_rows} skipped",
                             f"lower {{@skip_rows}}: lines {skip_rows + 1}-{last} are blank", file=path)
        n, s = body[0]
        cells = split_fields(s, delim)
        if all(is_number(c) for c in cells if c != "") or _samples_row(cells, split_fields(body[-1][1], delim)):
            return None, n, len(cells)
        names = [(m, t) for m, t in lines if m < n and t.strip()][-1:]
        if units_row(cells) and names and _fits(split_fields(names[0][1], delim), cells):
            m = names[0][0]
            raise InputError(
                f"the line after the {skip_rows} skipped is a units row ({', '.join(c or '-' for c in cells)}), "
                f"under the header line {m}",
                f"pass {{@skip_rows={m - 1}}} (the lines before the header), or leave {{@skip_rows}} out: a units "
                "row under the header is read as its units",
                file=path, line=n,
            )
        k = 2 if len(body) > 2 and _is_units_row(body[1][1], delim, split_fields(body[2][1], delim)) else 1
        if len(body) <= k:
            return n, n + 1, len(cells)
        row = split_fields(body[k][1], delim)
        return n, body[k][0], len(row) if _fits(cells, row) else len(cells)
    last = split_fields(body[-1][1], delim)
    nfields = len(last)
    comma = _decimal_comma_hint(lines)  # before the search: a text column would take '0,01' as text
    first = None if comma else next((k for k, (n, s) in enumerate(body) if _samples_row(split_fields(s, delim), last)),
                                    None)
    if first is None:
        read = f"the {len(lines)} line{'s' if len(lines) != 1 else ''} read"
        raise InputError(
            f"has no row of numbers in {read} (none splits into {nfields} numbers by {DELIMITERS[delim]!r})" + comma,
            "give a table with a header line and numeric rows (or {@skip_rows} to skip a long preamble)"
            if not comma else "export the table with decimal points (e.g. `sed 's/,/./g'` on a ';'-delimited file)",
            file=path,
        )
    if first > 0:
        n, s = body[first - 1]
        cells = split_fields(s, delim)
        row = split_fields(body[first][1], delim)
        if _fits(cells, row) and not all(is_number(c) for c in cells if c != ""):
            if first > 1 and _is_units_row(s, delim, row) and not _is_units_row(body[first - 2][1], delim, row):
                hn, hs = body[first - 2]
                if _fits(split_fields(hs, delim), row):
                    return hn, body[first][0], nfields  # a header, then a units row
            if first > 1 and any(is_number(c) for c in cells):
                # A row of numbers with a bad cell, right after the real header line?
                hn, hs = body[first - 2]
                names = split_fields(hs, delim)
                if len(names) == nfields and not any(is_number(c) for c in names):
                    bad = next(k for k, c in enumerate(cells) if c == "" or not is_number(c))
                    raise InputError(
                        "is empty" if cells[bad] == "" else f"is not a number: {cells[bad]!r}",
                        "repair or remove that row (gyrolab never interpolates silently)",
                        file=path, line=n, column=names[bad],
                    )
            return n, body[first][0], nfields
    return None, body[first][0], nfields


def header_gap(lines, delim, data_line, skip_rows):
    """Why no line of the head was taken as the header: a clause for the message, saying what the line above the
    first row of numbers holds."""
    if skip_rows is not None:
        return (f" (line {data_line}, the first after the {skip_rows} skipped, is a row of numbers; lower "
                "{@skip_rows} if the header is above it)")
    before = [(n, s) for n, s in lines if n < data_line and s.strip()]
    if not before:
        return f" (line {data_line}, its first, is a row of numbers)"
    n, s = before[-1]
    k = len(split_fields(s, delim))
    nfields = len(split_fields(dict(lines)[data_line], delim))
    return (f" (line {n}, above the first row of numbers, has {k} field{'s' if k != 1 else ''} by "
            f"{DELIMITERS[delim]!r}, the rows {nfields})")


def _samples_row(cells, last):
    """Whether a line's fields are a row of samples like the last line read (`last`): as many, numbers but for
    the columns that hold text in `last` (a status, a comment), one number at least."""
    return (len(cells) == len(last) and any(is_number(c) for c in cells if c != "")
            and all(c == "" or is_number(c) or not is_number(t) and t != "" for c, t in zip(cells, last)))


def _is_units_row(line, delim, row):
    """Whether `line` is a units row of a table whose first data row has the fields `row`."""
    cells = split_fields(line, delim)
    return _fits(cells, row) and units_row(cells)


def _fits(cells, row):
    """Whether a header's (or units row's) fields name the fields of data row `row`.

    As many; or, but for empty fields at the end of either (a delimiter that ends every line), the header's
    fields come first and the row's fields past them are empty.
    """
    if len(cells) == len(row):
        return True
    named = len(cells)
    while named and cells[named - 1] == "":
        named -= 1
    return 0 < named <= len(row) and all(c == "" for c in row[named:])


def fitted(cells, nfields):
    """A header's (or units row's) fields made `nfields` long: empty fields at its end cut off or added."""
    cells = list(cells)
    while len(cells) > nfields and cells[-1] == "":
        cells.pop()
    return cells + [""] * (nfields - len(cells))


def damaged_gzip(path, exc):
    """The InputError of a gzip file that ends early or fails its check (EOFError, BadGzipFile, zlib.error)."""
    what = ("ends before its end-of-stream marker (cut short while copying or recording?)"
            if isinstance(exc, EOFError) else f"is a damaged gzip file ({exc})")
    return InputError(what, "copy it again, or test it with `gzip -t`", file=path)


def preamble_rate_hint(preamble):
    """A clause quoting a preamble line that looks like the sample rate (e.g. ``Fs,100``), else ''."""
    for line in preamble:
        m = re.match(r"^\s*(fs|sample[ _]?rate|rate|frequency|freq|odr)\s*[,;:=\t ]\s*([0-9.eE+-]+)", line, re.I)
        if m and is_number(m.group(2)):
            rate = m.group(2)
            return f" (the preamble says {line.strip()!r}: if that is the rate in Hz, pass {{@sample_rate={rate}}})"
    return ""



"""A text table's head: its first lines read as text, its field delimiter and its header line.

The table reader (:func:`gyrolab.io.table.plan_table`) sniffs the first 64 kB of a
text table (``.gz`` decompressed) here: encodings gyrolab does not read are
refused (UTF-16, binary), the delimiter is the one that splits the last lines
read into the same number of fields (comma, tab, semicolon, bar, whitespace), and
the header is the line just before the first all-numeric row with that number of
fields (or the line after ``skip_rows`` preamble lines).
"""

from __future__ import annotations

import contextlib
import gzip
import re
import zlib

from ..errors import InputError, OptionError

__all__ = [
    "DELIMITERS",
    "open_text",
    "sniff_lines",
    "split_fields",
    "is_number",
    "detect_delimiter",
    "delimiter_option",
    "find_header",
    "damaged_gzip",
    "preamble_rate_hint",
]

_SNIFF_BYTES = 1 << 16  # small: a freed buffer above 128 kB would raise glibc's mmap threshold
_SNIFF_LINES = 400
#: Field delimiters, by the character, with the name :attr:`gyrolab.io.ImuLog.inferred` gives each.
DELIMITERS = {",": ",", "\t": "tab", ";": ";", "|": "|", " ": "whitespace"}
_DELIMITER_NAMES = {"tab": "\t", "whitespace": " ", "space": " "}


def open_text(path):
    """A text table opened for reading as bytes (decompressed when its suffix is ``.gz``)."""
    if path.suffix.lower() == ".gz":
        return gzip.open(path, "rb")
    return open(path, "rb")


def sniff_lines(path, source=None):
    """The first lines of a text file as (line number, text) pairs, and whether it ended.

    Read from `source` (a :class:`gyrolab.io.source.TextSource` of the file, which keeps the
    bytes for the parse that follows) when given, else from a new open of `path`.
    """
    with contextlib.nullcontext(source) if source is not None else open_text(path) as f:
        try:
            if source is not None:
                raw, more = source.read_head(_SNIFF_BYTES)
            else:
                raw = f.read(_SNIFF_BYTES)
                more = bool(f.read(1))
        except (EOFError, gzip.BadGzipFile, zlib.error) as exc:
            raise damaged_gzip(path, exc) from None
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


def split_fields(line, delim):
    """The fields of one line, stripped of blanks and quotes (`delim` ``" "``: any run of whitespace)."""
    cells = line.split() if delim == " " else line.split(delim)
    return [c.strip().strip('"').strip("'").strip() for c in cells]


def is_number(cell):
    """Whether a field reads as a number (``float`` accepts it: also ``nan`` and ``inf``)."""
    try:
        float(cell)
    except ValueError:
        return False
    return True


def detect_delimiter(lines, path):
    """The delimiter that splits the last lines read into the same number (>= 2) of fields; ',' for one column."""
    tail = [s for _, s in lines if s.strip()][-20:]
    for delim in (",", "\t", ";", "|", " "):
        counts = {len(split_fields(s, delim)) for s in tail}
        if len(counts) == 1 and counts.pop() >= 2:
            return delim
    if all(len(split_fields(s, d)) == 1 for s in tail for d in (",", "\t", ";", "|", " ")):
        return ","  # a single column
    raise InputError(
        "the delimiter could not be detected (its last lines read do not split into the same number of fields)",
        "pass {@delimiter} (',', 'tab', ';', '|' or 'whitespace'), and check that every row has the same columns",
        file=path,
    )


def find_header(lines, delim, path, skip_rows):
    """Locate the header: (header line number or None, first data line number, number of fields)."""
    body = [(n, s) for n, s in lines if s.strip()]
    if skip_rows is not None:
        if isinstance(skip_rows, bool) or not isinstance(skip_rows, int) or skip_rows < 0:
            raise OptionError("skip_rows", f"{{@skip_rows}} must be a whole number >= 0, got {skip_rows!r}")
        body = [(n, s) for n, s in body if n > skip_rows]
        if not body:
            raise InputError(f"has no line after the {skip_rows} skipped", "lower {@skip_rows}", file=path)
        n, s = body[0]
        cells = split_fields(s, delim)
        if all(is_number(c) for c in cells if c != ""):
            return None, n, len(cells)
        nxt = body[1][0] if len(body) > 1 else n + 1
        return n, nxt, len(cells)
    nfields = len(split_fields(body[-1][1], delim))
    first = None
    for k, (n, s) in enumerate(body):
        cells = split_fields(s, delim)
        if len(cells) == nfields and any(cells) and all(is_number(c) for c in cells if c != ""):
            first = k
            break
    if first is None:
        comma = _decimal_comma_hint(lines)
        raise InputError(
            "has no row of numbers in its first lines" + comma,
            "give a table with a header line and numeric rows (or {@skip_rows} to skip a long preamble)"
            if not comma else "export the table with decimal points (e.g. `sed 's/,/./g'` on a ';'-delimited file)",
            file=path,
        )
    if first > 0:
        n, s = body[first - 1]
        cells = split_fields(s, delim)
        if len(cells) == nfields and not all(is_number(c) for c in cells if c != ""):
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


def delimiter_option(delimiter):
    """The delimiter character a ``delimiter`` option names (``","``, ``"tab"``, ``";"``, ``"|"``, ``"whitespace"``).

    Raises
    ------
    OptionError
        For any other.
    """
    delim = _DELIMITER_NAMES.get(delimiter, delimiter)
    if delim not in DELIMITERS:
        raise OptionError(
            "delimiter", f"unknown {{@delimiter}} {delimiter!r}; choose one of ',', 'tab', ';', '|', 'whitespace'"
        )
    return delim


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



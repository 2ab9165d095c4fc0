"""A text table's rows for the block reader (:mod:`gyrolab.io.chunks`): every row's fields counted as its
bytes go past (the ragged-row check), a CR-only text handed to pandas as LF text, its lines split as pandas
splits them, and the first bad row or cell found and named (file, line, column) when something does not parse.
"""

from __future__ import annotations

import contextlib
import math
import re

import numpy as np

from ..errors import InputError
from .sniff import line_breaks, open_text, split_fields
from .source import READ_BYTES

_BREAK = re.compile(rb"\r\n|\r|\n")

__all__ = ["RowCheck", "KnownLines", "CsvLines", "LfStream", "scan_for_bad_cell", "iter_lines"]


class RowCheck:
    """The field counts of a text table's rows, checked as its bytes go past (the ragged-row check).

    pandas drops surplus fields silently when it is given ``usecols``, so the
    rows are checked here: per block of whole lines the delimiter bytes and
    the newlines are counted (``bytes.count``); only a block whose counts do
    not add up is looked at line by line (vectorised). The first `skip` lines
    (preamble and header) are not checked. A row short of fields is caught
    here too, or, if a surplus row in the same block cancels it out, by the
    empty cell pandas gives it (when that column is read). Whitespace-delimited
    tables are not checked (pandas splits them itself). A line whose count is
    off but which holds a double quote is split as RFC 4180 has it (a quoted
    field may hold the delimiter) before it is called ragged. Lines end where
    the text's first line break says (:func:`gyrolab.io.sniff.line_breaks`):
    LF (and CRLF), or CR alone.

    Attributes
    ----------
    bad : int or None
        The line of the first ragged row, counted from the first line after the skipped ones (1).
    blanks : list of int or None
        The lines of blank lines, counted so too (None where the counts
        cannot tell: whitespace delimiter, a single column).
    """

    def __init__(self, delim, skip, nfields):
        self.delim = delim
        self.code = None if delim == " " else delim.encode()
        self.nl = None  # the line-break byte (b"\n" or b"\r"), once the text's first line break shows it
        self.pending = b""  # the text before that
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
        if self.nl is None:  # which byte ends a line, from the text's first line break
            self.pending += data
            self.nl = line_breaks(self.pending) or (None if data else b"\n")
            if self.nl is None:
                return
            held, self.pending = self.pending, b""
            if held:
                self._feed(held)
            if data:
                return
        self._feed(data)

    def _feed(self, data):
        nlb = self.nl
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
                nl = buf.find(nlb, start)
                if nl < 0:
                    self.carry = buf[start:]
                    return
                start = nl + 1
                self.skip -= 1
            nl = buf.find(nlb, start)
            if nl < 0:
                self.carry = buf[start:]
                return
            if start < len(self.carry):
                self._block(buf, start, nl + 1)
                start = nl + 1
            start -= len(self.carry)  # back to an offset in data
            self.carry = b""
        end = data.rfind(nlb, start) + 1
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
        lines = int(np.count_nonzero(np.equal(arr, self.nl[0], out=eq))) + (buf[end - 1] != self.nl[0])
        if int(np.count_nonzero(np.equal(arr, self.code[0], out=eq))) != self.expected * lines:
            self._lines(bytes(buf[start:end]))
        self.done += lines

    def _lines(self, region):
        """Line-by-line look at one block of whole lines: blank lines noted, the first ragged one kept."""
        arr = np.frombuffer(region, dtype=np.uint8)
        nl = np.flatnonzero(arr == self.nl[0])
        if nl.size == 0 or nl[-1] != arr.size - 1:
            nl = np.append(nl, arr.size)
        dl = np.flatnonzero(arr == self.code[0])
        counts = np.diff(np.searchsorted(dl, nl), prepend=0)
        starts = np.concatenate([[0], nl[:-1] + 1])
        for k in np.flatnonzero(counts != self.expected):
            line = self.done + int(k) + 1
            text = region[starts[k]: nl[k]]
            if text.strip():
                if b'"' in text and len(split_fields(text.decode("utf-8", "replace"), self.delim)) == self.expected + 1:
                    continue  # a quoted field holds the delimiter
                self.bad = line
                return
            if self.blanks is not None:
                self.blanks.append(line)

    def line_locator(self, path):
        """A callable giving the 1-based file line of a data row, from the blank lines seen (or a scan of `path`)."""
        if self.blanks is None:
            return CsvLines(path, self.skip_lines)
        return KnownLines(self.skip_lines, tuple(self.blanks))


class LfStream:
    """A binary stream for pandas with the line breaks of a CR-only text (old Mac exports) turned into LF.

    pandas splits such a text at its CRs, but counts ``skiprows`` past blank
    lines otherwise than in an LF text (a row is lost after a blank line in the
    lines skipped); as LF text it counts them as :class:`RowCheck` and
    :func:`iter_lines` do. The text's first line break decides
    (:func:`gyrolab.io.sniff.line_breaks`); any other text passes unchanged.
    """

    def __init__(self, stream):
        self.stream = stream
        self.cr = None  # whether the text's lines end in CR alone, once its first line break shows it
        self.closed = False

    def readable(self):
        return True

    def read(self, n=-1):
        data = self.stream.read(n)
        if self.cr is None and (found := line_breaks(data)) is not None:
            self.cr = found == b"\r"
        return data.replace(b"\r", b"\n") if self.cr else data

    def close(self):
        self.closed = True
        self.stream.close()


class KnownLines:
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


class CsvLines:
    """Maps a data row index to its 1-based line in the file (scans the file when asked)."""

    def __init__(self, path, skip):
        self.path = path
        self.skip = skip

    def __call__(self, row):
        k = -1
        with open_text(self.path) as f:
            for n, line in enumerate(iter_lines(f), 1):
                if n <= self.skip or not line.strip():
                    continue
                k += 1
                if k == row:
                    return n
        return None


def scan_for_bad_cell(path, delim, skip, used, cols, f=None):
    """Find the first bad row/cell of the used columns and raise an InputError naming it.

    Reads `f` (the text, binary, from its first line) when given, else opens `path`.
    """
    with contextlib.nullcontext(f) if f is not None else open_text(path) as f:
        _scan_lines(f, path, delim, skip, used, cols)


def _scan_lines(f, path, delim, skip, used, cols):
    nfields = len(cols.raw)
    for n, raw in enumerate(iter_lines(f), 1):
        if n <= skip:
            continue
        line = raw.decode("utf-8", errors="replace")
        if not line.strip():
            continue
        cells = split_fields(line, delim)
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


def iter_lines(f):
    """The lines of a binary text stream `f` as pandas splits them (at LF, CRLF or CR alone), without their breaks."""
    carry = b""
    while block := f.read(READ_BYTES):
        block = carry + block
        held = b""
        if block.endswith(b"\r"):
            block, held = block[:-1], b"\r"  # perhaps the first half of a CRLF
        parts = _BREAK.split(block)
        carry = parts.pop() + held
        yield from parts
    if carry:
        parts = _BREAK.split(carry)
        if parts[-1] == b"":
            parts.pop()
        yield from parts

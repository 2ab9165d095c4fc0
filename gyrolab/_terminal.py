"""What the command prints, shown as text: control characters written as escapes (private).

A log's file name, its column headers and anything quoted from its bytes reach the terminal in the
command's lines (the summary, its notes, a one-line error). A control character among them (an
escape sequence in a CSV header, a carriage return in a file name, a right-to-left override) would
be obeyed by the terminal: it could recolour, overwrite or reorder what the user reads. While
:func:`visible` is open, everything written to standard output and standard error passes
:func:`printable`; the command itself writes no control character but the newline and the tab.
"""

from __future__ import annotations

import contextlib
import sys

__all__ = ["printable", "visible"]

#: C0 and C1 controls but the tab and the newline, DEL, and Unicode's bidirectional overrides and isolates.
_CONTROLS = ([c for c in range(0x20) if c not in (0x09, 0x0A)] + list(range(0x7F, 0xA0))
             + list(range(0x202A, 0x202F)) + list(range(0x2066, 0x206A)))
_ESCAPES = {c: (f"\\x{c:02x}" if c < 0x100 else f"\\u{c:04x}") for c in _CONTROLS}


def printable(text):
    """`text` with every control character (but the tab and the newline) as a Python-style escape, ``\\x1b``."""
    return text.translate(_ESCAPES)


class _Shown:
    """A text stream whose writes pass :func:`printable`; everything else is the stream's own."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        return self._stream.write(printable(text))

    def writelines(self, lines):
        self._stream.writelines(printable(line) for line in lines)

    def __getattr__(self, name):
        return getattr(self._stream, name)


@contextlib.contextmanager
def visible():
    """While open, ``sys.stdout`` and ``sys.stderr`` show control characters as escapes."""
    out, err = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = _Shown(out), _Shown(err)
    try:
        yield
    finally:
        sys.stdout, sys.stderr = out, err

"""The one open of an input file: read once for parsing, checking and hashing, and refused if it changed.

A text table (optionally ``.gz``) is read through a :class:`TextSource`: the
head that :func:`gyrolab.io.table.plan_table` sniffs is kept and handed to the
parser again, and every byte read from the disk goes through the SHA-256 (the
compressed bytes of a ``.gz``), so :attr:`gyrolab.io.ImuLog.sha256` is the hash
of the very bytes parsed. A Parquet file is read and hashed through the
descriptor of a :class:`BinarySource`.
"""

from __future__ import annotations

import contextlib
import gzip
import hashlib
import os

from ..errors import InputError

__all__ = ["READ_BYTES", "open_source", "BinarySource", "TextSource"]

#: Bytes per read from the file (and per block the row check counts).
READ_BYTES = 1 << 20


def open_source(path, fmt):
    """The one open of a table: a :class:`TextSource` (text tables) or a :class:`BinarySource` (Parquet)."""
    return TextSource(path) if fmt == "csv" else BinarySource(path)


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
        while self.read(READ_BYTES):
            pass


class BinarySource:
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
            while chunk := self.raw.read(READ_BYTES):
                self.digest.update(chunk)
        return self.digest.hexdigest()

    def check_unchanged(self):
        """Raise an InputError if the file was written to since it was opened (size or mtime)."""
        now = os.fstat(self.raw.fileno())
        if (now.st_mtime_ns, now.st_size) != (self.opened.st_mtime_ns, self.opened.st_size):
            raise InputError("changed while it was being read", "read it again once the program writing it is "
                             "done (or copy it first)", file=self.path)


class TextSource(BinarySource):
    """A text table (optionally ``.gz``) opened once: sniffed, parsed, row-checked and hashed in one pass.

    The head that :func:`gyrolab.io.table.plan_table` sniffs is kept and handed to pandas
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
        check : gyrolab.io.rows.RowCheck, optional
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
            data = self.rest.read(READ_BYTES if n is None or n < 0 else n)
        if self.check is not None:
            self.check.feed(data)
        return data

    def close(self):
        self.closed = True

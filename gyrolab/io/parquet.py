"""Parquet files: the pyarrow file opened through the reader's one open (its record batches read by
:mod:`gyrolab.io.chunks`), and what a file pyarrow cannot read is told. ``pyarrow`` is imported by this code only:
it costs start-up time that only a Parquet log needs.

A struct column (nested fields, as a ROS bag's export writes ``angular_velocity`` with ``x``, ``y``, ``z``)
is seen as its fields, each a column named by its dotted path (``angular_velocity.x``,
``header.stamp.sec``): :class:`FlatParquet` lists them, so they are found by their names or named with
``columns`` like any other, and reads only the fields asked for (pyarrow selects nested fields by path);
:func:`leaf_batch` does the same for a record batch.
"""

from __future__ import annotations

import contextlib

from .._lazy import lazy_import
from ..errors import InputError

pa = lazy_import("pyarrow")  # only a Parquet log needs pyarrow
pq = lazy_import("pyarrow.parquet")

__all__ = ["parquet_file", "native_file", "unreadable", "FlatParquet", "leaf_fields", "leaf_batch"]


def parquet_file(path, source=None):
    """The :class:`FlatParquet` of `path`, read through `source` (its one open) when given."""
    try:
        return FlatParquet(pq.ParquetFile(source.raw if source is not None else path))
    except Exception as exc:  # pyarrow raises ArrowInvalid, OSError, ... on a bad file
        if isinstance(exc, (MemoryError, KeyboardInterrupt)):
            raise
        raise unreadable(path, exc) from None


@contextlib.contextmanager
def native_file(source):
    """The file of `source` (its one open) as pyarrow's own file, which reads without Python's lock.

    Read through the Python file object, each of pyarrow's reads takes the GIL and makes a bytes object,
    and waits while another thread runs Python (the command imports numba meanwhile). The same file
    (the inode the descriptor holds, ``/proc/self/fd``), not the path again; where that cannot be opened,
    the Python file itself.
    """
    try:
        native = pa.OSFile(f"/proc/self/fd/{source.raw.fileno()}")
    except OSError:  # no /proc (not Linux): pyarrow reads the Python file
        yield source.raw
        return
    try:
        yield native
    finally:
        native.close()


def unreadable(path, exc):
    """The InputError of a Parquet file pyarrow cannot open or decode (`exc`: what pyarrow raised)."""
    return InputError(
        f"is not a readable Parquet file ({type(exc).__name__}: {exc})",
        "check that it was written completely, or give it the suffix of its real format",
        file=path,
    )


def leaf_fields(schema):
    """The columns of an Arrow schema with struct columns flattened: (dotted name, path of field names, type)."""
    leaves = []

    def walk(field, parts):
        if pa.types.is_struct(field.type):
            for child in field.type:
                walk(child, parts + (child.name,))
        else:
            leaves.append((".".join(parts), parts, field.type))

    for field in schema:
        walk(field, (field.name,))
    return leaves


def leaf_batch(batch, columns):
    """A record batch (or table) read with `columns` (dotted paths), as exactly those columns, flat, in that order.

    pyarrow returns the fields asked for inside their struct columns (``angular_velocity: struct<x>``), in
    the file's order; here each becomes a column of its own, its parent's nulls kept.
    """
    paths = {name: parts for name, parts, _ in leaf_fields(batch.schema)}
    arrays = []
    for name in columns:
        parts = paths[name]
        col = batch.column(batch.schema.get_field_index(parts[0]))
        for part in parts[1:]:
            col = col.flatten()[col.type.get_field_index(part)]  # flatten: the struct's nulls carried down
        arrays.append(col)
    kind = pa.Table if isinstance(batch, pa.Table) else pa.RecordBatch
    return kind.from_arrays(arrays, names=list(columns))


class FlatParquet:
    """A Parquet file whose struct columns are seen as their fields, named by dotted path (``angular_velocity.x``).

    Parameters
    ----------
    file : pyarrow.parquet.ParquetFile

    Attributes
    ----------
    schema_arrow : pyarrow.Schema
        One field per column read (a struct's fields by dotted name).
    metadata
        The file's (rows, row groups).
    """

    def __init__(self, file):
        self.file = file
        self.metadata = file.metadata
        self.schema_arrow = pa.schema([pa.field(name, typ) for name, _, typ in leaf_fields(file.schema_arrow)])

    def read(self, columns):
        """The columns named (dotted paths for struct fields), as a flat table."""
        return leaf_batch(self.file.read(columns=list(columns)), columns)

    def iter_batches(self, *, columns, **options):
        """Record batches of the columns named (see :meth:`pyarrow.parquet.ParquetFile.iter_batches`), flat."""
        for batch in self.file.iter_batches(columns=list(columns), **options):
            yield leaf_batch(batch, columns)

"""Parquet files: the pyarrow file opened through the reader's one open, and the used columns read one at a
time (an Arrow column's copy freed before the next is read). ``pyarrow`` is imported by this code only: it costs
start-up time that only a Parquet log needs.

A struct column (nested fields, as a ROS bag's export writes ``angular_velocity`` with ``x``, ``y``, ``z``)
is seen as its fields, each a column named by its dotted path (``angular_velocity.x``,
``header.stamp.sec``): :class:`FlatParquet` lists them, so they are found by their names or named with
``columns`` like any other, and reads only the fields asked for (pyarrow selects nested fields by path);
:func:`leaf_batch` does the same for a record batch.
"""

from __future__ import annotations

import numpy as np

from .._lazy import lazy_import
from ..errors import InputError

pa = lazy_import("pyarrow")  # only a Parquet log needs pyarrow
pq = lazy_import("pyarrow.parquet")

__all__ = ["parquet_file", "load_parquet", "FlatParquet", "leaf_fields", "leaf_batch"]


def parquet_file(path, source=None):
    """The :class:`FlatParquet` of `path`, read through `source` (its one open) when given."""
    try:
        return FlatParquet(pq.ParquetFile(source.raw if source is not None else path))
    except Exception as exc:  # pyarrow raises ArrowInvalid, OSError, ... on a bad file
        if isinstance(exc, (MemoryError, KeyboardInterrupt)):
            raise
        raise InputError(
            f"is not a readable Parquet file ({type(exc).__name__}: {exc})",
            "check that it was written completely, or give it the suffix of its real format",
            file=path,
        ) from None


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


def load_parquet(path, pq, used, cols, t_idx):
    """The used columns of the :class:`FlatParquet` `pq`, {index: ndarray}, and a line locator (rows have no line)."""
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
                raise InputError("is a timestamp, not a rate", "name the rate columns with {@columns}", file=path,
                                 column=name)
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

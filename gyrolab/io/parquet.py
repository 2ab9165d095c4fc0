"""Parquet files: the pyarrow file opened through the reader's one open, and the used columns read one at a
time (an Arrow column's copy freed before the next is read). ``pyarrow`` is imported by this code only: it costs
start-up time that only a Parquet log needs.
"""

from __future__ import annotations

import numpy as np

from .._lazy import lazy_import
from ..errors import InputError

pa = lazy_import("pyarrow")  # only a Parquet log needs pyarrow
pq = lazy_import("pyarrow.parquet")

__all__ = ["parquet_file", "load_parquet"]


def parquet_file(path, source=None):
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


def load_parquet(path, pq, used, cols, t_idx):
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

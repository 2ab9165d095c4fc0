"""A log read in blocks of samples, for logs larger than memory: :func:`iter_imu_chunks`.

The same columns, units and scaling as :func:`gyrolab.io.read_imu_log` (the
column detection is :func:`gyrolab.io.table.plan_table`'s, on the same head),
but one block of samples at a time: Parquet by record batches
(``pyarrow.parquet.ParquetFile.iter_batches``), text tables by
``pandas.read_csv(chunksize=...)``, ROS bags message by message. The blocks
concatenated equal ``read_imu_log``'s arrays exactly. The time-stamp check
is left to the caller (:mod:`gyrolab.streaming`), since it needs every stamp.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._lazy import lazy_import
from ..errors import GyrolabError, InputError
from .imulog import relative_time
from .ros import imu_messages, open_imu_topic
from .table import TIME_UNITS, plan_table

pd = lazy_import("pandas")  # only a text table's chunks need it
pa = lazy_import("pyarrow")  # only a Parquet log's chunks need pyarrow
pq = lazy_import("pyarrow.parquet")

__all__ = ["ImuChunk", "iter_chunks", "CHUNK_SAMPLES"]

#: Default samples per block.
CHUNK_SAMPLES = 1 << 18


@dataclass(frozen=True)
class ImuChunk:
    """One block of a log's samples.

    Attributes
    ----------
    start : int
        Index of the block's first sample in the log.
    time : ndarray, shape (k,), or None
        Time since the log's first sample, None when the log has no stamps. [s]
    gyro : dict of str to ndarray, shape (k,)
        Angular rate per axis, keys as :attr:`gyrolab.io.ImuLog.gyro`. [deg/s]
    accel : dict of str to ndarray, shape (k,)
        Specific force per axis, keys as :attr:`gyrolab.io.ImuLog.accel`. [m/s^2]
    """

    start: int
    time: np.ndarray | None
    gyro: dict
    accel: dict

    def __len__(self):
        return int(next(iter(self.gyro.values())).size)


class _Clock:
    """Time since the first stamp of the whole log, block by block, as ``relative_time`` computes it."""

    def __init__(self, factor):
        self.factor = factor
        self.first = None

    def __call__(self, raw):
        raw = np.asarray(raw)
        if self.first is None:
            self.first = raw[:1].copy()
        return relative_time(np.concatenate([self.first, raw]), self.factor)[1:]


def iter_chunks(path, fmt, chunk_samples, options):
    """The blocks of a log already checked by :func:`gyrolab.io.iter_imu_chunks` (see there)."""
    if isinstance(chunk_samples, bool) or not isinstance(chunk_samples, (int, np.integer)) or chunk_samples < 2:
        raise GyrolabError(f"chunk_samples must be an integer >= 2, got {chunk_samples!r}")
    chunk_samples = int(chunk_samples)
    if fmt in ("csv", "parquet"):
        plan = plan_table(path, fmt, **options)
        if fmt == "csv":
            return _csv_chunks(plan, chunk_samples)
        return _parquet_chunks(plan, chunk_samples)
    if fmt in ("ros1-bag", "ros2-bag", "mcap"):
        return _ros_chunks(path, fmt, chunk_samples, **options)
    raise GyrolabError(
        f"{path}: a {fmt} is not read in chunks; read it whole with read_imu_log "
        "(chunked reading serves text tables, Parquet files and ROS bags)"
    )


def _table_chunk(plan, frame, start, clock):
    time = None
    if plan.time_index is not None:
        time = clock(frame.pop(plan.time_index))
    gyro, accel = plan.convert(frame)
    return ImuChunk(start=start, time=time, gyro=gyro, accel=accel)


def _csv_chunks(plan, chunk_samples):
    path, cols = plan.path, plan.columns
    if plan.ragged():  # pandas drops surplus fields silently; read_table checks the same way
        plan.raise_bad_cell()
    dtypes = plan.csv_dtypes()
    line_of = plan.line_locator()
    clock = _Clock(None if plan.time_index is None else TIME_UNITS[plan.time_unit])
    start = 0
    for attempt in (0, 1):
        try:
            reader = pd.read_csv(
                path,
                sep=r"\s+" if plan.delimiter == " " else plan.delimiter,
                header=None,
                skiprows=plan.skip,
                usecols=sorted(plan.used),
                dtype=dtypes,
                engine="c",
                skip_blank_lines=True,
                compression="infer",
                chunksize=chunk_samples,
            )
            with reader:
                for df in reader:
                    frame = {i: df[i].to_numpy(copy=True) for i in sorted(plan.used)}
                    del df
                    for i, arr in frame.items():
                        if arr.dtype.kind not in "iuf":
                            plan.raise_bad_cell([i])
                            raise InputError("is not numeric", "check its cells", file=path, column=cols.raw[i])
                        if arr.dtype.kind == "f" and not np.isfinite(arr).all():
                            plan.raise_bad_cell()
                            row = start + int(np.flatnonzero(~np.isfinite(arr))[0])
                            raise InputError(
                                "has an empty, NaN or infinite cell",
                                "repair or remove that row (gyrolab never interpolates silently)",
                                file=path, line=line_of(row), column=cols.raw[i],
                            )
                    chunk = _table_chunk(plan, frame, start, clock)
                    start += len(chunk)
                    yield chunk
            break
        except (ValueError, pd.errors.ParserError) as exc:
            plan.raise_bad_cell()
            if attempt == 0 and start == 0 and dtypes.get(plan.time_index) is np.int64:
                dtypes = {**dtypes, plan.time_index: np.float64}  # stamps with decimals, as read_table does
                continue
            if start:
                raise InputError(
                    f"could not be parsed after sample {start} ({exc})",
                    "integer time stamps that turn decimal part way through are read whole only "
                    "(read_imu_log); check the rows after that sample",
                    file=path,
                ) from None
            raise InputError(f"could not be parsed ({exc})", "check the rows after the header", file=path) from None
        except pd.errors.EmptyDataError:
            raise InputError("has a header but no samples", "give a log with samples", file=path) from None
    if start == 0:
        raise InputError("has a header but no samples", "give a log with samples", file=path)


def _parquet_chunks(plan, chunk_samples):
    path, names = plan.path, plan.columns.raw
    used = sorted(plan.used)
    clock = _Clock(None if plan.time_index is None else TIME_UNITS[plan.time_unit])
    start = 0
    # Reopened without pre-buffering: pre-buffered column chunks stay allocated (100 MB at 10^7 rows).
    source = pq.ParquetFile(path, pre_buffer=False)
    for batch in source.iter_batches(batch_size=chunk_samples, columns=[names[i] for i in used], use_threads=False):
        frame = {}
        for k, i in enumerate(used):
            col = batch.column(k)
            typ = col.type
            if pa.types.is_timestamp(typ):
                if i != plan.time_index:
                    raise InputError("is a timestamp, not a rate", "name the rate columns with --columns",
                                     file=path, column=names[i])
                unit_ns = {"s": 10**9, "ms": 10**6, "us": 10**3, "ns": 1}[typ.unit]
                arr = col.cast(pa.int64()).to_numpy() * unit_ns
            elif pa.types.is_integer(typ) or pa.types.is_floating(typ):
                if col.null_count:
                    row = start + int(np.flatnonzero(col.is_null().to_numpy(zero_copy_only=False))[0])
                    raise InputError(
                        f"has an empty (null) value at row {row} (0-based)",
                        "repair or remove that row (gyrolab never interpolates silently)",
                        file=path, column=names[i],
                    )
                arr = np.array(col.to_numpy(), copy=True)
                if arr.dtype.kind == "f" and not np.isfinite(arr).all():
                    row = start + int(np.flatnonzero(~np.isfinite(arr))[0])
                    raise InputError(
                        f"has a NaN or infinite value at row {row} (0-based)",
                        "repair or remove that row (gyrolab never interpolates silently)",
                        file=path, column=names[i],
                    )
            else:
                raise InputError(f"is of type {typ}, not a number", "store rates and times as numbers",
                                 file=path, column=names[i])
            frame[i] = arr
        del batch
        chunk = _table_chunk(plan, frame, start, clock)
        start += len(chunk)
        yield chunk
    if start == 0:
        raise InputError("has a header but no samples", "give a log with samples", file=path)


def _ros_chunks(path, fmt, chunk_samples, *, topic=None, time_column=None, sample_rate=None):
    """Message by message, gathered into blocks; time from header.stamp or the receive time.

    ``read_imu_log`` falls back to the receive time when header.stamp is zero
    in every message; here that is decided on the first block: zero stamps
    there select the receive time, and a non-zero stamp later raises (the
    whole-log reader would then refuse the stamps as not increasing).
    """
    reader, topic, conns, source = open_imu_topic(path, fmt, topic, time_column, sample_rate)
    clock = _Clock(1e-9)
    try:
        start = 0
        rows, hdr, recv = [], [], []
        for h, r, v in imu_messages(reader, conns, topic, path):
            hdr.append(h)
            recv.append(r)
            rows.append(v)
            if len(rows) == chunk_samples:
                chunk, source = _ros_chunk(rows, hdr, recv, start, source, clock, path, topic)
                start += len(rows)
                rows, hdr, recv = [], [], []
                yield chunk
        if rows:
            chunk, source = _ros_chunk(rows, hdr, recv, start, source, clock, path, topic)
            start += len(rows)
            yield chunk
        if start == 0:
            raise InputError(f"topic {topic!r} has no messages", "record some IMU data", file=path)
    finally:
        reader.close()


def _ros_chunk(rows, hdr, recv, start, source, clock, path, topic):
    v = np.asarray(rows, dtype=np.float64)
    if not np.isfinite(v).all():
        k = start + int(np.flatnonzero(~np.isfinite(v).all(axis=1))[0])
        raise InputError(f"message {k} on {topic} has a NaN or infinite rate or acceleration",
                         "remove that message (gyrolab never interpolates silently)", file=path)
    h = np.asarray(hdr, dtype=np.int64)
    if source == "header" and start == 0 and not h.any():
        source = "receive-fallback"
    elif source == "receive-fallback" and h.any():
        raise InputError(
            f"header.stamp is zero in the first messages but not in message {start + int(np.argmax(h != 0))}",
            "pass --time-column receive to use the bag's receive times instead", file=path,
        )
    time = None
    if source == "header":
        time = clock(h)
    elif source in ("receive", "receive-fallback"):
        time = clock(np.asarray(recv, dtype=np.int64))
    gyro = {axis: np.degrees(v[:, k]) for k, axis in enumerate("xyz")}
    accel = {axis: np.ascontiguousarray(v[:, 3 + k]) for k, axis in enumerate("xyz")}
    return ImuChunk(start=start, time=time, gyro=gyro, accel=accel), source

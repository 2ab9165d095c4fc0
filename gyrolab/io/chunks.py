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

import gzip
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._lazy import lazy_import
from ..errors import GyrolabError, InputError
from .imulog import file_sha256, relative_time
from .ros import bag_files, imu_inferred, imu_messages, open_imu_topic
from .table import TIME_UNITS, plan_table

pd = lazy_import("pandas")  # only a text table's chunks need it
pa = lazy_import("pyarrow")  # only a Parquet log's chunks need pyarrow
pq = lazy_import("pyarrow.parquet")

__all__ = ["CHUNK_SAMPLES", "ROS_FORMATS", "ChunkedLog", "ImuChunk", "estimated_samples", "iter_chunks"]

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


class ChunkedLog:
    """A log's blocks of samples (an iterator of :class:`ImuChunk`), with what its reader found.

    What :func:`gyrolab.io.iter_imu_chunks` returns. Iterate it once; the
    attributes describe the log as :class:`gyrolab.io.ImuLog`'s do, and are
    complete once the blocks are read (a bag's message count, a time-stamp
    fallback are known only then).

    Attributes
    ----------
    path : Path
    format : str
    inferred : dict
        As :attr:`gyrolab.io.ImuLog.inferred`.
    topic : str or None
        The ROS topic read (known once the first block is read).
    line_of : callable or None
        The 1-based line of a data row of a text table, else None.
    """

    def __init__(self, path, fmt, blocks, inferred, line_of=None):
        self.path, self.format, self.inferred, self.line_of = Path(path), fmt, inferred, line_of
        self.topic = None
        self._blocks = blocks
        self._stat = _stat(self.path)

    def __iter__(self):
        return self

    def __next__(self):
        return next(self._blocks)

    def close(self):
        """Stop reading (closes the file or bag)."""
        self._blocks.close()

    def files(self):
        """SHA-256 of the log, and of each file it was read from: ``(sha256, {name: sha256})``.

        Call after the blocks are read: the log must not have changed meanwhile.

        Raises
        ------
        InputError
            The file changed while it was being read.
        """
        sha, files = bag_files(self.path) if self.format in ROS_FORMATS else (None, None)
        if sha is None:
            sha = file_sha256(self.path)
            files = {self.path.name: sha}
        if _stat(self.path) != self._stat:
            raise InputError("changed while it was being read", "read it again once the program writing it is "
                             "done (or copy it first)", file=self.path)
        return sha, files


#: The formats read message by message.
ROS_FORMATS = ("ros1-bag", "ros2-bag", "mcap")


def _text_rows(path):
    """A text table's row count from its size over the mean line length of its first 64 kB."""
    size = path.stat().st_size
    opener = open
    if path.suffix.lower() == ".gz":
        with open(path, "rb") as f:
            f.seek(-4, 2)  # the gzip trailer's uncompressed size, modulo 2^32
            raw = int.from_bytes(f.read(4), "little")
        while raw < size:
            raw += 1 << 32
        size, opener = raw, gzip.open
    with opener(path, "rb") as f:
        head = f.read(1 << 16)
    lines = max(head.count(b"\n"), 1)
    return max(1, int(size * lines / max(len(head), 1)))


def _stat(path):
    st = path.stat()
    return st.st_mtime_ns, st.st_size


def iter_chunks(path, fmt, chunk_samples, options):
    """The blocks of a log already checked by :func:`gyrolab.io.iter_imu_chunks` (see there): a :class:`ChunkedLog`."""
    if isinstance(chunk_samples, bool) or not isinstance(chunk_samples, (int, np.integer)) or chunk_samples < 2:
        raise GyrolabError(f"chunk_samples must be an integer >= 2, got {chunk_samples!r}")
    chunk_samples = int(chunk_samples)
    if fmt in ("csv", "parquet"):
        plan = plan_table(path, fmt, **options)
        blocks = _csv_chunks(plan, chunk_samples) if fmt == "csv" else _parquet_chunks(plan, chunk_samples)
        return ChunkedLog(path, fmt, blocks, plan.inferred, plan.line_locator() if fmt == "csv" else None)
    if fmt in ROS_FORMATS:
        log = ChunkedLog(path, fmt, iter(()), {})
        log._blocks = _ros_chunks(log, path, fmt, chunk_samples, **options)
        return log
    raise GyrolabError(
        f"{path}: a {fmt} is not read in chunks; read it whole with read_imu_log "
        "(chunked reading serves text tables, Parquet files and ROS bags)"
    )


def estimated_samples(path, fmt):
    """About how many samples a log holds, from its size or metadata, without reading it.

    Parquet: the row count of its footer (exact). Text tables: the file's
    size over the mean length of the first 64 kB's lines (``.gz``: the
    uncompressed size from the gzip trailer, taken modulo 2^32 as gzip
    stores it, raised by 2^32 until it is at least the compressed size).
    ROS bags: the message counts of the bag's index. A gyrolab raw log: its
    ``.csv`` as a text table. Otherwise (a raw log given by its meta file): None.

    Parameters
    ----------
    path : Path
    fmt : str
        Its format (:func:`gyrolab.io.detect_format`).

    Returns
    -------
    int or None
    """
    path = Path(path)
    if fmt == "parquet":
        try:
            return int(pq.ParquetFile(path).metadata.num_rows)
        except Exception:  # a damaged file: the reader says why, later
            return None
    if fmt == "gyrolab-raw-log" and path.suffix.lower() == ".csv":
        fmt = "csv"  # its .csv, a text table
    if fmt == "csv":
        try:
            return _text_rows(path)
        except (OSError, EOFError, ValueError, zlib.error):  # a damaged file: its reader says why, later
            return None
    if fmt in ROS_FORMATS:
        try:
            reader, _, conns, _ = open_imu_topic(path, fmt, None, None, None)
        except GyrolabError:
            return None
        try:
            return int(sum(getattr(c, "msgcount", 0) or 0 for c in conns)) or None
        finally:
            reader.close()
    return None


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
                    raise InputError("is a timestamp, not a rate", "name the rate columns with {@columns}",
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


def _ros_chunks(log, path, fmt, chunk_samples, *, topic=None, time_column=None, sample_rate=None):
    """Message by message, gathered into blocks; time from header.stamp or the receive time.

    ``read_imu_log`` falls back to the receive time when header.stamp is zero
    in every message; here that is decided on the first block: zero stamps
    there select the receive time, and a non-zero stamp later raises (the
    whole-log reader would then refuse the stamps as not increasing).
    `log` (the :class:`ChunkedLog`) gets the topic and ``inferred``.
    """
    reader, topic, conns, source = open_imu_topic(path, fmt, topic, time_column, sample_rate)
    log.topic = topic
    clock = _Clock(1e-9)
    try:
        count = sum(getattr(c, "msgcount", 0) or 0 for c in conns)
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
        notes = []
        if source == "receive-fallback":
            notes.append("header.stamp is zero in every message: used the bag's receive time instead")
            source = "receive"
        log.inferred.update(imu_inferred(fmt, topic, start, count, source, notes))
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
            "pass {@time_column=receive} to use the bag's receive times instead", file=path,
        )
    time = None
    if source == "header":
        time = clock(h)
    elif source in ("receive", "receive-fallback"):
        time = clock(np.asarray(recv, dtype=np.int64))
    gyro = {axis: np.degrees(v[:, k]) for k, axis in enumerate("xyz")}
    accel = {axis: np.ascontiguousarray(v[:, 3 + k]) for k, axis in enumerate("xyz")}
    return ImuChunk(start=start, time=time, gyro=gyro, accel=accel), source

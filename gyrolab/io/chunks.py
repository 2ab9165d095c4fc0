"""A log read in blocks of samples: the one reader of text tables, Parquet files and ROS bags.

Each format has one reader, which yields the log's samples block by block
(:class:`ImuChunk`) through the one open of its file: text tables by
``pandas.read_csv(chunksize=...)`` on the stream of a
:class:`gyrolab.io.source.TextSource` (sniffed, parsed, row-checked and hashed
in one pass), Parquet files by record batches through the descriptor of a
:class:`~gyrolab.io.source.BinarySource`, ROS bags message by message. The
column detection is :func:`gyrolab.io.table.plan_table`'s, on the same head.
:func:`read_whole` is the log read whole (what :func:`gyrolab.io.read_imu_log`
returns): the blocks concatenated, and its time stamps checked. So a log larger
than memory (:func:`gyrolab.io.iter_imu_chunks`, whose caller checks the stamps
block by block, :mod:`gyrolab.streaming`) and a log read whole pass through the
same code, and every fault of the file is refused with the same message.
"""

from __future__ import annotations

import gzip
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._lazy import lazy_import
from ..errors import GyrolabError, InputError
from ..timing import check_timing, uniform_timing
from .imulog import ImuLog, relative_time
from .options import TIME_UNITS
from .parquet import FlatParquet, native_file, unreadable
from .dataflash import dataflash_blocks
from .ros import bag_files, hash_through, imu_inferred, imu_messages, open_imu_topic, restate_stamp_error
from .rows import CsvLines, KnownLines, LfStream, RowCheck, scan_for_bad_cell
from .sniff import damaged_gzip
from .source import open_source
from .table import plan_table
from .ulog import ulog_blocks

pd = lazy_import("pandas")  # only a text table needs it
pa = lazy_import("pyarrow")  # only a Parquet log needs pyarrow
pq = lazy_import("pyarrow.parquet")

__all__ = ["CHUNK_SAMPLES", "WHOLE_CHUNK_SAMPLES", "ROS_FORMATS", "ChunkedLog", "ImuChunk", "iter_chunks",
           "read_whole"]

#: Default samples per block.
CHUNK_SAMPLES = 1 << 18
#: Samples per block when a log is read whole (:func:`read_whole`): the blocks are concatenated, so a larger
#: block costs only its own memory and saves the per-block work.
WHOLE_CHUNK_SAMPLES = 1 << 20
#: The formats read message by message.
ROS_FORMATS = ("ros1-bag", "ros2-bag", "mcap")
#: The flight controllers' logs, by format: their block readers (:mod:`gyrolab.io.ulog`, :mod:`gyrolab.io.dataflash`).
FLIGHT_READERS = {"px4-ulog": ulog_blocks, "ardupilot-dataflash": dataflash_blocks}
#: The formats read in blocks (a gyrolab raw log is read whole: its checks need every row).
BLOCK_FORMATS = ("csv", "parquet") + ROS_FORMATS + tuple(FLIGHT_READERS)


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
    temperature : ndarray, shape (k,), or None
        Die temperature, where the format records it (a flight log) or a table's temperature column
        was asked for (``temperature_column``). [degC]
    """

    start: int
    time: np.ndarray | None
    gyro: dict
    accel: dict
    temperature: np.ndarray | None = None

    def __len__(self):
        return int(next(iter(self.gyro.values())).size)


class _Clock:
    """Time since the first stamp of the whole log, block by block, as ``relative_time`` computes it."""

    def __init__(self, factor):
        self.factor = factor
        self.first = None

    def __call__(self, raw, out=None):
        """The block's time [s]: a new array, or written into `out` (float64) with the same operations."""
        raw = np.asarray(raw)
        if self.first is None:
            self.first = raw[:1].copy()
        if out is None:
            return relative_time(np.concatenate([self.first, raw]), self.factor)[1:]
        if raw.dtype.kind in "iu":
            out[...] = raw - self.first  # integers differenced exactly, then converted
        else:
            out[...] = raw
            out -= np.float64(self.first[0])
        out *= self.factor
        return out


class ChunkedLog:
    """A log's blocks of samples (an iterator of :class:`ImuChunk`), read through the one open of its file.

    What :func:`gyrolab.io.iter_imu_chunks` returns. Iterate it once, then ask
    :meth:`files`; close it (or use it as a context manager) to close the file.
    The attributes describe the log as :class:`gyrolab.io.ImuLog`'s do, and are
    complete once the blocks are read (a bag's message count, a time-stamp
    fallback are known only then).

    Attributes
    ----------
    path : Path
    format : str
    inferred : dict
        As :attr:`gyrolab.io.ImuLog.inferred`.
    sample_rate : float or None
        The stated sample rate. [Hz]
    samples : int or None
        The number of samples, where the file says it before it is read (a Parquet footer).
    topic : str or None
        The ROS topic read.
    line_of : callable or None
        The 1-based line of a data row of a text table, else None.
    on_restart : callable or None
        Called when the reader must read the log again from its start (a text
        table's integer time stamps that turn decimal after the first block:
        they are read again as floats); the blocks yielded so far are then void.
        Without it (a caller that cannot take them back) that is refused.
    """

    def __init__(self, path, fmt, inferred, *, sample_rate=None, samples=None, source=None):
        self.path, self.format, self.inferred = Path(path), fmt, inferred
        self.sample_rate, self.samples = sample_rate, samples
        self.topic = None
        self.line_of = None
        self.on_restart = None
        self.slot = None  # (kind, axis, start, k) -> where a reader may write an axis's block, or None
        self.source = source  # the one open of a table's file
        self.sha = None  # a bag's SHA-256, hashed through its reader before it closed
        self._files = None  # a table's files(), from its source once the last block is read
        self._blocks = iter(())
        self._stat = None if source is not None else _stat(self.path)

    def __iter__(self):
        return self

    def __next__(self):
        return next(self._blocks)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        """Stop reading (closes the file or bag)."""
        self._blocks.close()
        if self.source is not None:
            self.source.raw.close()

    def files(self):
        """SHA-256 of the log, and of each file it was read from: ``(sha256, {name: sha256})``.

        Call after the blocks are read: the hash is of the bytes read (a table's,
        through its one open; a bag's, through its reader's descriptor), and the
        log must not have changed meanwhile.

        Raises
        ------
        InputError
            The file changed while it was being read.
        """
        if self.source is not None:
            if self._files is None:
                raise GyrolabError(f"{self.path}: its hash is known once every block is read")
            return self._files
        sha, files = bag_files(self.path, self.sha)
        if _stat(self.path) != self._stat:
            raise InputError("changed while it was being read", "read it again once the program writing it is "
                             "done (or copy it first)", file=self.path)
        return sha, files

    def timing_error(self, exc):
        """A time-stamp refusal (`exc`, an InputError) in this format's words (a bag's header.stamp)."""
        if self.format in ROS_FORMATS and self.inferred.get("time_source", "header.stamp") == "header.stamp":
            return restate_stamp_error(exc, self.path)
        return exc


def _to_the_end(log, blocks):
    """A table's `blocks`, then its hash (the bytes read) and the check that it did not change; the file is
    closed when the blocks end, are closed or fail."""
    try:
        yield from blocks
        sha = log.source.sha256()
        log.source.check_unchanged()
        log._files = (sha, {log.path.name: sha})
    finally:
        log.source.raw.close()


def _stat(path):
    st = path.stat()
    return st.st_mtime_ns, st.st_size


def iter_chunks(path, fmt, chunk_samples, options):
    """The blocks of a log already checked by :func:`gyrolab.io.iter_imu_chunks` (see there): a :class:`ChunkedLog`."""
    if isinstance(chunk_samples, bool) or not isinstance(chunk_samples, (int, np.integer)) or chunk_samples < 2:
        raise GyrolabError(f"chunk_samples must be an integer >= 2, got {chunk_samples!r}")
    chunk_samples = int(chunk_samples)
    path = Path(path)
    if fmt in ("csv", "parquet"):
        source = open_source(path, fmt)
        try:
            plan = plan_table(path, fmt, **options, source=source)
            samples = plan.parquet.metadata.num_rows if fmt == "parquet" else None
            log = ChunkedLog(path, fmt, plan.inferred, sample_rate=plan.sample_rate, samples=samples, source=source)
            log._blocks = _to_the_end(log, _text_blocks(log, plan, chunk_samples) if fmt == "csv"
                                      else _parquet_blocks(log, plan, chunk_samples))
        except BaseException:
            source.raw.close()
            raise
        return log
    if fmt in ROS_FORMATS:
        log = ChunkedLog(path, fmt, {}, sample_rate=options.get("sample_rate"))
        log._blocks = _ros_blocks(log, path, fmt, chunk_samples, **options)
        return log
    if fmt in FLIGHT_READERS:
        log = ChunkedLog(path, fmt, {}, sample_rate=options.get("sample_rate"))
        log._blocks = _numbered(FLIGHT_READERS[fmt](log, path, chunk_samples, **options))
        return log
    raise GyrolabError(
        f"{path}: a {fmt} is not read in chunks; read it whole with read_imu_log "
        "(chunked reading serves text tables, Parquet files and ROS bags)"
    )


def read_whole(path, fmt, options):
    """A text table, Parquet file or ROS bag read whole into an :class:`~gyrolab.io.ImuLog`: its blocks concatenated.

    The blocks of :func:`iter_chunks` (with :data:`WHOLE_CHUNK_SAMPLES` per
    block) concatenated, axis by axis (into arrays allocated once where the
    file states its number of samples, a Parquet footer; else each axis's
    blocks joined and let go before the next axis's), then the time stamps
    checked (:func:`gyrolab.timing.check_timing`).

    Parameters
    ----------
    path : Path
    fmt : str
        One of :data:`BLOCK_FORMATS`.
    options : dict
        The checked options of its reader (:func:`gyrolab.io.options.reader_options`).

    Returns
    -------
    ImuLog
    """
    with iter_chunks(path, fmt, WHOLE_CHUNK_SAMPLES, options) as blocks:
        columns = _Columns(blocks.samples)
        blocks.on_restart, blocks.slot = columns.clear, columns.slot
        for chunk in blocks:
            columns.add(chunk)
        sha, files = blocks.files()
    gyro, accel, time = columns.arrays()
    temperature = columns.temperature
    n = next(iter(gyro.values())).size
    try:
        if time is None:
            timing = uniform_timing(n, blocks.sample_rate)
        else:
            timing = check_timing(time, blocks.sample_rate, file=path, line_of=blocks.line_of)
    except InputError as exc:
        raise blocks.timing_error(exc) from None
    return ImuLog(path=path, format=fmt, sha256=sha, gyro=gyro, accel=accel, timestamps=time, timing=timing,
                  inferred=blocks.inferred, files=files, line_of=blocks.line_of, topic=blocks.topic,
                  temperature=temperature)


def _numbered(blocks):
    """A flight log's blocks, (time, gyro, accel, temperature) each, as :class:`ImuChunk` numbered from 0."""
    start = 0
    for time, gyro, accel, temperature in blocks:
        chunk = ImuChunk(start=start, time=time, gyro=gyro, accel=accel, temperature=temperature)
        start += len(chunk)
        yield chunk


def _column(kind, n):
    """An empty array of `n` samples for a column; a rate axis's with one element of room before it, so that
    the Allan deviation's cumulative sum (n + 1 values) can take its place (allan_deviation's overwrite)."""
    room = 1 if kind in ("gyro", "accel") else 0
    return np.empty(n + room)[room:]


def _joined(kind, parts):
    """A column's blocks joined into one array (:func:`_column`'s)."""
    out = _column(kind, sum(len(p) for p in parts))
    return np.concatenate(parts, out=out)


def _owner(arr):
    """The array that owns `arr`'s memory (numpy's base of a view is its owner)."""
    return arr if arr.base is None else arr.base


class _Columns:
    """A log's columns gathered from its blocks: into arrays of `samples` (when known) or as lists of blocks."""

    def __init__(self, samples):
        self.samples = samples
        self.clear()

    def clear(self):
        self.parts, self.filled, self.n = {}, None, 0

    def slot(self, kind, axis, start, k):
        """Where samples ``start:start + k`` of an axis go (a view of its array), or None (no array of it)."""
        if self.samples is None or start + k > self.samples:
            return None
        if self.filled is None:
            self.filled = {}
        if (kind, axis) not in self.filled:
            self.filled[(kind, axis)] = _column(kind, self.samples)
        return self.filled[(kind, axis)][start:start + k]

    def add(self, chunk):
        k = len(chunk)
        columns = [("gyro", a, x) for a, x in chunk.gyro.items()] + [("accel", a, x) for a, x in chunk.accel.items()]
        if chunk.time is not None:
            columns.append(("time", None, chunk.time))
        if chunk.temperature is not None:
            columns.append(("temperature", None, chunk.temperature))
        for kind, axis, x in columns:
            parts = self.parts.setdefault((kind, axis), [])
            into = None if parts else self.slot(kind, axis, self.n, k)
            if into is None:
                parts.append(x)
            elif x.base is not _owner(self.filled[(kind, axis)]):  # not already written there by the reader
                into[...] = x
        self.n += k

    def arrays(self):
        """The gyro and accelerometer dicts and the time (or None); each axis's blocks let go once joined."""
        out = {}
        for key, parts in self.parts.items():
            if self.filled is not None and key in self.filled:  # the footer's count: blocks beyond it (none) after
                head = self.filled.pop(key)
                out[key] = _joined(key[0], [head] + parts) if parts else head[:self.n]
            elif len(parts) == 1 and key[0] not in ("gyro", "accel"):
                out[key] = parts.pop()
            else:
                out[key] = _joined(key[0], parts)
                parts.clear()
        self.temperature = out.get(("temperature", None))  # [degC], where the blocks carry it
        gyro = {axis: x for (kind, axis), x in out.items() if kind == "gyro"}
        accel = {axis: x for (kind, axis), x in out.items() if kind == "accel"}
        return gyro, accel, out.get(("time", None))


# ---------------------------------------------------------------------------
# text tables and Parquet files

def _table_chunk(plan, frame, start, clock, slot=None):
    """A block from the columns read (`frame`), each column written where `slot` says when it says."""
    k = len(next(iter(frame.values())))
    out = (lambda kind, axis: None) if slot is None else (lambda kind, axis: slot(kind, axis, start, k))
    time = temperature = None
    if plan.time_index is not None:
        time = clock(frame.pop(plan.time_index), out("time", None))
    if plan.temperature_index is not None:
        temperature = plan.temperature(frame, out("temperature", None))
    gyro, accel = plan.convert(frame, out)
    return ImuChunk(start=start, time=time, gyro=gyro, accel=accel, temperature=temperature)


class _Unparsed(Exception):
    """pandas could not parse a block (not a ValueError: the checks' own InputErrors are)."""

    def __init__(self, exc):
        super().__init__(str(exc))
        self.exc = exc


class _DecimalStamps(Exception):
    """Integer time stamps that turn decimal after `start` samples: the table is read again with float stamps."""

    def __init__(self, start):
        super().__init__(start)
        self.start = start


def _text_blocks(log, plan, chunk_samples):
    """A text table's blocks, through its source's one stream (see :class:`ChunkedLog`)."""
    dtypes = plan.csv_dtypes()
    try:
        while True:
            try:
                yield from _text_pass(log, plan, dtypes, chunk_samples)
                return
            except _DecimalStamps as again:
                if again.start:
                    if log.on_restart is None:
                        raise InputError(
                            f"has integer time stamps that turn decimal after sample {again.start}",
                            "such a table is read whole only (read_imu_log, or characterise it in memory); "
                            "or write every stamp with the same number of decimals",
                            file=plan.path,
                        ) from None
                    log.on_restart()
                dtypes = {**dtypes, plan.time_index: np.float64}  # stamps with decimals: read as float64
    except (EOFError, gzip.BadGzipFile, zlib.error) as exc:
        raise damaged_gzip(plan.path, exc) from None


def _frames(reader):
    """pandas' blocks, its parse errors raised as :class:`_Unparsed`."""
    while True:
        try:
            df = next(reader)
        except StopIteration:
            return
        except (ValueError, pd.errors.ParserError) as exc:
            raise _Unparsed(exc) from None
        yield df


def _text_pass(log, plan, dtypes, chunk_samples):
    """One read of a text table from its first byte: each block parsed, row-checked and checked for bad cells."""
    path, cols, source, t_idx = plan.path, plan.columns, log.source, plan.time_index
    used = sorted(plan.used)
    check = RowCheck(plan.delimiter, plan.skip, len(cols.raw))
    # the lines of rows from the blank lines the row check has seen (no second read), as they are counted
    log.line_of = line_of = (CsvLines(path, plan.skip) if check.blanks is None
                             else KnownLines(plan.skip, check.blanks))
    clock = _Clock(None if t_idx is None else TIME_UNITS[plan.time_unit])

    def first_problem(columns=used):
        with source.lines() as f:  # the first problem in file order, on the same descriptor
            scan_for_bad_cell(path, plan.delimiter, plan.skip, columns, cols, f)

    start = 0
    # Every column gets its dtype (pandas' type inference costs memory). Integer ns/us stamps are
    # read as int64, so that epoch nanoseconds keep their precision (float64 would round to 256 ns).
    try:
        reader = pd.read_csv(
            LfStream(source.stream(check)),  # a CR-only text as LF text, the lines pandas counts
            sep=r"\s+" if plan.delimiter == " " else plan.delimiter,
            header=None,
            skiprows=plan.skip,
            usecols=used,
            dtype=dtypes,
            engine="c",
            skip_blank_lines=True,
            compression=None,
            chunksize=chunk_samples,
        )
        with reader:
            for df in _frames(reader):
                if check.bad is not None:  # a ragged row in the bytes read so far
                    _ragged(check, plan, first_problem)
                frame = {i: _owned(df[i].to_numpy()) for i in used}
                del df
                for i in used:
                    arr = frame[i]
                    if arr.dtype.kind not in "iuf":
                        first_problem([i])
                        raise InputError("is not numeric", "check its cells", file=path, column=cols.raw[i])
                    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
                        first_problem()
                        row = start + int(np.flatnonzero(~np.isfinite(arr))[0])
                        raise InputError(
                            "has an empty, NaN or infinite cell",
                            "repair or remove that row (gyrolab never interpolates silently)",
                            file=path, line=line_of(row), column=cols.raw[i],
                        )
                chunk = _table_chunk(plan, frame, start, clock)
                start += len(chunk)
                yield chunk
    except _Unparsed as exc:
        first_problem()
        if dtypes.get(t_idx) is np.int64:
            raise _DecimalStamps(start) from None
        raise InputError(f"could not be parsed ({exc})", "check the rows after the header", file=path) from None
    except pd.errors.EmptyDataError:
        raise InputError("has a header but no samples", "give a log with samples", file=path) from None
    check.feed(b"")  # the last line, if it has no newline
    if check.bad is not None:
        _ragged(check, plan, first_problem)
    if start == 0:
        raise InputError("has a header but no samples", "give a log with samples", file=path)


def _ragged(check, plan, first_problem):
    """Raise the InputError of the first problem in file order, a row with another number of fields at the latest."""
    first_problem()
    raise InputError(f"has another number of fields than the header ({len(plan.columns.raw)})",
                     "every row needs one value per column; repair or remove that row", file=plan.path,
                     line=check.bad + plan.skip)


def _owned(arr):
    """A column of a parsed block as a writeable array: pandas' read-only view made writeable, or a copy.

    pandas hands out read-only views of its blocks; with the block's DataFrame
    gone these arrays are their only users, so they may be scaled in place.
    """
    if arr.dtype.kind in "iuf" and not arr.flags.writeable:
        try:
            arr.flags.writeable = True
        except ValueError:
            arr = np.array(arr, copy=True)
    return arr


def _numbers(col):
    """A null-free Arrow array of fixed-width numbers as a numpy view of its buffer (others: ``to_numpy``).

    ``Array.to_numpy`` imports pandas (0.3 s of CPU), which a Parquet log needs nowhere else.
    """
    if (pa.types.is_integer(col.type) or pa.types.is_floating(col.type)) and col.null_count == 0:
        dtype = np.dtype(col.type.to_pandas_dtype())
        return np.frombuffer(col.buffers()[1], dtype=dtype, count=len(col), offset=col.offset * dtype.itemsize)
    return col.to_numpy()


def _parquet_blocks(log, plan, chunk_samples):
    """A Parquet file's blocks, by record batches read through the one open of plan_table (each axis written
    where ``log.slot`` says, when it says)."""
    path, names = plan.path, plan.columns.raw
    used = sorted(plan.used)
    for i in used:  # every column's type from the schema, before any value is read
        typ = plan.parquet.schema_arrow.field(names[i]).type
        if pa.types.is_timestamp(typ):
            if i == plan.temperature_index:
                raise InputError("is a timestamp, not a temperature", "name the temperature column with "
                                 "{@temperature_column}", file=path, column=names[i])
            if i != plan.time_index:
                raise InputError("is a timestamp, not a rate", "name the rate columns with {@columns}",
                                 file=path, column=names[i])
        elif not (pa.types.is_integer(typ) or pa.types.is_floating(typ)):
            raise InputError(f"is of type {typ}, not a number", "store rates and times as numbers",
                             file=path, column=names[i])
    # Read without pre-buffering: pre-buffered column chunks stay allocated (100 MB at 10^7 rows).
    with native_file(log.source) as raw:
        file = FlatParquet(pq.ParquetFile(raw, metadata=plan.parquet.metadata, pre_buffer=False))
        batches = file.iter_batches(batch_size=chunk_samples, columns=[names[i] for i in used], use_threads=False)
        yield from _parquet_chunks(plan, _decoded(batches, path), log.slot)


def _parquet_chunks(plan, batches, slot):
    """The blocks of a Parquet file's record batches (see :func:`_parquet_blocks`)."""
    path, names = plan.path, plan.columns.raw
    used = sorted(plan.used)
    clock = _Clock(None if plan.time_index is None else TIME_UNITS[plan.time_unit])
    start = 0
    for batch in batches:
        frame = {}
        for k, i in enumerate(used):
            col = batch.column(k)
            if pa.types.is_timestamp(col.type):
                unit_ns = {"s": 10**9, "ms": 10**6, "us": 10**3, "ns": 1}[col.type.unit]
                arr = _numbers(col.cast(pa.int64())) * unit_ns
            else:
                if col.null_count:
                    row = start + int(np.flatnonzero(col.is_null().to_numpy(zero_copy_only=False))[0])
                    raise InputError(
                        f"has an empty (null) value at row {row} (0-based)",
                        "repair or remove that row (gyrolab never interpolates silently)",
                        file=path, column=names[i],
                    )
                arr = _numbers(col)  # the batch's buffer: plan.convert copies it into gyrolab's unit
                if arr.dtype.kind == "f" and not np.isfinite(arr).all():
                    row = start + int(np.flatnonzero(~np.isfinite(arr))[0])
                    raise InputError(
                        f"has a NaN or infinite value at row {row} (0-based)",
                        "repair or remove that row (gyrolab never interpolates silently)",
                        file=path, column=names[i],
                    )
            frame[i] = arr
        chunk = _table_chunk(plan, frame, start, clock, slot)
        del batch, frame
        pa.default_memory_pool().release_unused()  # the batch's buffers back before the next batch's
        start += len(chunk)
        yield chunk
    if start == 0:
        raise InputError("has a header but no samples", "give a log with samples", file=path)


def _decoded(batches, path):
    """pyarrow's record batches, a page it cannot decode (damaged data, a bad compression) said as the file's."""
    while True:
        try:
            batch = next(batches)
        except StopIteration:
            return
        except Exception as exc:  # pyarrow raises OSError, ArrowInvalid, ... on a damaged page
            if isinstance(exc, (MemoryError, KeyboardInterrupt)):
                raise
            raise unreadable(path, exc) from None
        yield batch


# ---------------------------------------------------------------------------
# ROS bags

def _ros_blocks(log, path, fmt, chunk_samples, *, topic=None, time_column=None, sample_rate=None):
    """Message by message, gathered into blocks; time from header.stamp or the receive time.

    When header.stamp is zero in every message of the first block, the
    receive time is used (a note says so), and a non-zero stamp later is
    refused. `log` (the :class:`ChunkedLog`) gets the topic, ``inferred`` and
    the bag's hash, read through the reader's own descriptor before it closes.
    """
    reader, topic, conns, source = open_imu_topic(path, fmt, topic, time_column, sample_rate)
    log.topic = topic
    log.inferred.update(imu_inferred(fmt, topic, 0, 0, source, []))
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
        log.sha = None if path.is_dir() else hash_through(reader, path)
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

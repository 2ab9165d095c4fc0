"""Read an IMU log from any common format into one structure, :class:`ImuLog`.

Formats, chosen by the path (:func:`detect_format`), each understood by one module
and read in blocks by :mod:`gyrolab.io.chunks` (a log read whole is its blocks
concatenated; a raw log is read whole, since its checks need every row):

- :mod:`gyrolab.io.table`: text tables (``.csv``, ``.tsv``, ``.txt``,
  ``.dat``, optionally ``.gz`` compressed; the header, delimiter and preamble
  are detected, lines end in LF, CRLF or CR, a quoted name may hold the
  delimiter, and a units row under the header, ``time,gx`` then ``s,deg/s``,
  is read as the header's units: :mod:`gyrolab.io.sniff`) and Parquet
  (``.parquet``, ``.pq``; only the needed columns are read, a struct column's
  fields by dotted path, ``angular_velocity.x``: :mod:`gyrolab.io.parquet`);
- :mod:`gyrolab.io.rawlog`: the project's raw log (a ``.csv`` with a sibling
  ``<stem>.meta.json``, format ``gyrolab-raw-log/1``), its reader and writer;
- :mod:`gyrolab.io.ros`: ROS 1 bags (``.bag``), ROS 2 bags (a folder holding
  ``metadata.yaml``, or a single ``.db3``) and MCAP files (``.mcap``) carrying
  ``sensor_msgs/msg/Imu``, read with the ``rosbags`` package (no ROS
  installation needed), and :func:`write_imu_bag`, which writes them;
- :mod:`gyrolab.io.ulog` and :mod:`gyrolab.io.dataflash`: flight controllers' logs, PX4 ULog
  (``.ulg``, ``sensor_gyro`` and its temperature, read with ``pyulog``) and ArduPilot DataFlash
  (``.bin``, ``IMU`` messages, read with ``pymavlink``).

Everything comes out in one set of units (:class:`ImuLog`): time [s] from the
first sample, gyro rates [deg/s], accelerations [m/s^2] (a ``g`` is
:data:`gyrolab.units.STANDARD_GRAVITY`), and where the source records them the
die temperature [degC] and a rate table's commanded rate [deg/s]. Every problem
raises :class:`gyrolab.errors.InputError` naming the file, the line or column,
what was wrong and what to do; a bad option (checked once, by
:mod:`gyrolab.io.options`) raises :class:`gyrolab.errors.OptionError`. A message
names the library's parameters (``skip_rows``), never a command-line flag; the
command line says its flag instead through :meth:`~gyrolab.errors.NamesParameters.named`. Input files are only ever opened for reading,
and each once (a FIFO or a device is refused before that): a text table is
sniffed, parsed, row-checked and hashed in one pass, so :attr:`ImuLog.sha256`
is the SHA-256 of the very bytes parsed (``sha256sum``'s; a ``.gz``'s
compressed bytes); Parquet files, raw logs, ROS 1 bags and MCAP files are
hashed through the descriptor they are read with.

To add a reader: a module here that understands the format, its blocks read in
:mod:`gyrolab.io.chunks` (or a function returning an :class:`ImuLog`, for a
format whose checks need every row), a suffix test in :func:`detect_format`, a
name in :data:`FORMATS` and a branch in :func:`read_imu_log`.
"""

from __future__ import annotations

import gzip
import stat
import zlib
from pathlib import Path

from .._lazy import lazy_import
from ..errors import GyrolabError, InputError
from . import rawlog
from .chunks import CHUNK_SAMPLES, ROS_FORMATS, iter_chunks, read_whole
from .dataflash import DATAFLASH_SUFFIXES
from .imulog import ImuLog, file_sha256
from .options import ACCEL_UNITS, GYRO_UNITS, TIME_UNITS, reader_options
from .ros import ROS_SUFFIXES, open_imu_topic, write_imu_bag
from .table import PARQUET_SUFFIXES, TEXT_SUFFIXES
from .ulog import ULOG_SUFFIXES

pq = lazy_import("pyarrow.parquet")  # only a Parquet log's footer needs it

__all__ = [
    "ImuLog",
    "read_imu_log",
    "iter_imu_chunks",
    "estimated_samples",
    "detect_format",
    "file_sha256",
    "FORMATS",
    "GYRO_UNITS",
    "ACCEL_UNITS",
    "TIME_UNITS",
    "TEXT_SUFFIXES",
    "write_imu_bag",
]

#: The formats :func:`read_imu_log` reads.
FORMATS = ("csv", "parquet", "gyrolab-raw-log", "ros1-bag", "ros2-bag", "mcap", "px4-ulog", "ardupilot-dataflash")


def detect_format(path):
    """The format of a log, from its path.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    str
        One of :data:`FORMATS`.

    Raises
    ------
    InputError
        If the path does not exist or its suffix is not a known one.
    """
    path = Path(path)
    if not path.exists():
        raise InputError("no such file or folder", "check the path", file=path)
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return "ros2-bag"
        raise InputError(
            "is a folder but not a ROS 2 bag (it has no metadata.yaml)",
            "give a log file, or the ROS 2 bag folder that holds metadata.yaml",
            file=path,
        )
    if not path.is_file():
        # a FIFO would block the reader forever, a device never ends: refused before anything opens them
        raise InputError(
            f"is not a regular file ({_file_kind(path)})",
            "give a log file saved on disk (copy a stream to a file first)",
            file=path,
        )
    suffixes = [s.lower() for s in path.suffixes]
    last = suffixes[-1] if suffixes else ""
    if last == ".gz" and len(suffixes) >= 2 and suffixes[-2] in TEXT_SUFFIXES:
        return "csv"
    if last in TEXT_SUFFIXES:
        if last == ".csv" and rawlog.has_meta(path) and rawlog.is_raw_meta(rawlog.meta_path(path)):
            return "gyrolab-raw-log"
        return "csv"
    if last in PARQUET_SUFFIXES:
        return "parquet"
    if last in ROS_SUFFIXES:
        return ROS_SUFFIXES[last]
    if last in ULOG_SUFFIXES or last in DATAFLASH_SUFFIXES:
        return {**ULOG_SUFFIXES, **DATAFLASH_SUFFIXES}[last]
    if path.name.endswith(".meta.json"):
        return "gyrolab-raw-log"
    raise InputError(
        f"unsupported file type {last or '(no suffix)'!r}",
        "gyrolab reads .csv/.tsv/.txt/.dat (optionally .gz), .parquet, .bag (ROS 1), "
        ".db3 or a bag folder (ROS 2), .mcap, .ulg (PX4), .bin (ArduPilot) and gyrolab raw logs; convert the log or rename it",
        file=path,
    )


def _file_kind(path):
    mode = path.stat().st_mode
    for test, kind in ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return kind
    return "not a file or folder"


def read_imu_log(
    path,
    *,
    columns=None,
    units=None,
    sensitivity=None,
    sample_rate=None,
    time_column=None,
    time_unit=None,
    topic=None,
    accel_columns=None,
    accel_units=None,
    accel_sensitivity=None,
    skip_rows=None,
    delimiter=None,
    axes=None,
    temperature_column=None,
):
    """Read an IMU log into an :class:`ImuLog` (time [s], gyro [deg/s], accel [m/s^2]).

    The one reading function for every format: a gyrolab raw log comes back
    with its die temperature [degC], meta data and, for a rate-table run, the
    commanded rate [deg/s] as well (:func:`gyrolab.io.rawlog.read_raw_log`).

    Parameters
    ----------
    path : str or Path
        The log: a text table, Parquet file, gyrolab raw log, ROS 1 bag, ROS 2
        bag (folder or ``.db3``) or MCAP file (see :func:`detect_format`).
    columns : sequence of str or int, optional
        The gyro rate columns (1 to 3), by header name or 1-based number. Found
        by their usual names when omitted. Tables only.
    units : {"deg/s", "rad/s", "counts"}, optional
        Unit of the gyro columns; required unless the header states it
        (``gx [deg/s]``). Tables only.
    sensitivity : float, optional
        Scale factor for ``units="counts"``. [LSB/(deg/s)]
    sample_rate : float, optional
        The sample rate. Required when the log has no time column; when it has
        one, it must agree with the timestamps within 1 %. [Hz]
    time_column : str or int, optional
        The time column, by name or 1-based number; ``"none"`` ignores any time
        column (then `sample_rate` is required). For ROS bags: ``"header"``
        (header.stamp, the default) or ``"receive"`` (the bag's receive time).
    time_unit : {"s", "ms", "us", "ns"}, optional
        Unit of the time column; required unless its name or header states it
        (``t_us``, ``timestamp [ns]``).
    topic : str, optional
        ROS topic of the sensor_msgs/msg/Imu messages; required when the bag
        has several.
    accel_columns : sequence of str or int, optional
        The accelerometer columns; found by their usual names when omitted.
        Use ``["none"]`` to skip the accelerometer.
    accel_units : {"m/s^2", "g", "counts"}, optional
        Unit of the accelerometer columns. Without it (and no unit in the
        header) the accelerometer is skipped, and ``inferred["notes"]`` says so.
    accel_sensitivity : float, optional
        Scale factor for ``accel_units="counts"``. [LSB/g]
    skip_rows : int, optional
        Number of lines before the header line (text tables); detected when omitted.
    delimiter : str, optional
        Field delimiter of a text table (``","``, ``"tab"``, ``";"``, ``"|"``,
        ``"whitespace"``); detected when omitted.
    axes : str or sequence of str, optional
        Keep only these gyro axes (and the accelerometer's of the same
        letters), for every format: ``"xz"``, ``"x,z"`` or names; see
        :meth:`ImuLog.select`. Default: every axis.
    temperature_column : str or int, optional
        A text table's or Parquet file's temperature column (header name or
        1-based number), read with the rates into :attr:`ImuLog.temperature`
        [degC]; its unit from the header (degC; K and degF converted, with a
        note). Not read when omitted; refused for the other formats (a raw log
        and a flight log bring their own temperature, a ROS bag has none).

    Returns
    -------
    ImuLog

    Raises
    ------
    InputError
        For anything unreadable or inconsistent, naming the file, line or
        column, what was wrong and what to do.
    OptionError
        For an option no log could take, one this log's format does not
        take, or one the log contradicts; it names the parameter
        (``error.parameter``; :meth:`gyrolab.errors.OptionError.named` says
        it in a caller's words).
    """
    fmt, options = _reader_options(
        path, columns=columns, units=units, sensitivity=sensitivity, sample_rate=sample_rate,
        time_column=time_column, time_unit=time_unit, topic=topic, accel_columns=accel_columns,
        accel_units=accel_units, accel_sensitivity=accel_sensitivity, skip_rows=skip_rows, delimiter=delimiter,
        temperature_column=temperature_column,
    )
    path = Path(path)
    if fmt == "gyrolab-raw-log":
        log = rawlog.read_raw_log(path, **options)
    else:
        log = read_whole(path, fmt, options)
    meta = rawlog.meta_path(path)
    if fmt == "csv" and path.suffix.lower() == ".csv" and rawlog.has_meta(path):
        log.inferred["notes"].append(
            f"{meta.name} beside the log is not a gyrolab raw-log meta file (no \"format\": "
            f"\"{rawlog.FORMAT_ID}\"): ignored, the log was read as a plain table"
        )
    return log if axes is None else log.select(axes)


def iter_imu_chunks(path, chunk_samples=CHUNK_SAMPLES, **read_options):
    """Read an IMU log in blocks of samples, for logs larger than memory.

    Same formats (text tables, Parquet, ROS bags; not gyrolab raw logs), options,
    columns, units and scaling as :func:`read_imu_log`, whose arrays the blocks
    concatenated equal exactly; see :mod:`gyrolab.io.chunks`. The time stamps
    are not checked here (that needs all of them): feed ``chunk.time`` to
    :func:`gyrolab.streaming.streaming_timing`.

    Parameters
    ----------
    path : str or Path
    chunk_samples : int, default 2**18
        Samples per block (the last may be shorter). Memory is a few times
        ``8 * chunk_samples`` bytes per column.
    **read_options
        Those of :func:`read_imu_log`.

    Returns
    -------
    gyrolab.io.chunks.ChunkedLog
        An iterator of :class:`gyrolab.io.chunks.ImuChunk` (``start``, the first
        sample's index; ``time`` [s] or None; ``gyro`` [deg/s]; ``accel``
        [m/s^2]), which also carries what the reader found (``inferred``,
        ``topic``, ``line_of``) and, once every block is read, the SHA-256 of
        the bytes read (``files()``). The file is opened once and closed when
        the last block is read (or on ``close()``, or a refusal).

    Raises
    ------
    InputError, OptionError
        As :func:`read_imu_log` (a bad option at once, a bad sample when the block holding it is read).
    """
    fmt, options = _reader_options(path, **read_options)
    return iter_chunks(Path(path), fmt, chunk_samples, options)


def _reader_options(path, **options):
    """The format of `path` and the checked options its reader takes (:func:`gyrolab.io.options.reader_options`)."""
    path = Path(path)
    fmt = detect_format(path)
    return fmt, reader_options(path, fmt, **options)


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
        Its format (:func:`detect_format`).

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
    lines = max(head.count(b"\n") or head.count(b"\r"), 1)  # LF (CRLF) lines, or CR-only ones
    return max(1, int(size * lines / max(len(head), 1)))

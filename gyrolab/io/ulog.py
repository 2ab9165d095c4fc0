"""PX4 ULog files (``.ulg``): the ``sensor_gyro`` topic, ``sensor_accel`` beside it, and the die temperature.

Read with PX4's own parser, ``pyulog`` (``pip install 'gyrolab[flight]'``; a deferred import,
:mod:`gyrolab._lazy`): the topic's ``x``, ``y``, ``z`` [rad/s] become gyro rates [deg/s], its
``temperature`` [degC] the log's temperature, and time comes from ``timestamp_sample`` (the sensor's
sample time) or, where the topic has none, ``timestamp`` [us]. A log with several gyros (``multi_id``
0, 1, ...) is read one instance at a time, the one ``topic`` names (:func:`gyrolab.io.flight.choose_instance`).
``sensor_accel`` of the same instance is read beside it when its messages are the gyro's samples (as
many, each stamp within half a sample interval of the gyro's); otherwise a note says it was left out.

pyulog reads the file through :class:`HashingReader`, so the file is opened once and
:attr:`gyrolab.io.ImuLog.sha256` is the SHA-256 of the bytes parsed (``sha256sum``'s). A file that ends
inside a message (a log cut short: a vehicle that lost power while logging) is read up to its last
whole message, which pyulog stops at, and a note says how many bytes were dropped from which offset
(a file cut before any ``sensor_gyro`` message is refused; so is one whose last message header is not a
ULog message's, :func:`_could_be_cut`: damaged bytes that claim more than the file holds, not a cut); one
that is not a ULog or has no
``sensor_gyro`` is refused; bytes pyulog skipped to find its next sync marker are a note. :func:`ulog_blocks` yields the
instance's messages in blocks, which :mod:`gyrolab.io.chunks` gathers: pyulog parses the whole file
into memory first (only these two topics are kept).
"""

from __future__ import annotations

import hashlib
import io
import os

import numpy as np

from .._lazy import MissingExtra, lazy_import
from ..errors import InputError
from .flight import block, captured_output, choose_instance, cut_note, seconds, time_source

pyulog = lazy_import("pyulog")

__all__ = ["ULOG_SUFFIXES", "GYRO_TOPIC", "ACCEL_TOPIC", "HashingReader", "ulog_blocks"]

#: Suffixes of PX4 ULog files, by format.
ULOG_SUFFIXES = {".ulg": "px4-ulog"}
#: The topics read.
GYRO_TOPIC, ACCEL_TOPIC = "sensor_gyro", "sensor_accel"


class HashingReader(io.RawIOBase):
    """A binary file read by a parser that may seek, hashed as the bytes it reads go by.

    Every byte of the file enters the hash once, in file order: a read past the bytes hashed so far
    adds its new part, a seek forward over bytes not yet read has them read with ``os.pread`` on the same
    descriptor, and :meth:`sha256` hashes whatever the parser left unread at the end. ``cut`` is True
    when a read got some but not all of the bytes it asked for (the file ended inside a record), and
    ``cut_at`` where that record starts [bytes] (pyulog reads a message's 3-byte header, then its body).
    """

    def __init__(self, raw):
        super().__init__()
        self.raw = raw
        self.digest = hashlib.sha256()
        self.hashed = 0  # bytes [0, hashed) are in the digest
        self.cut = False
        self.cut_at = None
        self._header = False  # the last read was a whole 3-byte message header

    def readable(self):
        return True

    def seekable(self):
        return True

    def read(self, n=-1):
        pos = self.raw.tell()
        data = self.raw.read(n)
        if n is not None and n > 0 and len(data) < n and (data or self._header):
            self.cut = True  # part of a record, or a header whose body is missing
            self.cut_at = pos if n == 3 else max(pos - 3, 0)
        self._header = n == 3 and len(data) == 3
        self._hash_to(pos)
        if pos + len(data) > self.hashed:
            self.digest.update(memoryview(data)[self.hashed - pos:])
            self.hashed = pos + len(data)
        return data

    def readinto(self, b):
        data = self.read(len(b))
        b[:len(data)] = data
        return len(data)

    def seek(self, offset, whence=0):
        return self.raw.seek(offset, whence)

    def tell(self):
        return self.raw.tell()

    def close(self):
        """Keeps the file open: :meth:`sha256` still reads it (the caller closes ``raw``)."""

    def _hash_to(self, pos):
        fd = self.raw.fileno()
        while self.hashed < pos:
            chunk = os.pread(fd, min(1 << 23, pos - self.hashed), self.hashed)
            if not chunk:
                break
            self.digest.update(chunk)
            self.hashed += len(chunk)

    def sha256(self):
        """The SHA-256 of the whole file (the bytes not read by the parser read here, through the same descriptor)."""
        self._hash_to(os.fstat(self.raw.fileno()).st_size)
        return self.digest.hexdigest()


def _parse(path):
    """pyulog's parse of `path` with only the two topics kept: (ULog, sha256, the lines pyulog printed, cut).

    `cut` is (where the message the file ends inside starts, the file's size) [bytes], or None.
    """
    with open(path, "rb") as raw:
        head = os.pread(raw.fileno(), len(_MAGIC), 0)
        if head != _MAGIC:
            raise InputError("is not a PX4 ULog (its first bytes are not the ULog header's 'ULog' 01 12 35)"
                             if head else "is empty",
                             "check that it is a .ulg file from a PX4 log", file=path)
        reader = HashingReader(raw)
        try:
            with captured_output() as printed:  # pyulog's print, this thread's only
                ulog = pyulog.ULog(reader, [GYRO_TOPIC, ACCEL_TOPIC])
        except Exception as exc:  # pyulog raises ULogException, struct.error, ValueError ... on a bad file
            if isinstance(exc, (MemoryError, KeyboardInterrupt, MissingExtra)):
                raise
            raise InputError(f"is not a readable PX4 ULog ({type(exc).__name__}: {exc})",
                             "check that it is a .ulg file from a PX4 log (its first bytes are 'ULog')",
                             file=path) from None
        cut = None
        if reader.cut:
            size = os.fstat(raw.fileno()).st_size
            head = os.pread(raw.fileno(), 3, reader.cut_at)
            if not _could_be_cut(head, ulog.message_formats):
                raise InputError(
                    f"is damaged at byte {reader.cut_at} of {size}: the message header there (type "
                    f"{head[2]:#04x}, {int.from_bytes(head[:2], 'little')} bytes) is not a ULog message's, so the "
                    "file is not merely cut short", "copy the log again from the vehicle", file=path)
            cut = (reader.cut_at, size)
        return ulog, reader.sha256(), printed, cut


#: The first bytes of every ULog file (its header's magic; the version byte and the start time follow).
_MAGIC = b"ULog\x01\x12\x35"
#: The ULog message types (the specification's), and the sizes of those of a fixed size [bytes].
_MESSAGE_TYPES = frozenset(b"BFIMPQARDLCSO")
_FIXED_SIZES = {ord("S"): 8, ord("O"): 2, ord("R"): 2}
#: The sizes of the ULog field types [bytes].
_FIELD_SIZES = {"int8_t": 1, "uint8_t": 1, "int16_t": 2, "uint16_t": 2, "int32_t": 4, "uint32_t": 4,
                "int64_t": 8, "uint64_t": 8, "float": 4, "double": 8, "bool": 1, "char": 1}


def _format_sizes(name, formats, seen=()):
    """The sizes [bytes] a message of format `name` is logged with: whole, and without its trailing padding."""
    fmt = formats.get(name)
    if fmt is None or name in seen:
        return None
    total = padding = 0
    for type_name, array_size, field in fmt.fields:
        one = _FIELD_SIZES.get(type_name)
        if one is None:
            nested = _format_sizes(type_name, formats, seen + (name,))
            if nested is None:
                return None
            one = nested[0]
        n = one * max(int(array_size), 1)
        total += n
        padding = n if field.startswith("_padding") else 0
    return total, total - padding


def _could_be_cut(head, formats):
    """Whether the 3-byte message header `head`, which claims more bytes than the file has left, is one a log
    cut short ends in: a ULog message type, and a size that type can have (a data message's is 2 plus a size
    of one of the formats defined), rather than damaged bytes whose size runs past the end by chance."""
    if len(head) < 3:
        return True  # the file ends inside the header itself
    size, mtype = int.from_bytes(head[:2], "little"), head[2]
    if mtype not in _MESSAGE_TYPES:
        return False
    if mtype in _FIXED_SIZES:
        return size == _FIXED_SIZES[mtype]
    if mtype == ord("D"):
        sizes = {2 + s for name in formats for s in (_format_sizes(name, formats) or ())}
        return size in sizes
    return True


def _stamps(data, field):
    return data[field] if field in data else data["timestamp"]


def ulog_blocks(log, path, chunk_samples, *, topic=None, sample_rate=None, time_column=None):
    """The chosen ``sensor_gyro`` instance's messages in blocks: (time [s] or None, gyro [deg/s],
    accel [m/s^2], temperature [degC] or None) per block.

    `log` (a :class:`gyrolab.io.chunks.ChunkedLog`) gets the instance (``topic``), what was read
    (``inferred``) and the file's SHA-256 (``sha``). `topic` names the instance (``multi_id``), needed
    when the log has several; `time_column` ``"stamp"`` (default) or ``"none"`` (then `sample_rate` [Hz]).

    Raises
    ------
    InputError
        Not a ULog, cut short before its first ``sensor_gyro`` message, no ``sensor_gyro``, several instances and none chosen, a NaN rate.
    OptionError
        A bad `topic` or `time_column`.
    """
    source = time_source(time_column, sample_rate, path, "a PX4 ULog")
    ulog, sha, printed, cut = _parse(path)
    gyros = {d.multi_id: d for d in ulog.data_list if d.name == GYRO_TOPIC}
    accels = {d.multi_id: d for d in ulog.data_list if d.name == ACCEL_TOPIC}
    if cut is not None and not gyros:
        raise InputError(f"ends inside a message at byte {cut[0]} of {cut[1]}, before any {GYRO_TOPIC} message "
                         "(the log was cut short)", "copy the log again from the vehicle", file=path)
    if not gyros:
        names = sorted(ulog.message_formats)
        shown = ", ".join(names[:8]) + (f", ... ({len(names)} in all)" if len(names) > 8 else "") if names else "none"
        raise InputError(f"has no {GYRO_TOPIC} messages (topics defined: {shown})",
                         "log the gyro (PX4's SDLOG_PROFILE with its thermal-calibration or "
                         "sensor-comparison bit logs sensor_gyro)", file=path)

    def describe(i):
        d = gyros[i].data
        dev = f"device_id {int(d['device_id'][0])}, " if "device_id" in d else ""
        return f"{dev}{d['timestamp'].size} messages"

    instance = choose_instance(sorted(gyros), topic, path, GYRO_TOPIC, describe)
    data = gyros[instance].data
    field = "timestamp_sample" if "timestamp_sample" in data else "timestamp"
    stamps = _stamps(data, field)
    notes = [] if cut is None else [cut_note(*cut)]
    if ulog.file_corruption:
        said = next((line.strip() for line in printed if line.strip()), None)
        notes.append("pyulog found corrupt bytes in the file and skipped them to its next sync marker"
                     + (f" ({said})" if said else ""))
    accel = {}
    acc = accels.get(instance)
    if acc is not None:
        a_stamps = _stamps(acc.data, field)
        dt = np.median(np.diff(stamps)) if stamps.size > 1 else 0
        if a_stamps.size == stamps.size and np.all(np.abs(a_stamps.astype(np.int64) - stamps.astype(np.int64))
                                                   <= dt / 2):
            accel = {a: acc.data[a] for a in "xyz"}
        else:
            notes.append(f"{ACCEL_TOPIC} instance {instance} is not sampled with {GYRO_TOPIC}'s messages "
                         f"({a_stamps.size} vs {stamps.size} messages, or stamps apart): the accelerometer was "
                         "left out")
    temperature = data.get("temperature")
    if temperature is None:
        notes.append(f"{GYRO_TOPIC} has no temperature field: the log has no temperature")
    elif not np.isfinite(temperature).any():
        notes.append(f"{GYRO_TOPIC}'s temperature is NaN in every message (the driver reports none): the log "
                     "has no temperature")
        temperature = None
    log.topic = f"{GYRO_TOPIC}:{instance}"
    log.inferred.update({
        "format": "px4-ulog", "notes": notes, "topic": GYRO_TOPIC, "multi_id": instance,
        "device_id": int(data["device_id"][0]) if "device_id" in data else None,
        "messages": int(stamps.size),
        "gyro_columns": [f"{GYRO_TOPIC}.{a}" for a in "xyz"], "gyro_unit": "rad/s",
        "accel_columns": [f"{ACCEL_TOPIC}.{a}" for a in "xyz"] if accel else [], "accel_unit": "m/s^2",
        "temperature_column": None if temperature is None else f"{GYRO_TOPIC}.temperature",
        "time_source": f"{GYRO_TOPIC}.{field} [us]" if source == "stamp" else "stated sample rate",
    })
    first = stamps[0] if stamps.size else 0
    for start in range(0, stamps.size, chunk_samples):
        part = slice(start, start + chunk_samples)
        gyro, acc_block, temp = block(start, {a: data[a][part] for a in "xyz"}, {a: v[part] for a, v in accel.items()},
                                      None if temperature is None else temperature[part], path, GYRO_TOPIC)
        yield (seconds(stamps[part], first) if source == "stamp" else None), gyro, acc_block, temp
    log.sha = sha

"""ArduPilot DataFlash logs (``.bin``): the ``IMU`` messages, with their accelerations and die temperature.

Indexed with ArduPilot's own parser, ``pymavlink``'s ``DFReader_binary`` (``pip install
'gyrolab[flight]'``; a deferred import, :mod:`gyrolab._lazy`), which reads the file's ``FMT`` messages
and finds every message's offset; the ``IMU`` messages' fields are then taken from the file's bytes
in blocks, by the layout its ``FMT`` message states (``TimeUS`` [us], ``I`` the IMU's instance,
``GyrX``/``GyrY``/``GyrZ`` [rad/s] -> gyro rates [deg/s], ``AccX``/``AccY``/``AccZ`` [m/s^2], ``T``
[degC]). A log with several IMUs is read one instance at a time, the one ``topic`` names
(:func:`gyrolab.io.flight.choose_instance`).

pymavlink maps the file once (after its first three bytes are checked); :attr:`gyrolab.io.ImuLog.sha256`
is the SHA-256 of that mapping (``sha256sum``'s). A file that ends inside a message (a log cut short:
the vehicle lost power while logging) is read up to its last whole message, with a note saying how
many bytes were dropped from which offset; one that is not a DataFlash log (it starts with the ``FMT``
message's header ``A3 95 80``) and one without ``IMU`` messages are refused.

Damaged bytes inside a log are pymavlink's to skip: its indexer (compiled code) writes a line to the
process's standard error for each byte that does not start a message, and stops at a message of a
type no ``FMT`` message defines. Those lines are caught while it indexes
(:func:`gyrolab.io.flight.captured_output`, at the file descriptors) and said as one note of the read
(:func:`damage_note`: the bytes skipped and where, or where it stopped and how much was not read);
nothing of it reaches gyrolab's output.
"""

from __future__ import annotations

import hashlib
import re
import struct

import numpy as np

from .._lazy import MissingExtra, lazy_import
from ..errors import InputError
from .flight import block, captured_output, choose_instance, cut_note, seconds, time_source

DFReader = lazy_import("pymavlink.DFReader")

__all__ = ["DATAFLASH_SUFFIXES", "IMU_MESSAGE", "damage_note", "dataflash_blocks"]

#: Suffixes of ArduPilot DataFlash logs, by format.
DATAFLASH_SUFFIXES = {".bin": "ardupilot-dataflash"}
#: The message read.
IMU_MESSAGE = "IMU"
#: The header every DataFlash message starts with, and the FMT message's type (the file's first message).
_HEAD, _FMT_TYPE = b"\xa3\x95", 0x80
#: DataFlash format characters read as plain numbers, as numpy types (little-endian, as the logs are).
_PLAIN = {"b": "i1", "B": "u1", "h": "<i2", "H": "<u2", "i": "<i4", "I": "<u4", "f": "<f4", "d": "<f8",
          "q": "<i8", "Q": "<u8"}
_GYRO, _ACCEL = ("GyrX", "GyrY", "GyrZ"), ("AccX", "AccY", "AccZ")
#: The lines pymavlink's indexer writes about damaged bytes: its compiled one ("0x%02x%02x", to C's
#: stderr) and its Python one ("0x%02x 0x%02x"): one per byte skipped; a type no FMT defines, where it stops.
_BAD_HEADER = re.compile(r"bad header 0x[0-9a-f]{2} ?(?:0x)?[0-9a-f]{2} at (\d+)")
_UNKNOWN_TYPE = re.compile(r"unknown msg type 0x([0-9a-f]{2}) \(\d+\) at (\d+)")
#: What its message reader prints when it skips bytes (while the reader is made: the FMT messages, the clock).
_SKIPPED = re.compile(r"Skipped (\d+) bad bytes in log at offset (\d+), .*")
_INDEXER_LINES = re.compile(f"{_BAD_HEADER.pattern}|{_UNKNOWN_TYPE.pattern}")


def _open(path):
    """pymavlink's reader of `path` (open: close it) and the lines it printed (:func:`damage_note`).

    The file's first three bytes are read before pymavlink maps it: its indexer writes a line for every
    byte that is not a message, so a file that is not a DataFlash log never reaches it.
    """
    with open(path, "rb") as f:
        head = f.read(3)
    if head != _HEAD + bytes([_FMT_TYPE]):
        raise InputError("is not an ArduPilot DataFlash log (it does not start with an FMT message, bytes A3 95 80)"
                         if head else "is empty",
                         "check that it is a .bin log from an ArduPilot vehicle's SD card (a .log is its text "
                         "form, which gyrolab does not read: give the .bin)", file=path)
    try:
        with captured_output(_INDEXER_LINES) as printed:
            reader = DFReader.DFReader_binary(str(path))
    except Exception as exc:  # pymavlink raises ValueError (an empty file's mmap), struct.error, ... on a bad file
        if isinstance(exc, (MemoryError, KeyboardInterrupt, MissingExtra)):
            raise
        raise InputError(f"is not a readable ArduPilot DataFlash log ({type(exc).__name__}: {exc})",
                         "check that it is a .bin log from an ArduPilot vehicle's SD card", file=path) from None
    return reader, printed


def damage_note(printed, size):
    """The note of what pymavlink skipped or left unread while indexing a file of `size` bytes, or None.

    Parameters
    ----------
    printed : list of str
        The lines pymavlink printed (:func:`gyrolab.io.flight.captured_output`).
    size : int
        The file's size. [bytes]

    Returns
    -------
    str or None
        One sentence: the bytes skipped (one ``bad header`` line each), in how many stretches and from
        which byte; where the indexer stopped (``unknown msg type``) and the bytes after it not read;
        any other line quoted. None when it printed nothing.
    """
    bad = sorted({int(m.group(1)) for m in map(_BAD_HEADER.fullmatch, printed) if m})
    stops = [m for m in map(_UNKNOWN_TYPE.fullmatch, printed) if m]
    skipped = [m for m in map(_SKIPPED.fullmatch, printed) if m]
    other = [line for line in printed if line.strip()
             and not any(p.fullmatch(line) for p in (_BAD_HEADER, _UNKNOWN_TYPE, _SKIPPED))]
    said = []
    if bad:
        stretches = 1 + sum(1 for a, b in zip(bad, bad[1:]) if b != a + 1)
        said.append(f"skipped {len(bad)} byte(s) that start no message, in {stretches} stretch(es) from byte "
                    f"{bad[0]} of {size} (damaged bytes: any message they held is lost)")
    elif skipped and not stops:  # the message reader's own count, when the indexer said nothing
        total = sum(int(m.group(1)) for m in skipped)
        said.append(f"skipped {total} byte(s) that start no message, from byte {int(skipped[0].group(2))} of "
                    f"{size} (damaged bytes: any message they held is lost)")
    if stops:
        at = int(stops[0].group(2))
        said.append(f"stopped at byte {at} of {size}, a message of type 0x{stops[0].group(1)} that no FMT message "
                    f"defines (damaged bytes): the last {size - at} bytes were not read")
    if other:
        said.append(f"printed {other[0].strip()!r}" + (f" and {len(other) - 1} more line(s)" if len(other) > 1
                                                        else ""))
    return f"pymavlink {'; '.join(said)}" if said else None


def _layout(reader, path):
    """The IMU message's type, length [bytes] and numpy record type of the fields read (those it has)."""
    if IMU_MESSAGE not in reader.name_to_id:
        raise InputError(f"has no {IMU_MESSAGE} messages (messages: {', '.join(sorted(reader.name_to_id))})",
                         "log the IMU (ArduPilot's LOG_BITMASK with IMU set)", file=path)
    fmt = reader.formats[reader.name_to_id[IMU_MESSAGE]]
    wanted = ("TimeUS", "I") + _GYRO + _ACCEL + ("T",)
    names, types, offsets, at = [], [], [], 0
    for column, char in zip(fmt.columns, fmt.format):
        if column in wanted:
            if char not in _PLAIN:
                raise InputError(f"{IMU_MESSAGE}'s field {column} has the format {char!r}, not a plain number",
                                 "convert the log with mavlogdump.py to CSV and read that", file=path)
            names.append(column)
            types.append(_PLAIN[char])
            offsets.append(at)
        at += struct.calcsize("<" + DFReader.FORMAT_TO_STRUCT[char][0])
    missing = [c for c in ("TimeUS",) + _GYRO if c not in names]
    if missing:
        raise InputError(f"{IMU_MESSAGE} has no field {', '.join(missing)} (fields: {', '.join(fmt.columns)})",
                         "give a log whose IMU message has TimeUS and GyrX/GyrY/GyrZ", file=path)
    return fmt.type, fmt.len, np.dtype({"names": names, "formats": types, "offsets": offsets,
                                        "itemsize": fmt.len - 3})


def _records(raw, offsets, length, dtype):
    """The messages at `offsets` (their headers' positions) as records of `dtype`."""
    rows = raw[np.asarray(offsets, dtype=np.int64)[:, None] + 3 + np.arange(length - 3)]
    return rows.view(dtype).ravel()


def _cut(reader):
    """Where the file's last message starts when it is not whole (the log was cut short) [bytes], else None.

    A message cut inside its body, or inside its header (the file's last bytes ``A3``, ``A3 95`` or
    ``A3 95 <type>``); other bytes after the last message (a block-based log's unused page) are not a cut.
    """
    last = [(reader.offsets[t][-1], reader.formats[t].len)
            for t in reader.formats if t < len(reader.offsets) and reader.offsets[t]]
    start, length = max(last, default=(0, 0))
    end = start + length
    if end > reader.data_len:
        return start
    rest = bytes(reader.data_map[end:end + 4])
    return end if 0 < len(rest) <= 3 and rest[:2] == _HEAD[:len(rest)] else None


def dataflash_blocks(log, path, chunk_samples, *, topic=None, sample_rate=None, time_column=None):
    """The chosen IMU instance's messages in blocks: (time [s] or None, gyro [deg/s], accel [m/s^2],
    temperature [degC] or None) per block.

    `log` (a :class:`gyrolab.io.chunks.ChunkedLog`) gets the instance (``topic``), what was read
    (``inferred``) and the file's SHA-256 (``sha``). `topic` names the instance (field ``I``), needed
    when the log has several; `time_column` ``"stamp"`` (default) or ``"none"`` (then `sample_rate` [Hz]).

    Raises
    ------
    InputError
        Not a DataFlash log, cut short before its first IMU message, no IMU messages, several instances and none chosen, a NaN rate.
    OptionError
        A bad `topic` or `time_column`.
    """
    source = time_source(time_column, sample_rate, path, "an ArduPilot DataFlash log")
    reader, printed = _open(path)
    raw = None
    try:
        cut = _cut(reader)
        if cut is not None and IMU_MESSAGE not in reader.name_to_id:
            raise InputError(f"ends inside a message at byte {cut} of {reader.data_len}, before any {IMU_MESSAGE} "
                             "message (the log was cut short)", "copy the log again from the vehicle", file=path)
        mtype, length, dtype = _layout(reader, path)
        raw = np.frombuffer(reader.data_map, dtype=np.uint8)
        offsets = np.asarray(reader.offsets[mtype], dtype=np.int64)
        if cut is not None:
            offsets = offsets[offsets < cut]  # the whole messages, up to the one the file ends inside
        if "I" in dtype.names:
            ids = raw[offsets + 3 + dtype.fields["I"][1]].astype(np.int64)
        else:
            ids = np.zeros(offsets.size, dtype=np.int64)
        instances = sorted(int(i) for i in np.unique(ids))
        if not instances and cut is not None:
            raise InputError(f"ends inside a message at byte {cut} of {reader.data_len}, before any whole "
                             f"{IMU_MESSAGE} message (the log was cut short)", "copy the log again from the vehicle",
                             file=path)
        if not instances:
            raise InputError(f"has an {IMU_MESSAGE} format but no {IMU_MESSAGE} messages",
                             "log the IMU (ArduPilot's LOG_BITMASK with IMU set)", file=path)
        counts = {i: int(np.count_nonzero(ids == i)) for i in instances}
        instance = choose_instance(instances, topic, path, IMU_MESSAGE, lambda i: f"{counts[i]} messages")
        offsets = offsets[ids == instance]
        del ids
        has_accel = all(c in dtype.names for c in _ACCEL)
        has_temp = "T" in dtype.names
        notes = [] if cut is None else [cut_note(cut, reader.data_len)]
        damage = damage_note(printed, reader.data_len)
        if damage is not None:
            notes.append(damage)
        if not has_accel:
            notes.append(f"{IMU_MESSAGE} has no AccX/AccY/AccZ: the accelerometer was left out")
        if not has_temp:
            notes.append(f"{IMU_MESSAGE} has no field T: the log has no temperature")
        older = [name for name in ("IMU2", "IMU3") if name in reader.name_to_id]
        if older:
            notes.append(f"{' and '.join(older)} messages (an older firmware's further IMUs) were not read: only "
                         f"{IMU_MESSAGE}")
        log.topic = f"{IMU_MESSAGE}:{instance}"
        log.inferred.update({
            "format": "ardupilot-dataflash", "notes": notes, "topic": IMU_MESSAGE, "instance": instance,
            "messages": int(offsets.size),
            "gyro_columns": [f"{IMU_MESSAGE}.{c}" for c in _GYRO], "gyro_unit": "rad/s",
            "accel_columns": [f"{IMU_MESSAGE}.{c}" for c in _ACCEL] if has_accel else [], "accel_unit": "m/s^2",
            "temperature_column": f"{IMU_MESSAGE}.T" if has_temp else None,
            "time_source": f"{IMU_MESSAGE}.TimeUS [us]" if source == "stamp" else "stated sample rate",
        })
        first = None
        for start in range(0, offsets.size, chunk_samples):
            rec = _records(raw, offsets[start:start + chunk_samples], length, dtype)
            if first is None:
                first = rec["TimeUS"][0]
            gyro, accel, temp = block(start, {a: rec[c] for a, c in zip("xyz", _GYRO)},
                                      {a: rec[c] for a, c in zip("xyz", _ACCEL)} if has_accel else {},
                                      rec["T"] if has_temp else None, path, IMU_MESSAGE)
            time = seconds(rec["TimeUS"], first) if source == "stamp" else None
            del rec
            yield time, gyro, accel, temp
        log.sha = hashlib.sha256(reader.data_map).hexdigest()
    finally:
        del raw  # the mapping's buffer released before it closes
        reader.close()

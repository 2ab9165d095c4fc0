"""What the flight-log readers share (:mod:`gyrolab.io.ulog`, :mod:`gyrolab.io.dataflash`).

A flight controller logs each of its IMUs as an instance of one message (PX4's ``sensor_gyro``
``multi_id``, ArduPilot's ``IMU`` field ``I``), with integer time stamps [us], rates [rad/s],
accelerations [m/s^2] and the die temperature [degC]. Both readers choose the instance the same way
(:func:`choose_instance`: the log's only one, or the one ``topic`` names), turn the stamps into time
since the first sample (:func:`seconds`) and a block of messages into gyrolab's units
(:func:`block`), which :mod:`gyrolab.io.chunks` numbers and gathers. A log that ends inside a message
(the vehicle lost power while logging, the most common damage of a flight log) is read up to its last
whole message, and :func:`cut_note` says what was dropped.

Both readers' libraries print what they skip on damaged input (pyulog with Python's ``print``,
pymavlink's compiled indexer straight to the process's standard error). gyrolab's standard output is
its summary table (often piped) and its standard error one line per refusal, so :func:`captured_output`
keeps what a library prints off both while it reads, and the reader turns it into one note.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import sys
import tempfile
import threading

import numpy as np

from ..errors import InputError, OptionError
from .options import choice_option

__all__ = ["FLIGHT_TIME_SOURCES", "block", "captured_output", "choose_instance", "cut_note", "seconds",
           "time_source"]

#: The time sources a flight log's reader takes (``time_column``): the message's stamp, or none.
FLIGHT_TIME_SOURCES = ("stamp", "none")


def time_source(time_column, sample_rate, path, what):
    """The checked `time_column` of a flight log: ``"stamp"`` (default) or ``"none"`` (needs `sample_rate`)."""
    source = "stamp" if time_column is None else str(time_column).lower()
    choice_option(source, FLIGHT_TIME_SOURCES, "time_column", f" for {what}")
    if source == "none" and sample_rate is None:
        raise OptionError("sample_rate", f"{path}: {{@time_column=none}} needs {{@sample_rate}} in Hz")
    return source


def choose_instance(instances, topic, path, what, describe):
    """The instance to read: the log's only one, or the one `topic` names (its number).

    Parameters
    ----------
    instances : sequence of int
        The instances the log holds, sorted.
    topic : str or int or None
        The caller's choice (``topic``), None when not given.
    path : Path
    what : str
        The message's name (``"sensor_gyro"``, ``"IMU"``), for the messages.
    describe : callable
        Instance -> a few words about it (its message count, device id).

    Raises
    ------
    InputError
        The log holds no instance, several and `topic` is None, or not the one named.
    OptionError
        `topic` is not an instance number.
    """
    listing = "; ".join(f"{i}: {describe(i)}" for i in instances)
    if topic is None:
        if len(instances) > 1:
            raise InputError(f"has {len(instances)} {what} instances ({listing})",
                             "choose one with {@topic} (its number)", file=path)
        return instances[0]
    try:
        chosen = int(str(topic).strip())
    except ValueError:
        raise OptionError("topic", f"{path}: {{@topic}} of a flight log is the number of one of its {what} "
                                   f"instances ({listing}), not {topic!r}") from None
    if chosen not in instances:
        raise InputError(f"has no {what} instance {chosen} ({listing})", "choose one of these with {@topic}",
                         file=path)
    return chosen


def seconds(stamps, first):
    """Time since the log's first stamp `first` [us]: integer stamps differenced exactly, then in s. [s]"""
    return (np.asarray(stamps).astype(np.int64) - np.int64(first)).astype(np.float64) * 1e-6


def block(start, rates, accel, temperature, path, what):
    """One block in gyrolab's units: (gyro [deg/s], accel [m/s^2], temperature [degC] or None).

    `rates` and `accel` map an axis to its values [rad/s], [m/s^2] (`accel` may be empty), `temperature`
    the die temperature or None; a NaN or infinite rate or acceleration is refused, naming its message
    (`start` is the block's first message's index among the instance's messages).
    """
    out = {}
    for kind, columns in (("rate", rates), ("acceleration", accel)):
        for axis, v in columns.items():
            v = np.asarray(v, dtype=np.float64)
            bad = ~np.isfinite(v)
            if bad.any():
                raise InputError(f"{what} message {start + int(np.argmax(bad))} has a NaN or infinite {kind} "
                                 f"({axis})", "remove that message (gyrolab never interpolates silently)",
                                 file=path)
            out[(kind, axis)] = v
    gyro = {axis: np.degrees(out[("rate", axis)]) for axis in rates}
    acc = {axis: out[("acceleration", axis)] for axis in accel}
    temp = None if temperature is None else np.asarray(temperature, dtype=np.float64)
    return gyro, acc, temp


def cut_note(start, size):
    """The note of a flight log read up to `start` [bytes], where the message its file (`size` bytes) ends inside begins."""
    return (f"the file ends inside a message (the log was cut short, e.g. the vehicle lost power): read up to its "
            f"last whole message; the last {size - start} bytes, from byte {start} of {size}, were dropped")


#: Held while the process's file descriptors 1 and 2 point at a capture's files: a second capture that
#: saved the first one's files as "the terminal" would leave them there.
_DESCRIPTORS = threading.Lock()


class _ThreadStream:
    """``sys.stdout`` or ``sys.stderr`` during a capture: what `thread` writes goes to `sink`, what any other
    thread writes to the stream it stands in for (`under`), as before; after the capture (``open`` False) all of it."""

    def __init__(self, under, thread, sink):
        self.under, self.thread, self.sink, self.open = under, thread, sink, True

    def _mine(self):
        return self.open and threading.get_ident() == self.thread

    def write(self, text):
        if not self._mine():
            return self.under.write(text)
        self.sink.append(text)
        return len(text)

    def writelines(self, lines):
        for line in lines:
            self.write(line)

    def flush(self):
        if not self._mine():
            self.under.flush()

    def __getattr__(self, name):
        return getattr(self.under, name)


def _live(stream):
    """`stream`, or the stream under it if it is a capture that has ended (one ended out of turn)."""
    while isinstance(stream, _ThreadStream) and not stream.open:
        stream = stream.under
    return stream


def _flush_all():
    """Python's standard streams and the C library's output buffers written to their descriptors."""
    for stream in (sys.stdout, sys.stderr, sys.__stdout__, sys.__stderr__):
        with contextlib.suppress(Exception):  # closed, detached, or no stream at all
            stream.flush()
    with contextlib.suppress(Exception):  # no C library to ask (not a POSIX system): nothing buffered there
        import ctypes

        ctypes.CDLL(None).fflush(None)  # every C stream: a compiled library's printf to a pipe is buffered


@contextlib.contextmanager
def captured_output(compiled=None):
    """Keep what a reader library prints while the block runs off gyrolab's standard output and error.

    Yields a list, which holds the lines the library printed once the block ends.

    - Python's ``sys.stdout`` and ``sys.stderr`` are replaced by streams that take this thread's writes
      (the library runs in the thread that reads) and pass every other thread's on, so a thread
      printing meanwhile (a progress line, a notebook cell's output) is not caught. No lock: two
      captures in two threads each take their own thread's writes.
    - With `compiled` (a pattern of the lines a library's compiled code writes straight to the file
      descriptors), descriptors 1 and 2 are pointed at temporary files too, since only that catches
      such writes. That is process-wide, so the captures that do it take turns (a lock), and what
      lands there that `compiled` does not match (another thread's output meanwhile) is written back
      to its descriptor when the block ends: delayed, never lost. A descriptor that is not open is left;
      a process that ends while the block runs (an interrupt said by the main thread) gets its
      descriptors back at its exit, with what was written meanwhile.

    Parameters
    ----------
    compiled : re.Pattern, optional
        Whole lines (without their newline) that the library's compiled code writes to descriptor 1 or 2.
    """
    lines, texts = [], []
    thread = threading.get_ident()
    streams = {}
    for name in ("stdout", "stderr"):
        if getattr(sys, name) is not None:  # None (no console): print() writes nothing, and so it stays
            streams[name] = _ThreadStream(getattr(sys, name), thread, texts)
            setattr(sys, name, streams[name])
    try:
        if compiled is None:
            yield lines
        else:
            with _DESCRIPTORS, _descriptors_captured(compiled, lines):
                yield lines
    finally:
        for name, stream in streams.items():
            stream.open = False
            if getattr(sys, name) is stream:
                setattr(sys, name, _live(stream.under))
        lines[:0] = "".join(texts).splitlines()


@contextlib.contextmanager
def _descriptors_captured(compiled, lines):
    """Descriptors 1 and 2 into temporary files while the block runs (:class:`_Spools`). Call with
    :data:`_DESCRIPTORS` held."""
    spools = _Spools(compiled, lines)
    atexit.register(spools.give_back)  # a process that ends mid-block (an interrupt): its last lines still said
    try:
        _flush_all()  # what was written before the block goes where it was going
        spools.take()
        yield
    finally:
        spools.give_back()
        atexit.unregister(spools.give_back)


class _Spools:
    """Descriptors 1 and 2 pointed at temporary files, and given back once: the lines `compiled` matches
    added to `lines`, the rest written to the descriptor it was written to, byte for byte."""

    def __init__(self, compiled, lines):
        self.compiled, self.lines, self.saved, self.lock = compiled, lines, [], threading.Lock()

    def take(self):
        for fd in (1, 2):
            spool = tempfile.TemporaryFile()
            try:
                original = os.dup(fd)
            except OSError:
                spool.close()
                continue  # not open: nothing can be written to it
            self.saved.append((fd, original, spool))
            os.dup2(spool.fileno(), fd)

    def give_back(self):
        _flush_all()
        with self.lock:  # the reading thread's end and the process's end may both ask
            saved, self.saved = self.saved, []
        for fd, original, spool in saved:
            os.dup2(original, fd)
            os.close(original)
            with spool:
                spool.seek(0)
                text = spool.read()
            rest = bytearray()
            for raw in text.splitlines(keepends=True):
                line = raw.rstrip(b"\r\n").decode("utf-8", "replace")
                if self.compiled.fullmatch(line):
                    self.lines.append(line)
                else:
                    rest += raw
            while rest:
                del rest[:os.write(fd, rest)]

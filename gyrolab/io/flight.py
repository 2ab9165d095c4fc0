"""What the flight-log readers share (:mod:`gyrolab.io.ulog`, :mod:`gyrolab.io.dataflash`).

A flight controller logs each of its IMUs as an instance of one message (PX4's ``sensor_gyro``
``multi_id``, ArduPilot's ``IMU`` field ``I``), with integer time stamps [us], rates [rad/s],
accelerations [m/s^2] and the die temperature [degC]. Both readers choose the instance the same way
(:func:`choose_instance`: the log's only one, or the one ``topic`` names), turn the stamps into time
since the first sample (:func:`seconds`) and a block of messages into gyrolab's units
(:func:`block`), which :mod:`gyrolab.io.chunks` numbers and gathers. A log that ends inside a message
(the vehicle lost power while logging, the most common damage of a flight log) is read up to its last
whole message, and :func:`cut_note` says what was dropped.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError, OptionError
from .options import choice_option

__all__ = ["FLIGHT_TIME_SOURCES", "block", "choose_instance", "cut_note", "seconds", "time_source"]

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

"""What a caller says about a log, checked once: the units a reader accepts and their spellings, and the
options of :func:`gyrolab.io.read_imu_log` for the log's format.

Two steps, one set of rules: :func:`option_values` checks what no log could take (an unknown unit, a
rate that is not a positive number, four gyro columns, a negative ``skip_rows``), apart from any log, so
that a fleet (:func:`gyrolab.fleet.run_fleet`) says it once before any log runs, in the words a single
log's read says it; :func:`reader_options` takes those values and checks what depends on the log's
format. A bad option raises :class:`gyrolab.errors.OptionError`, whose message names the library's
parameter (``skip_rows``), so that the command line can say its own flag instead.
"""

from __future__ import annotations

import math

from .._validate import choice, positive
from ..errors import GyrolabError, OptionError
from ..units import STANDARD_GRAVITY

__all__ = [
    "GYRO_UNITS",
    "ACCEL_UNITS",
    "TIME_UNITS",
    "canonical_unit",
    "unit_option",
    "positive_option",
    "choice_option",
    "READ_OPTIONS",
    "column_list_option",
    "skip_rows_option",
    "DELIMITERS",
    "delimiter_option",
    "option_values",
    "reader_options",
]

#: Gyro input units and their factor to deg/s (``counts`` needs a sensitivity).
GYRO_UNITS = {"deg/s": 1.0, "rad/s": 180.0 / math.pi, "counts": None}
#: Accelerometer input units and their factor to m/s^2 (``counts`` needs a sensitivity [LSB/g]).
ACCEL_UNITS = {"m/s^2": 1.0, "g": STANDARD_GRAVITY, "counts": None}
#: Time units and their factor to s.
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}

_UNIT_ALIASES = {
    "deg/s": {"deg/s", "degs^-1", "deg/sec", "dps", "degree/s", "degrees/s", "degps", "deg.s^-1", "°/s"},
    "rad/s": {"rad/s", "rads^-1", "rad/sec", "radps", "rad.s^-1"},
    "counts": {"counts", "count", "lsb", "raw", "adc", "digits"},
    "m/s^2": {"m/s^2", "m/s2", "ms^-2", "m/s/s", "mps2", "m.s^-2", "m/s²", "m/sec^2"},
    "g": {"g", "gee", "g0"},
    "s": {"s", "sec", "secs", "second", "seconds"},
    "ms": {"ms", "msec", "millisecond", "milliseconds"},
    "us": {"us", "µs", "μs", "usec", "microsecond", "microseconds"},
    "ns": {"ns", "nsec", "nanosecond", "nanoseconds"},
}

#: The options of :func:`gyrolab.io.read_imu_log` that say how to read a log (those :func:`reader_options` takes).
READ_OPTIONS = ("columns", "units", "sensitivity", "sample_rate", "time_column", "time_unit", "topic",
                "accel_columns", "accel_units", "accel_sensitivity", "skip_rows", "delimiter",
                "temperature_column")
#: Most columns of one sensor (its three axes).
_MOST_COLUMNS = 3

#: The options that only a table's reader takes (a ROS bag or a raw log fixes its columns and units).
_TABLE_ONLY = ("columns", "units", "sensitivity", "time_unit", "accel_columns", "accel_units",
               "accel_sensitivity", "skip_rows", "delimiter")


def canonical_unit(text, kinds):
    """Map a unit spelling to its canonical name among `kinds`, or None.

    Parameters
    ----------
    text : str
        A unit as written in a header or an option (``"deg/s"``, ``"dps"``, ``"°/s"``, ...).
    kinds : iterable of str
        The canonical units to consider (keys of the alias table).

    Returns
    -------
    str or None
    """
    key = text.strip().lower().replace(" ", "").replace("°", "deg").replace("²", "^2").replace("**", "^")
    for kind in kinds:
        if key in _UNIT_ALIASES[kind] or key == kind:
            return kind
    return None


def unit_option(value, allowed, option):
    """The canonical name of a unit given as an option.

    Parameters
    ----------
    value : str
        The unit as the user spelt it (``"deg/s"``, ``"dps"``, ``"rad/s"``, ...).
    allowed : tuple of str
        The canonical units accepted.
    option : str
        The parameter that gave it (``"units"``, ``"accel_units"``, ``"time_unit"``), named by the error.

    Returns
    -------
    str
        One of `allowed`.

    Raises
    ------
    OptionError
        If `value` is no spelling of an allowed unit.
    """
    canon = canonical_unit(str(value), allowed)
    if canon is None:
        raise OptionError(option, f"unknown unit {value!r} for {{@{option}}}; choose one of {', '.join(allowed)}")
    return canon


def positive_option(value, parameter, unit):
    """`value` as a positive finite float, or an OptionError naming `parameter`.

    The rule and its words are :func:`gyrolab._validate.positive`'s, given the
    parameter as ``{@parameter}`` (:func:`gyrolab.errors.render_parameters`).
    """
    try:
        return positive(value, f"{{@{parameter}}}", unit)
    except GyrolabError as exc:
        raise OptionError(parameter, str(exc)) from None


def choice_option(value, allowed, parameter, what=""):
    """`value` if it is one of `allowed`, else an OptionError naming `parameter` (:func:`gyrolab._validate.choice`).

    `what` follows the parameter in the message (``"unknown time_column for a ROS bag 'x'"``).
    """
    try:
        return choice(value, allowed, f"{{@{parameter}}}{what}")
    except GyrolabError as exc:
        raise OptionError(parameter, str(exc)) from None


def column_list_option(value, parameter, what):
    """The columns `value` names (header names or 1-based numbers), as a list, or an OptionError naming `parameter`.

    Parameters
    ----------
    value : str or sequence
        Comma-separated (``"gx,gy,gz"``, ``"2,3,4"``) or a sequence of names or numbers.
    parameter : str
        ``"columns"`` or ``"accel_columns"`` (whose ``"none"`` skips the accelerometer: kept as ``["none"]``).
    what : str
        The sensor, for the message (``"gyro"``, ``"accelerometer"``).

    Returns
    -------
    list
        1 to 3 columns, each named once (as spelt: whether two names are one column is the header's to say).

    Raises
    ------
    OptionError
        None or more than three columns, or one named twice.
    """
    cols = [c.strip() for c in value.split(",") if c.strip()] if isinstance(value, str) else list(value)
    if parameter == "accel_columns" and [str(c).lower() for c in cols] == ["none"]:
        return cols
    if not 1 <= len(cols) <= _MOST_COLUMNS:
        raise OptionError(parameter, f"{{@{parameter}}} takes 1 to {_MOST_COLUMNS} {what} columns, got {len(cols)}: "
                                     f"{value!r}; name one per axis, separated by commas")
    spelt = [str(c).strip() for c in cols]
    twice = next((c for k, c in enumerate(spelt) if c in spelt[:k]), None)
    if twice is not None:
        raise OptionError(parameter, f"{{@{parameter}}} names the same column twice ({twice!r} in {value!r}); "
                                     "name each column once")
    return cols


def skip_rows_option(value):
    """`value` as the lines to skip before a table's header, or an OptionError naming ``skip_rows``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise OptionError("skip_rows", f"{{@skip_rows}} must be a whole number >= 0, got {value!r}")
    return value


#: Field delimiters of a text table, by the character, with the name :attr:`gyrolab.io.ImuLog.inferred` gives each.
DELIMITERS = {",": ",", "\t": "tab", ";": ";", "|": "|", " ": "whitespace"}
_DELIMITER_NAMES = {"tab": "\t", "whitespace": " ", "space": " "}


def delimiter_option(delimiter):
    """The delimiter character a ``delimiter`` option names (``","``, ``"tab"``, ``";"``, ``"|"``, ``"whitespace"``).

    Raises
    ------
    OptionError
        For any other.
    """
    delim = _DELIMITER_NAMES.get(delimiter, delimiter)
    if delim not in DELIMITERS:
        raise OptionError(
            "delimiter", f"unknown {{@delimiter}} {delimiter!r}; choose one of ',', 'tab', ';', '|', 'whitespace'"
        )
    return delim


def option_values(**given):
    """The reading options checked apart from any log: what no log could take is refused.

    The first step of :func:`reader_options`, and all a fleet checks before any log runs
    (:func:`gyrolab.fleet.run_fleet`), so that a bad value is said in the same words whether one log
    or a fleet is read; what depends on the log (its columns, its format) is :func:`reader_options`'s
    and the reader's.

    Parameters
    ----------
    **given
        Options of :func:`gyrolab.io.read_imu_log` (:data:`READ_OPTIONS`); those left out are None.

    Returns
    -------
    dict
        Every one of :data:`READ_OPTIONS`: units canonical, sensitivities and rate positive floats,
        column lists as lists, the others as given.

    Raises
    ------
    OptionError
        An option that is not a reading option, an unknown unit, a rate or sensitivity that is not a
        positive finite number, a column list of no or more than three columns or naming one twice, a
        ``skip_rows`` that is not a whole number >= 0, an unknown ``delimiter``.
    """
    unknown = [k for k in given if k not in READ_OPTIONS]
    if unknown:
        raise OptionError(unknown[0], f"{{@{unknown[0]}}} is not an option of reading a log; the options are "
                                      f"{', '.join(READ_OPTIONS)}")
    v = {k: given.get(k) for k in READ_OPTIONS}
    for name, unit in (("sample_rate", "Hz"), ("sensitivity", "LSB/(deg/s)"), ("accel_sensitivity", "LSB/g")):
        if v[name] is not None:
            v[name] = positive_option(v[name], name, unit)
    for name, units in (("units", GYRO_UNITS), ("accel_units", ACCEL_UNITS), ("time_unit", TIME_UNITS)):
        if v[name] is not None:
            v[name] = unit_option(v[name], tuple(units), name)
    for name, what in (("columns", "gyro"), ("accel_columns", "accelerometer")):
        if v[name] is not None:
            v[name] = column_list_option(v[name], name, what)
    if v["skip_rows"] is not None:
        v["skip_rows"] = skip_rows_option(v["skip_rows"])
    if v["delimiter"] is not None:
        delimiter_option(v["delimiter"])  # checked here, kept as given: the table reader takes its name
    return v


def reader_options(path, fmt, *, columns=None, units=None, sensitivity=None, sample_rate=None, time_column=None,
                   time_unit=None, topic=None, accel_columns=None, accel_units=None, accel_sensitivity=None,
                   skip_rows=None, delimiter=None, temperature_column=None):
    """The checked options the reader of `fmt` takes, from those of :func:`gyrolab.io.read_imu_log`.

    Parameters
    ----------
    path : Path
        The log (for the messages).
    fmt : str
        Its format (:func:`gyrolab.io.detect_format`).
    temperature_column : str or int, optional
        A table's temperature column (by header name or 1-based number), read with the rates in the
        same pass (:attr:`gyrolab.io.chunks.ImuChunk.temperature`); not read when omitted. Other
        formats bring their own temperature (a raw log, a flight log) or have none (a ROS bag).

    Returns
    -------
    dict
        Keyword arguments of the format's reader: units canonical, sensitivities and rate positive.

    Raises
    ------
    OptionError
        For a value no log could take (:func:`option_values`), or an option that does not apply to the format.
    """
    given = option_values(
        columns=columns, units=units, sensitivity=sensitivity, sample_rate=sample_rate, time_column=time_column,
        time_unit=time_unit, topic=topic, accel_columns=accel_columns, accel_units=accel_units,
        accel_sensitivity=accel_sensitivity, skip_rows=skip_rows, delimiter=delimiter,
        temperature_column=temperature_column)
    sample_rate = given["sample_rate"]
    table_only = {k: given[k] for k in _TABLE_ONLY}
    if temperature_column is not None and fmt not in ("csv", "parquet"):
        raise OptionError("temperature_column", f"{path}: {{@temperature_column}} names a column of a text table "
                                                f"or Parquet file; a {fmt} "
                                                + ("has no temperature (sensor_msgs/msg/Imu carries none)"
                                                   if fmt in ("ros1-bag", "ros2-bag", "mcap")
                                                   else "brings its own temperature: leave it out"))
    if fmt in ("ros1-bag", "ros2-bag", "mcap", "gyrolab-raw-log", "px4-ulog", "ardupilot-dataflash"):
        named = [k for k, v in table_only.items() if v is not None]
        if named:
            what = (
                "sensor_msgs/Imu fixes the fields and units (rad/s, m/s^2)"
                if fmt in ("ros1-bag", "ros2-bag", "mcap")
                else "the raw log's meta file fixes the columns and units" if fmt == "gyrolab-raw-log"
                else "the flight log's IMU message fixes the fields and units (rad/s, m/s^2)"
            )
            raise OptionError(
                named[0],
                f"{path}: option {', '.join('{@' + k + '}' for k in named)} does not apply to a {fmt}: {what}; "
                "leave it out",
            )
    elif topic is not None:
        raise OptionError("topic", f"{path}: {{@topic}} applies to ROS bags and MCAP files only, and to "
                                   "flight logs (their IMU's instance); leave it out")
    if fmt in ("csv", "parquet"):
        return {**table_only, "sample_rate": sample_rate, "time_column": time_column,
                "temperature_column": temperature_column}
    if fmt == "gyrolab-raw-log":
        return {"sample_rate": sample_rate, "time_column": time_column}
    return {"topic": topic, "sample_rate": sample_rate, "time_column": time_column}

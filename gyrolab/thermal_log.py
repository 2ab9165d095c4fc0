"""A log read with its temperature, for the thermal fit (:func:`read_thermal_log`).

:func:`gyrolab.io.read_imu_log` returns the die temperature of a gyrolab raw log and of a flight log
(PX4 ULog, ArduPilot DataFlash). A text table or a Parquet file names its temperature column
(``temperature_column``): it is an option of the table's one reader
(:func:`gyrolab.io.options.reader_options`, :func:`gyrolab.io.table.plan_table`), so the file is read
once and the temperature comes with the rates, through the same row checks: a bad cell in it is
reported with its file, line and column as any other. Its header may state its unit (``temp [degC]``,
``temperature (K)``, ``temp_degF``): kelvin and Fahrenheit are converted to degC, with a note. ROS bags
carry no temperature (``sensor_msgs/msg/Imu`` has none).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .io import ImuLog, read_imu_log

__all__ = ["ThermalLog", "read_thermal_log", "TABLE_FORMATS"]

#: The formats whose temperature is a named column.
TABLE_FORMATS = ("csv", "parquet")


@dataclass(frozen=True)
class ThermalLog:
    """A log and the temperature at each of its samples.

    Attributes
    ----------
    log : gyrolab.io.ImuLog
        The log (gyro [deg/s], time [s]).
    temperature : ndarray, shape (n,)
        Temperature at each sample. [degC]
    source : str
        Where the temperature came from: the column's name, ``"raw log"``, ``"ULog sensor_gyro"`` or
        ``"DataFlash IMU"``.
    """

    log: ImuLog
    temperature: np.ndarray
    source: str


def read_thermal_log(path, *, temperature_column=None, axes=None, **read_options):
    """Read a log with its temperature.

    Parameters
    ----------
    path : str or Path
        The log (any format :func:`gyrolab.io.read_imu_log` reads).
    temperature_column : str or int, optional
        The temperature column of a text table or Parquet file, by header name or 1-based number;
        its unit from the header (degC, K or degF), degC where none is stated. A gyrolab raw log and
        a flight log bring their own temperature and take none.
    axes : str or sequence of str, optional
        Only these gyro axes (:meth:`gyrolab.io.ImuLog.select`).
    **read_options
        Those of :func:`gyrolab.io.read_imu_log` (columns, units, time ...).

    Returns
    -------
    ThermalLog

    Raises
    ------
    InputError
        The log has no temperature, or its temperature column is unreadable (file, line, column).
    OptionError
        A temperature column for a format that has none, or the column of a gyro axis or the time.
    """
    log = read_imu_log(path, axes=axes, temperature_column=temperature_column, **read_options)
    if log.temperature is None:  # a table read without its temperature column, a bag, a flight log without it
        raise InputError(
            "the log records no temperature",
            "name its temperature column [degC] with {@temperature_column}" if log.format in TABLE_FORMATS
            else "a thermal fit needs a log with the die temperature (a table with a temperature column, "
                 "a gyrolab raw log, a PX4 ULog or an ArduPilot DataFlash log)", file=log.path)
    if temperature_column is not None:
        source = log.inferred["temperature_column"]
    else:
        source = _OWN_TEMPERATURE.get(log.format, log.format)
    return ThermalLog(log, np.asarray(log.temperature, dtype=np.float64), source)


#: Where a format that brings its own temperature takes it from.
_OWN_TEMPERATURE = {"gyrolab-raw-log": "raw log", "px4-ulog": "ULog sensor_gyro",
                    "ardupilot-dataflash": "DataFlash IMU"}

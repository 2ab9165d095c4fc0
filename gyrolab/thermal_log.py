"""A log read with its temperature, for the thermal fit (:func:`read_thermal_log`).

:func:`gyrolab.io.read_imu_log` returns the die temperature of a gyrolab raw log. A text table or a
Parquet file names its temperature column (``temperature_column``): it is read through the same
public reader, as a second pass that takes that column in the place of a rate column (no unit
conversion, the same time column, rows and checks). So a bad cell in it is reported with its file,
line and column as any other, and the two passes agree row for row. The cost is a second read of
the file; a temperature column must hold degC (not sensor counts), and its header name may not carry
a unit in brackets (``temp [degC]``: the rate reader refuses a unit it does not know; ``temp_degC``
is read). ROS bags carry no temperature (``sensor_msgs/msg/Imu`` has none). A ``temperature_column``
option of the reader itself would lift both limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError, OptionError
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


def read_thermal_log(path, *, temperature_column=None, **read_options):
    """Read a log with its temperature.

    Parameters
    ----------
    path : str or Path
        The log (any format :func:`gyrolab.io.read_imu_log` reads).
    temperature_column : str or int, optional
        The temperature column of a text table or Parquet file, by header name or 1-based number,
        in degC. A gyrolab raw log brings its own temperature and takes none.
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
        A temperature column for a format that has none, or the column of a gyro axis.
    """
    log = read_imu_log(path, **read_options)
    if temperature_column is None:
        if log.temperature is None:
            raise InputError(
                "the log records no temperature",
                "name its temperature column [degC] with {@temperature_column}" if log.format in TABLE_FORMATS
                else "a thermal fit needs a log with the die temperature (a table with a temperature column, "
                     "a gyrolab raw log, a PX4 ULog or an ArduPilot DataFlash log)", file=log.path)
        source = {"gyrolab-raw-log": "raw log", "px4-ulog": "ULog sensor_gyro", "ardupilot-dataflash": "DataFlash IMU"}
        return ThermalLog(log, np.asarray(log.temperature, dtype=np.float64), source.get(log.format, log.format))
    if log.format not in TABLE_FORMATS:
        raise OptionError("temperature_column", f"{log.path}: {{@temperature_column}} names a column of a text table "
                                                f"or Parquet file; a {log.format} log "
                                                + ("brings its own temperature: leave it out"
                                                   if log.temperature is not None else "has no temperature column"))
    name = str(temperature_column)
    if name in log.inferred.get("gyro_columns", ()) or name in log.axes:
        raise OptionError("temperature_column",
                          f"{log.path}: {{@temperature_column={name}}} is a gyro rate column; name the temperature")
    second = {k: read_options.get(k) for k in ("sample_rate", "time_column", "time_unit", "skip_rows", "delimiter")}
    try:
        # the temperature column in the place of a rate column: factor 1, the same rows and time stamps
        temp_log = read_imu_log(path, columns=[temperature_column], units="deg/s", accel_columns=["none"], **second)
    except InputError as exc:
        if "in the header is not one gyrolab knows" in exc.what_template:
            raise InputError(
                "the temperature column's header states a unit in brackets, which the second pass (a rate "
                "column's reader) does not take",
                "use a copy of the log whose temperature column has no bracketed unit (e.g. temp_degC), or read "
                "the temperature yourself and call gyrolab.thermal.fit_thermal", file=exc.file, column=exc.column,
            ) from None
        raise InputError(exc.what_template.replace("gyro column", "temperature column"), exc.hint_template,
                         file=exc.file, line=exc.line, column=exc.column) from None
    temperature = next(iter(temp_log.gyro.values()))
    if temperature.size != log.n_samples:
        raise InputError(f"the temperature column has {temperature.size} rows but the rates {log.n_samples}",
                         file=log.path, column=name)
    return ThermalLog(log, temperature, name)

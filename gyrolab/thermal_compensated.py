"""What the thermal calibration buys: the log with bias(T) removed, and its Allan deviation beside the raw one.

:func:`compensation_allan` computes, per axis, the overlapping Allan deviation of the raw rates and of the
rates with the fitted bias(T) removed (:meth:`gyrolab.thermal.ThermalFit.compensate`) on one grid of
cluster times: a warm-up's drift lifts the raw curve at long taus, and the difference is what a flight
stack's temperature compensation removes. :func:`write_compensated_log` writes the compensated log as a
table gyrolab (and any spreadsheet) reads: a CSV or Parquet file with a header that states the units.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._lazy import lazy_import
from .allan import allan_deviation
from .outputs import OutputError, atomic_file

pd = lazy_import("pandas")

__all__ = ["Compensation", "compensation_allan", "check_compensated_path", "write_compensated_log",
           "COMPENSATED_SUFFIXES", "TEMPERATURE_COLUMN"]

#: The temperature column of a compensated log (no bracketed unit: :mod:`gyrolab.thermal_log` reads it back).
TEMPERATURE_COLUMN = "temperature_degC"
#: The formats a compensated log is written in, by suffix.
COMPENSATED_SUFFIXES = (".csv", ".parquet")


@dataclass(frozen=True)
class Compensation:
    """The Allan deviation of one axis before and after bias(T) is removed.

    Attributes
    ----------
    axis : str
    tau : ndarray
        Cluster times. [s]
    raw, compensated : ndarray
        The overlapping Allan deviation of the raw and of the compensated rates. [deg/s]
    raw_ci_high, compensated_ci_high : ndarray
        The upper ends of their confidence intervals. [deg/s]
    """

    axis: str
    tau: np.ndarray
    raw: np.ndarray
    compensated: np.ndarray
    raw_ci_high: np.ndarray
    compensated_ci_high: np.ndarray

    def to_dict(self):
        """JSON-ready: the curves, and their minima and last points (the long taus a warm-up lifts)."""
        return {
            "tau_s": self.tau.tolist(), "raw_dps": self.raw.tolist(), "compensated_dps": self.compensated.tolist(),
            "raw_minimum_dps": float(self.raw.min()), "compensated_minimum_dps": float(self.compensated.min()),
            "longest_tau_s": float(self.tau[-1]), "raw_at_longest_tau_dps": float(self.raw[-1]),
            "compensated_at_longest_tau_dps": float(self.compensated[-1]),
        }


def compensation_allan(fit, gyro, temperature, dt, *, per_decade=5):
    """The Allan deviation of each axis's raw and compensated rates (bias(T) of `fit` removed).

    Parameters
    ----------
    fit : gyrolab.thermal.ThermalFit
    gyro : dict of str to ndarray
        Rate per axis. [deg/s]
    temperature : ndarray
        [degC]
    dt : float
        Sample period. [s]
    per_decade : int, default 5
        Cluster times per decade.

    Returns
    -------
    dict of str to Compensation
    """
    compensated = fit.compensate(gyro, temperature)
    out = {}
    for axis, comp in compensated.items():
        raw = allan_deviation(gyro[axis], dt, "log", per_decade=per_decade)
        after = allan_deviation(comp, dt, raw.tau)
        out[axis] = Compensation(axis, raw.tau, raw.deviation, after.deviation, raw.ci_high, after.ci_high)
    return out


def check_compensated_path(path, inputs=()):
    """Refuse, with one line, a compensated log's path that is not a new .csv or .parquet file (nothing written).

    Raises
    ------
    OutputError
        The file exists (a user's file is never replaced), is an input, or has another suffix.
    """
    path = Path(path)
    if path.suffix.lower() not in COMPENSATED_SUFFIXES:
        raise OutputError(f"{path}: a compensated log is written as {' or '.join(COMPENSATED_SUFFIXES)}; "
                          "give a file name with one of those suffixes")
    if any(path.resolve() == Path(p).resolve() for p in inputs):
        raise OutputError(f"{path}: is the input log; give another file for the compensated log")
    if path.exists() or path.is_symlink():
        raise OutputError(f"{path}: exists; gyrolab does not replace a file it did not write there: give a new name")
    return path


def write_compensated_log(path, time, gyro, temperature, *, inputs=()):
    """Write a log as a table: ``t [s]``, ``g<axis> [deg/s]`` per axis, ``temperature_degC``.

    Parameters
    ----------
    path : str or Path
        A new ``.csv`` or ``.parquet`` file; an existing file (a user's, or an input) is refused, never replaced.
    time : ndarray
        [s]
    gyro : dict of str to ndarray
        [deg/s]
    temperature : ndarray
        [degC]
    inputs : iterable of Path
        The files the run read.

    Returns
    -------
    Path

    Raises
    ------
    OutputError
        The file exists, is an input, or has another suffix.
    """
    path = check_compensated_path(path, inputs)
    columns = {"t [s]": np.asarray(time, dtype=np.float64)}
    for axis, rate in gyro.items():
        name = axis if axis.lower().startswith(("g", "w")) else f"g{axis}"
        columns[f"{name} [deg/s]"] = np.asarray(rate, dtype=np.float64)
    columns[TEMPERATURE_COLUMN] = np.asarray(temperature, dtype=np.float64)
    frame = pd.DataFrame(columns)
    with atomic_file(path) as tmp:
        if path.suffix.lower() == ".csv":
            frame.to_csv(tmp, index=False, float_format="%.9g")
        else:
            frame.to_parquet(tmp, index=False)
    return path

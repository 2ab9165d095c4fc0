"""What the thermal calibration buys: the log with bias(T) removed, and its Allan deviation beside the raw one.

:func:`compensation_allan` computes, per axis, the overlapping Allan deviation of the raw rates and of the
rates with the fitted bias(T) removed (:meth:`gyrolab.thermal.ThermalFit.compensate`) on one grid of
cluster times: a warm-up's drift lifts the raw curve at long taus, and the difference is what a flight
stack's temperature compensation removes. :class:`CompensatedLog` is the compensated log as a table gyrolab
(and any spreadsheet) reads: a CSV or Parquet file with a header that states the units.

A compensated log is a new file, never one that exists (a user's file is not replaced):
:func:`check_compensated_path` refuses, before any analysis, a path that exists, is the input or has
another suffix. It is written with the output folder's set (:func:`gyrolab.thermal_files.write_thermal_outputs`),
all or nothing: inside the output folder it is one of the set's files (its manifest lists it, a later run
replaces it as the others); elsewhere it is written beside its place first (:class:`NewFile`) and put there
by a hard link, which never replaces a file, just before the folder's set is swapped in, with interrupts
held back from the link until the swap is done; if the swap fails, the file just put there is removed.
So after a failure or an interrupt neither is changed, and a file never holds part of a log.
"""

from __future__ import annotations

import errno
import os
import secrets
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._lazy import lazy_import
from .allan import allan_deviation
from .outputs import OutputError, check_output_folder, deferred_signals, fitting_name

pd = lazy_import("pandas")

__all__ = ["Compensation", "CompensatedLog", "NewFile", "compensation_allan", "check_compensated_path",
           "write_compensated_log", "COMPENSATED_SUFFIXES", "TEMPERATURE_COLUMN"]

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


def _inside(path, folder):
    """`path` relative to `folder` (both resolved) as a POSIX name, or None when it lies outside."""
    try:
        return Path(path).resolve().relative_to(Path(folder).resolve()).as_posix()
    except ValueError:
        return None


def check_compensated_path(path, inputs=(), out_dir=None):
    """Refuse, with one line, a compensated log's path gyrolab may not write (nothing written).

    Parameters
    ----------
    path : str or Path
        The compensated log: a new ``.csv`` or ``.parquet`` file.
    inputs : iterable of Path
        The files the run reads (never written).
    out_dir : str or Path, optional
        The run's output folder: a path inside it is one of its set's files, which the folder's rules
        decide (:func:`gyrolab.outputs.check_output_folder`: a file gyrolab wrote there may be replaced).

    Returns
    -------
    Path

    Raises
    ------
    OutputError
        The file exists outside the output folder (a user's file is never replaced), is an input, has
        another suffix, or its folder does not exist; inside the output folder, it is a file gyrolab may
        not replace there.
    """
    path = Path(path)
    if path.suffix.lower() not in COMPENSATED_SUFFIXES:
        raise OutputError(f"{path}: a compensated log is written as {' or '.join(COMPENSATED_SUFFIXES)}; "
                          "give a file name with one of those suffixes")
    for item in inputs:
        item = Path(item)
        if path.resolve() == item.resolve() or (path.exists() and item.exists() and os.path.samefile(path, item)):
            raise OutputError(f"{path}: is the input log; give another file for the compensated log")
    rel = None if out_dir is None else _inside(path, out_dir)
    if rel is not None:
        check_output_folder(out_dir, [rel], inputs=inputs)
        return path
    if os.path.lexists(path):
        raise OutputError(f"{path}: exists; a compensated log outside the output folder is written only as a new "
                          "file, never over one: give a new name, or a path inside the output folder (where a "
                          "later run replaces it)")
    if not path.parent.is_dir():
        raise OutputError(f"{path}: its folder {path.parent} does not exist; create it or give another path")
    return path


@dataclass(frozen=True, eq=False)
class CompensatedLog:
    """A log with bias(T) removed, to be written as a table: ``t [s]``, ``g<axis> [deg/s]``, ``temperature_degC``.

    Attributes
    ----------
    path : Path
        Where it goes: a new ``.csv`` or ``.parquet`` file (:func:`check_compensated_path`).
    time : ndarray
        [s]
    gyro : dict of str to ndarray
        The compensated rates. [deg/s]
    temperature : ndarray
        [degC]
    """

    path: Path
    time: np.ndarray
    gyro: dict
    temperature: np.ndarray

    def inside(self, out_dir):
        """Its name relative to the output folder `out_dir` when it lies inside it, else None."""
        return _inside(self.path, out_dir)

    def write(self, target):
        """Write the table into `target` (a new file), in the format of :attr:`path`'s suffix."""
        columns = {"t [s]": np.asarray(self.time, dtype=np.float64)}
        for axis, rate in self.gyro.items():
            name = axis if axis.lower().startswith(("g", "w")) else f"g{axis}"
            columns[f"{name} [deg/s]"] = np.asarray(rate, dtype=np.float64)
        columns[TEMPERATURE_COLUMN] = np.asarray(self.temperature, dtype=np.float64)
        frame = pd.DataFrame(columns)
        if Path(self.path).suffix.lower() == ".csv":
            frame.to_csv(target, index=False, float_format="%.9g")
        else:
            frame.to_parquet(target, index=False)


class NewFile:
    """A new file written beside its place and put there only if nothing is there, as a context manager.

    ::

        with NewFile(path) as new:
            write(new.tmp)
            new.publish()  # path now holds the complete file; refused if path exists

    :attr:`tmp` lies in a private folder beside `path` (``.<name>.<pid>-<random>.tmp/``: the same file
    system), removed when the block ends, whatever happens. :meth:`publish` hard-links it as `path`,
    which fails when `path` exists (where the file system has no hard links: a check, then a rename);
    :meth:`retract` removes the file published, if `path` still is that file.
    """

    def __init__(self, path):
        self.path = Path(path)
        self.folder = self.path.with_name(fitting_name(f".{self.path.name}",
                                                       f".{os.getpid()}-{secrets.token_hex(4)}.tmp"))
        self.tmp = self.folder / self.path.name
        self._published = None  # (device, inode) of the file put at `path`

    def __enter__(self):
        try:
            self.folder.mkdir()
        except OSError as exc:
            raise OutputError(f"{self.path}: cannot write beside it ({exc.strerror or exc}); check the path "
                              "and its permissions") from None
        return self

    def __exit__(self, *exc):
        with deferred_signals():
            shutil.rmtree(self.folder, ignore_errors=True)
        return False

    def publish(self):
        """Put the file written at :attr:`tmp` at :attr:`path`; an OutputError if something is there."""
        try:
            os.link(self.tmp, self.path)
        except FileExistsError:
            raise OutputError(f"{self.path}: exists (made while gyrolab ran); gyrolab does not replace a file it "
                              "did not write there: give a new name") from None
        except OSError as exc:
            if exc.errno not in (errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EMLINK):
                raise OutputError(f"{self.path}: cannot write it ({exc.strerror or exc}); check the path and "
                                  "its permissions") from None
            if os.path.lexists(self.path):  # no hard links here: a check, then a rename
                raise OutputError(f"{self.path}: exists (made while gyrolab ran); gyrolab does not replace a "
                                  "file it did not write there: give a new name") from None
            os.rename(self.tmp, self.path)
        st = os.lstat(self.path)
        self._published = (st.st_dev, st.st_ino)
        return self.path

    def retract(self):
        """Remove the file :meth:`publish` put at :attr:`path`, if it is still that file (nothing else)."""
        if self._published is None:
            return
        with deferred_signals():
            try:
                st = os.lstat(self.path)
            except FileNotFoundError:
                return
            if (st.st_dev, st.st_ino) == self._published:
                self.path.unlink()
            self._published = None


def write_compensated_log(path, time, gyro, temperature, *, inputs=()):
    """Write a log as a new table, on its own: ``t [s]``, ``g<axis> [deg/s]`` per axis, ``temperature_degC``.

    (``gyrolab thermal`` writes it with the output folder's set: :func:`gyrolab.thermal_files.write_thermal_outputs`.)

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
        The file exists, is an input, has another suffix, or its folder does not exist.
    """
    log = CompensatedLog(check_compensated_path(path, inputs), time, gyro, temperature)
    with NewFile(log.path) as new:
        log.write(new.tmp)
        new.publish()
    return log.path

"""The one log type every reader returns, :class:`ImuLog`, and what all readers share.

An :class:`ImuLog` holds a log in gyrolab's units whatever its format: time [s]
from the first sample, gyro rates [deg/s], specific force [m/s^2], and, when the
source records them, the die temperature [degC] and a rate table's commanded
rate [deg/s] (the project's raw logs carry both).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..outputs import sha256_file
from ..timing import check_timing, uniform_timing
from ..units import STANDARD_GRAVITY

__all__ = ["ImuLog", "file_sha256", "relative_time", "owned_float64"]

_POSITIONAL_AXES = ("x", "y", "z")


@dataclass(frozen=True)
class ImuLog:
    """An IMU log in gyrolab's units, whatever format it came from.

    Attributes
    ----------
    path : Path
        The file (or ROS 2 bag folder) read.
    format : str
        One of :data:`gyrolab.io.FORMATS`.
    sha256 : str
        SHA-256 of the file's bytes (for a folder: of its manifest, see
        :func:`file_sha256`).
    gyro : dict of str to ndarray, shape (n,)
        Angular rate per axis, in file order (keys ``"x"``, ``"y"``, ``"z"``
        or the column names). [deg/s]
    timing : gyrolab.timing.TimingReport
        Sample rate, jitter and gaps (from the timestamps, or the stated rate).
    timestamps : ndarray, shape (n,), or None
        The log's own time stamps, as time since the first sample; None when
        the log has none (it was read at a stated sample rate). [s]
    accel : dict of str to ndarray, shape (n,)
        Specific force per axis, empty when the log has no accelerometer (or its
        unit was not given). [m/s^2]
    temperature : ndarray, shape (n,), or None
        Die temperature at each sample, None when the log does not record it. [degC]
    reference : ndarray, shape (n,), or None
        A rate table's commanded rate at each sample, the reference against
        which accuracy is judged; None for other logs. [deg/s]
    meta : dict
        The format's own description of the log: a raw log's ``.meta.json``
        content (sensors, sample period, provenance); empty for formats
        without one.
    inferred : dict
        What was found or assumed: columns, units, delimiter, header line,
        time source, notes. JSON-ready.
    files : dict of str to str
        SHA-256 of each file read (the data file, and the meta file of a raw log).
    topic : str or None
        The ROS topic read.
    """

    path: Path
    format: str
    sha256: str
    gyro: dict
    timing: object
    timestamps: np.ndarray | None = None
    accel: dict = field(default_factory=dict)
    temperature: np.ndarray | None = None
    reference: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    inferred: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)
    topic: str | None = None
    line_of: object = field(default=None, repr=False, compare=False)

    @property
    def n_samples(self):
        """Number of samples."""
        return int(next(iter(self.gyro.values())).size)

    @property
    def axes(self):
        """The gyro axes' names, in order."""
        return tuple(self.gyro)

    @property
    def dt(self):
        """Sample period (median interval of the timestamps, the format's exact period, or 1 / stated rate). [s]"""
        return self.timing.dt

    @property
    def sample_rate(self):
        """Sample rate. [Hz]"""
        return self.timing.sample_rate

    @property
    def time(self):
        """Time of each sample since the first: :attr:`timestamps`, or ``arange(n) * dt`` without them. [s]"""
        if self.timestamps is not None:
            return self.timestamps
        return np.arange(self.n_samples) * self.dt

    def _key(self, axis, table, what):
        if axis in table:
            return axis
        if axis in _POSITIONAL_AXES and _POSITIONAL_AXES.index(axis) < len(table):
            return list(table)[_POSITIONAL_AXES.index(axis)]
        raise InputError(
            f"no {what} axis {axis!r}; the log has {', '.join(table) or 'none'}",
            "choose one of those as the axis",
            file=self.path,
        )

    def rate(self, axis):
        """Angular rate about one axis.

        Parameters
        ----------
        axis : str
            A key of :attr:`gyro`, or ``"x"``, ``"y"``, ``"z"`` for the first,
            second or third gyro axis in file order.

        Returns
        -------
        rate : ndarray, shape (n,)
            [deg/s]

        Raises
        ------
        InputError
            If the log has no such axis.
        """
        return self.gyro[self._key(axis, self.gyro, "gyro")]

    def accel_g(self, axis):
        """Specific force along one axis in units of standard gravity, the unit of the paper's eq. 4.

        ``accel[axis] / gyrolab.units.STANDARD_GRAVITY``. For a raw log, whose
        file holds counts of 1/256 g, this equals ``counts / sensitivity``
        within one rounding (relative 1.1e-16).

        Parameters
        ----------
        axis : str
            A key of :attr:`accel`, or ``"x"``, ``"y"``, ``"z"`` by position.

        Returns
        -------
        acceleration : ndarray, shape (n,)
            [g]

        Raises
        ------
        InputError
            If the log has no such accelerometer axis.
        """
        return self.accel[self._key(axis, self.accel, "accelerometer")] / STANDARD_GRAVITY

    def gyro_array(self):
        """The gyro rates as one array (a copy), columns in :attr:`axes` order.

        Returns
        -------
        ndarray, shape (n, k)
            Angular rate. [deg/s]
        """
        return np.column_stack(list(self.gyro.values()))

    def select(self, axes):
        """The log with only some gyro axes (and the accelerometer's axes of the same letters).

        Parameters
        ----------
        axes : str or sequence of str
            ``"xz"``, ``"x,z"`` or ``["x", "z"]``: axis letters by position
            (x, y, z = first, second, third axis in file order) or axis names
            (keys of :attr:`gyro`).

        Returns
        -------
        ImuLog
            With ``inferred["axes_selected"]`` naming the gyro axes kept.

        Raises
        ------
        InputError
            An axis the log does not have, a repeat, or none given.
        """
        if isinstance(axes, str):
            text = axes.strip()
            wanted = ([a.strip() for a in text.split(",") if a.strip()] if "," in text
                      else list(text) if text and set(text.lower()) <= set(_POSITIONAL_AXES) else [text])
        else:
            wanted = [str(a) for a in axes]
        wanted = [a.lower() if a.lower() in _POSITIONAL_AXES else a for a in wanted]
        if not wanted or len(set(wanted)) != len(wanted):
            raise InputError(f"{{@axes}} {axes!r} names no axis or one twice",
                             f"give axis letters (e.g. xz) or names from {', '.join(self.gyro)}", file=self.path)
        gyro = {}
        for a in wanted:
            key = self._key(a, self.gyro, "gyro")
            gyro[key] = self.gyro[key]
        accel = {}
        for a in wanted:
            if a in self.accel or (a in _POSITIONAL_AXES and _POSITIONAL_AXES.index(a) < len(self.accel)):
                key = self._key(a, self.accel, "accelerometer")
                accel[key] = self.accel[key]
        inferred = {**self.inferred, "axes_selected": list(gyro)}
        return replace(self, gyro=gyro, accel=accel, inferred=inferred)

    def segment(self, start, stop):
        """The samples ``start:stop`` as a new ImuLog (arrays are views).

        Its timing is re-measured on the segment when the log has timestamps.

        Parameters
        ----------
        start, stop : int
            Sample indices, stop exclusive.

        Returns
        -------
        ImuLog
        """
        sl = slice(int(start), int(stop))
        stamps = None if self.timestamps is None else self.timestamps[sl]
        if stamps is None:
            timing = uniform_timing(stop - start, self.timing.sample_rate)
        else:
            timing = check_timing(stamps, file=self.path)
        return replace(
            self,
            gyro={k: v[sl] for k, v in self.gyro.items()},
            accel={k: v[sl] for k, v in self.accel.items()},
            temperature=None if self.temperature is None else self.temperature[sl],
            reference=None if self.reference is None else self.reference[sl],
            timestamps=stamps,
            timing=timing,
        )


def file_sha256(path):
    """SHA-256 of a file's bytes, or of a folder's manifest.

    For a folder (a ROS 2 bag) the digest is that of the text
    ``"<sha256>  <relative name>\\n"`` for each file, sorted by name: the
    ``sha256sum`` listing of its contents.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    str
        64 hexadecimal digits.
    """
    path = Path(path)
    if path.is_dir():
        lines = [
            f"{file_sha256(p)}  {p.relative_to(path).as_posix()}\n"
            for p in sorted(path.rglob("*"))
            if p.is_file()
        ]
        return hashlib.sha256("".join(lines).encode()).hexdigest()
    return sha256_file(path)


def owned_float64(arr):
    """`arr` itself if it is a writeable contiguous float64 array, else such a copy.

    Parameters
    ----------
    arr : ndarray

    Returns
    -------
    ndarray of float64
    """
    if arr.dtype == np.float64 and arr.flags.writeable and arr.flags.c_contiguous:
        return arr
    return np.array(arr, dtype=np.float64, copy=True)


def relative_time(raw, factor):
    """Time since the first stamp; integer stamps are differenced exactly first.

    Parameters
    ----------
    raw : ndarray, shape (n,)
        Time stamps in some unit (integers or floats). A float array that
        :func:`owned_float64` may keep is shifted in place.
    factor : float
        Seconds per unit of `raw`. [s]

    Returns
    -------
    ndarray of float64, shape (n,)
        ``(raw - raw[0]) * factor``. [s]
    """
    raw = np.asarray(raw)
    if raw.dtype.kind in "iu":
        rel = raw - raw[0]
        del raw
        t = rel.astype(np.float64)
        del rel
    else:
        t = owned_float64(raw)
        del raw
        t -= t[0]
    t *= factor
    return t

"""The explorer's vocabulary (:mod:`gyrolab.explore`): what it offers (logs, tau grids, fits, the Q and R
sliders), its :class:`ExplorerSettings`, and what it answers (:class:`Prepared`, :class:`TableRun`, :class:`View`,
:class:`Redraw`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .allan import FIT_METHODS
from .units import DEFAULT_TERMS, NAMES

__all__ = [
    "DEFAULT_LOGS",
    "TAU_GRIDS",
    "FIT_CHOICES",
    "TERMS",
    "FIT_TERMS",
    "AXES",
    "SLIDERS",
    "ExplorerSettings",
    "Prepared",
    "TableRun",
    "View",
    "Redraw",
]

#: The project's raw logs by the name the log picker shows (project-relative paths).
DEFAULT_LOGS = {
    "static_short": "data/raw/static_short.csv",
    "static_long": "data/raw/static_long.csv",
    "ratetable": "data/raw/ratetable.csv",
    "thermal": "data/raw/thermal.csv",  # a warm-up: the temperature view's log (gyrolab.explore_thermal)
}
#: Tau grids offered (see :func:`gyrolab.allan.allan_deviation`).
TAU_GRIDS = ("log", "octave", "paper")
#: Noise-term fits offered: :data:`gyrolab.allan.FIT_METHODS`, or none.
FIT_CHOICES = (*FIT_METHODS, "none")
#: The noise terms a fit may hold: eq. 14's, IEEE Std 952 symbols, in units.NAMES' order.
TERMS = tuple(NAMES)
#: The terms fitted unless the reader picks others: the command line's (gyrolab characterize), R not among them.
FIT_TERMS = DEFAULT_TERMS
#: The Q and R sliders: (log10 of the lowest value, log10 of the highest, step in decades).
#: Q spans the static logs' identified Q (1e-8 .. 1e-6) up to the rate table's (1e-3 .. 1e-2),
#: R the white noise of MEMS gyros sampled at 1-1000 Hz; a 0.05-decade step is a 12 % change.
SLIDERS = {"q": (-10.0, 0.0, 0.05), "r": (-6.0, 0.0, 0.05)}
#: The gyro axes.
AXES = ("x", "y", "z")



@dataclass(frozen=True)
class ExplorerSettings:
    """Everything the views depend on.

    Attributes
    ----------
    log : str
        Name of the log (a key of the explorer's logs).
    axis : {"x", "y", "z"}
        Gyro axis.
    q : float
        Q, the filter's state increment variance per sample (eq. 7). [(deg/s)^2]
    r : float
        R, the filter's measurement noise variance (eq. 7). [(deg/s)^2]
    taus : {"log", "octave", "paper"}
        Tau grid of the Allan deviation.
    per_decade : int
        Points per decade of the ``"log"`` grid.
    overlapping : bool
        Overlapping estimator (True) or the paper's non-overlapping eq. 13.
    fit_method : {"gmm", "nnls", "ols", "none"}
        Noise-term fit (eq. 14; see :func:`gyrolab.allan.fit_noise_terms`), or no fit.
    terms : tuple of str
        Noise terms in the fit, a subset of ``("Q", "N", "B", "K", "R")``.
    thermal_order : "auto" or int
        Order of the temperature view's polynomial bias(T), 1-5, or ``"auto"`` (chosen per axis by BIC;
        :data:`gyrolab.explore_thermal.ORDER_CHOICES`).
    """

    log: str
    axis: str = "x"
    q: float = 1e-6
    r: float = 1e-3
    taus: str = "log"
    per_decade: int = 10
    overlapping: bool = True
    fit_method: str = "gmm"
    terms: tuple = FIT_TERMS
    thermal_order: object = "auto"


@dataclass(frozen=True, eq=False)
class Prepared:
    """The series of one (log, axis) that the filter and the Allan deviation see.

    Attributes
    ----------
    name, axis : str
        The log and the axis.
    time : ndarray, shape (n,)
        Sample times. [s]
    dt : float
        Sample period. [s]
    rate : ndarray, shape (n,)
        What is filtered: S = rate - J (eq. 6) for a static log, the eq. 5
        compensated rate for a rate-table log. [deg/s]
    reference : ndarray, shape (n,)
        The true rate it should read: 0 for a static log, the commanded rate on
        a rate-table log's table axis. [deg/s]
    offset : float
        J, the constant zero-offset removed (eq. 6). [deg/s]
    description : str
        One line saying which of the two it is.
    """

    name: str
    axis: str
    time: np.ndarray
    dt: float
    rate: np.ndarray
    reference: np.ndarray
    offset: float
    description: str

    @property
    def has_reference(self):
        """Whether the reference is not identically 0 (a moving table)."""
        return bool(np.any(self.reference != 0.0))


@dataclass(frozen=True, eq=False)
class TableRun:
    """The filter on the rate-table log, judged against the commanded rate.

    Attributes
    ----------
    time : ndarray, shape (n,)
        [s]
    reference : ndarray, shape (n,)
        Commanded rate. [deg/s]
    compensated : ndarray, shape (n,)
        Measured rate after eq. 5. [deg/s]
    filtered : ndarray, shape (n,)
        Kalman filter of `compensated` with the current Q, R. [deg/s]
    smoothed : ndarray, shape (n,)
        RTS smoother of `compensated` with the same Q, R (offline, no lag). [deg/s]
    errors : dict of str -> gyrolab.evaluate.TrackingError
        ``"compensated"``, ``"filtered"``, ``"smoothed"`` against the reference;
        the lag of the last two is measured against their input, the
        compensated rate (None for ``"compensated"``).
    """

    time: np.ndarray
    reference: np.ndarray
    compensated: np.ndarray
    filtered: np.ndarray
    smoothed: np.ndarray
    errors: dict


@dataclass(frozen=True, eq=False)
class View:
    """What the three panels show for one set of :class:`ExplorerSettings`.

    Attributes
    ----------
    settings : ExplorerSettings
    series : Prepared
        The analysed series.
    filtered : gyrolab.kalman.KalmanResult
        The filter run on ``series.rate``.
    lowpass : gyrolab.kalman.LowPass
        The settled filter as a first-order low-pass.
    allan : gyrolab.allan.AllanResult
        Allan deviation of ``series.rate - series.reference``.
    allan_filtered : gyrolab.allan.AllanResult or None
        Allan deviation of ``filtered.estimate - series.reference`` (None when
        the explorer was built with ``filtered_allan=False``).
    fit : gyrolab.allan.NoiseFit or None
        The noise-term fit of `allan` (None for ``fit_method="none"``).
    table : TableRun or None
        The rate-table panel (None when there is no rate-table log).
    """

    settings: ExplorerSettings
    series: Prepared
    filtered: object
    lowpass: object
    allan: object
    allan_filtered: object
    fit: object
    table: object


@dataclass(frozen=True)
class Redraw:
    """What :meth:`gyrolab.explore.Explorer.apply` did for one change of the widgets.

    Attributes
    ----------
    png : bytes or None
        The redrawn panels; None when the change was refused.
    recomputed : dict of str -> int
        Stages computed for this change (keys of ``gyrolab.explore.Explorer.counts``); empty
        when everything came from the cache.
    seconds : float
        Wall time of the change, computation and rendering. [s]
    error : str or None
        Why the change was refused, else None.
    note : str or None
        What the change did to Q and R (:attr:`gyrolab.explore.Explorer.note`).
    thermal_png : bytes or None
        The redrawn temperature view, when it was asked for and its log, axis or order changed; else None.
    """

    png: bytes | None
    recomputed: dict
    seconds: float
    error: str | None
    note: str | None = None
    thermal_png: bytes | None = None

    @property
    def status(self):
        """One line for the notebook's status label."""
        if self.error is not None:
            return f"not changed: {self.error}"
        ran = ", ".join(f"{k}" + (f" x{v}" if v > 1 else "") for k, v in self.recomputed.items())
        note = f"{self.note}; " if self.note else ""
        return f"{note}redrawn in {self.seconds:.2f} s; recomputed: {ran or 'nothing (all cached)'}"

"""The dynamic Allan deviation: the overlapping Allan deviation in a window sliding over the record.

Allan analysis assumes a stationary record; a warm-up is not one. The dynamic Allan deviation
(Galleani & Tavella 2009, "The dynamic Allan variance", IEEE Trans. UFFC 56(3)) shows how the curve
changes over time: the Allan deviation (eq. 13, :func:`gyrolab.allan.allan_deviation`, with its
Greenhall confidence intervals from each window's equivalent degrees of freedom) of every window of
`window` seconds, the windows `step` seconds apart, on one grid of cluster times for all windows. A
stationary record gives the static curve in every window, within the windows' intervals; a
warm-up's drifting bias lifts the long cluster times of its early windows.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from .._validate import as_samples, positive
from ..errors import OptionError
from .deviation import GyrolabWarning, allan_deviation

__all__ = ["DynamicAllan", "dynamic_allan_deviation"]


@dataclass(frozen=True)
class DynamicAllan:
    """The Allan deviation of each window of a record (:func:`dynamic_allan_deviation`).

    Arrays are indexed [window, tau].

    Attributes
    ----------
    time : ndarray, shape (w,)
        The middle of each window, from the record's first sample. [s]
    start : ndarray of int, shape (w,)
        Each window's first sample.
    tau : ndarray, shape (k,)
        Cluster times, the same in every window. [s]
    m : ndarray of int, shape (k,)
        Cluster sizes. [samples]
    deviation, ci_low, ci_high : ndarray, shape (w, k)
        The Allan deviation and its confidence interval at level `confidence`. [the rate's unit]
    edf : ndarray, shape (w, k)
        Equivalent degrees of freedom of each point.
    window, step : float
        Window length and spacing of the windows. [s]
    window_samples, step_samples : int
        The same in samples.
    dt : float
        Sample period. [s]
    overlapping : bool
    confidence : float
    """

    time: np.ndarray
    start: np.ndarray
    tau: np.ndarray
    m: np.ndarray
    deviation: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    edf: np.ndarray
    window: float
    step: float
    window_samples: int
    step_samples: int
    dt: float
    overlapping: bool
    confidence: float

    def to_dict(self):
        """JSON-ready: the grid and the deviation per window, with units in the keys."""
        return {
            "window_s": self.window, "step_s": self.step, "dt_s": self.dt, "confidence": self.confidence,
            "overlapping": self.overlapping, "time_s": self.time.tolist(), "tau_s": self.tau.tolist(),
            "deviation": self.deviation.tolist(), "ci_low": self.ci_low.tolist(), "ci_high": self.ci_high.tolist(),
        }


def dynamic_allan_deviation(rate, dt, window, step=None, *, taus="octave", per_decade=10, overlapping=True,
                            confidence=0.683):
    """Allan deviation in a sliding window (Galleani & Tavella 2009), with each window's confidence intervals.

    Parameters
    ----------
    rate : array_like, shape (n,)
        Rate samples, evenly spaced. [deg/s] (any unit: the deviation comes out in it)
    dt : float
        Sample period. [s]
    window : float
        Window length; at least 8 samples and at most the record. [s]
    step : float, optional
        Spacing of the windows' starts; default a quarter of the window. [s]
    taus : {"octave", "log"} or array_like, default "octave"
        Cluster times, as :func:`gyrolab.allan.allan_deviation` takes them for a record of one window
        (the grid is found once, for the first window, and used for all).
    per_decade : int, default 10
        Points per decade for ``taus="log"``.
    overlapping : bool, default True
    confidence : float, default 0.683
        Two-sided level of the intervals. [1]

    Returns
    -------
    DynamicAllan

    Raises
    ------
    InputError
        A rate that is not a finite 1-D array.
    OptionError
        A window shorter than 8 samples or longer than the record; a step under one sample.
    """
    y = as_samples(rate, "rate", min_len=8)
    dt = positive(dt, "dt", "s")
    n_win = int(round(positive(window, "window", "s") / dt))
    if not 8 <= n_win <= y.size:
        raise OptionError("window", f"{{@window}} must hold 8 samples to the whole record ({y.size * dt:g} s), "
                                    f"got {window:g} s = {n_win} samples")
    n_step = max(n_win // 4, 1) if step is None else int(round(positive(step, "step", "s") / dt))
    if n_step < 1:
        raise OptionError("step", f"{{@step}} must be one sample ({dt:g} s) or more, got {step:g} s")
    starts = np.arange(0, y.size - n_win + 1, n_step)
    first = allan_deviation(y[:n_win], dt, taus, overlapping=overlapping, per_decade=per_decade,
                            confidence=confidence)
    grid = first.m * dt  # whole multiples of dt: no rounding (and no warning) in the later windows
    results = [first]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GyrolabWarning)
        for s in starts[1:]:
            results.append(allan_deviation(y[s:s + n_win], dt, grid, overlapping=overlapping, confidence=confidence))
    return DynamicAllan(
        time=(starts + 0.5 * n_win) * dt, start=starts, tau=first.tau, m=first.m,
        deviation=np.array([r.deviation for r in results]), ci_low=np.array([r.ci_low for r in results]),
        ci_high=np.array([r.ci_high for r in results]), edf=np.array([r.edf for r in results]),
        window=n_win * dt, step=n_step * dt, window_samples=n_win, step_samples=n_step, dt=dt,
        overlapping=bool(overlapping), confidence=float(confidence),
    )

"""The dynamic Allan deviation: the overlapping Allan deviation in a window sliding over the record.

Allan analysis assumes a stationary record; a warm-up is not one. The dynamic Allan deviation
(Galleani & Tavella 2009, "The dynamic Allan variance", IEEE Trans. UFFC 56(3)) shows how the curve
changes over time: the Allan deviation (eq. 13, :func:`gyrolab.allan.allan_deviation`) of every window
of `window` seconds, the windows `step` seconds apart, on one grid of cluster times for all windows,
with Greenhall confidence intervals from each window's equivalent degrees of freedom. A stationary
record gives the static curve in every window, within the windows' intervals; a warm-up's drifting
bias lifts the long cluster times of its early windows.

The edf needs the noise type at each cluster time. A window's own lag-1 identification rests on few
cluster means at long taus and flips now and then (white phase noise read off 40 means of white
rate noise gives an edf of about 5000 instead of 56, an interval 10 times too narrow), so all windows
take the type most of them find (:func:`common_noise_type`). :func:`stationarity` then asks whether
the deviation at some cluster time moves across the windows by more than those edfs allow."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special

from .._threads import ignoring_warnings
from .._validate import as_samples, positive
from ..errors import OptionError
from .deviation import GyrolabWarning, allan_deviation
from .edf import chi2_bounds, edfs

__all__ = ["FALSE_ALARM", "MIN_RATIO", "DynamicAllan", "Stationarity", "bartlett_p_value", "common_noise_type",
           "dynamic_allan_deviation", "dynamic_allan_of_windows", "stationarity"]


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
        Equivalent degrees of freedom of each point (the windows share one noise type per tau, so a
        column holds one value).
    window, step : float
        Window length and spacing of the windows. [s]
    window_samples, step_samples : int
        The same in samples.
    dt : float
        Sample period. [s]
    overlapping : bool
    confidence : float
    alpha : ndarray of int, shape (k,)
        The noise type of each tau that the edf assumes (rate PSD ~ f^alpha), shared by the windows.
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
    alpha: np.ndarray | None = None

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

    def allan_of(start, stop, grid):
        return allan_deviation(y[start:stop], dt, grid, overlapping=overlapping, per_decade=per_decade,
                               confidence=confidence)

    return dynamic_allan_of_windows(allan_of, y.size, dt, window, step, taus=taus, overlapping=overlapping,
                                    confidence=confidence)


def dynamic_allan_of_windows(allan_of, n, dt, window, step=None, *, taus="octave", overlapping=True,
                             confidence=0.683):
    """:func:`dynamic_allan_deviation` of a record that another object holds (a spool on disk, a memory map).

    Parameters
    ----------
    allan_of : callable
        ``allan_of(start, stop, taus)``: the :class:`gyrolab.allan.AllanResult` of the samples
        ``start:stop`` at the cluster times `taus` (a grid name or an array [s]), with `overlapping` and
        `confidence` as given here.
    n : int
        Length of the record. [samples]
    dt, window, step, taus, overlapping, confidence
        As :func:`dynamic_allan_deviation`.

    Returns
    -------
    DynamicAllan
        Each window's deviation as `allan_of` gives it; its edf and intervals with the noise type found
        for all windows together (see the module docstring).

    Raises
    ------
    OptionError
        As :func:`dynamic_allan_deviation`.
    """
    dt = positive(dt, "dt", "s")
    n_win = int(round(positive(window, "window", "s") / dt))
    if not 8 <= n_win <= n:
        raise OptionError("window", f"{{@window}} must hold 8 samples to the whole record ({n * dt:g} s), "
                                    f"got {window:g} s = {n_win} samples")
    n_step = max(n_win // 4, 1) if step is None else int(round(positive(step, "step", "s") / dt))
    if n_step < 1:
        raise OptionError("step", f"{{@step}} must be one sample ({dt:g} s) or more, got {step:g} s")
    starts = np.arange(0, n - n_win + 1, n_step)
    first = allan_of(0, n_win, taus)
    grid = first.m * dt  # whole multiples of dt: no rounding (and no warning) in the later windows
    results = [first]
    results += ignoring_warnings(GyrolabWarning,
                                 lambda: [allan_of(int(s), int(s) + n_win, grid) for s in starts[1:]])
    deviation = np.array([r.deviation for r in results])
    alpha = common_noise_type(np.array([r.alpha for r in results]))
    # every window has n_win samples: one edf per tau serves them all
    edf_row = edfs(alpha, first.m, n_win, bool(overlapping), first.n_terms)
    edf = np.broadcast_to(edf_row, deviation.shape).copy()
    ci_low, ci_high = chi2_bounds(deviation, edf, confidence)
    return DynamicAllan(
        time=(starts + 0.5 * n_win) * dt, start=starts, tau=first.tau, m=first.m,
        deviation=deviation, ci_low=ci_low, ci_high=ci_high, edf=edf,
        window=n_win * dt, step=n_step * dt, window_samples=n_win, step_samples=n_step, dt=dt,
        overlapping=bool(overlapping), confidence=float(confidence), alpha=alpha,
    )


def common_noise_type(alphas):
    """The noise type of each cluster time shared by all windows: the most frequent of the windows' own.

    Parameters
    ----------
    alphas : ndarray of int, shape (w, k)
        Each window's noise type at each cluster time (rate PSD ~ f^alpha).

    Returns
    -------
    ndarray of int, shape (k,)
        The most frequent per column; of a tie the lowest (the redder noise, whose edf is smaller, so the
        wider interval).
    """
    alphas = np.asarray(alphas, dtype=np.int64)
    values = np.arange(-2, 3)
    counts = (alphas[:, :, None] == values).sum(axis=0)  # (k, 5)
    return values[np.argmax(counts, axis=1)]  # argmax takes the first of a tie: the lowest alpha


@dataclass(frozen=True)
class Stationarity:
    """Whether a record's Allan deviation is the same in every window (:func:`stationarity`).

    Attributes
    ----------
    stationary : bool or None
        False where some cluster time's deviation moves across the windows more than their edf allows
        at the family false-alarm rate `false_alarm`, and by more than the factor `min_ratio`; None where
        fewer than two disjoint windows exist.
    windows : ndarray of int
        The disjoint windows tested (indices into the DynamicAllan's windows).
    p_value : ndarray, shape (k,)
        Bartlett's test of equal variance at each cluster time (NaN where not tested). [1]
    ratio : ndarray, shape (k,)
        Largest over smallest deviation of the disjoint windows at each cluster time. [1]
    tested : int
        Cluster times tested.
    false_alarm : float
        Family false-alarm rate; each cluster time is tested at ``false_alarm / tested`` (Bonferroni). [1]
    min_ratio : float
        The factor a deviation must move by to count (:data:`MIN_RATIO`). [1]
    worst : int or None
        Index of the cluster time with the smallest p-value among those whose ratio exceeds `min_ratio`
        (of all tested where none does).
    """

    stationary: bool | None
    windows: np.ndarray
    p_value: np.ndarray
    ratio: np.ndarray
    tested: int
    false_alarm: float
    min_ratio: float
    worst: int | None

    def to_dict(self, tau):
        """JSON-ready, with the cluster times `tau` [s] of the DynamicAllan it judged."""
        p = [None if not np.isfinite(v) else float(v) for v in self.p_value]
        ratio = [None if not np.isfinite(v) else float(v) for v in self.ratio]
        return {"stationary": self.stationary, "test": "Bartlett's test of equal Allan variance across the "
                "disjoint windows, each with its edf; Bonferroni over the cluster times tested; a cluster time "
                "counts where it rejects and the windows' deviations differ by more than min_ratio",
                "false_alarm": self.false_alarm, "min_ratio": self.min_ratio,
                "windows_tested": self.windows.tolist(), "taus_tested": self.tested,
                "p_value": p, "ratio": ratio, "worst_tau_s": None if self.worst is None else float(tau[self.worst]),
                "worst_p_value": None if self.worst is None else p[self.worst]}


#: Family false-alarm rate of :func:`stationarity`'s verdict on a stationary record. [1]
FALSE_ALARM = 0.01
#: Largest over smallest window deviation below which a significant difference does not count: a long
#: log's short cluster times have edfs of 10^4-10^5, at which a white noise level that moves by 2 % in
#: three hours (a real ADIS16405, its x and z axes) is significant, yet changes no noise term that the
#: Allan curve gives by more than its usual uncertainty; a warm-up moves the long taus by factors of 2-10. [1]
MIN_RATIO = 1.2


def stationarity(d, false_alarm=FALSE_ALARM, min_ratio=MIN_RATIO):
    """Test whether the Allan deviation of a DynamicAllan is the same in every window.

    Only windows that do not overlap are used (every r-th, r = ceil(window / step)), so that their
    estimates are independent. Under stationarity each window's Allan variance at a cluster time is
    ``sigma^2 chi2(nu) / nu`` with the edf nu of its interval: the model the intervals come from. Bartlett's
    statistic (the likelihood ratio of equal variances for scaled chi-square variables, with its
    correction) is then chi-square with (windows - 1) degrees of freedom; each cluster time is tested at
    ``false_alarm / tested``, so that a stationary record is called non-stationary at most at the rate
    `false_alarm` (Bonferroni; the cluster times are positively correlated, so the rate is lower). A
    cluster time whose windows' deviations differ by less than the factor `min_ratio` does not count,
    however significant (see :data:`MIN_RATIO`); this can only lower the false-alarm rate.

    Parameters
    ----------
    d : DynamicAllan
    false_alarm : float, default :data:`FALSE_ALARM`
        Family false-alarm rate, in (0, 1). [1]
    min_ratio : float, default :data:`MIN_RATIO`
        At least 1. [1]

    Returns
    -------
    Stationarity
    """
    if not 0.0 < float(false_alarm) < 1.0:
        raise OptionError("false_alarm", f"{{@false_alarm}} must be in (0, 1), got {false_alarm!r}")
    if not float(min_ratio) >= 1.0:
        raise OptionError("min_ratio", f"{{@min_ratio}} must be 1 or more, got {min_ratio!r}")
    r = -(-d.window_samples // d.step_samples)
    windows = np.arange(0, d.deviation.shape[0], r)
    p, ratio = np.full(d.tau.size, np.nan), np.full(d.tau.size, np.nan)
    if windows.size >= 2:
        var = d.deviation[windows] ** 2
        nu = d.edf[windows]
        for k in range(d.tau.size):
            s2, v = var[:, k], nu[:, k]
            if np.all(s2 > 0) and np.all(np.isfinite(v) & (v > 0)):
                p[k] = bartlett_p_value(s2, v)
                ratio[k] = float(np.sqrt(s2.max() / s2.min()))
    tested = int(np.isfinite(p).sum())
    if not tested:
        return Stationarity(None, windows, p, ratio, 0, float(false_alarm), float(min_ratio), None)
    moved = np.isfinite(p) & (ratio > min_ratio)
    worst = int(np.nanargmin(np.where(moved, p, np.nan))) if moved.any() else int(np.nanargmin(p))
    stationary = not (moved[worst] and p[worst] < false_alarm / tested)
    return Stationarity(stationary, windows, p, ratio, tested, float(false_alarm), float(min_ratio), worst)


def bartlett_p_value(s2, nu):
    """Bartlett's test that variances `s2` with degrees of freedom `nu` share one value: its p-value.

    ``M = N ln(s_p^2) - sum nu_i ln(s_i^2)``, ``N = sum nu_i``, ``s_p^2 = sum nu_i s_i^2 / N``, divided by
    ``C = 1 + (sum 1/nu_i - 1/N) / (3 (k - 1))``; chi-square with k - 1 degrees of freedom under the null
    (Bartlett 1937; NIST/SEMATECH e-Handbook 1.3.5.7).

    Parameters
    ----------
    s2 : ndarray, shape (k,)
        Variances, > 0.
    nu : ndarray, shape (k,)
        Their degrees of freedom (need not be whole), > 0.

    Returns
    -------
    float
    """
    s2, nu = np.asarray(s2, dtype=np.float64), np.asarray(nu, dtype=np.float64)
    k = s2.size
    total = nu.sum()
    pooled = np.dot(nu, s2) / total
    m = total * np.log(pooled) - np.dot(nu, np.log(s2))
    c = 1.0 + (np.sum(1.0 / nu) - 1.0 / total) / (3.0 * (k - 1))
    return float(special.chdtrc(k - 1, max(m / c, 0.0)))

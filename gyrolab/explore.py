"""The logic behind ``notebooks/explore.ipynb``: explore a log by hand, with caching.

A researcher moves the log, the axis, the Kalman filter's Q and R, the tau grid
and the fit method, and three panels answer: the time series before and after
the filter, the Allan deviation with its fitted noise terms (eq. 14), and the
filter's error on the rate table against the commanded rate. The notebook only
wires widgets to :class:`Explorer`; everything that computes or draws lives
here and is unit-tested (tests/test_explore.py).

Why a class: the state is real. Reading a 3-hour log and its Allan deviation
cost far more than filtering it, so :class:`Explorer` caches each stage under
the settings it depends on, and a change re-runs only the stages downstream of
it:

================================  ===============================================
stage (``Explorer.counts`` key)    depends on
================================  ===============================================
``"load"``                         the log
``"prepare"``                      log, axis (eq. 6, or eq. 5 for a rate-table log)
``"allan"``                        log, axis, tau grid, per_decade, overlapping
``"fit"``                          the above + fit method and terms
``"filter"``                       log, axis, Q, R
``"allan_filtered"``               log, axis, Q, R, tau grid, per_decade, overlapping
``"table"``                        Q, R (the rate-table log, its axis, the static log)
================================  ===============================================

so a change of Q or R re-runs the filter (and the filtered curve and the rate-table
error), never the unfiltered Allan deviation or the fit; a change of fit method only
re-fits; a change of tau grid re-runs the Allan deviations and the fit but does not
re-read or re-filter the log. A change of log or axis re-derives Q and R from the
new series' noise terms (:meth:`Explorer.identified_qr`) unless the same change
sets them, and :attr:`Explorer.note` says which it did. ``Explorer.counts`` counts every computation, so the
tests can check that the cache really avoids them.

What is analysed (the paper's pipeline, docs/method.md):

- a static log (no commanded-rate reference): the random error S = rate - J of eq. 6,
  J the record's mean; the reference is 0;
- a rate-table log: the rate compensated with eq. 5 (bias J from the static log,
  temperature and acceleration terms from the log's own sensors); the reference is
  the table's commanded rate on the table axis (0 on the others). The Allan
  deviation is that of the error, compensated rate minus reference.

Drawing: :func:`draw_series`, :func:`draw_allan` and :func:`draw_table` draw a
:class:`View` into given axes and return the artists they made; given those
artists back, they update them in place instead (what :class:`Panels` does at
every change, because re-creating axes is slower than drawing the data). Long
series are reduced to their min/max envelope (:func:`envelope`) so a redraw stays
fast on a 3-hour log without hiding a single spike.
"""

from __future__ import annotations

import math
import io
import time
from collections import Counter, OrderedDict
from dataclasses import dataclass, replace
from numbers import Integral
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from . import allan, components, kalman, model, tuning
from ._lazy import lazy_import
from ._validate import as_samples, choice, positive
from .errors import GyrolabError, InputError
from .evaluate import tracking_error
from .paths import resolve
from .plotting import fast_log_ticks, style_context  # noqa: F401 (fast_log_ticks re-exported)
from .units import NAMES

widgets = lazy_import("ipywidgets")  # only the interactive notebook's Controls need it

__all__ = [
    "DEFAULT_LOGS",
    "TAU_GRIDS",
    "FIT_METHODS",
    "SLIDERS",
    "Settings",
    "Prepared",
    "TableRun",
    "View",
    "Redraw",
    "Explorer",
    "Panels",
    "Controls",
    "envelope",
    "fast_log_ticks",
    "draw_series",
    "draw_allan",
    "draw_table",
]

#: The project's raw logs by the name the log picker shows (project-relative paths).
DEFAULT_LOGS = {
    "static_short": "data/raw/static_short.csv",
    "static_long": "data/raw/static_long.csv",
    "ratetable": "data/raw/ratetable.csv",
}
#: Tau grids offered (see :func:`gyrolab.allan.allan_deviation`).
TAU_GRIDS = ("log", "octave", "paper")
#: Noise-term fits offered: :func:`gyrolab.allan.fit_noise_terms`'s methods, or none.
FIT_METHODS = ("gmm", "nnls", "ols", "none")
_TERMS = tuple(NAMES)  # eq. 14's terms, IEEE Std 952 symbols, in units.NAMES' order
#: The Q and R sliders: (log10 of the lowest value, log10 of the highest, step in decades).
#: Q spans the static logs' identified Q (1e-8 .. 1e-6) up to the rate table's (1e-3 .. 1e-2),
#: R the white noise of MEMS gyros sampled at 1-1000 Hz; a 0.05-decade step is a 12 % change.
SLIDERS = {"q": (-10.0, 0.0, 0.05), "r": (-6.0, 0.0, 0.05)}
_AXES = ("x", "y", "z")
_COLORS = {"raw": "0.55", "filtered": "C3", "smoothed": "C2", "reference": "k", "fit": "k"}


# ---------------------------------------------------------------------- data


@dataclass(frozen=True)
class Settings:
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
    """

    log: str
    axis: str = "x"
    q: float = 1e-6
    r: float = 1e-3
    taus: str = "log"
    per_decade: int = 10
    overlapping: bool = True
    fit_method: str = "gmm"
    terms: tuple = _TERMS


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
    """What the three panels show for one set of :class:`Settings`.

    Attributes
    ----------
    settings : Settings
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

    settings: Settings
    series: Prepared
    filtered: object
    lowpass: object
    allan: object
    allan_filtered: object
    fit: object
    table: object


@dataclass(frozen=True)
class Redraw:
    """What :meth:`Explorer.apply` did for one change of the widgets.

    Attributes
    ----------
    png : bytes or None
        The redrawn panels; None when the change was refused.
    recomputed : dict of str -> int
        Stages computed for this change (keys of ``Explorer.counts``); empty
        when everything came from the cache.
    seconds : float
        Wall time of the change, computation and rendering. [s]
    error : str or None
        Why the change was refused, else None.
    """

    png: bytes | None
    recomputed: dict
    seconds: float
    error: str | None
    note: str | None = None

    @property
    def status(self):
        """One line for the notebook's status label."""
        if self.error is not None:
            return f"not changed: {self.error}"
        ran = ", ".join(f"{k}" + (f" x{v}" if v > 1 else "") for k, v in self.recomputed.items())
        note = f"{self.note}; " if self.note else ""
        return f"{note}redrawn in {self.seconds:.2f} s; recomputed: {ran or 'nothing (all cached)'}"


class _LRU:
    """A small least-recently-used cache (private)."""

    def __init__(self, size):
        self.size = size
        self.data = OrderedDict()

    def get(self, key, make):
        if key in self.data:
            self.data.move_to_end(key)
            return self.data[key]
        value = make()
        self.data[key] = value
        while len(self.data) > self.size:
            self.data.popitem(last=False)
        return value

    def clear(self):
        self.data.clear()


# ------------------------------------------------------------------ explorer


class Explorer:
    """Cached computations behind the interactive explorer.

    Parameters
    ----------
    logs : dict of str -> str, Path or ImuLog, optional
        The logs offered, by name: a raw log's path (absolute or relative to the
        project folder) or an already read :class:`gyrolab.io.ImuLog`.
        Default :data:`DEFAULT_LOGS`, those of them that exist.
    log : str, optional
        The log shown first; default the first of `logs`.
    axis : {"x", "y", "z"}
        Gyro axis.
    q, r : float or None
        Q [(deg/s)^2 per step] and R [(deg/s)^2] of the filter; None takes them
        from the noise terms identified on the first log (:meth:`identified_qr`).
    taus : {"log", "octave", "paper"}
        Tau grid.
    per_decade : int
        Points per decade of the ``"log"`` grid.
    overlapping : bool
        Overlapping Allan estimator (recommended) or the paper's eq. 13.
    fit_method : {"gmm", "nnls", "ols", "none"}
        Noise-term fit.
    terms : sequence of str
        Terms of the fit (IEEE Std 952 symbols).
    static_log : str or None
        Name of the static log whose mean gives the bias J of eq. 5 for
        rate-table logs; default ``"static_short"`` if offered, else the first
        log without a reference.
    table_log : str or None
        Name of the rate-table log of the third panel; default ``"ratetable"``
        if offered, else the first log with a reference; None if there is none.
    table_axis : {"x", "y", "z"}
        The axis about which the table turns (the reference applies to it).
    filtered_allan : bool
        Also compute the Allan deviation of the filtered series (re-run at every
        Q or R change; on the 3-hour log, 1.08e5 samples, it took 0.05-0.2 s on
        a 2-core machine, most of it the confidence intervals).
    cache_size : int
        How many results each of the Q/R-dependent caches keeps (>= 1).

    Attributes
    ----------
    counts : collections.Counter
        How many times each stage was computed (keys in the module docstring).
    logs : dict
        The logs offered.
    note : str or None
        What the last :meth:`update` did to Q and R when it changed the log or
        the axis (re-derived them, or kept them and why); None otherwise.

    Raises
    ------
    GyrolabError
        If no log is given or found, or a setting is out of range.
    """

    def __init__(self, logs=None, *, log=None, axis="x", q=None, r=None, taus="log", per_decade=10,
                 overlapping=True, fit_method="gmm", terms=_TERMS, static_log=None,
                 table_log=None, table_axis="x", filtered_allan=True, cache_size=8):
        if logs is None:
            logs = {k: v for k, v in DEFAULT_LOGS.items() if resolve(v).is_file()}
            if not logs:
                raise GyrolabError(
                    "none of the project's raw logs (data/raw/*.csv) exists; "
                    "regenerate them with `make data`, or pass logs={name: path}"
                )
        if not isinstance(logs, dict) or not logs:
            raise GyrolabError("logs must be a non-empty dict of name -> raw log path or ImuLog")
        if isinstance(cache_size, bool) or not isinstance(cache_size, Integral) or cache_size < 1:
            raise GyrolabError(f"cache_size must be a whole number >= 1, got {cache_size!r}")
        self.logs = dict(logs)
        self.note = None
        self.counts = Counter()
        self._raw = {}
        self._prepared = {}
        self._allan = {}
        self._fit = {}
        self._filter = _LRU(cache_size)
        self._allan_filtered = _LRU(cache_size)
        self._table = _LRU(cache_size)
        self.filtered_allan = bool(filtered_allan)
        self.table_axis = choice(table_axis, _AXES, "table_axis")
        self.static_log = self._pick_log(static_log, "static_short", want_reference=False, what="static_log")
        self.table_log = self._pick_log(table_log, "ratetable", want_reference=True, what="table_log")
        first = next(iter(self.logs)) if log is None else log
        provisional = Settings(log=first, axis=axis, taus=taus, per_decade=per_decade,
                               overlapping=overlapping, fit_method=fit_method, terms=tuple(terms))
        self._settings = self._check(provisional)
        if q is None or r is None:
            q_id, r_id = self.identified_qr()
            q = q_id if q is None else q
            r = r_id if r is None else r
        self._settings = self._check(replace(self._settings, q=q, r=r))

    # ----------------------------------------------------------- settings

    @property
    def settings(self):
        """The current :class:`Settings`."""
        return self._settings

    def _pick_log(self, name, default, *, want_reference, what):
        if name is not None:
            choice(name, tuple(self.logs), what)
            return name
        if default in self.logs:
            return default
        for key in self.logs:
            if (self._raw_log(key).reference is not None) == want_reference:
                return key
        return None

    def _check(self, s):
        choice(s.log, tuple(self.logs), "log")
        choice(s.axis, _AXES, "axis")
        positive(s.q, "q", "(deg/s)^2 per step")
        positive(s.r, "r", "(deg/s)^2")
        choice(s.taus, TAU_GRIDS, "tau grid")
        if isinstance(s.per_decade, bool) or not isinstance(s.per_decade, Integral) or s.per_decade < 1:
            raise GyrolabError(f"per_decade must be a whole number >= 1 [points per decade], got {s.per_decade!r}")
        if not isinstance(s.overlapping, (bool, np.bool_)):
            raise GyrolabError(f"overlapping must be True or False, got {s.overlapping!r}")
        choice(s.fit_method, FIT_METHODS, "fit method")
        terms = tuple(t for t in _TERMS if t in s.terms)  # canonical order
        for t in s.terms:
            choice(t, _TERMS, "noise term")
        if not terms:
            raise GyrolabError("terms is empty; choose some of 'Q', 'N', 'B', 'K', 'R'")
        return replace(s, q=float(s.q), r=float(s.r), per_decade=int(s.per_decade),
                       overlapping=bool(s.overlapping), terms=terms)

    def update(self, **changes):
        """Change some settings and return the new :class:`View`.

        Parameters
        ----------
        **changes
            Any fields of :class:`Settings` (log, axis, q, r, taus, per_decade,
            overlapping, fit_method, terms). A change of log or axis without q
            and r re-derives them from the new series' noise terms
            (:meth:`identified_qr`); where those give none (no white noise, no
            K or B found), Q and R are kept, and :attr:`note` says so.

        Returns
        -------
        View

        Raises
        ------
        GyrolabError
            For an unknown field or a value out of range; the settings are then
            left as they were.
        """
        unknown = set(changes) - set(Settings.__dataclass_fields__)
        if unknown:
            raise GyrolabError(
                f"unknown setting(s) {', '.join(sorted(unknown))}; "
                f"choose from {', '.join(Settings.__dataclass_fields__)}"
            )
        old = self._settings
        new = self._check(replace(old, **changes))
        note = None
        moved = (new.log, new.axis) != (old.log, old.axis)
        if moved and "q" not in changes and "r" not in changes:
            self._settings = new
            try:
                q, r = self.identified_qr()
            except GyrolabError as exc:
                note = f"Q and R kept ({exc})"
            else:
                new = replace(new, q=q, r=r)
                note = f"Q and R re-derived from the noise terms of {new.log!r}, axis {new.axis}"
            finally:
                self._settings = old
        self._settings = new
        self.note = note
        return self.view()

    def clear_cache(self):
        """Forget every cached result (the logs are re-read on the next view)."""
        for cache in (self._raw, self._prepared, self._allan, self._fit):
            cache.clear()
        for cache in (self._filter, self._allan_filtered, self._table):
            cache.clear()

    # -------------------------------------------------------------- stages

    def _raw_log(self, name):
        if name not in self._raw:
            source = self.logs[name]
            if isinstance(source, (str, Path)):
                from .paper import load_log  # raw logs, or any format gyrolab.io reads

                self.counts["load"] += 1
                self._raw[name] = load_log(source)
            else:
                for attr in ("dt", "time", "rate", "reference", "temperature", "accel_g"):
                    if not hasattr(source, attr):
                        raise GyrolabError(
                            f"log {name!r} is a {type(source).__name__}, which has no {attr!r}; "
                            "pass a raw log's path or a gyrolab.io.ImuLog"
                        )
                self._raw[name] = source
        return self._raw[name]

    def prepared(self, log=None, axis=None):
        """The analysed series of a log and axis (default: the current ones).

        Returns
        -------
        Prepared
        """
        log = self._settings.log if log is None else log
        axis = self._settings.axis if axis is None else axis
        key = (log, axis)
        if key not in self._prepared:
            raw = self._raw_log(log)
            self.counts["prepare"] += 1
            rate = as_samples(raw.rate(axis), f"log {log!r}, {axis} axis", min_len=4)
            time = np.asarray(raw.time, dtype=np.float64)
            if raw.reference is None:
                split = model.split_zero_offset(rate)
                values, offset = split.random, split.constant
                reference = np.zeros_like(values)
                text = f"{log}, {axis} axis: S = rate - J (eq. 6), J = {offset:.4f} deg/s"
            else:
                if self.static_log is None:
                    raise GyrolabError(
                        f"log {log!r} is a rate-table run: its bias J comes from a static log, and none is offered; "
                        "add one to logs or pass static_log"
                    )
                offset = self.prepared(self.static_log, axis).offset
                values = model.compensate(rate, offset, raw.temperature, raw.accel_g(axis))
                reference = (np.asarray(raw.reference, dtype=np.float64) if axis == self.table_axis
                             else np.zeros_like(values))
                text = (f"{log}, {axis} axis: rate compensated with eq. 5 "
                        f"(J = {offset:.4f} deg/s from {self.static_log})")
            for a in (time, values, reference):
                a.flags.writeable = False
            self._prepared[key] = Prepared(log, axis, time, float(raw.dt), values, reference, float(offset), text)
        return self._prepared[key]

    def _allan_key(self, s):
        per_decade = s.per_decade if s.taus == "log" else None
        return (s.log, s.axis, s.taus, per_decade, s.overlapping)

    def _allan_of(self, values, dt, s):
        return allan.allan_deviation(values, dt, taus=s.taus, per_decade=s.per_decade,
                                     overlapping=s.overlapping)

    def allan(self):
        """Allan deviation of the current series' error (cached per log, axis and tau grid).

        Returns
        -------
        gyrolab.allan.AllanResult
        """
        return self._allan_for(self._settings)

    def _allan_for(self, s):
        key = self._allan_key(s)
        if key not in self._allan:
            p = self.prepared()
            self.counts["allan"] += 1
            self._allan[key] = self._allan_of(p.rate - p.reference, p.dt, s)
        return self._allan[key]

    def fit(self, method=None, terms=None):
        """Noise-term fit (eq. 14) of :meth:`allan` (cached per curve, method and terms).

        Parameters
        ----------
        method : {"gmm", "nnls", "ols", "none"}, optional
            Default: the current setting. The GMM's moments are overlapping
            Allan variances (their covariance is what it computes): with the
            paper's non-overlapping curve shown, "gmm" fits the overlapping
            curve of the same series and grid. It also considers a
            Gauss-Markov term (``"GM"``) beside `terms`.
        terms : sequence of str, optional
            Default: the current setting.

        Returns
        -------
        gyrolab.allan.NoiseFit or None
            None for ``"none"``.
        """
        s = self._settings
        method = s.fit_method if method is None else choice(method, FIT_METHODS, "fit method")
        terms = s.terms if terms is None else self._check(replace(s, terms=tuple(terms))).terms
        if method == "none":
            return None
        key = self._allan_key(s) + (method, terms)
        if key not in self._fit:
            gmm = method == "gmm"
            result = self._allan_for(replace(s, overlapping=True) if gmm else s)
            self.counts["fit"] += 1
            self._fit[key] = allan.fit_noise_terms(result, method=method, terms=terms + (("GM",) if gmm else ()))
        return self._fit[key]

    def identified_qr(self):
        """Q and R from the noise terms identified on the current log and axis.

        The GMM fit (N, B, K and the Gauss-Markov candidates) of :meth:`allan` through
        :func:`gyrolab.tuning.qr_from_fit` (the same rule as the report and the
        command line).

        Returns
        -------
        q : float
            [(deg/s)^2 per step]
        r : float
            [(deg/s)^2]
        """
        try:
            q, r, _, _ = tuning.qr_from_fit(self.fit("gmm", ("N", "B", "K")), self.allan())
        except GyrolabError as exc:
            raise GyrolabError(f"log {self._settings.log!r}: {exc}") from None
        return q, r

    def filtered(self):
        """The Kalman filter (eqs. 7-12) of the current series with the current Q and R.

        Returns
        -------
        gyrolab.kalman.KalmanResult
        """
        s = self._settings

        def run():
            self.counts["filter"] += 1
            return kalman.kalman_filter(self.prepared().rate, s.q, s.r)

        return self._filter.get((s.log, s.axis, s.q, s.r), run)

    def allan_filtered(self):
        """Allan deviation of the filtered series' error, or None if switched off.

        Returns
        -------
        gyrolab.allan.AllanResult or None
        """
        if not self.filtered_allan:
            return None
        s = self._settings

        def run():
            est = self.filtered().estimate
            p = self.prepared()
            self.counts["allan_filtered"] += 1
            return self._allan_of(est - p.reference, p.dt, s)

        return self._allan_filtered.get(self._allan_key(s) + (s.q, s.r), run)

    def table(self):
        """The filter and the RTS smoother on the rate-table log, with the current Q and R.

        Returns
        -------
        TableRun or None
            None when the explorer has no rate-table log.
        """
        if self.table_log is None:
            return None
        s = self._settings

        def run():
            p = self.prepared(self.table_log, self.table_axis)
            self.counts["table"] += 1
            smooth = kalman.rts_smoother(p.rate, s.q, s.r)
            filtered = smooth.filtered.estimate
            errors = {"compensated": tracking_error(p.rate, p.reference, p.dt)}
            for name, values in (("filtered", filtered), ("smoothed", smooth.estimate)):
                # the lag of a filter's output behind its own input (gyrolab.evaluate)
                errors[name] = tracking_error(values, p.reference, p.dt, filter_input=p.rate)
            return TableRun(p.time, p.reference, p.rate, filtered, smooth.estimate, errors)

        return self._table.get((s.q, s.r), run)

    def view(self):
        """Everything the panels show for the current settings (computed or cached).

        Returns
        -------
        View
        """
        s = self._settings
        return View(
            settings=s,
            series=self.prepared(),
            filtered=self.filtered(),
            lowpass=kalman.equivalent_lowpass(s.q, s.r, self.prepared().dt),
            allan=self.allan(),
            allan_filtered=self.allan_filtered(),
            fit=self.fit(),
            table=self.table(),
        )

    # ------------------------------------------------------------- drawing

    def draw(self, panels=None, *, max_points=1600):
        """Draw the current view into :class:`Panels` (a new figure when None).

        Parameters
        ----------
        panels : Panels, optional
            Panels to redraw in place (the fast path: their artists are updated,
            not re-created); new ones when None.
        max_points : int
            Longest series drawn as is; longer ones are drawn as their min/max
            envelope (:func:`envelope`). The default, 1600, is two points per
            pixel column of the time-series panel at 80-100 dpi, all a min/max
            envelope needs.

        Returns
        -------
        Panels
        """
        panels = Panels() if panels is None else panels
        return panels.update(self.view(), max_points=max_points)

    def png(self, panels, *, dpi=80, max_points=1600):
        """Redraw `panels` with the current view and render them as PNG bytes.

        What the notebook's image widget shows after every change.

        Parameters
        ----------
        panels : Panels
            From :meth:`draw`; reused from call to call.
        dpi : float
            Resolution. [dots per inch]
        max_points : int
            See :meth:`draw`.

        Returns
        -------
        bytes
            A PNG image.
        """
        return self.draw(panels, max_points=max_points).png(dpi=dpi)

    def apply(self, panels, *, dpi=80, max_points=1600, **changes):
        """The widget callback: change settings, redraw, say what was recomputed.

        Parameters
        ----------
        panels : Panels
            From :meth:`draw`; redrawn in place.
        dpi : float
            Resolution of the PNG. [dots per inch]
        max_points : int
            See :meth:`draw`.
        **changes
            Settings to change, as for :meth:`update`.

        Returns
        -------
        Redraw
            The PNG (None if the change was refused), which stages ran, the
            time taken and, for a refused change, the error message; the
            settings are then left as they were.
        """
        before = Counter(self.counts)
        start = time.perf_counter()
        try:
            self.update(**changes)
            png = self.png(panels, dpi=dpi, max_points=max_points)
        except GyrolabError as exc:  # a refused setting: shown to the user, nothing changed
            return Redraw(None, {}, time.perf_counter() - start, str(exc))
        ran = {k: v - before.get(k, 0) for k, v in self.counts.items() if v - before.get(k, 0)}
        return Redraw(png, ran, time.perf_counter() - start, None, self.note)


# ------------------------------------------------------------------ drawing


class Panels:
    """The explorer's three panels on one figure, redrawn in place.

    Drawing into existing artists (new data, new labels) instead of clearing
    the axes keeps a redraw fast: clearing an axes re-creates its ticks, and
    that alone cost more than drawing the data (measured on a 2-core machine).

    Parameters
    ----------
    figsize : (float, float)
        Figure size. [in]

    Attributes
    ----------
    figure : matplotlib Figure
    axes : tuple of 3 Axes
        Time series, Allan deviation, rate-table error.
    artists : list of 3 dict
        What :func:`draw_series`, :func:`draw_allan` and :func:`draw_table`
        made (None before the first :meth:`update`).
    """

    def __init__(self, figsize=(9.0, 8.0)):
        # Not a pyplot figure: a notebook's inline backend would show it again at
        # the end of every cell, and pyplot would keep every one alive. Fixed
        # margins, not constrained layout: re-solving the layout at every redraw
        # tripled the Allan panel's drawing time.
        with style_context():  # the package's rcParams (gyrolab.plotting.STYLE), for this figure only
            fig = Figure(figsize=figsize)
            # top leaves room for the series panel's two-line title
            grid = fig.add_gridspec(2, 2, height_ratios=[1.0, 1.25], left=0.08, right=0.98, bottom=0.07,
                                    top=0.93, wspace=0.22, hspace=0.32)
            self.axes = (fig.add_subplot(grid[0, :]), fig.add_subplot(grid[1, 0]), fig.add_subplot(grid[1, 1]))
        self.figure = fig
        self.artists = [None, None, None]

    def update(self, view, *, max_points=1600):
        """Show `view` (a :class:`View`) in the three panels.

        Returns
        -------
        Panels
            self.
        """
        ax_series, ax_allan, ax_table = self.axes
        self.artists[0] = draw_series(ax_series, view, max_points=max_points, artists=self.artists[0])
        self.artists[1] = draw_allan(ax_allan, view, artists=self.artists[1])
        self.artists[2] = draw_table(ax_table, view, max_points=max_points, artists=self.artists[2])
        return self

    def png(self, *, dpi=80):
        """Render the figure as PNG bytes (light compression, no tight bounding box).

        A notebook's inline display draws a figure twice (once to find its
        tight bounding box) and compresses it hard; rendering here once, with
        zlib level 1, halves a redraw's time.

        Parameters
        ----------
        dpi : float
            Resolution. [dots per inch]

        Returns
        -------
        bytes
        """
        buf = io.BytesIO()
        self.figure.savefig(buf, format="png", dpi=dpi, pil_kwargs={"compress_level": 1},
                            metadata={"Software": None})
        return buf.getvalue()


class Controls:
    """The explorer's widgets wired to an :class:`Explorer`: what ``notebooks/explore.ipynb`` shows.

    Each widget changes one setting through :meth:`Explorer.apply`. After every
    change the widgets are set back to the explorer's settings (without a
    second redraw), so they never disagree with the panels: a refused change
    (an empty term selection, say) snaps its widget back and the status line
    says why; a change of log re-derives Q and R and moves their sliders.
    Q and R sliders are logarithmic (:data:`SLIDERS`).

    Parameters
    ----------
    explorer : Explorer
    panels : Panels
        From :meth:`Explorer.draw`; redrawn in place.
    dpi : float
        Resolution of the panels. [dots per inch]
    png : bytes, optional
        The image shown first; default the panels as they are.

    Attributes
    ----------
    widgets : dict of str -> ipywidgets widget
        One per setting: log, axis, fit_method, q, r, taus, per_decade, terms.
    from_fit : ipywidgets.Button
        Sets Q and R to :meth:`Explorer.identified_qr`.
    status : ipywidgets.Label
        What the last change did.
    image : ipywidgets.Image
        The panels.
    ui : ipywidgets.VBox
        Everything, laid out, to ``display``.
    """

    def __init__(self, explorer, panels, *, dpi=80, png=None):
        self.explorer, self.panels, self.dpi = explorer, panels, dpi
        s = explorer.settings
        wide = widgets.Layout(width="640px")  # a track of ~420 px: ~40 px per decade of Q
        label = {"description_width": "80px"}

        def log_slider(name, description):
            low, high, step = SLIDERS[name]
            return widgets.FloatLogSlider(value=getattr(s, name), base=10, min=low, max=high, step=step,
                                          description=description, readout_format=".2e",
                                          continuous_update=False, layout=wide, style=label)

        self.widgets = {
            "log": widgets.Dropdown(options=list(explorer.logs), value=s.log, description="log"),
            "axis": widgets.Dropdown(options=list(_AXES), value=s.axis, description="axis"),
            "fit_method": widgets.Dropdown(options=list(FIT_METHODS), value=s.fit_method, description="fit"),
            "q": log_slider("q", "Q [(°/s)²]"),
            "r": log_slider("r", "R [(°/s)²]"),
            "taus": widgets.Dropdown(options=list(TAU_GRIDS), value=s.taus, description="tau grid"),
            "per_decade": widgets.IntSlider(value=s.per_decade, min=3, max=30, description="per decade",
                                            continuous_update=False),
            "terms": widgets.SelectMultiple(options=list(_TERMS), value=s.terms, rows=len(_TERMS),
                                            description="terms"),
        }
        self.from_fit = widgets.Button(description="Q, R from the fit")
        self.status = widgets.Label()
        self._holding = False  # True while the widgets are set from the settings: no redraw
        self._show_settings()  # Q or R off the sliders' default scale widen it
        self.image = widgets.Image(value=png if png is not None else panels.png(dpi=dpi), format="png")
        for name, w in self.widgets.items():
            w.observe(lambda change, name=name: self.change(**{name: change["new"]}), names="value")
        self.from_fit.on_click(lambda _button: self.set_from_fit())
        w = self.widgets
        self.ui = widgets.VBox([
            widgets.HBox([w["log"], w["axis"], w["fit_method"]]),
            widgets.HBox([w["q"], self.from_fit]),
            w["r"],
            widgets.HBox([w["taus"], w["per_decade"], w["terms"]]),
            self.status,
            self.image,
        ])

    def change(self, **changes):
        """Apply a change as a widget would: redraw, report, and show the settings in the widgets.

        Returns
        -------
        Redraw
            What :meth:`Explorer.apply` returned (None while the widgets are
            being set from the settings).
        """
        if self._holding:
            return None
        done = self.explorer.apply(self.panels, dpi=self.dpi, **changes)
        self._show_settings()
        self.status.value = done.status
        if done.png is not None:
            self.image.value = done.png
        return done

    def set_from_fit(self):
        """Set Q and R from the noise terms identified on the current log (the button)."""
        try:
            q, r = self.explorer.identified_qr()
        except GyrolabError as exc:  # shown to the user; the sliders stay where they are
            self.status.value = f"not changed: {exc}"
            return None
        return self.change(q=q, r=r)

    def _show_settings(self):
        s = self.explorer.settings
        self._holding = True
        try:
            for name, w in self.widgets.items():
                value = getattr(s, name)
                if name in SLIDERS:  # a value off the slider's scale widens it rather than being clipped
                    w.min = min(w.min, math.floor(math.log10(value)))
                    w.max = max(w.max, math.ceil(math.log10(value)))
                if w.value != value:
                    w.value = value
        finally:
            self._holding = False


def envelope(t, y, max_points=1600):
    """Reduce a long series to its min/max envelope, for plotting.

    The series is cut into about ``max_points // 2`` consecutive buckets; each
    contributes its smallest and its largest sample, in time order. A line
    through them covers exactly the range the full series covers in each
    bucket, so no spike disappears, at a fraction of the drawing cost.

    Parameters
    ----------
    t : array_like, shape (n,)
        Time. [s]
    y : array_like, shape (n,)
        Values, e.g. a rate. [deg/s]
    max_points : int
        Largest number of points returned (>= 4).

    Returns
    -------
    t, y : ndarray
        The series itself when ``n <= max_points``, else the envelope (at most
        `max_points` points).

    Raises
    ------
    InputError
        If `t` and `y` are not 1-D arrays of one length.
    GyrolabError
        If `max_points` is not a whole number >= 4.
    """
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if t.shape != y.shape or t.ndim != 1:
        raise InputError(f"t has shape {t.shape} but y has shape {y.shape}", "pass two 1-D arrays of one length")
    if isinstance(max_points, bool) or not isinstance(max_points, Integral) or max_points < 4:
        raise GyrolabError(f"max_points must be a whole number >= 4, got {max_points!r}")
    n = y.size
    if n <= max_points:
        return t, y
    size = math.ceil(n / (max_points // 2))
    buckets = math.ceil(n / size)
    pad = buckets * size - n
    yy = np.concatenate([y, np.full(pad, np.nan)]).reshape(buckets, size)
    i_min = np.nanargmin(yy, axis=1)
    i_max = np.nanargmax(yy, axis=1)
    base = np.arange(buckets) * size
    idx = np.column_stack([base + np.minimum(i_min, i_max), base + np.maximum(i_min, i_max)]).ravel()
    return t[idx], y[idx]


def _line(ax, artists, key, **style):
    """The Line2D `key` of `artists`, made (empty) on first use."""
    if key not in artists:
        (artists[key],) = ax.plot([], [], **style)
    return artists[key]


def _show(line, x, y, label):
    line.set_data(x, y)
    line.set_label(label)
    line.set_visible(True)


def _hide(line):
    line.set_data([], [])
    line.set_visible(False)


def _legend(ax, artists, keys, **kw):
    handles = [artists[k] for k in keys if k in artists and artists[k].get_visible()]
    ax.legend(handles=handles, labels=[h.get_label() for h in handles], **kw)


def _term_label(term):
    value, unc, unit = term.in_units("datasheet")
    if value is None:
        return f"{term.symbol}: undefined (A_{term.power} < 0)"
    if unc is None:
        return f"{term.symbol} = {value:.3g} {unit}"
    return f"{term.symbol} = {value:.3g} ± {unc:.2g} {unit}"


def _rescale(ax):
    ax.relim(visible_only=True)
    ax.autoscale_view()


def draw_series(ax, view, max_points=1600, artists=None):
    """Time-series panel: the analysed series, the filter's estimate and the reference.

    Parameters
    ----------
    ax : matplotlib Axes
    view : View
    max_points : int
        See :func:`envelope`.
    artists : dict, optional
        What an earlier call on the same `ax` returned: those artists are given
        the new data instead of being re-created.

    Returns
    -------
    dict of str -> Line2D
        ``"raw"``, ``"filtered"``, ``"reference"`` (hidden unless the log has a
        moving-table reference).
    """
    first = artists is None
    artists = {} if first else artists
    p, kf, lp = view.series, view.filtered, view.lowpass
    raw = _line(ax, artists, "raw", lw=0.6, color=_COLORS["raw"])
    filt = _line(ax, artists, "filtered", lw=1.0, color=_COLORS["filtered"])
    ref = _line(ax, artists, "reference", lw=1.0, color=_COLORS["reference"])
    _show(raw, *envelope(p.time, p.rate, max_points), "before the filter")
    _show(filt, *envelope(p.time, kf.estimate, max_points), f"Kalman filter, steady gain K = {kf.steady_gain:.3g}")
    if p.has_reference:
        _show(ref, p.time, p.reference, "commanded rate")
    else:
        _hide(ref)
    if first:
        ax.set_xlabel("time [s]")
        ax.set_ylabel("rate [deg/s]")
    # two lines: the rate-table log's description alone fills the panel's width
    ax.set_title(f"{p.description}\nQ = {view.settings.q:.3g}, R = {view.settings.r:.3g} (deg/s)^2, "
                 f"filter time constant {lp.time_constant:.3g} s", fontsize=9)
    _rescale(ax)
    _legend(ax, artists, ("raw", "filtered", "reference"), loc="upper right", fontsize=8)
    return artists


def draw_allan(ax, view, artists=None):
    """Allan panel: deviation with its confidence band, the filtered curve and the fit (eq. 14).

    Parameters
    ----------
    ax : matplotlib Axes
    view : View
    artists : dict, optional
        What an earlier call on the same `ax` returned, to update in place.

    Returns
    -------
    dict of str -> artist
        ``"allan"``, ``"band"`` (a PolyCollection, re-made each call),
        ``"allan_filtered"``, ``"fit"`` and ``"term <key>"`` per component of the
        fit (:meth:`gyrolab.allan.NoiseFit.components`: ``"term N"``, ``"term GM1"``,
        ``"term LP"``, ...; colours by kind, :mod:`gyrolab.components`);
        lines with nothing to show are hidden.
    """
    first = artists is None
    artists = {} if first else artists
    if first:
        fast_log_ticks(ax)
        ax.set_xlabel("cluster time tau [s]")
        ax.set_ylabel("Allan deviation sigma(tau) [deg/s]")
        ax.grid(True, which="major", alpha=0.4)
        ax.grid(True, which="minor", alpha=0.12)
    res = view.allan
    line = _line(ax, artists, "allan", marker="o", ms=2.5, lw=1.0, color="C0")
    _show(line, res.tau, res.deviation, f"before the filter ({res.confidence:.0%} band)")
    if "band" in artists:
        artists["band"].remove()
    artists["band"] = ax.fill_between(res.tau, res.ci_low, res.ci_high, color="C0", alpha=0.2, lw=0)
    lows, highs = [res.ci_low], [res.ci_high]

    filt = _line(ax, artists, "allan_filtered", ls="--", lw=1.0, color=_COLORS["filtered"])
    if view.allan_filtered is not None:
        rf = view.allan_filtered
        _show(filt, rf.tau, rf.deviation, "after the filter")
        lows.append(rf.deviation)
    else:
        _hide(filt)

    fit = view.fit
    fit_line = _line(ax, artists, "fit", lw=1.2, color=_COLORS["fit"])
    shown = []  # the component keys in the legend, in the model's order
    if fit is None:
        _hide(fit_line)
    else:
        tau = np.geomspace(res.tau[0], res.tau[-1], 200)
        var = fit.predict_variance(tau)
        ok = var > 0
        dev = np.full(tau.shape, np.nan)  # an OLS fit can go negative: no deviation there
        dev[ok] = np.sqrt(var[ok])
        note = "" if ok.all() else f", sigma^2 < 0 on {np.count_nonzero(~ok)} of {ok.size} taus"
        _show(fit_line, tau, dev, f"fit ({fit.method}){note}")
        parts = fit.components(tau)
        for key, (comp, curve) in parts.items():
            line = _line(ax, artists, f"term {key}", ls=":", lw=1.0, color=components.color(key, comp.kind))
            term = fit.terms.get(key)
            # a term's own label (with its 1 sigma) where the component is the whole term: N's value includes
            # a low-pass's white level, which is a component of its own
            whole = term is not None and not (key == "N" and "LP" in parts)
            label = _term_label(term) if whole else components.label(key, comp)
            if np.any(curve > 0):
                _show(line, tau, curve, label)
            else:  # undefined or at the bound: in the legend, with why, but no curve
                _show(line, [], [], label)
            shown.append(key)
        for symbol, term in fit.terms.items():  # a term reported without a component (gmm: Q not a candidate)
            if symbol not in parts:
                _show(_line(ax, artists, f"term {symbol}", ls=":", lw=1.0, color=components.color(symbol, symbol)),
                      [], [], _term_label(term))
                shown.append(symbol)
    for key, line in artists.items():
        if key.startswith("term ") and key[len("term "):] not in shown:
            _hide(line)
    grid = {"log": f"log grid, {view.settings.per_decade}/decade", "octave": "octave grid",
            "paper": "the paper's taus"}[view.settings.taus]
    est = "overlapping" if res.overlapping else "non-overlapping (eq. 13)"
    ax.set_title(f"Allan deviation, {est}, {grid}", fontsize=9)
    # Limits from the data and its band (autoscale ignores the band's collection).
    ax.set_xlim(res.tau[0] / 1.3, res.tau[-1] * 1.3)
    low = min(float(np.min(a[a > 0])) for a in lows if np.any(a > 0))
    high = max(float(np.max(a)) for a in highs)
    ax.set_ylim(low / 1.5, high * 1.5)
    # Upper centre: above the bottom of the usual U-shaped curve, where it covers least.
    _legend(ax, artists, ("allan", "allan_filtered", "fit") + tuple(f"term {k}" for k in shown),
            loc="upper center", fontsize=7)
    return artists


def draw_table(ax, view, max_points=1600, artists=None):
    """Rate-table panel: error of the compensated, filtered and smoothed rate against the command.

    Parameters
    ----------
    ax : matplotlib Axes
    view : View
    max_points : int
        See :func:`envelope`.
    artists : dict, optional
        What an earlier call on the same `ax` returned, to update in place.

    Returns
    -------
    dict of str -> artist
        ``"compensated"``, ``"filtered"``, ``"smoothed"``; or only ``"note"``
        (a Text) when the explorer has no rate-table log.
    """
    first = artists is None
    artists = {} if first else artists
    run = view.table
    if run is None:
        if "note" not in artists:
            artists["note"] = ax.text(0.5, 0.5, "no rate-table log offered", ha="center", va="center",
                                      transform=ax.transAxes)
            ax.set_axis_off()
        return artists
    if first:
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("rate - commanded rate [deg/s]")
        ax.set_title("rate table: error against the commanded rate", fontsize=9)
    for name, values, lw in (("compensated", run.compensated, 0.6), ("filtered", run.filtered, 1.0),
                             ("smoothed", run.smoothed, 1.0)):
        e = run.errors[name]
        line = _line(ax, artists, name, lw=lw, color=_COLORS["raw" if name == "compensated" else name])
        lag = "" if e.lag is None else f", lag {e.lag:.2g} s"
        _show(line, *envelope(run.time, values - run.reference, max_points), f"{name}: RMSE {e.rmse:.3g} deg/s{lag}")
    _rescale(ax)
    _legend(ax, artists, ("compensated", "filtered", "smoothed"), loc="upper right", fontsize=7)
    return artists

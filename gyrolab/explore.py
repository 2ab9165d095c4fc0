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
``"thermal"``                      log, thermal_order (the temperature view's fit, every axis)
``"thermal_dynamic"``              log, thermal_order, axis (its dynamic Allan deviation)
================================  ===============================================

so a change of Q or R re-runs the filter (and the filtered curve and the rate-table
error), never the unfiltered Allan deviation or the fit; a change of fit method only
re-fits; a change of tau grid re-runs the Allan deviations and the fit but does not
re-read or re-filter the log. A change of log or axis re-derives Q and R from the
new series' noise terms (:meth:`Explorer.identified_qr`) unless the same change
sets them, and :attr:`Explorer.note` says which it did. The temperature view
(:meth:`Explorer.thermal`, :mod:`gyrolab.explore_thermal`) is computed only when it is asked for, and no
filter setting touches it. ``Explorer.counts`` counts every computation, so the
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

This module holds :class:`Explorer` and its caches; the rest lives in a room of its
own, each name re-exported here: the choices, settings and results in
:mod:`gyrolab.explore_types`, the drawing in :mod:`gyrolab.explore_panels`, the
notebook's widgets (:class:`Controls`) in :mod:`gyrolab.explore_controls`, the temperature view (bias vs
temperature, what compensation buys; :class:`ThermalPanels`) in :mod:`gyrolab.explore_thermal`.
"""

from __future__ import annotations

import time
from collections import Counter, OrderedDict
from dataclasses import replace
from numbers import Integral
from pathlib import Path

import numpy as np

from . import allan, kalman, model, page, report_index, tuning
from ._validate import as_samples, choice, positive
from .errors import GyrolabError
from .evaluate import tracking_error
from .explore_controls import Controls
from .explore_panels import Panels, draw_allan, draw_series, draw_table, envelope
from .explore_thermal import ORDER_CHOICES, ThermalPanels, thermal_run, thermal_tables, thermal_view
from .explore_types import (AXES, DEFAULT_LOGS, FIT_CHOICES, FIT_TERMS, SLIDERS, TAU_GRIDS, TERMS, ExplorerSettings, Prepared,
                            Redraw, TableRun, View)
from .paths import resolve
from .thermal_log import ThermalLog
from .plotting import fast_log_ticks  # noqa: F401 (re-exported)

__all__ = [
    "DEFAULT_LOGS",
    "TAU_GRIDS",
    "FIT_CHOICES",
    "SLIDERS",
    "ExplorerSettings",
    "Prepared",
    "TableRun",
    "View",
    "Redraw",
    "Explorer",
    "Panels",
    "Controls",
    "ThermalPanels",
    "ORDER_CHOICES",
    "envelope",
    "fast_log_ticks",
    "draw_series",
    "draw_allan",
    "draw_table",
]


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
    logs : dict of str -> str, Path, ImuLog or ThermalLog, optional
        The logs offered, by name: a raw log's path (absolute or relative to the
        project folder), an already read :class:`gyrolab.io.ImuLog`, or a
        :class:`gyrolab.thermal_log.ThermalLog` (a table read with its temperature
        column, :func:`gyrolab.thermal_log.read_thermal_log`).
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
        Terms of the fit (IEEE Std 952 symbols); default :data:`FIT_TERMS`,
        the command line's (R only when asked for).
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
    thermal_order : "auto" or int
        The temperature view's polynomial order, 1-5, or ``"auto"`` (BIC per axis).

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
                 overlapping=True, fit_method="gmm", terms=FIT_TERMS, static_log=None,
                 table_log=None, table_axis="x", filtered_allan=True, cache_size=8, thermal_order="auto"):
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
        self._thermal = {}  # (log, order) -> ThermalRun
        self._thermal_views = {}  # (log, order, axis) -> ThermalView
        self.filtered_allan = bool(filtered_allan)
        self.table_axis = choice(table_axis, AXES, "table_axis")
        self.static_log = self._pick_log(static_log, "static_short", want_reference=False, what="static_log")
        self.table_log = self._pick_log(table_log, "ratetable", want_reference=True, what="table_log")
        first = next(iter(self.logs)) if log is None else log
        provisional = ExplorerSettings(log=first, axis=axis, taus=taus, per_decade=per_decade,
                               overlapping=overlapping, fit_method=fit_method, terms=tuple(terms),
                               thermal_order=thermal_order)
        self._settings = self._check(provisional)
        if q is None or r is None:
            q_id, r_id = self.identified_qr()
            q = q_id if q is None else q
            r = r_id if r is None else r
        self._settings = self._check(replace(self._settings, q=q, r=r))

    # ----------------------------------------------------------- settings

    @property
    def settings(self):
        """The current :class:`ExplorerSettings`."""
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
        choice(s.axis, AXES, "axis")
        positive(s.q, "q", "(deg/s)^2 per step")
        positive(s.r, "r", "(deg/s)^2")
        choice(s.taus, TAU_GRIDS, "tau grid")
        if isinstance(s.per_decade, bool) or not isinstance(s.per_decade, Integral) or s.per_decade < 1:
            raise GyrolabError(f"per_decade must be a whole number >= 1 [points per decade], got {s.per_decade!r}")
        if not isinstance(s.overlapping, (bool, np.bool_)):
            raise GyrolabError(f"overlapping must be True or False, got {s.overlapping!r}")
        choice(s.fit_method, FIT_CHOICES, "fit method")
        terms = tuple(t for t in TERMS if t in s.terms)  # canonical order
        for t in s.terms:
            choice(t, TERMS, "noise term")
        if not terms:
            raise GyrolabError("terms is empty; choose some of 'Q', 'N', 'B', 'K', 'R'")
        if isinstance(s.thermal_order, (bool, np.bool_)) or s.thermal_order not in ORDER_CHOICES:
            raise GyrolabError(f"unknown thermal order {s.thermal_order!r}; choose one of "
                               f"{', '.join(repr(o) for o in ORDER_CHOICES)}")
        if s.thermal_order != "auto":
            s = replace(s, thermal_order=int(s.thermal_order))
        return replace(s, q=float(s.q), r=float(s.r), per_decade=int(s.per_decade),
                       overlapping=bool(s.overlapping), terms=terms)

    def update(self, **changes):
        """Change some settings and return the new :class:`View`.

        Parameters
        ----------
        **changes
            Any fields of :class:`ExplorerSettings` (log, axis, q, r, taus, per_decade,
            overlapping, fit_method, terms, thermal_order). A change of log or axis without q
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
        unknown = set(changes) - set(ExplorerSettings.__dataclass_fields__)
        if unknown:
            raise GyrolabError(
                f"unknown setting(s) {', '.join(sorted(unknown))}; "
                f"choose from {', '.join(ExplorerSettings.__dataclass_fields__)}"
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
        for cache in (self._raw, self._prepared, self._allan, self._fit, self._thermal, self._thermal_views):
            cache.clear()
        for cache in (self._filter, self._allan_filtered, self._table):
            cache.clear()

    # -------------------------------------------------------------- stages

    def _raw_log(self, name):
        if name not in self._raw:
            source = self.logs[name]
            if isinstance(source, ThermalLog):  # a table read with its temperature column
                source = replace(source.log, temperature=source.temperature)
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
        method = s.fit_method if method is None else choice(method, FIT_CHOICES, "fit method")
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
            tuned = tuning.qr_from_fit(self.fit("gmm", ("N", "B", "K")), self.allan())
        except GyrolabError as exc:
            raise GyrolabError(f"log {self._settings.log!r}: {exc}") from None
        return tuned.q, tuned.r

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

    def numbers(self):
        """The current view's numbers as values-file tables, title -> table (what the numbers cell shows).

        Returns
        -------
        dict of str -> dict
            ``{"columns", "rows"}`` tables (:func:`gyrolab.report_index.table_html`
            renders them): the filter (Q, R, steady gain, time constant); the noise
            terms in datasheet units, with 1σ and, for a term not seen, the one-sided
            95 % upper limit in a column of its own (absent for ``fit_method="none"``);
            the rate-table errors (absent without a rate-table log).
        """
        view = self.view()
        s = view.settings
        tables = {"Kalman filter": {"columns": ["quantity", "value", "unit"], "rows": [
            ["Q", s.q, "(deg/s)^2"], ["R", s.r, "(deg/s)^2"], ["steady gain", view.lowpass.gain, None],
            ["time constant", view.lowpass.time_constant, "s"]]}}
        if view.fit is not None:
            rows = []
            for symbol, term in view.fit.terms.items():
                value, sigma, unit = term.in_units("datasheet")
                limit = term.upper_limit_in("datasheet")[0]
                if limit is not None and not value:
                    value, sigma = "not seen", None
                elif not term.defined:
                    value, limit = "undefined (A < 0)", None
                else:
                    limit = None
                rows.append([f"{term.name} ({symbol})", value, sigma, limit, unit])
            tables[f"Noise terms of {s.log}, axis {s.axis} ({s.fit_method} fit, eq. 14)"] = {
                "columns": ["term", "value", "1σ", "95 % upper limit", "unit"], "rows": rows,
                "note": f"model {view.fit.model}"}
        if view.table is not None:
            tables["Rate table, against the commanded rate"] = {
                "columns": ["series", "RMSE [deg/s]", "lag [s]"],
                "rows": [[name, e.rmse, e.lag] for name, e in view.table.errors.items()]}
        return tables

    def numbers_html(self):
        """:meth:`numbers` as HTML: each table under its title, numbers to 4 significant digits."""
        return "".join(f"<h4>{page.escape(title)}</h4>{report_index.table_html(table)}"
                       for title, table in self.numbers().items())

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

    # ------------------------------------------------------------- the temperature view

    def thermal(self, log=None, axis=None, order=None):
        """The temperature view of a log and axis (default: the current ones), or why there is none.

        The fit (:func:`gyrolab.thermal.fit_thermal` on every axis, so each axis's numbers are those
        of ``gyrolab thermal``) is cached per log and order, the axis's dynamic Allan deviation per log,
        order and axis; no filter or Allan setting touches either.

        Parameters
        ----------
        log : str, optional
            A log's name; default the current log.
        axis : {"x", "y", "z"}, optional
            Default the current axis.
        order : "auto" or int, optional
            Default the current ``thermal_order``.

        Returns
        -------
        gyrolab.explore_thermal.ThermalView
            With :attr:`~gyrolab.explore_thermal.ThermalView.message` (one line) for a log without a
            usable temperature; never an exception for that.

        Raises
        ------
        GyrolabError
            For an unknown log, axis or order.
        """
        s = self._settings
        s = self._check(replace(s, log=s.log if log is None else log, axis=s.axis if axis is None else axis,
                                thermal_order=s.thermal_order if order is None else order))
        key = (s.log, s.thermal_order)
        if key not in self._thermal:
            raw = self._raw_log(s.log)
            self.counts["thermal"] += 1
            self._thermal[key] = thermal_run(raw, s.log, s.thermal_order, AXES)
        run = self._thermal[key]
        if key + (s.axis,) not in self._thermal_views:
            if run.message is None:
                self.counts["thermal_dynamic"] += 1
            self._thermal_views[key + (s.axis,)] = thermal_view(run, s.axis)
        return self._thermal_views[key + (s.axis,)]

    def thermal_numbers(self, **which):
        """The temperature view's numbers, title -> table (:func:`gyrolab.explore_thermal.thermal_tables`).

        Parameters
        ----------
        **which
            `log`, `axis`, `order` as for :meth:`thermal`.

        Returns
        -------
        dict of str -> dict
            Empty when the view has a message.
        """
        return thermal_tables(self.thermal(**which))

    def thermal_numbers_html(self, **which):
        """:meth:`thermal_numbers` as HTML, or the view's one-line message as a paragraph."""
        view = self.thermal(**which)
        if view.message is not None:
            return f"<p>{page.escape(view.message)}</p>"
        return "".join(f"<h4>{page.escape(title)}</h4>{report_index.table_html(table)}"
                       for title, table in thermal_tables(view).items())

    def draw_thermal(self, panels=None, **which):
        """Draw the temperature view into :class:`ThermalPanels` (a new figure when None).

        Parameters
        ----------
        panels : ThermalPanels, optional
        **which
            `log`, `axis`, `order` as for :meth:`thermal`.

        Returns
        -------
        ThermalPanels
        """
        panels = ThermalPanels() if panels is None else panels
        return panels.update(self.thermal(**which))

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

    def apply(self, panels, *, dpi=80, max_points=1600, thermal_panels=None, **changes):
        """The widget callback: change settings, redraw, say what was recomputed.

        Parameters
        ----------
        panels : Panels
            From :meth:`draw`; redrawn in place.
        thermal_panels : ThermalPanels, optional
            The temperature view, redrawn (and rendered into :attr:`Redraw.thermal_png`) when the
            change moved its log, axis or order.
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
        thermal_png = None
        if thermal_panels is not None and thermal_panels.key != self.thermal().key:
            thermal_png = self.draw_thermal(thermal_panels).png(dpi=dpi)
        ran = {k: v - before.get(k, 0) for k, v in self.counts.items() if v - before.get(k, 0)}
        return Redraw(png, ran, time.perf_counter() - start, None, self.note, thermal_png)

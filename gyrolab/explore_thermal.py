"""The explorer's temperature view: the paper's eq. 3 identified on the log shown, and what removing it buys.

For a static log that records its temperature (a gyrolab raw log brings its die temperature; a table
names its column when it is read, ``temperature_column`` of :func:`gyrolab.io.read_imu_log`), the view
holds what ``gyrolab thermal`` computes, with the same functions and defaults:

- per gyro axis, the bias as a polynomial in temperature (:func:`gyrolab.thermal.fit_thermal`, the
  order chosen by BIC or given: :data:`ORDER_CHOICES`), fitted on every axis at once so that each
  axis's numbers are the command's;
- per axis, the overlapping Allan deviation of the raw rates and of the rates with bias(T) removed
  (:func:`gyrolab.thermal_compensated.compensation_allan`);
- for the axis shown, the dynamic Allan deviation (:func:`gyrolab.allan.dynamic.dynamic_allan_deviation`)
  before and after compensation, in windows of a tenth of the log half a window apart (the command's
  defaults).

A log the fit cannot take (no temperature, a constant one, a rate-table run, too few temperature bins)
gives a view whose :attr:`ThermalView.message` says why in one line, and the panels show that line
instead of the plots. :class:`ThermalPanels` draws a view (four panels on one figure),
:func:`thermal_tables` gives its numbers. :class:`gyrolab.explore.Explorer` caches the fit per log and
order and the dynamic Allan deviation per log, order and axis (its ``counts`` keys ``"thermal"`` and
``"thermal_dynamic"``).
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure

from .allan.dynamic import dynamic_allan_deviation
from .errors import GyrolabError
from .explore_panels import figure_png
from .plotting import fast_log_ticks, style_context
from .thermal import MIN_RANGE, PAPER_REFERENCE, PAPER_SLOPE, fit_thermal
from .thermal_compensated import compensation_allan
from .thermal_plot import shared_log_norm

__all__ = ["ORDER_CHOICES", "DAVAR_WINDOW", "ThermalRun", "ThermalView", "thermal_run", "thermal_view",
           "thermal_tables", "ThermalPanels", "draw_bias", "draw_compensation", "draw_dynamic"]

#: The order control: ``"auto"`` (chosen per axis by BIC, :func:`gyrolab.thermal.fit_thermal`) or fixed 1-5.
ORDER_CHOICES = ("auto", 1, 2, 3, 4, 5)
#: The dynamic Allan deviation's window as a share of the log, and its step as a share of the window
#: (``gyrolab thermal``'s defaults). [1]
DAVAR_WINDOW = (0.1, 0.5)


@dataclass(frozen=True, eq=False)
class ThermalRun:
    """The thermal fit of one log at one order setting, every axis (what the explorer caches per log and order).

    Attributes
    ----------
    log : str
        The log's name in the explorer.
    order : "auto" or int
        The order setting (:data:`ORDER_CHOICES`).
    message : str or None
        Why there is no fit, in one line; None when there is one.
    fit : gyrolab.thermal.ThermalFit or None
    time : ndarray or None
        [s]
    dt : float or None
        [s]
    temperature : ndarray or None
        [degC]
    gyro : dict of str to ndarray
        The raw rate per axis. [deg/s]
    compensation : dict of str to gyrolab.thermal_compensated.Compensation
        The Allan deviation of each fitted axis, raw and with bias(T) removed.
    """

    log: str
    order: object
    message: str | None
    fit: object = None
    time: np.ndarray | None = None
    dt: float | None = None
    temperature: np.ndarray | None = None
    gyro: dict | None = None
    compensation: dict | None = None


@dataclass(frozen=True, eq=False)
class ThermalView:
    """What the temperature panels show for one log, axis and order.

    Attributes
    ----------
    run : ThermalRun
    axis : str
    message : str or None
        Why there is nothing to show, in one line (no temperature, a constant one, a rate-table run, an axis
        the fit left out); None when there is.
    dynamic_raw, dynamic_compensated : gyrolab.allan.dynamic.DynamicAllan or None
        The axis's dynamic Allan deviation before and after bias(T) is removed (None with a message, or
        when the log is too short for its windows: then `dynamic_note` says so).
    dynamic_note : str or None
    """

    run: ThermalRun
    axis: str
    message: str | None
    dynamic_raw: object = None
    dynamic_compensated: object = None
    dynamic_note: str | None = None

    @property
    def key(self):
        """(log, axis, order): what the view depends on."""
        return (self.run.log, self.axis, self.run.order)

    @property
    def axis_fit(self):
        """The axis's :class:`gyrolab.thermal.AxisThermal` (None with a message)."""
        return None if self.message is not None else self.run.fit.axes[self.axis]

    @property
    def compensation(self):
        """The axis's :class:`gyrolab.thermal_compensated.Compensation` (None with a message)."""
        return None if self.message is not None else self.run.compensation[self.axis]


def _unavailable(name, order, why):
    return ThermalRun(name, order, f"no temperature view for log {name!r}: {why}")


def thermal_run(log, name, order="auto", axes=("x", "y", "z")):
    """Fit bias(T) on every axis of a log, or say in one line why not.

    Parameters
    ----------
    log : gyrolab.io.ImuLog
        Or any object with ``rate(axis)`` [deg/s], ``time`` [s], ``dt`` [s], ``temperature`` [degC] (or None)
        and ``reference`` (None for a static log).
    name : str
        The log's name, said in the message.
    order : "auto" or int
        The polynomial order, 1-5, or ``"auto"`` (BIC per axis).
    axes : sequence of str
        The gyro axes fitted.

    Returns
    -------
    ThermalRun
        With a message, not an exception, for a log the fit cannot take.
    """
    if log.temperature is None:
        return _unavailable(name, order, "the log records no temperature (a gyrolab raw log, a PX4 ULog or an "
                                         "ArduPilot DataFlash log brings its own; a table is read with its column: "
                                         "gyrolab.io.read_imu_log(path, temperature_column=...))")
    if log.reference is not None:
        return _unavailable(name, order, "it is a rate-table run, whose rate is the table's motion; the thermal "
                                         "fit needs the gyro at rest over a temperature sweep")
    gyro = {a: np.asarray(log.rate(a), dtype=np.float64) for a in axes}
    temperature = np.asarray(log.temperature, dtype=np.float64)
    dt = float(log.dt)
    try:
        fit = fit_thermal(temperature, gyro, dt=dt, order=None if order == "auto" else order)
    except GyrolabError as exc:  # the fit's own one-line refusal (constant temperature, too few bins ...)
        return _unavailable(name, order, str(exc))
    return ThermalRun(name, order, None, fit, np.asarray(log.time, dtype=np.float64), dt, temperature, gyro,
                      compensation_allan(fit, gyro, temperature, dt))


def thermal_view(run, axis):
    """The view of one axis of a :class:`ThermalRun`, with its dynamic Allan deviation before and after.

    Parameters
    ----------
    run : ThermalRun
    axis : str

    Returns
    -------
    ThermalView
    """
    if run.message is not None:
        return ThermalView(run, axis, run.message)
    if axis not in run.fit.axes:
        note = next((n for n in run.fit.notes if n.startswith(f"{axis}:")), "the fit left it out")
        return ThermalView(run, axis, f"no temperature view for axis {axis} of log {run.log!r}: {note}")
    duration = run.gyro[axis].size * run.dt
    window = DAVAR_WINDOW[0] * duration
    step = DAVAR_WINDOW[1] * window
    compensated = run.fit.compensate(run.gyro, run.temperature)[axis]
    try:
        raw = dynamic_allan_deviation(run.gyro[axis], run.dt, window, step)
        after = dynamic_allan_deviation(compensated, run.dt, window, step)
    except GyrolabError as exc:  # a log too short for windows of a tenth of it
        return ThermalView(run, axis, None, dynamic_note=f"no dynamic Allan deviation: {exc}")
    return ThermalView(run, axis, None, raw, after)


def thermal_tables(view):
    """The view's numbers as values-file tables, title -> table (:func:`gyrolab.report_index.table_html` renders them).

    Returns
    -------
    dict of str -> dict
        Empty with a message. Else ``"Temperature term of <log> (eq. 3)"``: per axis the order (and how it
        was chosen), the slope at 25 degC with its 1σ, its ratio to the datasheet's 0.1 (deg/s)/degC, the
        residual rms of the bins and of the samples; ``"What compensation buys"``: per axis the Allan
        deviation at the longest tau and its minimum, raw and compensated. Each ``note`` holds the fit's
        notes (the range, spikes, widened sigmas).
    """
    if view.message is not None:
        return {}
    run = view.run
    fit = run.fit
    rows = [[a.axis, f"{a.order} ({'BIC' if a.chosen_by == 'bic' else 'given'})", a.slope_25, a.slope_25_sigma, a.slope_25 / PAPER_SLOPE,
             a.residual_rms, a.sample_residual_rms] for a in fit.axes.values()]
    comp = [[c.axis, float(c.tau[-1]), float(c.raw[-1]), float(c.compensated[-1]), float(c.raw.min()),
             float(c.compensated.min())] for c in run.compensation.values()]
    notes = "; ".join(str(n) for n in fit.notes) or None
    return {
        f"Temperature term of {run.log} (eq. 3), {fit.t_min:.4g} to {fit.t_max:.4g} degC": {
            "columns": ["axis", "order", f"slope at {PAPER_REFERENCE:g} degC [(deg/s)/degC]", "1σ",
                        f"slope / paper {PAPER_SLOPE:g}", "residual rms, bins [deg/s]",
                        "residual rms, samples [deg/s]"],
            "rows": rows, "note": notes},
        "What compensation buys: Allan deviation raw and with bias(T) removed": {
            "columns": ["axis", "longest tau [s]", "raw there [deg/s]", "compensated there [deg/s]",
                        "raw minimum [deg/s]", "compensated minimum [deg/s]"],
            "rows": comp},
    }


# --------------------------------------------------------------------------- drawing


def draw_bias(ax, view):
    """Bias vs temperature of the view's axis: the bins with their standard errors and the fitted polynomial.

    Returns
    -------
    dict of str -> artist
        ``"bins"`` (an errorbar container), ``"fit"``, and ``"cubic"`` where the order is above 3 (what the
        PX4 and ArduPilot exports carry).
    """
    a, fit = view.axis_fit, view.run.fit
    b = a.bins
    grid = np.linspace(fit.t_min, fit.t_max, 200)
    artists = {"bins": ax.errorbar(b["temperature"], b["bias"], yerr=b["sigma"], fmt="o", ms=3, lw=0.8,
                                   color="C0", label=f"{b['temperature'].size} temperature bins, 1σ")}
    (artists["fit"],) = ax.plot(grid, a.polynomial(grid), color="C3",
                                label=f"order {a.order} ({'BIC' if a.chosen_by == 'bic' else 'given'})")
    if a.order > 3:
        (artists["cubic"],) = ax.plot(grid, a.cubic(grid), color="C2", ls="--", label="best cubic (the exports)")
    ax.set_xlabel("temperature [degC]")
    ax.set_ylabel(f"{a.axis} bias [deg/s]")
    ax.set_title(f"slope at {PAPER_REFERENCE:g} degC {a.slope_25:.3g} ± {a.slope_25_sigma:.2g} (deg/s)/degC,\n"
                 f"{a.slope_25 / PAPER_SLOPE:.3g} x the datasheet's {PAPER_SLOPE:g} (eq. 3)", fontsize=9)
    ax.legend(fontsize=7, loc="best")
    return artists


def draw_compensation(ax, view):
    """The axis's Allan deviation raw and with bias(T) removed, each with the upper end of its interval.

    Returns
    -------
    dict of str -> Line2D
        ``"raw"``, ``"compensated"``.
    """
    c = view.compensation
    fast_log_ticks(ax)
    artists = {}
    for key, dev, high, color, label in (("raw", c.raw, c.raw_ci_high, "C0", "raw"),
                                         ("compensated", c.compensated, c.compensated_ci_high, "C3",
                                          "bias(T) removed")):
        (artists[key],) = ax.plot(c.tau, dev, "o-", ms=2.5, lw=1.0, color=color,
                                  label=f"{label}: {dev[-1]:.2g} deg/s at {c.tau[-1]:.4g} s")
        ax.plot(c.tau, high, ":", lw=0.8, color=color)
    ax.set_xlabel("cluster time tau [s]")
    ax.set_ylabel("Allan deviation [deg/s]")
    ax.set_title("Allan deviation, raw and with bias(T) removed\n(dotted: the upper ends of the 68 % intervals)",
                 fontsize=9)
    ax.grid(True, which="major", alpha=0.4)
    ax.legend(fontsize=7, loc="best")
    return artists


def _edges(centres, log=False):
    x = np.log10(centres) if log else np.asarray(centres, dtype=np.float64)
    half = 0.5 * (x[1] - x[0]) if x.size > 1 else 0.5
    edges = np.concatenate([[x[0] - half], 0.5 * (x[1:] + x[:-1]), [x[-1] + (0.5 * (x[-1] - x[-2]) if x.size > 1
                                                                             else half)]])
    return 10 ** edges if log else edges


def draw_dynamic(ax_raw, ax_comp, view):
    """The axis's dynamic Allan deviation before and after compensation, two heat maps on one colour scale.

    Returns
    -------
    dict of str -> artist
        ``"raw"``, ``"compensated"`` (QuadMesh), or ``"note"`` (a Text) when the log is too short.
    """
    if view.dynamic_raw is None:
        ax_comp.set_axis_off()
        ax_raw.set_axis_off()
        return {"note": ax_raw.text(0.5, 0.5, "\n".join(textwrap.wrap(view.dynamic_note, 50)), ha="center",
                                    va="center", transform=ax_raw.transAxes, fontsize=8)}
    maps = {"raw": view.dynamic_raw, "compensated": view.dynamic_compensated}
    norm = shared_log_norm([d.deviation for d in maps.values()])
    artists = {}
    for (key, d), ax in zip(maps.items(), (ax_raw, ax_comp)):
        dev = np.where(d.deviation > 0, d.deviation, np.nan)
        artists[key] = ax.pcolormesh(_edges(d.time), _edges(d.tau, log=True), dev.T, norm=norm, cmap="viridis")
        fast_log_ticks(ax, "y")
        ax.set_xlabel("time [s] (window centre)")
        ax.set_ylabel("tau [s]")
        ax.set_title(f"dynamic Allan deviation, {'raw' if key == 'raw' else 'bias(T) removed'} "
                     f"(window {d.window:.3g} s)", fontsize=9)
    bar = ax_comp.figure.colorbar(artists["compensated"], ax=[ax_raw, ax_comp], label="Allan deviation [deg/s]",
                                  fraction=0.04, pad=0.02)
    fast_log_ticks(bar.ax, "y")
    artists["colorbar"] = bar
    return artists


class ThermalPanels:
    """The temperature view on one figure: bias vs temperature, the Allan deviation raw and compensated (top),
    the dynamic Allan deviation raw and compensated (bottom); or the view's one-line message.

    Each :meth:`update` clears and redraws the figure: the view changes only with the log, the axis and the
    order (a new fit, seconds), never with the filter's sliders, so drawing in place would buy nothing.

    Parameters
    ----------
    figsize : (float, float)
        Figure size. [in]

    Attributes
    ----------
    figure : matplotlib Figure
    artists : dict of str -> dict
        What :func:`draw_bias`, :func:`draw_compensation` and :func:`draw_dynamic` made (``"bias"``,
        ``"allan"``, ``"dynamic"``), or ``{"message": {"text": Text}}``.
    key : tuple or None
        The :attr:`ThermalView.key` shown (None before the first :meth:`update`).
    """

    def __init__(self, figsize=(9.0, 7.0)):
        with style_context():  # not a pyplot figure: see gyrolab.explore_panels.Panels
            self.figure = Figure(figsize=figsize)
        self.figsize = tuple(figsize)
        self.artists = {}
        self.key = None

    def update(self, view):
        """Show `view` (a :class:`ThermalView`).

        Returns
        -------
        ThermalPanels
            self.
        """
        fig = self.figure
        fig.clear()
        with style_context():
            if view.message is not None:  # a strip of the message's height, not a blank page
                lines = textwrap.wrap(view.message, 100)
                fig.set_size_inches(self.figsize[0], 0.2 * len(lines) + 0.3)
                ax = fig.add_axes((0.01, 0.01, 0.98, 0.98))
                ax.set_axis_off()
                text = ax.text(0.01, 0.5, "\n".join(lines), ha="left", va="center", transform=ax.transAxes,
                               fontsize=9)
                self.artists = {"message": {"text": text}}
            else:
                fig.set_size_inches(*self.figsize)
                grid = fig.add_gridspec(2, 2, left=0.09, right=0.9, bottom=0.08, top=0.86, wspace=0.3, hspace=0.45)
                ax_b, ax_a = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[0, 1])
                ax_r, ax_c = fig.add_subplot(grid[1, 0]), fig.add_subplot(grid[1, 1])
                self.artists = {"bias": draw_bias(ax_b, view), "allan": draw_compensation(ax_a, view),
                                "dynamic": draw_dynamic(ax_r, ax_c, view)}
                fit = view.run.fit
                narrow = "" if fit.span >= MIN_RANGE else f" (under the {MIN_RANGE:g} degC a calibration needs)"
                fig.suptitle(f"temperature view: {view.run.log}, axis {view.axis}, order {view.run.order}; "
                             f"{fit.t_min:.4g} to {fit.t_max:.4g} degC{narrow}", fontsize=10)
        self.key = view.key
        return self

    def png(self, *, dpi=80):
        """The figure as PNG bytes (:func:`gyrolab.explore_panels.figure_png`; `dpi` [dots per inch])."""
        return figure_png(self.figure, dpi=dpi)

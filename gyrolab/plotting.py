"""Plotting helpers shared by the notebooks, the report and the command line.

Every function takes ``ax=None`` (a new figure is made when it is None) and
returns the axes; none calls ``plt.show()``. :func:`save_figure` writes PNG and
SVG files that are byte-for-byte reproducible.

The package's look (:data:`STYLE`) is applied per figure, never to the global
``matplotlib.rcParams``: inside :func:`style_context` while a figure is made and saved,
and explicitly (grids) by the drawing functions, so a notebook's own figures
keep the user's settings.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.ticker import Formatter, FuncFormatter, LogFormatterSciNotation, LogLocator

from . import components
from ._lazy import lazy_import
from ._validate import choice

# pyplot only when a new pyplot figure is asked for (gyrolab._lazy): importing it selects a
# GUI backend, which the command line (bare Figure objects) does not need.
plt = lazy_import("matplotlib.pyplot")

__all__ = [
    "STYLE",
    "style_context",
    "new_axes",
    "plot_series",
    "plot_allan",
    "plot_noise_fit",
    "fast_log_ticks",
    "PlainLogFormatter",
    "plain_log_labels",
    "save_figure",
]

#: rcParams applied by :func:`style_context` (in :func:`new_axes` and
#: :func:`save_figure`): a fixed SVG hash salt (element ids would otherwise be
#: random) and no font-embedding surprises, so two builds give identical files.
STYLE = {
    "svg.hashsalt": "gyrolab",
    "svg.fonttype": "none",
    "figure.dpi": 100,
    "savefig.dpi": 120,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "font.size": 10,
}


def style_context():
    """A context in which :data:`STYLE` holds, restoring the caller's rcParams on exit.

    Make (and save) a figure inside it to give it the package's look without
    touching ``matplotlib.rcParams`` outside: ``with style_context(): fig = Figure()``.

    Returns
    -------
    contextlib.AbstractContextManager
        ``matplotlib.rc_context(STYLE)``.
    """
    return matplotlib.rc_context(STYLE)


def new_axes(ax=None, figsize=(7.0, 3.6)):
    """Return `ax`, or the axes of a new figure of `figsize` [in] when it is None."""
    if ax is not None:
        return ax
    with style_context():
        _, ax = plt.subplots(figsize=figsize, layout="constrained")
    return ax


def plot_series(t, values, ax=None, *, label=None, ylabel="rate [deg/s]", max_points=4000, **style):
    """Plot a time series; a long one as the envelope and mean of consecutive bins, which the label says.

    A record of hundreds of thousands of samples drawn point by point is a
    solid block at any figure size. Beyond `max_points` samples the series is
    cut into about ``max_points / 2`` consecutive bins of equal length (the last
    may be shorter): each bin's mean is drawn as the line and its minimum to
    maximum as a band, so that the spread, the trend and every outlier stay
    visible; the legend label names the bin length.

    Parameters
    ----------
    t : array_like, shape (n,)
        Time. [s]
    values : array_like, shape (n,)
        The series, e.g. a rate. [deg/s]
    ax : matplotlib Axes, optional
        Where to draw; a new figure when None.
    label, ylabel : str
        Legend label and y-axis label.
    max_points : int
        Longest series drawn sample by sample. [samples]
    **style
        Passed to ``ax.plot``.

    Returns
    -------
    ax : matplotlib Axes
    """
    ax = new_axes(ax)
    style.setdefault("lw", 0.8)
    values = np.asarray(values, dtype=float)
    if values.size > max_points:
        per = -(-values.size // (max_points // 2))  # samples per bin
        starts = np.arange(0, values.size, per)
        counts = np.diff(np.append(starts, values.size))
        centre = np.add.reduceat(np.asarray(t, dtype=float), starts) / counts
        shown = f"{label}: " if label else ""
        (line,) = ax.plot(centre, np.add.reduceat(values, starts) / counts,
                          label=f"{shown}mean of {per}-sample bins, band: their min to max", **style)
        ax.fill_between(centre, np.minimum.reduceat(values, starts), np.maximum.reduceat(values, starts),
                        color=line.get_color(), alpha=0.3, lw=0)
    else:
        ax.plot(t, values, label=label, **style)
    ax.grid(True, alpha=STYLE["grid.alpha"])
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    return ax


def plot_allan(result, ax=None, *, label=None, band=True, unit="deg/s", **style):
    """Log-log Allan deviation with its confidence band.

    Parameters
    ----------
    result : gyrolab.allan.AllanResult
        From :func:`gyrolab.allan.allan_deviation`.
    ax : matplotlib Axes, optional
        Where to draw; a new figure when None.
    label : str, optional
        Legend label.
    band : bool
        Shade the confidence interval (``result.ci_low`` to ``result.ci_high``).
    unit : str
        The rate unit, for the y label.
    **style
        Passed to ``ax.loglog``.

    Returns
    -------
    ax : matplotlib Axes
    """
    ax = new_axes(ax)
    (line,) = ax.loglog(result.tau, result.deviation, label=label, **style)
    if band:
        ax.fill_between(
            result.tau, result.ci_low, result.ci_high, color=line.get_color(), alpha=0.2, lw=0
        )
    ax.set_xlabel("cluster time τ [s]")
    ax.set_ylabel(f"Allan deviation σ(τ) [{unit}]")
    ax.grid(True, which="both", alpha=STYLE["grid.alpha"])
    return ax


def plot_noise_fit(fit, tau, ax=None, *, terms=True, term_labels=None, system="datasheet", rate_unit=None,
                   **style):
    """Overlay a noise-term fit (eq. 14) on an Allan plot.

    Where an ordinary-least-squares fit's variance is negative the curve has a
    gap (the deviation does not exist there); no warning is raised for it.

    Parameters
    ----------
    fit : gyrolab.allan.NoiseFit
        From :func:`gyrolab.allan.fit_noise_terms`.
    tau : array_like
        Cluster times to draw the fit at. [s]
    ax : matplotlib Axes, optional
        Where to draw; a new figure when None.
    terms : bool
        Also draw each component of the fit (:meth:`gyrolab.allan.NoiseFit.components`:
        the IEEE terms, Gauss-Markov terms, the low-pass) as its own dotted line,
        in its kind's fixed colour (:func:`gyrolab.components.color`); a
        component at its bound (or an OLS term with A_n < 0) has no line.
    term_labels : dict of str -> str, optional
        Legend label per component key, replacing the default: the component
        with its values in `system` (:func:`gyrolab.components.label`), e.g.
        ``"N = 0.6 deg/sqrt(h)"``, ``"GM1: sigma 14.4 deg/h, T 20 s"``.
    system : {"datasheet", "si", "base"}, default "datasheet"
        Unit system of the default labels.
    rate_unit : str, optional
        Unit of the record the fit was made on, for the labels (default the
        fit's ``rate_unit``; "m/s^2" for an accelerometer, with system "si").
    **style
        Passed to ``ax.loglog`` for the total.

    Returns
    -------
    ax : matplotlib Axes
    """
    ax = new_axes(ax)
    tau = np.asarray(tau, dtype=float)
    style.setdefault("color", "k")
    style.setdefault("lw", 1.0)
    style.setdefault("ls", "--")
    var = np.asarray(fit.predict_variance(tau), dtype=float)
    dev = np.sqrt(np.where(var > 0, var, np.nan))
    ax.loglog(tau, dev, label=style.pop("label", f"fit ({fit.method})"), **style)
    if terms:
        unit = fit.rate_unit if rate_unit is None else rate_unit
        for key, (comp, curve) in fit.components(tau).items():
            if not np.any(curve > 0):
                continue
            if term_labels is not None and key in term_labels:
                label = term_labels[key]
            else:
                label = components.label(key, comp, system, unit)
            ax.loglog(tau, curve, ls=":", lw=1.0, color=components.color(key, comp.kind), label=label)
    return ax


def fast_log_ticks(ax, which="both"):
    """Make an axes log-scaled, with ticks that render quickly.

    Plain-text major labels (``0.01``, ``1``, ``100``) and minor ticks at 2
    and 5 of each decade, labelled too when the axis spans less than two
    decades (so that a short axis never shows a single label). Matplotlib's
    default log ticks (mathtext labels, eight minor ticks per decade) made a
    log-log panel's redraw about three times slower than its data (measured
    on a 2-core machine).

    Parameters
    ----------
    ax : matplotlib Axes
    which : {"both", "x", "y"}
        The axis or axes to make logarithmic.

    Returns
    -------
    ax : matplotlib Axes
    """
    choice(which, ("both", "x", "y"), "which")
    axes = {"both": (ax.xaxis, ax.yaxis), "x": (ax.xaxis,), "y": (ax.yaxis,)}[which]
    for axis in axes:
        (ax.set_xscale if axis is ax.xaxis else ax.set_yscale)("log")
        axis.set_major_locator(LogLocator(base=10.0))
        axis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
        axis.set_minor_locator(LogLocator(base=10.0, subs=(2.0, 5.0)))
        axis.set_minor_formatter(_ShortAxisMinorLabels())
    return ax


class _ShortAxisMinorLabels(Formatter):
    """Minor log ticks labelled in plain text (``0.002``, ``0.005``) only on an axis under two decades long."""

    def __call__(self, x, pos=None):
        low, high = sorted(self.axis.get_view_interval())
        return f"{x:g}" if low > 0 and np.log10(high / low) < 2.0 else ""


_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


class PlainLogFormatter(LogFormatterSciNotation):
    """Matplotlib's default log-axis labels (``10⁻²``, ``2×10⁻³``), in plain Unicode text.

    The same ticks are labelled as by matplotlib's ``LogFormatterSciNotation``
    (its decision is reused), but the label is text, not mathtext: the first
    mathtext label of a process builds its parser, and every label is then
    laid out glyph by glyph, about 0.1-0.7 s of each report notebook's figures
    (measured with py-spy on the report's notebooks). DejaVu Sans, matplotlib's
    default font, has the superscript digits.

    Parameters
    ----------
    base : float
        The axis' logarithm base.
    **kwargs
        ``labelOnlyBase``, ``minor_thresholds``, ``linthresh``, as for
        ``matplotlib.ticker.LogFormatterSciNotation``.
    """

    def __init__(self, base=10.0, **kwargs):
        super().__init__(base=base, **kwargs)
        self.log_base = float(base)

    def __call__(self, x, pos=None):
        if not super().__call__(x, pos):  # the tick matplotlib leaves unlabelled
            return ""
        if x == 0:
            return "0"
        sign = "−" if x < 0 else ""
        fx = np.log(abs(x)) / np.log(self.log_base)
        exponent = int(round(fx)) if np.isclose(fx, round(fx)) else int(np.floor(fx))
        coeff = round(self.log_base ** (fx - exponent))
        base = f"{self.log_base:g}"
        power = f"{base}{str(exponent).translate(_SUPERSCRIPT)}"
        return f"{sign}{power}" if coeff == 1 else f"{sign}{coeff:g}×{power}"


def plain_log_labels(fig):
    """Give every log axis of `fig` that has matplotlib's default labels :class:`PlainLogFormatter`.

    A formatter the caller chose (anything but the default
    ``LogFormatterSciNotation``) is left as it is; linear axes are untouched.
    :func:`save_figure` and :func:`gyrolab.report.show_figure` call it before
    the figure is laid out, so a saved figure's log labels never need mathtext.

    Parameters
    ----------
    fig : matplotlib Figure

    Returns
    -------
    fig : matplotlib Figure
    """
    for ax in fig.get_axes():
        for axis in (ax.xaxis, ax.yaxis):
            if axis.get_scale() != "log":
                continue
            base = axis.get_transform().base
            for fmt, setter in ((axis.get_major_formatter(), axis.set_major_formatter),
                                (axis.get_minor_formatter(), axis.set_minor_formatter)):
                if type(fmt) is LogFormatterSciNotation:
                    setter(PlainLogFormatter(base, labelOnlyBase=fmt.labelOnlyBase,
                                             minor_thresholds=fmt.minor_thresholds))
    return fig


def save_figure(fig, out_dir, name, formats=("png", "svg")):
    """Write `fig` as ``out_dir/name.png`` and ``.svg``, reproducibly.

    The files carry no creation date, and the SVG's element ids come from a
    fixed salt, so two runs with the same data give identical bytes. Default
    log-axis labels become plain text first (:func:`plain_log_labels`).

    Parameters
    ----------
    fig : matplotlib Figure
        The figure (``ax.figure`` for an axes).
    out_dir : str or Path
        Folder to write into; created if missing.
    name : str
        File name without suffix.
    formats : tuple of str
        Which formats to write.

    Returns
    -------
    paths : list of Path
        The files written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    metadata = {
        "png": {"Software": None},
        "svg": {"Date": None, "Creator": None},
        "pdf": {"CreationDate": None, "Creator": None, "Producer": None},
    }
    paths = []
    plain_log_labels(fig)
    with style_context():
        for fmt in formats:
            path = out / f"{name}.{fmt}"
            fig.savefig(path, format=fmt, metadata=metadata.get(fmt))
            paths.append(path)
    return paths

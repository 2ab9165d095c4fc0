"""Drawing the explorer's :class:`gyrolab.explore.View`: three panels on one figure (:class:`Panels`), each
drawn by one function (:func:`draw_series`, :func:`draw_allan`, :func:`draw_table`) that updates the artists of
an earlier call in place, and long series reduced to their min/max envelope (:func:`envelope`) so a redraw stays
fast on a 3-hour log without hiding a single spike.
"""

from __future__ import annotations

import io
import math
from numbers import Integral

import numpy as np
from matplotlib.figure import Figure

from . import components
from .errors import GyrolabError, InputError
from .plotting import fast_log_ticks, style_context

__all__ = ["Panels", "envelope", "figure_png", "draw_series", "draw_allan", "draw_table"]

_COLORS = {"raw": "0.55", "filtered": "C3", "smoothed": "C2", "reference": "k", "fit": "k"}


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
        """Show `view` (a :class:`gyrolab.explore.View`) in the three panels.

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
        return figure_png(self.figure, dpi=dpi)


def figure_png(figure, *, dpi=80):
    """A figure as PNG bytes, drawn once, with light compression (what every panel of the explorer shows).

    Parameters
    ----------
    figure : matplotlib Figure
    dpi : float
        Resolution. [dots per inch]

    Returns
    -------
    bytes
    """
    buf = io.BytesIO()
    figure.savefig(buf, format="png", dpi=dpi, pil_kwargs={"compress_level": 1}, metadata={"Software": None})
    return buf.getvalue()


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
    limit = term.upper_limit_in("datasheet")[0]
    if limit is not None and not value:  # not seen: characterize's wording, its one-sided 95 % upper limit
        return f"{term.symbol} < {limit:.3g} {unit} (not seen)"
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
    view : gyrolab.explore.View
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
    view : gyrolab.explore.View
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
    view : gyrolab.explore.View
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

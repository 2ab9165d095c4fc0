"""The thermal fit's figures: ``thermal.png`` (bias vs temperature with the fit) and ``davar.png`` (the dynamic
Allan deviation as a heat map over the temperature trace)."""

from __future__ import annotations

import numpy as np

from . import plotting
from ._lazy import lazy_import

mpl_figure = lazy_import("matplotlib.figure")
mpl_colors = lazy_import("matplotlib.colors")

__all__ = ["thermal_figure", "davar_figure", "shared_log_norm"]


def thermal_figure(fit, time, temperature):
    """Per axis: the bins' bias vs temperature with the fit (left) and the bins' residuals (right); below,
    the temperature over time.

    Parameters
    ----------
    fit : gyrolab.thermal.ThermalFit
    time : ndarray, shape (n,)
        Time of each sample. [s]
    temperature : ndarray, shape (n,)
        [degC]

    Returns
    -------
    matplotlib.figure.Figure
    """
    axes = list(fit.axes.values())
    grid = np.linspace(fit.t_min, fit.t_max, 200)
    with plotting.style_context():
        fig = mpl_figure.Figure(figsize=(9.0, 2.6 * (len(axes) + 1)), layout="constrained")
        panels = fig.subplots(len(axes) + 1, 2, squeeze=False)
        for row, a in zip(panels, axes):
            b = a.bins
            row[0].errorbar(b["temperature"], b["bias"], yerr=b["sigma"], fmt="o", ms=3, color="C0", label="bins, 1σ")
            row[0].plot(grid, a.polynomial(grid), color="C3",
                        label=f"order {a.order} ({'BIC' if a.chosen_by == 'bic' else 'given'})")
            if a.order > 3:
                row[0].plot(grid, a.cubic(grid), color="C2", ls="--", label="cubic (the exports)")
            row[0].set_ylabel(f"{a.axis} bias [deg/s]")
            row[0].set_title(f"{a.axis}: slope at 25 degC {a.slope_25:.3g} ± {a.slope_25_sigma:.2g} (deg/s)/degC "
                             "(paper 0.1)", fontsize=9)
            row[0].legend(fontsize=7, loc="best")
            resid = b["bias"] - a.polynomial(b["temperature"])
            row[1].errorbar(b["temperature"], resid, yerr=b["sigma"], fmt="o", ms=3, color="C0")
            row[1].axhline(0.0, color="k", lw=0.8)
            row[1].set_ylabel("residual [deg/s]")
            row[1].set_title(f"rms {a.residual_rms:.2g} deg/s", fontsize=9)
        for ax in panels[-2]:
            ax.set_xlabel("temperature [degC]")
        step = max(1, len(time) // 5000)  # a plotted trace needs no more points than the panel has pixels
        bottom = panels[-1][0]
        bottom.plot(np.asarray(time)[::step], np.asarray(temperature)[::step], color="C1")
        bottom.set_xlabel("time [s]")
        bottom.set_ylabel("temperature [degC]")
        panels[-1][1].set_visible(False)
    return fig


def davar_figure(davars, time, temperature, *, verdicts=None):
    """The dynamic Allan deviation of each axis as a heat map (time across, tau up), the temperature below.

    The heat maps share one logarithmic colour scale, from the least to the largest deviation of all
    axes, and one colour bar, so that a colour is the same deviation in every panel and the axes
    compare by eye.

    Parameters
    ----------
    davars : dict of str to gyrolab.allan.dynamic.DynamicAllan
    time, temperature : ndarray, shape (n,), or None
        [s], [degC], on the davars' time axis; None: the log records no temperature (no panel for it).
    verdicts : dict of str to str, optional
        A few words per axis added to its panel's title (e.g. that it is not stationary).

    Returns
    -------
    matplotlib.figure.Figure
    """
    verdicts = verdicts or {}
    rows = len(davars) + (temperature is not None)
    with plotting.style_context():
        fig = mpl_figure.Figure(figsize=(8.0, 2.4 * rows), layout="constrained")
        panels = fig.subplots(rows, 1, squeeze=False, sharex=True)[:, 0]
        norm = shared_log_norm([d.deviation for d in davars.values()])
        meshes = []
        for ax, (axis, d) in zip(panels, davars.items()):
            dev = np.where(d.deviation > 0, d.deviation, np.nan)
            half = 0.5 * d.step
            edges_t = np.concatenate([d.time - half, [d.time[-1] + half]])
            lt = np.log10(d.tau)
            edges_tau = 10 ** np.concatenate([[lt[0] - 0.5 * (lt[1] - lt[0]) if lt.size > 1 else lt[0] - 0.5],
                                              0.5 * (lt[1:] + lt[:-1]),
                                              [lt[-1] + 0.5 * (lt[-1] - lt[-2]) if lt.size > 1 else lt[-1] + 0.5]])
            meshes.append(ax.pcolormesh(edges_t, edges_tau, dev.T, norm=norm, cmap="viridis"))
            plotting.fast_log_ticks(ax, "y")
            ax.set_ylabel(f"{axis}: tau [s]")
            extra = f"; {verdicts[axis]}" if axis in verdicts else ""
            ax.set_title(f"{axis}: window {d.window:g} s, step {d.step:g} s{extra}", fontsize=9)
        if meshes:
            bar = fig.colorbar(meshes[0], ax=list(panels[:len(meshes)]), label="Allan deviation [deg/s]", aspect=40)
            plotting.fast_log_ticks(bar.ax, "y")
        if temperature is not None:
            step = max(1, len(time) // 5000)
            panels[-1].plot(np.asarray(time)[::step], np.asarray(temperature)[::step], color="C1")
            panels[-1].set_ylabel("temperature [degC]")
        panels[-1].set_xlabel("time [s]")
        plotting.plain_log_labels(fig)
    return fig


def shared_log_norm(arrays):
    """One logarithmic colour scale for several heat maps: from the least to the largest positive finite value
    of all `arrays` (a LogNorm that scales itself when they hold none)."""
    values = np.concatenate([np.ravel(a) for a in arrays]) if arrays else np.empty(0)
    values = values[np.isfinite(values) & (values > 0)]
    if values.size == 0:
        return mpl_colors.LogNorm()
    return mpl_colors.LogNorm(vmin=float(values.min()), vmax=float(values.max()))

"""A published Allan deviation curve (``gyrolab fit``): :func:`read_curve`, :func:`fit_curve` (the GMM fit of
the record it came from), :func:`write_curve_outputs` and :func:`curve_figure`."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from numbers import Integral
from pathlib import Path

import numpy as np
import pandas as pd

from .. import __version__
from ..allan import fit_noise_terms
from ..errors import InputError
from .._lazy import lazy_import
from ..units import DEFAULT_TERMS

# matplotlib only when a plot is asked for: importing it costs about a second, which plot=False (the
# command line's --no-plot, the tests, a fleet without plots) does not pay.
mpl_figure = lazy_import("matplotlib.figure")
plotting = lazy_import("gyrolab.plotting")

from ..outputs import atomic_write_text
from .options import OptionError, one_of, positive_option
from .results import fit_dict, term_entries
from .sensors import GYRO


#: Rate units a published Allan deviation curve may be given in, with the factor to deg/s.
CURVE_UNITS = {"deg/s": 1.0, "rad/s": 180.0 / math.pi}
#: Largest relative change of a printed cluster time when it is snapped to a whole number of samples
#: (a curve printed to 3 significant digits is off by at most 0.5 %).
CURVE_TAU_SNAP = 0.005
#: Files :func:`write_curve_outputs` writes.
CURVE_OUTPUT_FILES = ("terms.json", "allan.png")


@dataclass(frozen=True, eq=False)
class CurveFit:
    """The noise terms of a published Allan deviation curve (see :func:`fit_curve`).

    Attributes
    ----------
    source : str
        Where the curve came from (a file name), for the JSON.
    tau : ndarray
        Cluster times, snapped to whole samples. [s]
    deviation : ndarray
        Overlapping Allan deviation at `tau`, converted to deg/s. [deg/s]
    unit : str
        The unit the curve was given in.
    n_samples : int
        Length of the record the curve was computed from.
    dt : float
        Its sample period. [s]
    tau_snap : float
        Largest relative change of a given tau by the snapping. [1]
    fit : gyrolab.allan.NoiseFit
        Method "gmm", terms in base units (rate in deg/s).
    """

    source: str
    tau: np.ndarray
    deviation: np.ndarray
    unit: str
    n_samples: int
    dt: float
    tau_snap: float
    fit: object

    def to_dict(self):
        """The content of ``terms.json``: the input, and the ``fit`` and ``terms`` blocks of characterization.json."""
        return {
            "gyrolab_version": __version__,
            "input": {
                "curve": self.source,
                "unit": self.unit,
                "points": int(self.tau.size),
                "tau_range_s": [float(self.tau[0]), float(self.tau[-1])],
                "samples": self.n_samples,
                "sample_rate_hz": 1.0 / self.dt,
                "tau_snapped_max_relative_change": self.tau_snap,
                "assumed": "the overlapping Allan deviation (NIST SP 1065 eq. 11) of a record of `samples` "
                           "samples at `sample_rate_hz`; its covariance is computed from that length",
            },
            "fit": fit_dict(self.fit, "gmm", GYRO),
            "terms": term_entries(self.fit, "gmm", GYRO),
            "units": "datasheet units (value, uncertainty, upper_limit, unit); 'si' and 'base' give the same in SI "
                     "and in deg/s-based units",
        }


def read_curve(path, *, tau_column=None, adev_column=None):
    """Read a published Allan deviation curve: a table of cluster times and deviations.

    Comma, tab or whitespace separated, ``#`` comment lines, a header row
    (columns named or chosen by 0-based position). Without `tau_column` the
    first column whose name contains "tau" is taken (else the first);
    without `adev_column` the first other one whose name contains "dev",
    "sigma" or "adev" (else the next).

    Parameters
    ----------
    path : str or Path
    tau_column, adev_column : str or int, optional
        Column names, or 0-based positions.

    Returns
    -------
    tau : ndarray
        [s]
    adev : ndarray
        [the curve's unit]

    Raises
    ------
    InputError
        Unreadable file, a missing column, non-numeric, non-positive or repeated values.
    """
    path = Path(path)
    try:
        frame = pd.read_csv(path, sep=None, engine="python", comment="#")
    except (OSError, ValueError, pd.errors.ParserError) as exc:
        raise InputError(f"cannot read the curve: {exc}", "give a table with a header row, e.g. tau_s,adev",
                         file=path) from None
    cols = [str(c).strip() for c in frame.columns]
    frame.columns = cols

    def pick(given, words, exclude, what):
        if given is None:
            named = [c for c in cols if c not in exclude and any(w in c.lower() for w in words)]
            rest = [c for c in cols if c not in exclude]
            if not (named or rest):
                raise InputError(f"has no column left for the {what}", f"pass --{what}-column", file=path)
            return (named or rest)[0]
        if isinstance(given, int) or str(given).isdigit():
            k = int(given)
            if not 0 <= k < len(cols):
                raise InputError(f"has {len(cols)} columns, no column {k} (0-based) for the {what}",
                                 f"columns: {', '.join(cols)}", file=path)
            return cols[k]
        if str(given) not in cols:
            raise InputError(f"has no column {given!r} for the {what}", f"columns: {', '.join(cols)}", file=path)
        return str(given)

    tau_name = pick(tau_column, ("tau",), (), "tau")
    adev_name = pick(adev_column, ("adev", "dev", "sigma"), (tau_name,), "adev")
    out = []
    for name in (tau_name, adev_name):
        values = pd.to_numeric(frame[name], errors="coerce").to_numpy(dtype=np.float64)
        bad = ~(np.isfinite(values) & (values > 0))
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise InputError(f"data row {row + 1} (after the header): {frame[name].iloc[row]!r} is not a positive "
                             "number", "check the column", file=path, column=name)
        out.append(values)
    tau, adev = out
    if tau.size < 4:
        raise InputError(f"has {tau.size} points; a fit needs at least 4", file=path)
    if np.unique(tau).size != tau.size:
        raise InputError("repeats a cluster time", "give each tau once", file=path, column=tau_name)
    return tau, adev


def fit_curve(tau, adev, *, unit, n_samples, sample_rate, source="curve"):
    """Fit the noise terms of a published Allan deviation curve (method "gmm", :func:`gyrolab.allan.fit_noise_terms`).

    Curves from imu_utils, Stable32, allantools or a datasheet give the
    deviation at some cluster times but not the record: its length and rate
    are what the covariance of the points (and so the weights and the
    uncertainties) follows from. The curve must be the *overlapping* Allan
    deviation; cluster times printed to a few digits are snapped to whole
    numbers of samples (at most :data:`CURVE_TAU_SNAP` relative change).

    Parameters
    ----------
    tau : array_like
        Cluster times. [s]
    adev : array_like
        Overlapping Allan deviation. [`unit`]
    unit : {"deg/s", "rad/s"}
    n_samples : int
        Length of the record the curve came from, >= 4.
    sample_rate : float
        Its sample rate, > 0. [Hz]
    source : str
        A name for the curve, for the JSON.

    Returns
    -------
    CurveFit

    Raises
    ------
    OptionError
        A bad unit, length or rate.
    InputError
        Cluster times that are not whole numbers of samples, or a curve the fit rejects.
    """
    one_of("unit", unit, tuple(CURVE_UNITS), "curve unit")
    rate = positive_option("sample_rate", sample_rate, "Hz")
    if isinstance(n_samples, bool) or not isinstance(n_samples, Integral) or n_samples < 4:
        raise OptionError("n_samples", f"{{@n_samples}} must be a whole number >= 4, got {n_samples!r}")
    dt = 1.0 / rate
    tau = np.asarray(tau, dtype=np.float64)
    dev = np.asarray(adev, dtype=np.float64) * CURVE_UNITS[unit]
    m = np.maximum(np.round(tau * rate), 1.0)
    change = np.abs(m * dt - tau) / tau
    if np.any(change > CURVE_TAU_SNAP):
        k = int(np.argmax(change))
        raise InputError(
            f"tau = {tau[k]:g} s is not a whole number of samples at {rate:g} Hz ({tau[k] * rate:.4g} samples)",
            "check the sample rate (the curve's tau are multiples of its sample period)",
            file=source,
        )
    if np.unique(m).size != m.size:
        raise InputError("two cluster times round to the same number of samples", "check the sample rate",
                         file=source)
    order = np.argsort(m)
    m, dev = m[order], dev[order]
    snapped = m * dt
    fit = fit_noise_terms((snapped, dev**2), "gmm", terms=DEFAULT_TERMS + ("GM",), rate_unit="deg/s",
                          n_samples=int(n_samples), dt=dt)
    return CurveFit(source=str(source), tau=snapped, deviation=dev, unit=unit, n_samples=int(n_samples), dt=dt,
                    tau_snap=float(change.max()), fit=fit)


def write_curve_outputs(curve, out_dir, *, plot=True):
    """Write terms.json (and allan.png, the curve with the fit) into `out_dir`; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "terms.json"
    atomic_write_text(path, json.dumps(curve.to_dict(), indent=2, allow_nan=False) + "\n")
    written = [path]
    if plot:
        written.append(plotting.save_figure(curve_figure(curve), out, "allan", formats=("png",))[0])
    return written


def curve_figure(curve):
    """The figure of a curve's allan.png: the points given, the fit and one line per fitted component.

    Parameters
    ----------
    curve : CurveFit

    Returns
    -------
    matplotlib.figure.Figure
        A bare Figure with one axes; its legend: the points, the fit, then each
        component with a curve (:func:`gyrolab.plotting.plot_noise_fit`).
    """
    with plotting.style_context():
        fig = mpl_figure.Figure(figsize=(5.0, 3.8), layout="constrained")
        ax = fig.subplots()
        ax.loglog(curve.tau, curve.deviation, "o", ms=3, color="C0", label=f"{curve.source} (given)")
        tau = np.geomspace(curve.tau[0], curve.tau[-1], 200)
        plotting.plot_noise_fit(curve.fit, tau, ax, label=f"fit ({curve.fit.model})")
        ax.set_xlabel("tau [s]")
        ax.set_ylabel("Allan deviation [deg/s]")
        ax.set_ylim(curve.deviation.min() / 3.0, curve.deviation.max() * 3.0)
        ax.legend(fontsize=7, loc="lower left")
    return fig

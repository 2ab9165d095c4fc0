"""A published Allan deviation curve (``gyrolab fit``): :func:`read_curve`, :func:`fit_curve` (the GMM fit of
the record it came from), :func:`write_curve_outputs` and :func:`curve_figure`."""

from __future__ import annotations

import json
import math
import stat
from dataclasses import dataclass
from numbers import Integral
from pathlib import Path

import numpy as np

from .. import __version__
from .._lazy import lazy_import
from ..allan import fit_noise_terms
from ..errors import InputError
from ..outputs import OutputFolder, check_output_folder, json_document
from ..units import DEFAULT_TERMS
from .options import OptionError, one_of, positive_option
from .results import fit_dict, term_entries
from .sensors import GYRO

# matplotlib only when a plot is asked for: importing it costs about a second, which plot=False (a fit
# without its figure, the tests) does not pay.
mpl_figure = lazy_import("matplotlib.figure")
plotting = lazy_import("gyrolab.plotting")

#: Rate units a published Allan deviation curve may be given in, with the factor to deg/s.
CURVE_UNITS = {"deg/s": 1.0, "rad/s": 180.0 / math.pi}
#: Largest relative change of a printed cluster time when it is snapped to a whole number of samples
#: (a curve printed to 3 significant digits is off by at most 0.5 %).
CURVE_TAU_SNAP = 0.005
#: Files :func:`write_curve_outputs` writes.
CURVE_OUTPUT_FILES = ("terms.json", "allan.png")
#: Largest curve file read [bytes]: a curve is a table of at most MAX_CURVE_POINTS short lines.
MAX_CURVE_BYTES = 1 << 24
#: Most points of a curve: the GMM fit inverts a covariance of points x points (1000: 100 per decade, the
#: characterisation's own limit, over 10 decades of cluster times).
MAX_CURVE_POINTS = 1000
#: Longest record a curve may state, in multiples of its longest cluster time [samples per sample]. A tool
#: prints cluster times up to a half to a hundredth of its record's length; at 1e9 (measured on 3 curves of
#: 5-7 points) the points' covariance is singular to double precision and the fit fails (LinAlgError).
MAX_SAMPLES_PER_TAU = 1e6
_DELIMITERS = (",", "\t", ";")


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

    UTF-8 text; comma, tab, semicolon or whitespace separated (the header
    row's delimiter); ``#`` starts a comment; fields may be quoted. The first
    row names the columns (a first row of numbers is data, its columns named
    by position). Without `tau_column` the first column whose name contains
    "tau" is taken (else the first); without `adev_column` the first other
    one whose name contains "dev", "sigma" or "adev" (else the next). The
    cluster times must increase from row to row, every value must be a
    positive finite number, and at least 4 points are needed.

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
        One line naming the file and the line: a file that is not a regular
        UTF-8 text file, an empty one, a missing column, a row of another number
        of fields, a value that is not a positive number, cluster times that do
        not increase, fewer than 4 or more than :data:`MAX_CURVE_POINTS` points.
    """
    path = Path(path)
    rows = _curve_rows(path)
    if not rows:
        raise InputError("is empty (no header row and no points)", "give a table with a header row, e.g. tau_s,adev",
                         file=path)
    header_line, header = rows[0]
    if all(_number(f) is not None for f in header):
        cols, data = [str(k) for k in range(len(header))], rows
    else:
        cols, data = header, rows[1:]
    tau_name = _pick(cols, tau_column, ("tau",), (), "tau", path)
    adev_name = _pick(cols, adev_column, ("adev", "dev", "sigma"), (tau_name,), "adev", path)
    if len(data) > MAX_CURVE_POINTS:
        raise InputError(f"has {len(data)} points, more than the {MAX_CURVE_POINTS} a fit takes",
                         "give the curve at fewer cluster times (e.g. 10 to 100 per decade)", file=path)
    k_tau, k_adev = cols.index(tau_name), cols.index(adev_name)
    tau, adev = [], []
    for row, (line, fields) in enumerate(data, start=1):
        if len(fields) != len(cols):
            raise InputError(f"has {len(fields)} fields where the header row (line {header_line}) has {len(cols)}",
                             "give every row the same columns", file=path, line=line)
        for k, name, out in ((k_tau, tau_name, tau), (k_adev, adev_name, adev)):
            v = _number(fields[k])
            if v is None or not (math.isfinite(v) and v > 0):
                raise InputError(f"data row {row} (after the header): {fields[k]!r} is not a positive finite number",
                                 "check the column", file=path, line=line, column=name)
            out.append(v)
        if len(tau) > 1 and not tau[-1] > tau[-2]:
            raise InputError(f"tau = {tau[-1]:g} s does not increase from the row before ({tau[-2]:g} s)",
                             "give the points in increasing tau, each once", file=path, line=line, column=tau_name)
    if len(tau) < 4:
        raise InputError(f"has {len(tau)} point(s); a fit needs at least 4", file=path)
    return np.array(tau), np.array(adev)


def _curve_rows(path):
    """The curve file's rows with content: [(line number, [fields])], comments and blank lines left out."""
    try:
        st = path.stat()
    except OSError as exc:
        raise InputError(f"cannot read the curve ({exc.strerror or exc})", "check the path", file=path) from None
    if not stat.S_ISREG(st.st_mode):
        raise InputError("is not a regular file", "give the curve as a text file", file=path)
    if st.st_size > MAX_CURVE_BYTES:
        raise InputError(f"is {st.st_size} bytes; a curve is a small table (at most {MAX_CURVE_BYTES} bytes)",
                         "give the curve's cluster times and deviations only", file=path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read the curve ({exc.strerror or exc})", "check the path", file=path) from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise InputError(f"is not UTF-8 text (byte {data[exc.start]:#04x})", "save the curve as UTF-8 text",
                         file=path, line=line) from None
    rows, delimiter = [], None
    for number, raw in enumerate(text.splitlines(), start=1):
        content = raw.split("#", 1)[0].strip()
        if not content:
            continue
        if delimiter is None:
            delimiter = next((d for d in _DELIMITERS if d in content), "")
        fields = content.split(delimiter) if delimiter else content.split()
        rows.append((number, [f.strip().strip("\"'").strip() for f in fields]))
    return rows


def _number(text):
    """`text` as a float, or None."""
    try:
        return float(text)
    except ValueError:
        return None


def _pick(cols, given, words, exclude, what, path):
    """The column `given` (a name or a 0-based position), or the first named with one of `words`, else the next."""
    parameter = f"{{@{what}_column}}"
    if given is None:
        named = [c for c in cols if c not in exclude and any(w in c.lower() for w in words)]
        rest = [c for c in cols if c not in exclude]
        if not (named or rest):
            raise InputError(f"has no column left for the {what}", f"name one with {parameter}; columns: "
                             f"{', '.join(cols)}", file=path)
        return (named or rest)[0]
    if isinstance(given, int) or str(given).isdigit():
        k = int(given)
        if not 0 <= k < len(cols):
            raise InputError(f"has {len(cols)} columns, no column {k} (0-based) for the {what} ({parameter})",
                             f"columns: {', '.join(cols)}", file=path)
        return cols[k]
    if str(given) not in cols:
        raise InputError(f"has no column {given!r} for the {what} ({parameter})", f"columns: {', '.join(cols)}",
                         file=path)
    return str(given)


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
        Cluster times, increasing. [s]
    adev : array_like
        Overlapping Allan deviation, positive. [`unit`]
    unit : {"deg/s", "rad/s"}
    n_samples : int
        Length of the record the curve came from: at least 2 m for the
        longest cluster time of m samples, at most :data:`MAX_SAMPLES_PER_TAU` m.
    sample_rate : float
        Its sample rate, > 0. [Hz]
    source : str
        A name for the curve, for the JSON and the messages.

    Returns
    -------
    CurveFit

    Raises
    ------
    OptionError
        A bad unit, rate, or a length the curve's cluster times rule out.
    InputError
        Points that are not positive, finite and in increasing tau (at least
        4), cluster times that are not whole numbers of samples, or a curve
        the fit rejects.
    """
    one_of("unit", unit, tuple(CURVE_UNITS), "curve unit")
    rate = positive_option("sample_rate", sample_rate, "Hz")
    if isinstance(n_samples, bool) or not isinstance(n_samples, Integral) or n_samples < 4:
        raise OptionError("n_samples", f"{{@n_samples}} must be a whole number >= 4, got {n_samples!r}")
    dt = 1.0 / rate
    tau = np.asarray(tau, dtype=np.float64).ravel()
    dev = np.asarray(adev, dtype=np.float64).ravel()
    _check_points(tau, dev, source)
    dev = dev * CURVE_UNITS[unit]
    with np.errstate(over="ignore", invalid="ignore"):
        m = np.maximum(np.round(tau * rate), 1.0)
        change = np.abs(m * dt - tau) / tau
    if not np.all(change <= CURVE_TAU_SNAP):
        k = int(np.argmax(np.where(np.isfinite(change), change, np.inf)))
        raise InputError(
            f"tau = {tau[k]:g} s is not a whole number of samples at {rate:g} Hz ({tau[k] * rate:.4g} samples)",
            "check {@sample_rate} (the curve's tau are multiples of its sample period)",
            file=source,
        )
    if np.unique(m).size != m.size:
        raise InputError("two cluster times round to the same number of samples", "check {@sample_rate}",
                         file=source)
    longest = float(m[-1])
    if n_samples < 2 * longest:
        raise OptionError("n_samples", f"{{@n_samples}} {n_samples} is too short for the curve's longest cluster "
                                       f"time, {tau[-1]:g} s = {longest:.6g} samples: the overlapping Allan deviation "
                                       f"there needs a record of at least {2 * longest:.6g} samples; check "
                                       "{@n_samples} and {@sample_rate}")
    if n_samples > MAX_SAMPLES_PER_TAU * longest:
        raise OptionError("n_samples", f"{{@n_samples}} {n_samples} is more than {MAX_SAMPLES_PER_TAU:g} times the "
                                       f"curve's longest cluster time ({longest:.6g} samples): a curve reaches to "
                                       "within a hundredth or so of its record's length, and so long a record makes "
                                       "the points' covariance singular; check {@n_samples} and {@sample_rate}")
    snapped = m * dt
    try:
        fit = fit_noise_terms((snapped, dev**2), "gmm", terms=DEFAULT_TERMS + ("GM",), rate_unit="deg/s",
                              n_samples=int(n_samples), dt=dt)
    except InputError as exc:
        raise InputError(exc.what_template, exc.hint_template, file=source) from None
    return CurveFit(source=str(source), tau=snapped, deviation=dev, unit=unit, n_samples=int(n_samples), dt=dt,
                    tau_snap=float(change.max()), fit=fit)


def _check_points(tau, dev, source):
    """Refuse (InputError) points a curve cannot have: unequal lengths, fewer than 4, not positive, tau not increasing."""
    if tau.size != dev.size:
        raise InputError(f"has {tau.size} cluster times but {dev.size} deviations", file=source)
    if tau.size < 4:
        raise InputError(f"has {tau.size} point(s); a fit needs at least 4", file=source)
    for values, what in ((tau, "tau"), (dev, "deviation")):
        bad = ~(np.isfinite(values) & (values > 0))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise InputError(f"point {k + 1}: {what} {values[k]!r} is not a positive finite number", file=source)
    if np.any(np.diff(tau) <= 0):
        k = int(np.flatnonzero(np.diff(tau) <= 0)[0]) + 1
        raise InputError(f"point {k + 1}: tau = {tau[k]:g} s does not increase from the point before "
                         f"({tau[k - 1]:g} s)", "give the points in increasing tau, each once", file=source)


def _fit_before_manifests(folder):
    """Whether `folder` holds a terms.json of a gyrolab fit from before output manifests."""
    doc = json_document(Path(folder) / "terms.json")
    return doc is not None and "gyrolab_version" in doc and "curve" in (doc.get("input") or {})


def check_curve_outputs(out_dir, *, plot=True, inputs=()):
    """Refuse (one line, :class:`gyrolab.outputs.OutputError`) an `out_dir` :func:`write_curve_outputs` may not write.

    Nothing is written: a file, a folder inside an input, or a terms.json or
    allan.png there that gyrolab did not write (or a link) is refused.
    """
    names = [n for n in CURVE_OUTPUT_FILES if plot or n != "allan.png"]
    check_output_folder(out_dir, names, inputs=inputs, adopt=_fit_before_manifests)


def write_curve_outputs(curve, out_dir, *, plot=True, inputs=()):
    """Write terms.json (and allan.png, the curve with the fit) into `out_dir` as one set; returns the paths.

    Through a :class:`gyrolab.outputs.OutputFolder`: both files are swapped in
    together and listed in the folder's manifest; files gyrolab did not write
    are never replaced (see :func:`check_curve_outputs`), and a previous
    allan.png is removed when `plot` is False.

    Parameters
    ----------
    curve : CurveFit
    out_dir : str or Path
        Created if missing.
    plot : bool
    inputs : iterable of str or Path
        The curve file: never overwritten.

    Returns
    -------
    list of Path
    """
    with OutputFolder(out_dir, writer=f"gyrolab fit {__version__}", inputs=inputs,
                      adopt=_fit_before_manifests) as tx:
        check_curve_outputs(tx.folder, plot=plot, inputs=inputs)
        tx.write_text("terms.json", json.dumps(curve.to_dict(), indent=2, allow_nan=False) + "\n")
        if plot:
            plotting.save_figure(curve_figure(curve), tx.staging, "allan", formats=("png",))
    return [tx.folder / name for name in CURVE_OUTPUT_FILES if tx.folder / name in tx.written]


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

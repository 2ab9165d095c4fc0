"""The files a characterisation delivers: :func:`write_outputs` (``characterization.json``, ``allan.csv``,
``allan.png``, ``kalibr_imu.yaml``; with a :class:`~gyrolab.characterize.davar.DavarRequest`, ``davar.json``
and ``davar.png``) into an output folder as one transaction, :func:`check_outputs` before
the analysis, and the figure (:func:`allan_figure`)."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from .. import __version__
from .._lazy import lazy_import
from ..kalibr import kalibr_yaml_text, missing_keys
from ..outputs import OutputFolder, check_output_folder, json_document

# matplotlib only when a plot is asked for: plot=False (a run without its figure, the tests, a
# fleet without plots) never imports it.
mpl_figure = lazy_import("matplotlib.figure")
plotting = lazy_import("gyrolab.plotting")
# the dynamic Allan deviation only when asked for (gyrolab characterize --davar)
davar_files = lazy_import("gyrolab.characterize.davar")


#: Files :func:`write_outputs` writes.
OUTPUT_FILES = ("characterization.json", "allan.csv", "allan.png", "kalibr_imu.yaml")
#: Files :func:`write_outputs` adds with a :class:`~gyrolab.characterize.davar.DavarRequest` (davar.png with plots).
DAVAR_FILES = ("davar.json", "davar.png")


def _written_before_manifests(folder):
    """Whether `folder` holds a characterization.json of a gyrolab from before output manifests."""
    doc = json_document(Path(folder) / "characterization.json")
    return doc is not None and "gyrolab_version" in doc and "input" in doc


def check_outputs(out_dir, *, plot=True, inputs=(), davar=False):
    """Refuse (one line) an `out_dir` that :func:`write_outputs` may not write into; writes nothing.

    Parameters
    ----------
    out_dir : str or Path
    plot : bool
        Whether allan.png will be written.
    inputs : iterable of Path
        What the run reads.
    davar : bool
        Whether davar.json (and with `plot` davar.png) will be written.

    Raises
    ------
    gyrolab.outputs.OutputError
        See :func:`write_outputs`.
    """
    names = [n for n in OUTPUT_FILES if plot or n != "allan.png"]
    names += [n for n in DAVAR_FILES if plot or n != "davar.png"] if davar else []
    check_output_folder(out_dir, names, inputs=inputs, adopt=_written_before_manifests)


def write_outputs(char, out_dir, *, plot=True, inputs=None, davar=None):
    """Write characterization.json, allan.csv, allan.png and kalibr_imu.yaml (and the dynamic Allan deviation's
    davar.json and davar.png) into `out_dir`, as one set.

    kalibr_imu.yaml only where the log has an accelerometer: Kalibr's reader refuses a file without its keys
    (a note says so, and the gyro's values are in the JSON's ``kalibr``).

    Through a :class:`gyrolab.outputs.OutputFolder`: the files are written into
    a staging folder and swapped in together, so a failure or an interrupt
    leaves the previous set complete; only files gyrolab wrote there before
    (listed in its manifest, unchanged) are replaced, and a previous
    allan.png is removed when `plot` is False (and davar.json, davar.png
    without `davar`).

    Parameters
    ----------
    char : Characterization
        From :func:`characterize`.
    out_dir : str or Path
        Created if missing.
    plot : bool
        Write allan.png.
    inputs : iterable of Path, optional
        What the run read (default: the log's path); never overwritten.
    davar : gyrolab.characterize.davar.DavarRequest, optional
        The request the run was given (:func:`characterize_path`'s `davar`): its numbers as davar.json, and
        with `plot` its figure as davar.png.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    gyrolab.outputs.OutputError
        `out_dir` is a file, lies in the input, or holds a file under one of
        these names that gyrolab did not write (or a link); or a write failed
        (a full disk), naming the file.
    """
    if inputs is None:
        path = Path(char.log.path)
        inputs = [path] + ([path.with_name(name) for name in char.log.files] if path.is_file() else [])
    with OutputFolder(out_dir, writer=f"gyrolab characterize {__version__}", inputs=inputs,
                      adopt=_written_before_manifests) as tx:
        check_outputs(tx.folder, plot=plot, inputs=inputs, davar=davar is not None)
        tx.write_text("characterization.json", json.dumps(char.to_dict(), indent=2, allow_nan=False) + "\n")
        tx.write_text("allan.csv", allan_csv_text(char))
        if plot:
            _plot(char, tx.staging)
        if not missing_keys(char.kalibr):  # a file Kalibr's reader refuses is not written (a note says so)
            tx.write_text("kalibr_imu.yaml", kalibr_yaml_text(char.kalibr, char.kalibr_comments))
        if davar is not None:
            tx.write_text("davar.json", davar_files.davar_json_text(davar, char))
            if plot:
                plotting.save_figure(davar_files.davar_figure_of(davar), tx.staging, "davar", formats=("png",))
    return [tx.folder / name for name in OUTPUT_FILES + DAVAR_FILES if tx.folder / name in tx.written]


#: Columns of allan.csv: the sensor and axis, then :meth:`gyrolab.allan.AllanResult.to_frame`'s, the rate
#: unit and the fitted model's Allan deviation at each tau.
ALLAN_CSV_COLUMNS = ("sensor", "axis", "tau_s", "adev", "adev_lo", "adev_hi", "avar", "edf", "alpha", "n_terms",
                     "unit", "fit")


def allan_csv_text(char):
    """allan.csv's text: one row per sensor, axis and tau (:data:`ALLAN_CSV_COLUMNS`).

    Floats as ``%.10g`` (a NaN as an empty field), integers as integers, text quoted where CSV needs it;
    written without pandas, which a Parquet run would import for this table alone.

    Parameters
    ----------
    char : Characterization

    Returns
    -------
    str
    """
    def number(x):
        x = float(x)
        return "" if math.isnan(x) else "%.10g" % x

    buf = io.StringIO()
    out = csv.writer(buf, lineterminator="\n")
    out.writerow(ALLAN_CSV_COLUMNS)
    for a in char.axes.values():
        r = a.allan
        fit = a.fit.predict(r.tau)
        for i in range(len(r)):
            floats = (number(v[i]) for v in (r.tau, r.deviation, r.ci_low, r.ci_high, r.variance, r.edf))
            out.writerow((a.sensor.key, a.axis, *floats, int(r.alpha[i]), int(r.n_terms[i]), a.sensor.rate_unit,
                          number(fit[i])))
    return buf.getvalue()


def allan_figure(char):
    """The figure of allan.png: per sensor a row, per axis the Allan deviation with the fit and its components.

    Each panel's legend has the curve, the fit and one entry per component of
    the fitted model that has a curve (:meth:`gyrolab.allan.NoiseFit.components`),
    labelled in the sensor's reporting units and coloured by kind
    (:mod:`gyrolab.components`).

    Parameters
    ----------
    char : Characterization

    Returns
    -------
    matplotlib.figure.Figure
        A bare Figure (no pyplot): the axes are ``fig.axes``, sensor by sensor,
        axis by axis (an unused panel hidden).
    """
    rows = [char.sensor_axes(kind) for kind in char.sensors]
    rows = [r for r in rows if r]
    ncol = max(len(r) for r in rows)
    with plotting.style_context():
        fig = mpl_figure.Figure(figsize=(4.2 * ncol, 3.6 * len(rows)), layout="constrained")
        axs = fig.subplots(len(rows), ncol, squeeze=False)
        for r, row in enumerate(rows):
            for c in range(ncol):
                ax = axs[r][c]
                if c >= len(row):
                    ax.set_visible(False)
                    continue
                a = row[c]
                res, fit = a.allan, a.fit
                plotting.plot_allan(res, ax, label=f"{a.label} ({res.confidence:.1%} CI)", unit=a.sensor.rate_unit,
                                    color="C0")
                tau = np.geomspace(res.tau[0], res.tau[-1], 200)
                plotting.plot_noise_fit(fit, tau, ax, system=a.sensor.system, rate_unit=a.sensor.rate_unit,
                                        label="fit")
                lo = float(np.min(res.ci_low[res.ci_low > 0])) if np.any(res.ci_low > 0) else float(np.min(res.deviation))
                hi = float(np.max(res.ci_high))
                ax.set_ylim(lo / 3.0, hi * 3.0)  # term lines far below the data would stretch the axis
                ax.set_title(a.label, fontsize=10)
                ax.legend(fontsize=7, loc="lower left")  # "best" is slow on long curves
    return fig


def _plot(char, out):
    return plotting.save_figure(allan_figure(char), out, "allan", formats=("png",))[0]



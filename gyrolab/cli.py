"""The ``gyrolab`` command line: characterise a gyro from its log, simulate a log, build the report.

::

    gyrolab characterize LOG [options]   # noise terms, Allan plot, Kalibr file
    gyrolab simulate OUT [options]       # a log with known noise, to check the chain
    gyrolab report [options]             # the HTML report (as `make report`)

Every option, output file and unit is documented in the README (Command line reference) and by
``gyrolab <command> --help``. Bad input ends with one line on stderr,
``gyrolab: error: <file>, line L, column C: what; what to do``, and exit
status 2; input files are only read.

:func:`characterize` and :func:`write_outputs` are the library side of
``gyrolab characterize``, usable from a notebook.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time as _time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import __version__
from ._validate import choice, positive
from .errors import GyrolabError, InputError

__all__ = [
    "DEFAULT_TERMS",
    "MIN_SAMPLES",
    "Characterization",
    "characterize",
    "write_outputs",
    "build_parser",
    "main",
]

#: Noise terms fitted by default (IEEE Std 952 symbols; the weighted fit is
#: non-negative, so a term the data do not show comes out 0). The rate ramp R
#: is left out: in a static log an upturn at long tau is what the rate random
#: walk K describes (and what Kalibr needs), and R competes with K for it;
#: ``terms=("Q", "N", "B", "K", "R")`` (``--terms Q,N,B,K,R``) puts it back.
DEFAULT_TERMS = ("Q", "N", "B", "K")
#: Fewest samples ``characterize`` accepts (an Allan curve needs a few decades of tau).
MIN_SAMPLES = 100
#: Output files of ``gyrolab characterize``.
OUTPUT_FILES = ("characterization.json", "allan.csv", "allan.png", "kalibr_imu.yaml")

_TERM_NAMES = {
    "Q": "quantization",
    "N": "angle_random_walk",
    "B": "bias_instability",
    "K": "rate_random_walk",
    "R": "rate_ramp",
}
# Accelerometer terms in SI, from the fit's base values (input unit m/s^2):
# symbol -> (name, unit).
_ACCEL_TERMS = {
    "Q": ("quantization", "m/s"),
    "N": ("velocity_random_walk", "m/s^2/sqrt(Hz)"),
    "B": ("bias_instability", "m/s^2"),
    "K": ("acceleration_random_walk", "m/s^3/sqrt(Hz)"),
    "R": ("acceleration_ramp", "m/s^3"),
}
_METHOD_TEXT = {
    "weighted": (
        "weighted non-negative least squares of the overlapping Allan variance on the IEEE Std 952-1997 "
        "basis (eq. 14: sigma^2 = 3Q^2/tau^2 + N^2/tau + (2 ln2/pi) B^2 + K^2 tau/3 + R^2 tau^2/2), "
        "weights 1/standard error from the Greenhall edf; uncertainty 1 sigma from the fit covariance "
        "(optimistic: neighbouring Allan points are correlated)"
    ),
    "ols": (
        "ordinary least squares of the overlapping Allan variance on tau^n, n = -2..2 (the paper's eq. 14); "
        "uncertainty 1 sigma from the sandwich covariance"
    ),
}


# ---------------------------------------------------------------------------
# progress


class _Progress:
    """Stage lines on stderr ('gyrolab: reading ... 3.1 s'), when enabled."""

    def __init__(self, enabled):
        self.enabled = bool(enabled)
        self.start = _time.perf_counter()

    def __call__(self, message):
        if self.enabled:
            print(f"gyrolab: [{_time.perf_counter() - self.start:6.1f} s] {message}", file=sys.stderr, flush=True)


def _no_progress(message):
    return None


# ---------------------------------------------------------------------------
# the analysis


@dataclass
class Characterization:
    """What ``gyrolab characterize`` found in a log.

    Attributes
    ----------
    summary : dict
        The content of ``characterization.json`` (JSON-ready, no NaN).
    allan : dict
        ``{(sensor, axis): AllanResult}``, sensor ``"gyro"`` [deg/s] or ``"accel"`` [m/s^2].
    fits : dict
        ``{(sensor, axis): NoiseFit}``, same keys.
    kalibr : dict
        The values of ``kalibr_imu.yaml``.
    kalibr_comments : list of str
        The comment lines of ``kalibr_imu.yaml``.
    notes : list of str
        Things the user should know (gaps split off, outliers, skipped parts).
    """

    summary: dict
    allan: dict = field(default_factory=dict)
    fits: dict = field(default_factory=dict)
    kalibr: dict = field(default_factory=dict)
    kalibr_comments: list = field(default_factory=list)
    notes: list = field(default_factory=list)


def _finite_or_none(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _apply_gap_policy(log, gaps, notes):
    from .timing import GAP_POLICIES

    choice(gaps, GAP_POLICIES, "gap policy (--gaps)")
    t = log.timing
    info = {"policy": gaps}
    if t.n_gaps == 0:
        info["action"] = "none needed (no gaps)"
        return log, info
    start, stop = t.longest_segment()
    first = int(t.gap_index[0])
    if gaps == "refuse":
        where = {}
        if log.line_of is not None:
            line = log.line_of(first)
            if line is not None:
                where["line"] = line
        raise InputError(
            f"{t.n_gaps} gap(s) in the time stamps: {t.dropped_samples} dropped sample(s), the longest "
            f"{t.longest_gap_samples} sample(s) = {t.longest_gap_seconds:.6g} s; the first ends at sample {first} "
            f"(the interval after t = {float(t.gap_time[0]):.6g} s)",
            f"pass --gaps split to analyse the longest gap-free segment ({stop - start} samples, "
            f"{(stop - start) * t.dt:.6g} s), or --gaps ignore to treat the samples as contiguous",
            file=log.path,
            **where,
        )
    if gaps == "split":
        seg = log.segment(start, stop)
        info["action"] = (
            f"split at {t.n_gaps} gap(s); analysed the longest gap-free segment, samples {start}..{stop - 1} "
            f"({stop - start} of {t.n_samples})"
        )
        info["segment"] = {"start": start, "stop": stop, "samples": stop - start}
        notes.append(info["action"])
        return seg, info
    info["action"] = (
        f"ignored: the {t.n_gaps} gap(s) ({t.dropped_samples} dropped samples) were treated as contiguous "
        "samples at the median interval; Allan values at long tau are slightly biased"
    )
    notes.append(info["action"])
    return log, info


def _outliers(log, sensor, arrays, policy, threshold, notes, offset=0):
    """Find (and with policy "exclude" replace) spikes; indices reported in the whole log's numbering."""
    from .timing import find_outliers, replace_outliers

    report = {}
    out = {}
    for axis, x in arrays.items():
        found = find_outliers(x, threshold)
        idx = found.index
        times = log.time[idx] if log.time is not None else idx * log.dt
        entry = {
            "count": found.count,
            "robust_sigma_of_first_difference": found.scale,
            "indices": (idx[:100] + offset).tolist(),
            "times_s": [float(v) for v in times[:100]],
            "listed_note": "all" if found.count <= 100 else f"the first 100 of {found.count}",
            "replaced": False,
        }
        if found.count and policy == "exclude":
            x = replace_outliers(x, idx)
            entry["replaced"] = True
            entry["replacement"] = "median of the nearest good neighbours (i-2, i-1, i+1, i+2)"
            notes.append(f"{sensor} {axis}: {found.count} spike(s) replaced by the median of their neighbours")
        elif found.count:
            notes.append(
                f"{sensor} {axis}: {found.count} spike(s) found and kept (they inflate the short-tau Allan "
                "deviation; --outliers exclude replaces them)"
            )
        report[axis] = entry
        out[axis] = x
    return out, report


def _allan_and_fit(x, dt, *, per_decade, confidence, method, terms, tau_range, rate_unit, label, notes):
    from .allan import allan_deviation, fit_noise_terms, read_off_terms

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = allan_deviation(x, dt, taus="log", per_decade=per_decade, confidence=confidence)
        fit = fit_noise_terms(result, method, terms=terms, tau_range=tau_range, rate_unit=rate_unit)
        readoff = read_off_terms(result)
    for w in caught:
        notes.append(f"{label}: {w.message}")
    return result, fit, readoff


def _term_entry(term, system_units):
    entry = {
        "symbol": term.symbol,
        "defined": bool(term.defined),
        "note": term.note or None,
    }
    for system in ("datasheet", "si", "base"):
        value, unc, unit = term.in_units(system)
        entry[system] = {"value": _finite_or_none(value), "uncertainty": _finite_or_none(unc), "unit": unit}
    entry["value"] = entry[system_units]["value"]
    entry["uncertainty"] = entry[system_units]["uncertainty"]
    entry["unit"] = entry[system_units]["unit"]
    return entry


def _accel_term_entry(term):
    name, unit = _ACCEL_TERMS[term.symbol]
    return {
        "symbol": term.symbol,
        "defined": bool(term.defined),
        "note": term.note or None,
        "value": _finite_or_none(term.value),
        "uncertainty": _finite_or_none(term.uncertainty),
        "unit": unit,
    }, name


#: The Allan minimum is searched over cluster times with at least this many
#: non-overlapping clusters (m <= n / 10): beyond, a point has so few degrees
#: of freedom that the lowest of them is mostly chance, and min/0.664 would
#: understate B.
MIN_CLUSTERS_AT_MINIMUM = 10


def _allan_minimum(result, sensor):
    """The Allan minimum and the datasheet-style bias instability min(sigma) / 0.664."""
    from .allan import convert_term

    ok = np.asarray(result.m) * MIN_CLUSTERS_AT_MINIMUM <= result.n_samples
    if not ok.any():
        ok[0] = True
    cand = np.flatnonzero(ok)
    k = int(cand[np.argmin(np.asarray(result.deviation)[cand])])
    b = float(result.deviation[k]) / math.sqrt(2.0 * math.log(2.0) / math.pi)  # IEEE Std 952 C.1.3
    if sensor == "gyro":
        value, unit = convert_term("B", b, "datasheet")
    else:
        value, unit = b, "m/s^2"
    return {
        "tau_s": float(result.tau[k]),
        "deviation": float(result.deviation[k]),
        "deviation_ci": [float(result.ci_low[k]), float(result.ci_high[k])],
        "bias_instability": {
            "value": value,
            "unit": unit,
            "method": "min over tau of sigma(tau) / sqrt(2 ln 2 / pi) = min / 0.664 (the datasheet "
                      "convention; an upper bound on B where other terms add at that tau), over the taus "
                      f"with at least {MIN_CLUSTERS_AT_MINIMUM} non-overlapping clusters (tau <= "
                      f"{float(result.tau[cand[-1]]):.6g} s)",
        },
        "clusters_at_minimum": int(result.n_samples // max(int(result.m[k]), 1)),
    }


def _kalman_entry(fit, result):
    from .kalman import qr_from_fit

    entry = {
        "description": (
            "q, r of the paper's scalar Kalman filter (eqs. 7-12) from the fitted terms by "
            "gyrolab.kalman.qr_from_fit: r = N^2/dt; q = K^2 dt plus a Gauss-Markov stand-in for B "
            "with correlation time T_c = (tau at the Allan minimum)/1.89"
        ),
    }
    try:
        tuning = qr_from_fit(fit, result)
    except GyrolabError as exc:
        entry.update(q=None, r=None, correlation_time_s=None, note=str(exc))
        return entry
    entry.update(q=tuning.q, r=tuning.r, q_unit="(deg/s)^2 per step", r_unit="(deg/s)^2",
                 correlation_time_s=tuning.correlation_time, note=tuning.source)
    return entry


def characterize(
    log,
    *,
    gaps="refuse",
    outliers="keep",
    outlier_threshold=None,
    per_decade=10,
    confidence=0.683,
    method="weighted",
    terms=DEFAULT_TERMS,
    fit_tau_range=None,
    progress=None,
):
    """Characterise the noise of an IMU log: Allan deviation, noise terms, Kalman and Kalibr values.

    Per gyro (and accelerometer) axis: the overlapping Allan deviation on a
    log grid of cluster times with confidence intervals
    (:func:`gyrolab.allan.allan_deviation`), the noise-term fit of eq. 14
    (:func:`gyrolab.allan.fit_noise_terms`), the slope read-offs as a
    cross-check, and the Kalman filter's q, r (:func:`gyrolab.kalman.noise_to_qr`).

    Parameters
    ----------
    log : gyrolab.io.ImuLog
        From :func:`gyrolab.io.read_imu_log`.
    gaps : {"refuse", "split", "ignore"}
        What to do when the timestamps show dropped samples: raise an
        InputError saying so (default), analyse the longest gap-free segment,
        or treat the samples as contiguous. Never interpolated.
    outliers : {"keep", "exclude"}
        Single-sample spikes (:func:`gyrolab.timing.find_outliers`) are always
        reported; ``"exclude"`` replaces each by the median of its nearest good
        neighbours (:func:`gyrolab.timing.replace_outliers`) before the analysis.
    outlier_threshold : float, optional
        Spike threshold in robust standard deviations of the first difference
        (default :data:`gyrolab.timing.OUTLIER_THRESHOLD`, 8). [1]
    per_decade : int
        Cluster times per decade of the log grid.
    confidence : float
        Two-sided confidence level of the Allan intervals (0.683 = 1 sigma). [1]
    method : {"weighted", "ols"}
        Noise-term fit (see :func:`gyrolab.allan.fit_noise_terms`).
    terms : sequence of {"Q", "N", "B", "K", "R"}
        The terms fitted.
    fit_tau_range : (float or None, float or None), optional
        Fit only the Allan points with tau in this range, e.g. ``(0.2, None)``
        to leave out the shortest cluster times where a sensor's anti-alias
        filter bends the curve. [s]
    progress : callable, optional
        Called with a short message at each stage.

    Returns
    -------
    Characterization

    Raises
    ------
    InputError
        Gaps with ``gaps="refuse"``, a log too short (fewer than
        :data:`MIN_SAMPLES` samples), or anything the Allan analysis rejects.
    """
    from .kalibr import kalibr_values, rrw_upper_bound
    from .timing import OUTLIER_POLICIES, OUTLIER_THRESHOLD

    progress = progress or _no_progress
    choice(outliers, OUTLIER_POLICIES, "outlier policy (--outliers)")
    choice(method, ("weighted", "ols"), "fit method (--fit)")
    threshold = OUTLIER_THRESHOLD if outlier_threshold is None else positive(
        outlier_threshold, "--outlier-threshold", "robust standard deviations"
    )
    notes = list(log.inferred.get("notes", [])) + list(log.timing.notes)
    progress(
        f"timing: {log.timing.sample_rate:.6g} Hz, {log.timing.n_gaps} gap(s), "
        f"jitter {log.timing.jitter_std:.3g} s"
    )
    full_timing = log.timing
    log, gap_info = _apply_gap_policy(log, gaps, notes)
    n = log.n_samples
    if n < MIN_SAMPLES:
        raise InputError(
            f"has {n} samples{' in its longest gap-free segment' if gap_info.get('segment') else ''}; "
            f"an Allan analysis needs at least {MIN_SAMPLES}",
            "record a longer log (hours, for bias instability and rate random walk)",
            file=log.path,
        )
    dt = log.dt

    sensors = [("gyro", log.gyro)]
    if log.accel:
        sensors.append(("accel", log.accel))
    allan, fits, summary_sensors, outlier_report = {}, {}, {}, {}
    kal_gyro, kal_accel = {}, {}
    kalibr_notes = []
    for sensor, arrays in sensors:
        progress(f"outliers: {sensor}")
        arrays, outlier_report[sensor] = _outliers(
            log, sensor, arrays, outliers, threshold, notes, offset=gap_info.get("segment", {}).get("start", 0)
        )
        axes_out = {}
        for axis, x in arrays.items():
            label = f"{sensor} {axis}"
            if x[0] == x[-1] and np.all(x == x[0]):
                if sensor == "accel":
                    notes.append(f"{label} is constant ({x[0]:g} m/s^2 in every sample): not analysed")
                    continue
                raise InputError(
                    f"the gyro {axis} axis is constant ({x[0]:g} deg/s in every sample): there is no noise to analyse",
                    "check the column and the units (a gyro at rest still shows noise)",
                    file=log.path,
                )
            progress(f"Allan deviation and fit: {label} ({x.size} samples)")
            result, fit, readoff = _allan_and_fit(
                x, dt, per_decade=per_decade, confidence=confidence, method=method, terms=terms,
                tau_range=fit_tau_range, rate_unit="deg/s", label=label, notes=notes,
            )
            allan[(sensor, axis)] = result
            fits[(sensor, axis)] = fit
            entry = {
                "mean": float(np.mean(x)),
                "std": float(np.std(x)),
                "unit": "deg/s" if sensor == "gyro" else "m/s^2",
                "fit": {
                    "method": method,
                    "terms": list(fit.terms),
                    "tau_range_s": [float(fit.tau[0]), float(fit.tau[-1])],
                    "points": int(fit.tau.size),
                    "chi2": _finite_or_none(fit.chi2),
                    "dof": int(fit.dof),
                },
                "allan_minimum": _allan_minimum(result, sensor),
            }
            terms_out = {}
            for sym, term in fit.terms.items():
                if sensor == "gyro":
                    terms_out[_TERM_NAMES[sym]] = _term_entry(term, "datasheet")
                else:
                    e, name = _accel_term_entry(term)
                    terms_out[name] = e
            for name in terms_out:
                terms_out[name]["method"] = _METHOD_TEXT[method]
            entry["terms"] = terms_out
            ro = {}
            for sym, r in readoff.items():
                name = _TERM_NAMES[sym] if sensor == "gyro" else _ACCEL_TERMS[sym][0]
                if r.value is None:
                    ro[name] = {"value": None, "reason": r.reason}
                elif sensor == "gyro":
                    from .allan import convert_term

                    v, unit = convert_term(sym, r.value, "datasheet")
                    ro[name] = {"value": v, "unit": unit, "taus_s": [float(t) for t in r.taus]}
                else:
                    ro[name] = {"value": r.value, "unit": _ACCEL_TERMS[sym][1], "taus_s": [float(t) for t in r.taus]}
            entry["read_off"] = ro
            entry["read_off"]["method"] = (
                "classic slope read-offs (IEEE Std 952 Annex C): N at tau = 1 s on the -1/2 slope line, "
                "K at tau = 3 s on the +1/2 line, B = min(sigma over the flat part)/0.664"
            )
            # Kalibr: N and K in SI; K replaced by an upper bound when the fit found none.
            n_val = fit.angle_random_walk or 0.0
            k_val = fit.rate_random_walk or 0.0
            k_source = "fit"
            if not k_val > 0:
                k_val = rrw_upper_bound(result)
                k_source = "upper bound sqrt(3 sigma_hi^2 / tau), minimum over tau (the fit found no random walk)"
                kalibr_notes.append(f"{label}: no rate random walk in the fit; wrote its upper bound instead")
            if sensor == "gyro":
                kal_gyro[axis] = (math.radians(n_val), math.radians(k_val))
                entry["kalman"] = _kalman_entry(fit, result)
            else:
                kal_accel[axis] = (n_val, k_val)
            entry["kalibr"] = {
                "noise_density": kal_gyro[axis][0] if sensor == "gyro" else n_val,
                "random_walk": kal_gyro[axis][1] if sensor == "gyro" else k_val,
                "noise_density_unit": "rad/s/sqrt(Hz)" if sensor == "gyro" else "m/s^2/sqrt(Hz)",
                "random_walk_unit": "rad/s^2/sqrt(Hz)" if sensor == "gyro" else "m/s^3/sqrt(Hz)",
                "random_walk_source": k_source,
            }
            axes_out[axis] = entry
        summary_sensors[sensor] = axes_out

    progress("collecting results")
    topic = log.topic or "/imu0"
    kalibr = kalibr_values(kal_gyro, log.sample_rate, accel=kal_accel or None, rostopic=topic)
    comments = [
        f"Kalibr IMU noise parameters written by gyrolab {__version__} (gyrolab characterize).",
        f"Log: {log.path.name}  sha256 {log.sha256}",
        "Continuous-time values: noise densities are N (angle / velocity random walk), random walks are K",
        "(rate / acceleration random walk: the bias as Brownian motion), NOT the bias instability B.",
        "Each value is the largest over the axes (Kalibr takes one per sensor); per axis, "
        "see characterization.json:",
    ]
    for axis, (nd, rw) in kal_gyro.items():
        comments.append(f"  gyro {axis}: noise_density {nd:.6g} rad/s/sqrt(Hz), random_walk {rw:.6g} rad/s^2/sqrt(Hz)")
    for axis, (nd, rw) in kal_accel.items():
        comments.append(f"  accel {axis}: noise_density {nd:.6g} m/s^2/sqrt(Hz), random_walk {rw:.6g} m/s^3/sqrt(Hz)")
    comments += [f"NOTE {c}" for c in kalibr_notes]
    if not kal_accel:
        comments.append("The log has no accelerometer (or its unit was not given): accelerometer keys left out.")
    if log.topic is None:
        comments.append("rostopic: the log is not a ROS bag; /imu0 is a placeholder, set your IMU topic.")
    comments += [
        "These are the values measured in this log, unmodified. Kalibr users often inflate them to cover",
        "what the noise model leaves out (vibration, temperature, discretisation); do that yourself, and say so.",
    ]

    summary = {
        "gyrolab_version": __version__,
        "input": {
            "path": str(log.path),
            "name": log.path.name,
            "sha256": log.sha256,
            "files_sha256": dict(log.files),
            "format": log.format,
            "topic": log.topic,
            "inferred": log.inferred,
        },
        "sampling": {
            **full_timing.to_dict(),
            "source": log.inferred.get("time_source"),
            "gap_policy": gap_info,
            "analysed": {"samples": n, "duration_s": n * dt, "dt_s": dt, "sample_rate_hz": 1.0 / dt},
        },
        "outliers": {
            "policy": outliers,
            "threshold_robust_sigma": threshold,
            "method": (
                "single-sample spikes: both differences to the neighbours exceed the threshold times "
                "1.4826 MAD of the first difference, with opposite signs; indices are 0-based samples of the log as read"
            ),
            **outlier_report,
        },
        "allan": {
            "estimator": "overlapping Allan deviation (NIST SP 1065 eq. 11) of the rate",
            "tau_grid": f"log-spaced cluster sizes, {per_decade} per decade, up to n/2 samples",
            "confidence": confidence,
            "interval": "chi-square with Greenhall's equivalent degrees of freedom (NIST SP 1065 eq. 45)",
            "csv": "allan.csv",
        },
        "gyro": summary_sensors["gyro"],
        "accelerometer": summary_sensors.get("accel"),
        "kalibr": {"file": "kalibr_imu.yaml", **kalibr},
        "notes": notes,
        "units": {
            "gyro_terms": "datasheet units (value, uncertainty, unit); 'si' and 'base' give the same in SI and "
                          "in deg/s-based units",
            "accelerometer_terms": "SI, from the accelerometer in m/s^2",
        },
    }
    return Characterization(summary, allan, fits, kalibr, comments, notes)


def _atomic_write_text(path, text):
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def write_outputs(char, out_dir, *, plot=True):
    """Write characterization.json, allan.csv, allan.png and kalibr_imu.yaml into `out_dir`.

    Parameters
    ----------
    char : Characterization
        From :func:`characterize`.
    out_dir : str or Path
        Created if missing; existing output files are replaced.
    plot : bool
        Write allan.png.

    Returns
    -------
    list of Path
        The files written.
    """
    import pandas as pd

    from .kalibr import kalibr_yaml_text

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    path = out / "characterization.json"
    _atomic_write_text(path, json.dumps(char.summary, indent=2, allow_nan=False) + "\n")
    written.append(path)

    frames = []
    for (sensor, axis), res in char.allan.items():
        f = res.to_frame()
        f.insert(0, "axis", axis)
        f.insert(0, "sensor", sensor)
        f["unit"] = "deg/s" if sensor == "gyro" else "m/s^2"
        fit = char.fits[(sensor, axis)]
        f["fit"] = fit.predict(res.tau)
        frames.append(f)
    path = out / "allan.csv"
    table = pd.concat(frames, ignore_index=True)
    tmp = path.with_name(".allan.csv.tmp")
    table.to_csv(tmp, index=False, float_format="%.10g")
    os.replace(tmp, path)
    written.append(path)

    if plot:
        written.append(_plot(char, out))

    path = out / "kalibr_imu.yaml"
    _atomic_write_text(path, kalibr_yaml_text(char.kalibr, char.kalibr_comments))
    written.append(path)
    return written


def _plot(char, out):
    from matplotlib.figure import Figure

    from .plotting import STYLE, plot_allan, plot_noise_fit, save_figure

    import matplotlib

    sensors = [s for s in ("gyro", "accel") if any(k[0] == s for k in char.allan)]
    ncol = max(sum(1 for k in char.allan if k[0] == s) for s in sensors)
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(4.2 * ncol, 3.6 * len(sensors)), layout="constrained")
        axs = fig.subplots(len(sensors), ncol, squeeze=False)
        for r, sensor in enumerate(sensors):
            keys = [k for k in char.allan if k[0] == sensor]
            for c in range(ncol):
                ax = axs[r][c]
                if c >= len(keys):
                    ax.set_visible(False)
                    continue
                key = keys[c]
                res, fit = char.allan[key], char.fits[key]
                unit = "deg/s" if sensor == "gyro" else "m/s^2"
                plot_allan(res, ax, label=f"{sensor} {key[1]} ({res.confidence:.1%} CI)", unit=unit, color="C0")
                tau = np.geomspace(res.tau[0], res.tau[-1], 200)
                labels = None
                if sensor != "gyro":  # accelerometer terms have their own (SI) units
                    labels = {sym: f"{sym} = {t.value:.3g} {_ACCEL_TERMS[sym][1]}"
                              for sym, t in fit.terms.items() if t.value is not None}
                plot_noise_fit(fit, tau, ax, term_labels=labels, label="fit")
                lo = float(np.min(res.ci_low[res.ci_low > 0])) if np.any(res.ci_low > 0) else float(np.min(res.deviation))
                hi = float(np.max(res.ci_high))
                ax.set_ylim(lo / 3.0, hi * 3.0)  # term lines far below the data would stretch the axis
                ax.set_title(f"{sensor} {key[1]}", fontsize=10)
                ax.legend(fontsize=7, loc="lower left")  # "best" is slow on long curves
    return save_figure(fig, out, "allan", formats=("png",))[0]


# ---------------------------------------------------------------------------
# terminal table


def _table(char, log_name):
    s = char.summary
    samp = s["sampling"]
    lines = [
        f"{log_name}: {s['input']['format']}, {samp['analysed']['samples']} samples at "
        f"{samp['analysed']['sample_rate_hz']:.6g} Hz ({samp['analysed']['duration_s']:.6g} s), "
        f"gaps {samp['gaps']['count']}, jitter {samp['jitter']['std_s']:.3g} s",
    ]
    head = (f"{'axis':<6}{'ARW N [deg/sqrt(h)]':>24}{'BI B [deg/h]':>24}{'min/0.664 [deg/h]':>19}"
            f"{'RRW K [deg/h/sqrt(h)]':>24}{'spikes':>8}")
    lines += [head, "-" * len(head)]

    def fmt(term):
        if term is None:
            return "not fitted"
        if term["value"] is None:
            return "undefined"
        if term["uncertainty"] is None:
            return f"{term['value']:.4g}" + (" (none seen)" if term["value"] == 0 else "")
        return f"{term['value']:.4g} +- {term['uncertainty']:.2g}"

    for axis, e in s["gyro"].items():
        t = e["terms"]
        spikes = s["outliers"]["gyro"][axis]["count"]
        bmin = e["allan_minimum"]["bias_instability"]["value"]
        lines.append(
            f"{'g' + axis:<6}{fmt(t.get('angle_random_walk')):>24}{fmt(t.get('bias_instability')):>24}"
            f"{bmin:>19.4g}{fmt(t.get('rate_random_walk')):>24}{spikes:>8}"
        )
    if s.get("accelerometer"):
        head = (f"{'axis':<6}{'VRW [m/s^2/sqrt(Hz)]':>24}{'BI [m/s^2]':>24}{'min/0.664 [m/s^2]':>19}"
                f"{'RW [m/s^3/sqrt(Hz)]':>24}{'spikes':>8}")
        lines += ["", head, "-" * len(head)]
        for axis, e in s["accelerometer"].items():
            t = e["terms"]
            spikes = s["outliers"]["accel"][axis]["count"]
            bmin = e["allan_minimum"]["bias_instability"]["value"]
            lines.append(
                f"{'a' + axis:<6}{fmt(t.get('velocity_random_walk')):>24}{fmt(t.get('bias_instability')):>24}"
                f"{bmin:>19.4g}{fmt(t.get('acceleration_random_walk')):>24}{spikes:>8}"
            )
    k = s["kalibr"]
    lines.append("")
    lines.append(
        f"kalibr: gyroscope_noise_density {k['gyroscope_noise_density']:.4g} rad/s/sqrt(Hz), "
        f"gyroscope_random_walk {k['gyroscope_random_walk']:.4g} rad/s^2/sqrt(Hz)"
    )
    if "accelerometer_noise_density" in k:
        lines.append(
            f"        accelerometer_noise_density {k['accelerometer_noise_density']:.4g} m/s^2/sqrt(Hz), "
            f"accelerometer_random_walk {k['accelerometer_random_walk']:.4g} m/s^3/sqrt(Hz)"
        )
    for note in char.notes:
        lines.append(f"note: {note}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# the parser


class _UsageError(GyrolabError):
    """A command-line usage error (reported like any other, on one line)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise _UsageError(f"{message}; see '{self.prog} --help'")


def _int_arg(text):
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def _float_arg(text):
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _add_input_arguments(c):
    """The options saying how to read a log (shared by characterize and report)."""
    g = c.add_argument_group("columns and units (text tables and Parquet)")
    g.add_argument("--columns", metavar="C1,C2,C3", default=None,
                   help="gyro rate columns, by header name or 1-based number (default: recognised by name: "
                        "gx, gyro_x, wx, angular_velocity.x, w_RS_S_x ...)")
    g.add_argument("--units", metavar="UNIT", default=None,
                   help="unit of the gyro columns: deg/s, rad/s or counts (then --sensitivity); "
                        "required unless the header states it, e.g. 'gx [deg/s]'")
    g.add_argument("--sensitivity", metavar="LSB_PER_DPS", type=_float_arg, default=None,
                   help="gyro scale factor for --units counts [LSB/(deg/s)], e.g. 131 for an MPU-6050 at +-250 deg/s")
    g.add_argument("--accel-columns", metavar="C1,C2,C3", default=None,
                   help="accelerometer columns (default: recognised by name: ax, acc_x, a_RS_S_x ...; "
                        "'none' to skip the accelerometer)")
    g.add_argument("--accel-units", metavar="UNIT", default=None,
                   help="unit of the accelerometer columns: m/s^2, g or counts (then --accel-sensitivity); "
                        "without it (and no unit in the header) the accelerometer is skipped")
    g.add_argument("--accel-sensitivity", metavar="LSB_PER_G", type=_float_arg, default=None,
                   help="accelerometer scale factor for --accel-units counts [LSB/g], e.g. 16384 for +-2 g")
    g.add_argument("--skip-rows", metavar="N", type=_int_arg, default=None,
                   help="lines before the header line (default: detected; the header is the line before the "
                        "first all-numeric row)")
    g.add_argument("--delimiter", metavar="D", default=None,
                   help="field delimiter: ',', 'tab', ';', '|' or 'whitespace' (default: detected)")
    t = c.add_argument_group("time")
    t.add_argument("--sample-rate", metavar="HZ", type=_float_arg, default=None,
                   help="sample rate [Hz]; required when the log has no time column; with one, it must agree "
                        "with the time stamps within 1 %%")
    t.add_argument("--time-column", metavar="NAME", default=None,
                   help="time column by name or 1-based number (default: t, time, timestamp or stamp, with an "
                        "optional unit suffix); 'none' ignores it; for ROS bags 'header' (header.stamp, the "
                        "default) or 'receive' (the bag's receive time)")
    t.add_argument("--time-unit", metavar="UNIT", default=None,
                   help="unit of the time column: s, ms, us or ns (default: from its name, e.g. t_us or "
                        "'timestamp [ns]'; required otherwise)")
    t.add_argument("--topic", metavar="T", default=None,
                   help="ROS topic of the sensor_msgs/msg/Imu messages (default: the only Imu topic)")


def _read_options(args):
    """read_imu_log keyword arguments from the parsed input options."""
    return {
        "columns": args.columns,
        "units": args.units,
        "sensitivity": args.sensitivity,
        "sample_rate": args.sample_rate,
        "time_column": args.time_column,
        "time_unit": args.time_unit,
        "topic": args.topic,
        "accel_columns": args.accel_columns,
        "accel_units": args.accel_units,
        "accel_sensitivity": args.accel_sensitivity,
        "skip_rows": args.skip_rows,
        "delimiter": args.delimiter,
    }


def build_parser():
    """The argument parser of the ``gyrolab`` command (with its subcommands)."""
    from .timing import GAP_FACTOR, OUTLIER_THRESHOLD

    parser = _Parser(
        prog="gyrolab",
        description="Characterise and de-noise MEMS gyros: noise terms from a log, simulated logs, the report.",
        epilog="Every option, output file and unit: README.md, Command line reference. Errors: one line on stderr, exit status 2.",
    )
    parser.add_argument("--version", action="version", version=f"gyrolab {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    # characterize -----------------------------------------------------------
    c = sub.add_parser(
        "characterize",
        aliases=["characterise"],
        help="noise terms (ARW, bias instability, RRW), Allan plot and Kalibr file from an IMU log",
        description=(
            "Read an IMU log (CSV/text, Parquet, gyrolab raw log, ROS 1/2 bag, MCAP), check its time "
            "stamps and spikes, compute the overlapping Allan deviation of each axis with confidence "
            "intervals, fit the noise terms, and write characterization.json, allan.csv, allan.png and "
            "kalibr_imu.yaml into --out."
        ),
    )
    c.add_argument("log", metavar="LOG", help="the log file (or ROS 2 bag folder); never modified")
    c.add_argument("--out", "-o", metavar="DIR", default=None,
                   help="output folder, created if missing; default: ./<log name>.gyrolab")
    _add_input_arguments(c)
    q = c.add_argument_group("checks")
    q.add_argument("--gaps", choices=("refuse", "split", "ignore"), default="refuse",
                   help=f"what to do with dropped samples (an interval > {GAP_FACTOR} x the median): 'refuse' "
                        "(default: stop and report them), 'split' (analyse the longest gap-free segment), "
                        "'ignore' (treat the samples as contiguous); gyrolab never interpolates")
    q.add_argument("--outliers", choices=("keep", "exclude"), default="keep",
                   help="single-sample spikes are always reported; 'exclude' replaces each by the median of "
                        "its nearest good neighbours (said so in the JSON); default 'keep'")
    q.add_argument("--outlier-threshold", metavar="K", type=_float_arg, default=None,
                   help=f"spike threshold in robust standard deviations (1.4826 MAD) of the first difference "
                        f"[1]; default {OUTLIER_THRESHOLD:g}")
    a = c.add_argument_group("analysis")
    a.add_argument("--per-decade", metavar="N", type=_int_arg, default=10,
                   help="cluster times per decade of the log tau grid (default 10)")
    a.add_argument("--confidence", metavar="P", type=_float_arg, default=0.683,
                   help="two-sided confidence level of the Allan intervals [1] (default 0.683 = 1 sigma)")
    a.add_argument("--fit", choices=("weighted", "ols"), default="weighted",
                   help="noise-term fit: 'weighted' non-negative least squares (default) or the paper's 'ols'")
    a.add_argument("--terms", metavar="Q,N,B,K", default=",".join(DEFAULT_TERMS),
                   help="noise terms fitted (IEEE Std 952 symbols): Q quantization [arcsec], N angle random walk "
                        "[deg/sqrt(h)], B bias instability [deg/h], K rate random walk [deg/h/sqrt(h)], R rate "
                        f"ramp [deg/h^2]; default {','.join(DEFAULT_TERMS)} (add R for a rate ramp)")
    a.add_argument("--fit-tau-min", metavar="S", type=_float_arg, default=None,
                   help="fit only Allan points with tau >= S [s] (e.g. to leave out short cluster times bent by "
                        "a sensor's anti-alias filter); default: all")
    a.add_argument("--fit-tau-max", metavar="S", type=_float_arg, default=None,
                   help="fit only Allan points with tau <= S [s]; default: all")
    a.add_argument("--no-plot", action="store_true", help="do not write allan.png")
    c.add_argument("--quiet", "-q", action="store_true",
                   help="no progress lines on stderr (they are shown only when stderr is a terminal anyway) "
                        "and no table on stdout")
    c.set_defaults(func=_cmd_characterize)

    # simulate ---------------------------------------------------------------
    s = sub.add_parser(
        "simulate",
        help="write a log with known noise terms, to check the whole chain",
        description=(
            "Write a static IMU log (rates = bias + angle random walk + bias instability + rate random walk, "
            "IEEE Std 952 models, gyrolab.simulate.simulate_noise) as CSV or Parquet, with a header that "
            "states units, and <stem>.truth.json with the parameters."
        ),
    )
    s.add_argument("out", metavar="OUT",
                   help="the log to write: .csv, .tsv, .txt, .dat, .parquet, .bag (ROS 1), .mcap, .db3, or a "
                        "ROS 2 bag folder (no suffix)")
    s.add_argument("--sample-rate", metavar="HZ", type=_float_arg, default=100.0, help="sample rate [Hz] (default 100)")
    s.add_argument("--duration", metavar="S", type=_float_arg, default=None,
                   help="length [s] (default 3600 unless --samples)")
    s.add_argument("--samples", metavar="N", type=_int_arg, default=None, help="length in samples (instead of --duration)")
    s.add_argument("--arw", metavar="N", type=_float_arg, default=0.6,
                   help="angle random walk N [deg/sqrt(h)] (default 0.6, the MPU-3050 datasheet's 0.01 (deg/s)/sqrt(Hz))")
    s.add_argument("--bias-instability", metavar="B", type=_float_arg, default=20.0,
                   help="bias instability B [deg/h] (default 20)")
    s.add_argument("--rrw", metavar="K", type=_float_arg, default=50.0,
                   help="rate random walk K [deg/h/sqrt(h)] (default 50)")
    s.add_argument("--bias", metavar="BX,BY,BZ", default="0,0,0", help="constant bias per axis [deg/s] (default 0,0,0)")
    s.add_argument("--axes", metavar="AXES", default="xyz", help="gyro axes to write, e.g. xyz or z (default xyz)")
    s.add_argument("--units", choices=("deg/s", "rad/s", "counts"), default="deg/s",
                   help="unit of the written gyro columns (default deg/s); counts are rounded and saturated to int16")
    s.add_argument("--sensitivity", metavar="LSB_PER_DPS", type=_float_arg, default=131.0,
                   help="scale factor for --units counts [LSB/(deg/s)] (default 131)")
    s.add_argument("--accel-noise-density", metavar="ND", type=_float_arg, default=None,
                   help="also write an accelerometer (gravity along z) with this white noise [m/s^2/sqrt(Hz)]")
    s.add_argument("--accel-random-walk", metavar="RW", type=_float_arg, default=0.0,
                   help="accelerometer bias random walk [m/s^3/sqrt(Hz)] (default 0)")
    s.add_argument("--no-time", action="store_true", help="write no time column (then characterize needs --sample-rate)")
    s.add_argument("--storage", choices=("sqlite3", "mcap"), default="sqlite3",
                   help="storage of a ROS 2 bag folder (OUT without suffix); default sqlite3")
    s.add_argument("--seed", metavar="SEED", type=_int_arg, default=0, help="random seed (default 0)")
    s.add_argument("--force", action="store_true", help="replace OUT if it exists")
    s.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    s.set_defaults(func=_cmd_simulate)

    # report -----------------------------------------------------------------
    r = sub.add_parser(
        "report",
        help="build the HTML report (as `make report`)",
        description="Execute the report's notebooks and build its index (gyrolab.report).",
    )
    r.add_argument("--log", metavar="LOG", required=True,
                   help="a static log of your gyro (any format characterize reads); never modified")
    r.add_argument("--out", "-o", metavar="DIR", required=True,
                   help="report folder, created if missing; index.html is written there")
    r.add_argument("--axis", metavar="AXIS", default="x",
                   help="gyro axis to analyse: x, y, z (by position) or a column name (default x)")
    _add_input_arguments(r)
    r.set_defaults(func=_cmd_report)
    return parser


def _cmd_characterize(args):
    from .io import read_imu_log

    show = not args.quiet and sys.stderr.isatty()
    progress = _Progress(show)
    log_path = Path(args.log)
    out = Path(args.out) if args.out else Path.cwd() / f"{log_path.name}.gyrolab"
    terms = tuple(t.strip().upper() for t in args.terms.split(",") if t.strip())
    for t_ in terms:
        choice(t_, tuple(_TERM_NAMES), "noise term in --terms")
    if args.per_decade < 1:
        raise GyrolabError(f"--per-decade must be >= 1, got {args.per_decade}")
    if not 0.0 < args.confidence < 1.0:
        raise GyrolabError(f"--confidence must be in (0, 1), e.g. 0.683 or 0.95, got {args.confidence}")
    if args.outlier_threshold is not None:
        positive(args.outlier_threshold, "--outlier-threshold", "robust standard deviations")
    lo = None if args.fit_tau_min is None else positive(args.fit_tau_min, "--fit-tau-min", "s")
    hi = None if args.fit_tau_max is None else positive(args.fit_tau_max, "--fit-tau-max", "s")
    if lo is not None and hi is not None and lo >= hi:
        raise GyrolabError(f"--fit-tau-min ({lo:g} s) must be below --fit-tau-max ({hi:g} s)")
    fit_range = None if lo is None and hi is None else (lo, hi)
    if log_path.exists():
        resolved_in = log_path.resolve()
        for name in OUTPUT_FILES:
            if (out / name).resolve() == resolved_in:
                raise GyrolabError(f"{log_path}: the output {name} would overwrite the input; choose another --out")
    progress(f"reading {log_path}")
    log = read_imu_log(log_path, **_read_options(args))
    progress(f"read {log.n_samples} samples, {len(log.gyro)} gyro axes, {len(log.accel)} accelerometer axes")
    char = characterize(
        log,
        gaps=args.gaps,
        outliers=args.outliers,
        outlier_threshold=args.outlier_threshold,
        per_decade=args.per_decade,
        confidence=args.confidence,
        method=args.fit,
        terms=terms,
        fit_tau_range=fit_range,
        progress=progress,
    )
    progress(f"writing {out}")
    written = write_outputs(char, out, plot=not args.no_plot)
    progress("done")
    if not args.quiet:
        print(_table(char, log_path.name))
        print(f"wrote {', '.join(p.name for p in written)} into {out}")
    return 0


def _cmd_simulate(args):
    import pyarrow as pa

    from .io import TEXT_SUFFIXES
    from .units import STANDARD_GRAVITY
    from .model import GyroSpec, rate_to_counts
    from .simulate import GyroNoise, simulate_noise

    out = Path(args.out)
    suffix = out.suffix.lower()
    bag = suffix in (".bag", ".mcap", ".db3") or suffix == ""
    if not bag and suffix not in TEXT_SUFFIXES | {".parquet"}:
        raise GyrolabError(
            f"{out}: simulate writes .csv, .tsv, .txt, .dat, .parquet, .bag (ROS 1), .mcap, .db3 or a ROS 2 "
            f"bag folder (no suffix), not {suffix!r}"
        )
    if out.exists() and (bag or not args.force):
        raise GyrolabError(
            f"{out}: exists; " + ("remove it first (bags are not replaced)" if bag else "pass --force to replace it")
        )
    if bag and (args.units != "deg/s" or args.no_time):
        raise GyrolabError(
            f"{out}: a ROS bag carries sensor_msgs/Imu (rad/s, with time stamps); leave out --units and --no-time"
        )
    rate = positive(args.sample_rate, "--sample-rate", "Hz")
    dt = 1.0 / rate
    if args.samples is not None and args.duration is not None:
        raise GyrolabError("give --samples or --duration, not both")
    if args.samples is not None:
        n = args.samples
    else:
        duration = positive(3600.0 if args.duration is None else args.duration, "--duration", "s")
        n = int(round(duration * rate))
    if n < 2:
        raise GyrolabError(f"the log would have {n} samples; ask for a longer --duration or more --samples")
    axes = [a for a in args.axes.lower() if a in "xyz"]
    if not axes or len(set(axes)) != len(axes) or len(axes) != len(args.axes):
        raise GyrolabError(f"--axes must be letters from x, y, z without repeats, got {args.axes!r}")
    try:
        bias = [float(v) for v in args.bias.split(",")]
    except ValueError:
        raise GyrolabError(f"--bias must be numbers separated by commas [deg/s], got {args.bias!r}") from None
    if len(bias) == 1:
        bias = bias * 3
    if len(bias) != 3 or not all(math.isfinite(b) for b in bias):
        raise GyrolabError(f"--bias takes one or three finite numbers (x, y, z) [deg/s], got {args.bias!r}")
    noise = GyroNoise(args.arw, args.bias_instability, args.rrw)
    rng = np.random.default_rng(args.seed)
    columns = {}
    if not args.no_time:
        columns["t [s]"] = np.arange(n, dtype=np.float64) * dt
    unit_label = {"deg/s": "deg/s", "rad/s": "rad/s", "counts": "counts"}[args.units]
    spec = GyroSpec(name="simulated", sensitivity=positive(args.sensitivity, "--sensitivity", "LSB/(deg/s)"))
    for axis in "xyz":
        x = bias["xyz".index(axis)] + simulate_noise(n, dt, noise, rng)  # drawn for all axes: same seed, same x
        if axis not in axes:
            continue
        if args.units == "rad/s":
            x = np.radians(x)
        elif args.units == "counts":
            x = rate_to_counts(x, spec)
        columns[f"g{axis} [{unit_label}]"] = x
    accel_truth = None
    if args.accel_noise_density is not None:
        nd = positive(args.accel_noise_density, "--accel-noise-density", "m/s^2/sqrt(Hz)")
        rw = args.accel_random_walk
        if not (math.isfinite(rw) and rw >= 0):
            raise GyrolabError(f"--accel-random-walk must be >= 0 [m/s^3/sqrt(Hz)], got {rw}")
        acc_noise = GyroNoise.from_base(angle_random_walk=nd, rate_random_walk=rw)  # same maths, m/s^2 units
        for axis, g0 in zip("xyz", (0.0, 0.0, STANDARD_GRAVITY)):
            columns[f"a{axis} [m/s^2]"] = g0 + simulate_noise(n, dt, acc_noise, rng)
        accel_truth = {
            "noise_density_m_per_s2_per_sqrt_hz": nd,
            "random_walk_m_per_s3_per_sqrt_hz": rw,
            "gravity_along": "z",
        }
    if bag:
        from .io import write_imu_bag

        gyro = np.column_stack([columns.get(f"g{a} [deg/s]", np.zeros(n)) for a in "xyz"])
        accel = None
        if accel_truth is not None:
            accel = np.column_stack([columns[f"a{a} [m/s^2]"] for a in "xyz"])
        write_imu_bag(out, columns["t [s]"], gyro, accel, storage=args.storage)
    else:
        _write_table(out, suffix, pa.table(columns))
    truth_path = out.with_name(out.name.rsplit(".", 1)[0] + ".truth.json") if out.suffix else out.with_name(
        out.name + ".truth.json"
    )
    _write_truth(truth_path, args, noise, n, rate, spec, axes, bias, accel_truth)
    if not args.quiet:
        print(f"wrote {out} ({n} samples at {rate:g} Hz, axes {''.join(axes)}) and {truth_path.name}")
    return 0


def _write_table(out, suffix, table):
    tmp = out.with_name(f".{out.name}.tmp")
    if suffix == ".parquet":
        import pyarrow.parquet as pq

        pq.write_table(table, tmp)
    else:
        import pyarrow.csv as pacsv

        delim = "\t" if suffix == ".tsv" else ","
        pacsv.write_csv(table, tmp, write_options=pacsv.WriteOptions(delimiter=delim, quoting_style="needed"))
    os.replace(tmp, out)


def _write_truth(truth_path, args, noise, n, rate, spec, axes, bias, accel_truth):
    base = noise.base
    truth = {
        "generator": f"gyrolab simulate ({__version__})",
        "seed": args.seed,
        "samples": n,
        "sample_rate_hz": rate,
        "gyro_units": args.units,
        "gyro_sensitivity_lsb_per_dps": spec.sensitivity if args.units == "counts" else None,
        "axes": axes,
        "bias_deg_per_s": dict(zip("xyz", bias)),
        "angle_random_walk": {"deg_per_sqrt_h": args.arw, "rad_per_s_per_sqrt_hz": math.radians(base["angle_random_walk"])},
        "bias_instability": {"deg_per_h": args.bias_instability, "rad_per_s": math.radians(base["bias_instability"])},
        "rate_random_walk": {"deg_per_h_per_sqrt_h": args.rrw,
                             "rad_per_s2_per_sqrt_hz": math.radians(base["rate_random_walk"])},
        "accelerometer": accel_truth,
        "model": "IEEE Std 952-1997 Annex C: white rate noise (N), flicker (B), random-walk rate (K); "
                 "gyrolab.simulate.simulate_noise, one call per axis x, y, z in that order",
    }
    _atomic_write_text(truth_path, json.dumps(truth, indent=2) + "\n")


def _cmd_report(args):
    from .report import build_for_log

    index = build_for_log(args.log, args.out, axis=args.axis, read_options=_read_options(args))
    print(f"gyrolab report: wrote {index}")
    return 0


def main(argv=None):
    """Run the ``gyrolab`` command; returns the exit status (0, or 2 on bad input).

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 2
        return args.func(args)
    except GyrolabError as exc:
        _error(str(exc))
        return 2
    except OSError as exc:
        where = exc.filename if exc.filename is not None else ""
        _error(f"{where}: {exc.strerror or exc}; check the path and its permissions" if where else str(exc))
        return 2


def _error(message):
    line = " ".join(str(message).split())
    print(f"gyrolab: error: {line}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())

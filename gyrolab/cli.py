"""The ``gyrolab`` command line: characterise a gyro from its log, simulate a log, build the report.

::

    gyrolab characterize LOG [options]   # noise terms, Allan plot, Kalibr file
    gyrolab characterize LOG LOG ...     # a fleet on Dask: fleet.csv/.parquet/.html; exit 1 if some logs failed
    gyrolab simulate OUT [options]       # a log with known noise, to check the chain
    gyrolab report [options]             # the HTML report (as `make report`)
    gyrolab fit CURVE.csv [options]      # noise terms of a published Allan deviation curve

Every option, output file and unit is documented in the README (Command line reference) and by
``gyrolab <command> --help``. Bad input ends with one line on stderr,
``gyrolab: error: <file>, line L, column C: what; what to do``, and exit
status 2; input files are only read.

This module parses, calls and prints; the analysis is
:func:`gyrolab.characterize.characterize` and :func:`gyrolab.characterize.write_outputs`,
usable from a notebook. The library (characterize, io, simulate, report, pyarrow)
is imported inside the command that needs it, not when the module loads: so
``gyrolab --help`` answers in about 0.25 s instead of over 1 s (numba, pandas,
pyarrow, matplotlib), and ``gyrolab simulate`` does not load the Allan kernels.
"""

from __future__ import annotations

import argparse
import errno
import json
import math
import os
import shutil
import signal
import sys
import threading
import time as _time
from pathlib import Path

from . import __version__
from ._lazy import lazy_import
from ._memory import physical_memory
from ._validate import positive
from .errors import GyrolabError
from .outputs import committed_folders, deferred_signals
from .timing import GAP_FACTOR, GAP_POLICIES, OUTLIER_POLICIES, OUTLIER_THRESHOLD
from .units import DEFAULT_TERMS, convert_term

# Deferred (gyrolab._lazy): only `gyrolab simulate` needs them, and --help or a usage error should not wait
np = lazy_import("numpy")
pa = lazy_import("pyarrow")
pacsv = lazy_import("pyarrow.csv")
pq = lazy_import("pyarrow.parquet")

__all__ = ["build_parser", "main"]

#: Library parameter of :func:`gyrolab.characterize.characterize` -> the flag that sets it.
CHARACTERIZE_FLAGS = {
    "gaps": "--gaps",
    "outliers": "--outliers",
    "outlier_threshold": "--outlier-threshold",
    "per_decade": "--per-decade",
    "confidence": "--confidence",
    "method": "--fit",
    "terms": "--terms",
    "fit_tau_range[0]": "--fit-tau-min",
    "fit_tau_range[1]": "--fit-tau-max",
    # gyrolab fit (gyrolab.characterize.fit_curve)
    "unit": "--units",
    "n_samples": "--samples",
    "sample_rate": "--sample-rate",
    "workers": "--workers",
    "group_by": "--group-by",
    "manifest": "--manifest",
    "spec": "--spec",
    "scheduler": "--scheduler",
    "out_of_core": "--out-of-core",
    "memory_limit": "--max-memory",
}

# ---------------------------------------------------------------------------
# progress


class _Progress:
    """Stage lines on stderr ('gyrolab: reading ... 3.1 s'), when enabled."""

    def __init__(self, enabled):
        self.enabled = bool(enabled)
        self.start = _time.perf_counter()

    def __call__(self, message):
        _Signals.check()  # an interrupt that a callback swallowed is honoured at the next stage
        if self.enabled:
            print(f"gyrolab: [{_time.perf_counter() - self.start:6.1f} s] {message}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------
# terminal table


#: The terms the table has a column for; the model line names every other component of the fit.
_COLUMNS = ("N", "B", "K")


def _model_line(name, fit, kind):
    """One line on the model the GMM fit selected: its name, J test, inflation, fitted range, and each component
    it holds beyond the table's columns (Q, R, Gauss-Markov terms, the low-pass, ...) with its values."""
    others = "".join(f"; {label}" for comp, label in kind.component_labels(fit).values()
                     if comp.kind not in _COLUMNS and comp.coefficient > 0)
    return (f"{name}: model {fit.model}, J test p = {fit.p_value:.2g}, inflation {fit.inflation:.3g}, "
            f"fit from tau {fit.tau_min:.3g} s{others}")


def _table(char):
    """The terminal summary, from the typed result (not from its JSON)."""
    s = char.log.timing
    lines = [
        f"{char.log.name}: {char.log.format}, {char.samples} samples at {1.0 / char.dt:.6g} Hz "
        f"({char.samples * char.dt:.6g} s), gaps {s.n_gaps}, jitter {s.jitter_std:.3g} s",
    ]

    def fmt(a, symbol):
        term = a.term(symbol)
        if term is None:
            return "not fitted"
        value, unc, _ = term
        limit = a.term_upper_limit(symbol)
        if value is None:
            return "undefined"
        if limit is not None and not value > 0:
            return f"< {limit:.4g}"  # one-sided 95 % upper limit of a term not seen
        if unc is None:
            return f"{value:.4g}" + (" (none seen)" if value == 0 else "")
        return f"{value:.4g} +- {unc:.2g}"

    for kind in char.sensors:
        axes = char.sensor_axes(kind)
        dead = [d for (key, _), d in char.dead.items() if key == kind.key]
        if not axes:
            lines += [f"{kind.axis_prefix + d.axis:<6}dead: constant {d.value:g} {kind.rate_unit}, not analysed"
                      for d in dead]
            continue
        blank = [""] if len(lines) > 1 else []  # a blank line between the sensors' tables
        unit = {sym: kind.term_unit(sym) for sym in _COLUMNS}
        head = (f"{'axis':<6}{kind.labels['N'] + ' [' + unit['N'] + ']':>24}"
                f"{kind.labels['B'] + ' [' + unit['B'] + ']':>24}{'min/0.664 [' + unit['B'] + ']':>19}"
                f"{kind.labels['K'] + ' [' + unit['K'] + ']':>24}{'spikes':>8}")
        lines += blank + [head, "-" * len(head)]
        for a in axes:
            bmin = kind.in_system("B", a.minimum.bias_instability)[0]
            spikes = char.outliers[(kind.key, a.axis)].count
            lines.append(f"{kind.axis_prefix + a.axis:<6}{fmt(a, 'N'):>24}{fmt(a, 'B'):>24}"
                         f"{bmin:>19.4g}{fmt(a, 'K'):>24}{spikes:>8}")
        lines += [f"{kind.axis_prefix + d.axis:<6}dead: constant {d.value:g} {kind.rate_unit}, not analysed"
                  for d in dead]
        lines += [_model_line(kind.axis_prefix + a.axis, a.fit, kind) for a in axes if a.fit.model is not None]
        if any(a.term_upper_limit(s) is not None for a in axes for s in _COLUMNS):
            lines.append("< X: not seen in this log; X is the one-sided 95 % upper limit")
    k = char.kalibr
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
    c.add_argument("logs", metavar="LOG", nargs="+",
                   help="the log file (or ROS 2 bag folder); never modified. Several logs, a folder of logs or a "
                        "glob pattern make a fleet: OUT/<log name>/ per log, and fleet.csv, fleet.parquet, "
                        "fleet.html (README, Fleets)")
    c.add_argument("--out", "-o", metavar="DIR", default=None,
                   help="output folder, created if missing; default: ./<log name>.gyrolab (a fleet: ./fleet.gyrolab)")
    _add_input_arguments(c)
    q = c.add_argument_group("checks")
    q.add_argument("--gaps", choices=GAP_POLICIES, default="refuse",
                   help=f"what to do with dropped samples (an interval > {GAP_FACTOR} x the median): 'refuse' "
                        "(default: stop and report them), 'split' (analyse the longest gap-free segment), "
                        "'ignore' (treat the samples as contiguous); gyrolab never interpolates")
    q.add_argument("--outliers", choices=OUTLIER_POLICIES, default="keep",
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
    a.add_argument("--fit", metavar="METHOD", default="gmm",
                   help="noise-term fit: 'gmm' efficient generalized method of moments with model selection "
                        "and calibrated uncertainties (default), 'nnls' weighted non-negative least squares, or "
                        "the paper's 'ols'")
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
    a.add_argument("--axes", metavar="AXES", default=None,
                   help="analyse only these gyro axes (and the accelerometer's of the same letters), for every "
                        "format: letters by position (x, y, z = first, second, third axis), e.g. xz, or names "
                        "separated by commas; default: every axis (a constant, dead axis is reported, not analysed)")
    m = c.add_argument_group("memory (README: Logs larger than memory)")
    m.add_argument("--out-of-core", action="store_true", default=None,
                   help="read the log in blocks, in bounded memory (default: only when an in-memory run would "
                        "exceed --max-memory)")
    m.add_argument("--max-memory", metavar="MIB", type=_float_arg, default=None,
                   help="memory budget of one run (per log in a fleet) [MiB]; a log whose in-memory run is "
                        "estimated above it is read out of core (default: half the memory available; in a fleet, "
                        "half each Dask worker's memory limit)")
    f = c.add_argument_group("fleets (several logs, README: Fleets)")
    f.add_argument("--workers", metavar="N", type=_int_arg, default=None,
                   help="worker processes of the embedded Dask cluster on 127.0.0.1 (default: one per core)")
    f.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="use an existing Dask cluster: its scheduler's tcp://HOST:PORT (or tls://, with Dask's "
                        "security configuration); its workers must have gyrolab and see the logs' paths")
    f.add_argument("--force", action="store_true",
                   help="recompute every log (by default a log whose outputs exist and whose input SHA-256 and "
                        "options are unchanged is skipped)")
    f.add_argument("--spec", metavar="FILE.yaml", default=None,
                   help="limits per sensor and term (e.g. 'gyro: {N: 0.3, B: {max: 10}}', fleet.csv's units); "
                        "units outside them are flagged")
    f.add_argument("--group-by", metavar="REGEX", default=None,
                   help="pool replicate runs of one unit: the regular expression's first group (or match) in each "
                        "log's path is its unit")
    f.add_argument("--manifest", metavar="CSV", default=None,
                   help="pool replicate runs of one unit: a CSV with the header 'log,unit'")
    c.add_argument("--no-progress", action="store_true",
                   help="no progress lines or fleet progress bar on stderr (shown only when it is a terminal)")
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

    # fit --------------------------------------------------------------------
    f = sub.add_parser(
        "fit",
        help="noise terms of a published Allan deviation curve (imu_utils, Stable32, allantools, a datasheet)",
        description=(
            "Fit the noise model (efficient GMM, as characterize) to an overlapping Allan deviation curve "
            "given as a table of tau [s] and deviation; the record's length and rate, which the points' "
            "covariance follows from, are options. Writes terms.json and allan.png into --out."
        ),
    )
    f.add_argument("curve", metavar="CURVE", help="the curve: a table with a header row (comma, tab or spaces)")
    f.add_argument("--units", required=True, choices=("deg/s", "rad/s"), help="unit of the deviation column")
    f.add_argument("--samples", metavar="N", type=_int_arg, required=True,
                   help="length of the record the curve was computed from [samples]")
    f.add_argument("--sample-rate", metavar="HZ", type=_float_arg, required=True,
                   help="sample rate of that record [Hz]")
    f.add_argument("--tau-column", metavar="C", default=None,
                   help="column of tau [s], by name or 0-based position; default the first named *tau*, else 0")
    f.add_argument("--adev-column", metavar="C", default=None,
                   help="column of the deviation, by name or 0-based position; default the first named "
                        "*dev*/*sigma*, else the next")
    f.add_argument("--out", "-o", metavar="DIR", default=None, help="output folder; default ./<curve name>.gyrolab")
    f.add_argument("--no-plot", action="store_true", help="do not write allan.png")
    f.add_argument("--quiet", "-q", action="store_true", help="no table on stdout")
    f.set_defaults(func=_cmd_fit)
    return parser


#: The options that make a fleet even of one log.
_FLEET_ONLY = ("workers", "scheduler", "force", "spec", "group_by", "manifest")


def _characterize_options(args):
    """characterize() keyword arguments from the parsed options."""
    fit_range = None if args.fit_tau_min is None and args.fit_tau_max is None else (args.fit_tau_min, args.fit_tau_max)
    return {
        "gaps": args.gaps,
        "outliers": args.outliers,
        "outlier_threshold": args.outlier_threshold,
        "per_decade": args.per_decade,
        "confidence": args.confidence,
        "method": args.fit,
        "terms": tuple(t.strip().upper() for t in args.terms.split(",") if t.strip()),
        "fit_tau_range": fit_range,
    }


def _memory_options(args):
    """characterize_path()'s out_of_core and memory_limit [bytes] from --out-of-core and --max-memory [MiB]."""
    limit = None if args.max_memory is None else positive(args.max_memory, "--max-memory", "MiB") * (1 << 20)
    return {"out_of_core": args.out_of_core, "memory_limit": limit}


def _cmd_fit(args):
    from .characterize import GYRO, fit_curve, read_curve, write_curve_outputs

    path = Path(args.curve)
    out = Path(args.out) if args.out else Path.cwd() / f"{path.name}.gyrolab"
    tau, adev = read_curve(path, tau_column=args.tau_column, adev_column=args.adev_column)
    curve = fit_curve(tau, adev, unit=args.units, n_samples=args.samples, sample_rate=args.sample_rate,
                      source=path.name)
    written = write_curve_outputs(curve, out, plot=not args.no_plot)
    if not args.quiet:
        entries = curve.to_dict()["terms"]
        for name, e in entries.items():
            if e["upper_limit"] is not None and not e["value"]:
                text = f"< {e['upper_limit']:.4g} (one-sided 95 % upper limit: not seen)"
            elif e["uncertainty"] is None:
                text = f"{e['value']:.4g}"
            else:
                text = f"{e['value']:.4g} +- {e['uncertainty']:.2g}"
            print(f"{e['symbol']} {name:<20} {text} {e['unit']}")
        print(_model_line(path.name, curve.fit, GYRO))
        print(f"wrote {', '.join(p.name for p in written)} into {out}")
    return 0


def _cmd_characterize(args):
    from .fleet import is_single_log

    fleet_flags = [n for n in _FLEET_ONLY if getattr(args, n) is not None and getattr(args, n) is not False]
    # a FIFO or a device is one (refused) log, not a fleet: the reader says why in one line
    special = len(args.logs) == 1 and os.path.exists(args.logs[0]) and not os.path.isdir(args.logs[0]) \
        and not os.path.isfile(args.logs[0])
    if (not is_single_log(args.logs) and not special) or fleet_flags:
        return _cmd_fleet(args)
    from .characterize import characterize_path, check_outputs, write_outputs

    show = not args.quiet and not args.no_progress and sys.stderr.isatty()
    progress = _Progress(show)
    log_path = Path(args.logs[0])
    out = Path(args.out) if args.out else Path.cwd() / f"{log_path.name}.gyrolab"
    # refused before the analysis, not after it; write_outputs checks again when it swaps the files in
    check_outputs(out, plot=not args.no_plot, inputs=[log_path])
    char = characterize_path(log_path, read_options=_read_options(args), axes=args.axes, progress=progress,
                             **_memory_options(args), **_characterize_options(args))
    progress(f"writing {out}")
    written = write_outputs(char, out, plot=not args.no_plot)
    progress("done")
    if not args.quiet:
        print(_table(char))
        print(f"wrote {', '.join(p.name for p in written)} into {out}")
    return 0


def _cmd_fleet(args):
    """Several logs (or a folder, a pattern, a fleet option): gyrolab.fleet.run_fleet; exit 1 if some failed."""
    from .fleet import FleetProgress, run_fleet

    out = Path(args.out) if args.out else Path.cwd() / "fleet.gyrolab"
    bar = FleetProgress(enabled=not args.quiet and not args.no_progress and sys.stderr.isatty())
    result = run_fleet(
        args.logs, out, read_options=_read_options(args), options=_characterize_options(args),
        plot=not args.no_plot, force=args.force, workers=args.workers, scheduler=args.scheduler,
        group_by=args.group_by, manifest=args.manifest, spec=args.spec, progress=bar,
        parameter_names=CHARACTERIZE_FLAGS, **_memory_options(args),
    )
    for r in result.failed:
        print(f"gyrolab: error: {r.name}: {r.message}", file=sys.stderr)
    if not args.quiet:
        n = len(result.results)
        flagged = int((result.table["flags"] != "").sum())
        print(f"fleet: {n} log(s), {n - len(result.failed)} ok ({len(result.skipped)} up to date, skipped), "
              f"{len(result.failed)} failed; {flagged} value(s) flagged; {result.seconds:.1f} s")
        for note in result.notes:
            print(f"note: {note}")
        print(f"wrote {', '.join(p.name for p in result.written)} and one folder per log into {out}")
    return 1 if result.failed else 0


def _cmd_simulate(args):
    from .io import TEXT_SUFFIXES
    from .units import STANDARD_GRAVITY
    from .model import GyroSpec, rate_to_counts
    from .simulate import AccelNoise, GyroNoise, simulate_noise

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
        if not math.isfinite(duration * rate):
            raise GyrolabError(f"--duration {duration:g} s at --sample-rate {rate:g} Hz is more samples than can "
                               "be counted; ask for a shorter log")
        n = int(round(duration * rate))
    if n < 2:
        raise GyrolabError(f"the log would have {n} samples; ask for a longer --duration or more --samples")
    limit = _max_simulated_samples()
    if n > limit:
        raise GyrolabError(f"the log would have {n} samples, more than fit in this machine's memory (at most about "
                           f"{limit} at {_SIMULATE_BYTES_PER_SAMPLE} bytes each); ask for a shorter --duration or "
                           "fewer --samples")
    if args.seed < 0:
        raise GyrolabError(f"--seed must be a whole number >= 0, got {args.seed}")
    if not out.parent.is_dir():
        raise GyrolabError(f"{out.parent}: the folder for {out.name} does not exist; create it first")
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
    noise = GyroNoise.from_datasheet(angle_random_walk=args.arw, bias_instability=args.bias_instability,
                                     rate_random_walk=args.rrw)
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
        acc_noise = AccelNoise(velocity_random_walk=nd, acceleration_random_walk=rw)
        for axis, g0 in zip("xyz", (0.0, 0.0, STANDARD_GRAVITY)):
            columns[f"a{axis} [m/s^2]"] = g0 + simulate_noise(n, dt, acc_noise, rng)
        accel_truth = {
            "noise_density_m_per_s2_per_sqrt_hz": nd,
            "random_walk_m_per_s3_per_sqrt_hz": rw,
            "gravity_along": "z",
        }
    truth_path = out.with_name(out.name.rsplit(".", 1)[0] + ".truth.json") if out.suffix else out.with_name(
        out.name + ".truth.json"
    )
    # The log and its truth file are written under names unique to this run and renamed into place
    # together (with signals held back), so a failure or an interrupt leaves neither half-written.
    staging = out.with_name(f".{out.name}.{os.getpid()}.staging")
    stage, truth_stage = staging / out.name, staging / truth_path.name
    try:
        staging.mkdir()
        if bag:
            from .io import write_imu_bag

            gyro = np.column_stack([columns.get(f"g{a} [deg/s]", np.zeros(n)) for a in "xyz"])
            accel = None
            if accel_truth is not None:
                accel = np.column_stack([columns[f"a{a} [m/s^2]"] for a in "xyz"])
            write_imu_bag(stage, columns["t [s]"], gyro, accel, storage=args.storage)
        else:
            _write_table(stage, suffix, pa.table(columns))
        _write_truth(truth_stage, args, noise, n, rate, spec, axes, bias, accel_truth)
        with deferred_signals():
            os.replace(stage, out)
            os.replace(truth_stage, truth_path)
            staging.rmdir()
    except BaseException as exc:
        with deferred_signals():
            shutil.rmtree(staging, ignore_errors=True)
        if isinstance(exc, OSError):
            where = str(exc.filename or out).replace(str(staging), str(out.parent))
            reason = "no space left on the device" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
            raise GyrolabError(f"{where}: cannot write the simulated log ({reason}); nothing was written") from None
        raise
    if not args.quiet:
        print(f"wrote {out} ({n} samples at {rate:g} Hz, axes {''.join(axes)}) and {truth_path.name}")
    return 0


#: Peak memory of `gyrolab simulate` per sample: time, 3 gyro and 3 accelerometer columns, the noise
#: generator's work arrays and the writer's copy (measured with /usr/bin/time -v: about 0.2 kB). [bytes]
_SIMULATE_BYTES_PER_SAMPLE = 256


def _max_simulated_samples():
    """How many samples `gyrolab simulate` can hold in this machine's physical memory."""
    return max(2, physical_memory() // _SIMULATE_BYTES_PER_SAMPLE)


def _write_table(out, suffix, table):
    if suffix == ".parquet":
        pq.write_table(table, out)
    else:
        delim = "\t" if suffix == ".tsv" else ","
        pacsv.write_csv(table, out, write_options=pacsv.WriteOptions(delimiter=delim, quoting_style="needed"))


def _write_truth(truth_path, args, noise, n, rate, spec, axes, bias, accel_truth):
    def si(symbol, value):
        return convert_term(symbol, value, "si")[0]

    truth = {
        "generator": f"gyrolab simulate ({__version__})",
        "seed": args.seed,
        "samples": n,
        "sample_rate_hz": rate,
        "gyro_units": args.units,
        "gyro_sensitivity_lsb_per_dps": spec.sensitivity if args.units == "counts" else None,
        "axes": axes,
        "bias_deg_per_s": dict(zip("xyz", bias)),
        "angle_random_walk": {"deg_per_sqrt_h": args.arw, "rad_per_s_per_sqrt_hz": si("N", noise.angle_random_walk)},
        "bias_instability": {"deg_per_h": args.bias_instability, "rad_per_s": si("B", noise.bias_instability)},
        "rate_random_walk": {"deg_per_h_per_sqrt_h": args.rrw,
                             "rad_per_s2_per_sqrt_hz": si("K", noise.rate_random_walk)},
        "accelerometer": accel_truth,
        "model": "IEEE Std 952-1997 Annex C: white rate noise (N), flicker (B), random-walk rate (K); "
                 "gyrolab.simulate.simulate_noise, one call per axis x, y, z in that order",
    }
    truth_path.write_text(json.dumps(truth, indent=2) + "\n", encoding="utf-8")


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
    signals = _Signals()
    committed_before = len(committed_folders())
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 2
        return args.func(args)
    except BaseException as exc:
        if signals.received or isinstance(exc, KeyboardInterrupt):
            # Every writer stages its files and swaps them in under deferred signals (gyrolab.outputs),
            # so an interrupt anywhere leaves the previous outputs whole. An interrupt inside an import
            # or a numba kernel can surface as another exception (SystemError, ImportError): the signal
            # received decides, not the exception's type.
            done = committed_folders()[committed_before:]
            # an interrupt held back while a set was swapped in lands after it: that set is the new one
            _error("interrupted; previous outputs kept" + (
                f", except in {', '.join(map(str, done))}, whose new set was complete already" if done else ""))
            return 128 + int(signals.received[0] if signals.received else signal.SIGINT)
        if isinstance(exc, GyrolabError):
            # a library error naming its parameters says them as this command's flags
            named = getattr(exc, "named", None)
            _error(named(CHARACTERIZE_FLAGS) if callable(named) else str(exc))
            return 2
        if isinstance(exc, OSError):
            where = exc.filename if exc.filename is not None else ""
            if exc.errno == errno.ENOSPC:
                _error(f"{where or 'the output'}: no space left on the device; free some space and run again")
            else:
                _error(f"{where}: {exc.strerror or exc}; check the path and its permissions" if where else str(exc))
            return 2
        raise
    finally:
        signals.restore()


class _Signals:
    """SIGINT and SIGTERM raise KeyboardInterrupt and are remembered, while :func:`main` runs (main thread).

    A KeyboardInterrupt raised inside a C callback (numba's compiler caching its objects) is
    swallowed by Python as "unraisable": it is dropped silently here and raised again at the next
    stage (:meth:`check`), so the run still ends with one line and exit 130.
    """

    active = None

    def __init__(self):
        self.received = []
        self.previous = {}
        self.hook = sys.unraisablehook
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                if signal.getsignal(sig) is not signal.SIG_IGN:  # ignored by the parent (nohup, `&`): stays so
                    self.previous[sig] = signal.signal(sig, self._handle)
            sys.unraisablehook = self._unraisable
            _Signals.active = self

    def _handle(self, signum, frame):
        self.received.append(signum)
        raise KeyboardInterrupt

    def _unraisable(self, unraisable):
        if self.received and issubclass(unraisable.exc_type, KeyboardInterrupt):
            return
        self.hook(unraisable)

    @classmethod
    def check(cls):
        """Raise KeyboardInterrupt if a signal arrived (and was swallowed on the way)."""
        if cls.active is not None and cls.active.received:
            raise KeyboardInterrupt

    def restore(self):
        for sig, handler in self.previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
        if self.previous:
            sys.unraisablehook = self.hook
            _Signals.active = None


def _error(message):
    line = " ".join(str(message).split())
    print(f"gyrolab: error: {line}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())

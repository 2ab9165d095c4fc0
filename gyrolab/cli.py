"""The ``gyrolab`` command line: characterise a gyro from its log, simulate a log, build the report.

::

    gyrolab characterize LOG [options]   # noise terms, Allan plot, Kalibr file
    gyrolab characterize LOG LOG ...     # a fleet on Dask: fleet.csv/.parquet/.html; exit 1 if some logs failed
    gyrolab simulate OUT [options]       # a log with known noise, to check the chain
    gyrolab report [options]             # the HTML report (as `make report`)
    gyrolab fit CURVE.csv [options]      # noise terms of a published Allan deviation curve

Every option, output file and unit is documented in docs/cli.md (Command line reference) and by
``gyrolab <command> --help``. Bad input ends with one line on stderr,
``gyrolab: error: <file>, line L, column C: what; what to do``, and exit
status 2; input files are only read.

This module parses, calls and prints; the work is the library's, usable from a notebook:
:func:`gyrolab.characterize.characterize_path` and :func:`~gyrolab.characterize.write_outputs`,
:func:`gyrolab.fleet.run_fleet`, :func:`gyrolab.simulate_files.write_simulated_log`,
:func:`gyrolab.characterize.fit_curve`, :func:`gyrolab.report.build_for_log`. Each option's
dest is the name of the library parameter it sets, so :data:`FLAGS` (parameter -> flag, for
the library's messages) is read off the parser. The library is imported inside the command
that needs it, so ``gyrolab --help`` loads none of numba, pandas, pyarrow, matplotlib or Dask.
"""

from __future__ import annotations

import argparse
import errno
import os
import signal
import sys
import time as _time
from pathlib import Path

from . import __version__, thermal_cli
from ._interrupts import Interrupts
from ._terminal import printable, visible
from ._validate import positive
from .errors import GyrolabError, NamesParameters
from .outputs import committed_folders, fitting_name
from .spikes import OUTLIER_POLICIES, OUTLIER_THRESHOLD
from .steps import STEP_POLICIES
from .timing import GAP_FACTOR, GAP_POLICIES
from .units import DEFAULT_TERMS

__all__ = ["FLAGS", "build_parser", "main"]

# ---------------------------------------------------------------------------
# progress


class _Progress:
    """Stage lines on stderr ('gyrolab: reading ... 3.1 s'), when enabled."""

    def __init__(self, enabled):
        self.enabled = bool(enabled)
        self.start = _time.perf_counter()

    def __call__(self, message):
        Interrupts.check()  # an interrupt that a callback swallowed is honoured at the next stage
        if self.enabled:
            print(f"gyrolab: [{_time.perf_counter() - self.start:6.1f} s] {message}", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------
# the parser


class _UsageError(GyrolabError):
    """A command-line usage error (reported like any other, on one line)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise _UsageError(f"{message}; see '{self.prog} --help'")


def _number(kind, expected):
    """An argparse type: `kind` (int or float) of the text, or a usage error saying what was expected."""
    def parse(text):
        try:
            return kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text!r}") from None
    return parse


_int_arg, _float_arg = _number(int, "a whole number"), _number(float, "a number")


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
                        "default) or 'receive' (the bag's receive time); for flight logs 'stamp' (default) or 'none'")
    t.add_argument("--time-unit", metavar="UNIT", default=None,
                   help="unit of the time column: s, ms, us or ns (default: from its name, e.g. t_us or "
                        "'timestamp [ns]'; required otherwise)")
    t.add_argument("--topic", metavar="T", default=None,
                   help="ROS topic of the sensor_msgs/msg/Imu messages, or a flight log's IMU instance number "
                        "(default: the only one)")


#: read_imu_log's parameters, each set by the flag of the same name.
_READ_OPTIONS = ("columns", "units", "sensitivity", "sample_rate", "time_column", "time_unit", "topic",
                 "accel_columns", "accel_units", "accel_sensitivity", "skip_rows", "delimiter")


def _read_options(args):
    """read_imu_log keyword arguments from the parsed input options."""
    return {name: getattr(args, name) for name in _READ_OPTIONS}


def build_parser():
    """The argument parser of the ``gyrolab`` command (with its subcommands)."""
    parser = _Parser(
        prog="gyrolab",
        description="Characterise and de-noise MEMS gyros: noise terms from a log, simulated logs, the report.",
        epilog="Every option, output file and unit: docs/cli.md. Errors: one line on stderr, exit status 2.",
    )
    parser.add_argument("--version", action="version", version=f"gyrolab {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    # characterize -----------------------------------------------------------
    c = sub.add_parser(
        "characterize",
        aliases=["characterise"],
        help="noise terms (ARW, bias instability, RRW), Allan plot and Kalibr file from an IMU log",
        description=(
            "Read an IMU log (CSV/text, Parquet, gyrolab raw log, ROS 1/2 bag, MCAP, PX4 ULog, ArduPilot "
            "DataFlash), check its time stamps, spikes and bias steps, compute the overlapping Allan deviation "
            "of each axis with confidence intervals, fit the noise terms, and write characterization.json, "
            "allan.csv, allan.png and (with an accelerometer, which Kalibr needs) kalibr_imu.yaml into --out."
        ),
    )
    c.add_argument("logs", metavar="LOG", nargs="+",
                   help="the log file (or ROS 2 bag folder); never modified. Several logs, a folder of logs or a "
                        "glob pattern make a fleet: OUT/<log name>/ per log, and fleet.csv, fleet.parquet, "
                        "fleet.html (docs/fleets.md)")
    c.add_argument("--out", "-o", metavar="DIR", default=None,
                   help="output folder, created if missing; default: ./<log name>.gyrolab (a fleet: ./fleet.gyrolab)")
    _add_input_arguments(c)
    q = c.add_argument_group("checks")
    q.add_argument("--gaps", choices=GAP_POLICIES, default="refuse",
                   help=f"what to do with dropped samples (an interval > {GAP_FACTOR} x the median): 'refuse' "
                        "(default: stop and report them), 'split' (analyse the longest gap-free segment), "
                        "'ignore' (treat the samples as contiguous); gyrolab never interpolates")
    q.add_argument("--outliers", choices=OUTLIER_POLICIES, default="keep",
                   help="spikes and glitches of up to 5 samples in a row are always reported; 'exclude' replaces "
                        "each run by the median of the good samples around it (said so in the JSON); default 'keep'")
    q.add_argument("--outlier-threshold", metavar="K", type=_float_arg, default=None,
                   help=f"a sample more than K robust standard deviations (1.4826 MAD of the first difference) "
                        f"from the median of the 11 samples around it is a spike [1]; default {OUTLIER_THRESHOLD:g}")
    q.add_argument("--steps", choices=STEP_POLICIES, default="note",
                   help="bias steps are always reported (the JSON's bias_steps and a note); 'split' analyses each "
                        "sensor on the longest segment free of its steps; default 'note'")
    a = c.add_argument_group("analysis")
    a.add_argument("--per-decade", metavar="N", type=_int_arg, default=10,
                   help="cluster times per decade of the log tau grid (default 10)")
    a.add_argument("--confidence", metavar="P", type=_float_arg, default=0.683,
                   help="two-sided confidence level of the Allan intervals [1] (default 0.683 = 1 sigma)")
    a.add_argument("--fit", dest="method", metavar="METHOD", default="gmm",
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
    a.add_argument("--no-plot", action="store_true", help="do not write allan.png (nor davar.png)")
    a.add_argument("--davar", action="store_true",
                   help="also the dynamic Allan deviation of each gyro axis (davar.json, davar.png) and a note where "
                        "the log is not stationary (a warm-up); one log only")
    a.add_argument("--davar-window", metavar="S", type=_float_arg, default=None,
                   help="window of --davar [s] (default a tenth of the samples analysed)")
    a.add_argument("--davar-step", metavar="S", type=_float_arg, default=None,
                   help="spacing of --davar's windows [s] (default half the window)")
    a.add_argument("--axes", metavar="AXES", default=None,
                   help="analyse only these gyro axes (and the accelerometer's of the same letters), for every "
                        "format: letters by position (x, y, z = first, second, third axis), e.g. xz, or names "
                        "separated by commas; default: every axis (a constant, dead axis is reported, not analysed)")
    m = c.add_argument_group("memory (docs/cli.md: Logs larger than memory)")
    m.add_argument("--out-of-core", action="store_true", default=None,
                   help="read the log in blocks, in bounded memory (default: only when an in-memory run would "
                        "exceed --max-memory)")
    m.add_argument("--max-memory", metavar="MIB", type=_float_arg, default=None,
                   help="memory budget of one run (per log in a fleet) [MiB]; a log whose in-memory run is "
                        "estimated above it is read out of core (default: half the memory available; in a fleet, "
                        "half each Dask worker's memory limit)")
    f = c.add_argument_group("fleets (several logs, docs/fleets.md)")
    f.add_argument("--workers", metavar="N", type=_int_arg, default=None,
                   help="worker processes of the embedded Dask cluster on 127.0.0.1 (default: one per core)")
    f.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="use an existing Dask cluster: its scheduler's tcp://HOST:PORT (or tls://, with Dask's "
                        "security configuration); its workers must have gyrolab and see the logs' paths")
    f.add_argument("--connect-timeout", metavar="S", type=_float_arg, default=None,
                   help="seconds the connection to --scheduler may take (default 5)")
    f.add_argument("--dask-log", action="store_true",
                   help="keep Dask's own messages in OUT/dask.log (they are never on the terminal)")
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
    s.add_argument("--samples", dest="n_samples", metavar="N", type=_int_arg, default=None,
                   help="length in samples (instead of --duration)")
    s.add_argument("--arw", dest="angle_random_walk", metavar="N", type=_float_arg, default=0.6,
                   help="angle random walk N [deg/sqrt(h)] (default 0.6, the MPU-3050 datasheet's 0.01 (deg/s)/sqrt(Hz))")
    s.add_argument("--bias-instability", metavar="B", type=_float_arg, default=20.0,
                   help="bias instability B [deg/h] (default 20)")
    s.add_argument("--rrw", dest="rate_random_walk", metavar="K", type=_float_arg, default=50.0,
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
    f.add_argument("--units", dest="unit", required=True, choices=("deg/s", "rad/s"),
                   help="unit of the deviation column")
    f.add_argument("--samples", dest="n_samples", metavar="N", type=_int_arg, required=True,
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
    thermal_cli.add_parser(sub, _add_input_arguments)  # gyrolab thermal LOG --temperature-column COL (docs/thermal.md)
    return parser


#: The library parameters a flag sets under another name (every other flag's dest is its parameter's name).
_RENAMED = {"fit_tau_range[0]": "--fit-tau-min", "fit_tau_range[1]": "--fit-tau-max", "memory_limit": "--max-memory"}


def _flags(parser):
    """Library parameter -> flag, from the parser: each option's dest is the parameter it sets (and _RENAMED)."""
    flags = {}
    for sub in (a for a in parser._actions if isinstance(a, argparse._SubParsersAction)):
        for command in sub.choices.values():
            for action in command._actions:
                long = [o for o in action.option_strings if o.startswith("--")]
                if long and action.dest != "help":
                    flags.setdefault(action.dest, long[0])
    return {**flags, **_RENAMED}


#: The options that make a fleet even of one log.
_FLEET_ONLY = ("workers", "scheduler", "connect_timeout", "dask_log", "force", "spec", "group_by", "manifest")


def _characterize_options(args):
    """characterize() keyword arguments from the parsed options (each flag's dest is the parameter's name)."""
    fit_range = None if args.fit_tau_min is None and args.fit_tau_max is None else (args.fit_tau_min, args.fit_tau_max)
    terms = tuple(t.strip().upper() for t in args.terms.split(",") if t.strip())
    named = {name: getattr(args, name) for name in ("gaps", "outliers", "outlier_threshold", "per_decade",
                                                    "confidence", "method", "steps")}
    return {**named, "terms": terms, "fit_tau_range": fit_range}


def _memory_options(args):
    """characterize_path()'s out_of_core and memory_limit [bytes] from --out-of-core and --max-memory [MiB]."""
    limit = None if args.max_memory is None else positive(args.max_memory, "--max-memory", "MiB") * (1 << 20)
    return {"out_of_core": args.out_of_core, "memory_limit": limit}


def _cmd_fit(args):
    from .characterize import GYRO, fit_curve, model_line, read_curve, write_curve_outputs
    from .characterize.curve import check_curve_outputs

    path = Path(args.curve)
    out = Path(args.out) if args.out else Path.cwd() / fitting_name(path.name, ".gyrolab")
    check_curve_outputs(out, plot=not args.no_plot, inputs=[path])  # refused before the fit, not after it
    tau, adev = read_curve(path, tau_column=args.tau_column, adev_column=args.adev_column)
    curve = fit_curve(tau, adev, unit=args.unit, n_samples=args.n_samples, sample_rate=args.sample_rate,
                      source=path.name)
    written = write_curve_outputs(curve, out, plot=not args.no_plot, inputs=[path])
    if not args.quiet:
        for name, e in curve.to_dict()["terms"].items():
            limit, value, unc = e["upper_limit"], e["value"], e["uncertainty"]
            text = (f"< {limit:.4g} (one-sided 95 % upper limit: not seen)" if limit is not None and not value
                    else f"{value:.4g}" if unc is None else f"{value:.4g} +- {unc:.2g}")
            print(f"{e['symbol']} {name:<20} {text} {e['unit']}")
        print(model_line(path.name, curve.fit, GYRO))
        print(f"wrote {', '.join(p.name for p in written)} into {out}")
    return 0


def _cmd_characterize(args):
    from .fleet import is_single_log

    fleet_flags = [n for n in _FLEET_ONLY if getattr(args, n) is not None and getattr(args, n) is not False]
    # a FIFO or a device is one (refused) log, not a fleet: the reader says why in one line
    special = len(args.logs) == 1 and os.path.exists(args.logs[0]) and not os.path.isdir(args.logs[0]) \
        and not os.path.isfile(args.logs[0])
    fleet = (not is_single_log(args.logs) and not special) or bool(fleet_flags)
    davar = _davar_request(args, fleet)
    if fleet:
        return _cmd_fleet(args)
    from .characterize import characterize_path, check_outputs, summary_table, write_outputs

    show = not args.quiet and not args.no_progress and sys.stderr.isatty()
    progress = _Progress(show)
    log_path = Path(args.logs[0])
    out = Path(args.out) if args.out else Path.cwd() / fitting_name(log_path.name, ".gyrolab")
    # refused before the analysis, not after it; write_outputs checks again when it swaps the files in
    check_outputs(out, plot=not args.no_plot, inputs=[log_path], davar=davar is not None)
    char = characterize_path(log_path, read_options=_read_options(args), axes=args.axes, progress=progress,
                             davar=davar, **_memory_options(args), **_characterize_options(args))
    progress(f"writing {out}")
    written = write_outputs(char, out, plot=not args.no_plot, davar=davar)
    progress("done")
    if not args.quiet:
        print(summary_table(char, said=_said))
        print(f"wrote {', '.join(p.name for p in written)} into {out}")
    return 0


def _davar_request(args, fleet):
    """The DavarRequest of --davar (None without it); its flags alone, or with a fleet, refused in one line."""
    given = [f for f, v in (("--davar-window", args.davar_window), ("--davar-step", args.davar_step)) if v is not None]
    if given and not args.davar:
        raise _UsageError(f"{given[0]} sets the dynamic Allan deviation of --davar: add --davar, or leave it out")
    if not args.davar:
        return None
    if fleet:  # a per-log diagnostic: one log's figure and verdict, not a column of fleet.csv (docs/cli.md)
        raise _UsageError("--davar is for one log, not a fleet: run 'gyrolab characterize LOG --davar' on the logs "
                          "whose stationarity you want to see")
    from .characterize.davar import DavarRequest

    return DavarRequest(args.davar_window, args.davar_step)


def _cmd_fleet(args):
    """Several logs (or a folder, a pattern, a fleet option): gyrolab.fleet.run_fleet; exit 1 if some failed."""
    from .fleet import FleetProgress, run_fleet

    out = Path(args.out) if args.out else Path.cwd() / "fleet.gyrolab"
    bar = FleetProgress(enabled=not args.quiet and not args.no_progress and sys.stderr.isatty())
    result = run_fleet(
        args.logs, out, read_options=_read_options(args), options=_characterize_options(args),
        plot=not args.no_plot, force=args.force, workers=args.workers, scheduler=args.scheduler,
        group_by=args.group_by, manifest=args.manifest, spec=args.spec, progress=bar,
        connect_timeout=args.connect_timeout, dask_log=args.dask_log,
        parameter_names=FLAGS, **_memory_options(args),
    )
    for r in result.failed:
        _error(f"{r.name}: {r.message}")
    if not args.quiet:
        n = len(result.results)
        flagged = int((result.table["flags"] != "").sum())
        print(f"fleet: {n} log(s), {n - len(result.failed)} ok ({len(result.skipped)} up to date, skipped), "
              f"{len(result.failed)} failed; {flagged} value(s) flagged; {result.seconds:.1f} s")
        for note in result.notes:
            print(f"note: {_said(note)}")
        print(f"wrote {', '.join(p.name for p in result.written)} and one folder per log into {out}")
    return 1 if result.failed else 0


def _cmd_simulate(args):
    """gyrolab.simulate_files.write_simulated_log with the parsed options; one line on what it wrote."""
    from .simulate_files import write_simulated_log

    files = write_simulated_log(args.out, **{name: getattr(args, name) for name in _SIMULATE_OPTIONS})
    if not args.quiet:
        print(f"wrote {files.log} ({files.samples} samples at {files.sample_rate:g} Hz, axes {''.join(files.axes)}) "
              f"and {files.truth.name}")
    return 0


#: write_simulated_log's parameters, each set by the flag of the same name.
_SIMULATE_OPTIONS = ("sample_rate", "n_samples", "duration", "angle_random_walk", "bias_instability",
                     "rate_random_walk", "bias", "axes", "units", "sensitivity", "accel_noise_density",
                     "accel_random_walk", "no_time", "storage", "seed", "force")


def _cmd_report(args):
    from .report import build_for_log

    index = build_for_log(args.log, args.out, axis=args.axis, read_options=_read_options(args),
                          progress=sys.stderr.isatty())  # papermill's bars only on a terminal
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
        Also 1 when logs of a fleet failed, 128 + the signal when interrupted (141: stdout's reader went).
    """
    with visible():  # a log's names and bytes quoted in what is printed never steer the terminal
        return _main(argv)


def _main(argv):
    parser = build_parser()
    signals = Interrupts()
    committed_before = len(committed_folders())
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 2
        status = args.func(args)
        sys.stdout.flush()  # a reader that has gone (| head) is found here, not at the interpreter's exit
        return status
    except BaseException as exc:
        if signals.received or isinstance(exc, KeyboardInterrupt):  # the signal decides (gyrolab._interrupts)
            done = committed_folders()[committed_before:]
            # an interrupt held back while a set was swapped in lands after it: that set is the new one
            _error("interrupted; previous outputs kept" + (
                f", except in {', '.join(map(str, done))}, whose new set was complete already" if done else ""))
            return 128 + int(signals.received[0] if signals.received else signal.SIGINT)
        if isinstance(exc, BrokenPipeError):  # the reader of stdout stopped: quiet, as Unix tools are
            _drop_stdout()
            return 128 + signal.SIGPIPE
        if isinstance(exc, GyrolabError):
            _error(_said(exc))  # a library error naming its parameters says them as this command's flags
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


def _said(text):
    """A library message or note in this command's words: the parameters it names said as flags."""
    return text.named(FLAGS) if isinstance(text, NamesParameters) else str(text)


def _error(message):
    line = " ".join(printable(str(message)).split())  # a name's own \r or \f shown, not taken for a space
    print(f"gyrolab: error: {line}", file=sys.stderr)


def _drop_stdout():
    """Point stdout at /dev/null, so that the interpreter's last flush into a closed pipe says nothing."""
    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # not a file descriptor (a test's capture)
        pass


#: Library parameter -> the flag that sets it, for every command (the one table, read off the parser): a
#: library error naming its parameters (gyrolab.errors.NamesParameters) is said with these flags, and so
#: is a fleet log's message.
FLAGS = _flags(build_parser())


if __name__ == "__main__":
    sys.exit(main())

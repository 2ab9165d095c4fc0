"""``gyrolab thermal LOG --temperature-column COL --out DIR``: the temperature term of the drift model from a log.

The subcommand's parser (:func:`add_parser`, which :mod:`gyrolab.cli` calls with its own reading
options, so that a log is read here exactly as ``gyrolab characterize`` reads it) and its command
(:func:`run`). The work is the library's: :func:`gyrolab.thermal_log.read_thermal_log`,
:func:`gyrolab.thermal.fit_thermal`, :func:`gyrolab.allan.dynamic.dynamic_allan_deviation`,
:func:`gyrolab.thermal_files.write_thermal_outputs`; docs/thermal.md describes every file.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_parser", "run"]


def _whole(text):
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def _number(text):
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def add_parser(subparsers, input_arguments):
    """Add ``thermal`` to the ``gyrolab`` command's subparsers.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The command's subparsers.
    input_arguments : callable
        ``input_arguments(parser)`` adds the options that say how to read a log (those of
        ``gyrolab characterize``; each dest is a parameter of :func:`gyrolab.io.read_imu_log`).

    Returns
    -------
    argparse.ArgumentParser
    """
    p = subparsers.add_parser(
        "thermal",
        help="gyro bias vs temperature (the paper's eq. 3 from a log), PX4 and ArduPilot parameters, dynamic Allan",
        description=(
            "Fit each gyro axis's bias as a polynomial in temperature (order 1-5, chosen by BIC) from a static "
            "log over a temperature sweep, and write thermal.json, px4_thermal.params (TC_G*), "
            "ardupilot_tcal.parm (INS_TCAL*), thermal.png and davar.png (the dynamic Allan deviation) into --out "
            "(docs/thermal.md)."
        ),
    )
    p.add_argument("log", metavar="LOG", help="the log (any format characterize reads); never modified")
    p.add_argument("--temperature-column", metavar="COL", default=None,
                   help="the temperature column of a text table or Parquet file, by name or 1-based number; in "
                        "degC, or K / degF as its header states (converted); a raw or flight log brings its own")
    p.add_argument("--out", "-o", metavar="DIR", default=None,
                   help="output folder, created if missing; default ./<log name>.thermal")
    before = {a.dest for a in p._actions}
    input_arguments(p)
    reading = tuple(a.dest for a in p._actions if a.dest not in before)
    f = p.add_argument_group("fit")
    f.add_argument("--order", metavar="N", type=_whole, default=None,
                   help="polynomial order 1-5 (default: chosen per axis by the Bayesian information criterion)")
    f.add_argument("--bin-width", metavar="DEGC", type=_number, default=None,
                   help="width of the temperature bins [degC] (default: a 40th of the range, whole sensor steps)")
    f.add_argument("--axes", metavar="AXES", default=None, help="only these gyro axes (as characterize's --axes)")
    x = p.add_argument_group("exports")
    x.add_argument("--px4-instance", metavar="I", type=_whole, default=0,
                   help="PX4 gyro calibration slot 0-3 (TC_G<I>_*; default 0)")
    x.add_argument("--px4-device-id", metavar="ID", type=_whole, default=0,
                   help="the gyro's device id (sensor_gyro.device_id) for TC_G<I>_ID; PX4 applies nothing to "
                        "another sensor (default 0: set it before loading)")
    x.add_argument("--ardupilot-imu", metavar="N", type=_whole, default=1,
                   help="ArduPilot IMU 1-3 (INS_TCAL<N>_*; default 1)")
    d = p.add_argument_group("dynamic Allan deviation")
    d.add_argument("--davar-window", metavar="S", type=_number, default=None,
                   help="window of the dynamic Allan deviation [s] (default a tenth of the log)")
    d.add_argument("--davar-step", metavar="S", type=_number, default=None,
                   help="spacing of its windows [s] (default half the window)")
    p.add_argument("--write-compensated", metavar="FILE", default=None,
                   help="also write the log with bias(T) removed, as a .csv or .parquet table (t [s], "
                        "g<axis> [deg/s], temperature_degC), with --out's files, all or nothing; outside --out "
                        "a new file only (an existing one is refused)")
    p.add_argument("--no-plot", action="store_true", help="do not write thermal.png and davar.png")
    p.add_argument("--quiet", "-q", action="store_true", help="no table on stdout")
    flags = {a.dest: next(o for o in a.option_strings if o.startswith("--"))
             for a in p._actions if any(o.startswith("--") for o in a.option_strings) and a.dest != "help"}
    flags.update(window="--davar-window", step="--davar-step", instance="--px4-instance", imu="--ardupilot-imu")
    p.set_defaults(func=run, read_option_names=reading, thermal_flags=flags)
    return p


def _said(text, flags):
    named = getattr(text, "named", None)
    return named(flags) if callable(named) else str(text)


def _table(fit):
    lines = [f"{'axis':<6}{'order':>6}{'slope at 25 degC [(deg/s)/degC]':>34}{'/ paper 0.1':>12}"
             f"{'resid. rms [deg/s]':>20}{'hysteresis [deg/s]':>22}"]
    lines.append("-" * len(lines[0]))
    for a in fit.axes.values():
        h = a.hysteresis
        hyst = "-" if h is None else f"{h.mean_difference:.3g}" + (
            "" if h.mean_difference_sigma is None else f" +- {h.mean_difference_sigma:.2g}")
        lines.append(f"{a.axis:<6}{a.order:>6}{f'{a.slope_25:.4g} +- {a.slope_25_sigma:.2g}':>34}"
                     f"{a.slope_25 / 0.1:>12.3g}{a.sample_residual_rms:>20.3g}{hyst:>22}")
    return lines


def run(args):
    """The ``thermal`` command: read, fit, write; returns the exit status (0).

    A library error that names its parameters is said with this command's flags (``window`` as
    ``--davar-window``) before :func:`gyrolab.cli.main` reports it.
    """
    from .errors import GyrolabError, NamesParameters

    try:
        return _run(args)
    except GyrolabError as exc:
        if isinstance(exc, NamesParameters):
            raise GyrolabError(exc.named(args.thermal_flags)) from None
        raise


def _run(args):
    from .allan.dynamic import dynamic_allan_deviation
    from .outputs import check_output_folder
    from .thermal import fit_thermal
    from .thermal_compensated import CompensatedLog, check_compensated_path, compensation_allan
    from .thermal_files import PLOT_NAMES, thermal_names, write_thermal_outputs
    from .thermal_log import read_thermal_log

    path = Path(args.log)
    out = Path(args.out) if args.out else Path.cwd() / f"{path.name}.thermal"
    check_output_folder(out, thermal_names(plot=not args.no_plot), inputs=[path])
    if args.write_compensated is not None:
        check_compensated_path(args.write_compensated, [path], out)  # refused before the analysis, not after it
    options = {name: getattr(args, name) for name in args.read_option_names}
    tlog = read_thermal_log(path, temperature_column=args.temperature_column, axes=args.axes, **options)
    log = tlog.log
    fit = fit_thermal(tlog.temperature, log.gyro, dt=log.dt, order=args.order, bin_width=args.bin_width,
                      file=log.path)
    duration = log.n_samples * log.dt
    window = args.davar_window if args.davar_window is not None else duration / 10.0
    step = args.davar_step if args.davar_step is not None else window / 2.0
    davars = {a: dynamic_allan_deviation(log.gyro[a], log.dt, window, step) for a in fit.axes}
    gains = compensation_allan(fit, log.gyro, tlog.temperature, log.dt)
    figures = {}
    if not args.no_plot:
        from .thermal_plot import davar_figure, thermal_figure

        figures = {PLOT_NAMES[0]: thermal_figure(fit, log.time, tlog.temperature),
                   PLOT_NAMES[1]: davar_figure(davars, log.time, tlog.temperature)}
    reader_notes = [str(n) for n in log.inferred.get("notes", [])]
    document = {
        "log": {"name": path.name, "format": log.format, "sha256": log.sha256, "samples": log.n_samples,
                "sample_rate_hz": log.sample_rate, "temperature_source": tlog.source, "notes": reader_notes},
        "options": {"order": args.order, "bin_width_degC": args.bin_width, "px4_instance": args.px4_instance,
                    "px4_device_id": args.px4_device_id, "ardupilot_imu": args.ardupilot_imu},
        "dynamic_allan": {a: d.to_dict() for a, d in davars.items()},
        "compensation": {a: g.to_dict() for a, g in gains.items()},
    }
    inputs = [path] + ([path.with_name(n) for n in log.files] if path.is_file() else [])
    compensated = None
    if args.write_compensated is not None:
        compensated = CompensatedLog(Path(args.write_compensated), log.time,
                                     fit.compensate(log.gyro, tlog.temperature), tlog.temperature)
    written = write_thermal_outputs(fit, out, document=document, figures=figures, px4_instance=args.px4_instance,
                                    px4_device_id=args.px4_device_id, ardupilot_imu=args.ardupilot_imu,
                                    source=path.name, inputs=inputs, compensated=compensated)
    if not args.quiet:
        print(f"{path.name}: {log.n_samples} samples at {log.sample_rate:.6g} Hz, temperature {fit.t_min:.4g} to "
              f"{fit.t_max:.4g} degC ({tlog.source})")
        print("\n".join(_table(fit)))
        for g in gains.values():
            print(f"{g.axis}: Allan deviation at tau {g.tau[-1]:.4g} s {g.raw[-1]:.3g} deg/s raw, "
                  f"{g.compensated[-1]:.3g} compensated; minimum {g.raw.min():.3g} -> {g.compensated.min():.3g}")
        for note in [*log.inferred.get("notes", []), *fit.notes]:
            print(f"note: {_said(note, args.thermal_flags)}")
        beside = compensated is not None and compensated.inside(out) is None
        print(f"wrote {', '.join(p.relative_to(out).as_posix() for p in written[:-1 if beside else None])} "
              f"into {out}")
        if beside:
            print(f"wrote {compensated.path} (the log with bias(T) removed)")
    return 0

"""A thermal fit's files: ``thermal.json``, PX4's ``TC_G*`` parameters, ArduPilot's ``INS_TCAL*`` parameters.

Each flight stack applies a cubic in temperature and subtracts it from the gyro's rate, in rad/s; they
differ in the reference temperature, the constant and the scaling:

- **PX4** (``src/modules/temperature_compensation``; its ``Tools/process_sensor_caldata.py`` writes
  the same file): ``offset_i = X0_i + X1_i dT + X2_i dT^2 + X3_i dT^3`` [rad/s] for axes i = 0, 1, 2,
  with ``dT = clamp(T, TMIN, TMAX) - TREF`` [degC], ``TREF`` the middle of the range; the constant
  ``X0`` is included. A QGroundControl parameter file: ``#`` lines, then
  ``1<TAB>1<TAB>NAME<TAB>VALUE<TAB>TYPE`` (type 6 an int32, 9 a float). ``TC_G0_ID`` must be the
  gyro's device id (``sensor_gyro.device_id``) or the firmware applies nothing.
- **ArduPilot** (``AP_InertialSensor_tempcal.cpp``; its ``Tools/scripts/tempcal_IMU.py`` writes the
  same lines): ``INS_TCALn_GYRk_X|Y|Z`` = the coefficient of ``(T - 35)^k``, k = 1 ... 3, in rad/s per
  degC^k times 1e6; no constant (the gyro offsets calibrated at boot hold it). The firmware corrects
  ``v -= p(clamp(T) - 35) - p(clamp(T_cal) - 35)`` with ``T_cal`` the temperature of that boot
  calibration and the clamp to ``[TMIN, TMAX]``. A ``NAME VALUE`` file (MAVProxy, Mission Planner).

Where the chosen order is above 3, both carry the best cubic (:attr:`gyrolab.thermal.AxisThermal.cubic`)
and their comments say so. Every file is written through one :class:`gyrolab.outputs.OutputFolder`, and
a compensated log with the set, all or nothing (:mod:`gyrolab.thermal_compensated`).
"""

from __future__ import annotations

import contextlib
import json
import math
from pathlib import Path

import numpy as np

from . import __version__
from .errors import InputError
from .outputs import OutputError, OutputFolder, check_output_folder, deferred_signals
from .thermal_compensated import NewFile, check_compensated_path

__all__ = ["JSON_NAME", "PX4_NAME", "ARDUPILOT_NAME", "PLOT_NAMES", "ARDUPILOT_REFERENCE", "ARDUPILOT_SCALE",
           "px4_params", "ardupilot_params", "read_px4_params", "read_ardupilot_params", "thermal_names",
           "write_thermal_outputs"]

JSON_NAME = "thermal.json"
PX4_NAME = "px4_thermal.params"
ARDUPILOT_NAME = "ardupilot_tcal.parm"
#: The figures, written when plotting is asked for.
PLOT_NAMES = ("thermal.png", "davar.png")
#: ArduPilot's fixed reference temperature of its temperature calibration (TEMP_REFERENCE). [degC]
ARDUPILOT_REFERENCE = 35.0
#: ArduPilot's scale of the INS_TCAL coefficients in its parameters. [1]
ARDUPILOT_SCALE = 1.0e6
_RAD = math.pi / 180.0
_PX4_INT, _PX4_FLOAT = 6, 9  # MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32


def _three_axes(fit):
    """The log's first three axes, by position (PX4 axes 0, 1, 2; ArduPilot X, Y, Z); None for one not fitted."""
    names = list(fit.axis_names or fit.axes)[:3]
    return [fit.axes.get(name) for name in names] + [None] * (3 - len(names))


def _cubic_note(fit):
    high = [a.axis for a in fit.axes.values() if a.order > 3]
    if not high:
        return []
    return [f"the chosen order is above 3 for {', '.join(high)}: this file carries the best cubic of each "
            "(thermal.json has the chosen polynomial)"]


def _missing_note(fit):
    missing = [k for k, a in zip("XYZ", _three_axes(fit)) if a is None]
    if not missing:
        return []
    return [f"axis(es) {', '.join(missing)} not fitted (absent from the log, or dead): their coefficients are 0 "
            "(no correction)"]


def px4_params(fit, *, instance=0, device_id=0, source=""):
    """PX4's gyro thermal compensation parameters (``TC_G<instance>_*``) as a QGroundControl parameter file.

    Parameters
    ----------
    fit : gyrolab.thermal.ThermalFit
    instance : int, default 0
        The calibration slot, 0 to 3 (``TC_G0`` ...).
    device_id : int, default 0
        The gyro's device id (``sensor_gyro.device_id``); PX4 applies the slot only to that sensor.
    source : str
        The log's name, for the header.

    Returns
    -------
    str
    """
    if int(instance) not in range(4):
        raise InputError(f"PX4 has gyro thermal slots 0 to 3, got {instance}", "choose {@px4_instance} in 0-3")
    g = f"TC_G{int(instance)}"
    ref = fit.reference
    params = {f"{g}_ID": (int(device_id), _PX4_INT), f"{g}_TMIN": (fit.t_min, _PX4_FLOAT),
              f"{g}_TMAX": (fit.t_max, _PX4_FLOAT), f"{g}_TREF": (ref, _PX4_FLOAT)}
    for i, a in enumerate(_three_axes(fit)):
        c = np.zeros(4) if a is None else a.cubic.about(ref).coefficients * _RAD
        for k in range(4):
            params[f"{g}_X{k}_{i}"] = (float(c[k]), _PX4_FLOAT)
    lines = [
        "# Sensor thermal compensation parameters",
        f"# written by gyrolab {__version__} (gyrolab thermal) from {source or 'a log'}",
        "# PX4 subtracts offset_i = X0_i + X1_i dT + X2_i dT^2 + X3_i dT^3 [rad/s] from gyro axis i (0 x, 1 y, 2 z),",
        f"# dT = clamp(T, {g}_TMIN, {g}_TMAX) - {g}_TREF [degC]; TC_G_ENABLE 1 switches it on (read at boot).",
        f"# {g}_ID must be the gyro's device id (sensor_gyro.device_id), else PX4 applies nothing"
        + ("" if device_id else f": it is 0 here, set it (gyrolab thermal's device-id option) or edit {g}_ID"),
        "# Load with QGroundControl (Parameters > Tools > Load from file), reboot, then calibrate the gyro again.",
        *[f"# note: {n}" for n in _cubic_note(fit) + _missing_note(fit)],
        "#",
        "# Vehicle-Id Component-Id Name Value Type",
        f"1\t1\tTC_G_ENABLE\t1\t{_PX4_INT}",
    ]
    for name in sorted(params):
        value, kind = params[name]
        lines.append(f"1\t1\t{name}\t{value if kind == _PX4_INT else repr(float(value))}\t{kind}")
    return "\n".join(lines) + "\n"


def ardupilot_params(fit, *, imu=1, source=""):
    """ArduPilot's gyro temperature calibration (``INS_TCAL<imu>_*``) as a parameter file.

    Parameters
    ----------
    fit : gyrolab.thermal.ThermalFit
    imu : int, default 1
        The IMU, 1 to 3 (``INS_TCAL1`` ...).
    source : str
        The log's name, for the header.

    Returns
    -------
    str
    """
    if int(imu) not in (1, 2, 3):
        raise InputError(f"ArduPilot has INS_TCAL1 to INS_TCAL3, got {imu}", "choose {@ardupilot_imu} in 1-3")
    p = f"INS_TCAL{int(imu)}"
    lines = [
        f"# ArduPilot gyro temperature calibration, written by gyrolab {__version__} (gyrolab thermal) "
        f"from {source or 'a log'}",
        f"# {p}_GYRk_X|Y|Z: coefficient of (T - {ARDUPILOT_REFERENCE:g} degC)^k [rad/s/degC^k] x {ARDUPILOT_SCALE:g};"
        " no constant (the gyro offsets of the boot calibration hold it).",
        f"# ArduPilot corrects gyro -= p(clamp(T) - {ARDUPILOT_REFERENCE:g}) - p(clamp(T_cal) - "
        f"{ARDUPILOT_REFERENCE:g}), T_cal the boot calibration's, clamp to [{p}_TMIN, {p}_TMAX].",
        "# The accelerometer's INS_TCAL ACC coefficients are not in this file (gyrolab fits the gyro only).",
        *[f"# note: {n}" for n in _cubic_note(fit) + _missing_note(fit)],
        f"{p}_ENABLE 1",
        f"{p}_TMIN {fit.t_min:.2f}",
        f"{p}_TMAX {fit.t_max:.2f}",
    ]
    cubics = [None if a is None else a.cubic.about(ARDUPILOT_REFERENCE).coefficients * _RAD * ARDUPILOT_SCALE
              for a in _three_axes(fit)]
    for k in (1, 2, 3):
        for axis, c in zip("XYZ", cubics):
            lines.append(f"{p}_GYR{k}_{axis} {0.0 if c is None else float(c[k]):.9f}")
    return "\n".join(lines) + "\n"


def read_px4_params(text):
    """Name -> value of a QGroundControl parameter file (``#`` lines skipped; ints as int, floats as float)."""
    out = {}
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = line.split("\t")
        if len(fields) != 5:
            raise InputError(f"expected 5 tab-separated fields, got {len(fields)}", line=n)
        out[fields[2]] = int(fields[3]) if fields[4] == str(_PX4_INT) else float(fields[3])
    return out


def read_ardupilot_params(text):
    """Name -> value of an ArduPilot parameter file (``NAME VALUE`` or ``NAME,VALUE``; ``#`` lines skipped)."""
    out = {}
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = line.replace(",", " ").split()
        if len(fields) != 2:
            raise InputError(f"expected NAME VALUE, got {line!r}", line=n)
        out[fields[0]] = float(fields[1])
    return out


def thermal_names(*, plot=True, davar=True):
    """The files :func:`write_thermal_outputs` writes (for :func:`gyrolab.outputs.check_output_folder`)."""
    names = [JSON_NAME, PX4_NAME, ARDUPILOT_NAME]
    if plot:
        names += [PLOT_NAMES[0]] + ([PLOT_NAMES[1]] if davar else [])
    return names


def write_thermal_outputs(fit, out_dir, *, document=None, figures=None, px4_instance=0, px4_device_id=0,
                          ardupilot_imu=1, source="", inputs=(), compensated=None):
    """Write thermal.json, px4_thermal.params, ardupilot_tcal.parm and the figures into `out_dir`, as one set,
    and the compensated log with them, all or nothing.

    Parameters
    ----------
    fit : gyrolab.thermal.ThermalFit
    out_dir : str or Path
        Created if missing; only files gyrolab wrote there before (its manifest) are replaced.
    document : dict, optional
        What ``thermal.json`` holds besides the fit (the log, the options, the dynamic Allan deviation).
    figures : dict of str to matplotlib.figure.Figure, optional
        File name -> figure, saved as PNG.
    px4_instance, px4_device_id : int
        See :func:`px4_params`.
    ardupilot_imu : int
        See :func:`ardupilot_params`.
    source : str
        The log's name, for the files' headers.
    inputs : iterable of Path
        What the run read; never overwritten.
    compensated : gyrolab.thermal_compensated.CompensatedLog, optional
        The log with bias(T) removed, written with the set: inside `out_dir` as one of its files,
        elsewhere as a new file put in place just before the set is swapped in, and removed again if
        the swap fails (:mod:`gyrolab.thermal_compensated`).

    Returns
    -------
    list of Path
        The files written (the compensated log last).
    """
    px4 = px4_params(fit, instance=px4_instance, device_id=px4_device_id, source=source)
    ardu = ardupilot_params(fit, imu=ardupilot_imu, source=source)
    body = {"writer": f"gyrolab {__version__}", **(document or {}), "thermal": fit.to_dict()}
    figures = figures or {}
    names = [JSON_NAME, PX4_NAME, ARDUPILOT_NAME, *figures]
    rel = None
    if compensated is not None:
        check_compensated_path(compensated.path, inputs, out_dir)
        rel = compensated.inside(out_dir)
        if rel in names or (rel is not None and rel.split("/")[0].startswith(".gyrolab")):
            raise OutputError(f"{compensated.path}: is one of the thermal outputs' own names; give the compensated "
                              "log another name")
    check_output_folder(out_dir, names + ([rel] if rel is not None else []), inputs=inputs)
    with contextlib.ExitStack() as stack:
        beside = stack.enter_context(NewFile(compensated.path)) if compensated is not None and rel is None else None
        try:
            with OutputFolder(Path(out_dir), writer=f"gyrolab thermal {__version__}", inputs=inputs) as tx:
                tx.write_text(JSON_NAME, json.dumps(body, indent=2, allow_nan=False) + "\n")
                tx.write_text(PX4_NAME, px4)
                tx.write_text(ARDUPILOT_NAME, ardu)
                for name, figure in figures.items():
                    figure.savefig(tx.path(name), dpi=110)
                if compensated is not None:
                    compensated.write(beside.tmp if beside is not None else tx.path(rel))
                if beside is not None:
                    # from the link to the end of the swap an interrupt waits: both are in place, or neither
                    stack.enter_context(deferred_signals())
                    beside.publish()
        except BaseException:
            if beside is not None:
                beside.retract()
            raise
    return tx.written + ([beside.path] if beside is not None else [])

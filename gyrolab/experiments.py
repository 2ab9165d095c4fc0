"""The paper's three experiments, recorded as simulated raw logs.

Each experiment is fully described by ``data/params/<stem>.json`` (every
parameter with its unit in the key, and the seed); :func:`simulate_experiment`
turns such a file into a log, and the committed logs in ``data/raw`` are its
output, checked by ``data/SHA256SUMS``:

- ``static_short``: at rest on a level table, 25 degC, 1000 samples at 0.1 s
  (paper section 4, Figs 1-3);
- ``static_long``: the same for 3 hours (108,000 samples), so that the Allan
  curve and the noise-term fit mean something;
- ``ratetable``: x axis along the table's rotation axis, 0 -> 60 deg/s in
  100 s then 100 s at 60 deg/s, with self-heating and centripetal
  acceleration (paper section 6, Figs 4-5);
- ``thermal``: at rest while a board heater warms the die from 15 to 45 degC
  and lets it cool back, the bias a cubic in temperature of a real board's
  size (0.008 (deg/s)/degC at 25 degC, not the datasheet's 0.1): eq. 3
  identified from data (``notebooks/thermal.ipynb``).

Command line::

    python -m gyrolab.experiments regenerate OUTDIR [STEM ...]
    python -m gyrolab.experiments verify [DIR]

``regenerate`` writes the logs (all, or the stems named) into OUTDIR, never
into ``data/raw``; ``verify`` compares the sha256 of DIR's files (default
``data/raw``) with ``data/SHA256SUMS`` and exits non-zero naming any file that
differs, is missing or is not listed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from . import paths
from ._validate import choice
from .errors import GyrolabError, InputError
from .io import file_sha256
from .io.rawlog import make_meta, read_raw_log, write_raw_log
from .model import MPU3050, MPU3050_THERMOMETER, AccelSpec, sample_period_us
from .simulate import ALGORITHM_VERSION, GyroNoise, SimulatedLog, simulate_log

__all__ = [
    "EXPERIMENTS",
    "PARAMS_DIR",
    "SUMS_PATH",
    "Profiles",
    "Experiment",
    "load_params",
    "temperature_polynomial",
    "temperature_slope",
    "profiles",
    "simulate_experiment",
    "load",
    "regenerate",
    "read_sums",
    "verify",
    "main",
]

#: The experiments, by the stem of their params file and raw log.
EXPERIMENTS = ("static_short", "static_long", "ratetable", "thermal")
#: Where the experiments' parameter files are.
PARAMS_DIR = paths.DATA_DIR / "params"
#: The checksums of the committed raw logs (sha256sum format, names relative to data/raw).
SUMS_PATH = paths.DATA_DIR / "SHA256SUMS"

_AXES = ("x", "y", "z")


@dataclass(frozen=True, eq=False)
class Profiles:
    """The conditions of an experiment, sample by sample.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Time since logging start. [s]
    true_rate : ndarray, shape (n, 3)
        True angular rate about the sensor's x, y, z axes. [deg/s]
    temperature : ndarray, shape (n,)
        Die temperature. [degC]
    acceleration : ndarray, shape (n, 3)
        Specific force along the sensor axes (gravity included). [g]
    commanded_rate : ndarray, shape (n,) or None
        The rate table's commanded rate about its axis (rate-table runs). [deg/s]
    """

    time: np.ndarray
    true_rate: np.ndarray
    temperature: np.ndarray
    acceleration: np.ndarray
    commanded_rate: np.ndarray | None


@dataclass(frozen=True, eq=False)
class Experiment:
    """A simulated experiment: its parameters, conditions and raw log.

    Attributes
    ----------
    params : dict
        The parameter file's content.
    profiles : Profiles
        The conditions sample by sample (the truth).
    log : gyrolab.simulate.SimulatedLog
        The counts, and the noise and drift that went into them.
    meta : dict
        The raw log's meta data.
    reference : pandas.DataFrame or None
        The commanded-rate reference (``t_us``, ``commanded_rate_dps``).
    """

    params: dict
    profiles: Profiles
    log: SimulatedLog
    meta: dict
    reference: pd.DataFrame | None


# ------------------------------------------------------------------ parameters


def load_params(stem):
    """Read an experiment's parameter file.

    Parameters
    ----------
    stem : str or pathlib.Path
        One of :data:`EXPERIMENTS` (read from ``data/params``), or the path
        of a ``.json`` parameter file.

    Returns
    -------
    params : dict

    Raises
    ------
    InputError
        If the file is missing or not valid JSON.
    """
    path = Path(stem)
    if path.suffix != ".json":
        path = PARAMS_DIR / f"{stem}.json"
    if not path.is_file():
        raise InputError(
            "no such parameter file",
            f"give one of {', '.join(EXPERIMENTS)} or the path of a .json parameter file",
            file=path,
        )
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputError(
            f"not valid JSON ({exc.msg})", "fix the JSON syntax", file=path, line=exc.lineno, column=exc.colno
        ) from None


def _get(params, dotted, kind):
    node = params
    for key in dotted.split("."):
        if not isinstance(node, dict) or key not in node:
            stem = params.get("stem", "?") if isinstance(params, dict) else "?"
            raise InputError(
                f"parameters of {stem!r} have no '{dotted}'",
                f"add it ({kind}); see data/README.md for the layout",
            )
        node = node[key]
    return node


def _number(params, dotted, unit, *, minimum=None, strict=False):
    value = _get(params, dotted, f"a number [{unit}]")
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    if ok and minimum is not None:
        ok = value > minimum if strict else value >= minimum
    if not ok:
        bound = "" if minimum is None else (f" > {minimum}" if strict else f" >= {minimum}")
        raise InputError(f"parameter '{dotted}' is {value!r}, expected a finite number{bound} [{unit}]",
                         "correct the parameter file")
    return float(value)


def _per_axis(params, dotted, unit, *, minimum=None):
    node = _get(params, dotted, f"an object with x, y, z [{unit}]")
    if not isinstance(node, dict) or set(node) != set(_AXES):
        raise InputError(f"parameter '{dotted}' must be an object with keys x, y, z [{unit}], got {node!r}",
                         "correct the parameter file")
    return np.array([_number(params, f"{dotted}.{a}", unit, minimum=minimum) for a in _AXES])


def _has(params, dotted):
    node = params
    for key in dotted.split("."):
        if not isinstance(node, dict) or key not in node:
            return False
        node = node[key]
    return True


def _gyro_spec(params):
    if _has(params, "gyro.temperature_polynomial"):
        if _has(params, "gyro.temp_coefficient_dps_per_degC"):
            raise InputError("parameters give both 'gyro.temp_coefficient_dps_per_degC' and "
                             "'gyro.temperature_polynomial'", "keep one: the polynomial's c1 is the line's slope")
        slope = 0.0  # the polynomial holds the whole temperature term
    else:
        slope = _number(params, "gyro.temp_coefficient_dps_per_degC", "(deg/s)/degC")
    return dataclasses.replace(
        MPU3050,
        name=str(_get(params, "gyro.part", "the part's name")),
        sensitivity=_number(params, "gyro.sensitivity_lsb_per_dps", "LSB/(deg/s)", minimum=0, strict=True),
        full_scale=_number(params, "gyro.full_scale_dps", "deg/s", minimum=0, strict=True),
        temp_coefficient=slope,
        reference_temperature=_number(params, "gyro.reference_temperature_degC", "degC"),
        g_sensitivity=_number(params, "gyro.g_sensitivity_dps_per_g", "(deg/s)/g"),
    )


def _coefficient_key(j):
    return f"c{j}_dps_per_degC" + (str(j) if j > 1 else "")


def temperature_polynomial(params):
    """The coefficients of an experiment's temperature polynomial, or None (eq. 3's line).

    ``gyro.temperature_polynomial.<axis>`` holds ``c1_dps_per_degC``, ``c2_dps_per_degC2``, ... of
    ``sum_j c_j (T - gyro.reference_temperature_degC)^j`` [(deg/s)/degC^j]
    (:func:`gyrolab.model.temperature_polynomial`).

    Parameters
    ----------
    params : dict
        An experiment's parameters (:func:`load_params`).

    Returns
    -------
    ndarray, shape (3, k), or None
        c_1 ... c_k per axis x, y, z; None when the parameters give the line of eq. 3 instead.

    Raises
    ------
    InputError
        Coefficients missing, of other names, or not finite numbers.
    """
    if not _has(params, "gyro.temperature_polynomial"):
        return None
    rows = []
    for axis in _AXES:
        node = _get(params, f"gyro.temperature_polynomial.{axis}", "an object of c1_dps_per_degC, c2_dps_per_degC2 ...")
        want = [_coefficient_key(j) for j in range(1, len(node) + 1)] if isinstance(node, dict) else []
        if not want or set(node) != set(want):
            names = ", ".join(want or ["c1_dps_per_degC"])
            raise InputError(f"parameter 'gyro.temperature_polynomial.{axis}' must hold {names}, got {node!r}",
                             "name the coefficients c1_dps_per_degC, c2_dps_per_degC2, ... from the first power up")
        rows.append([_number(params, f"gyro.temperature_polynomial.{axis}.{k}", f"(deg/s)/degC^{j}")
                     for j, k in enumerate(want, start=1)])
    if len({len(r) for r in rows}) != 1:
        raise InputError("parameter 'gyro.temperature_polynomial' gives the axes different orders",
                         "give every axis the same coefficients (0 where a power is absent)")
    return np.array(rows)


def temperature_slope(params, temperature=25.0):
    """The slope of the bias with temperature that an experiment's parameters state (a thermal fit's truth).

    Parameters
    ----------
    params : dict
        An experiment's parameters (:func:`load_params`; a simulated log's
        ``meta["provenance"]["parameters"]``).
    temperature : float, default 25
        Where the slope is taken (the paper's eq. 3 is about 25 degC). [degC]

    Returns
    -------
    dict of str to float
        dbias/dT per axis x, y, z: the polynomial's derivative, or eq. 3's
        ``gyro.temp_coefficient_dps_per_degC`` on every axis. [(deg/s)/degC]
    """
    poly = temperature_polynomial(params)
    if poly is None:
        return dict.fromkeys(_AXES, _number(params, "gyro.temp_coefficient_dps_per_degC", "(deg/s)/degC"))
    dt = float(temperature) - _number(params, "gyro.reference_temperature_degC", "degC")
    powers = np.arange(1, poly.shape[1] + 1)
    return {a: float(np.sum(powers * c * dt ** (powers - 1))) for a, c in zip(_AXES, poly)}


def _noise(params):
    cutoff = _get(params, "gyro.noise.bias_instability_cutoff_hz", "null or a frequency [Hz]")
    return GyroNoise.from_datasheet(
        angle_random_walk=_number(params, "gyro.noise.angle_random_walk_deg_per_sqrt_h", "deg/sqrt(h)", minimum=0),
        bias_instability=_number(params, "gyro.noise.bias_instability_deg_per_h", "deg/h", minimum=0),
        rate_random_walk=_number(params, "gyro.noise.rate_random_walk_deg_per_h_per_sqrt_h", "deg/h/sqrt(h)",
                                 minimum=0),
        bias_instability_cutoff=None if cutoff is None else _number(
            params, "gyro.noise.bias_instability_cutoff_hz", "Hz", minimum=0, strict=True),
    )


def _accel_spec(params):
    return AccelSpec(
        name=str(_get(params, "accelerometer.part", "the part's name")),
        sensitivity=_number(params, "accelerometer.sensitivity_lsb_per_g", "LSB/g", minimum=0, strict=True),
        count_min=int(_number(params, "accelerometer.count_min_lsb", "LSB")),
        count_max=int(_number(params, "accelerometer.count_max_lsb", "LSB")),
    )


# -------------------------------------------------------------------- profiles


def _time(params):
    dt = _number(params, "sample_period_s", "s", minimum=0, strict=True)
    n = _get(params, "n_samples", "a whole number of samples")
    if isinstance(n, bool) or not isinstance(n, int) or n < 2:
        raise InputError(f"parameter 'n_samples' is {n!r}, expected a whole number >= 2", "correct the parameter file")
    period_us = sample_period_us(dt, "parameter 'sample_period_s'")
    return np.arange(n, dtype=np.int64) * period_us / 1e6, dt


def _heater(params, t):
    start = _number(params, "temperature.start_degC", "degC")
    heated = _number(params, "temperature.heated_degC", "degC")
    tau_h = _number(params, "temperature.heating_time_constant_s", "s", minimum=0, strict=True)
    off = _number(params, "temperature.heater_off_s", "s", minimum=0)
    ambient = _number(params, "temperature.ambient_degC", "degC")
    tau_c = _number(params, "temperature.cooling_time_constant_s", "s", minimum=0, strict=True)
    on = start + (heated - start) * (1.0 - np.exp(-np.minimum(t, off) / tau_h))
    at_off = start + (heated - start) * (1.0 - math.exp(-off / tau_h))
    return np.where(t < off, on, ambient + (at_off - ambient) * np.exp(-np.maximum(t - off, 0.0) / tau_c))


def _temperature(params, t):
    kind = choice(_get(params, "temperature.model", "'room', 'self_heating' or 'heater'"),
                  ("room", "self_heating", "heater"), "temperature model")
    if kind == "heater":
        return _heater(params, t)
    if kind == "room":
        mean = _number(params, "temperature.mean_degC", "degC")
        amp = _number(params, "temperature.wander_amplitude_degC", "degC", minimum=0)
        period = _number(params, "temperature.wander_period_s", "s", minimum=0, strict=True)
        phase = _number(params, "temperature.wander_phase_rad", "rad")
        return mean + amp * np.sin(2.0 * np.pi * t / period + phase)
    start = _number(params, "temperature.start_degC", "degC")
    final = _number(params, "temperature.final_degC", "degC")
    tc = _number(params, "temperature.time_constant_s", "s", minimum=0, strict=True)
    return start + (final - start) * (1.0 - np.exp(-t / tc))


def _unit(axis):
    v = np.zeros(3)
    v[_AXES.index(axis)] = 1.0
    return v


def _motion(params, t, dt):
    kind = choice(_get(params, "motion.model", "'static' or 'rate_table'"), ("static", "rate_table"), "motion model")
    n = t.size
    if kind == "static":
        up = choice(_get(params, "motion.up_axis", "x, y or z"), _AXES, "motion.up_axis")
        return np.zeros((n, 3)), np.broadcast_to(_unit(up), (n, 3)).copy(), None
    geometry = {"rotation_axis": "x", "up_axis": "x", "radial_axis": "y", "tangential_axis": "z"}
    for key, want in geometry.items():
        got = _get(params, f"motion.{key}", "an axis name")
        if got != want:
            raise GyrolabError(
                f"motion.{key} is {got!r}; the rate-table model is written for x along the (vertical) rotation "
                "axis, y radially outward and z along the motion (a right-handed frame); only that geometry is "
                "implemented"
            )
    ramp = _number(params, "motion.ramp_duration_s", "s", minimum=0, strict=True)
    hold = _number(params, "motion.hold_duration_s", "s", minimum=0)
    final = _number(params, "motion.final_rate_dps", "deg/s")
    radius = _number(params, "motion.radius_m", "m", minimum=0)
    g0 = _number(params, "motion.standard_gravity_m_per_s2", "m/s^2", minimum=0, strict=True)
    if abs((ramp + hold) / dt - n) > 1e-6 * n:
        raise InputError(
            f"n_samples = {n} but ramp + hold = {ramp + hold:g} s is {(ramp + hold) / dt:g} samples",
            "make n_samples * sample_period_s equal ramp_duration_s + hold_duration_s",
        )
    in_ramp = t < ramp
    rate = np.where(in_ramp, final * t / ramp, final)  # commanded rate [deg/s]
    accel = np.where(in_ramp, final / ramp, 0.0)  # angular acceleration [deg/s^2]
    omega = np.deg2rad(rate)
    f = np.zeros((n, 3))
    f[:, 0] = 1.0  # x up: the accelerometer reads +1 g
    f[:, 1] = -(omega**2) * radius / g0  # centripetal acceleration points at the axis, -y
    f[:, 2] = np.deg2rad(accel) * radius / g0  # tangential acceleration, +z for a speeding-up table
    true_rate = np.zeros((n, 3))
    true_rate[:, 0] = rate  # the table follows its command (its rate error is neglected)
    return true_rate, f, rate


def profiles(params):
    """The conditions an experiment's parameters describe, sample by sample.

    Static runs: zero true rate, +1 g along ``motion.up_axis``, room
    temperature ``mean + amplitude sin(2 pi t / period + phase)``.
    Rate-table runs: x along the vertical rotation axis (so the accelerometer
    reads +1 g on x), y radially outward, z along the motion; commanded rate
    ``final_rate * t / ramp`` during the ramp, then ``final_rate``; the true
    rate is the commanded one (a precision table); specific force
    ``-omega^2 r / g`` on y and ``alpha r / g`` on z; die temperature
    ``start + (final - start)(1 - exp(-t / time_constant))``.
    A board heater (``temperature.model = "heater"``): first order towards
    ``heated`` from ``start`` until ``heater_off``, then first order back
    towards ``ambient``, each with its own time constant.

    Parameters
    ----------
    params : dict
        An experiment's parameters (:func:`load_params`).

    Returns
    -------
    Profiles

    Raises
    ------
    InputError
        If a parameter is missing or out of range.
    """
    t, dt = _time(params)
    true_rate, acceleration, commanded = _motion(params, t, dt)
    return Profiles(time=t, true_rate=true_rate, temperature=_temperature(params, t),
                    acceleration=acceleration, commanded_rate=commanded)


def simulate_experiment(params):
    """Simulate an experiment from its parameters.

    Parameters
    ----------
    params : dict or str
        The parameters (:func:`load_params`), or a stem of
        :data:`EXPERIMENTS`.

    Returns
    -------
    Experiment
        Conditions, counts, meta data and reference, ready for
        :func:`gyrolab.io.rawlog.write_raw_log`.
    """
    if not isinstance(params, dict):
        params = load_params(params)
    stem = _get(params, "stem", "the log's name")
    seed = _get(params, "seed", "a whole number")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"parameter 'seed' is {seed!r}, expected a non-negative whole number",
                         "correct the parameter file")
    prof = profiles(params)
    dt = float(params["sample_period_s"])
    spec = _gyro_spec(params)
    accel = _accel_spec(params)
    accel_noise = _per_axis(params, "accelerometer.noise_rms_lsb", "LSB", minimum=0) / accel.sensitivity
    log = simulate_log(
        prof.true_rate, dt,
        bias=_per_axis(params, "gyro.bias_dps", "deg/s"),
        temperature=prof.temperature,
        acceleration=prof.acceleration,
        noise=_noise(params),
        accel_noise=accel_noise,
        spec=spec,
        accel=accel,
        thermometer=MPU3050_THERMOMETER,
        rng=seed,
        temperature_polynomial=temperature_polynomial(params),
    )
    provenance = {
        "generator": "gyrolab.simulate",
        "algorithm_version": ALGORITHM_VERSION,
        "seed": seed,
        "parameters_file": f"data/params/{stem}.json",
        "parameters": params,
    }
    has_ref = prof.commanded_rate is not None
    meta = make_meta(dt, description=str(_get(params, "description", "a sentence")), provenance=provenance,
                     reference=has_ref, spec=spec, accel=accel, thermometer=MPU3050_THERMOMETER)
    reference = None
    if has_ref:
        reference = pd.DataFrame({"t_us": log.frame["t_us"].to_numpy(), "commanded_rate_dps": prof.commanded_rate})
    return Experiment(params=params, profiles=prof, log=log, meta=meta, reference=reference)


def load(stem):
    """Read one of the committed raw logs from ``data/raw``.

    Parameters
    ----------
    stem : str
        One of :data:`EXPERIMENTS`.

    Returns
    -------
    gyrolab.io.ImuLog
        With its temperature, meta data and (``ratetable``) reference.
    """
    choice(stem, EXPERIMENTS, "experiment")
    return read_raw_log(paths.RAW_DIR / f"{stem}.csv")


# ---------------------------------------------------------- regenerate, verify


def _is_inside(path, folder):
    try:
        path.resolve().relative_to(folder.resolve())
    except ValueError:
        return False
    return True


def regenerate(outdir, stems=None):
    """Write the experiments' raw logs into a folder (never into ``data/raw``).

    Parameters
    ----------
    outdir : str or pathlib.Path
        Target folder; created if missing. Existing logs are not overwritten.
    stems : sequence of str, optional
        Which experiments; all of :data:`EXPERIMENTS` by default.

    Returns
    -------
    written : list of pathlib.Path
        The files written.

    Raises
    ------
    GyrolabError
        If `outdir` is ``data/raw`` (or inside it), or a stem is unknown.
    InputError
        If a log exists already in `outdir`.
    """
    outdir = Path(outdir)
    if _is_inside(outdir, paths.RAW_DIR):
        raise GyrolabError(
            f"{outdir} is data/raw: raw data are immutable and regenerate never writes there; "
            "write into another folder and compare with 'verify DIR'"
        )
    stems = EXPERIMENTS if stems is None else tuple(stems)
    for stem in stems:
        choice(stem, EXPERIMENTS, "experiment")
    outdir.mkdir(parents=True, exist_ok=True)
    written = []
    for stem in stems:
        exp = simulate_experiment(load_params(stem))
        written.extend(write_raw_log(outdir / stem, exp.log.frame, exp.meta, exp.reference))
    return written


def read_sums(path=SUMS_PATH):
    """Read a checksum file in sha256sum format (``<hex>  <name>`` per line).

    Parameters
    ----------
    path : str or pathlib.Path
        Default ``data/SHA256SUMS``.

    Returns
    -------
    dict of str -> str
        File name -> sha256 hex.

    Raises
    ------
    InputError
        If the file is missing or a line is malformed.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("the checksum file is missing", "restore it from git", file=path)
    sums = {}
    for number, line in enumerate(path.read_text(encoding="ascii").splitlines(), start=1):
        digest, sep, name = line.partition("  ")
        if not sep or len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest) or not name:
            raise InputError(f"{line!r} is not '<sha256 hex>  <name>'", "use sha256sum's format",
                             file=path, line=number)
        sums[name] = digest
    return sums


def verify(directory=None, stems=None, sums_path=SUMS_PATH):
    """Compare the sha256 of a folder's logs with ``data/SHA256SUMS``.

    Parameters
    ----------
    directory : str or pathlib.Path, optional
        The folder; ``data/raw`` by default.
    stems : sequence of str, optional
        Only check these logs' files (and do not complain about other files).
    sums_path : str or pathlib.Path
        The checksum file.

    Returns
    -------
    problems : list of str
        One sentence per file that differs, is missing, or (when `stems` is
        None) lies in the folder without being listed; empty if all match.
    """
    directory = paths.RAW_DIR if directory is None else Path(directory)
    sums = read_sums(sums_path)
    if stems is not None:
        stems = tuple(stems)
        sums = {name: d for name, d in sums.items() if any(name.startswith(s + ".") for s in stems)}
        if not sums:
            return [f"{', '.join(stems)}: no such log listed in {sums_path}"]
    problems = []
    for name, digest in sums.items():
        path = directory / name
        if not path.is_file():
            problems.append(f"{path}: missing (listed in {Path(sums_path).name})")
            continue
        got = file_sha256(path)
        if got != digest:
            problems.append(f"{path}: sha256 {got} differs from {Path(sums_path).name}'s {digest}")
    if stems is None and directory.is_dir():
        for path in sorted(directory.iterdir()):
            if path.is_file() and not path.name.startswith(".") and path.name not in sums:
                problems.append(f"{path}: not listed in {Path(sums_path).name}")
    return problems


def main(argv=None):
    """Command line: ``regenerate OUTDIR [STEM ...]`` or ``verify [DIR]``.

    Returns
    -------
    int
        Exit status: 0 on success, 1 if verification fails, 2 on bad input.
    """
    parser = argparse.ArgumentParser(prog="python -m gyrolab.experiments", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    regen = sub.add_parser("regenerate", help="write the raw logs from data/params into OUTDIR")
    regen.add_argument("outdir", type=Path)
    regen.add_argument("stems", nargs="*", metavar="STEM", help=f"some of {', '.join(EXPERIMENTS)} (default all)")
    check = sub.add_parser("verify", help="compare DIR's files with data/SHA256SUMS (default DIR: data/raw)")
    check.add_argument("directory", type=Path, nargs="?", default=None)
    args = parser.parse_args(argv)
    try:
        if args.command == "regenerate":
            for path in regenerate(args.outdir, args.stems or None):
                print(f"wrote {path}")
            return 0
        problems = verify(args.directory)
    except GyrolabError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    where = paths.RAW_DIR if args.directory is None else args.directory
    if problems:
        for line in problems:
            print(line, file=sys.stderr)
        print(f"verify: {len(problems)} problem(s) in {where}", file=sys.stderr)
        return 1
    print(f"verify: every file in {where} matches {SUMS_PATH.name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

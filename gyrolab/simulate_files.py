"""A simulated static IMU log written as a file, with its truth beside it (what ``gyrolab simulate`` does).

:func:`write_simulated_log` draws the rates with :func:`gyrolab.simulate.simulate_noise`
(IEEE Std 952 N, B, K per gyro axis; white noise and a bias random walk per
accelerometer axis), writes them as a text table, a Parquet file or a ROS bag,
and writes ``<stem>.truth.json`` with every parameter. Both files appear
together or not at all (:func:`gyrolab.outputs.atomic_file`), so a failure or
an interrupt leaves neither half-written.

Bad options raise :class:`gyrolab.characterize.OptionError`, which names the
parameter (``n_samples``), so that a caller can say it in its own words.
Neither file replaces one gyrolab did not write: an existing log only with
`force` (a bag never), an existing truth file only with `force` and only when
it is a truth file of gyrolab's.
"""

from __future__ import annotations

import errno
import json
import math
import os
from dataclasses import dataclass
from numbers import Integral
from pathlib import Path

import numpy as np

from . import __version__
from ._lazy import lazy_import
from ._memory import physical_memory
from .errors import GyrolabError
from .model import GyroSpec, rate_to_counts
from .outputs import NAME_MAX, atomic_file, json_document
from .simulate import AccelNoise, GyroNoise, simulate_noise
from .units import STANDARD_GRAVITY, convert_term

characterize = lazy_import("gyrolab.characterize")  # OptionError, only when an option is refused
io = lazy_import("gyrolab.io")  # the readers' suffixes and the bag writer
pa = lazy_import("pyarrow")
pacsv = lazy_import("pyarrow.csv")
pq = lazy_import("pyarrow.parquet")

__all__ = ["SimulatedFiles", "max_simulated_samples", "write_simulated_log"]

#: Units the gyro columns can be written in.
GYRO_UNITS = ("deg/s", "rad/s", "counts")
#: Storages of a ROS 2 bag folder.
STORAGES = ("sqlite3", "mcap")
#: Suffixes written as a ROS bag ("" is a ROS 2 bag folder).
BAG_SUFFIXES = (".bag", ".mcap", ".db3", "")

#: Peak memory of a simulated log per sample: time, 3 gyro and 3 accelerometer columns, the noise
#: generator's work arrays and the writer's copy (measured with /usr/bin/time -v: about 0.2 kB). [bytes]
BYTES_PER_SAMPLE = 256


@dataclass(frozen=True)
class SimulatedFiles:
    """What :func:`write_simulated_log` wrote.

    Attributes
    ----------
    log : Path
        The log, as the path was given.
    truth : Path
        Its truth file, ``<stem>.truth.json`` beside it.
    samples : int
        Samples per column.
    sample_rate : float
        [Hz]
    axes : tuple of str
        The gyro axes written, e.g. ``("x", "z")``.
    """

    log: Path
    truth: Path
    samples: int
    sample_rate: float
    axes: tuple


def max_simulated_samples():
    """How many samples a simulated log can hold in this machine's physical memory (:data:`BYTES_PER_SAMPLE`)."""
    return max(2, physical_memory() // BYTES_PER_SAMPLE)


def _refuse(parameter, template):
    raise characterize.OptionError(parameter, template)


def _positive(parameter, value, unit):
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        _refuse(parameter, f"{{@{parameter}}} must be a positive finite number [{unit}], got {value!r}")
    return v


def truth_path(out):
    """Where the truth file of the log `out` goes: ``<stem>.truth.json`` beside it (a folder: ``<name>.truth.json``)."""
    out = Path(out)
    return out.with_name(out.name.rsplit(".", 1)[0] + ".truth.json") if out.suffix else out.with_name(
        out.name + ".truth.json")


def write_simulated_log(out, *, sample_rate=100.0, n_samples=None, duration=None, angle_random_walk=0.6,
                        bias_instability=20.0, rate_random_walk=50.0, bias=0.0, axes="xyz", units="deg/s",
                        sensitivity=131.0, accel_noise_density=None, accel_random_walk=0.0, no_time=False,
                        storage="sqlite3", seed=0, force=False):
    """Write a seeded static IMU log with known noise terms, and its truth file.

    The gyro rate of each axis is ``bias + simulate_noise(...)``, drawn for x, y
    and z in that order from ``numpy.random.default_rng(seed)`` (also for the axes
    not written: the same seed gives the same x whatever `axes`), then the
    accelerometer's x, y, z (gravity along z).

    Parameters
    ----------
    out : str or Path
        The log to write: ``.csv``, ``.tsv``, ``.txt``, ``.dat`` (a table with a
        header that states units), ``.parquet``, ``.bag`` (ROS 1), ``.mcap``,
        ``.db3``, or a ROS 2 bag folder (no suffix). Its folder must exist.
    sample_rate : float, default 100
        [Hz]
    n_samples, duration : int or float, optional
        The length, in samples or in seconds (one of them; default 3600 s).
    angle_random_walk, bias_instability, rate_random_walk : float
        N [deg/sqrt(h)], B [deg/h], K [deg/h/sqrt(h)] (datasheet units), default 0.6, 20, 50.
    bias : float or sequence of 3 floats, default 0
        Constant bias, one for every axis or per axis x, y, z (also as text:
        one number, or three separated by commas). [deg/s]
    axes : str, default "xyz"
        The gyro axes written, letters from x, y, z without repeats.
    units : {"deg/s", "rad/s", "counts"}
        Unit of the gyro columns; counts are rounded and saturated to int16 with `sensitivity`.
    sensitivity : float, default 131
        Scale factor for counts. [LSB/(deg/s)]
    accel_noise_density : float, optional
        Also write an accelerometer with this white noise. [m/s^2/sqrt(Hz)]
    accel_random_walk : float, default 0
        The accelerometer's bias random walk. [m/s^3/sqrt(Hz)]
    no_time : bool, default False
        Write no time column (a table only).
    storage : {"sqlite3", "mcap"}
        Storage of a ROS 2 bag folder.
    seed : int, default 0
        Seed of the generator, >= 0.
    force : bool, default False
        Replace an existing table and its truth file (a bag is never
        replaced, nor a file of the truth file's name that gyrolab did not write).

    Returns
    -------
    SimulatedFiles

    Raises
    ------
    gyrolab.characterize.OptionError
        For a bad option, naming the parameter.
    GyrolabError
        For an output that cannot be written (nothing is written then).
    """
    out = Path(out)
    suffix = out.suffix.lower()
    bag = suffix in BAG_SUFFIXES
    if not bag and suffix not in io.TEXT_SUFFIXES | {".parquet"}:
        raise GyrolabError(
            f"{out}: simulate writes .csv, .tsv, .txt, .dat, .parquet, .bag (ROS 1), .mcap, .db3 or a ROS 2 "
            f"bag folder (no suffix), not {suffix!r}"
        )
    truth_file = truth_path(out)
    for name, what in ((out.name, "the name"), (truth_file.name, "the name of its truth file, <stem>.truth.json,")):
        size = len(name.encode("utf-8", "surrogateescape"))
        if size > NAME_MAX:
            raise GyrolabError(f"{out}: {what} is {size} bytes, more than the {NAME_MAX} a file name may have; "
                               "choose a shorter name")
    if os.path.lexists(out) and (bag or not force):
        _refuse("force", f"{out}: exists; " + ("remove it first (bags are not replaced)" if bag
                                               else "pass {@force} to replace it"))
    if os.path.lexists(truth_file):
        if not force:
            _refuse("force", f"{truth_file}: exists (the truth file of {out.name}); pass {{@force}} to replace it")
        if not _is_truth_file(truth_file):
            raise GyrolabError(f"{truth_file}: exists and is not a truth file gyrolab wrote; gyrolab replaces only "
                               "its own: move it away or choose another name for the log")
    if units not in GYRO_UNITS:
        _refuse("units", f"unknown {{@units}} {units!r}; choose one of {', '.join(map(repr, GYRO_UNITS))}")
    if storage not in STORAGES:
        _refuse("storage", f"unknown {{@storage}} {storage!r}; choose one of {', '.join(map(repr, STORAGES))}")
    if bag and (units != "deg/s" or no_time):
        _refuse("units", f"{out}: a ROS bag carries sensor_msgs/Imu (rad/s, with time stamps); leave out "
                         "{@units} and {@no_time}")
    rate = _positive("sample_rate", sample_rate, "Hz")
    dt = 1.0 / rate
    if n_samples is not None and duration is not None:
        _refuse("n_samples", "give {@n_samples} or {@duration}, not both")
    if n_samples is not None:
        if isinstance(n_samples, bool) or not isinstance(n_samples, Integral):
            _refuse("n_samples", f"{{@n_samples}} must be a whole number, got {n_samples!r}")
        n = int(n_samples)
    else:
        length = _positive("duration", 3600.0 if duration is None else duration, "s")
        if not math.isfinite(length * rate):
            _refuse("duration", f"{{@duration}} {length:g} s at {{@sample_rate}} {rate:g} Hz is more samples than "
                                "can be counted; ask for a shorter log")
        n = int(round(length * rate))
    if n < 2:
        _refuse("n_samples", f"the log would have {n} samples; ask for a longer {{@duration}} or more {{@n_samples}}")
    limit = max_simulated_samples()
    if n > limit:
        _refuse("n_samples", f"the log would have {n} samples, more than fit in this machine's memory (at most "
                             f"about {limit} at {BYTES_PER_SAMPLE} bytes each); ask for a shorter {{@duration}} or "
                             "fewer {@n_samples}")
    if isinstance(seed, bool) or not isinstance(seed, Integral) or seed < 0:
        _refuse("seed", f"{{@seed}} must be a whole number >= 0, got {seed}")
    if not out.parent.is_dir():
        raise GyrolabError(f"{out.parent}: the folder for {out.name} does not exist; create it first")
    letters = [a for a in str(axes).lower() if a in "xyz"]
    if not letters or len(set(letters)) != len(letters) or len(letters) != len(str(axes)):
        _refuse("axes", f"{{@axes}} must be letters from x, y, z without repeats, got {axes!r}")
    given = bias
    if isinstance(bias, str):  # "0.1" or "0.1,0,-0.2", as a command line gives it
        bias = bias.split(",") if "," in bias else bias
    biases = [bias] * 3 if np.ndim(bias) == 0 else list(bias)
    try:
        biases = [float(b) for b in biases]
    except (TypeError, ValueError):
        biases = []
    if len(biases) != 3 or not all(math.isfinite(b) for b in biases):
        _refuse("bias", f"{{@bias}} takes one or three finite numbers (x, y, z) [deg/s], got {given!r}")
    noise = GyroNoise.from_datasheet(angle_random_walk=angle_random_walk, bias_instability=bias_instability,
                                     rate_random_walk=rate_random_walk)
    spec = GyroSpec(name="simulated", sensitivity=_positive("sensitivity", sensitivity, "LSB/(deg/s)"))
    accel = None
    if accel_noise_density is not None:
        nd = _positive("accel_noise_density", accel_noise_density, "m/s^2/sqrt(Hz)")
        rw = accel_random_walk
        if not (math.isfinite(rw) and rw >= 0):
            _refuse("accel_random_walk", f"{{@accel_random_walk}} must be >= 0 [m/s^3/sqrt(Hz)], got {rw}")
        accel = AccelNoise(velocity_random_walk=nd, acceleration_random_walk=rw)
        accel_truth = {"noise_density_m_per_s2_per_sqrt_hz": nd, "random_walk_m_per_s3_per_sqrt_hz": rw,
                       "gravity_along": "z"}

    columns = _columns(n, dt, noise, accel, biases, letters, units, spec, no_time, np.random.default_rng(seed))
    truth = {
        "generator": f"gyrolab simulate ({__version__})",
        "seed": seed,
        "samples": n,
        "sample_rate_hz": rate,
        "gyro_units": units,
        "gyro_sensitivity_lsb_per_dps": spec.sensitivity if units == "counts" else None,
        "axes": letters,
        "bias_deg_per_s": dict(zip("xyz", biases)),
        "angle_random_walk": {"deg_per_sqrt_h": angle_random_walk,
                              "rad_per_s_per_sqrt_hz": _si("N", noise.angle_random_walk)},
        "bias_instability": {"deg_per_h": bias_instability, "rad_per_s": _si("B", noise.bias_instability)},
        "rate_random_walk": {"deg_per_h_per_sqrt_h": rate_random_walk,
                             "rad_per_s2_per_sqrt_hz": _si("K", noise.rate_random_walk)},
        "accelerometer": None if accel is None else accel_truth,
        "model": "IEEE Std 952-1997 Annex C: white rate noise (N), flicker (B), random-walk rate (K); "
                 "gyrolab.simulate.simulate_noise, one call per axis x, y, z in that order",
    }
    _write_together(out, truth_file, columns, truth, bag=bag, suffix=suffix, storage=storage,
                    with_accel=accel is not None)
    return SimulatedFiles(log=out, truth=truth_file, samples=n, sample_rate=rate, axes=tuple(letters))


def _is_truth_file(path):
    """Whether `path` is a regular file holding a truth file of ``gyrolab simulate`` (its "generator" says so)."""
    doc = json_document(path)
    return doc is not None and str(doc.get("generator", "")).startswith("gyrolab simulate")


def _si(symbol, value):
    return convert_term(symbol, value, "si")[0]


def _columns(n, dt, noise, accel, biases, axes, units, spec, no_time, rng):
    """The log's columns by header name, drawn in the documented order."""
    columns = {}
    if not no_time:
        columns["t [s]"] = np.arange(n, dtype=np.float64) * dt
    for axis in "xyz":
        x = biases["xyz".index(axis)] + simulate_noise(n, dt, noise, rng)  # drawn for all axes: same seed, same x
        if axis not in axes:
            continue
        if units == "rad/s":
            x = np.radians(x)
        elif units == "counts":
            x = rate_to_counts(x, spec)
        columns[f"g{axis} [{units}]"] = x
    if accel is not None:
        for axis, g0 in zip("xyz", (0.0, 0.0, STANDARD_GRAVITY)):
            columns[f"a{axis} [m/s^2]"] = g0 + simulate_noise(n, dt, accel, rng)
    return columns


def _write_together(out, truth_file, columns, truth, *, bag, suffix, storage, with_accel):
    """Write the log and its truth file, both or neither (:func:`gyrolab.outputs.atomic_file`)."""
    try:
        with atomic_file(out, truth_file) as (stage, truth_stage):
            if bag:
                n = len(next(iter(columns.values())))
                gyro = np.column_stack([columns.get(f"g{a} [deg/s]", np.zeros(n)) for a in "xyz"])
                accel = np.column_stack([columns[f"a{a} [m/s^2]"] for a in "xyz"]) if with_accel else None
                io.write_imu_bag(stage, columns["t [s]"], gyro, accel, storage=storage)
            elif suffix == ".parquet":
                pq.write_table(pa.table(columns), stage)
            else:
                pacsv.write_csv(pa.table(columns), stage, write_options=pacsv.WriteOptions(
                    delimiter="\t" if suffix == ".tsv" else ",", quoting_style="needed"))
            truth_stage.write_text(json.dumps(truth, indent=2) + "\n", encoding="utf-8")
    except OSError as exc:
        reason = "no space left on the device" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
        raise GyrolabError(f"{out}: cannot write the simulated log ({reason}); nothing was written") from None

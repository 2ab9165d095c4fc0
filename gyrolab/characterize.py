"""Characterise the noise of an IMU log: the library behind ``gyrolab characterize``.

:func:`characterize` takes an :class:`gyrolab.io.ImuLog` and returns a typed
:class:`Characterization`: per sensor and axis the Allan deviation
(:class:`gyrolab.allan.AllanResult`), the noise-term fit of eq. 14
(:class:`gyrolab.allan.NoiseFit`), the slope read-offs, the Allan minimum
(:func:`gyrolab.tuning.allan_minimum`), the paper's filter settings
(:func:`gyrolab.tuning.qr_from_fit`) and the Kalibr values; plus the log's
timing, the gap and spike handling, and notes. :func:`write_outputs` writes
``characterization.json`` (from :meth:`Characterization.to_dict`),
``allan.csv``, ``allan.png`` and ``kalibr_imu.yaml``.

What differs between a gyro and an accelerometer (names, units, which values
go to Kalibr, whether the filter is tuned) is data: one :class:`SensorKind` per
sensor (:data:`GYRO`, :data:`ACCEL`), not branches.

Options are checked here, once; a bad one raises :class:`OptionError`, which
names the parameter so that a caller (the command line) can say it in its own
words (its flag).
"""

from __future__ import annotations

import json
import math
import os
import re
import warnings
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from numbers import Integral
from pathlib import Path

import numpy as np
import pandas as pd

from . import __version__
from . import components, gmm
from .allan import allan_deviation, fit_noise_terms, read_off_terms
from .errors import GyrolabError, InputError
from .io import ImuLog, detect_format, iter_imu_chunks, read_imu_log
from .io.chunks import CHUNK_SAMPLES, ROS_FORMATS, estimated_samples
from ._lazy import lazy_import
from ._memory import available_memory
from .kalibr import KALIBR_KEYS, kalibr_values, kalibr_yaml_text, rrw_long_tau_readoff
from .outputs import OutputFolder, check_output_folder
from .lines import Spectrum, segment_length
from .streaming import AllanSpool, TimingAccumulator, streaming_moments, streaming_outliers
from .timing import GAP_POLICIES, OUTLIER_POLICIES, OUTLIER_THRESHOLD, find_outliers, replace_outliers, uniform_timing
from .tuning import MIN_CLUSTERS_AT_MINIMUM, allan_minimum, qr_from_fit
from .units import ACCEL_NAMES, ACCEL_RATE_UNIT, DEFAULT_TERMS, NAMES, STANDARD_GRAVITY, convert_term

# matplotlib only when a plot is asked for: importing it costs about a second, which plot=False (the
# command line's --no-plot, the tests, a fleet without plots) does not pay.
mpl_figure = lazy_import("matplotlib.figure")
plotting = lazy_import("gyrolab.plotting")

__all__ = [
    "ACCEL",
    "DEFAULT_TERMS",
    "FIT_METHODS",
    "GYRO",
    "MIN_SAMPLES",
    "LogInputError",
    "NamesParameters",
    "OUTPUT_FILES",
    "AxisCharacterization",
    "CURVE_UNITS",
    "Characterization",
    "CurveFit",
    "DeadAxis",
    "GapHandling",
    "LogSummary",
    "OptionError",
    "Outliers",
    "SensorKind",
    "Settings",
    "IN_MEMORY_BYTES_PER_SAMPLE",
    "KALIBR_KINDS",
    "MEMORY_FRACTION",
    "allan_figure",
    "atomic_write_text",
    "available_memory",
    "characterize",
    "characterize_path",
    "check_options",
    "check_outputs",
    "curve_figure",
    "fit_curve",
    "memory_plan",
    "read_curve",
    "write_curve_outputs",
    "write_outputs",
]

#: The component kinds Kalibr's imu.yaml holds: its noise density is the white level N (a low-pass's
#: included, :attr:`gyrolab.allan.NoiseFit.angle_random_walk`), its random walk K; the file's header says
#: that the bias instability B is not written. Any other fitted component is named in a NOTE as left out.
KALIBR_KINDS = ("N", "LP", "K", "B")
#: Fewest samples :func:`characterize` accepts (an Allan curve needs a few decades of tau).
MIN_SAMPLES = 100
#: Files :func:`write_outputs` writes.
OUTPUT_FILES = ("characterization.json", "allan.csv", "allan.png", "kalibr_imu.yaml")
#: Noise-term fits (see :func:`gyrolab.allan.fit_noise_terms`) with the sentence the JSON states for each.
FIT_METHODS = {
    "gmm": (
        "efficient generalized method of moments on the overlapping Allan variances (gyrolab.gmm; Hansen "
        "1982, Guerrier et al. JASA 2013): the model's Allan variances (IEEE Std 952 terms Q, N, B, K, R, "
        "first-order Gauss-Markov terms, white noise through a low-pass) fitted with the inverse of their "
        "exact covariance computed for the fitted model, iterated; model chosen by the lowest J + 4.6 x "
        "parameters; uncertainty 1 sigma from the efficient covariance, widened by the spread of the close "
        "candidates (their selection weights) and inflated by J/dof when the J test rejects the model at 1 %; "
        "a term not seen, or below 2 sigma, gets a one-sided 95 % upper limit"
    ),
    "nnls": (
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
# the sensors


@dataclass(frozen=True)
class SensorKind:
    """What :func:`characterize` needs to know about one kind of sensor.

    Attributes
    ----------
    key : str
        Short name: the ``sensor`` column of allan.csv, the first half of the
        keys of :attr:`Characterization.axes`.
    section : str
        Its section in characterization.json.
    rate_unit : str
        Unit of its samples, and of its Allan deviation.
    names : dict of str to str
        IEEE Std 952 symbol -> the term's name in the JSON.
    system : str
        Unit system of the values reported (JSON ``value``, the table, the
        plot's labels), see :func:`gyrolab.units.convert_term`.
    systems : tuple of str
        Unit systems each term is also written in, in the JSON.
    kalibr_keys : (str, str)
        Kalibr's keys for its noise density N and random walk K.
    labels : dict of str to str
        Symbol -> short label of the terminal table's columns.
    axis_prefix : str
        Prefix of an axis name in the table (``gx``).
    required : bool
        At least one axis must be live (True: every axis constant is an
        error); dead (constant) axes are reported and skipped either way.
    tunes_filter : bool
        Whether the paper's Kalman filter (a rate in deg/s) is tuned from its terms.
    """

    key: str
    section: str
    rate_unit: str
    names: dict
    system: str
    systems: tuple
    kalibr_keys: tuple
    labels: dict
    axis_prefix: str
    required: bool
    tunes_filter: bool

    def term_unit(self, symbol):
        """The unit a term of this sensor is reported in (its :attr:`system`)."""
        return convert_term(symbol, 0.0, self.system, self.rate_unit)[1]

    def in_system(self, symbol, value, system=None):
        """`value` (base units, None passes) in `system` (default :attr:`system`): (value, unit)."""
        system = system or self.system
        converted, unit = convert_term(symbol, 0.0 if value is None else value, system, self.rate_unit)
        return (None if value is None else converted), unit

    def component_labels(self, fit):
        """Each component of a fit of this sensor and its label in :attr:`system` (:func:`gyrolab.components.label`).

        Returns
        -------
        dict of str -> (gyrolab.gmm.Component, str)
            Keyed as :meth:`gyrolab.allan.NoiseFit.components` ("N", "GM1", "LP", ...).
        """
        return {key: (comp, components.label(key, comp, self.system, self.rate_unit))
                for key, (comp, _) in fit.components(fit.tau).items()}


#: A gyro: rate in deg/s, terms reported in datasheet units (and SI and base), tunes the filter.
GYRO = SensorKind(
    key="gyro",
    section="gyro",
    rate_unit="deg/s",
    names=NAMES,
    system="datasheet",
    systems=("datasheet", "si", "base"),
    kalibr_keys=("gyroscope_noise_density", "gyroscope_random_walk"),
    labels={"N": "ARW N", "B": "BI B", "K": "RRW K"},
    axis_prefix="g",
    required=True,
    tunes_filter=True,
)
#: An accelerometer: specific force in m/s^2, terms in SI; a constant axis is skipped.
ACCEL = SensorKind(
    key="accel",
    section="accelerometer",
    rate_unit=ACCEL_RATE_UNIT,
    names=ACCEL_NAMES,
    system="si",
    systems=(),
    kalibr_keys=("accelerometer_noise_density", "accelerometer_random_walk"),
    labels={"N": "VRW", "B": "BI", "K": "RW"},
    axis_prefix="a",
    required=False,
    tunes_filter=False,
)


# ---------------------------------------------------------------------------
# options


# A parameter is named in a message as "{@name}", or "{@name=value}" with the
# value to give it; :func:`_render` writes it as a keyword (gaps='split'), or
# with a caller's own names (the command line's "--gaps split").
_PARAMETER = re.compile(r"\{@([A-Za-z_][A-Za-z_0-9]*(?:\[[0-9]\])?)(?:=([^{}]*))?\}")


def _render(template, names=None):
    def sub(match):
        name, value = match.group(1), match.group(2)
        if names and name in names:
            return names[name] if value is None else f"{names[name]} {value}"
        return name if value is None else f"{name}={value!r}"

    return _PARAMETER.sub(sub, template)


class NamesParameters:
    """Mixin of the errors whose message names parameters of :func:`characterize`.

    ``str(error)`` names them as the library's keywords; :meth:`named` says the
    same with a caller's own names for them (e.g. the command line's flags).
    """

    def named(self, names):
        """The message with `names` (parameter -> name, e.g. ``{"gaps": "--gaps"}``) for the parameters."""
        raise NotImplementedError


class OptionError(NamesParameters, GyrolabError):
    """A bad option of :func:`characterize`.

    Attributes
    ----------
    parameter : str
        The parameter, e.g. ``"per_decade"`` (``"fit_tau_range[0]"`` for one
        end of a range).
    """

    def __init__(self, parameter, template):
        self.parameter = parameter
        self.template = template
        super().__init__(_render(template))

    def named(self, names):
        return _render(self.template, names)


class LogInputError(NamesParameters, InputError):
    """An :class:`gyrolab.errors.InputError` of the log whose hint names parameters (gaps refused, ...)."""

    def __init__(self, what, hint=None, *, file=None, line=None, column=None):
        self.templates = (what, hint)
        super().__init__(_render(what), None if hint is None else _render(hint), file=file, line=line,
                         column=column)

    def named(self, names):
        what, hint = (None if t is None else _render(t, names) for t in self.templates)
        return str(InputError(what, hint, file=self.file, line=self.line, column=self.column))


@dataclass(frozen=True)
class Settings:
    """The checked options of one :func:`characterize` run (see its parameters)."""

    gaps: str = "refuse"
    outliers: str = "keep"
    outlier_threshold: float = OUTLIER_THRESHOLD
    per_decade: int = 10
    confidence: float = 0.683
    method: str = "gmm"
    terms: tuple = DEFAULT_TERMS
    fit_tau_range: tuple | None = None


def _one_of(parameter, value, allowed, what):
    if value not in allowed:
        raise OptionError(parameter, f"unknown {what} {{@{parameter}}} {value!r}; choose one of "
                                     f"{', '.join(repr(a) for a in allowed)}")
    return value


def _positive(parameter, value, unit):
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise OptionError(parameter, f"{{@{parameter}}} must be a positive finite number [{unit}], got {value!r}")
    return v


def _settings(gaps, outliers, outlier_threshold, per_decade, confidence, method, terms, fit_tau_range):
    """Check every option once; raises OptionError naming the parameter."""
    _one_of("gaps", gaps, GAP_POLICIES, "gap policy")
    _one_of("outliers", outliers, OUTLIER_POLICIES, "outlier policy")
    threshold = OUTLIER_THRESHOLD if outlier_threshold is None else _positive(
        "outlier_threshold", outlier_threshold, "robust standard deviations")
    if isinstance(per_decade, bool) or not isinstance(per_decade, Integral) or per_decade < 1:
        raise OptionError("per_decade", f"{{@per_decade}} must be a whole number >= 1, got {per_decade!r}")
    try:
        conf = float(confidence)
    except (TypeError, ValueError):
        conf = math.nan
    if not 0.0 < conf < 1.0:
        raise OptionError("confidence", f"{{@confidence}} must be in (0, 1), e.g. 0.683 or 0.95, got {confidence!r}")
    _one_of("method", method, tuple(FIT_METHODS), "fit method")
    terms = tuple(terms)
    if not terms:
        raise OptionError("terms", "{@terms} is empty; give at least one noise term, e.g. N")
    for t in terms:
        _one_of("terms", t, tuple(NAMES), "noise term in")
    tau_range = None
    if fit_tau_range is not None:
        try:
            lo, hi = fit_tau_range
        except (TypeError, ValueError):
            raise OptionError("fit_tau_range", f"{{@fit_tau_range}} must be a pair (low, high) [s], "
                                               f"either None, got {fit_tau_range!r}") from None
        lo = None if lo is None else _positive("fit_tau_range[0]", lo, "s")
        hi = None if hi is None else _positive("fit_tau_range[1]", hi, "s")
        if lo is not None and hi is not None and lo >= hi:
            raise OptionError("fit_tau_range",
                              f"{{@fit_tau_range[0]}} ({lo:g} s) must be below {{@fit_tau_range[1]}} ({hi:g} s)")
        tau_range = None if lo is None and hi is None else (lo, hi)
    return Settings(gaps=gaps, outliers=outliers, outlier_threshold=threshold, per_decade=int(per_decade),
                    confidence=conf, method=method, terms=terms, fit_tau_range=tau_range)


def check_options(*, gaps="refuse", outliers="keep", outlier_threshold=None, per_decade=10, confidence=0.683,
                  method="gmm", terms=DEFAULT_TERMS, fit_tau_range=None):
    """Check :func:`characterize`'s options without a log (the same checks, the same errors).

    For a caller that runs many logs with one set of options (:mod:`gyrolab.fleet`): a bad option is
    said once, before any log is read.

    Returns
    -------
    Settings

    Raises
    ------
    OptionError
        As :func:`characterize` would.
    """
    return _settings(gaps, outliers, outlier_threshold, per_decade, confidence, method, terms, fit_tau_range)


# ---------------------------------------------------------------------------
# the typed result


@dataclass(frozen=True, eq=False)
class LogSummary:
    """The log as read: where from, which format, its whole timing.

    Attributes
    ----------
    path : Path
    sha256 : str
        Of the file (or of the bag's files, see `files`).
    files : dict
        File name -> SHA-256 of every file the log was read from.
    format : str
    topic : str or None
        ROS topic, for bags.
    inferred : dict
        What the reader inferred (columns, units, notes).
    timing : gyrolab.timing.TimingReport
        Of the whole log, before the gap policy.
    """

    path: Path
    sha256: str
    files: dict
    format: str
    topic: str | None
    inferred: dict
    timing: object

    @property
    def name(self):
        """The log's file name."""
        return self.path.name


@dataclass(frozen=True)
class GapHandling:
    """What the gap policy did (see :func:`characterize`'s `gaps`).

    Attributes
    ----------
    policy : str
    action : str
        A sentence saying what was done.
    segment : (int, int) or None
        ``(start, stop)`` sample indices of the segment analysed, with "split".
    """

    policy: str
    action: str
    segment: tuple | None = None

    def to_dict(self):
        """JSON-ready."""
        out = {"policy": self.policy, "action": self.action}
        if self.segment is not None:
            start, stop = self.segment
            out["segment"] = {"start": start, "stop": stop, "samples": stop - start}
        return out


@dataclass(frozen=True, eq=False)
class Outliers:
    """Single-sample spikes found on one axis (:func:`gyrolab.timing.find_outliers`).

    Attributes
    ----------
    count : int
    robust_sigma : float
        1.4826 MAD of the first difference. [rate unit]
    index : ndarray of int
        0-based samples of the log as read.
    time : ndarray
        Their times. [s]
    replaced : bool
        Whether they were replaced by the median of their neighbours.
    """

    count: int
    robust_sigma: float
    index: np.ndarray
    time: np.ndarray
    replaced: bool

    def to_dict(self, max_listed=100):
        """JSON-ready, listing at most `max_listed` spikes."""
        out = {
            "count": self.count,
            "robust_sigma_of_first_difference": self.robust_sigma,
            "indices": self.index[:max_listed].tolist(),
            "times_s": [float(v) for v in self.time[:max_listed]],
            "listed_note": "all" if self.count <= max_listed else f"the first {max_listed} of {self.count}",
            "replaced": self.replaced,
        }
        if self.replaced:
            out["replacement"] = "median of the nearest good neighbours (i-2, i-1, i+1, i+2)"
        return out


@dataclass(frozen=True, eq=False)
class AxisCharacterization:
    """One axis of one sensor, characterised.

    Attributes
    ----------
    sensor : SensorKind
    axis : str
    mean, std : float
        Of the samples analysed. [sensor.rate_unit]
    allan : gyrolab.allan.AllanResult
    fit : gyrolab.allan.NoiseFit
        Terms in base units of `sensor.rate_unit`.
    read_off : dict of str to gyrolab.allan.ReadOff
    minimum : gyrolab.tuning.AllanMinimum
    tuning : gyrolab.tuning.FitTuning or None
        The paper's filter settings (sensors that tune it; None when the fit
        gives none, see `tuning_note`).
    tuning_note : str or None
        Why there is no tuning.
    kalibr_noise_density, kalibr_random_walk : float
        N and K in Kalibr's units (SI, see :data:`gyrolab.kalibr.KALIBR_KEYS`).
    random_walk_source : str
        ``"fit"``, or what was written instead where the fit sees no random
        walk (its upper limit, or a long-tau read-off).
    """

    sensor: SensorKind
    axis: str
    mean: float
    std: float
    allan: object
    fit: object
    read_off: dict
    minimum: object
    tuning: object
    tuning_note: str | None
    kalibr_noise_density: float
    kalibr_random_walk: float
    random_walk_source: str

    @property
    def label(self):
        """``"gyro x"``."""
        return f"{self.sensor.key} {self.axis}"

    def term(self, symbol):
        """A fitted term in the sensor's reporting system: (value, uncertainty, unit), None if not fitted.

        Non-finite values come back as None.
        """
        term = self.fit.terms.get(symbol)
        if term is None:
            return None
        entry = _term_values(self.sensor, symbol, term, self.sensor.system)
        return entry["value"], entry["uncertainty"], entry["unit"]

    def term_upper_limit(self, symbol):
        """The one-sided 95 % upper limit of a term not seen, in the sensor's reporting system, else None."""
        term = self.fit.terms.get(symbol)
        if term is None:
            return None
        return _term_values(self.sensor, symbol, term, self.sensor.system)["upper_limit"]

    def to_dict(self, settings):
        """The axis's entry in characterization.json."""
        kind, fit, res = self.sensor, self.fit, self.allan
        entry = {
            "mean": self.mean,
            "std": self.std,
            "unit": kind.rate_unit,
            "fit": _fit_dict(fit, settings.method, kind),
            "allan_minimum": self._minimum_dict(),
        }
        entry["terms"] = _term_entries(fit, settings.method, kind)
        read_off = {}
        for sym, r in self.read_off.items():
            if r.value is None:
                read_off[kind.names[sym]] = {"value": None, "reason": r.reason}
            else:
                v, unit = kind.in_system(sym, r.value)
                read_off[kind.names[sym]] = {"value": v, "unit": unit, "taus_s": [float(t) for t in r.taus]}
        read_off["method"] = (
            "classic slope read-offs (IEEE Std 952 Annex C): N at tau = 1 s on the -1/2 slope line, "
            "K at tau = 3 s on the +1/2 line, B = min(sigma over the flat part)/0.664; read-offs, not bounds "
            "(the minimum of a noisy floor often falls below B), a cross-check of the fit"
        )
        entry["read_off"] = read_off
        if kind.tunes_filter:
            entry["kalman"] = self._tuning_dict()
        nd_key, rw_key = kind.kalibr_keys
        entry["kalibr"] = {
            "noise_density": self.kalibr_noise_density,
            "random_walk": self.kalibr_random_walk,
            "noise_density_unit": KALIBR_KEYS[nd_key],
            "random_walk_unit": KALIBR_KEYS[rw_key],
            "random_walk_source": self.random_walk_source,
            "random_walk_is_upper_limit": self.random_walk_source.startswith("upper limit"),
        }
        return entry

    def _minimum_dict(self):
        mn = self.minimum
        value, unit = self.sensor.in_system("B", mn.bias_instability)
        return {
            "tau_s": mn.tau,
            "deviation": mn.deviation,
            "deviation_ci": [mn.ci_low, mn.ci_high],
            "bias_instability": {
                "value": value,
                "unit": unit,
                "method": "read-off min over tau of sigma(tau) / sqrt(2 ln 2 / pi) = min / 0.664 (the datasheet "
                          "convention; not a bound: other terms adding at that tau push it above B, the "
                          "minimum of a noisy floor pulls it below), over the taus "
                          f"with at least {MIN_CLUSTERS_AT_MINIMUM} non-overlapping clusters (tau <= "
                          f"{mn.tau_searched:.6g} s)",
            },
            "clusters_at_minimum": mn.clusters,
        }

    def _tuning_dict(self):
        entry = {
            "description": (
                "q, r of the paper's scalar Kalman filter (eqs. 7-12) from the fitted terms by "
                "gyrolab.tuning.qr_from_fit: r = N^2/dt (N the low-frequency white level, a modelled "
                "low-pass included); q = K^2 dt plus the increment variance sigma^2 (1 - exp(-2 dt/T_c)) of "
                "each fitted Gauss-Markov term plus a Gauss-Markov stand-in for B with T_c = tau*/1.89, "
                "tau* = sqrt(3) N/K the minimum of the fitted white and random-walk parts "
                "(gyrolab.tuning.flicker_correlation_time)"
            ),
        }
        if self.tuning is None:
            entry.update(q=None, r=None, correlation_time_s=None, note=self.tuning_note)
        else:
            t = self.tuning
            entry.update(q=t.q, r=t.r, q_unit="(deg/s)^2 per step", r_unit="(deg/s)^2",
                         correlation_time_s=t.correlation_time, note=t.source)
        return entry


@dataclass(frozen=True)
class DeadAxis:
    """An axis whose every sample is the same value: a dead sensor or an empty column, not analysed.

    Attributes
    ----------
    sensor : SensorKind
    axis : str
    value : float
        The value of every sample. [rate unit]
    """

    sensor: SensorKind
    axis: str
    value: float

    def to_dict(self):
        """JSON-ready."""
        return {"dead": True, "constant_value": self.value, "unit": self.sensor.rate_unit,
                "reason": "every sample has this value: no noise to analyse (a dead sensor or an empty column?)"}


def _term_values(kind, sym, term, system):
    """One unit block of a term's JSON entry: value, 1-sigma uncertainty, upper limit (one-sided 95 %), unit."""
    value, unit = kind.in_system(sym, term.value, system)
    unc, _ = kind.in_system(sym, term.uncertainty, system)
    limit, _ = kind.in_system(sym, term.upper_limit, system)
    return {"value": _finite_or_none(value), "uncertainty": _finite_or_none(unc),
            "upper_limit": _finite_or_none(limit), "unit": unit}


def _term_entries(fit, method, kind):
    """The ``terms`` block of a fit's JSON: per term its value in the reporting system and in `kind.systems`."""
    terms = {}
    for sym, term in fit.terms.items():
        e = {"symbol": term.symbol, "defined": bool(term.defined), "note": term.note or None}
        for system in kind.systems:
            e[system] = _term_values(kind, sym, term, system)
        e.update(_term_values(kind, sym, term, kind.system))
        e["method"] = FIT_METHODS[method]
        terms[kind.names[sym]] = e
    return terms


def _fit_dict(fit, method, kind):
    """The ``fit`` block of a fit's JSON: method, points, J or chi2, and for "gmm" the model selected and why."""
    out = {
        "method": method,
        "terms": list(fit.terms),
        "tau_range_s": [float(fit.tau[0]), float(fit.tau[-1])],
        "points": int(fit.tau.size),
        "chi2": _finite_or_none(fit.chi2),
        "dof": int(fit.dof),
    }
    out["excluded"] = [{"tau_min_s": row["tau_min"], "tau_max_s": row["tau_max"], "why": row["why"]}
                       for row in fit.excluded]
    if method != "gmm":
        out["chi2_meaning"] = ("sum of squared residuals in units of each point's standard error "
                               "(neighbouring points' correlation ignored)")
        return out
    out["chi2_meaning"] = "Hansen's J: the GMM objective (G1) at the fit, chi-square with dof degrees of freedom"
    b_factor = kind.in_system("B", 1.0)  # Gauss-Markov sigma is a rate, reported in B's unit
    out.update({
        "model": fit.model,
        "selection": gmm.SELECTION,
        "candidates": [
            {"model": c.name, "J": _finite_or_none(c.J), "dof": int(c.dof), "p_value": _finite_or_none(c.p_value),
             "criterion": _finite_or_none(c.criterion), "own_weights": bool(c.own_weights),
             "weight": _finite_or_none(c.weight)}
            for c in fit.candidates
        ],
        "rolloff": {
            "handling": ("modelled" if fit.lowpass is not None else
                         "excluded" if fit.rolloff and fit.rolloff.startswith("excluded") else "not needed"),
            "detail": fit.rolloff,
            "tau_min_s": _finite_or_none(fit.tau_min),
            "lowpass": None if fit.lowpass is None else {
                "time_constant_s": _finite_or_none(fit.lowpass["time_constant"]),
                "time_constant_uncertainty_s": _finite_or_none(fit.lowpass["time_constant_uncertainty"]),
                "white_after_filter": _finite_or_none(kind.in_system("N", fit.lowpass["white_after_filter"])[0]),
                "white_after_filter_unit": kind.term_unit("N"),
            },
        },
        "j_test_p_value": _finite_or_none(fit.p_value),
        "model_error": _finite_or_none(fit.gmm.model_error),
        "model_error_meaning": ("relative model error added to each Allan variance's sigma (G6 of gyrolab.gmm) when "
                                "every candidate was rejected by far (J test p < 1e-6): the floor that brings J/dof "
                                "to 1; 0 when the selected model describes the curve"),
        "inflation": _finite_or_none(fit.inflation),
        "inflation_meaning": "factor the covariance was multiplied by: J/dof when the J test rejects the "
                             f"model at {100 * gmm.REJECT_LEVEL:g} %, else 1",
        "gauss_markov": [
            {
                "sigma": _finite_or_none(b_factor[0] * g["sigma"]),
                "sigma_uncertainty": _finite_or_none(None if g["sigma_uncertainty"] is None
                                                     else b_factor[0] * g["sigma_uncertainty"]),
                "sigma_unit": b_factor[1],
                "correlation_time_s": _finite_or_none(g["correlation_time"]),
                "correlation_time_uncertainty_s": _finite_or_none(g["correlation_time_uncertainty"]),
            }
            for g in fit.gauss_markov
        ],
        "lines": [
            {
                "kind": ln["kind"],
                "frequency_hz": _finite_or_none(ln["frequency"]),
                "width_hz": _finite_or_none(ln["width"]),
                "rms": _finite_or_none(ln["rms"]),
                "rms_uncertainty": _finite_or_none(ln["rms_uncertainty"]),
                "rms_unit": kind.rate_unit,
                "spectral_rms": _finite_or_none(ln["spectral_rms"]),
                "peak_to_floor": _finite_or_none(ln["peak_ratio"]),
                "p_value": _finite_or_none(ln["p_value"]),
                "note": ln["note"],
            }
            for ln in fit.lines
        ],
        "lines_meaning": ("narrow spectral lines found in the axis's Welch spectrum (gyrolab.lines: significant at "
                          "0.1 % over all bins, at least 2x the floor), modelled in the fit with their measured "
                          "frequency and width: SIN a sinusoid (unresolved), OSC a stochastic oscillator of that "
                          "FWHM; rms from the Allan fit, spectral_rms from the spectrum's excess"),
    })
    return out


@dataclass(frozen=True, eq=False)
class Characterization:
    """What :func:`characterize` found in a log.

    Attributes
    ----------
    log : LogSummary
    gaps : GapHandling
    samples : int
        Samples analysed (after the gap policy).
    dt : float
        Sample period. [s]
    settings : Settings
        The options, checked.
    sensors : tuple of SensorKind
        The sensors the log has (an accelerometer whose every axis is constant
        is listed, with no axes).
    axes : dict
        ``{(sensor.key, axis): AxisCharacterization}``, gyro axes first.
    outliers : dict
        ``{(sensor.key, axis): Outliers}``, every axis read (also one skipped).
    kalibr : dict
        The values of ``kalibr_imu.yaml`` (:func:`gyrolab.kalibr.kalibr_values`).
    kalibr_comments : tuple of str
        Its comment lines.
    notes : tuple of str
        Things the user should know (gaps split off, outliers, skipped parts).
    dead : dict
        ``{(sensor.key, axis): DeadAxis}``: the constant axes, not analysed.
    processing : dict
        How the log was analysed (JSON-ready): ``mode`` ``"in-memory"`` (read
        whole) or ``"out-of-core"`` (:func:`characterize_path`: in blocks,
        bounded memory), why, and the memory figures behind the choice.
    """

    log: LogSummary
    gaps: GapHandling
    samples: int
    dt: float
    settings: Settings
    sensors: tuple
    axes: dict
    outliers: dict
    kalibr: dict
    kalibr_comments: tuple
    notes: tuple = field(default=())
    dead: dict = field(default_factory=dict)
    processing: dict = field(default_factory=lambda: {"mode": "in-memory"})

    @property
    def allan(self):
        """``{(sensor, axis): AllanResult}``."""
        return {key: a.allan for key, a in self.axes.items()}

    @property
    def fits(self):
        """``{(sensor, axis): NoiseFit}``."""
        return {key: a.fit for key, a in self.axes.items()}

    def sensor_axes(self, sensor):
        """The :class:`AxisCharacterization` of one sensor, in axis order."""
        return [a for a in self.axes.values() if a.sensor is sensor]

    def to_dict(self):
        """The content of ``characterization.json`` (JSON-ready, no NaN)."""
        s, log = self.settings, self.log
        sections = {kind.section: None for kind in (GYRO, ACCEL)}
        for kind in self.sensors:
            sections[kind.section] = {a.axis: a.to_dict(s) for a in self.sensor_axes(kind)}
        outliers = {}
        for kind in self.sensors:
            outliers[kind.key] = {axis: o.to_dict() for (key, axis), o in self.outliers.items() if key == kind.key}
        return {
            "gyrolab_version": __version__,
            "input": {
                "path": str(log.path),
                "name": log.name,
                "sha256": log.sha256,
                "files_sha256": dict(log.files),
                "format": log.format,
                "topic": log.topic,
                "inferred": log.inferred,
            },
            "sampling": {
                **log.timing.to_dict(),
                "source": log.inferred.get("time_source"),
                "gap_policy": self.gaps.to_dict(),
                "analysed": {"samples": self.samples, "duration_s": self.samples * self.dt, "dt_s": self.dt,
                             "sample_rate_hz": 1.0 / self.dt},
            },
            "outliers": {
                "policy": s.outliers,
                "threshold_robust_sigma": s.outlier_threshold,
                "method": (
                    "single-sample spikes: both differences to the neighbours exceed the threshold times "
                    "1.4826 MAD of the first difference, with opposite signs; indices are 0-based samples of "
                    "the log as read"
                ),
                **outliers,
            },
            "allan": {
                "estimator": "overlapping Allan deviation (NIST SP 1065 eq. 11) of the rate",
                "tau_grid": f"log-spaced cluster sizes, {s.per_decade} per decade, up to n/2 samples",
                "confidence": s.confidence,
                "interval": "chi-square with Greenhall's equivalent degrees of freedom (NIST SP 1065 eq. 45)",
                "csv": "allan.csv",
            },
            **sections,
            "kalibr": {"file": "kalibr_imu.yaml", **self.kalibr},
            "dead_axes": {kind.key: {axis: d.to_dict() for (key, axis), d in self.dead.items() if key == kind.key}
                          for kind in self.sensors},
            "processing": dict(self.processing),
            "notes": list(self.notes),
            "units": {
                "gyro_terms": "datasheet units (value, uncertainty, unit); 'si' and 'base' give the same in SI and "
                              "in deg/s-based units",
                "accelerometer_terms": "SI, from the accelerometer in m/s^2",
            },
        }


# ---------------------------------------------------------------------------
# the analysis


def _finite_or_none(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _no_progress(message):
    return None


def _gap_handling(t, gaps, notes, path, line_of):
    """What the gap policy `gaps` does with the log whose timing is `t`: a GapHandling (raises for "refuse")."""
    if t.n_gaps == 0:
        return GapHandling(gaps, "none needed (no gaps)")
    start, stop = t.longest_segment()
    first = int(t.gap_index[0])
    if gaps == "refuse":
        where = {}
        if line_of is not None:
            line = line_of(first)
            if line is not None:
                where["line"] = line
        raise LogInputError(
            f"{t.n_gaps} gap(s) in the time stamps: {t.dropped_samples} dropped sample(s), the longest "
            f"{t.longest_gap_samples} sample(s) = {t.longest_gap_seconds:.6g} s; the first ends at sample {first} "
            f"(the interval after t = {float(t.gap_time[0]):.6g} s)",
            f"pass {{@gaps=split}} to analyse the longest gap-free segment ({stop - start} samples, "
            f"{(stop - start) * t.dt:.6g} s), or {{@gaps=ignore}} to treat the samples as contiguous",
            file=path,
            **where,
        )
    if gaps == "split":
        action = (
            f"split at {t.n_gaps} gap(s); analysed the longest gap-free segment, samples {start}..{stop - 1} "
            f"({stop - start} of {t.n_samples})"
        )
        notes.append(action)
        return GapHandling(gaps, action, (start, stop))
    action = (
        f"ignored: the {t.n_gaps} gap(s) ({t.dropped_samples} dropped samples) were treated as contiguous "
        "samples at the median interval; Allan values at long tau are slightly biased"
    )
    notes.append(action)
    return GapHandling(gaps, action)


def _too_short(n, gap_handling, path):
    if n < MIN_SAMPLES:
        raise InputError(
            f"has {n} samples{' in its longest gap-free segment' if gap_handling.segment else ''}; "
            f"an Allan analysis needs at least {MIN_SAMPLES}",
            "record a longer log (hours, for bias instability and rate random walk)",
            file=path,
        )


#: Full-scale limits of a 16-bit sensor: samples pinned there are clipped, not measured. [counts]
INT16_LIMITS = (-32768, 32767)
#: Fewest samples at a limit that are reported as saturation (one may be a genuine reading).
SATURATION_MIN_SAMPLES = 2


def _pinned(kind, x, inferred):
    """How many samples of `x` sit at the int16 full scale of a log read in counts; None for other logs."""
    key = "gyro_sensitivity_lsb_per_dps" if kind is GYRO else "accel_sensitivity_lsb_per_g"
    sensitivity = inferred.get(key)
    if not sensitivity:
        return None
    counts = x * sensitivity / (1.0 if kind is GYRO else STANDARD_GRAVITY)
    lo, hi = INT16_LIMITS
    # the counts come back from the unit conversion within a rounding: 0.5 count is far above it
    return int(np.count_nonzero((counts >= hi - 0.5) | (counts <= lo + 0.5)))


def _saturation_note(kind, axis, pinned, notes):
    """A note when `pinned` samples sat at the int16 full scale (clipped readings)."""
    if pinned is not None and pinned >= SATURATION_MIN_SAMPLES:
        lo, hi = INT16_LIMITS
        notes.append(
            f"{kind.key} {axis}: {pinned} sample(s) at the int16 full scale ({lo}/{hi} counts): the sensor "
            "saturated there, and the Allan values include the clipping; use a wider range setting"
        )


def _dead_note(kind, axis, value, dead, notes):
    # a dead axis (a broken sensor, a column of zeros): reported as such, the live axes analysed
    dead[(kind.key, axis)] = DeadAxis(kind, axis, float(value))
    notes.append(f"{kind.key} {axis} is constant ({value:g} {kind.rate_unit} in every sample): a dead "
                 "axis, not analysed")


def _outlier_note(kind, axis, count, replaced, notes):
    if replaced:
        notes.append(f"{kind.key} {axis}: {count} spike(s) replaced by the median of their neighbours")
    elif count:
        notes.append(
            f"{kind.key} {axis}: {count} spike(s) found and kept (they inflate the short-tau Allan "
            "deviation; the outlier policy 'exclude' replaces them)"
        )


def _outliers(log, kind, arrays, settings, notes, offset):
    """Find (and with policy "exclude" replace) spikes; indices in the whole log's numbering."""
    found_all, out = {}, {}
    for axis, x in arrays.items():
        found = find_outliers(x, settings.outlier_threshold)
        idx = found.index
        times = log.time[idx]
        replaced = bool(found.count and settings.outliers == "exclude")
        if replaced:
            x = replace_outliers(x, idx)
        _outlier_note(kind, axis, found.count, replaced, notes)
        found_all[(kind.key, axis)] = Outliers(found.count, found.scale, idx + offset, np.asarray(times), replaced)
        out[axis] = x
    return out, found_all


def _noting_warnings(label, notes, compute):
    """``compute()``, its warnings appended to `notes` as ``label: message``."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = compute()
    for w in caught:
        notes.append(f"{label}: {w.message}")
    return result


def _guarded(kind, axis, path, compute):
    """``compute()``, a GyrolabError of the analysis said as the log's InputError naming the axis."""
    try:
        return compute()
    except GyrolabError as exc:
        if isinstance(exc, (InputError, OptionError)):
            raise
        raise InputError(f"{kind.key} {axis}: {exc}", file=path) from None


def _axis(kind, axis, x, dt, settings, notes, kalibr_notes):
    """One axis in memory: its Allan deviation and spectral lines, then :func:`_axis_from_allan`."""
    result = _noting_warnings(f"{kind.key} {axis}", notes, lambda: allan_deviation(
        x, dt, taus="log", per_decade=settings.per_decade, confidence=settings.confidence))
    mean = float(np.mean(x))
    spectrum = Spectrum(dt, segment_length(x.size), mean).add(x)
    return _axis_from_allan(kind, axis, result, mean, float(np.std(x)), settings, notes, kalibr_notes,
                            spectrum.lines())


def _axis_from_allan(kind, axis, result, mean, std, settings, notes, kalibr_notes, lines=()):
    """One axis from its Allan deviation: the fit, read-offs, minimum, filter tuning and Kalibr values.

    What both paths share (:func:`characterize` in memory, :func:`characterize_path`
    out of core): only the Allan deviation and the moments are computed differently.
    """
    label = f"{kind.key} {axis}"

    def fit_and_read_off():
        # The fit's own conversions (NoiseTerm.in_units) know gyro rates only; every value reported
        # is converted here, with the sensor's unit (SensorKind.in_system).
        terms = settings.terms + (("GM",) if settings.method == "gmm" else ())
        fit = fit_noise_terms(result, settings.method, terms=terms, tau_range=settings.fit_tau_range,
                              rate_unit="deg/s", lines=lines)
        return fit, read_off_terms(result)

    fit, readoff = _noting_warnings(label, notes, fit_and_read_off)
    notes.extend(f"{label}: tau {row['tau_min']:g}-{row['tau_max']:g} s left out of the fit: {row['why']}"
                 for row in fit.excluded)
    if fit.gmm is not None:
        notes.extend(f"{label}: {note}" for note in fit.gmm.notes)
        if fit.inflation > 1.0:
            notes.append(f"{label}: the J test rejects the selected model {fit.model} (J/dof = "
                         f"{fit.chi2 / max(fit.dof, 1):.3g}, p = {fit.p_value:.2g}): its covariance was multiplied by "
                         f"{fit.inflation:.3g}, so the uncertainties are wider than the model's")
    tuning, tuning_note = None, None
    if kind.tunes_filter:
        try:
            tuning = qr_from_fit(fit, result)
        except GyrolabError as exc:
            tuning_note = str(exc)
    # Kalibr: N and K in SI; where the fit sees no K, its upper limit (gmm) or a long-tau read-off.
    n_val = fit.angle_random_walk or 0.0
    k_val = fit.rate_random_walk or 0.0
    k_source = "fit"
    k_term = fit.terms.get("K")
    if not k_val > 0 and k_term is not None and k_term.upper_limit is not None:
        k_val = k_term.upper_limit
        k_source = "upper limit (one-sided 95 %) of the fit: no rate random walk seen"
        kalibr_notes.append(f"{label}: no rate random walk seen; wrote its one-sided 95 % upper limit, "
                            "an upper limit, not a measured value")
    elif not k_val > 0:
        k_val = rrw_long_tau_readoff(result)
        k_source = ("long-tau read-off min over tau of sqrt(3 sigma_hi^2 / tau) (the fit found no random walk; "
                    "not a bound at a stated confidence)")
        kalibr_notes.append(f"{label}: no rate random walk in the fit; wrote a long-tau read-off instead "
                            "(method 'gmm' gives an upper limit)")
    left_out = [text for comp, text in kind.component_labels(fit).values()
                if comp.kind not in KALIBR_KINDS and comp.coefficient > 0]
    if left_out:
        kalibr_notes.append(f"{label}: the fitted model also holds {'; '.join(left_out)}, which Kalibr's white "
                            "noise + random walk model has no key for: left out")
    return AxisCharacterization(
        sensor=kind, axis=axis, mean=mean, std=std, allan=result, fit=fit,
        read_off=readoff, minimum=allan_minimum(result), tuning=tuning, tuning_note=tuning_note,
        kalibr_noise_density=kind.in_system("N", n_val, "si")[0],
        kalibr_random_walk=kind.in_system("K", k_val, "si")[0],
        random_walk_source=k_source,
    )


def _kalibr_comments(log, axes, kalibr_notes):
    comments = [
        f"Kalibr IMU noise parameters written by gyrolab {__version__} (gyrolab characterize).",
        f"Log: {log.path.name}  sha256 {log.sha256}",
        "Continuous-time values: noise densities are N (angle / velocity random walk), random walks are K",
        "(rate / acceleration random walk: the bias as Brownian motion), NOT the bias instability B.",
        "Each value is the largest over the axes (Kalibr takes one per sensor); per axis, "
        "see characterization.json:",
    ]
    for a in axes:
        nd_key, rw_key = a.sensor.kalibr_keys
        comments.append(f"  {a.sensor.key} {a.axis}: noise_density {a.kalibr_noise_density:.6g} {KALIBR_KEYS[nd_key]}, "
                        f"random_walk {a.kalibr_random_walk:.6g} {KALIBR_KEYS[rw_key]}")
    comments += [f"NOTE {c}" for c in kalibr_notes]
    if not any(a.sensor is ACCEL for a in axes):
        comments.append("The log has no accelerometer (or its unit was not given): accelerometer keys left out.")
    if log.topic is None:
        comments.append("rostopic: the log is not a ROS bag; /imu0 is a placeholder, set your IMU topic.")
    comments += [
        "These are the values measured in this log, unmodified. Kalibr users often inflate them to cover",
        "what the noise model leaves out (vibration, temperature, discretisation); do that yourself, and say so.",
    ]
    return comments


def characterize(
    log,
    *,
    gaps="refuse",
    outliers="keep",
    outlier_threshold=None,
    per_decade=10,
    confidence=0.683,
    method="gmm",
    terms=DEFAULT_TERMS,
    fit_tau_range=None,
    progress=None,
):
    """Characterise the noise of an IMU log: Allan deviation, noise terms, Kalman and Kalibr values.

    Per gyro (and accelerometer) axis: the overlapping Allan deviation on a
    log grid of cluster times with confidence intervals
    (:func:`gyrolab.allan.allan_deviation`), the noise-term fit of eq. 14
    (:func:`gyrolab.allan.fit_noise_terms`), the slope read-offs as a
    cross-check, the Allan minimum (:func:`gyrolab.tuning.allan_minimum`) and,
    for the gyro, the Kalman filter's q, r (:func:`gyrolab.tuning.qr_from_fit`).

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
        Spike threshold in robust standard deviations of the first difference,
        > 0 (default :data:`gyrolab.timing.OUTLIER_THRESHOLD`, 8). [1]
    per_decade : int
        Cluster times per decade of the log grid, >= 1.
    confidence : float
        Two-sided confidence level of the Allan intervals, in (0, 1) (0.683 = 1
        sigma). [1]
    method : {"gmm", "nnls", "ols"}
        Noise-term fit (see :func:`gyrolab.allan.fit_noise_terms`): the
        efficient-GMM estimator with model selection (default), weighted
        non-negative least squares, or the paper's ordinary least squares.
    terms : sequence of {"Q", "N", "B", "K", "R"}
        The IEEE Std 952 terms fitted. Method "gmm" also considers one
        first-order Gauss-Markov term, a low-pass roll-off at short tau, and
        admits Q only where the curve falls faster than white noise.
    fit_tau_range : (float or None, float or None), optional
        Fit only the Allan points with tau in this range, e.g. ``(0.2, None)``
        to leave out the shortest cluster times where a sensor's anti-alias
        filter bends the curve; each end > 0, the lower below the upper. [s]
    progress : callable, optional
        Called with a short message at each stage.

    Returns
    -------
    Characterization

    Raises
    ------
    OptionError
        An option out of range; its ``parameter`` names it.
    InputError
        Gaps with ``gaps="refuse"``, a log too short (fewer than
        :data:`MIN_SAMPLES` samples), every gyro axis constant (a constant
        axis alone is reported in :attr:`Characterization.dead`), or anything
        the Allan analysis rejects.
    """
    settings = _settings(gaps, outliers, outlier_threshold, per_decade, confidence, method, terms, fit_tau_range)
    progress = progress or _no_progress
    notes = list(log.inferred.get("notes", [])) + list(log.timing.notes)
    _progress_timing(progress, log.timing)
    summary = LogSummary(path=log.path, sha256=log.sha256, files=dict(log.files), format=log.format,
                         topic=log.topic, inferred=log.inferred, timing=log.timing)
    gap_handling = _gap_handling(log.timing, settings.gaps, notes, log.path, log.line_of)
    if gap_handling.segment:
        log = log.segment(*gap_handling.segment)
    n = log.n_samples
    _too_short(n, gap_handling, log.path)
    dt = log.dt
    offset = gap_handling.segment[0] if gap_handling.segment else 0

    sensors = [(GYRO, log.gyro)] + ([(ACCEL, log.accel)] if log.accel else [])
    axes, outlier_found, kalibr_notes, dead = {}, {}, [], {}
    for kind, arrays in sensors:
        progress(f"outliers: {kind.key}")
        arrays, found = _outliers(log, kind, arrays, settings, notes, offset)
        outlier_found.update(found)
        for axis, x in arrays.items():
            if x[0] == x[-1] and np.all(x == x[0]):
                _dead_note(kind, axis, x[0], dead, notes)
                continue
            _saturation_note(kind, axis, _pinned(kind, x, log.inferred), notes)
            progress(f"Allan deviation and fit: {kind.key} {axis} ({x.size} samples)")
            axes[(kind.key, axis)] = _guarded(kind, axis, log.path, lambda: _axis(
                kind, axis, x, dt, settings, notes, kalibr_notes))
    return _characterization(summary, gap_handling, n, dt, log.sample_rate, settings, [k for k, _ in sensors], axes,
                             outlier_found, kalibr_notes, dead, notes, progress, {"mode": "in-memory"})


def _progress_timing(progress, t):
    progress(f"timing: {t.sample_rate:.6g} Hz, {t.n_gaps} gap(s), jitter {t.jitter_std:.3g} s")


def _characterization(summary, gap_handling, n, dt, sample_rate, settings, kinds, axes, outlier_found,
                      kalibr_notes, dead, notes, progress, processing):
    """The Characterization from the axes analysed (both paths): the required-sensor check, Kalibr values."""
    if kind_required := [k for k in kinds if k.required and not any(a.sensor is k for a in axes.values())]:
        kind = kind_required[0]
        raise InputError(
            f"every {kind.key} axis is constant ("
            + ", ".join(f"{a} = {d.value:g}" for (k, a), d in dead.items() if k == kind.key)
            + f" {kind.rate_unit} in every sample): there is no noise to analyse",
            "check the columns and the units (a gyro at rest still shows noise)",
            file=summary.path,
        )
    progress("collecting results")
    per_kind = {kind.key: {a.axis: (a.kalibr_noise_density, a.kalibr_random_walk)
                           for a in axes.values() if a.sensor is kind} for kind in kinds}
    kalibr = kalibr_values(per_kind["gyro"], sample_rate, accel=per_kind.get("accel") or None,
                           rostopic=summary.topic or "/imu0")
    return Characterization(
        log=summary, gaps=gap_handling, samples=n, dt=dt, settings=settings,
        sensors=tuple(kinds), axes=axes, outliers=outlier_found, kalibr=kalibr,
        kalibr_comments=tuple(_kalibr_comments(summary, list(axes.values()), kalibr_notes)), notes=tuple(notes),
        dead=dead, processing=processing,
    )


# ---------------------------------------------------------------------------
# out of core: a log larger than memory

#: Share of the memory available that the automatic choice gives one in-memory run.
MEMORY_FRACTION = 0.5
#: Peak resident memory of an in-memory run per sample of the log, by format: the slope of
#: ``gyrolab characterize`` runs on logs of 10^6 and 4 x 10^6 samples (10^5 and 4 x 10^5 messages for a
#: ROS 1 bag) with a time column, 3 gyro and 3 accelerometer axes, measured as the child's ru_maxrss
#: (2026-12-16: Parquet 88, CSV 79, bag 469; rounded up). A log with fewer columns needs less. A bag's
#: messages are Python objects while they are read; a raw log is assumed to cost what a text table does.
#: [bytes]
IN_MEMORY_BYTES_PER_SAMPLE = {"csv": 80, "parquet": 90, "ros": 470, "gyrolab-raw-log": 80}
#: Resident memory of the interpreter, the libraries and the plot, to which the per-sample cost adds
#: (the same runs' intercept: 280-306 MB). [bytes]
BASE_BYTES = 300 << 20
#: Samples per block read back from a spool (the spike passes make about a dozen temporaries of a block:
#: 2^18 samples keep them near 25 MiB; 2^20 took 100 MiB). [samples]
READ_BACK_SAMPLES = 1 << 18


def memory_plan(path, *, out_of_core=None, memory_limit=None):
    """Whether :func:`characterize_path` reads `path` whole or out of core, and why.

    Parameters
    ----------
    path : str or Path
        The log.
    out_of_core : bool or None
        True: out of core (refused for a gyrolab raw log, which is read
        whole); False: in memory; None (default): out of core when the
        estimated peak memory of an in-memory run exceeds `memory_limit`.
    memory_limit : float, optional
        The memory one run may take [bytes]; default :data:`MEMORY_FRACTION`
        of :func:`available_memory`.

    Returns
    -------
    dict
        ``mode`` ("in-memory" or "out-of-core"), ``reason`` (a sentence naming
        no figure of this machine), ``estimated_samples``,
        ``estimated_in_memory_mib`` and ``memory_limit_mib`` (the budget).

    Raises
    ------
    OptionError
        A bad `memory_limit` or `out_of_core`; out of core asked for a raw log.
    InputError
        The log does not exist or has an unknown format.
    """
    if out_of_core not in (None, True, False):
        raise OptionError("out_of_core",
                          f"{{@out_of_core}} must be True, False or None (automatic), got {out_of_core!r}")
    limit = MEMORY_FRACTION * available_memory() if memory_limit is None else _positive(
        "memory_limit", memory_limit, "bytes")
    fmt = detect_format(path)
    n = estimated_samples(path, fmt)
    group = "ros" if fmt in ROS_FORMATS else fmt
    estimate = None if n is None else BASE_BYTES + n * IN_MEMORY_BYTES_PER_SAMPLE[group]
    mib = 1 << 20
    plan = {"estimated_samples": n, "estimated_in_memory_mib": None if estimate is None else round(estimate / mib),
            "memory_limit_mib": round(limit / mib)}
    over = estimate is not None and estimate > limit
    # the reasons name no figure of this machine: a fleet's worker and a single run write the same JSON
    if fmt == "gyrolab-raw-log":
        if out_of_core:
            raise OptionError("out_of_core", "a gyrolab raw log is read whole (its checks need every row): leave "
                                             "out {@out_of_core} to characterise it in memory, or convert it to "
                                             "Parquet for a log larger than memory")
        reason = "a gyrolab raw log is read whole" + (
            " (though its estimated in-memory peak exceeds the memory budget)" if over else "")
        return {"mode": "in-memory", "reason": reason, **plan}
    if out_of_core is not None:
        return {"mode": "out-of-core" if out_of_core else "in-memory", "reason": "asked for", **plan}
    if over:
        return {"mode": "out-of-core", "reason": "the estimated peak memory of an in-memory run exceeds the memory "
                "budget", **plan}
    why = "the log's size is unknown" if estimate is None else (
        "the estimated peak memory of an in-memory run fits the memory budget")
    return {"mode": "in-memory", "reason": why, **plan}


def characterize_path(path, *, read_options=None, axes=None, out_of_core=None, memory_limit=None,
                      chunk_samples=CHUNK_SAMPLES, tmp_dir=None, progress=None, **options):
    """Characterise the log at `path`: in memory, or out of core when it would not fit the memory budget.

    The same :class:`Characterization` as ``characterize(read_imu_log(path, ...))``
    either way (the JSON's ``processing`` says which path ran and why, see
    :func:`memory_plan`); out of core, the log is read once, in blocks
    (:func:`gyrolab.io.iter_imu_chunks`: Parquet by record batches, text tables
    in chunks, bags message by message), checked for gaps and jitter
    (:class:`gyrolab.streaming.TimingAccumulator`) and each axis spooled to an
    unnamed temporary file (:class:`gyrolab.streaming.AllanSpool`); then per
    axis, from its spool: spikes (:func:`gyrolab.streaming.streaming_outliers`,
    replaced in place with ``outliers="exclude"``), mean, deviation, dead axis
    and saturation, and the Allan deviation of the samples analysed (the
    longest gap-free segment with ``gaps="split"``); the fit and everything
    after it is the in-memory path's code.

    Out of core equals in memory to rounding (Allan deviation 1e-9
    relative, tested), except two medians taken from histograms of exact
    counts: the timing report's median interval and the spikes' robust
    sigma, each within 2^-11 relative (the notes say so, and how many values
    that close to a threshold could have been classed otherwise).

    Parameters
    ----------
    path : str or Path
        The log (any format of :func:`gyrolab.io.read_imu_log`; a gyrolab raw
        log is always read whole).
    read_options : dict, optional
        Keyword arguments of :func:`gyrolab.io.read_imu_log` (columns, units, ...).
    axes : str or sequence of str, optional
        As :func:`gyrolab.io.read_imu_log`'s `axes`.
    out_of_core : bool or None
        True / False to choose; None (default) chooses by `memory_limit`.
    memory_limit : float, optional
        Memory one run may take [bytes] (default half the memory available).
    chunk_samples : int
        Samples per block read (out of core).
    tmp_dir : str or Path, optional
        Folder of the temporary files (default the system's, TMPDIR): they
        take 8 bytes per sample per axis analysed, plus the time stamps, and
        are freed when the run ends (also on an error, interrupt or kill).
    progress : callable, optional
        Called with a short message at each stage.
    **options
        Those of :func:`characterize` (gaps, outliers, ...).

    Returns
    -------
    Characterization

    Raises
    ------
    OptionError, InputError
        As :func:`characterize` and :func:`gyrolab.io.read_imu_log`.
    """
    check_options(**options)  # a bad option before anything is read
    progress = progress or _no_progress
    read_options = dict(read_options or {})
    processing = memory_plan(path, out_of_core=out_of_core, memory_limit=memory_limit)
    budget = processing.pop("memory_limit_mib")  # this machine's: not in the JSON (see memory_plan)
    progress(f"memory: in-memory run estimated at {processing['estimated_in_memory_mib']} MiB, budget {budget} MiB")
    if processing["mode"] == "in-memory":
        progress(f"reading {path} (in memory: {processing['reason']})")
        log = read_imu_log(path, **read_options, axes=axes)
        progress(f"read {log.n_samples} samples, {len(log.gyro)} gyro axes, {len(log.accel)} accelerometer axes")
        char = characterize(log, progress=progress, **options)
        return replace(char, processing=processing)
    progress(f"reading {path} out of core ({processing['reason']})")
    with ExitStack() as stack:
        return _out_of_core(Path(path), read_options, axes, check_options(**options), chunk_samples, tmp_dir,
                            progress, processing, stack)


def _chunk_axes(path, fmt, chunk, axes):
    """The gyro and accelerometer keys `axes` selects, as :meth:`gyrolab.io.ImuLog.select` selects them."""
    if axes is None:
        return list(chunk.gyro), list(chunk.accel), None
    probe = ImuLog(path=path, format=fmt, sha256="", gyro=chunk.gyro, timing=None, accel=chunk.accel).select(axes)
    return list(probe.gyro), list(probe.accel), probe.inferred["axes_selected"]


def _out_of_core(path, read_options, axes, settings, chunk_samples, tmp_dir, progress, processing, stack):
    chunks = iter_imu_chunks(path, chunk_samples=chunk_samples, **read_options)
    stack.callback(chunks.close)
    stated = read_options.get("sample_rate")
    timing_acc = time_spool = None
    spools, keys, selected = {}, None, None
    n = 0
    for chunk in chunks:
        if keys is None:
            g, a, selected = _chunk_axes(path, chunks.format, chunk, axes)
            keys = {GYRO.key: g, ACCEL.key: a}
            for key, names in keys.items():
                for axis in names:
                    spools[(key, axis)] = stack.enter_context(AllanSpool(tmp_dir))
            if chunk.time is not None:
                timing_acc = TimingAccumulator(stated, file=path)
                time_spool = stack.enter_context(AllanSpool(tmp_dir))
        if chunk.time is not None:
            timing_acc.add(chunk.time)
            time_spool.add(chunk.time)
        for kind, arrays in ((GYRO, chunk.gyro), (ACCEL, chunk.accel)):
            for axis in keys[kind.key]:
                spools[(kind.key, axis)].add(arrays[axis])
        n += len(chunk)
        if n % (1 << 24) < len(chunk):
            progress(f"read {n} samples")
    if keys is None:  # the readers refuse an empty log; a reader that does not is refused here
        raise InputError("has no samples", "give a log with samples", file=path)
    sha, files = chunks.files()
    inferred = chunks.inferred if selected is None else {**chunks.inferred, "axes_selected": selected}
    timing = timing_acc.report() if timing_acc is not None else uniform_timing(n, _positive(
        "sample_rate", stated, "Hz"))
    progress(f"read {n} samples, {len(keys[GYRO.key])} gyro axes, {len(keys[ACCEL.key])} accelerometer axes")
    notes = list(inferred.get("notes", [])) + list(timing.notes)
    _progress_timing(progress, timing)
    summary = LogSummary(path=path, sha256=sha, files=files, format=chunks.format, topic=chunks.topic,
                         inferred=inferred, timing=timing)
    gap_handling = _gap_handling(timing, settings.gaps, notes, path, chunks.line_of)
    start, stop = gap_handling.segment or (0, n)
    _too_short(stop - start, gap_handling, path)
    dt, rate = timing.dt, timing.sample_rate
    if gap_handling.segment:  # as ImuLog.segment: the timing measured on the segment's stamps
        dt = timing_acc.segment_dt(start, stop)
        rate = 1.0 / dt

    def stamps(index):
        if time_spool is None:
            return index * dt  # ImuLog.time without stamps: arange(n) * dt
        return np.array([time_spool.read(i, i + 1)[0] for i in (index + start).tolist()])

    kinds = [GYRO] + ([ACCEL] if keys[ACCEL.key] else [])
    axes_done, outlier_found, kalibr_notes, dead = {}, {}, [], {}
    scale_bounds = {}
    for kind in kinds:
        progress(f"outliers: {kind.key}")
        for axis in keys[kind.key]:
            spool = spools[(kind.key, axis)]
            found = streaming_outliers(lambda: spool.blocks(start, stop, READ_BACK_SAMPLES),
                                       settings.outlier_threshold)
            rep = found.report
            replaced = bool(rep.count and settings.outliers == "exclude")
            if replaced:
                spool.replace(rep.index + start, _replacements(spool, start, stop, rep.index))
            _outlier_note(kind, axis, rep.count, replaced, notes)
            if found.ambiguous:
                notes.append(f"{kind.key} {axis}: {found.ambiguous} first difference(s) lie within the streaming "
                             "check's bound of the spike threshold: the in-memory check could class them otherwise")
            scale_bounds[f"{kind.key} {axis}"] = found.scale_bound
            outlier_found[(kind.key, axis)] = Outliers(rep.count, rep.scale, rep.index + start, stamps(rep.index),
                                                       replaced)
        for axis in keys[kind.key]:
            spool = spools[(kind.key, axis)]
            pinned = [0, False]

            def counted(blocks):
                for b in blocks:
                    p = _pinned(kind, b, inferred)
                    if p is not None:
                        pinned[0] += p
                        pinned[1] = True
                    yield b

            spectrum = [None]

            def with_spectrum(blocks):  # the spectrum from the moments' pass (its offset: the first block's mean)
                for b in blocks:
                    if spectrum[0] is None:
                        spectrum[0] = Spectrum(dt, segment_length(stop - start), float(np.mean(b)))
                    spectrum[0].add(b)
                    yield b

            _, mean, std, lo, hi = streaming_moments(with_spectrum(counted(spool.blocks(start, stop,
                                                                                      READ_BACK_SAMPLES))))
            if lo == hi:
                _dead_note(kind, axis, lo, dead, notes)
                spool.close()
                continue
            _saturation_note(kind, axis, pinned[0] if pinned[1] else None, notes)
            progress(f"Allan deviation and fit: {kind.key} {axis} ({stop - start} samples, out of core)")

            def analyse():
                result = _noting_warnings(f"{kind.key} {axis}", notes, lambda: spool.allan(
                    dt, "log", start=start, stop=stop, per_decade=settings.per_decade,
                    confidence=settings.confidence))
                spool.close()  # its disk back before the next axis
                return _axis_from_allan(kind, axis, result, mean, std, settings, notes, kalibr_notes,
                                        spectrum[0].lines())

            axes_done[(kind.key, axis)] = _guarded(kind, axis, path, analyse)
    processing = {**processing, "passes": (
        "the log read once, in blocks of samples; each axis spooled to a temporary file, from which its spikes "
        "(3 passes), moments (1) and Allan deviation (3) were computed"),
        "timing_median_bound_s": timing_acc.hist.median()[1] if timing_acc is not None else 0.0,
        "spike_robust_sigma_bound": scale_bounds,
        "bounds_meaning": "the median interval and each axis's robust sigma of spikes come from histograms of exact "
                          "counts: the in-memory values lie within these bounds of those reported"}
    return _characterization(summary, gap_handling, stop - start, dt, rate, settings, kinds, axes_done,
                             outlier_found, kalibr_notes, dead, notes, progress, processing)


def _replacements(spool, start, stop, index):
    """The ``outliers="exclude"`` values of the spikes `index` (sorted, in the segment's numbering), from their
    neighbours in the spool: :func:`gyrolab.timing.replace_outliers` on a window of each."""
    values = np.empty(index.size)
    n = stop - start
    for k, i in enumerate(index.tolist()):
        lo, hi = max(0, i - 2), min(n, i + 3)
        near = index[np.searchsorted(index, lo):np.searchsorted(index, hi)] - lo
        values[k] = replace_outliers(spool.read(start + lo, start + hi), near)[i - lo]
    return values


# ---------------------------------------------------------------------------
# the files


def atomic_write_text(path, text):
    """Write `text` (UTF-8) as `path`: a new file renamed over the old one (never written through a link).

    The temporary file has a name unique to the process, and is removed if the write fails.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _written_before_manifests(folder):
    """Whether `folder` holds a characterization.json of a gyrolab from before output manifests."""
    path = Path(folder) / "characterization.json"
    if path.is_symlink() or not path.is_file():
        return False
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(doc, dict) and "gyrolab_version" in doc and "input" in doc


def check_outputs(out_dir, *, plot=True, inputs=()):
    """Refuse (one line) an `out_dir` that :func:`write_outputs` may not write into; writes nothing.

    Parameters
    ----------
    out_dir : str or Path
    plot : bool
        Whether allan.png will be written.
    inputs : iterable of Path
        What the run reads.

    Raises
    ------
    gyrolab.outputs.OutputError
        See :func:`write_outputs`.
    """
    names = [n for n in OUTPUT_FILES if plot or n != "allan.png"]
    check_output_folder(out_dir, names, inputs=inputs, adopt=_written_before_manifests)


def write_outputs(char, out_dir, *, plot=True, inputs=None):
    """Write characterization.json, allan.csv, allan.png and kalibr_imu.yaml into `out_dir`, as one set.

    Through a :class:`gyrolab.outputs.OutputFolder`: the files are written into
    a staging folder and swapped in together, so a failure or an interrupt
    leaves the previous set complete; only files gyrolab wrote there before
    (listed in its manifest, unchanged) are replaced, and a previous
    allan.png is removed when `plot` is False.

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
        check_outputs(tx.folder, plot=plot, inputs=inputs)
        tx.write_text("characterization.json", json.dumps(char.to_dict(), indent=2, allow_nan=False) + "\n")
        frames = []
        for a in char.axes.values():
            f = a.allan.to_frame()
            f.insert(0, "axis", a.axis)
            f.insert(0, "sensor", a.sensor.key)
            f["unit"] = a.sensor.rate_unit
            f["fit"] = a.fit.predict(a.allan.tau)
            frames.append(f)
        pd.concat(frames, ignore_index=True).to_csv(tx.path("allan.csv"), index=False, float_format="%.10g")
        if plot:
            _plot(char, tx.staging)
        tx.write_text("kalibr_imu.yaml", kalibr_yaml_text(char.kalibr, char.kalibr_comments))
    return [tx.folder / name for name in OUTPUT_FILES if tx.folder / name in tx.written]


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


# ---------------------------------------------------------------------------
# a published curve (gyrolab fit)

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
            "fit": _fit_dict(self.fit, "gmm", GYRO),
            "terms": _term_entries(self.fit, "gmm", GYRO),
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
    _one_of("unit", unit, tuple(CURVE_UNITS), "curve unit")
    rate = _positive("sample_rate", sample_rate, "Hz")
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

"""The typed result of a characterisation: :class:`Characterization` (its JSON, ``to_dict``), per axis
:class:`AxisCharacterization` (with its :class:`BiasSteps`), and the log's :class:`LogSummary`,
:class:`GapHandling`, :class:`Outliers`, :class:`DeadAxis`."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import __version__
from .. import gmm
from ..allan import FIT_METHODS
from ..kalibr import KALIBR_KEYS
from ..tuning import MIN_CLUSTERS_AT_MINIMUM
from .options import Settings
from .sensors import ACCEL, GYRO, SensorKind


def finite_or_none(v):
    """A float for the JSON: None where the value is missing or not finite."""
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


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
    """Spikes and short glitches found on one axis (:func:`gyrolab.spikes.find_outliers`).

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
            out["replacement"] = ("median of the nearest good neighbours of the run a..b of flagged samples "
                                  "(a-2, a-1, b+1, b+2)")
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
    tuning : gyrolab.tuning.Tuning or None
        The paper's filter settings (sensors that tune it; None when the fit
        gives none, see `tuning_note`).
    tuning_note : str or None
        Why there is no tuning.
    kalibr_noise_density, kalibr_random_walk : float
        N and K in Kalibr's units (SI, see :data:`gyrolab.kalibr.KALIBR_KEYS`).
    random_walk_source : str
        ``"fit"``, or what was written instead where the fit sees no random
        walk (its upper limit, or a long-tau read-off).
    noise_density_source : str
        The same for the noise density (:class:`gyrolab.kalibr.KalibrAxis`).
    bias_steps : BiasSteps or None
        The bias steps looked for on the axis, and the segment analysed.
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
    noise_density_source: str = "fit"
    bias_steps: object = None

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
        kind, fit = self.sensor, self.fit
        entry = {
            "mean": self.mean,
            "std": self.std,
            "unit": kind.rate_unit,
            "fit": fit_dict(fit, settings.method, kind),
            "allan_minimum": self._minimum_dict(),
        }
        entry["terms"] = term_entries(fit, settings.method, kind)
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
            "noise_density_source": self.noise_density_source,
            "noise_density_is_upper_limit": self.noise_density_source.startswith("upper limit"),
        }
        if self.bias_steps is not None:
            entry["bias_steps"] = self.bias_steps.to_dict()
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


@dataclass(frozen=True, eq=False)
class BiasSteps:
    """The bias steps found on one axis (:func:`gyrolab.steps.find_steps`), and what the step policy did.

    Attributes
    ----------
    policy : str
        ``"note"`` or ``"split"``.
    index : ndarray of int
        The first sample after each step, in the log as read.
    time : ndarray
        Its time. [s]
    size, uncertainty : ndarray
        Mean after minus mean before, and its one-sigma spread from the noise. [rate unit]
    significance : ndarray
        In robust sigmas of the noise's window difference. [1]
    unit : str
    threshold : float
        A step stands out by more than this. [1]
    block : int
        Samples per block of the search (each step is located within two blocks). [samples]
    searched : bool
        False when the axis was too short (or its block means constant) for a search.
    segment : (int, int) or None
        ``(start, stop)`` samples of the log as read that were analysed, with ``"split"`` and a step.
    """

    policy: str
    index: np.ndarray
    time: np.ndarray
    size: np.ndarray
    uncertainty: np.ndarray
    significance: np.ndarray
    unit: str
    threshold: float
    block: int
    searched: bool = True
    segment: tuple | None = None

    @property
    def count(self):
        """Number of steps."""
        return int(self.index.size)

    def to_dict(self):
        """JSON-ready."""
        out = {
            "count": self.count,
            "policy": self.policy,
            "searched": self.searched,
            "steps": [{"index": int(i), "time_s": float(t), "size": float(v), "uncertainty": float(u),
                       "significance_robust_sigma": float(z), "unit": self.unit}
                      for i, t, v, u, z in zip(self.index, self.time, self.size, self.uncertainty, self.significance)],
            "threshold_robust_sigma": self.threshold,
            "block_samples": self.block,
            "method": ("block means (spikes left out) compared over windows of 1, 2, 4, ... blocks before and after "
                       "each block boundary; a step stands out of the windows' robust spread (1.4826 MAD) by more "
                       "than the threshold; located to the sample by the change point of its two blocks, sized as "
                       "the mean of the windows after minus before"),
        }
        if self.segment is not None:
            start, stop = self.segment
            out["analysed_segment"] = {"start": start, "stop": stop, "samples": stop - start}
        return out


@dataclass(frozen=True)
class DeadAxis:
    """An axis whose every sample (or all but a few) is the same value: a dead sensor or an empty column, not analysed.

    Attributes
    ----------
    sensor : SensorKind
    axis : str
    value : float
        The value of every sample (of all but `others`). [rate unit]
    others : int
        Samples with another value (0: constant). [samples]
    """

    sensor: SensorKind
    axis: str
    value: float
    others: int = 0

    def to_dict(self):
        """JSON-ready."""
        if not self.others:
            return {"dead": True, "constant_value": self.value, "unit": self.sensor.rate_unit,
                    "reason": "every sample has this value: no noise to analyse (a dead sensor or an empty column?)"}
        return {"dead": True, "constant_value": self.value, "unit": self.sensor.rate_unit,
                "samples_with_another_value": self.others,
                "reason": f"every sample but {self.others} has this value: no noise to analyse, only a few odd "
                          "samples (a dead sensor or an empty column with glitches?)"}


def _term_values(kind, sym, term, system):
    """One unit block of a term's JSON entry: value, 1-sigma uncertainty, upper limit (one-sided 95 %), unit."""
    value, unit = kind.in_system(sym, term.value, system)
    unc, _ = kind.in_system(sym, term.uncertainty, system)
    limit, _ = kind.in_system(sym, term.upper_limit, system)
    return {"value": finite_or_none(value), "uncertainty": finite_or_none(unc),
            "upper_limit": finite_or_none(limit), "unit": unit}


def term_entries(fit, method, kind):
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


def fit_dict(fit, method, kind):
    """The ``fit`` block of a fit's JSON: method, points, J or chi2, and for "gmm" the model selected and why."""
    out = {
        "method": method,
        "terms": list(fit.terms),
        "tau_range_s": [float(fit.tau[0]), float(fit.tau[-1])],
        "points": int(fit.tau.size),
        "chi2": finite_or_none(fit.chi2),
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
            {"model": c.name, "J": finite_or_none(c.J), "dof": int(c.dof), "p_value": finite_or_none(c.p_value),
             "criterion": finite_or_none(c.criterion), "own_weights": bool(c.own_weights),
             "weight": finite_or_none(c.weight)}
            for c in fit.candidates
        ],
        "rolloff": {
            "handling": ("modelled" if fit.lowpass is not None else
                         "excluded" if fit.rolloff and fit.rolloff.startswith("excluded") else "not needed"),
            "detail": fit.rolloff,
            "tau_min_s": finite_or_none(fit.tau_min),
            "lowpass": None if fit.lowpass is None else {
                "time_constant_s": finite_or_none(fit.lowpass["time_constant"]),
                "time_constant_uncertainty_s": finite_or_none(fit.lowpass["time_constant_uncertainty"]),
                "white_after_filter": finite_or_none(kind.in_system("N", fit.lowpass["white_after_filter"])[0]),
                "white_after_filter_unit": kind.term_unit("N"),
            },
        },
        "j_test_p_value": finite_or_none(fit.p_value),
        "model_error": finite_or_none(fit.gmm.model_error),
        "model_error_meaning": ("relative model error added to each Allan variance's sigma (G6 of gyrolab.gmm) when "
                                "every candidate was rejected by far (J test p < 1e-6): the floor that brings J/dof "
                                "to 1; 0 when the selected model describes the curve"),
        "inflation": finite_or_none(fit.inflation),
        "inflation_meaning": "factor the covariance was multiplied by: J/dof when the J test rejects the "
                             f"model at {100 * gmm.REJECT_LEVEL:g} %, else 1",
        "gauss_markov": [
            {
                "sigma": finite_or_none(b_factor[0] * g["sigma"]),
                "sigma_uncertainty": finite_or_none(None if g["sigma_uncertainty"] is None
                                                     else b_factor[0] * g["sigma_uncertainty"]),
                "sigma_unit": b_factor[1],
                "correlation_time_s": finite_or_none(g["correlation_time"]),
                "correlation_time_uncertainty_s": finite_or_none(g["correlation_time_uncertainty"]),
            }
            for g in fit.gauss_markov
        ],
        "lines": [
            {
                "kind": ln["kind"],
                "frequency_hz": finite_or_none(ln["frequency"]),
                "width_hz": finite_or_none(ln["width"]),
                "rms": finite_or_none(ln["rms"]),
                "rms_uncertainty": finite_or_none(ln["rms_uncertainty"]),
                "rms_unit": kind.rate_unit,
                "spectral_rms": finite_or_none(ln["spectral_rms"]),
                "peak_to_floor": finite_or_none(ln["peak_ratio"]),
                "p_value": finite_or_none(ln["p_value"]),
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
                    "spikes and glitches of up to 5 samples in a row: every sample of the run lies beyond both "
                    "samples just outside it by more than the threshold times 1.4826 MAD of the first difference, "
                    "on one side of both (at the log's edges: beyond the next two samples); indices are 0-based "
                    "samples of the log as read"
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



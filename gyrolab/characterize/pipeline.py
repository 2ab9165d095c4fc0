"""The analysis of one log: :func:`characterize` in memory, :func:`characterize_path` for a file (in memory,
or out of core for a log larger than the memory budget: :func:`memory_plan`). Per axis the Allan deviation,
the spectral lines, the noise-term fit, the read-offs, the filter tuning and the Kalibr values."""

from __future__ import annotations

import importlib
import threading
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path

import numpy as np

from .. import __version__
from .._lazy import lazy_import
from ..allan import fit_noise_terms, read_off_terms
from ..errors import GyrolabError, InputError
from ..io import ImuLog, detect_format, estimated_samples, iter_imu_chunks, read_imu_log
from ..io.chunks import CHUNK_SAMPLES, ROS_FORMATS
from .._memory import available_memory
from .._threads import attempt, noting_warnings, run_all
from ..outputs import deferred_signals
from ..kalibr import KALIBR_KEYS, axis_values, kalibr_values, missing_keys
from ..spikes import MAX_RUN
from ..streaming import AllanSpool, TimingAccumulator
from ..timing import uniform_timing
from ..tuning import allan_minimum, qr_from_fit
from ..units import DEFAULT_TERMS, STANDARD_GRAVITY
from .options import LogInputError, OptionError, positive_option, settings_from, check_options
from .records import ArrayAxis, SpooledAxis
from .results import AxisCharacterization, BiasSteps, Characterization, DeadAxis, GapHandling, LogSummary, Outliers
from .sensors import ACCEL, GYRO

_kernels = lazy_import("gyrolab._kernels")  # numba: imported while the log is read (_read_while_warming)

#: The component kinds Kalibr's imu.yaml holds: its noise density is the white level N (a low-pass's
#: included, :attr:`gyrolab.allan.NoiseFit.angle_random_walk`), its random walk K; the file's header says
#: that the bias instability B is not written. Any other fitted component is named in a NOTE as left out.
KALIBR_KINDS = ("N", "LP", "K", "B")
#: Fewest samples :func:`characterize` accepts (an Allan curve needs a few decades of tau).
MIN_SAMPLES = 100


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


#: Most samples off its value that an axis may have and still be dead (all but a few samples constant). [samples]
NEAR_DEAD_SAMPLES = 10
#: Share of an axis's samples off its value below which a live axis gets a note (mostly constant). [1]
MOSTLY_CONSTANT_SHARE = 0.01


def _dead_note(kind, axis, moments, dead, notes):
    # a dead axis (a broken sensor, a column of zeros; or one of those with a few odd samples): reported as
    # such, the live axes analysed
    value = moments.dominant if moments.constant is None else moments.constant
    others = 0 if moments.constant is not None else moments.others
    dead[(kind.key, axis)] = DeadAxis(kind, axis, float(value), others)
    if not others:
        notes.append(f"{kind.key} {axis} is constant ({value:g} {kind.rate_unit} in every sample): a dead "
                     "axis, not analysed")
    else:
        notes.append(f"{kind.key} {axis} is constant but for {others} sample(s) ({value:g} {kind.rate_unit} in "
                     f"every other sample): a dead axis with glitches, not analysed")


def _is_dead(moments):
    """A constant axis, or one constant but for at most NEAR_DEAD_SAMPLES samples."""
    return moments.constant is not None or moments.others <= NEAR_DEAD_SAMPLES


def _mostly_constant_note(kind, axis, moments, n, notes):
    if moments.others < MOSTLY_CONSTANT_SHARE * n:
        notes.append(f"{kind.key} {axis}: all but {moments.others} of {n} samples are {moments.dominant:g} "
                     f"{kind.rate_unit}: the Allan deviation describes those few samples more than the sensor's "
                     "noise (coarse quantisation at rest, or a nearly dead axis)")


def _outlier_note(kind, axis, count, replaced, notes):
    if replaced:
        notes.append(f"{kind.key} {axis}: {count} spike sample(s) (single spikes, or glitches of up to "
                     f"{MAX_RUN} samples) replaced by the median of their neighbours")
    elif count:
        notes.append(
            f"{kind.key} {axis}: {count} spike sample(s) (single spikes, or glitches of up to {MAX_RUN} samples) "
            "found and kept (they inflate the short-tau Allan deviation; the outlier policy 'exclude' replaces "
            "them)"
        )


def _step_note(kind, axis, found, context):
    """A note per bias step found on an axis."""
    c = context
    for st in found.steps:
        t = float(np.asarray(c.times(np.array([st.index])))[0])
        c.notes.append(
            f"{kind.key} {axis}: a bias step at t = {t:.6g} s (sample {st.index + c.offset}) of {st.size:+.3g} "
            f"{kind.rate_unit} (+- {st.uncertainty:.2g}, {st.significance:.3g} robust sigmas of the noise): the "
            "Allan deviation reads a step as rate random walk (K)"
            + ("" if c.settings.steps == "split" else "; the step policy 'split' analyses the longest step-free "
               "segment"))


def _step_segment(kind, found, n, context):
    """With the step policy 'split', the longest segment free of every axis's steps (None: the whole), and the
    note that says so (None)."""
    cuts = sorted({st.index for f in found.values() for st in f.steps})
    if context.settings.steps != "split" or not cuts:
        return None, None
    edges = [0] + cuts + [n]
    start, stop = max(zip(edges[:-1], edges[1:]), key=lambda ab: ab[1] - ab[0])
    if stop - start < MIN_SAMPLES:
        raise InputError(
            f"{kind.key}: the longest segment free of bias steps has {stop - start} samples; an Allan analysis "
            f"needs at least {MIN_SAMPLES}",
            "analyse the whole log with {@steps=note}", file=context.path)
    return (start, stop), (
        f"{kind.key}: split at {len(cuts)} bias step(s); analysed the longest step-free segment, samples "
        f"{start + context.offset}..{stop - 1 + context.offset} ({stop - start} of {n})")


def _bias_steps(kind, found, segment, context):
    """The axis's BiasSteps for the JSON (the log's numbering)."""
    c = context
    index = np.array([st.index for st in found.steps], dtype=np.int64)
    return BiasSteps(
        policy=c.settings.steps, index=index + c.offset,
        time=np.asarray(c.times(index), dtype=np.float64) if index.size else np.zeros(0),
        size=np.array([st.size for st in found.steps]), uncertainty=np.array([st.uncertainty for st in found.steps]),
        significance=np.array([st.significance for st in found.steps]), unit=kind.rate_unit,
        threshold=found.threshold, block=found.block, searched=found.searched,
        segment=None if segment is None else (segment[0] + c.offset, segment[1] + c.offset))


def _guarded(kind, axis, path, compute):
    """``compute()``, a GyrolabError of the analysis said as the log's InputError naming the axis."""
    try:
        return compute()
    except GyrolabError as exc:
        if isinstance(exc, OptionError) or (isinstance(exc, InputError) and exc.file is not None):
            raise
        raise InputError(f"{kind.key} {axis}: {exc}", file=path) from None


def analyse_sensors(sensors, context):
    """Every axis of every sensor, whatever holds it (:mod:`gyrolab.characterize.records`): the one body of the
    analysis. First each axis's spikes (reported; replaced with policy "exclude") and bias steps (reported; with
    step policy "split" every axis of a sensor analysed on the longest segment free of that sensor's steps),
    then per axis its moments (a constant axis, or one constant but for a few samples, is dead and left out),
    saturation, Allan deviation, spectral lines and :func:`_axis_from_allan`. Fills the context's results; each
    axis's storage is let go after its turn.

    The work is two sets of calls across all the axes (:func:`gyrolab._threads.run_all`, ``context.threads``
    threads side by side): the spikes and steps; then the moments, and the Allan deviation and fit that wait for
    their axis's moments. What they found is then taken sensor by sensor and axis by axis, so that the notes,
    the results and the first failure (in the order one axis after the other meets it) are the same with any
    number of threads.
    """
    c = context
    c.progress(f"outliers: {', '.join(kind.key for kind, _ in sensors)}")
    axes = [(kind, axis, record) for kind, records in sensors for axis, record in records.items()]
    found = dict(zip([(kind.key, axis) for kind, axis, _ in axes], run_all(
        [partial(attempt, partial(_spikes_and_steps, kind, axis, record, c)) for kind, axis, record in axes],
        c.threads)))
    # per sensor the segment to analyse (its note and refusal said in their place below), and its records
    plans = []
    for kind, records in sensors:
        outcomes = [found[(kind.key, axis)] for axis in records]
        if any(o.error is not None for o in outcomes):  # raised below, in its place; nothing to analyse
            plans.append((None, {}))
            continue
        n = len(next(iter(records.values()))) if records else 0
        segment = attempt(lambda: _step_segment(kind, {a: o.value[2] for a, o in zip(records, outcomes)}, n, c))
        if segment.error is not None:
            plans.append((segment, {}))
        elif segment.value[0] is not None:
            plans.append((segment, {a: r.segment(*segment.value[0]) for a, r in records.items()}))
        else:
            plans.append((segment, records))
    c.progress("Allan deviation and fit: " + "; ".join(
        f"{kind.key} {', '.join(kept)} ({len(next(iter(kept.values())))} samples{c.mode_note})"
        for (kind, _), (_, kept) in zip(sensors, plans) if kept))
    todo = [(kind, axis, record) for (kind, _), (_, records) in zip(sensors, plans) for axis, record in records.items()]
    lengths = {(kind.key, axis): len(record) for kind, axis, record in todo}  # the records are let go
    work = _AxisWork(c, lengths)
    done = run_all([partial(attempt, partial(work.moments_of, kind, axis, record)) for kind, axis, record in todo]
                   + [partial(attempt, partial(work.analyse, kind, axis, record)) for kind, axis, record in todo],
                   c.threads)
    analysed = {(kind.key, axis): (m, a) for (kind, axis, _), m, a in zip(todo, done[:len(todo)], done[len(todo):])}
    for (kind, records), (segment, kept) in zip(sensors, plans):
        steps = _take_spikes(kind, records, found, c)
        cut, note = segment.get()
        if note is not None:
            c.notes.append(note)
        for axis in kept:
            work.take(kind, axis, lengths[(kind.key, axis)], analysed[(kind.key, axis)], steps[axis], cut)


def _spikes_and_steps(kind, axis, record, context):
    """An axis's spikes (replaced with the outlier policy "exclude") and then its bias steps."""
    settings = context.settings
    spikes = record.spikes(settings.outlier_threshold)
    replaced = bool(spikes.count and settings.outliers == "exclude")
    if replaced:
        _guarded(kind, axis, context.path, lambda: record.replace(spikes.index))
    return spikes, replaced, record.steps(spikes.index)


def _take_spikes(kind, records, found, context):
    """The spikes of a sensor's axes into the context (notes, outlier records), in the axes' order; their steps."""
    c = context
    steps = {}
    for axis in records:
        spikes, replaced, steps[axis] = found[(kind.key, axis)].get()
        _outlier_note(kind, axis, spikes.count, replaced, c.notes)
        if spikes.ambiguous:
            c.notes.append(f"{kind.key} {axis}: {spikes.ambiguous} first difference(s) lie within the streaming "
                           "check's bound of the spike threshold: the in-memory check could class them otherwise")
        if spikes.scale_bound is not None:
            c.scale_bounds[f"{kind.key} {axis}"] = spikes.scale_bound
        c.outliers[(kind.key, axis)] = Outliers(spikes.count, spikes.scale, spikes.index + c.offset,
                                                np.asarray(c.times(spikes.index)), replaced)
    return steps


class _AxisWork:
    """Per axis its moments (with the spectrum), then its Allan deviation and fit, which wait for the moments and
    are skipped on a dead axis; the moments of every axis are called first, so that no thread waits long."""

    def __init__(self, context, keys):
        # every axis's event and lists made here, before the threads start: made on first use by two threads at
        # once, an axis could get two events, and its Allan call wait on the one its moments never set
        self.c = context
        self.moments = {}
        self.ready = {key: threading.Event() for key in keys}
        self.said = {key: ([], [], []) for key in keys}  # notes, kalibr_notes, kalibr_said

    def moments_of(self, kind, axis, record):
        c, key = self.c, (kind.key, axis)
        try:
            self.moments[key] = record.moments(c.dt, lambda block: _pinned(kind, block, c.inferred))
        finally:
            self.ready[key].set()
        return self.moments[key]

    def analyse(self, kind, axis, record):
        c, key = self.c, (kind.key, axis)
        self.ready[key].wait()
        m = self.moments.get(key)
        if m is None or _is_dead(m):
            record.close()
            return None
        settings, said = c.settings, self.said[key]

        def allan_and_fit():
            result = noting_warnings(f"{kind.key} {axis}", said[0], lambda: record.allan(
                c.dt, settings.per_decade, settings.confidence))
            record.close()
            return _axis_from_allan(kind, axis, result, m.mean, m.std, settings, *said, m.spectrum.lines())

        return _guarded(kind, axis, c.path, allan_and_fit)

    def take(self, kind, axis, n, outcomes, steps, segment):
        """One axis's results and notes into the context, in their order; its failure raised."""
        c, key = self.c, (kind.key, axis)
        m = outcomes[0].get()
        if _is_dead(m):
            _dead_note(kind, axis, m, c.dead, c.notes)
            return
        axis_char = outcomes[1].get()
        _mostly_constant_note(kind, axis, m, n, c.notes)
        _step_note(kind, axis, steps, c)
        _saturation_note(kind, axis, m.pinned, c.notes)
        notes, kalibr_notes, kalibr_said = self.said[key]
        c.notes.extend(notes)
        c.kalibr_notes.extend(kalibr_notes)
        c.kalibr_said.extend(kalibr_said)
        c.axes[key] = replace(axis_char, bias_steps=_bias_steps(kind, steps, segment, c))


@dataclass
class _Context:
    """What :func:`analyse_sensors` reads (the log's settings, timing and numbering) and fills (the results)."""

    settings: object
    path: object
    inferred: dict
    dt: float
    offset: int  # the analysed segment's first sample in the log
    times: object  # index in the segment -> its time stamps [s]
    progress: object
    notes: list
    mode_note: str = ""
    threads: int = 1  # the axes computed side by side (gyrolab._threads.run_all)
    axes: dict = field(default_factory=dict)
    outliers: dict = field(default_factory=dict)
    kalibr_notes: list = field(default_factory=list)  # the comments of kalibr_imu.yaml
    kalibr_said: list = field(default_factory=list)  # what the terminal says of its values, if it is written
    dead: dict = field(default_factory=dict)
    scale_bounds: dict = field(default_factory=dict)


def _axis_from_allan(kind, axis, result, mean, std, settings, notes, kalibr_notes, kalibr_said, lines=()):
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

    fit, readoff = noting_warnings(label, notes, fit_and_read_off)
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
    # Kalibr: N and K in SI, never 0; an upper limit or a read-off written only with a note (file and terminal)
    k = axis_values(fit, result, label)
    kalibr_notes.extend(k.notes)
    kalibr_said.extend(f"kalibr_imu.yaml: {note}" for note in k.notes)
    left_out = [text for comp, text in kind.component_labels(fit).values()
                if comp.kind not in KALIBR_KINDS and comp.coefficient > 0]
    if left_out:
        kalibr_notes.append(f"{label}: the fitted model also holds {'; '.join(left_out)}, which Kalibr's white "
                            "noise + random walk model has no key for: left out")
    return AxisCharacterization(
        sensor=kind, axis=axis, mean=mean, std=std, allan=result, fit=fit,
        read_off=readoff, minimum=allan_minimum(result), tuning=tuning, tuning_note=tuning_note,
        kalibr_noise_density=kind.in_system("N", k.noise_density, "si")[0],
        kalibr_random_walk=kind.in_system("K", k.random_walk, "si")[0],
        random_walk_source=k.random_walk_source, noise_density_source=k.noise_density_source,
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
    steps="note",
    progress=None,
    davar=None,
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
        Single-sample spikes (:func:`gyrolab.spikes.find_outliers`) are always
        reported; ``"exclude"`` replaces each by the median of its nearest good
        neighbours (:func:`gyrolab.spikes.replace_outliers`) before the analysis.
    outlier_threshold : float, optional
        Spike threshold in robust standard deviations of the first difference,
        > 0 (default :data:`gyrolab.spikes.OUTLIER_THRESHOLD`, 8). [1]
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
        first-order Gauss-Markov term and a low-pass roll-off at short tau,
        keeps Q only where it lowers the selection criterion, and models the
        narrow spectral lines found in each axis's spectrum
        (:mod:`gyrolab.lines`).
    fit_tau_range : (float or None, float or None), optional
        Fit only the Allan points with tau in this range, e.g. ``(0.2, None)``
        to leave out the shortest cluster times where a sensor's anti-alias
        filter bends the curve; each end > 0, the lower below the upper. [s]
    steps : {"note", "split"}
        Bias steps (:func:`gyrolab.steps.find_steps`) are always reported
        (per axis in the JSON, and a note); ``"split"`` analyses every axis of
        a sensor on the longest segment free of that sensor's steps.
    progress : callable, optional
        Called with a short message at each stage.
    davar : gyrolab.characterize.davar.DavarRequest, optional
        Also each gyro axis's dynamic Allan deviation and stationarity verdict (held by the request).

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
    settings = settings_from(gaps, outliers, outlier_threshold, per_decade, confidence, method, terms, fit_tau_range,
                             steps)
    return _analyse(_Whole(log), settings, progress or _no_progress, davar)


def _analyse(log, settings, progress, davar=None):
    """The one front end of the analysis, whatever holds the log (:class:`_Whole`, :class:`_Spooled`): its
    timing's notes, the gap policy's segment, the length check, then :func:`analyse_sensors` and the
    Characterization."""
    notes = list(log.inferred.get("notes", [])) + list(log.timing.notes)
    _progress_timing(progress, log.timing)
    gap_handling = _gap_handling(log.timing, settings.gaps, notes, log.path, log.line_of)
    start, stop = gap_handling.segment or (0, log.n)
    _too_short(stop - start, gap_handling, log.path)
    dt, rate, times = log.select(gap_handling.segment)
    sensors = log.sensors()
    context = _Context(settings, log.path, log.inferred, dt, start, times, progress, notes, log.mode_note,
                       log.axis_threads(stop - start))
    if davar is not None:  # each gyro axis's dynamic Allan deviation, before its Allan pass (characterize.davar)
        sensors = davar.watch(sensors, context, log.temperature())
    analyse_sensors(sensors, context)
    if davar is not None:
        davar.finish()
    return _characterization(log.summary, gap_handling, stop - start, rate, [k for k, _ in sensors], context,
                             log.processing(context))


class _Whole:
    """A log read whole (an :class:`~gyrolab.io.ImuLog`, its timing checked on its stamps): its axes as
    :class:`~gyrolab.characterize.records.ArrayAxis` records; `owned`: the log is the analysis's own (read by
    :func:`characterize_path`), so the records may overwrite its samples."""

    mode_note = ""

    def __init__(self, log, owned=False):
        self.owned = owned
        self.log = self.part = log
        self.path, self.inferred, self.timing, self.line_of = log.path, log.inferred, log.timing, log.line_of
        self.n = log.n_samples
        self.summary = LogSummary(path=log.path, sha256=log.sha256, files=dict(log.files), format=log.format,
                                  topic=log.topic, inferred=log.inferred, timing=log.timing)

    def select(self, segment):
        """Analyse the samples ``segment`` (start, stop; None: all): their dt [s], rate [Hz] and index -> time [s]."""
        if segment:  # its timing measured on the segment's stamps (ImuLog.segment)
            self.part = self.log.segment(*segment)
        part = self.part
        stamps, dt = part.timestamps, part.dt

        def times(index):  # ImuLog.time at `index`, without making the whole arange(n) * dt
            return stamps[index] if stamps is not None else np.asarray(index) * dt

        return part.dt, part.sample_rate, times

    def sensors(self):
        """Each sensor and its axes' records, of the samples selected."""
        part = self.part
        own = self.owned
        return [(GYRO, {axis: ArrayAxis(x, own) for axis, x in part.gyro.items()})] + (
            [(ACCEL, {axis: ArrayAxis(x, own) for axis, x in part.accel.items()})] if part.accel else [])

    def processing(self, context):
        return {"mode": "in-memory"}

    def temperature(self):
        """The temperature of the samples selected [degC], or None."""
        return self.part.temperature

    @staticmethod
    def axis_threads(n):
        """Threads for the axes of `n` samples each: the idle cores (:func:`gyrolab._kernels.choose_threads`)."""
        return _kernels.choose_threads(n)


def _progress_timing(progress, t):
    progress(f"timing: {t.sample_rate:.6g} Hz, {t.n_gaps} gap(s), jitter {t.jitter_std:.3g} s")


def _characterization(summary, gap_handling, n, sample_rate, kinds, context, processing):
    """The Characterization from the axes analysed (both paths): the required-sensor check, Kalibr values."""
    axes, dead, progress = context.axes, context.dead, context.progress
    if kind_required := [k for k in kinds if k.required and not any(a.sensor is k for a in axes.values())]:
        kind = kind_required[0]
        raise InputError(
            f"every {kind.key} axis is constant ("
            + ", ".join(f"{a} = {d.value:g}" + (f" but for {d.others} sample(s)" if d.others else "")
                        for (k, a), d in dead.items() if k == kind.key)
            + f" {kind.rate_unit} in every sample): there is no noise to analyse",
            "check the columns and the units (a gyro at rest still shows noise)",
            file=summary.path,
        )
    progress("collecting results")
    per_kind = {kind.key: {a.axis: (a.kalibr_noise_density, a.kalibr_random_walk)
                           for a in axes.values() if a.sensor is kind} for kind in kinds}
    kalibr = kalibr_values(per_kind["gyro"], sample_rate, accel=per_kind.get("accel") or None,
                           rostopic=summary.topic or "/imu0")
    if not (missing := missing_keys(kalibr)):
        context.notes.extend(context.kalibr_said)
    else:
        context.notes.append(f"kalibr_imu.yaml not written: the log has no accelerometer (or its unit was not given), "
                             f"and Kalibr's reader refuses a file without {' and '.join(missing)}; the gyro's values "
                             "are in characterization.json (kalibr)")
    return Characterization(
        log=summary, gaps=gap_handling, samples=n, dt=context.dt, settings=context.settings,
        sensors=tuple(kinds), axes=axes, outliers=context.outliers, kalibr=kalibr,
        kalibr_comments=tuple(_kalibr_comments(summary, list(axes.values()), context.kalibr_notes)),
        notes=tuple(context.notes), dead=dead, processing=processing,
    )


# ---------------------------------------------------------------------------
# out of core: a log larger than memory

#: Share of the memory available that the automatic choice gives one in-memory run.
MEMORY_FRACTION = 0.5
#: Peak resident memory of an in-memory run per sample of the log, by format: the slope of
#: ``gyrolab characterize`` runs on logs of 10^6 and 4 x 10^6 samples (10^5 and 4 x 10^5 messages for a
#: ROS 1 bag) with a time column, 3 gyro and 3 accelerometer axes, measured as the child's ru_maxrss
#: (2026-12-22: Parquet 64, CSV 80; the bag's 469 of 2026-12-16; rounded up). A log with fewer columns
#: needs less. A bag's messages are Python objects while they are read; a raw log is assumed to cost
#: what a text table does. [bytes]
IN_MEMORY_BYTES_PER_SAMPLE = {"csv": 80, "parquet": 70, "ros": 470, "gyrolab-raw-log": 80}
#: Resident memory of the interpreter, the libraries and the plot, to which the per-sample cost adds
#: (the same runs' intercepts: Parquet 400 MB, CSV 266 MB). [bytes]
BASE_BYTES = 400 << 20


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
    limit = MEMORY_FRACTION * available_memory() if memory_limit is None else positive_option(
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
                      chunk_samples=CHUNK_SAMPLES, tmp_dir=None, progress=None, davar=None, **options):
    """Characterise the log at `path`: in memory, or out of core when it would not fit the memory budget.

    The same :class:`Characterization` as ``characterize(read_imu_log(path, ...))``
    either way (the JSON's ``processing`` says which path ran and why, see
    :func:`memory_plan`); out of core, the log is read once, in blocks
    (:func:`gyrolab.io.iter_imu_chunks`: Parquet by record batches, text tables
    in chunks, bags message by message), checked for gaps and jitter
    (:class:`gyrolab.streaming.TimingAccumulator`) and each axis spooled to an
    unnamed temporary file (:class:`gyrolab.streaming.AllanSpool`); then per
    axis, from its spool: spikes (:func:`gyrolab.spikes.streaming_outliers`,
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
    davar : gyrolab.characterize.davar.DavarRequest, optional
        As :func:`characterize`'s.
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
        log = _read_while_warming(lambda: read_imu_log(path, **read_options, axes=axes),
                                  _FIT_MODULES if options.get("method", "gmm") == "gmm" else ())
        progress(f"read {log.n_samples} samples, {len(log.gyro)} gyro axes, {len(log.accel)} accelerometer axes")
        # the log read here is the analysis's own: each axis's Allan pass may turn its samples into their sum
        char = _analyse(_Whole(log, owned=True), check_options(**options), progress, davar)
        return replace(char, processing=processing)
    progress(f"reading {path} out of core ({processing['reason']})")
    settings = check_options(**options)
    with ExitStack() as stack:
        log = _Spooled(Path(path), read_options, axes, chunk_samples, tmp_dir, progress, stack)
        char = _analyse(log, settings, progress, davar)
        return replace(char, processing={**processing, **char.processing})


#: What the default fit imports at its first call (the spectrum's FFT, the confidence intervals' and the J
#: test's chi-square tails): paid while the log is read. Not scipy.optimize: the GMM's search is compiled
#: (gyrolab._minimize), and only method "nnls" imports it, at its first fit.
_FIT_MODULES = ("scipy.fft", "scipy.special")


def _read_while_warming(read, modules=()):
    """``read()`` in a thread while this one pays numba's one-time start (:func:`gyrolab._kernels.warm_start`)
    and imports `modules`, which the analysis would pay right after: the read's decoding, conversion and
    hashing release the GIL.

    An interrupt (SIGINT, SIGTERM) that arrives during these imports lands right after them
    (:func:`gyrolab.outputs.deferred_signals`): an exception raised inside Python's import machinery can
    leave a module's import lock taken, and the reading thread, importing its own modules meanwhile
    (pandas, pyarrow), would wait for it for ever.
    """
    box = []
    reader = threading.Thread(target=lambda: box.append(attempt(read)), daemon=True, name="gyrolab-read")
    reader.start()
    with deferred_signals():
        _kernels.warm_start()
        for name in modules:
            importlib.import_module(name)
    while reader.is_alive():
        reader.join(0.1)  # a short wait, so that Ctrl-C reaches this thread at once
    return box[0].get()


def _chunk_axes(path, fmt, chunk, axes):
    """The gyro and accelerometer keys `axes` selects, as :meth:`gyrolab.io.ImuLog.select` selects them."""
    if axes is None:
        return list(chunk.gyro), list(chunk.accel), None
    probe = ImuLog(path=path, format=fmt, sha256="", gyro=chunk.gyro, timing=None, accel=chunk.accel).select(axes)
    return list(probe.gyro), list(probe.accel), probe.inferred["axes_selected"]


class _Spooled:
    """A log read once in blocks (:func:`gyrolab.io.iter_imu_chunks`, the reader of :func:`gyrolab.io.read_imu_log`),
    each axis spooled to a temporary file (:class:`gyrolab.streaming.AllanSpool`) and its stamps checked block
    by block (:class:`gyrolab.streaming.TimingAccumulator`, the verdict of :func:`gyrolab.timing.check_timing`):
    its axes as :class:`~gyrolab.characterize.records.SpooledAxis` records. The spools live as long as `stack`."""

    mode_note = ", out of core"

    def __init__(self, path, read_options, axes, chunk_samples, tmp_dir, progress, stack):
        chunks = iter_imu_chunks(path, chunk_samples=chunk_samples, **read_options)
        stack.callback(chunks.close)
        stated = read_options.get("sample_rate")
        self.timing_acc = self.time_spool = None
        self.spools, keys, selected = {}, None, None
        n = 0
        try:
            for chunk in chunks:
                if keys is None:
                    g, a, selected = _chunk_axes(path, chunks.format, chunk, axes)
                    keys = {GYRO.key: g, ACCEL.key: a}
                    for key, names in keys.items():
                        for axis in names:
                            self.spools[(key, axis)] = stack.enter_context(AllanSpool(tmp_dir))
                    if chunk.time is not None:
                        self.time_spool = stack.enter_context(AllanSpool(tmp_dir))
                        self.timing_acc = TimingAccumulator(stated, file=path, line_of=chunks.line_of,
                                                            stamps=self.time_spool.read)
                if chunk.time is not None:
                    self.timing_acc.add(chunk.time)
                    self.time_spool.add(chunk.time)
                for kind, arrays in ((GYRO, chunk.gyro), (ACCEL, chunk.accel)):
                    for axis in keys[kind.key]:
                        self.spools[(kind.key, axis)].add(arrays[axis])
                n += len(chunk)
                if n % (1 << 24) < len(chunk):
                    progress(f"read {n} samples")
            if keys is None:  # the readers refuse an empty log; a reader that does not is refused here
                raise InputError("has no samples", "give a log with samples", file=path)
            sha, files = chunks.files()
            self.timing = self.timing_acc.report() if self.timing_acc is not None else uniform_timing(
                n, positive_option("sample_rate", stated, "Hz"))
        except InputError as exc:
            raise chunks.timing_error(exc) from None  # a refusal of the stamps in the format's words
        self.path, self.keys, self.n, self.line_of = path, keys, n, chunks.line_of
        self.inferred = chunks.inferred if selected is None else {**chunks.inferred, "axes_selected": selected}
        progress(f"read {n} samples, {len(keys[GYRO.key])} gyro axes, {len(keys[ACCEL.key])} accelerometer axes")
        self.summary = LogSummary(path=path, sha256=sha, files=files, format=chunks.format, topic=chunks.topic,
                                  inferred=self.inferred, timing=self.timing)
        self.start, self.stop = 0, n

    def select(self, segment):
        """As :meth:`_Whole.select`: a segment's dt from the stamps kept at the ends of the gap-free segments."""
        dt, rate = self.timing.dt, self.timing.sample_rate
        if segment:  # as ImuLog.segment: the timing measured on the segment's stamps
            self.start, self.stop = segment
            dt = self.timing_acc.segment_dt(*segment)
            rate = 1.0 / dt
        start, spool = self.start, self.time_spool

        def times(index):
            if spool is None:
                return index * dt  # ImuLog.time without stamps: arange(n) * dt
            return np.array([spool.read(i, i + 1)[0] for i in (index + start).tolist()])

        return dt, rate, times

    def sensors(self):
        kinds = [GYRO] + ([ACCEL] if self.keys[ACCEL.key] else [])
        return [(kind, {axis: SpooledAxis(self.spools[(kind.key, axis)], self.start, self.stop)
                        for axis in self.keys[kind.key]}) for kind in kinds]

    @staticmethod
    def temperature():
        """None: the blocks' temperature is not spooled (a flight log read out of core has no temperature trace)."""
        return None

    @staticmethod
    def axis_threads(n):
        """One: the spooled axes take their turns, so that one axis's scratch memory and disk are held at a time."""
        return 1

    def processing(self, context):
        return {"passes": (
            "the log read once, in blocks of samples; each axis spooled to a temporary file, from which its spikes "
            "(3 passes), moments (1) and Allan deviation (3) were computed"),
            "timing_median_bound_s": self.timing_acc.hist.median()[1] if self.timing_acc is not None else 0.0,
            "spike_robust_sigma_bound": context.scale_bounds,
            "bounds_meaning": "the median interval and each axis's robust sigma of spikes come from histograms of "
                              "exact counts: the in-memory values lie within these bounds of those reported"}

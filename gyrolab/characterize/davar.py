"""The dynamic Allan deviation of a characterisation (``gyrolab characterize LOG --davar``): per gyro axis,
the Allan deviation in a sliding window (:func:`gyrolab.allan.dynamic.dynamic_allan_of_windows`) of the
samples the analysis reads, and a verdict on whether the record is stationary
(:func:`gyrolab.allan.dynamic.stationarity`), for ``davar.json`` and ``davar.png``.

A :class:`DavarRequest` given to :func:`gyrolab.characterize.characterize_path` (or
:func:`~gyrolab.characterize.characterize`) watches each gyro axis's record
(:mod:`gyrolab.characterize.records`) and, just before its Allan pass (which consumes a spooled axis),
reads the windows from it: slices of the array in memory, the same samples read back from the spool out
of core (so both paths give the same numbers). Without a request nothing here runs or is imported.
"""

from __future__ import annotations

import json
import math

import numpy as np

from .. import __version__
from ..allan import allan_deviation
from ..allan.dynamic import FALSE_ALARM, dynamic_allan_of_windows, stationarity
from ..errors import OptionError, ParameterText
from ..streaming import streaming_allan
from .options import positive_option
from .records import READ_BACK_SAMPLES, SpooledAxis
from .sensors import GYRO

__all__ = ["DEFAULT_WINDOW_SHARE", "WHOLE_WINDOW_SAMPLES", "DavarRequest", "check_davar_options",
           "davar_document", "davar_figure_of", "davar_json_text",
           "verdict_note"]

#: Default window: this share of the samples analysed; the default step is half the window. [1]
DEFAULT_WINDOW_SHARE = 0.1
#: Longest window read from a spool as one array (16 MiB, and its Allan pass's few copies of it); a longer one
#: goes through :func:`gyrolab.streaming.streaming_allan` in blocks (a temporary file of 8 bytes per sample),
#: so that a log larger than memory stays in bounded memory (equal to rounding: 1e-9 relative, as
#: :mod:`gyrolab.streaming` states). [samples]
WHOLE_WINDOW_SAMPLES = 1 << 21


def check_davar_options(window=None, step=None):
    """The window and step of a :class:`DavarRequest`, checked (None: the default).

    Parameters
    ----------
    window, step : float or None
        [s]

    Returns
    -------
    (float or None, float or None)

    Raises
    ------
    OptionError
        Not a positive finite number; naming ``davar_window`` or ``davar_step``.
    """
    window = None if window is None else positive_option("davar_window", window, "s")
    step = None if step is None else positive_option("davar_step", step, "s")
    return window, step


class DavarRequest:
    """Ask :func:`gyrolab.characterize.characterize_path` for the dynamic Allan deviation of every gyro axis.

    Parameters
    ----------
    window : float, optional
        Window length; default :data:`DEFAULT_WINDOW_SHARE` of the samples analysed. [s]
    step : float, optional
        Spacing of the windows; default half the window. [s]
    false_alarm : float, default :data:`gyrolab.allan.dynamic.FALSE_ALARM`
        Family false-alarm rate of the stationarity verdict. [1]
    tmp_dir : str or Path, optional
        Folder of the temporary file of a window longer than :data:`WHOLE_WINDOW_SAMPLES` out of core.
    whole_window_samples : int, default :data:`WHOLE_WINDOW_SAMPLES`
        Longest window read from a spool as one array. [samples]

    Attributes
    ----------
    axes : dict of str to gyrolab.allan.dynamic.DynamicAllan
        Per gyro axis analysed, after the run; times from the first sample analysed.
    verdicts : dict of str to gyrolab.allan.dynamic.Stationarity
    temperature : ndarray or None
        The temperature of the samples analysed, where the log records one (in memory). [degC]
    dt : float or None
        Sample period. [s]
    """

    def __init__(self, window=None, step=None, *, false_alarm=FALSE_ALARM, tmp_dir=None,
                 whole_window_samples=WHOLE_WINDOW_SAMPLES):
        self.window, self.step = check_davar_options(window, step)
        self.false_alarm = float(false_alarm)
        self.tmp_dir = tmp_dir
        self.whole_window_samples = int(whole_window_samples)
        self.axes, self.verdicts = {}, {}
        self.temperature = self.dt = None
        self._notes = self._confidence = None
        self._order, self._said = [], {}

    def watch(self, sensors, context, temperature=None):
        """The hook of the analysis: `sensors` (``[(kind, {axis: record})]``) with each gyro record watched.

        Parameters
        ----------
        sensors : list of (SensorKind, dict)
            As the pipeline's log object gives them.
        context : object
            The analysis context: its ``dt`` [s], ``notes`` (list, appended to by :meth:`finish`) and
        ``settings.confidence``.
        temperature : ndarray or None
            The temperature of the samples analysed. [degC]

        Returns
        -------
        list of (SensorKind, dict)
        """
        self.axes, self.verdicts, self._said = {}, {}, {}
        self.dt, self.temperature = float(context.dt), temperature
        self._notes, self._confidence = context.notes, float(context.settings.confidence)
        self._order = [axis for kind, records in sensors if kind is GYRO for axis in records]
        return [(kind, {axis: _Watched(record, axis, self, 0) for axis, record in records.items()})
                if kind is GYRO else (kind, records) for kind, records in sensors]

    def compute(self, axis, record, offset):
        """The dynamic Allan deviation and the verdict of one axis's `record`, which starts `offset` samples
        after the first sample analysed; a note (said by :meth:`finish`) where the verdict says non-stationary
        or cannot be given. Axes may be computed in threads side by side: each writes its own keys."""
        dt, n = self.dt, len(record)
        window = self.window if self.window is not None else DEFAULT_WINDOW_SHARE * n * dt
        step = self.step if self.step is not None else 0.5 * window
        n_win = int(round(window / dt))
        if not 8 <= n_win <= n:
            raise OptionError("davar_window", f"{{@davar_window}} must be from 8 samples ({8 * dt:g} s) to the "
                                              f"{n * dt:g} s analysed ({n} samples), got {window:g} s")
        if round(step / dt) < 1:
            raise OptionError("davar_step", f"{{@davar_step}} must be one sample ({dt:g} s) or more, got {step:g} s")
        d = dynamic_allan_of_windows(self._allan_of(record), n, dt, window, step, confidence=self._confidence)
        if offset:
            d = _shifted(d, offset * dt)
        verdict = stationarity(d, self.false_alarm)
        self.axes[axis], self.verdicts[axis] = d, verdict
        self._said[axis] = verdict_note(f"{GYRO.key} {axis}", d, verdict, GYRO.rate_unit)

    def finish(self):
        """After the analysis: the axes in the log's order (they may be computed side by side), and the
        verdicts' notes appended to the analysis's notes in that order."""
        done = [a for a in self._order if a in self.axes]
        self.axes = {a: self.axes[a] for a in done}
        self.verdicts = {a: self.verdicts[a] for a in done}
        self._notes.extend(self._said[a] for a in done if self._said[a] is not None)

    def _allan_of(self, record):
        dt, confidence = self.dt, self._confidence
        if not isinstance(record, SpooledAxis):
            x = record.x
            return lambda a, b, taus: allan_deviation(x[a:b], dt, taus, confidence=confidence)
        spool, first = record.spool, record.start

        def allan_of(a, b, taus):
            if b - a <= self.whole_window_samples:  # the same samples as in memory: the same numbers
                return allan_deviation(spool.read(first + a, first + b), dt, taus, confidence=confidence)
            return streaming_allan(spool.blocks(first + a, first + b, READ_BACK_SAMPLES), dt, taus,
                                   confidence=confidence, tmp_dir=self.tmp_dir)

        return allan_of


class _Watched:
    """A record (:mod:`gyrolab.characterize.records`) whose dynamic Allan deviation is taken just before its
    Allan pass; everything else is the record's own. `offset`: its first sample after the first analysed."""

    def __init__(self, record, axis, request, offset):
        self._record, self._axis, self._request, self._offset = record, axis, request, offset

    def __len__(self):
        return len(self._record)

    def __getattr__(self, name):
        return getattr(self._record, name)

    def segment(self, start, stop):
        return _Watched(self._record.segment(start, stop), self._axis, self._request, self._offset + start)

    def allan(self, *args, **kwargs):
        self._request.compute(self._axis, self._record, self._offset)
        return self._record.allan(*args, **kwargs)


def _shifted(d, seconds):
    from dataclasses import replace

    return replace(d, time=d.time + seconds)


def verdict_note(label, d, verdict, unit):
    """The one-line note of a verdict that is not "stationary" (None for a stationary record).

    Parameters
    ----------
    label : str
        E.g. ``"gyro x"``.
    d : gyrolab.allan.dynamic.DynamicAllan
    verdict : gyrolab.allan.dynamic.Stationarity
    unit : str
        The rate's unit.

    Returns
    -------
    str or gyrolab.errors.ParameterText or None
    """
    if verdict.stationary is None:
        return ParameterText(
            f"{label}: the dynamic Allan deviation has {verdict.windows.size} window(s) that do not overlap, too "
            "few for a stationarity verdict; a shorter {@davar_window} gives more")
    if verdict.stationary:
        return None
    k = verdict.worst
    column = d.deviation[verdict.windows, k]
    hi, lo = int(np.argmax(column)), int(np.argmin(column))
    t = d.time[verdict.windows]
    return (f"{label}: not stationary: at tau {d.tau[k]:.4g} s the Allan deviation moves across {column.size} "
            f"disjoint windows of {d.window:g} s from {column[lo]:.3g} (t = {t[lo]:.4g} s) to {column[hi]:.3g} "
            f"{unit} (t = {t[hi]:.4g} s), more than their intervals allow (Bartlett's test, p = "
            f"{verdict.p_value[k]:.2g} < {verdict.false_alarm:g} / {verdict.tested} taus): the noise changes over the "
            "log (a warm-up, a drift), and the whole log's Allan curve and fit average over it (davar.json, "
            "davar.png)")


def _floats(a):
    """Nested lists of floats, a non-finite value as None (JSON has no NaN)."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 0:
        v = float(a)
        return v if math.isfinite(v) else None
    return [_floats(row) for row in a]


def davar_document(request, char):
    """davar.json's content: per gyro axis the windows' deviations with intervals, and the verdict.

    Parameters
    ----------
    request : DavarRequest
        After the run.
    char : Characterization

    Returns
    -------
    dict
    """
    unit = GYRO.rate_unit.replace("/", "_")
    axes = {}
    for axis, d in request.axes.items():
        axes[axis] = {
            "tau_s": _floats(d.tau), "m": d.m.tolist(), "window_centre_s": _floats(d.time),
            f"deviation_{unit}": _floats(d.deviation), f"ci_low_{unit}": _floats(d.ci_low),
            f"ci_high_{unit}": _floats(d.ci_high), "edf": _floats(d.edf[0]),
            "alpha": None if d.alpha is None else d.alpha.tolist(),
            "stationarity": request.verdicts[axis].to_dict(d.tau),
        }
    first = next(iter(request.axes.values()), None)
    return {
        "gyrolab_version": __version__, "log": char.log.path.name, "sha256": char.log.sha256,
        "what": "the overlapping Allan deviation of each window (Galleani & Tavella 2009), [window][tau]",
        "window_s": None if first is None else first.window, "step_s": None if first is None else first.step,
        "dt_s": request.dt, "confidence": request._confidence, "unit": GYRO.rate_unit,
        "time_origin": "window_centre_s counts from the first sample analysed (the log's first, or the first of "
                       "its segment analysed)",
        "edf_meaning": "one value per tau, shared by the windows (they are equally long and take one noise type: "
                       "alpha, the most frequent of the windows' own)",
        "axes": axes,
    }


def davar_json_text(request, char):
    """davar.json's text (:func:`davar_document`)."""
    return json.dumps(davar_document(request, char), indent=2, allow_nan=False) + "\n"


def davar_figure_of(request):
    """davar.png's figure: :func:`gyrolab.thermal_plot.davar_figure` of the request's axes, over the
    temperature where the log records one."""
    from ..thermal_plot import davar_figure

    temperature = request.temperature
    time = None if temperature is None else np.arange(len(temperature)) * request.dt
    titles = {}
    for axis, v in request.verdicts.items():
        if v.stationary is False:
            titles[axis] = f"not stationary (p = {v.p_value[v.worst]:.2g} at tau {request.axes[axis].tau[v.worst]:.3g} s)"
    return davar_figure(request.axes, time, temperature, verdicts=titles)

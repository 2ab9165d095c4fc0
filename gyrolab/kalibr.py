"""The IMU noise file of Kalibr (``imu.yaml``) from gyrolab's noise-term fits.

Kalibr, and the visual-inertial tools that read its files, describe each
sensor axis by two continuous-time white-noise strengths (Kalibr wiki, "IMU
Noise Model"):

===============================  ==================  =================================
key                              unit                gyrolab term (IEEE Std 952)
===============================  ==================  =================================
``gyroscope_noise_density``      rad/s/sqrt(Hz)      N, angle random walk
``gyroscope_random_walk``        rad/s^2/sqrt(Hz)    K, rate random walk
``accelerometer_noise_density``  m/s^2/sqrt(Hz)      N of the accelerometer (velocity random walk)
``accelerometer_random_walk``    m/s^3/sqrt(Hz)      K of the accelerometer
``update_rate``                  Hz                  sample rate
``rostopic``                     -                   the IMU topic
===============================  ==================  =================================

The random walk is the *rate random walk* K (the bias as Brownian motion), not
the bias instability B: a common mistake is to write B there. Noise densities
are the continuous-time values (a per-sample standard deviation would be
``N * sqrt(update_rate)``, the other common mistake).

Kalibr's file holds one value per sensor, not per axis: gyrolab writes the
largest of the axes (the conservative choice) and lists all of them in a
comment. Users of Kalibr often inflate these values to cover what the model
leaves out (vibration, temperature, discretisation); gyrolab writes the values
measured in the log, unmodified, and says so in the file. Kalibr needs a positive number for every key: no value is ever written as 0,
and an upper limit is never written as if it were a measurement. Where the fit
does not see a term (a random walk in a log too short to show one, a white
noise the fit could not separate), :func:`axis_values` takes the fit's
one-sided 95 % upper limit for it and a note that says so, for the file's
comments and for the terminal. Kalibr's reader (``kalibr_common/ConfigReader.py``,
``ImuParameters``) refuses a file without the accelerometer keys; a gyro-only
log therefore gets no file unless the accelerometer's values are given
(:func:`kalibr_values`, `accel_given`): :func:`missing_keys` names what is
missing, and a writer writes the file only when nothing is (a placeholder
would be a number Kalibr uses as if it had been measured). Every
comment line is escaped (:func:`comment_text`): a log's name with a newline or
another control character never breaks the YAML.
"""

from __future__ import annotations

import math
import unicodedata
from dataclasses import dataclass

import numpy as np
import yaml

from .errors import GyrolabError
from .outputs import atomic_write_text

__all__ = ["KALIBR_KEYS", "KalibrAxis", "axis_values", "comment_text", "kalibr_values", "kalibr_yaml_text",
           "missing_keys", "write_kalibr_yaml", "rrw_long_tau_readoff", "arw_short_tau_readoff"]

#: The keys of Kalibr's imu.yaml with their units.
KALIBR_KEYS = {
    "accelerometer_noise_density": "m/s^2/sqrt(Hz)",
    "accelerometer_random_walk": "m/s^3/sqrt(Hz)",
    "gyroscope_noise_density": "rad/s/sqrt(Hz)",
    "gyroscope_random_walk": "rad/s^2/sqrt(Hz)",
    "rostopic": "",
    "update_rate": "Hz",
}
#: What an accelerometer's values given by the user (not measured in the log) are called in the file.
GIVEN = "given by the user, not measured in this log"


def missing_keys(values):
    """The keys of :data:`KALIBR_KEYS` that `values` lacks (Kalibr's reader refuses a file without any of them).

    Parameters
    ----------
    values : dict
        From :func:`kalibr_values`.

    Returns
    -------
    tuple of str
    """
    return tuple(key for key in KALIBR_KEYS if key not in values)


def comment_text(text):
    """A line for a YAML comment: every control, line- or paragraph-separator character (YAML's line breaks
    include NEL, LS and PS; PyYAML's too) and the byte-order mark escaped as ``\\n``, ``\\x1b``, ``\\u2028``,
    so the comment stays one line whatever a log's name holds.

    Parameters
    ----------
    text : str

    Returns
    -------
    str
    """
    out = []
    for ch in str(text):
        if ch == "\t" or not (unicodedata.category(ch) in ("Cc", "Zl", "Zp") or ch == "\ufeff"):
            out.append(ch)
        elif ch in "\n\r":
            out.append("\\n" if ch == "\n" else "\\r")
        else:
            out.append(f"\\x{ord(ch):02x}" if ord(ch) < 0x100 else f"\\u{ord(ch):04x}")
    return "".join(out)


@dataclass(frozen=True)
class KalibrAxis:
    """What one axis gives Kalibr, in the fit's base units (see :func:`axis_values`).

    Attributes
    ----------
    noise_density, random_walk : float
        N and K written, > 0. [rate unit/sqrt(s)], [rate unit/s/sqrt(s)]
    noise_density_source, random_walk_source : str
        ``"fit"``, or what was written instead (an upper limit, a read-off).
    notes : tuple of str
        One line per value that is not a measurement (or not significant), for the file's comments and for
        the terminal.
    """

    noise_density: float
    random_walk: float
    noise_density_source: str
    random_walk_source: str
    notes: tuple = ()

    @property
    def noise_density_is_upper_limit(self):
        """Whether the noise density written is an upper limit, not a measurement."""
        return self.noise_density_source.startswith("upper limit")

    @property
    def random_walk_is_upper_limit(self):
        """Whether the random walk written is an upper limit, not a measurement."""
        return self.random_walk_source.startswith("upper limit")


#: Where a value is an upper limit, its source starts so (:attr:`KalibrAxis.random_walk_is_upper_limit`).
_UPPER = "upper limit (one-sided 95 %) of the fit: no {what} seen; an upper limit, not a measurement"


def axis_values(fit, result, label=""):
    """N and K of one axis for Kalibr: the fit's values where it sees them, else what Kalibr can be given.

    Kalibr needs a positive number for each. A term the fit does not see (value 0 or None) gets its
    one-sided 95 % upper limit (method "gmm") and a note saying that it is a limit, not a measurement;
    without a limit (methods "nnls", "ols"), a read-off from the curve (:func:`rrw_long_tau_readoff`,
    :func:`arw_short_tau_readoff`) and a note saying that it is one. A term seen but not significant
    (below 2 sigma, with an upper limit beside its value) keeps its value, with a note giving its limit.

    Parameters
    ----------
    fit : gyrolab.allan.NoiseFit
        The axis's fit. [base units of its rate unit]
    result : gyrolab.allan.AllanResult
        The Allan deviation it was fitted to (for the read-offs).
    label : str
        The axis's name in the notes, e.g. ``"gyro x"``.

    Returns
    -------
    KalibrAxis

    Raises
    ------
    GyrolabError
        Where neither the fit nor the curve gives a positive finite number.
    """
    notes = []
    prefix = f"{label}: " if label else ""
    written = {}
    for symbol, what, readoff in (("N", "white noise (noise density)", arw_short_tau_readoff),
                                  ("K", "random walk", rrw_long_tau_readoff)):
        term = fit.terms.get(symbol)
        value = None if term is None else term.value
        limit = None if term is None else term.upper_limit
        if value is not None and value > 0:
            source = "fit"
            if limit is not None:
                notes.append(f"{prefix}the {what} is not significant (below 2 sigma): wrote the fitted value; "
                             f"its one-sided 95 % upper limit is {limit / value:.3g} x that value")
        elif limit is not None and limit > 0:
            value, source = limit, _UPPER.format(what=what)
            notes.append(f"{prefix}no {what} seen: wrote its one-sided 95 % upper limit, an upper limit, not a "
                         "measured value")
        else:
            value = readoff(result)
            source = (f"read-off from the curve ({readoff.__name__}; the fit found no {what}); not a bound "
                      "at a stated confidence")
            notes.append(f"{prefix}no {what} in the fit: wrote a read-off from the curve instead (a read-off, "
                         "not a measurement; method 'gmm' gives an upper limit)")
        if not (math.isfinite(value) and value > 0):
            raise GyrolabError(f"{prefix}no positive number for Kalibr's {what}: the fit gives none and the curve's "
                               f"read-off is {value!r}")
        written[symbol] = (float(value), source)
    return KalibrAxis(written["N"][0], written["K"][0], written["N"][1], written["K"][1], tuple(notes))


def arw_short_tau_readoff(result):
    """A read-off of the largest angle random walk N the curve allows: ``min over tau of sqrt(tau) sigma_hi(tau)``.

    The Allan variance of independent noises is at least that of the white part, ``N**2 / tau``
    (IEEE Std 952-1997, C.1.2), at taus well above a low-pass's time constant (below it the filtered
    white noise adds less); like :func:`rrw_long_tau_readoff` it is a read-off, NOT a bound at a stated
    confidence. Used only where a fit without upper limits finds no white noise.

    Parameters
    ----------
    result : gyrolab.allan.AllanResult
        The Allan deviation of the rate. [rate unit]

    Returns
    -------
    float
        In the rate unit times sqrt(s) (e.g. deg/s/sqrt(Hz)).
    """
    tau = np.asarray(result.tau, dtype=np.float64)
    hi = np.asarray(result.ci_high, dtype=np.float64)
    above = tau >= _READOFF_FROM * tau.min()  # above a DLPF's time constant (< 5 % low for T <= 3 samples)
    return float(np.min(np.sqrt(tau[above]) * hi[above])) if above.any() else float(np.sqrt(tau[-1]) * hi[-1])


#: The N read-off uses the taus from this many times the shortest on.
_READOFF_FROM = 100.0


def rrw_long_tau_readoff(result):
    """A read-off of the largest rate random walk K the longest cluster times allow.

    The Allan variance of a sum of independent noises is, in expectation, at
    least that of its rate random walk, ``K**2 tau / 3`` (IEEE Std 952-1997,
    C.1.4), at every tau; this returns ``min over tau of sqrt(3 sigma_hi(tau)**2
    / tau)`` with the upper end ``sigma_hi`` of each point's confidence
    interval. It is a read-off, NOT a bound at a stated confidence: the
    minimum over many noisy points falls below the truth often (4 of 10 seeds
    in issue 9's check). Used only where a fit without upper limits (methods
    "nnls", "ols") finds no rate random walk and a consumer such as Kalibr
    needs a positive number; method "gmm" gives a one-sided 95 % upper limit
    instead (:attr:`gyrolab.allan.NoiseTerm.upper_limit`).

    Parameters
    ----------
    result : gyrolab.allan.AllanResult
        The Allan deviation of the rate. [rate unit]

    Returns
    -------
    float
        The read-off, in the rate unit per sqrt(s) (e.g. deg/s/sqrt(s)).
    """
    tau = np.asarray(result.tau, dtype=np.float64)
    hi = np.asarray(result.ci_high, dtype=np.float64)
    return float(np.min(np.sqrt(3.0 * hi * hi / tau)))


def kalibr_values(gyro, update_rate, *, accel=None, rostopic="/imu0", accel_given=None):
    """Kalibr's imu.yaml values, one per sensor, from per-axis noise terms.

    Parameters
    ----------
    gyro : dict of str to (float, float)
        Per gyro axis, (N [rad/s/sqrt(Hz)], K [rad/s^2/sqrt(Hz)]).
    update_rate : float
        Sample rate. [Hz]
    accel : dict of str to (float, float), optional
        Per accelerometer axis, (N [m/s^2/sqrt(Hz)], K [m/s^3/sqrt(Hz)]).
    rostopic : str
        The IMU topic.
    accel_given : (float, float), optional
        The accelerometer's noise density [m/s^2/sqrt(Hz)] and random walk
        [m/s^3/sqrt(Hz)] from elsewhere (a datasheet, another log), each > 0,
        for a log without an accelerometer; refused beside `accel`.

    Returns
    -------
    dict
        Kalibr's keys (:data:`KALIBR_KEYS`), each the largest over the axes.
        The accelerometer keys are left out when neither `accel` nor
        `accel_given` is given (:func:`missing_keys` names them: Kalibr's
        reader refuses such a file).
    """
    if not gyro:
        raise GyrolabError("kalibr_values needs the gyro's noise terms of at least one axis")
    values = {}
    if accel and accel_given is not None:
        raise GyrolabError("the log has an accelerometer: its measured values are written, not accel_given")
    if accel_given is not None:
        given = tuple(accel_given)
        if len(given) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in given):
            raise GyrolabError("accel_given must be two numbers > 0: the accelerometer's noise density "
                               f"[m/s^2/sqrt(Hz)] and random walk [m/s^3/sqrt(Hz)], got {accel_given!r}")
        accel = {"given": given}
    if accel:
        values["accelerometer_noise_density"] = _max(v[0] for v in accel.values())
        values["accelerometer_random_walk"] = _max(v[1] for v in accel.values())
    values["gyroscope_noise_density"] = _max(v[0] for v in gyro.values())
    values["gyroscope_random_walk"] = _max(v[1] for v in gyro.values())
    values["rostopic"] = str(rostopic)
    # 9 significant digits: a rate from float time stamps (99.99999999995) reads as what it is (100).
    values["update_rate"] = float(f"{float(update_rate):.9g}")
    return values


def _max(values):
    vals = [float(v) for v in values]
    for v in vals:
        if not math.isfinite(v) or v < 0:
            raise GyrolabError(f"a Kalibr noise value must be finite and >= 0, got {v}")
    return max(vals)


def kalibr_yaml_text(values, comments=()):
    """The text of a Kalibr imu.yaml: comment lines, then the keys with their units.

    Parameters
    ----------
    values : dict
        From :func:`kalibr_values`.
    comments : sequence of str
        Lines written as ``# ...`` comments at the top, each escaped by
        :func:`comment_text` (a newline in a log's name stays in its line).

    Returns
    -------
    str
        Check :func:`missing_keys` first: a file without every key of
        :data:`KALIBR_KEYS` is one Kalibr's reader refuses.
    """
    lines = [f"# {comment_text(c)}".rstrip() for c in comments]
    for key, value in values.items():
        text = yaml.safe_dump({key: value}, default_flow_style=False, sort_keys=False).strip()
        unit = KALIBR_KEYS.get(key, "")
        lines.append(f"{text:<48s} # [{unit}]" if unit else text)
    return "\n".join(lines) + "\n"


def write_kalibr_yaml(path, values, comments=()):
    """Write a Kalibr imu.yaml, in one step (:func:`gyrolab.outputs.atomic_write_text`).

    Parameters
    ----------
    path : str or Path
        The file to write.
    values : dict
        From :func:`kalibr_values`.
    comments : sequence of str
        Comment lines for the top of the file.

    Returns
    -------
    Path
    """
    return atomic_write_text(path, kalibr_yaml_text(values, comments))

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
measured in the log, unmodified, and says so in the file. Where the fit sees
no random walk (a log too short to show one), gyrolab writes the fit's
one-sided 95 % upper limit for it and says in the file that it is an upper
limit, not a measurement.
"""

from __future__ import annotations

import math

import numpy as np
import yaml

from .errors import GyrolabError
from .outputs import atomic_write_text

__all__ = ["KALIBR_KEYS", "kalibr_values", "kalibr_yaml_text", "write_kalibr_yaml", "rrw_long_tau_readoff"]

#: The keys of Kalibr's imu.yaml with their units.
KALIBR_KEYS = {
    "accelerometer_noise_density": "m/s^2/sqrt(Hz)",
    "accelerometer_random_walk": "m/s^3/sqrt(Hz)",
    "gyroscope_noise_density": "rad/s/sqrt(Hz)",
    "gyroscope_random_walk": "rad/s^2/sqrt(Hz)",
    "rostopic": "",
    "update_rate": "Hz",
}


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


def kalibr_values(gyro, update_rate, *, accel=None, rostopic="/imu0"):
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

    Returns
    -------
    dict
        Kalibr's keys (:data:`KALIBR_KEYS`), each the largest over the axes.
        The accelerometer keys are left out when `accel` is None.
    """
    if not gyro:
        raise GyrolabError("kalibr_values needs the gyro's noise terms of at least one axis")
    values = {}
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
        Lines written as ``# ...`` comments at the top.

    Returns
    -------
    str
    """
    lines = [f"# {c}".rstrip() for c in comments]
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

"""The paper's gyro error model (eqs. 1-6) and the sensors' datasheet constants.

Per axis k in {x, y, z} the paper writes the measurement error as (eq. 1)

    N_k = A_k + B_k * w_k

with A the zero-rate (bias) drift, B the scale-factor error and w the true rate.
The bias drift splits into a constant, a random and a temperature part (eq. 2),
``A_k = A_k0 + i_k + dA_t``; the datasheet's temperature coefficient gives
``dA_t = (t - 25) * 0.1`` (eq. 3), its 0.2 % non-linearity lets B be taken as 0,
and its linear-acceleration sensitivity adds ``0.1 * a_k`` (eq. 4). Together
(eq. 5), in deg/s:

    N_k = A_k0 + (t - 25) * 0.1 + i_k + 0.1 * a_k

A static record splits into its constant zero-offset J and a zero-mean random
part S (eq. 6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validate import as_samples
from .errors import InputError

__all__ = [
    "GyroSpec",
    "MPU3050",
    "AccelSpec",
    "ADXL345",
    "Thermometer",
    "MPU3050_THERMOMETER",
    "sample_period_us",
    "ZeroOffset",
    "counts_to_rate",
    "rate_to_counts",
    "drift_error",
    "temperature_polynomial",
    "apply_drift",
    "compensate",
    "split_zero_offset",
]


@dataclass(frozen=True)
class GyroSpec:
    """A gyro's datasheet constants used by the drift model (eqs. 3-5).

    Attributes
    ----------
    name : str
        The part.
    sensitivity : float
        Scale factor. [LSB/(deg/s)]
    full_scale : float
        Measurement range, +-full_scale. [deg/s]
    temp_coefficient : float
        Zero-rate output drift with temperature (eq. 3). [(deg/s)/degC]
    reference_temperature : float
        Temperature at which the temperature term vanishes (eq. 3). [degC]
    g_sensitivity : float
        Zero-rate output change per g of linear acceleration (eq. 4). [(deg/s)/g]
    nonlinearity : float
        Static non-linearity as a fraction of full scale; small enough that the
        paper takes the scale-factor error B of eq. 1 as 0. [1]
    count_min, count_max : int
        The output register's range (int16). [LSB]
    """

    name: str = "InvenSense MPU-3050"
    sensitivity: float = 131.0
    full_scale: float = 250.0
    temp_coefficient: float = 0.1
    reference_temperature: float = 25.0
    g_sensitivity: float = 0.1
    nonlinearity: float = 0.002
    count_min: int = -32768
    count_max: int = 32767

    @property
    def lsb(self):
        """Rate resolution, one count. [deg/s]"""
        return 1.0 / self.sensitivity


#: The paper's gyro at its +-250 deg/s range (MPU-3000/3050 datasheet; the
#: paper's section 1).
MPU3050 = GyroSpec()

_INT16 = (-32768, 32767)


@dataclass(frozen=True)
class AccelSpec:
    """An accelerometer's output constants.

    Attributes
    ----------
    name : str
        The part and its mode.
    sensitivity : float
        Scale factor. [LSB/g]
    count_min, count_max : int
        The output's range; readings beyond it saturate. [LSB]
    """

    name: str = "Analog Devices ADXL345, full resolution, +-16 g (on the MPU-3050 auxiliary I2C bus)"
    sensitivity: float = 256.0
    count_min: int = -4096
    count_max: int = 4095

    def to_counts(self, acceleration):
        """Quantise specific force to output counts, with saturation.

        Parameters
        ----------
        acceleration : array_like
            Specific force along the axis. [g]

        Returns
        -------
        counts : ndarray of int16
            ``clip(round(a * sensitivity), count_min, count_max)``. [LSB]
        """
        scaled = np.rint(np.asarray(acceleration, dtype=np.float64) * self.sensitivity)
        return np.clip(scaled, self.count_min, self.count_max).astype(np.int16)


#: The accelerometer assumed on the MPU-3050's auxiliary bus (ADXL345
#: datasheet: 3.9 mg/LSB, i.e. 256 LSB/g, in full-resolution mode).
ADXL345 = AccelSpec()


@dataclass(frozen=True)
class Thermometer:
    """A temperature sensor's conversion ``T = offset + (raw + count_offset) / sensitivity``.

    Attributes
    ----------
    name : str
        The sensor.
    offset : float
        Temperature at ``raw = -count_offset``. [degC]
    count_offset : float
        Count offset. [LSB]
    sensitivity : float
        Scale factor. [LSB/degC]
    """

    name: str = "InvenSense MPU-3050 die temperature sensor"
    offset: float = 35.0
    count_offset: float = 13200.0
    sensitivity: float = 280.0

    def to_celsius(self, counts):
        """Convert sensor counts to temperature.

        Parameters
        ----------
        counts : array_like
            Raw sensor output. [LSB]

        Returns
        -------
        temperature : ndarray
            ``offset + (counts + count_offset) / sensitivity``. [degC]
        """
        return self.offset + (np.asarray(counts, dtype=np.float64) + self.count_offset) / self.sensitivity

    def to_counts(self, temperature):
        """Quantise temperature to sensor counts (int16, saturating).

        Parameters
        ----------
        temperature : array_like
            Die temperature. [degC]

        Returns
        -------
        counts : ndarray of int16
            ``round((T - offset) * sensitivity - count_offset)``. [LSB]
        """
        t = np.asarray(temperature, dtype=np.float64)
        scaled = np.rint((t - self.offset) * self.sensitivity - self.count_offset)
        return np.clip(scaled, *_INT16).astype(np.int16)


#: The MPU-3050's temperature sensor (MPU-3000/3050 register map:
#: ``T[degC] = 35 + (raw + 13200) / 280``).
MPU3050_THERMOMETER = Thermometer()


def sample_period_us(dt, what="dt", *, file=None):
    """The logger's sample period in whole microseconds.

    The SD logger is timer-driven and stamps samples in whole microseconds, so
    a sample period that is not a whole number of them cannot be logged.

    Parameters
    ----------
    dt : float
        Sample period. [s]
    what : str
        How the caller names `dt`, for the error message (e.g. a meta file's key).
    file : str or Path, optional
        The file `dt` came from, for the error message.

    Returns
    -------
    int
        ``round(dt * 1e6)``. [us]

    Raises
    ------
    InputError
        If `dt` is below 1 us or differs from a whole number of microseconds by
        more than 1e-6 of itself (a relative tolerance for the float's rounding).
    """
    us = dt * 1e6
    whole = round(us)
    if whole < 1 or abs(us - whole) > 1e-6 * us:
        raise InputError(
            f"{what} is {dt!r} s, not a whole number of microseconds",
            "the logger is timer-driven and stamps samples in whole microseconds; choose e.g. 0.1 or 0.01 s",
            file=file,
        )
    return int(whole)


@dataclass(frozen=True)
class ZeroOffset:
    """A static record split into constant and random parts (eq. 6).

    Attributes
    ----------
    constant : float
        J, the mean of the record: the constant zero-offset. [deg/s]
    random : ndarray, shape (n,)
        S = A - J, the zero-mean random error sequence. [deg/s]
    """

    constant: float
    random: np.ndarray


def counts_to_rate(counts, spec=MPU3050):
    """Convert raw gyro counts to angular rate.

    Parameters
    ----------
    counts : array_like
        Raw output register values. [LSB]
    spec : GyroSpec
        The gyro's constants; the paper's MPU-3050 by default.

    Returns
    -------
    rate : ndarray
        Angular rate, ``counts / sensitivity``. [deg/s]
    """
    return np.asarray(counts, dtype=np.float64) / spec.sensitivity


def rate_to_counts(rate, spec=MPU3050):
    """Quantise angular rate to the gyro's int16 output register.

    Rounds to the nearest count and saturates at the register's limits, as the
    part does at the edge of its range.

    Parameters
    ----------
    rate : array_like
        Angular rate. [deg/s]
    spec : GyroSpec
        The gyro's constants; the paper's MPU-3050 by default.

    Returns
    -------
    counts : ndarray of int16
        ``clip(round(rate * sensitivity), count_min, count_max)``. [LSB]
    """
    scaled = np.rint(np.asarray(rate, dtype=np.float64) * spec.sensitivity)
    return np.clip(scaled, spec.count_min, spec.count_max).astype(np.int16)


def drift_error(bias, temperature, acceleration=0.0, random=0.0, spec=MPU3050):
    """The measurement error the drift model predicts (eq. 5).

    ``N = A0 + (t - t_ref) * temp_coefficient + i + g_sensitivity * a``, the
    scale-factor term of eq. 1 being 0 (eq. 4: the 0.2 % non-linearity is
    neglected, as in the paper). Arguments broadcast against each other.

    Parameters
    ----------
    bias : float or array_like
        A0, the constant zero-rate bias. [deg/s]
    temperature : float or array_like
        Die temperature t. [degC]
    acceleration : float or array_like
        Linear acceleration a along the axis (eq. 4). [g]
    random : float or array_like
        i, the random part of the bias drift (eq. 2). [deg/s]
    spec : GyroSpec
        Supplies the coefficients and t_ref = 25 degC.

    Returns
    -------
    error : ndarray
        N, the drift added to the true rate. [deg/s]
    """
    t = np.asarray(temperature, dtype=np.float64)
    a = np.asarray(acceleration, dtype=np.float64)
    return (
        np.asarray(bias, dtype=np.float64)
        + (t - spec.reference_temperature) * spec.temp_coefficient
        + np.asarray(random, dtype=np.float64)
        + spec.g_sensitivity * a
    )


def temperature_polynomial(temperature, coefficients, reference_temperature=25.0):
    """A temperature term of higher order than eq. 3's line: ``sum_j c_j (t - t_ref)^j``, j = 1 ... k.

    A real board's zero-rate output bends with temperature (flight stacks calibrate a cubic per board);
    with ``coefficients = (0.1,)`` this is eq. 3 itself. No constant: at ``t_ref`` the term is 0 and the
    bias is A0.

    Parameters
    ----------
    temperature : float or array_like
        Die temperature t. [degC]
    coefficients : sequence of float
        c_1 ... c_k. [(deg/s)/degC^j]
    reference_temperature : float, default 25
        t_ref. [degC]

    Returns
    -------
    term : ndarray
        The temperature part of the bias, shaped as `temperature`. [deg/s]
    """
    dt = np.asarray(temperature, dtype=np.float64) - float(reference_temperature)
    c = np.asarray(coefficients, dtype=np.float64)
    if c.ndim != 1 or c.size < 1 or not np.isfinite(c).all():
        raise InputError(f"coefficients must be one or more finite numbers c_1 ... c_k, got {coefficients!r}",
                         "give the polynomial's coefficients from the first power up [(deg/s)/degC^j]")
    return np.polynomial.polynomial.polyval(dt, np.concatenate([[0.0], c]))


def apply_drift(true_rate, bias, temperature, acceleration=0.0, random=0.0, spec=MPU3050):
    """Forward model: the rate a gyro reads for a true rate (eqs. 1 and 5).

    Parameters
    ----------
    true_rate : array_like
        w, the true angular rate. [deg/s]
    bias, temperature, acceleration, random, spec
        As for :func:`drift_error`. [deg/s], [degC], [g], [deg/s]

    Returns
    -------
    measured : ndarray
        ``w + N`` (eq. 1 with B = 0). [deg/s]
    """
    return np.asarray(true_rate, dtype=np.float64) + drift_error(
        bias, temperature, acceleration, random, spec
    )


def compensate(measured, bias, temperature, acceleration=0.0, spec=MPU3050):
    """Inverse model: remove the deterministic drift terms of eq. 5.

    Subtracts the constant bias, the temperature term and the acceleration
    term. The random part i cannot be predicted; it is what the Kalman filter
    (:mod:`gyrolab.kalman`) is for.

    Parameters
    ----------
    measured : array_like
        Measured angular rate. [deg/s]
    bias : float or array_like
        A0, e.g. the constant zero-offset J of a static record
        (:func:`split_zero_offset`). [deg/s]
    temperature : float or array_like
        Die temperature at each sample. [degC]
    acceleration : float or array_like
        Linear acceleration along the axis at each sample. [g]
    spec : GyroSpec
        Supplies the coefficients.

    Returns
    -------
    compensated : ndarray
        ``measured - (A0 + (t - 25) * 0.1 + 0.1 * a)``. [deg/s]
    """
    return np.asarray(measured, dtype=np.float64) - drift_error(
        bias, temperature, acceleration, 0.0, spec
    )


def split_zero_offset(static_rate):
    """Split a static record into its constant zero-offset and random error (eq. 6).

    Parameters
    ----------
    static_rate : array_like, shape (n,)
        Rate read while the gyro is at rest. [deg/s]

    Returns
    -------
    ZeroOffset
        ``constant`` J = mean of the record, ``random`` S = record - J.
        [deg/s]

    Raises
    ------
    InputError
        If the record is empty, not 1-D, or has NaN or inf samples.
    """
    x = as_samples(static_rate, "static_rate", min_len=2)
    j = float(np.mean(x))
    return ZeroOffset(constant=j, random=x - j)


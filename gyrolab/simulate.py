"""Seeded simulation of an MPU-3050 log from physical noise parameters.

The stochastic rate error of a MEMS gyro is modelled as the sum of three
independent processes (IEEE Std 952-1997, Annex C), each given by its
coefficient in base units (:class:`GyroNoise`; from a datasheet with
:meth:`GyroNoise.from_datasheet`; an accelerometer's in SI, :class:`AccelNoise`):

- angle random walk N: white rate noise, two-sided PSD ``N**2``;
- bias instability B: flicker (1/f) rate noise, two-sided PSD
  ``B**2 / (2 pi f)`` up to a cutoff f0, whose Allan variance plateau is
  ``(2 ln 2 / pi) B**2`` (sigma = 0.664 B);
- rate random walk K: integrated white noise, two-sided PSD
  ``K**2 / (2 pi f)**2``.

Each sample is the average of these continuous-time processes over its sample
interval, so the Allan variance at every ``tau = m dt`` is the IEEE one exactly,
``N**2 / tau + (2 ln 2 / pi) B**2 + K**2 tau / 3`` (:func:`simulate_noise`).

A log (:func:`simulate_log`) adds the paper's deterministic drift (eq. 5:
constant bias, temperature term, acceleration term, from
:func:`gyrolab.model.drift_error`) to the true rate and the noise, and
quantises to the MPU-3050's int16 output with saturation
(:func:`gyrolab.model.rate_to_counts`); it also quantises the die temperature
and the external accelerometer (an ADXL345, :data:`gyrolab.model.ADXL345`) to counts.

Reproducibility: a seed always gives the same log. The draws from the one
Generator are made in a documented, fixed order, and every component's draws
are made even when its coefficient is zero, so switching one term off leaves
the others unchanged, sample for sample. :data:`ALGORITHM_VERSION` changes
whenever the output for a given seed and parameters would change.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from numbers import Integral

import numpy as np
import scipy.fft

from ._jit import kernel
from ._lazy import lazy_import
from ._validate import as_samples, nonnegative, positive
from .errors import GyrolabError, InputError
from .model import (
    ADXL345,
    MPU3050,
    MPU3050_THERMOMETER,
    AccelSpec,
    GyroSpec,
    Thermometer,
    drift_error,
    rate_to_counts,
    temperature_polynomial as polynomial_term,
    sample_period_us,
)
from .units import ACCEL_UNITS, NAMES, SYMBOLS, UNITS, convert_term

pd = lazy_import("pandas")  # 0.3 s: only the simulated log's table needs it

__all__ = [
    "ALGORITHM_VERSION",
    "DATASHEET_TO_BASE",
    "AccelNoise",
    "GyroNoise",
    "SimulatedLog",
    "simulate_noise",
    "simulate_log",
]

#: Version of the simulation algorithm: changes only when the output of
#: :func:`simulate_noise` or :func:`simulate_log` for a given seed and given
#: parameters would change. Recorded in every simulated log's provenance.
ALGORITHM_VERSION = "gyrolab.simulate/1"

#: Factor from datasheet units to the deg/s-based units the simulation works
#: in: N [deg/sqrt(h)] -> [deg/sqrt(s)] = [(deg/s)/sqrt(Hz)], B [deg/h] ->
#: [deg/s], K [deg/h/sqrt(h)] -> [deg/s/sqrt(s)]; from gyrolab.units.UNITS.
DATASHEET_TO_BASE = {
    NAMES[symbol]: 1.0 / UNITS[symbol]["datasheet"][1] for symbol in ("N", "B", "K")
}


@dataclass(frozen=True, kw_only=True)
class GyroNoise:
    """A gyro's stochastic error coefficients, in base units (rate in deg/s).

    Base units, as every term-named attribute in gyrolab (the glossary of
    :mod:`gyrolab`, and :class:`gyrolab.allan.NoiseFit`'s properties); a
    datasheet's values go through :meth:`from_datasheet`. Keyword-only, so a
    call says which coefficient each number is.

    Attributes
    ----------
    angle_random_walk : float
        N, the white rate noise: two-sided PSD ``N**2``, Allan variance
        ``N**2 / tau`` (IEEE Std 952-1997, C.1.2). [deg/sqrt(s)] = [(deg/s)/sqrt(Hz)]
    bias_instability : float
        B, the flicker rate noise: two-sided PSD ``B**2 / (2 pi f)`` for
        f <= f0, Allan variance plateau ``(2 ln 2 / pi) B**2`` for tau >> 1/f0
        (IEEE Std 952-1997, C.1.3). [deg/s]
    rate_random_walk : float
        K, the random walk of the rate: two-sided PSD ``K**2 / (2 pi f)**2``,
        Allan variance ``K**2 tau / 3`` (IEEE Std 952-1997, C.1.4).
        [deg/s/sqrt(s)]
    bias_instability_cutoff : float or None
        f0, the upper cutoff of the flicker PSD (IEEE Std 952-1997, C.1.3),
        at most the Nyquist frequency 1/(2 dt) of the simulation. None (the
        default) is the unlimited 1/f law, whose Allan variance is the
        plateau at every tau. [Hz]

    Notes
    -----
    The MPU-3000/3050 datasheet gives a rate noise spectral density of
    0.01 (deg/s)/sqrt(Hz), i.e. ``N = 0.6 deg/sqrt(h)``; it states no bias
    instability or rate random walk (see ``data/README.md`` for the values the
    project assumes).
    """

    angle_random_walk: float = 0.0
    bias_instability: float = 0.0
    rate_random_walk: float = 0.0
    bias_instability_cutoff: float | None = None

    def __post_init__(self):
        nonnegative(self.angle_random_walk, "angle_random_walk", "deg/sqrt(s)")
        nonnegative(self.bias_instability, "bias_instability", "deg/s")
        nonnegative(self.rate_random_walk, "rate_random_walk", "deg/s/sqrt(s)")
        if self.bias_instability_cutoff is not None:
            positive(self.bias_instability_cutoff, "bias_instability_cutoff", "Hz")

    @classmethod
    def from_datasheet(cls, angle_random_walk=0.0, bias_instability=0.0, rate_random_walk=0.0,
                       bias_instability_cutoff=None):
        """Build from coefficients in datasheet units.

        Parameters
        ----------
        angle_random_walk : float
            N, >= 0. [deg/sqrt(h)]
        bias_instability : float
            B, >= 0. [deg/h]
        rate_random_walk : float
            K, >= 0. [deg/h/sqrt(h)]
        bias_instability_cutoff : float or None
            f0, see the class. [Hz]

        Returns
        -------
        GyroNoise

        Examples
        --------
        >>> GyroNoise.from_datasheet(angle_random_walk=0.6).angle_random_walk  # 0.01 (deg/s)/sqrt(Hz)
        0.01
        """
        values = {"angle_random_walk": angle_random_walk, "bias_instability": bias_instability,
                  "rate_random_walk": rate_random_walk}
        for name, value in values.items():
            nonnegative(value, name, UNITS[SYMBOLS[name]]["datasheet"][0])
        return cls(**{name: float(value) * DATASHEET_TO_BASE[name] for name, value in values.items()},
                   bias_instability_cutoff=bias_instability_cutoff)

    @property
    def datasheet(self):
        """The coefficients in datasheet units (:func:`gyrolab.units.convert_term`).

        Returns
        -------
        dict
            ``angle_random_walk`` [deg/sqrt(h)], ``bias_instability`` [deg/h],
            ``rate_random_walk`` [deg/h/sqrt(h)].
        """
        return {name: convert_term(SYMBOLS[name], getattr(self, name), "datasheet")[0]
                for name in DATASHEET_TO_BASE}

    def _coefficients(self):
        return self.angle_random_walk, self.bias_instability, self.rate_random_walk


@dataclass(frozen=True, kw_only=True)
class AccelNoise:
    """An accelerometer's stochastic error coefficients, in SI (specific force in m/s^2).

    The same three processes as :class:`GyroNoise` (IEEE Std 952-1997 Annex C
    models; the accelerometer's names of IEEE Std 1293), for a record in m/s^2;
    :func:`simulate_noise` draws either.

    Attributes
    ----------
    velocity_random_walk : float
        N, the white noise density (Kalibr's ``accelerometer_noise_density``),
        >= 0. [m/s^2/sqrt(Hz)]
    bias_instability : float
        B, flicker noise of Allan deviation plateau 0.664 B, >= 0. [m/s^2]
    acceleration_random_walk : float
        K, the bias's random walk (Kalibr's ``accelerometer_random_walk``),
        >= 0. [m/s^3/sqrt(Hz)]
    bias_instability_cutoff : float or None
        f0 of the flicker PSD, as for :class:`GyroNoise`. [Hz]
    """

    velocity_random_walk: float = 0.0
    bias_instability: float = 0.0
    acceleration_random_walk: float = 0.0
    bias_instability_cutoff: float | None = None

    def __post_init__(self):
        nonnegative(self.velocity_random_walk, "velocity_random_walk", ACCEL_UNITS["N"])
        nonnegative(self.bias_instability, "bias_instability", ACCEL_UNITS["B"])
        nonnegative(self.acceleration_random_walk, "acceleration_random_walk", ACCEL_UNITS["K"])
        if self.bias_instability_cutoff is not None:
            positive(self.bias_instability_cutoff, "bias_instability_cutoff", "Hz")

    def _coefficients(self):
        return self.velocity_random_walk, self.bias_instability, self.acceleration_random_walk


@dataclass(frozen=True)
class SimulatedLog:
    """A simulated raw log and the truth behind it.

    Attributes
    ----------
    frame : pandas.DataFrame
        The log as the logger stores it (the columns of :data:`gyrolab.io.rawlog.COLUMNS`):
        ``t_us`` [us], ``gx, gy, gz`` [LSB], ``ax, ay, az`` [LSB],
        ``temp`` [LSB]; ready for :func:`gyrolab.io.rawlog.write_raw_log`.
    noise : ndarray, shape (n, 3)
        The stochastic rate error of each axis, before quantisation. [deg/s]
    drift : ndarray, shape (n, 3)
        The deterministic drift of eq. 5 (bias, temperature and acceleration
        terms) of each axis. [deg/s]
    """

    frame: pd.DataFrame
    noise: np.ndarray
    drift: np.ndarray


def _check_count(n):
    if isinstance(n, bool) or not isinstance(n, Integral) or n < 1:
        raise GyrolabError(f"n must be a positive whole number of samples, got {n!r}")
    return int(n)


def _check_noise(noise, kinds=None):
    kinds = kinds or (GyroNoise,)
    if not isinstance(noise, kinds):
        raise GyrolabError(
            f"noise must be a {' or an '.join(k.__name__ for k in kinds)}, got {type(noise).__name__}",
        )
    return noise


def _flicker_length(n):
    # Generate on at least twice the record and keep the first n samples, so
    # that the circular FFT construction does not tie the end of the record
    # to its start.
    return scipy.fft.next_fast_len(2 * n, real=True)


def simulate_noise(n, dt, noise, rng=None):
    """Simulate a gyro's (or an accelerometer's) stochastic error (IEEE Std 952-1997, Annex C).

    Each sample is the average over its sample interval of the sum of three
    independent continuous-time processes (as an integrating, low-pass
    filtered sensor output is), with coefficients N, B, K taken from `noise`
    (base units):

    - angle random walk: white rate noise of two-sided PSD ``N**2``; its
      interval averages are independent with standard deviation
      ``N / sqrt(dt)``;
    - bias instability: flicker rate noise of two-sided PSD
      ``B**2 / (2 pi f)`` (up to f0 if `noise` gives a cutoff); generated by
      shaping white noise in the frequency domain to the exact PSD of its
      interval averages, ``sum_j S(f + j/dt) sinc^2((f + j/dt) dt)`` (a
      Hurwitz-zeta sum, or ``S(f) sinc^2(f dt)`` with a cutoff f0 <= 1/(2 dt)),
      on ``L >= 2 n`` samples of which the first n are kept (bins from
      ``1/(L dt)`` up, DC excluded);
    - rate random walk: ``K W(t)`` with W a standard Wiener process,
      ``W(0) = 0``; the interval average is the mean of the end points plus
      an independent Brownian-bridge term of variance ``K**2 dt / 12``.

    Because the samples are interval averages, the Allan variance at every
    cluster time ``tau = m dt`` is the continuous-time one exactly:
    ``N**2 / tau + (2 ln 2 / pi) B**2 + K**2 tau / 3`` (for tau short against
    the record, which bounds the flicker's lowest frequency; without a cutoff).

    Draws from the generator, always all of them and in this order: n
    standard normals (white), L standard normals (flicker), n standard normals
    (random-walk increments), n standard normals (random-walk bridge terms).
    So a seed always gives the same output, and setting one coefficient to
    zero leaves the other two components unchanged, sample for sample.

    Parameters
    ----------
    n : int
        Number of samples.
    dt : float
        Sample period. [s]
    noise : GyroNoise or AccelNoise
        The coefficients, in base units (deg/s-based for a gyro, SI for an
        accelerometer).
    rng : numpy.random.Generator, int or None
        Source of randomness, passed to :func:`numpy.random.default_rng`.

    Returns
    -------
    rate_error : ndarray, shape (n,)
        The stochastic rate error. [deg/s] for a GyroNoise, [m/s^2] for an
        AccelNoise.

    Raises
    ------
    GyrolabError
        If n is not a positive integer, dt not positive, noise not a
        GyroNoise or AccelNoise, or its cutoff above the Nyquist frequency
        ``1/(2 dt)``.
    """
    n = _check_count(n)
    dt = positive(dt, "dt", "s")
    noise = _check_noise(noise, (GyroNoise, AccelNoise))
    cutoff = noise.bias_instability_cutoff
    if cutoff is not None and cutoff > 0.5 / dt:
        raise GyrolabError(
            f"bias_instability_cutoff = {cutoff:g} Hz is above the Nyquist frequency {0.5 / dt:g} Hz "
            "of dt; leave it None for an unlimited 1/f law, or give f0 <= 1/(2 dt)"
        )
    rng = np.random.default_rng(rng)
    n_white, b_flicker, k_walk = noise._coefficients()

    white = rng.standard_normal(n)
    length = _flicker_length(n)
    flicker_seed = rng.standard_normal(length)
    steps = rng.standard_normal(n)
    bridge = rng.standard_normal(n)

    out = n_white / math.sqrt(dt) * white
    if b_flicker > 0:
        out += _shape_flicker(flicker_seed, dt, b_flicker, cutoff)[:n]
    if k_walk > 0:
        k = k_walk
        walk = np.empty(n + 1)
        walk[0] = 0.0
        np.cumsum(math.sqrt(dt) * steps, out=walk[1:])
        out += k * (0.5 * (walk[:-1] + walk[1:]) + math.sqrt(dt / 12.0) * bridge)
    return out


def _flicker_psd(freq, dt, b, cutoff):
    """Two-sided PSD of the interval averages of flicker noise b**2/(2 pi f) (private).

    Averaging over dt multiplies the continuous PSD by sinc^2(f dt); sampling
    folds every alias f + j/dt onto f. With u = f dt in (0, 1/2]:
    ``S_d = b**2 dt sin^2(pi u) / (2 pi^3) * (zeta(3, u) + zeta(3, 1 - u))``
    (Hurwitz zeta), which tends to b**2/(2 pi f) as f -> 0. With a cutoff
    f0 <= 1/(2 dt) only the j = 0 term exists: ``S(f) sinc^2(f dt)`` for
    f <= f0, else 0.
    """
    u = freq * dt
    if cutoff is None:
        folded = _hurwitz_zeta3(u) + _hurwitz_zeta3(1.0 - u)
        return b**2 * dt * np.sin(np.pi * u) ** 2 / (2.0 * np.pi**3) * folded
    psd = b**2 / (2.0 * np.pi * freq) * np.sinc(u) ** 2
    psd[freq > cutoff] = 0.0
    return psd


def _hurwitz_zeta3(q, terms=8):
    """Hurwitz zeta(3, q) = sum_{j>=0} (q + j)**-3 for q > 0 (private).

    The first `terms` terms summed, the rest from the Euler-Maclaurin
    expansion of zeta(3, x) at x = q + terms >= 8:
    ``x^-2/2 + x^-3/2 + x^-4/4 - x^-6/12 + x^-8/12``, whose first omitted
    term is below 1e-10 of the sum; about 30 times faster than
    scipy.special.zeta on large arrays (tests/test_simulate.py compares them).
    """
    q = np.asarray(q, dtype=np.float64)
    total = np.zeros_like(q)
    for j in range(terms):
        r = 1.0 / (q + j)
        total += r * r * r
    x = 1.0 / (q + terms)
    x2 = x * x
    total += x2 * (0.5 + x * 0.5 + x2 * (0.25 + x2 * (-1.0 / 12.0 + x2 / 12.0)))
    return total


def _shape_flicker(white, dt, b, cutoff):
    """Shape unit white noise to the interval-averaged flicker PSD (private).

    For unit white samples w (two-sided PSD dt), ``irfft(rfft(w) * g)`` has
    PSD ``g**2 dt`` at each bin, so ``g = sqrt(S_d(f) / dt)``; the DC bin is
    set to zero.
    """
    length = white.size
    freq = scipy.fft.rfftfreq(length, dt)
    gain = np.zeros_like(freq)
    gain[1:] = np.sqrt(_flicker_psd(freq[1:], dt, b, cutoff) / dt)
    return scipy.fft.irfft(scipy.fft.rfft(white) * gain, n=length)


def _axis_noises(noise):
    if isinstance(noise, GyroNoise):
        return (noise, noise, noise)
    try:
        noises = tuple(noise)
    except TypeError:
        raise GyrolabError(
            f"noise must be a GyroNoise or a sequence of three (x, y, z), got {type(noise).__name__}"
        ) from None
    if len(noises) != 3:
        raise GyrolabError(f"noise must be one GyroNoise or three (x, y, z), got {len(noises)}")
    return tuple(_check_noise(nz) for nz in noises)


def _per_axis(values, name, n, unit):
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim == 1 and arr.shape == (3,):
        arr = np.broadcast_to(arr, (n, 3))
    if arr.shape != (n, 3):
        raise InputError(
            f"{name} must have shape ({n}, 3) or (3,), got {arr.shape}",
            f"give one column per axis x, y, z in [{unit}]",
        )
    for k, axis in enumerate("xyz"):
        as_samples(arr[:, k], f"{name}[:, {k}] ({axis} axis)")
    return arr


def simulate_log(true_rate, dt, *, bias, temperature, acceleration, noise, accel_noise=0.0,
                 spec=MPU3050, accel=ADXL345, thermometer=MPU3050_THERMOMETER, rng=None,
                 temperature_polynomial=None):
    """Simulate the raw log an MPU-3050 (plus an ADXL345) would write.

    Per axis k the gyro reads (eqs. 1 and 5, scale-factor error B = 0)

        w_k + A_k0 + (t - 25) * 0.1 + 0.1 * a_k + i_k

    with w the true rate, A0 the constant bias, t the die temperature, a the
    specific force along the axis [g] and i the stochastic error of
    :func:`simulate_noise`; the result is rounded to counts and saturated at
    the int16 limits (:func:`gyrolab.model.rate_to_counts`). The accelerometer
    reads the specific force plus white noise, rounded and saturated to its
    range; the temperature sensor reads the die temperature, rounded
    (:meth:`gyrolab.model.Thermometer.to_counts`). Time stamps are exact
    multiples of the sample period (a timer-driven logger), starting at 0.

    Draws from the generator in this order: the gyro noise of the x, y and z
    axes (each as :func:`simulate_noise` documents), then n standard normals
    for each of the accelerometer's x, y and z axes (always drawn, even when
    `accel_noise` is zero).

    Parameters
    ----------
    true_rate : array_like, shape (n, 3)
        True angular rate about the sensor's x, y, z axes. [deg/s]
    dt : float
        Sample period, a whole number of microseconds. [s]
    bias : array_like, shape (3,)
        A0, the constant zero-rate bias of each axis (eq. 5). [deg/s]
    temperature : array_like, shape (n,)
        Die temperature. [degC]
    acceleration : array_like, shape (n, 3) or (3,)
        Specific force along the sensor axes (what an accelerometer reads:
        +1 g along the axis that points up at rest). Feeds the gyro's
        g-sensitivity term of eq. 5 and the accelerometer columns. [g]
    noise : GyroNoise or sequence of three GyroNoise
        The stochastic error coefficients, one for all axes or one per axis.
    accel_noise : float or array_like, shape (3,)
        Per-sample standard deviation of the accelerometer's white noise, one
        for all axes or one per axis. [g]
    spec : GyroSpec
        The gyro's constants (sensitivity, temperature and g coefficients).
    accel : AccelSpec
        The accelerometer's constants.
    thermometer : Thermometer
        The temperature sensor's conversion.
    rng : numpy.random.Generator, int or None
        Source of randomness, passed to :func:`numpy.random.default_rng`.
    temperature_polynomial : array_like, shape (3, k), optional
        A bias that bends with temperature, per axis x, y, z the coefficients c_1 ... c_k of
        ``sum_j c_j (t - t_ref)^j`` (:func:`gyrolab.model.temperature_polynomial`, t_ref the spec's
        reference temperature), added to the drift beside eq. 3's line (give a spec whose
        ``temp_coefficient`` is 0 for the polynomial alone). None adds nothing. [(deg/s)/degC^j]

    Returns
    -------
    SimulatedLog
        The counts as a DataFrame in the raw-log layout, plus the noise and
        the drift that went into the gyro columns. [deg/s]

    Raises
    ------
    InputError
        If an array has the wrong shape or non-finite values.
    GyrolabError
        If dt is not a positive whole number of microseconds, or an option is
        of the wrong type.
    """
    if not isinstance(spec, GyroSpec):
        raise GyrolabError(f"spec must be a GyroSpec, got {type(spec).__name__}")
    if not isinstance(accel, AccelSpec):
        raise GyrolabError(f"accel must be an AccelSpec, got {type(accel).__name__}")
    if not isinstance(thermometer, Thermometer):
        raise GyrolabError(f"thermometer must be a Thermometer, got {type(thermometer).__name__}")
    dt = positive(dt, "dt", "s")
    period_us = sample_period_us(dt)
    rate = np.asarray(true_rate, dtype=np.float64)
    if rate.ndim != 2 or rate.shape[1] != 3 or rate.shape[0] < 1:
        raise InputError(
            f"true_rate must have shape (n, 3), got {rate.shape}",
            "give one column per axis x, y, z in [deg/s]",
        )
    n = rate.shape[0]
    rate = _per_axis(rate, "true_rate", n, "deg/s")
    bias = np.asarray(bias, dtype=np.float64)
    if bias.shape != (3,) or not np.isfinite(bias).all():
        raise InputError(f"bias must be three finite numbers (x, y, z), got {bias!r}", "give A0 per axis in [deg/s]")
    temp = as_samples(temperature, "temperature")
    if temp.size != n:
        raise InputError(
            f"temperature has {temp.size} samples but true_rate has {n}",
            "give the die temperature at every sample in [degC]",
        )
    acc = _per_axis(acceleration, "acceleration", n, "g")
    sigma_acc = np.asarray(accel_noise, dtype=np.float64)
    sigma_acc = np.broadcast_to(sigma_acc, (3,)) if sigma_acc.ndim == 0 else sigma_acc
    if sigma_acc.shape != (3,):
        raise GyrolabError(f"accel_noise must be one number or three (x, y, z), got shape {sigma_acc.shape}")
    for k, s in enumerate(sigma_acc):
        nonnegative(s, f"accel_noise[{k}]", "g")
    noises = _axis_noises(noise)
    rng = np.random.default_rng(rng)

    gyro_noise = np.column_stack([simulate_noise(n, dt, nz, rng) for nz in noises])
    acc_noise = np.column_stack([s * rng.standard_normal(n) for s in sigma_acc])

    drift = drift_error(bias[None, :], temp[:, None], acc, spec=spec)
    if temperature_polynomial is not None:
        poly = np.asarray(temperature_polynomial, dtype=np.float64)
        if poly.ndim != 2 or poly.shape[0] != 3:
            raise InputError(f"temperature_polynomial must have shape (3, k), got {poly.shape}",
                             "give per axis x, y, z the coefficients c_1 ... c_k [(deg/s)/degC^j]")
        drift = drift + np.column_stack([polynomial_term(temp, c, spec.reference_temperature) for c in poly])
    gyro_counts = rate_to_counts(rate + drift + gyro_noise, spec)
    acc_counts = accel.to_counts(acc + acc_noise)
    temp_counts = thermometer.to_counts(temp)

    t_us = np.arange(n, dtype=np.int64) * period_us
    frame = pd.DataFrame({
        "t_us": t_us,
        "gx": gyro_counts[:, 0], "gy": gyro_counts[:, 1], "gz": gyro_counts[:, 2],
        "ax": acc_counts[:, 0], "ay": acc_counts[:, 1], "az": acc_counts[:, 2],
        "temp": temp_counts,
    })
    return SimulatedLog(frame=frame, noise=gyro_noise, drift=drift)



# ---------------------------------------------------------------------------
# What real sensors add: a low-pass filter, output rounding, Gauss-Markov bumps,
# spectral lines (a wandering one, a damped oscillator), a bias step
# ---------------------------------------------------------------------------


def first_order_lowpass(rate, dt, time_constant):
    """Pass a rate record through a first-order low-pass, as a sensor's DLPF does.

    ``y_k = phi y_{k-1} + (1 - phi) x_k`` with ``phi = exp(-dt / T)`` (the
    discrete equivalent of ``T dy/dt + y = x``), started at ``y_{-1} = x_0``.
    White noise of level N through it is exactly the ``LP`` component of
    :mod:`gyrolab.noise_models` (an AR(1) sequence of variance
    ``N^2 (1 - phi) / ((1 + phi) dt)``).

    Parameters
    ----------
    rate : array_like, shape (n,)
        Rate samples. [deg/s]
    dt : float
        Sample period. [s]
    time_constant : float
        T, the filter's time constant (cutoff ``1 / (2 pi T)``). [s]

    Returns
    -------
    ndarray, shape (n,)
        The filtered rate. [deg/s]
    """

    x = as_samples(rate, "rate")
    dt = positive(dt, "dt", "s")
    phi = math.exp(-dt / positive(time_constant, "time_constant", "s"))
    out = np.empty_like(x)
    _first_order_recursion.run(x.size, np.ascontiguousarray(x), 1.0 - phi, phi, phi * x[0], out)
    return out


@kernel()
def _first_order_recursion(x, b0, phi, z0, out):
    """Fill ``out`` with ``y_k = b0 x_k + phi y_(k-1)``, the term ``phi y_(-1)`` given as `z0` (private).

    The same operations in the same order as ``scipy.signal.lfilter([b0],
    [1, -phi], x, zi=[z0])`` (its transposed direct form keeps ``phi y_k`` as
    the delay), so the output is equal bit for bit, compiled or interpreted
    (gyrolab._jit; tests/test_simulate.py), without importing scipy.signal (0.7 s).
    """
    z = z0
    for k in range(x.shape[0]):
        y = b0 * x[k] + z
        out[k] = y
        z = phi * y


def round_to_lsb(rate, lsb):
    """Round a rate record to whole multiples of an output LSB, as a sensor's digital output does.

    Rounding a *rate* adds (for a signal that moves over many LSB) white rate
    noise of variance ``lsb^2 / 12`` per sample, i.e. an angle random walk
    ``lsb * sqrt(dt / 12)``; it is not angle quantisation (IEEE Std 952's Q).

    Parameters
    ----------
    rate : array_like, shape (n,)
        Rate samples. [deg/s]
    lsb : float
        The output resolution. [deg/s]

    Returns
    -------
    ndarray, shape (n,)
        [deg/s]
    """
    x = as_samples(rate, "rate")
    lsb = positive(lsb, "lsb", "deg/s")
    return np.round(x / lsb) * lsb


def gauss_markov(n, dt, sigma, correlation_time, rng=None):
    """A stationary first-order Gauss-Markov rate process (a "bump" in the Allan deviation).

    The AR(1) sequence ``b_k = phi b_{k-1} + sqrt(1 - phi^2) sigma w_k``,
    ``phi = exp(-dt / T_c)``, started in its stationary distribution, so its
    autocovariance is ``sigma^2 phi^|k|`` exactly (the ``GM`` component of
    :mod:`gyrolab.noise_models`). Draws n + 1 standard normals from `rng`.

    Parameters
    ----------
    n : int
        Number of samples.
    dt : float
        Sample period. [s]
    sigma : float
        Standard deviation of the process. [deg/s]
    correlation_time : float
        T_c. [s]
    rng : numpy.random.Generator, int or None

    Returns
    -------
    ndarray, shape (n,)
        [deg/s]
    """

    n = _check_count(n)
    dt = positive(dt, "dt", "s")
    sigma = nonnegative(sigma, "sigma", "deg/s")
    phi = math.exp(-dt / positive(correlation_time, "correlation_time", "s"))
    rng = np.random.default_rng(rng)
    w = rng.standard_normal(n + 1)
    drive = sigma * math.sqrt(-math.expm1(-2.0 * dt / correlation_time)) * w[1:]
    out = np.empty_like(drive)
    _first_order_recursion.run(n, drive, 1.0, phi, phi * sigma * w[0], out)
    return out


def drifting_line(n, dt, rms, frequency, *, excursion=0.0, correlation_time=60.0, rng=None):
    """A narrow spectral line of constant amplitude whose frequency wanders (a motor's or a resonance's line).

    ``x_k = sqrt(2) rms cos(phi_0 + 2 pi dt sum_{j<k} f_j)``: the phase is the
    integral of the instantaneous frequency (rectangle rule, exact for a
    frequency constant over each sample interval), ``phi_0`` uniform on
    [0, 2 pi), and ``f_k = f0 + d_k`` with d a stationary Ornstein-Uhlenbeck
    process sampled at dt (:func:`gauss_markov`: rms `excursion`, correlation
    time T_c). The amplitude never changes: the variance (over the random
    phase) is ``rms**2`` at every sample.

    The line's shape follows from the phase's wander: when ``2 pi excursion T_c
    >> 1`` (slow wander) its spectrum is a Gaussian of rms width `excursion`
    around f0; when ``<< 1`` (fast wander, small modulation index) it is a
    Lorentzian of FWHM ``4 pi excursion**2 T_c``, the phase diffusing with
    ``Var(phi(t + h) - phi(t)) -> 2 (2 pi excursion)**2 T_c |h|``. With
    ``excursion = 0`` the line is a sinusoid of random phase (IEEE Std 952-1997
    C.2.6), the ``SIN`` component of :mod:`gyrolab.noise_models` with
    ``a = rms**2``. The wander is Gaussian, hence unbounded: keep `excursion` a
    small fraction of ``min(f0, 1/(2 dt) - f0)``.

    Draws from the generator, always all of them and in this order: one
    uniform (phi_0), then those of :func:`gauss_markov` (n + 1 standard
    normals, also when `excursion` is 0), so that the same seed with and
    without wander gives the same starting phase.

    Parameters
    ----------
    n : int
        Number of samples.
    dt : float
        Sample period. [s]
    rms : float
        Root-mean-square amplitude, >= 0 (the peak is ``sqrt(2) rms``). [u, e.g. deg/s]
    frequency : float
        Centre frequency f0, in (0, 1/(2 dt)). [Hz]
    excursion : float, default 0
        Standard deviation of the instantaneous frequency about f0, >= 0. [Hz]
    correlation_time : float, default 60
        T_c of the frequency's wander. [s]
    rng : numpy.random.Generator, int or None
        Source of randomness, passed to :func:`numpy.random.default_rng`.

    Returns
    -------
    ndarray, shape (n,)
        [u]
    """
    n = _check_count(n)
    dt = positive(dt, "dt", "s")
    rms = nonnegative(rms, "rms", "u")
    f0 = _line_frequency(frequency, dt)
    excursion = nonnegative(excursion, "excursion", "Hz")
    correlation_time = positive(correlation_time, "correlation_time", "s")
    rng = np.random.default_rng(rng)
    phase0 = 2.0 * math.pi * rng.random()
    wander = gauss_markov(n, dt, excursion, correlation_time, rng)
    cycles = f0 * dt * np.arange(n, dtype=np.float64)
    cycles[1:] += dt * np.cumsum(wander[:-1])
    return math.sqrt(2.0) * rms * np.cos(2.0 * math.pi * np.mod(cycles, 1.0) + phase0)


def damped_oscillator(n, dt, rms, frequency, time_constant, rng=None):
    """A Gaussian damped oscillator: a stochastic line of Lorentzian shape (the ``OSC`` component).

    The real part of the complex AR(1) sequence ``z_k = rho e^(i theta) z_(k-1) +
    e_k``, ``theta = 2 pi f0 dt``, ``rho = exp(-dt / T)``, started in its
    stationary distribution, so its autocovariance is ``a rho^|k| cos(theta k)``
    exactly, ``a = rms**2``: the ``OSC`` component of :mod:`gyrolab.noise_models`
    (its eq. 5), a line of FWHM ``1 / (pi T)`` at f0. Built in the frame
    turning with the line: ``z_k = w_k e^(i theta k)`` with w's real and
    imaginary parts two independent :func:`gauss_markov` processes of rms
    `rms` and correlation time T (the innovations ``e_k`` stay independent and
    circular), so ``x_k = u_k cos(theta k) - v_k sin(theta k)``. Its amplitude
    is random (Rayleigh), unlike :func:`drifting_line`'s.

    Draws from the generator: those of :func:`gauss_markov` for u, then for v
    (2 (n + 1) standard normals).

    Parameters
    ----------
    n : int
        Number of samples.
    dt : float
        Sample period. [s]
    rms : float
        Standard deviation of the process, >= 0. [u, e.g. deg/s]
    frequency : float
        Centre frequency f0, in (0, 1/(2 dt)). [Hz]
    time_constant : float
        Damping time T (the line's FWHM is ``1 / (pi T)``). [s]
    rng : numpy.random.Generator, int or None
        Source of randomness, passed to :func:`numpy.random.default_rng`.

    Returns
    -------
    ndarray, shape (n,)
        [u]
    """
    n = _check_count(n)
    dt = positive(dt, "dt", "s")
    rms = nonnegative(rms, "rms", "u")
    f0 = _line_frequency(frequency, dt)
    time_constant = positive(time_constant, "time_constant", "s")
    rng = np.random.default_rng(rng)
    u = gauss_markov(n, dt, rms, time_constant, rng)
    v = gauss_markov(n, dt, rms, time_constant, rng)
    angle = 2.0 * math.pi * np.mod(f0 * dt * np.arange(n, dtype=np.float64), 1.0)
    return u * np.cos(angle) - v * np.sin(angle)


def _line_frequency(frequency, dt):
    f0 = positive(frequency, "frequency", "Hz")
    if f0 >= 0.5 / dt:
        raise GyrolabError(f"frequency = {f0:g} Hz is not below the Nyquist frequency {0.5 / dt:g} Hz of dt; "
                           "give a line frequency in (0, 1/(2 dt))")
    return f0


def bias_step(n, dt, time, size):
    """A bias that jumps once: 0 before `time`, `size` from the first sample at or after it.

    Sample k is taken at ``k dt`` (to 1e-9 of a sample, so that a time
    computed as k dt is sample k). Deterministic (no draws). Its overlapping
    Allan variance at ``tau = m dt``, for a step at least 2 m samples from both
    ends, is ``size**2 (2 m**2 + 1) / (6 m (n - 2 m + 1))``, about
    ``size**2 tau / (3 n dt)``: the slope of a rate random walk of
    ``K = size / sqrt(n dt)`` over this record.

    Parameters
    ----------
    n : int
        Number of samples.
    dt : float
        Sample period. [s]
    time : float
        When the bias jumps, from the first sample. [s]
    size : float
        The jump, of either sign. [u, e.g. deg/s]

    Returns
    -------
    ndarray, shape (n,)
        [u]
    """
    n = _check_count(n)
    dt = positive(dt, "dt", "s")
    time, size = _finite(time, "time", "s"), _finite(size, "size", "u")
    out = np.zeros(n)
    first = math.ceil(time / dt - 1e-9)  # a time k dt given as 3 * 0.1 = 0.30000000000000004 is sample k
    out[max(0, min(n, first)):] = size
    return out


def _finite(value, name, unit):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise GyrolabError(f"{name} must be a number [{unit}], got {value!r}") from None
    if not math.isfinite(v):
        raise GyrolabError(f"{name} must be a finite number [{unit}], got {value!r}")
    return v


def simulate_sensor(n, dt, noise, *, lowpass=None, lsb=None, bumps=(), offset=0.0, rng=None):
    """A sensor's rate error: IEEE noise, Gauss-Markov bumps, then its low-pass, then output rounding.

    The order is the physical one: the MEMS element's noise (N, B, K from
    :func:`simulate_noise`, plus the Gauss-Markov terms) goes through the
    sensor's DLPF (:func:`first_order_lowpass`) and is then rounded to the
    output LSB (:func:`round_to_lsb`) around a constant `offset` (a bias, so
    that rounding acts on a signal that is not centred on a step).

    Parameters
    ----------
    n : int
        Number of samples.
    dt : float
        Sample period. [s]
    noise : GyroNoise
        N, B, K in base units (:meth:`GyroNoise.from_datasheet` converts datasheet values).
    lowpass : float or None
        First-order low-pass time constant; None for none. [s]
    lsb : float or None
        Output resolution; None for no rounding. [deg/s]
    bumps : sequence of (sigma, correlation_time)
        Gauss-Markov terms: standard deviation [deg/s] and T_c [s].
    offset : float
        Constant added before rounding. [deg/s]
    rng : numpy.random.Generator, int or None
        Draws: those of :func:`simulate_noise`, then those of each bump in order.

    Returns
    -------
    ndarray, shape (n,)
        The rate the sensor outputs. [deg/s]
    """
    rng = np.random.default_rng(rng)
    x = simulate_noise(n, dt, noise, rng)
    for sigma, tc in bumps:
        x += gauss_markov(n, dt, sigma, tc, rng)
    if lowpass is not None:
        x = first_order_lowpass(x, dt, lowpass)
    x = x + float(offset)
    if lsb is not None:
        x = round_to_lsb(x, lsb)
    return x


__all__ += ["first_order_lowpass", "round_to_lsb", "gauss_markov", "drifting_line", "damped_oscillator",
            "bias_step", "simulate_sensor"]

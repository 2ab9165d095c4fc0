"""The temperature term of the drift model (eq. 3) identified from a static log: bias as a polynomial in T.

The paper takes its temperature term from the MPU-3050 datasheet, ``dA_t = (t - 25) * 0.1`` [deg/s]
(eq. 3, :data:`gyrolab.model.MPU3050`). A real board's term is found from a static log over a
temperature sweep (a cold soak and a warm-up, a heater): :func:`fit_thermal` fits, per gyro axis, the
zero-rate output as a polynomial in the die temperature,

    bias(T) = sum_k c_k (T - T_ref)^k,   k = 0 ... order (1 to 5),

and returns a :class:`ThermalFit` with each axis's :class:`AxisThermal`: the coefficients with their
covariance, the order and how it was chosen, the residual rms, the range covered, the slope at 25 degC
beside the datasheet's 0.1 (deg/s)/degC, and the heating vs cooling hysteresis when the log holds both.

How (each step a rule, not a tuning):

1. **Bins in temperature.** The samples are grouped into bins of equal width in T (about 40 over the
   range; a multiple of the sensor's step when it reads in coarse steps, whole degrees or 1/16 degC,
   so that every bin holds whole steps). Each bin gives one point: the mean temperature of its samples
   and the mean rate, with the standard error ``s / sqrt(n)``. So a long time at one temperature (the
   plateau at the end of a warm-up) is one point, not most of the data.
2. **Spikes** (single samples far from their bin) are left out of the bin means: a sample more than
   `spike_threshold` robust standard deviations (1.4826 MAD) from its bin's median; counted per axis.
3. **Weights** ``1 / (se_i^2 + s_b^2)``: the bin's own standard error plus a between-bin variance
   ``s_b^2`` that holds whatever the polynomial and the white part of the noise do not (slow bias
   wander, which the within-bin scatter does not see), found so that the weighted chi-square equals
   its degrees of freedom (Paule & Mandel 1982). No bin, however long, weighs more than ``1 / s_b^2``.
4. **Order** 1-5 by the Bayesian information criterion, ``BIC = chi2 + (order + 1) ln(bins)``, with
   the weights of the highest order's fit (the noise level the data show, not one a low order's misfit
   inflates); `order` fixes it instead.
5. **Uncertainties**: the coefficients' covariance ``(X^T W X)^-1`` of the chosen order's weighted fit,
   raised to that under the residual series' own noise model in every direction where that is larger: slow
   bias wander (bias instability, rate random walk) moves neighbouring bins together, which the fit's
   formula takes for independent scatter. The model is a parametric bootstrap of the fit: unit draws of
   each term N, B, K are binned and fitted as the data were, so that the polynomial takes up the same
   part of their wander as of the sensor's (a warm-up is smooth in time); the residuals' Allan variance
   is fitted as the sum of the terms' fitted draws' (non-negative least squares), and the same draws
   give the coefficients' covariance and the hysteresis statistic's variance. The slope at 25 degC of
   an order chosen by BIC takes the larger of its covariance's sigma and the rms error of the slope
   over draws of the model added to the fitted curve and fitted as the data were, the order chosen
   again (the choice follows the wander). The BIC's chi-squares are divided by
   ``(1 + rho) / (1 - rho)`` for the lag-1 correlation rho of the residuals from bin to bin. The slope
   and any value of the curve carry the covariance through (their gradient).

Everything is in deg/s and degC; :mod:`gyrolab.thermal_files` writes the flight stacks' forms (PX4's
``TC_G*`` in rad/s about the range's middle, ArduPilot's ``INS_TCAL*`` about 35 degC).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import optimize

from .errors import InputError, OptionError
from .model import MPU3050
from .simulate import GyroNoise, simulate_noise

__all__ = ["ORDERS", "MIN_RANGE", "SPIKE_THRESHOLD", "Polynomial", "Hysteresis", "AxisThermal", "ThermalFit",
           "fit_thermal", "temperature_direction"]

#: The polynomial orders :func:`fit_thermal` chooses from.
ORDERS = (1, 2, 3, 4, 5)
#: A temperature range narrower than this is warned about (the flight stacks' own minimum). [degC]
MIN_RANGE = 10.0
#: Robust standard deviations from its bin's median beyond which a sample is a spike. [1]
SPIKE_THRESHOLD = 8.0
#: Bins over the temperature range when the sensor's step allows. [1]
TARGET_BINS = 40
#: Draws of each noise term's unit surrogate behind the noise model (step 5 of the module). [1]
SURROGATES = 64
#: The noise model's Allan variance reaches cluster times of the log's duration over this. [1]
NOISE_TAU_DIVISOR = 4
#: Of the draws, those whose Allan variance gives the noise model's basis. [1]
ALLAN_DRAWS = 32
#: The noise model's Allan variance starts its clusters every m // STRIDE_SHARE samples (m the cluster size). [1]
STRIDE_SHARE = 4
#: The noise is drawn at the rate of blocks of samples, at most this many. [1]
MAX_BLOCKS = 1 << 14
#: Fewest samples a bin needs to be a point of the fit. [samples]
MIN_BIN_SAMPLES = 3
#: The datasheet's temperature coefficient and reference that the paper uses (eq. 3). [(deg/s)/degC], [degC]
PAPER_SLOPE = MPU3050.temp_coefficient
PAPER_REFERENCE = MPU3050.reference_temperature


@dataclass(frozen=True)
class Polynomial:
    """A polynomial in temperature with its coefficients' covariance: ``p(T) = sum_k c_k (T - reference)^k``.

    Attributes
    ----------
    reference : float
        The temperature the powers are taken about. [degC]
    coefficients : ndarray, shape (order + 1,)
        ``c_0 ... c_order``, constant first. [deg/s / degC^k]
    covariance : ndarray, shape (order + 1, order + 1)
        Their covariance. [(deg/s)^2 / degC^(j+k)]
    """

    reference: float
    coefficients: np.ndarray
    covariance: np.ndarray

    @property
    def order(self):
        """The highest power. [1]"""
        return len(self.coefficients) - 1

    @property
    def sigmas(self):
        """One-sigma uncertainty of each coefficient. [deg/s / degC^k]"""
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    def __call__(self, temperature):
        """The polynomial at `temperature` [degC]. [deg/s]"""
        x = np.asarray(temperature, dtype=np.float64) - self.reference
        return np.polynomial.polynomial.polyval(x, self.coefficients)

    def uncertainty(self, temperature):
        """One-sigma uncertainty of the polynomial's value at `temperature` [degC]. [deg/s]"""
        x = np.atleast_1d(np.asarray(temperature, dtype=np.float64)) - self.reference
        basis = np.vander(x, self.order + 1, increasing=True)
        var = np.einsum("ij,jk,ik->i", basis, self.covariance, basis)
        out = np.sqrt(np.clip(var, 0.0, None))
        return out if np.ndim(temperature) else float(out[0])

    def slope(self, temperature):
        """The derivative dp/dT at `temperature` [degC] and its one-sigma uncertainty. [(deg/s)/degC]"""
        x = float(temperature) - self.reference
        grad = np.array([k * x ** (k - 1) if k else 0.0 for k in range(self.order + 1)])
        value = float(grad @ self.coefficients)
        return value, float(math.sqrt(max(grad @ self.covariance @ grad, 0.0)))

    def about(self, reference):
        """The same polynomial with its powers taken about another `reference` [degC] (covariance carried)."""
        d = float(reference) - self.reference  # T - old = (T - new) + d
        n = self.order + 1
        # c'_j = sum_k c_k C(k, j) d^(k - j): a linear map of the coefficients
        jac = np.zeros((n, n))
        for k in range(n):
            for j in range(k + 1):
                jac[j, k] = math.comb(k, j) * d ** (k - j)
        return Polynomial(float(reference), jac @ self.coefficients, jac @ self.covariance @ jac.T)

    def scaled(self, factor):
        """The polynomial times `factor` (a unit change, e.g. deg/s -> rad/s)."""
        return Polynomial(self.reference, self.coefficients * factor, self.covariance * factor ** 2)

    def padded(self, order):
        """The same polynomial written to `order` (zero coefficients above its own, with zero variance)."""
        n = order + 1
        if n < len(self.coefficients):
            raise ValueError(f"cannot write an order-{self.order} polynomial as order {order}")
        c = np.zeros(n)
        c[: len(self.coefficients)] = self.coefficients
        cov = np.zeros((n, n))
        cov[: len(self.coefficients), : len(self.coefficients)] = self.covariance
        return Polynomial(self.reference, c, cov)

    def to_dict(self, unit="deg/s"):
        """JSON-ready: reference [degC], coefficients and sigmas with their units, constant first."""
        return {
            "reference_temperature_degC": self.reference,
            "coefficients": [float(c) for c in self.coefficients],
            "sigmas": [float(s) for s in self.sigmas],
            "units": [unit if k == 0 else f"{unit}/degC^{k}" for k in range(self.order + 1)],
            "covariance": [[float(v) for v in row] for row in self.covariance],
        }


@dataclass(frozen=True)
class Hysteresis:
    """Heating vs cooling: the bias at the same temperature on the way up minus on the way down.

    Attributes
    ----------
    heating_range, cooling_range : tuple of float
        The temperatures covered while heating and while cooling. [degC]
    overlap : tuple of float
        The range both cover, where the difference is measured. [degC]
    bins : int
        Temperature bins in the overlap with samples of both directions.
    mean_difference : float
        Mean over those bins of bias(heating) - bias(cooling). [deg/s]
    mean_difference_sigma : float or None
        Its one-sigma uncertainty: the bins' scatter / sqrt(bins), raised to the residuals' noise model's
        where that is larger (bias wander correlated from bin to bin: the minutes between heating past a
        temperature and cooling past it again); None with a single bin and no noise model. [deg/s]
    max_difference : float
        The largest difference in absolute value, with its sign. [deg/s]
    """

    heating_range: tuple
    cooling_range: tuple
    overlap: tuple
    bins: int
    mean_difference: float
    mean_difference_sigma: float | None
    max_difference: float

    def to_dict(self):
        """JSON-ready, with units in the keys."""
        return {
            "heating_range_degC": list(self.heating_range),
            "cooling_range_degC": list(self.cooling_range),
            "overlap_degC": list(self.overlap),
            "bins": self.bins,
            "mean_difference_dps": self.mean_difference,
            "mean_difference_sigma_dps": self.mean_difference_sigma,
            "max_difference_dps": self.max_difference,
        }


@dataclass(frozen=True)
class AxisThermal:
    """One gyro axis's bias as a polynomial in temperature (eq. 3 identified).

    Attributes
    ----------
    axis : str
    polynomial : Polynomial
        bias(T) of the chosen order, about the range's middle. [deg/s]
    cubic : Polynomial
        The best polynomial of order 3 or less, written as a cubic (the flight stacks take a cubic):
        `polynomial` padded when its order is 3 or less, else the weighted fit of order 3. [deg/s]
    order : int
        The chosen order.
    chosen_by : {"bic", "given"}
        Whether the order was chosen from the data (information criterion) or given.
    criterion : dict of int to float
        BIC of each order tried (lower is better). [1]
    between_bin_sigma : float
        The between-bin standard deviation of the weights (step 3 of the module). [deg/s]
    residual_rms : float
        RMS of the bin means about the fit. [deg/s]
    sample_residual_rms : float
        RMS of the samples (spikes left out) about the fit: the noise left after compensation. [deg/s]
    spikes : int
        Samples left out as spikes.
    slope_25 : float
        dbias/dT at 25 degC, beside the paper's :data:`PAPER_SLOPE` (eq. 3). [(deg/s)/degC]
    slope_25_sigma : float
        Its one-sigma uncertainty, the order's choice included when BIC chose it (step 5). [(deg/s)/degC]
    bins : dict of str to ndarray
        The fit's points: ``temperature`` (mean T of each bin) [degC], ``bias`` [deg/s], ``sigma`` (the
        bin's standard error) [deg/s], ``weight`` [1/(deg/s)^2], ``samples``.
    hysteresis : Hysteresis or None
        Heating vs cooling, when the log holds both over a common range.
    widening : float
        The largest factor the residuals' noise model raised a coefficient's sigma by (1: the fit's
        formula held; step 5 of the module). [1]
    noise_terms : dict of str to float
        That noise model: ``N`` [deg/sqrt(s)], ``B`` [deg/s], ``K`` [deg/s/sqrt(s)]; empty without `dt`.
    """

    axis: str
    polynomial: Polynomial
    cubic: Polynomial
    order: int
    chosen_by: str
    criterion: dict
    between_bin_sigma: float
    residual_rms: float
    sample_residual_rms: float
    spikes: int
    slope_25: float
    slope_25_sigma: float
    bins: dict
    hysteresis: Hysteresis | None = None
    widening: float = 1.0
    noise_terms: dict = field(default_factory=dict)

    def to_dict(self):
        """JSON-ready, with units."""
        return {
            "order": self.order,
            "chosen_by": self.chosen_by,
            "bic": {str(k): v for k, v in self.criterion.items()},
            "polynomial_dps": self.polynomial.to_dict(),
            "cubic_dps": self.cubic.to_dict(),
            "slope_at_25degC_dps_per_degC": self.slope_25,
            "slope_at_25degC_sigma_dps_per_degC": self.slope_25_sigma,
            "paper_slope_dps_per_degC": PAPER_SLOPE,
            "slope_over_paper": self.slope_25 / PAPER_SLOPE,
            "between_bin_sigma_dps": self.between_bin_sigma,
            "residual_rms_dps": self.residual_rms,
            "sample_residual_rms_dps": self.sample_residual_rms,
            "spikes": self.spikes,
            "hysteresis": None if self.hysteresis is None else self.hysteresis.to_dict(),
            "sigma_widening": self.widening,
            "residual_noise_terms": {"N_deg_per_sqrt_s": self.noise_terms.get("N"),
                                     "B_dps": self.noise_terms.get("B"),
                                     "K_dps_per_sqrt_s": self.noise_terms.get("K")},
            "bins": {k: [float(v) for v in a] for k, a in self.bins.items()},
        }


@dataclass(frozen=True)
class ThermalFit:
    """The temperature term of every gyro axis of a log (:func:`fit_thermal`).

    Attributes
    ----------
    axes : dict of str to AxisThermal
    t_min, t_max : float
        The temperature range of the log. [degC]
    resolution : float
        The temperature sensor's step found in the data (0 when it reads finely). [degC]
    bin_width : float
        Width of the temperature bins. [degC]
    samples : int
    heating_fraction, cooling_fraction : float or None
        Share of the samples taken while the temperature rose, fell (None without time stamps). [1]
    notes : list of str
        Everything worth saying: a narrow range, a slope extrapolated to 25 degC, an order limited by
        the bins, spikes left out, a dead axis.
    axis_names : tuple of str
        Every gyro axis given, in order (a dead axis is among them but not in `axes`): the exports
        place each axis by its position here.
    """

    axes: dict
    t_min: float
    t_max: float
    resolution: float
    bin_width: float
    samples: int
    heating_fraction: float | None = None
    cooling_fraction: float | None = None
    notes: list = field(default_factory=list)
    axis_names: tuple = ()

    @property
    def span(self):
        """The temperature range covered. [degC]"""
        return self.t_max - self.t_min

    @property
    def reference(self):
        """The middle of the range, the reference of the polynomials. [degC]"""
        return 0.5 * (self.t_min + self.t_max)

    def compensate(self, gyro, temperature):
        """The rates with bias(T) removed (the temperature clamped to the range fitted, as the firmwares do).

        Parameters
        ----------
        gyro : dict of str to array_like
            Rate per axis (those of the fit). [deg/s]
        temperature : array_like
            Temperature at each sample. [degC]

        Returns
        -------
        dict of str to ndarray
            ``rate - bias(T)`` per axis. [deg/s]
        """
        t = np.clip(np.asarray(temperature, dtype=np.float64), self.t_min, self.t_max)
        return {a: np.asarray(gyro[a], dtype=np.float64) - fit.polynomial(t) for a, fit in self.axes.items()}

    def to_dict(self):
        """JSON-ready, every value with its unit in its key or beside it."""
        return {
            "equation": "bias(T) = sum_k c_k (T - T_ref)^k per axis; the paper's eq. 3 is order 1, "
                        f"c_1 = {PAPER_SLOPE} (deg/s)/degC about {PAPER_REFERENCE} degC",
            "temperature_range_degC": [self.t_min, self.t_max],
            "temperature_span_degC": self.span,
            "reference_temperature_degC": self.reference,
            "temperature_resolution_degC": self.resolution,
            "bin_width_degC": self.bin_width,
            "samples": self.samples,
            "heating_fraction": self.heating_fraction,
            "cooling_fraction": self.cooling_fraction,
            "axis_names": list(self.axis_names),
            "axes": {a: fit.to_dict() for a, fit in self.axes.items()},
            "notes": [str(n) for n in self.notes],
        }


# --------------------------------------------------------------------------- checks


def _temperature(temperature, n, file):
    if temperature is None:
        raise InputError("the log records no temperature", "name the temperature column with {@temperature_column}",
                         file=file)
    t = np.asarray(temperature, dtype=np.float64)
    if t.ndim != 1 or t.size != n:
        raise InputError(f"the temperature has {t.size} samples but the rates have {n}",
                         "give one temperature per sample [degC]", file=file)
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise InputError(f"the temperature is missing (NaN or inf) at {bad.size} samples, the first sample {bad[0]}",
                         "repair or remove those samples (gyrolab never interpolates silently)", file=file)
    lo, hi = float(t.min()), float(t.max())
    if hi == lo:
        raise InputError(f"the temperature is constant ({lo:g} degC) over the whole log",
                         "a thermal fit needs a log over a temperature sweep (a cold soak then a warm-up); "
                         "check that the column is the temperature", file=file)
    return t, lo, hi


def _resolution(t):
    """The sensor's step: the smallest spacing of the distinct values when they repeat (a coarse sensor); else 0."""
    levels = np.unique(t)
    if levels.size > max(t.size // 4, 2) or levels.size < 2:
        return 0.0
    step = float(np.min(np.diff(levels)))
    # a coarse sensor's levels are whole multiples of its step (1 degC, 1/16 degC ...)
    ratio = np.diff(levels) / step
    return step if np.allclose(ratio, np.round(ratio), atol=0.02) else 0.0


def _bins(t, lo, hi, resolution, bin_width):
    width = (hi - lo) / TARGET_BINS if bin_width is None else float(bin_width)
    if not width > 0:
        raise OptionError("bin_width", "{@bin_width} must be > 0 [degC]")
    start = lo
    if resolution > 0:
        width = resolution * max(1, math.ceil(width / resolution - 1e-9))
        start = lo - 0.5 * resolution  # bin edges between the sensor's levels
    index = np.floor((t - start) / width).astype(np.int64)
    return np.clip(index, 0, None), width


# --------------------------------------------------------------------------- the fit


def _weighted_fit(x, y, w, order):
    """Weighted least squares of y on powers of x; coefficients, the inverse normal matrix and chi-square."""
    basis = np.vander(x, order + 1, increasing=True)
    sw = np.sqrt(w)
    q, r = np.linalg.qr(basis * sw[:, None])
    coef = np.linalg.solve(r, q.T @ (y * sw))
    rinv = np.linalg.inv(r)
    resid = y - basis @ coef
    return coef, rinv @ rinv.T, float(np.sum(w * resid ** 2)), resid


def _paule_mandel(x, y, se2, order):
    """Between-bin variance s_b^2 >= 0 with weighted chi-square = dof, and the fit with those weights."""
    dof = x.size - order - 1
    fit = _weighted_fit(x, y, 1.0 / se2, order)
    if dof <= 0 or fit[2] <= dof:
        return 0.0, fit
    lo, hi = 0.0, max(float(np.var(y)), float(np.max(se2)))
    while _weighted_fit(x, y, 1.0 / (se2 + hi), order)[2] > dof:
        hi *= 4.0
    for _ in range(60):  # chi2 falls monotonically as s_b^2 grows: bisection to 2^-60 of the bracket
        mid = 0.5 * (lo + hi)
        if _weighted_fit(x, y, 1.0 / (se2 + mid), order)[2] > dof:
            lo = mid
        else:
            hi = mid
    tau2 = 0.5 * (lo + hi)
    return tau2, _weighted_fit(x, y, 1.0 / (se2 + tau2), order)


def _in_degrees(coef, cov, centre, scale):
    """Coefficients of powers of (T - centre)/scale as those of powers of (T - centre) [degC^k]."""
    d = scale ** -np.arange(coef.size, dtype=np.float64)
    return Polynomial(float(centre), coef * d, cov * np.outer(d, d))


def _spikes(y, index, threshold):
    """Mask of the samples more than `threshold` robust sigmas from their bin's median."""
    keep = np.ones(y.size, dtype=bool)
    order = np.argsort(index, kind="stable")
    bounds = np.flatnonzero(np.diff(index[order])) + 1
    for group in np.split(order, bounds):
        v = y[group]
        med = np.median(v)
        mad = 1.4826 * np.median(np.abs(v - med))
        if mad > 0:
            keep[group] = np.abs(v - med) <= threshold * mad
    return keep


def _bin_means(t, y, index, keep):
    """Per bin with enough kept samples: mean T, mean y, the standard error of the mean y, and counts."""
    idx = index[keep]
    nbin = int(index.max()) + 1
    count = np.bincount(idx, minlength=nbin).astype(np.float64)
    sum_t = np.bincount(idx, weights=t[keep], minlength=nbin)
    sum_y = np.bincount(idx, weights=y[keep], minlength=nbin)
    ok = count >= MIN_BIN_SAMPLES
    mean_y = np.divide(sum_y, count, out=np.zeros(nbin), where=count > 0)
    dev2 = np.bincount(idx, weights=(y[keep] - mean_y[idx]) ** 2, minlength=nbin)
    var = np.divide(dev2, count - 1, out=np.zeros(nbin), where=count > 1)
    return (sum_t[ok] / count[ok], mean_y[ok], var[ok] / count[ok], count[ok].astype(np.int64), np.flatnonzero(ok))


def _inflation(resid, w):
    """Variance inflation ``(1 + rho) / (1 - rho)`` of residuals correlated from bin to bin (>= 1).

    rho is the lag-1 autocorrelation of the standardised residuals in temperature order (clipped to
    [0, 0.9]): slow bias wander (bias instability, rate random walk) moves neighbouring bins together,
    which the between-bin variance alone treats as independent scatter.
    """
    z = resid * np.sqrt(w)
    if z.size < 4 or not np.any(z):
        return 1.0
    rho = min(max(float(np.sum(z[1:] * z[:-1]) / np.sum(z * z)), 0.0), 0.9)
    return (1.0 + rho) / (1.0 - rho)


def _cluster_averages(rates, sizes, stride=STRIDE_SHARE):
    """Allan variance of each row of `rates` at each cluster size m, from every max(1, m // `stride`)-th
    cluster start, or every start with `stride` 0 (NIST SP 1065 eq. 11 where it is every start). [unit^2]

    The batched form of :func:`gyrolab.allan.allan_deviation`'s overlapping estimator, for the many
    surrogate series of the noise model (tests/test_thermal.py checks it against that at stride 0): starts
    closer than a fraction of m add little information, and the data and their surrogates share it.
    """
    c = np.concatenate([np.zeros((rates.shape[0], 1)), np.cumsum(rates, axis=1)], axis=1)
    n = c.shape[1]
    out = np.empty((rates.shape[0], len(sizes)))
    for j, m in enumerate(sizes):
        step = max(1, m // stride) if stride else 1
        d = c[:, 2 * m::step] - 2.0 * c[:, m:n - m:step] + c[:, :n - 2 * m:step]
        out[:, j] = np.mean(d * d, axis=1) / (2.0 * m * m)
    return out


class _Surrogates:
    """Unit-noise draws of each term N, B, K (:func:`gyrolab.simulate.simulate_noise`), at the rate of blocks
    of samples (at most :data:`MAX_BLOCKS`), with their temperature-bin means: one set per log, shared by its
    axes and orders. Every noise quantity of the fit is linear in the noise, so its covariance under a model
    (N, B, K) is ``sum_X X^2 (that of X's unit draws)``."""

    def __init__(self, n, dt, index, direction, rng):
        b = max(1, -(-n // MAX_BLOCKS))
        self.b, self.m = b, n // b
        centre = np.arange(self.m) * b + b // 2
        self.index = index[centre]
        self.direction = None if direction is None else direction[centre]
        self.nbin = int(index.max()) + 1
        self.count = np.bincount(self.index, minlength=self.nbin).astype(np.float64)
        order = np.argsort(self.index, kind="stable")
        bounds = np.searchsorted(self.index[order], np.arange(self.nbin + 1))
        top = max(2, self.m // NOISE_TAU_DIVISOR)
        self.sizes = np.unique(np.round(np.logspace(0, math.log10(top), 5 * int(math.log10(top) + 1))).astype(int))
        self.units, self.means = {}, {}
        for term, name in (("N", "angle_random_walk"), ("B", "bias_instability"), ("K", "rate_random_walk")):
            u = np.array([simulate_noise(self.m, b * dt, GyroNoise(**{name: 1.0}), rng) for _ in range(SURROGATES)])
            c = np.concatenate([np.zeros((SURROGATES, 1)), np.cumsum(u[:, order], axis=1)], axis=1)
            sums = c[:, bounds[1:]] - c[:, bounds[:-1]]
            self.units[term] = u
            self.means[term] = np.divide(sums, self.count, out=np.zeros_like(sums), where=self.count > 0)

    def blocks(self, values):
        """Block means of a per-sample series."""
        return values[: self.m * self.b].reshape(self.m, self.b).mean(axis=1)

    def hysteresis_weights(self, both):
        """Weights h over the blocks with ``h . r`` the hysteresis statistic of a residual series r
        (:func:`_hysteresis`: the mean over the bins `both` of heating minus cooling), or None where the
        blocks do not hold it."""
        up, down = self.direction > 0, self.direction < 0
        n_up = np.bincount(self.index[up], minlength=self.nbin)
        n_dn = np.bincount(self.index[down], minlength=self.nbin)
        use = both & (n_up > 0) & (n_dn > 0)
        if not use.any():
            return None
        k = self.index
        h = (np.where(up & use[k], 1.0 / np.maximum(n_up[k], 1), 0.0)
             - np.where(down & use[k], 1.0 / np.maximum(n_dn[k], 1), 0.0))
        return h / np.count_nonzero(use)

    def bin_draws(self, terms, bins):
        """:data:`SURROGATES` draws of the bins' noise under the model `terms` (N, B, K). [deg/s]"""
        return sum(terms.get(k, 0.0) * self.means[k][:, bins] for k in "NBK")

    def model(self, series, keep, xs, a_matrix, bins, hysteresis=None):
        """The residual series' noise model, absorption by the fit included, and what it gives the fit.

        The fit of a polynomial in T takes up part of the slow wander (a warm-up is smooth in time), so the
        residuals show less of it than the sensor has. Each unit draw is fitted as the data were (its bin means
        through `a_matrix`, its curve removed from it): the Allan variance of the residual series (block means,
        spikes at 0), at cluster times up to a :data:`NOISE_TAU_DIVISOR`-th of the log, is then fitted as
        ``sum_X X^2 g_X(tau)``, g_X the mean Allan variance of X's fitted unit draws, by non-negative least
        squares weighted by the surrogates' own scatter at each tau (two passes). The same fitted draws give the
        coefficients' covariance and the hysteresis statistic's variance under that model.

        Returns
        -------
        cov : ndarray
            The coefficients' covariance. [as a_matrix's rows, squared]
        terms : dict of str to float
            N [deg/sqrt(s)], B [deg/s], K [deg/s/sqrt(s)].
        hysteresis_variance : float or None
            The variance of ``hysteresis . r``. [(deg/s)^2]
        """
        basis = np.vander(self.blocks(xs), a_matrix.shape[0], increasing=True)
        coefs = {k: e[:, bins] @ a_matrix.T for k, e in self.means.items()}
        fitted = {k: self.units[k][:ALLAN_DRAWS] - coefs[k][:ALLAN_DRAWS] @ basis.T for k in coefs}
        avars = np.array([_cluster_averages(fitted[k], self.sizes) for k in "NBK"])  # (term, draw, tau)
        g, var = avars.mean(axis=1).T, avars.var(axis=1).T
        observed = _cluster_averages(self.blocks(np.where(keep, series, 0.0))[None, :], self.sizes)[0]
        if not np.all(observed > 0):
            return np.zeros((a_matrix.shape[0],) * 2), {}, None  # a residual without noise: the formula's alone
        scale = observed
        for _ in range(3):
            gw = g / scale[:, None]
            norm = np.maximum(np.linalg.norm(gw, axis=0), np.finfo(float).tiny)
            q = optimize.nnls(gw / norm, observed / scale)[0] / norm
            spread = np.sqrt(var @ q ** 2)  # the estimator's scatter under the model (cross terms aside)
            if not np.all(spread > 0):
                break
            scale = spread
        cov = sum(q[i] * (coefs[k].T @ coefs[k]) for i, k in enumerate("NBK")) / SURROGATES
        hvar = None
        if hysteresis is not None:
            hvar = float(sum(q[i] * np.mean((self.units[k] @ hysteresis - coefs[k] @ (basis.T @ hysteresis)) ** 2)
                             for i, k in enumerate("NBK")))
        return cov, {k: float(math.sqrt(q[i])) for i, k in enumerate("NBK")}, hvar


def _widened(cov, x, w, sur, series, keep, xs, bins, hysteresis=None):
    """The weighted fit's covariance raised to the noise model's in every direction where that is larger.

    Both estimate the same thing: the noise model (:meth:`_Surrogates.model`) sees noise correlated from
    bin to bin, the fit's formula the scatter about the curve. The result is the least covariance that
    holds both: any linear combination of the coefficients (a slope, a coefficient about another
    temperature) has at least the larger of their variances, with the correlations of whichever is
    larger there (a rate random walk's are not the formula's). Without surrogates (no `dt`: no time
    scale for the noise) the formula's alone.

    Returns
    -------
    cov : ndarray
    widening : float
        The largest factor a sigma was raised by. [1]
    terms : dict of str to float
        The noise model: N [deg/sqrt(s)], B [deg/s], K [deg/s/sqrt(s)] (empty without one).
    hysteresis_variance : float or None
        The hysteresis statistic's variance under the noise model. [(deg/s)^2]
    """
    if sur is None:
        return cov, 1.0, {}, None
    basis = np.vander(x, cov.shape[0], increasing=True)
    a_matrix = cov @ (basis * w[:, None]).T
    noise, terms, hvar = sur.model(series, keep, xs, a_matrix, bins, hysteresis)
    values, vectors = np.linalg.eigh(noise)
    if not values.min() > 1e-12 * values.max():  # no noise model of full rank: the variances raised alone
        ratio = np.sqrt(np.maximum(np.diag(noise) / np.maximum(np.diag(cov), np.finfo(float).tiny), 1.0))
        return cov * np.outer(ratio, ratio), float(ratio.max()), terms, hvar
    # the least covariance at least as large as both in every direction (every linear combination of the
    # coefficients, a slope or a re-centred coefficient, has at least either's variance): with S = root of
    # the noise model's, S (max(1, eigenvalues of S^-1 C S^-1)) S
    root = (vectors * np.sqrt(values)) @ vectors.T
    inv = (vectors / np.sqrt(values)) @ vectors.T
    lam, u = np.linalg.eigh(inv @ cov @ inv)
    both = root @ ((u * np.maximum(lam, 1.0)) @ u.T) @ root
    both = 0.5 * (both + both.T)
    ratio = np.sqrt(np.diag(both) / np.maximum(np.diag(cov), np.finfo(float).tiny))
    return both, float(max(ratio.max(), 1.0)), terms, hvar


def _choose_order(x, y, se2, orders):
    """BIC of each order, with the weights of the highest order's fit (its between-bin variance) and its
    residuals' correlation (:func:`_inflation`) dividing every chi-square."""
    tau2, (_, _, _, resid) = _paule_mandel(x, y, se2, max(orders))
    w = 1.0 / (se2 + tau2)
    c = _inflation(resid, w)
    bic = {p: _weighted_fit(x, y, w, p)[2] / c + (p + 1) * math.log(x.size) for p in orders}
    return min(bic, key=bic.get), bic


def _batch_fit(x, y, w, order):
    """:func:`_weighted_fit` of each row of `y` with its row of weights `w` (normal equations, x in [-1, 1]):
    coefficients (rows, order + 1), chi-squares, residuals."""
    basis = np.vander(x, order + 1, increasing=True)
    normal = np.einsum("dn,ni,nj->dij", w, basis, basis)
    coef = np.linalg.solve(normal, np.einsum("dn,ni->di", w * y, basis)[..., None])[..., 0]
    resid = y - coef @ basis.T
    return coef, np.sum(w * resid ** 2, axis=1), resid


def _batch_paule_mandel(x, y, se2, order, steps=50):
    """:func:`_paule_mandel` of each row of `y` (bisection on every row at once); the rows' s_b^2 and fits."""
    dof = x.size - order - 1
    rows = len(y)
    tau2 = np.zeros(rows)
    first = _batch_fit(x, y, np.broadcast_to(1.0 / se2, y.shape), order)
    spread = dof > 0 and first[1] > dof
    if np.any(spread):
        lo = np.zeros(rows)
        hi = np.full(rows, max(float(np.max(np.var(y, axis=1))), float(np.max(se2))))
        while np.any(_batch_fit(x, y, 1.0 / (se2 + hi[:, None]), order)[1] > dof):
            hi *= 4.0
        for _ in range(steps):  # chi2 falls monotonically as s_b^2 grows: bisection to 2^-steps of the bracket
            mid = 0.5 * (lo + hi)
            above = _batch_fit(x, y, 1.0 / (se2 + mid[:, None]), order)[1] > dof
            lo, hi = np.where(above, mid, lo), np.where(above, hi, mid)
        tau2 = np.where(spread, 0.5 * (lo + hi), 0.0)
    return tau2, _batch_fit(x, y, 1.0 / (se2 + tau2[:, None]), order)


def _chosen_slope_sigma(x, coef, se2, orders, draws, at):
    """Uncertainty of the slope dp/dx at `at` with the order choice included. [deg/s per unit x]

    The fitted curve `coef` at the bins, plus each of the noise model's `draws`, is fitted as the data were
    (the order chosen as :func:`_choose_order` does, then the Paule-Mandel fit): the rms of the slope's
    error. A choice that follows the wander (a higher order where the wander bends) moves the slope by
    more than the chosen order's covariance says; this holds that.
    """
    def slope(c):
        k = np.arange(1, c.shape[-1])
        return np.sum(c[..., 1:] * k * at ** (k - 1), axis=-1)

    y = np.polynomial.polynomial.polyval(x, coef) + draws
    tau2, (_, _, resid) = _batch_paule_mandel(x, y, se2, max(orders))
    w = 1.0 / (se2 + tau2[:, None])
    c = np.array([_inflation(r, wr) for r, wr in zip(resid, w)])
    bic = np.array([_batch_fit(x, y, w, p)[1] / c + (p + 1) * math.log(x.size) for p in orders])
    chosen = np.asarray(orders)[np.argmin(bic, axis=0)]
    errors = np.empty(len(y))
    for p in np.unique(chosen):
        rows = chosen == p
        errors[rows] = slope(_batch_paule_mandel(x, y[rows], se2, int(p))[1][0]) - slope(coef)
    return float(np.sqrt(np.mean(errors ** 2)))


def temperature_direction(temperature, dt, *, window=None, resolution=0.0):
    """Whether the temperature rises (+1), falls (-1) or holds (0) at each sample.

    The temperature is smoothed by a moving mean over `window`, and a sample is heating or cooling when
    the smoothed temperature changes over one window by more than the larger of 0.1 degC and the
    sensor's step (so that a coarse sensor's flicker between two levels is "holding").

    Parameters
    ----------
    temperature : array_like, shape (n,)
        [degC]
    dt : float
        Sample period. [s]
    window : float, optional
        Smoothing window; default the larger of 60 s and a fiftieth of the log. [s]
    resolution : float, default 0
        The sensor's step. [degC]

    Returns
    -------
    ndarray of int8, shape (n,)
    """
    t = np.asarray(temperature, dtype=np.float64)
    n = t.size
    if window is None:
        window = max(60.0, n * dt / 50.0)
    m = int(min(max(round(window / dt), 1), max(n // 2, 1)))
    c = np.concatenate([[0.0], np.cumsum(t - t[0])])
    lo = np.clip(np.arange(n) - m // 2, 0, n - m)
    smooth = (c[lo + m] - c[lo]) / m + t[0]  # mean over [lo, lo + m)
    half = max(m // 2, 1)
    ahead = smooth[np.clip(np.arange(n) + half, 0, n - 1)]
    behind = smooth[np.clip(np.arange(n) - half, 0, n - 1)]
    change = ahead - behind
    threshold = max(0.1, float(resolution))
    return np.where(change > threshold, 1, np.where(change < -threshold, -1, 0)).astype(np.int8)


def _hysteresis(t, resid, direction, index, keep):
    """Heating minus cooling of the fit's residuals, bin by bin where both directions have samples.

    Returns the :class:`Hysteresis` (None without both directions) and the mask of the bins it uses; its
    sigma is the bins' scatter, which :func:`fit_thermal` raises to the noise model's where that is larger.
    """
    up, down = keep & (direction > 0), keep & (direction < 0)
    if not up.any() or not down.any():
        return None, None
    nbin = int(index.max()) + 1
    n_up = np.bincount(index[up], minlength=nbin)
    n_dn = np.bincount(index[down], minlength=nbin)
    s_up = np.bincount(index[up], weights=resid[up], minlength=nbin)
    s_dn = np.bincount(index[down], weights=resid[down], minlength=nbin)
    t_all = np.bincount(index[up | down], weights=t[up | down], minlength=nbin)
    both = (n_up >= MIN_BIN_SAMPLES) & (n_dn >= MIN_BIN_SAMPLES)
    diffs = s_up[both] / n_up[both] - s_dn[both] / n_dn[both]
    temps = t_all[both] / (n_up[both] + n_dn[both])
    if len(diffs) == 0:
        return None, both
    k = int(np.argmax(np.abs(diffs)))
    return Hysteresis(
        heating_range=(float(t[up].min()), float(t[up].max())),
        cooling_range=(float(t[down].min()), float(t[down].max())),
        overlap=(float(temps.min()), float(temps.max())),
        bins=int(len(diffs)),
        mean_difference=float(np.mean(diffs)),
        mean_difference_sigma=float(np.std(diffs, ddof=1) / math.sqrt(len(diffs))) if len(diffs) > 1 else None,
        max_difference=float(diffs[k]),
    ), both


def fit_thermal(temperature, gyro, *, dt=None, order=None, bin_width=None, spike_threshold=SPIKE_THRESHOLD,
                rng=0, file=None):
    """Bias of each gyro axis as a polynomial in temperature, from a static log (eq. 3 identified).

    Parameters
    ----------
    temperature : array_like, shape (n,) or None
        Die temperature at each sample. [degC] None (a log that records none) raises, saying so.
    gyro : dict of str to array_like, shape (n,)
        Rate per axis, the sensor at rest. [deg/s]
    dt : float, optional
        Sample period; with it, heating and cooling are told apart (:func:`temperature_direction`), the
        hysteresis measured, and the uncertainties see noise correlated in time (step 5). [s]
    order : int, optional
        The polynomial order, 1 to 5; default chosen per axis by BIC (the module's step 4).
    bin_width : float, optional
        Width of the temperature bins; default a 40th of the range (rounded up to whole sensor steps). [degC]
    spike_threshold : float, default 8
        Robust standard deviations from the bin's median beyond which a sample is a spike. [1]
    rng : numpy.random.Generator, int or None, default 0
        The draws of the residual noise model (step 5 of the module; with `dt` only); the default seed
        makes the result reproducible.
    file : str or Path, optional
        The log, named in messages.

    Returns
    -------
    ThermalFit

    Raises
    ------
    InputError
        No temperature, a temperature missing at some samples or constant, too few temperature bins.
    OptionError
        An order outside 1-5 or above what the bins allow; a bin width <= 0.
    """
    if not gyro:
        raise InputError("the log has no gyro axis", file=file)
    rates = {a: np.asarray(v, dtype=np.float64) for a, v in gyro.items()}
    n = next(iter(rates.values())).size
    t, lo, hi = _temperature(temperature, n, file)
    if order is not None and order not in ORDERS:
        raise OptionError("order", f"{{@order}} must be one of {', '.join(map(str, ORDERS))}, got {order!r}")
    if not spike_threshold > 0:
        raise OptionError("spike_threshold", "{@spike_threshold} must be > 0 [1]")
    rng = np.random.default_rng(rng)
    notes = []
    if hi - lo < MIN_RANGE:
        notes.append(f"the temperature covers only {hi - lo:.3g} degC ({lo:.4g} to {hi:.4g} degC), under the "
                     f"{MIN_RANGE:g} degC the flight stacks ask of a calibration: the fit holds only in this range "
                     "and its higher coefficients are weak; log a wider sweep")
    resolution = _resolution(t)
    if resolution > 0:
        notes.append(f"the temperature reads in steps of {resolution:.4g} degC: bins are whole steps")
    index, width = _bins(t, lo, hi, resolution, bin_width)
    centre, scale = 0.5 * (lo + hi), 0.5 * (hi - lo)
    xs = (t - centre) / scale  # the samples' temperatures on the fit's scale, shared by the axes
    direction = sur = None
    if dt is not None:
        direction = temperature_direction(t, dt, resolution=resolution)
        sur = _Surrogates(n, dt, index, direction, rng)
    axes = {}
    for axis, y in rates.items():
        if y.size != n:
            raise InputError(f"gyro axis {axis} has {y.size} samples but the temperature has {n}", file=file)
        if not np.all(np.isfinite(y)):
            raise InputError(f"gyro axis {axis} has NaN or inf samples, the first sample "
                             f"{int(np.flatnonzero(~np.isfinite(y))[0])}", file=file)
        if y.min() == y.max():
            notes.append(f"{axis}: constant ({y[0]:g} deg/s) in every sample, a dead axis: not fitted")
            continue
        keep = _spikes(y, index, spike_threshold)
        tb, yb, se2, count, bins = _bin_means(t, y, index, keep)
        if tb.size < 3:
            raise InputError(
                f"the temperature falls into only {tb.size} bin(s) of {width:.3g} degC with {MIN_BIN_SAMPLES} "
                "samples or more; a polynomial needs 3 at least",
                "log a wider temperature sweep, or give a narrower {@bin_width}", file=file)
        se2 = np.maximum(se2, np.finfo(float).tiny)
        x = (tb - centre) / scale
        top = min(max(ORDERS), tb.size - 2)  # one degree of freedom left at the highest order
        if order is not None and order > top:
            raise OptionError("order", f"{{@order={order}}} needs {order + 2} temperature bins, the log gives "
                                       f"{tb.size}; choose {top} or less, or a narrower {{@bin_width}}")
        if order is None:
            chosen, bic = _choose_order(x, yb, se2, tuple(p for p in ORDERS if p <= top))
            if top < max(ORDERS):
                notes.append(f"{axis}: orders above {top} not tried ({tb.size} temperature bins)")
        else:
            chosen, bic = order, {}
        tau2, (coef, cov, _, resid) = _paule_mandel(x, yb, se2, chosen)
        series = y - np.polynomial.polynomial.polyval(xs, coef)
        hyst, both = (None, None) if direction is None else _hysteresis(t, series, direction, index, keep)
        weights = None if sur is None or hyst is None else sur.hysteresis_weights(both)
        cov, widening, noise_terms, hvar = _widened(cov, x, 1.0 / (se2 + tau2), sur, series, keep, xs, bins,
                                                    weights)
        if hvar is not None and hvar > (hyst.mean_difference_sigma or 0.0) ** 2:
            hyst = replace(hyst, mean_difference_sigma=float(math.sqrt(hvar)))
        if widening > 2.0:
            notes.append(f"{axis}: the sigmas are widened up to {widening:.3g}x for bias wander (the residuals' "
                         f"B = {noise_terms.get('B', 0.0):.3g} deg/s, K = {noise_terms.get('K', 0.0):.3g} "
                         "deg/s/sqrt(s)): over one sweep, wander and temperature are confounded; a second sweep "
                         "(cooling, another day) separates them")
        poly = _in_degrees(coef, cov, centre, scale)
        if chosen <= 3:
            cubic = poly.padded(3)
        else:
            t3, (c3, v3, _, _) = _paule_mandel(x, yb, se2, 3)
            series3 = y - np.polynomial.polynomial.polyval(xs, c3)
            cubic = _in_degrees(c3, _widened(v3, x, 1.0 / (se2 + t3), sur, series3, keep, xs, bins)[0],
                                centre, scale)
        slope, slope_sigma = poly.slope(PAPER_REFERENCE)
        if order is None and noise_terms:
            chosen_sigma = _chosen_slope_sigma(x, coef, se2, tuple(bic), sur.bin_draws(noise_terms, bins),
                                               (PAPER_REFERENCE - centre) / scale) / scale
            slope_sigma = max(slope_sigma, chosen_sigma)
        sample_resid = y - poly(t)
        spikes = int(np.count_nonzero(~keep))
        if spikes:
            notes.append(f"{axis}: {spikes} spike sample(s) left out of the bin means")
        axes[axis] = AxisThermal(
            axis=axis, polynomial=poly, cubic=cubic, order=chosen, chosen_by="given" if order else "bic",
            criterion={int(k): float(v) for k, v in bic.items()}, between_bin_sigma=float(math.sqrt(tau2)),
            residual_rms=float(np.sqrt(np.mean(resid ** 2))),
            sample_residual_rms=float(np.sqrt(np.mean(sample_resid[keep] ** 2))), spikes=spikes,
            slope_25=slope, slope_25_sigma=slope_sigma,
            bins={"temperature": tb, "bias": yb, "sigma": np.sqrt(se2), "weight": 1.0 / (se2 + tau2),
                  "samples": count},
            hysteresis=hyst, widening=widening, noise_terms=noise_terms,
        )
    if not axes:
        raise InputError("every gyro axis is constant (dead): there is no bias to fit", file=file)
    if not lo <= PAPER_REFERENCE <= hi:
        notes.append(f"25 degC lies outside the range fitted ({lo:.4g} to {hi:.4g} degC): the slope at 25 degC "
                     "is extrapolated")
    if any(a.order > 3 for a in axes.values()):
        notes.append("an order above 3 was chosen; the PX4 and ArduPilot exports carry the best cubic instead")
    heat = cool = None
    if direction is not None:
        heat, cool = float(np.mean(direction > 0)), float(np.mean(direction < 0))
    return ThermalFit(axes=axes, t_min=lo, t_max=hi, resolution=resolution, bin_width=width, samples=n,
                      heating_fraction=heat, cooling_fraction=cool, notes=notes, axis_names=tuple(rates))

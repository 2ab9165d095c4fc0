"""The fit of the noise terms Q, N, B, K, R to an Allan variance curve (eq. 14; IEEE Std 952-1997 Annex C).

``sigma^2(tau) = sum_{n=-2..2} A_n tau^n`` with ``A_-2 = 3 Q^2``, ``A_-1 = N^2``,
``A_0 = (2 ln 2 / pi) B^2``, ``A_1 = K^2 / 3``, ``A_2 = R^2 / 2``, fitted by the
efficient GMM of :mod:`gyrolab.gmm` (method "gmm", the default), by weighted
non-negative least squares ("nnls") or by the paper's ordinary least squares
("ols"); the fits that cannot model a spectral line leave out the cluster times
it spoils (:data:`LINE_SPOIL`). The result, :class:`NoiseFit`, holds each term as
a :class:`NoiseTerm`, convertible to the unit systems of :data:`gyrolab.units.UNITS`.

Public API
----------
fit_noise_terms(result, method="gmm", ...) -> NoiseFit
NoiseFit, NoiseTerm, LINE_SPOIL
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from .._lazy import lazy_import
from .._validate import choice
from ..errors import GyrolabError, InputError
from ..units import FLICKER_FLOOR as _SQRT_2LN2_PI
from ..units import RATE_UNITS as _RATE_UNITS
from ..units import LINE_KINDS
from ..units import SYSTEMS as _SYSTEMS
from ..units import term_factor as _factor
from .deviation import AllanResult, GyrolabWarning, readonly

gmm = lazy_import("gyrolab.gmm")  # scipy.special: only fit_noise_terms(method="gmm") needs it
noise_models = lazy_import("gyrolab.noise_models")  # a line's Allan variance, for the fits that cannot model it
pd = lazy_import("pandas")  # only the to_frame tables need it (0.4 s)
optimize = lazy_import("scipy.optimize")  # only method="nnls" needs it (~0.5 s)

__all__ = ["FIT_METHODS", "LINE_SPOIL", "NoiseFit", "NoiseTerm", "fit_noise_terms"]


# symbol -> (name, power n of tau, c) with A_n = c * term^2 (IEEE Std 952-1997 Annex C)
_TERMS = {
    "Q": ("quantization", -2, 3.0),
    "N": ("angle_random_walk", -1, 1.0),
    "B": ("bias_instability", 0, _SQRT_2LN2_PI**2),  # 2 ln2 / pi
    "K": ("rate_random_walk", 1, 1.0 / 3.0),
    "R": ("rate_ramp", 2, 0.5),
}
#: The fits :func:`fit_noise_terms` knows, each with the sentence that describes it (characterization.json states it).
FIT_METHODS = {
    "gmm": (
        "efficient generalized method of moments on the overlapping Allan variances (gyrolab.gmm; Hansen "
        "1982, Guerrier et al. JASA 2013): the model's Allan variances (IEEE Std 952 terms Q, N, B, K, R, "
        "first-order Gauss-Markov terms, white noise through a low-pass, the spectral lines found in the axis's "
        "spectrum) fitted with the inverse of their "
        "exact covariance computed for the fitted model, iterated; model chosen by the lowest J + 4.6 x "
        "parameters; uncertainty 1 sigma from the efficient covariance, widened by the spread of the close "
        "candidates (their selection weights) and inflated by J/dof when the J test rejects the model at 1 %; "
        "where every candidate is rejected by far, the shortest taus left out or a model error added (G6); "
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
_GMM_TERMS = ("Q", "N", "B", "K", "GM")  # gmm's default candidates


@dataclass(frozen=True)
class NoiseTerm:
    """One fitted noise term.

    Attributes
    ----------
    symbol : str
        IEEE Std 952 symbol: Q, N, B, K or R.
    name : str
        API name: quantization, angle_random_walk, bias_instability,
        rate_random_walk, rate_ramp.
    power : int
        n of the tau^n coefficient A_n it maps from (eq. 14).
    coefficient, coefficient_error : float
        A_n and its 1-sigma standard error. [rate unit^2 * s^-n]
    value : float or None
        The term in base units (see :data:`gyrolab.units.UNITS`); None when undefined (an OLS
        fit gave A_n < 0: no real term has a negative variance).
    uncertainty : float or None
        Its 1-sigma uncertainty in base units (delta method); None when the term
        is undefined or sits at the non-negativity bound (value 0).
    defined : bool
        False when A_n < 0.
    note : str
        Why a value or uncertainty is missing, else "".
    rate_unit : str
        Unit of the rate the fit was made on.
    upper_limit : float or None
        One-sided 95 % upper limit in base units, given (method "gmm") instead
        of an uncertainty when the term is absent from the selected model or at
        its bound, and beside value and uncertainty when the term is present
        but not significant (value below 2 sigma); None otherwise.
    """

    symbol: str
    name: str
    power: int
    coefficient: float
    coefficient_error: float | None
    value: float | None
    uncertainty: float | None
    defined: bool
    note: str
    rate_unit: str = "deg/s"
    upper_limit: float | None = None

    def in_units(self, system="datasheet"):
        """The term in another unit system (see :data:`gyrolab.units.UNITS`).

        Parameters
        ----------
        system : {"base", "datasheet", "si"}, default "datasheet"

        Returns
        -------
        (float or None, float or None, str)
            Value, 1-sigma uncertainty (None stays None) and unit.
        """
        choice(system, _SYSTEMS, "unit system")
        factor, unit = _factor(self.symbol, system, self.rate_unit)
        scale = (lambda v: None if v is None else factor * v)
        return scale(self.value), scale(self.uncertainty), unit

    def upper_limit_in(self, system="datasheet"):
        """The one-sided 95 % upper limit in a unit system, or None (see `upper_limit`).

        Parameters
        ----------
        system : {"base", "datasheet", "si"}, default "datasheet"

        Returns
        -------
        (float or None, str)
        """
        choice(system, _SYSTEMS, "unit system")
        factor, unit = _factor(self.symbol, system, self.rate_unit)
        return (None if self.upper_limit is None else factor * self.upper_limit), unit


@dataclass(frozen=True, eq=False)
class NoiseFit:
    """Result of :func:`fit_noise_terms`.

    Attributes
    ----------
    method : str
        "gmm", "nnls" or "ols".
    terms : dict of str -> NoiseTerm
        The fitted terms by symbol, in the order Q, N, B, K, R.
    coefficients : dict of int -> float
        A_n of eq. 14 for the fitted powers n. [rate unit^2 * s^-n]
    coefficient_errors : dict of int -> float or None
        Their 1-sigma standard errors (None at the NNLS bound).
    tau : ndarray
        Cluster times used. [s]
    chi2 : float
        Sum of squared weighted residuals (weights 1/standard error of sigma^2).
    dof : int
        Points used minus coefficients fitted (free ones, for NNLS).
    rate_unit : str
        Unit of the rate the fit was made on.
    model : str or None
        Method "gmm": the selected model, e.g. "LP+N+B+K+GM" (see
        :mod:`gyrolab.gmm`); None for the other methods.
    candidates : tuple of gyrolab.gmm.Candidate
        Method "gmm": every candidate model with its J, dof, p-value and
        selection criterion, the selected one first.
    gauss_markov : tuple of dict
        Method "gmm": the first-order Gauss-Markov terms of the selected model,
        each ``{"sigma", "sigma_uncertainty"}`` [rate unit] and
        ``{"correlation_time", "correlation_time_uncertainty"}`` [s].
    lowpass : dict or None
        Method "gmm": the modelled short-tau roll-off, ``{"time_constant",
        "time_constant_uncertainty"}`` [s] and ``{"white_after_filter"}``
        [rate unit * sqrt(s)], or None when not modelled.
    rolloff : str or None
        Method "gmm": how the short-tau roll-off was handled (modelled,
        excluded from tau_min on, or not needed).
    tau_min : float or None
        Method "gmm": the shortest cluster time fitted. [s]
    p_value : float or None
        Method "gmm": J test of the selected model (chi2 with dof degrees of freedom).
    inflation : float
        Factor the covariance was multiplied by (J/dof when the model is
        rejected at 1 %, method "gmm"; gyrolab.gmm.REJECT_LEVEL); 1 otherwise.
    gmm : gyrolab.gmm.GmmFit or None
        Method "gmm": the full estimator result.
    lines : tuple of dict
        Method "gmm": the spectral lines modelled, each ``{"kind"}`` ("SIN" a
        sinusoid, "OSC" a stochastic oscillator), ``{"frequency", "width"}``
        [Hz] (width: FWHM, 0 when unresolved), ``{"rms", "rms_uncertainty"}``
        (the Allan fit's) and ``{"spectral_rms"}`` (the spectrum's excess)
        [rate unit], ``{"peak_ratio", "p_value"}`` and a ``{"note"}``.
    excluded : tuple of dict
        Cluster-time ranges left out of the fit, each ``{"tau_min",
        "tau_max"}`` [s] and ``{"why"}``.
    """

    method: str
    terms: dict
    coefficients: dict
    coefficient_errors: dict
    tau: np.ndarray
    chi2: float
    dof: int
    rate_unit: str = "deg/s"
    model: str | None = None
    candidates: tuple = ()
    gauss_markov: tuple = ()
    lowpass: dict | None = None
    rolloff: str | None = None
    tau_min: float | None = None
    p_value: float | None = None
    inflation: float = 1.0
    gmm: object = None
    lines: tuple = ()
    excluded: tuple = ()

    def _value(self, symbol):
        term = self.terms.get(symbol)
        return None if term is None else term.value

    @property
    def quantization(self):
        """Q in base units [deg], or None if not fitted or undefined."""
        return self._value("Q")

    @property
    def angle_random_walk(self):
        """N in base units [deg/sqrt(s)] = [deg/s/sqrt(Hz)], or None if not fitted or undefined."""
        return self._value("N")

    @property
    def bias_instability(self):
        """B in base units [deg/s], or None if not fitted or undefined."""
        return self._value("B")

    @property
    def rate_random_walk(self):
        """K in base units [deg/s/sqrt(s)], or None if not fitted or undefined."""
        return self._value("K")

    @property
    def rate_ramp(self):
        """R in base units [deg/s^2], or None if not fitted or undefined."""
        return self._value("R")

    def predict_variance(self, tau):
        """Fitted Allan variance ``sum_n A_n tau^n`` (eq. 14); may be < 0 for an OLS fit.

        Parameters
        ----------
        tau : array_like
            Cluster times. [s]

        Returns
        -------
        ndarray
            [rate unit^2]
        """
        t = _positive_taus(tau)
        if self.gmm is not None:
            return self.gmm.mean(t)
        return sum(a * t**p for p, a in self.coefficients.items())

    def predict(self, tau):
        """Fitted Allan deviation at `tau`.

        Where an OLS fit's variance is negative the deviation does not exist:
        those entries are NaN and a :class:`GyrolabWarning` names the taus.

        Parameters
        ----------
        tau : array_like
            Cluster times. [s]

        Returns
        -------
        ndarray
            [rate unit]
        """
        var = np.atleast_1d(self.predict_variance(tau))
        neg = var < 0
        out = np.full(var.shape, np.nan)
        out[~neg] = np.sqrt(var[~neg])
        if neg.any():
            t = np.atleast_1d(_positive_taus(tau))
            warnings.warn(
                f"the {self.method} fit's Allan variance is negative at {neg.sum()} taus "
                f"({t[neg][0]:g} ... {t[neg][-1]:g} s): deviation set to NaN there; use method='gmm' or 'nnls'",
                GyrolabWarning,
                stacklevel=2,
            )
        return out

    def components(self, tau):
        """Every component of the fitted model, with its own Allan deviation curve, in the model's order.

        The one list the outputs draw and label (labels and colours by kind:
        :mod:`gyrolab.components`). Method "gmm": the components of the
        selected model, keyed as :meth:`gyrolab.gmm.GmmFit.component_means`
        keys them ("N", "B", "K", "GM1", "GM2", "LP", ...; the low-passed white
        noise LP is its own component, N then the white noise added after the
        filter); a term at its bound has a curve of zeros. Other methods: the
        fitted terms by symbol, a term with A_n < 0 (OLS) a curve of NaN.

        Parameters
        ----------
        tau : array_like
            Cluster times. [s]

        Returns
        -------
        dict of str -> (gyrolab.gmm.Component, ndarray)
            Key -> the component (kind, coefficient in base units: term^2 for
            Q, N, B, K, R, the variance of a GM term, the white level N_f^2 of
            LP; time constant tc [s]) and its deviation ``sqrt(E sigma^2(tau))``
            alone. [rate unit]
        """
        t = _positive_taus(tau)
        if self.gmm is not None:
            means = self.gmm.component_means(t)  # one key per component, in the order of the components
            return {key: (c, np.sqrt(np.maximum(v, 0.0)))
                    for (key, v), c in zip(means.items(), self.gmm.components, strict=True)}
        out = {}
        for s, term in self.terms.items():
            c = _TERMS[s][2]  # A_n = c * term^2
            error = None if term.coefficient_error is None else term.coefficient_error / c
            a = term.coefficient * t**term.power
            curve = np.sqrt(a) if term.coefficient >= 0 else np.full(t.shape, np.nan)
            out[s] = (gmm.Component(s, term.coefficient / c, error), curve)
        return out

    def predict_terms(self, tau):
        """Each component's own deviation curve, for plotting: :meth:`components` without the parameters.

        Terms with A_n < 0 (OLS) have no curve and are left out; the low-pass
        (method "gmm") is its own curve "LP", no longer inside "N".

        Parameters
        ----------
        tau : array_like
            Cluster times. [s]

        Returns
        -------
        dict of str -> ndarray
            By component key ("N", "B", "GM1", "LP", ...). [rate unit]
        """
        return {key: curve for key, (_, curve) in self.components(tau).items() if not np.isnan(curve).any()}

    def table(self, system="datasheet"):
        """The terms in one unit system: a DataFrame indexed by symbol.

        Parameters
        ----------
        system : {"datasheet", "si", "base"}
            Datasheet units (N [deg/sqrt(h)], B [deg/h], K [deg/h/sqrt(h)], ...),
            SI, or the rate record's base units (see :data:`gyrolab.units.UNITS`).

        Returns
        -------
        pandas.DataFrame
            Columns term, value, uncertainty (1 sigma), unit, note.
        """
        frame = self.to_frame()
        frame = frame[frame["system"] == choice(system, _SYSTEMS, "unit system")]
        return frame.set_index("symbol")[["term", "value", "uncertainty", "unit", "note"]]

    def to_frame(self):
        """Tidy table: one row per fitted term and unit system.

        Columns: term, symbol, system ("base", "datasheet", "si"), value,
        uncertainty (1 sigma), unit, defined, note, upper_limit (one-sided
        95 %, method "gmm", where the term is absent or at its bound). Missing
        values (undefined terms, uncertainties at the NNLS bound) are
        ``pd.NA`` with the reason in ``note``.

        Returns
        -------
        pandas.DataFrame
        """
        rows = []
        for term in self.terms.values():
            for system in _SYSTEMS:
                value, unc, unit = term.in_units(system)
                rows.append(
                    {
                        "term": term.name,
                        "symbol": term.symbol,
                        "system": system,
                        "value": value,
                        "uncertainty": unc,
                        "unit": unit,
                        "defined": term.defined,
                        "note": term.note,
                        "upper_limit": term.upper_limit_in(system)[0],
                    }
                )
        frame = pd.DataFrame(rows)
        for col in ("value", "uncertainty", "upper_limit"):
            frame[col] = pd.array(frame[col].tolist(), dtype="Float64")
        return frame


def _density_factor(tau):
    """Points per octave of a tau grid, at least 1 (see fit_noise_terms' Notes)."""
    if tau.size < 2:
        return 1.0
    octaves = math.log2(float(tau.max()) / float(tau.min())) + 1.0
    return max(1.0, tau.size / octaves)


def _positive_taus(tau):
    t = np.asarray(tau, dtype=np.float64)
    if not (np.all(np.isfinite(t)) and np.all(t > 0)):
        raise GyrolabError("tau must be positive finite cluster times [s]")
    return t


_IRLS_MAX_ITER = 200
_IRLS_RTOL = 1e-10
_POOR_FIT_CHI2 = 10.0  # chi2/dof above which the NNLS fit warns that the model does not describe the curve


def _weighted_nnls(X, avar, edf):
    """NNLS with weights 1/se(sigma^2), se^2 = 2 sigma^4 / edf, sigma^2 taken from the fit itself.

    The first pass uses the measured sigma^2; later passes the fitted curve, until
    the coefficients change by less than _IRLS_RTOL relative. Returns the
    coefficients, the final weights and whether it converged.
    """

    sigma2 = avar
    coef = None
    converged = False
    for _ in range(_IRLS_MAX_ITER):
        w = np.sqrt(edf / 2.0) / sigma2
        Xw = X * w[:, None]
        scale = np.linalg.norm(Xw, axis=0)
        sol, _ = optimize.nnls(Xw / scale, avar * w, maxiter=50 * X.shape[1])
        new = sol / scale
        model = X @ new
        if coef is not None and np.all(np.abs(new - coef) <= _IRLS_RTOL * np.abs(new)):
            coef = new
            converged = True
            break
        coef = new
        if not np.all(model > 0):
            break  # cannot weight by a curve that touches 0: keep this pass
        sigma2 = model
    return coef, np.sqrt(edf / 2.0) / sigma2, converged


def fit_noise_terms(result, method="gmm", *, terms=None, tau_range=None, rate_unit="deg/s",
                    n_samples=None, dt=None, lines=()):
    """Fit the noise terms Q, N, B, K, R to an Allan variance curve (eq. 14; IEEE Std 952-1997 Annex C).

    The model is ``sigma^2(tau) = sum_{n=-2..2} A_n tau^n`` with
    ``A_-2 = 3 Q^2``, ``A_-1 = N^2``, ``A_0 = (2 ln 2 / pi) B^2``, ``A_1 = K^2 / 3``,
    ``A_2 = R^2 / 2``.

    Parameters
    ----------
    result : AllanResult or (tau, avar)
        From :func:`gyrolab.allan.deviation.allan_deviation` (its tau, deviation and edf are used), or
        for method "gmm" a published curve as two arrays: cluster times [s] and
        overlapping Allan variances [rate unit^2] (then `n_samples` and `dt`
        are required).
    method : {"gmm", "nnls", "ols"}, default "gmm"
        ``"gmm"`` (the default): the efficient generalized-method-of-moments estimator of
        :mod:`gyrolab.gmm` (full covariance of the Allan variances computed for
        the fitted model, iterated; model selection among roll-off and
        Gauss-Markov structures; one-sided 95 % upper limits for terms it does
        not see; see that module for the equations and docs/estimator.md's coverage table).
        ``"nnls"``: non-negative least squares
        (``scipy.optimize.nnls``) on the IEEE Std 952 basis ``3/tau^2, 1/tau,
        2 ln2/pi, tau/3, tau^2/2`` for Q^2, N^2, B^2, K^2, R^2, each point
        weighted by the inverse standard error of sigma^2,
        ``sqrt(edf/2) / sigma^2`` (relative-error weighting, as
        nmayorov/allan-variance does). The first pass uses the measured sigma^2;
        the weights are then re-evaluated on the fitted curve until the
        coefficients stop changing (this removes the pull towards points that
        happen to fall low, which weighting by the measured value has).
        ``"ols"``: the paper's ordinary least squares of sigma^2 on tau^n (numpy
        lstsq), unweighted; it can give A_n < 0, and the term of a negative A_n is
        then undefined (``value=None, defined=False``, with a note).
    terms : sequence of {"Q", "N", "B", "K", "R"} (and "GM" for "gmm"), optional
        The terms in the model, e.g. ``("N", "B", "K")`` for a gyro log without
        visible quantisation or ramp. Default: all five for "nnls" and
        "ols"; ``("Q", "N", "B", "K", "GM")`` for "gmm", which keeps Q only
        where it lowers the selection criterion (else an upper limit).
    tau_range : (float or None, float or None), optional
        Only fit points with tau in this closed range. [s]
    rate_unit : {"deg/s", "rad/s"}, default "deg/s"
        Unit of the rate the curve came from, for the unit conversions.
    n_samples : int, optional
        Length of the record (method "gmm" with plain arrays).
    dt : float, optional
        Its sample period (method "gmm" with plain arrays). [s]
    lines : sequence of gyrolab.lines.Line, optional
        Narrow spectral lines of the record (:func:`gyrolab.lines.find_lines`).
        Method "gmm" models each with its measured frequency and width (a
        ``SIN`` or ``OSC`` component of :mod:`gyrolab.noise_models`) and
        reports its rms amplitude (``NoiseFit.lines``); "nnls" and "ols",
        which cannot model them, leave out the cluster times a line spoils
        (where its Allan variance, from its spectral power, exceeds
        :data:`LINE_SPOIL` of the curve's) and say so in ``NoiseFit.excluded``.

    Returns
    -------
    NoiseFit
        Coefficients A_n with standard errors, and each term with its value and
        1-sigma uncertainty in base units (Q [deg], N [deg/sqrt(s)], B [deg/s],
        K [deg/s/sqrt(s)], R [deg/s^2] for deg/s), convertible with
        :meth:`NoiseTerm.in_units` / ``to_frame()``.

    Notes
    -----
    The rest of these notes is about "nnls" and "ols"; "gmm" replaces their
    points-per-octave approximation with the exact covariance of the Allan
    variances (:mod:`gyrolab.gmm`, :mod:`gyrolab.noise_models`).

    Weights: per-point weights from the measured sigma^2 pull the fit towards
    points that happen to fall low (a chi-square variable with few degrees of
    freedom is often far below its mean); on synthetic N + B + K records the
    spread of B was then 9 times its stated sigma. Re-evaluating the weights on
    the fitted curve removes that. When the model cannot describe the curve
    (e.g. a sensor's anti-alias filter flattens the shortest taus, as on the
    ADIS16405) the re-weighted fit can drift towards overestimating the long-tau
    points; such a fit has chi2/dof far above 1 and a :class:`GyrolabWarning`
    says so (above 10): restrict `tau_range` to where the model holds.

    Uncertainties: the covariance of the A_n follows from the per-point
    variances ``2 sigma^4 / edf``: ``(X^T W X)^-1`` for the NNLS fit (over
    the free coefficients; a term at the bound A_n = 0 gets no uncertainty) and
    the sandwich ``(X^T X)^-1 X^T V X (X^T X)^-1`` for OLS. A term's uncertainty
    follows by the delta method, e.g. ``sigma_N = sigma_A / (2 N)``. Allan
    variances at neighbouring taus come from the same data and are correlated,
    which the diagonal V ignores; so that a denser grid does not look more
    informative, the covariance is multiplied by the grid's points per octave
    (about one independent point per octave). They remain somewhat optimistic:
    on synthetic N + B + K records (2^20 samples, 40 seeds) the rms of
    (estimate - truth) / stated sigma was 1.25 / 1.46 / 1.70 (N / B / K) on the
    octave grid and 1.14 / 1.49 / 1.78 on ``taus="log"`` (10 per decade).
    """
    choice(method, tuple(FIT_METHODS), "fit method")
    choice(rate_unit, _RATE_UNITS, "rate_unit")
    if method == "gmm":
        return _fit_gmm(result, terms, tau_range, rate_unit, n_samples, dt, lines)
    if not isinstance(result, AllanResult):
        raise GyrolabError(f"result must be an AllanResult from allan_deviation, got {type(result).__name__}")
    if terms is None:
        terms = tuple(_TERMS)
    if isinstance(terms, str):
        terms = tuple(terms)
    terms = tuple(terms)
    for s in terms:
        choice(s, tuple(_TERMS), "noise term")
    if not terms:
        raise GyrolabError("terms is empty; choose some of 'Q', 'N', 'B', 'K', 'R'")
    symbols = [s for s in _TERMS if s in terms]  # canonical order, duplicates merged

    tau = np.asarray(result.tau, dtype=np.float64)
    keep = _tau_window(tau, tau_range)
    excluded = _spoiled(tau, np.asarray(result.variance, dtype=np.float64), result.dt, tuple(lines), keep)
    for row in excluded:
        keep &= ~((tau >= row["tau_min"]) & (tau <= row["tau_max"]))
    avar = np.asarray(result.variance, dtype=np.float64)[keep]
    edf = np.asarray(result.edf, dtype=np.float64)[keep]
    tau = tau[keep]
    if tau.size < len(symbols):
        raise InputError(
            f"{tau.size} Allan points in tau_range={tau_range!r} for {len(symbols)} terms {tuple(symbols)}",
            "widen tau_range, use a denser tau grid (taus='log') or fit fewer terms",
        )
    if np.any(avar <= 0):
        raise InputError(
            f"the Allan variance is 0 at tau = {tau[avar <= 0][:5].tolist()} s (a constant record?)",
            "there is no noise to fit there; restrict tau_range",
        )

    powers = np.array([_TERMS[s][1] for s in symbols])
    cs = np.array([_TERMS[s][2] for s in symbols])
    basis = _finite_basis(tau, avar, symbols)
    if method == "nnls":
        X = basis
        sq, w, converged = _weighted_nnls(X, avar, edf)
        if not converged:
            warnings.warn(
                f"the re-weighted NNLS fit did not settle in {_IRLS_MAX_ITER} passes; "
                "its coefficients are from the last pass",
                GyrolabWarning,
                stacklevel=2,
            )
        coef = cs * sq
        free = sq > 0
        cov_a = np.full((len(symbols), len(symbols)), np.nan)
        if free.any():
            J = (X * w[:, None])[:, free]
            scale = np.linalg.norm(J, axis=0)
            inv = np.linalg.inv((J / scale).T @ (J / scale)) / np.outer(scale, scale)
            idx = np.flatnonzero(free)
            cov_a[np.ix_(idx, idx)] = inv * np.outer(cs[free], cs[free])
        resid = (avar - X @ sq) * w
        dof = int(tau.size - free.sum())
    else:
        X = tau[:, None] ** powers[None, :]
        scale = np.linalg.norm(X, axis=0)
        sol, *_ = np.linalg.lstsq(X / scale, avar, rcond=None)
        coef = sol / scale
        Xs = X / scale
        P = np.linalg.inv(Xs.T @ Xs)
        V = 2.0 * avar**2 / edf
        cov_a = (P @ (Xs.T * V) @ Xs @ P) / np.outer(scale, scale)
        resid = (avar - X @ coef) / np.sqrt(V)
        free = np.ones(len(symbols), dtype=bool)
        dof = int(tau.size - len(symbols))

    # Neighbouring Allan points share data: points closer than an octave are
    # strongly correlated, so a grid carries about one independent point per
    # octave. Count the grid's points as that many (scale the covariance by the
    # points per octave), so a denser grid does not shrink the uncertainty.
    cov_a = cov_a * _density_factor(tau)
    chi2 = float(resid @ resid)
    if method == "nnls" and dof > 0 and chi2 / dof > _POOR_FIT_CHI2:
        warnings.warn(
            f"the {'+'.join(symbols)} model fits the Allan curve poorly (chi2/dof = {chi2 / dof:.3g} over "
            f"{tau.size} points, about 1 expected): the curve has features the model lacks (e.g. a sensor's "
            "anti-alias filter at short tau, or a missing term); restrict tau_range or change terms",
            GyrolabWarning,
            stacklevel=2,
        )
    fitted = {}
    coefficients = {}
    coefficient_errors = {}
    for k, s in enumerate(symbols):
        name, p, c = _TERMS[s]
        a = float(coef[k])
        se = float(math.sqrt(cov_a[k, k])) if free[k] and cov_a[k, k] >= 0 else None
        coefficients[int(p)] = a
        coefficient_errors[int(p)] = se
        if a < 0:
            value = unc = None
            defined = False
            note = f"A_{p} = {a:.3g} < 0 (OLS): {name} undefined; use method='gmm' or 'nnls'"
        elif a == 0:
            value, unc, defined = 0.0, None, True
            note = "at the non-negativity bound A_n = 0: the data show no sign of this term"
        else:
            value = math.sqrt(a / c)
            unc = None if se is None else se / (2.0 * c * value)
            defined = True
            note = ""
        fitted[s] = NoiseTerm(s, name, int(p), a, se, value, unc, defined, note, rate_unit)
    return NoiseFit(
        method=method,
        terms=fitted,
        coefficients=coefficients,
        coefficient_errors=coefficient_errors,
        tau=readonly(tau),
        chi2=chi2,
        dof=dof,
        rate_unit=rate_unit,
        excluded=excluded,
    )


#: A line spoils the cluster times where its Allan variance (eq. 5-6 of gyrolab.noise_models, with the
#: spectrum's power; less the white level an oscillator adds at long taus, which is white noise) exceeds
#: this fraction of the curve's: methods "nnls" and "ols" leave them out.
LINE_SPOIL = 0.01


def _spoiled(tau, avar, dt, lines, keep):
    """The cluster-time ranges the lines spoil (LINE_SPOIL), for the fits that cannot model lines: one
    ``{"tau_min", "tau_max", "why"}`` per line, from the shortest tau to the longest spoiled one."""
    out = []
    for line in lines:
        # the line's own shape, less the white level it adds at long taus (which is white noise: N's)
        own = noise_models.mean_avar(line.kind, tau, dt, line.shape, line.power) - line.power * (
            noise_models.line_white_level(line.shape, dt) / tau)
        share = np.abs(own) / avar
        bad = np.flatnonzero(keep & (share > LINE_SPOIL))
        if bad.size:
            out.append({"tau_min": float(tau[keep][0]), "tau_max": float(tau[bad[-1]]),
                        "why": f"the spectral line at {line.frequency:.4g} Hz adds more than {100 * LINE_SPOIL:g} % "
                               f"of the Allan variance up to tau = {tau[bad[-1]]:.3g} s, and this method cannot model "
                               "it (method 'gmm' can)"})
    return tuple(out)


def _tau_window(tau, tau_range):
    """The cluster times a fit uses: ``tau_range`` = (low, high) [s], either end None for open."""
    keep = np.ones(tau.size, dtype=bool)
    if tau_range is not None:
        try:
            lo, hi = tau_range
        except (TypeError, ValueError):
            raise GyrolabError(f"tau_range must be a pair (low, high) in s, got {tau_range!r}") from None
        if lo is not None:
            keep &= tau >= float(lo)
        if hi is not None:
            keep &= tau <= float(hi)
    return keep


def _finite_basis(tau, avar, symbols):
    """The IEEE Std 952 basis c_n tau^n of `symbols` (eq. 14), refused where it overflows float64.

    Caught here, where it arises (the solvers would fail with "array must not
    contain infs"): an absurd sample rate or time unit makes tau^n overflow.
    """
    powers = np.array([_TERMS[s][1] for s in symbols])
    cs = np.array([_TERMS[s][2] for s in symbols])
    with np.errstate(over="ignore", divide="ignore", under="ignore"):
        basis = cs[None, :] * tau[:, None] ** powers[None, :]  # IEEE Std 952 basis for term^2
        scaled = basis if avar is None else basis / avar[:, None]
    if not (np.isfinite(basis).all() and np.isfinite(scaled).all()):
        avar_text = "" if avar is None else (
            f", Allan variance from {float(np.min(avar)):.3g} to {float(np.max(avar)):.3g}")
        raise GyrolabError(
            f"the fit's basis tau^n overflows the float64 range (tau from {tau[0]:.3g} to {tau[-1]:.3g} s"
            f"{avar_text}); check the sample rate [Hz], "
            "the time unit and the rate's unit"
        )
    return basis


def _fit_gmm(result, terms, tau_range, rate_unit, n_samples, dt, lines=()):
    """fit_noise_terms(method="gmm"): gyrolab.gmm.fit_gmm, its result expressed as a NoiseFit."""
    if isinstance(result, AllanResult):
        if not result.overlapping:
            raise GyrolabError("method 'gmm' needs the overlapping Allan variance (allan_deviation(overlapping=True))")
        tau = np.asarray(result.tau, dtype=np.float64)
        avar = np.asarray(result.variance, dtype=np.float64)
        n_samples, dt = result.n_samples, result.dt
    else:
        try:
            tau, avar = (np.asarray(x, dtype=np.float64) for x in result)
        except (TypeError, ValueError):
            raise GyrolabError(
                f"result must be an AllanResult or a pair (tau [s], avar), got {type(result).__name__}"
            ) from None
        if n_samples is None or dt is None:
            raise GyrolabError("a curve given as arrays needs n_samples (the record's length) and dt [s]")
    terms = _GMM_TERMS if terms is None else (tuple(terms) if not isinstance(terms, str) else tuple(terms))
    for s in terms:
        choice(s, tuple(_TERMS) + ("GM",), "noise term")
    if not terms:
        raise GyrolabError("terms is empty; choose some of 'Q', 'N', 'B', 'K', 'R', 'GM' (with 'N')")
    if "N" not in terms:
        raise GyrolabError("method 'gmm' always fits N (white noise, possibly low-passed); include 'N' in terms")
    keep = _tau_window(tau, tau_range)
    pos = keep & (avar > 0)  # a zero variance gets gmm's own message
    if pos.any():
        _finite_basis(tau[pos], avar[pos], [s for s in _TERMS if s in terms])
    lines = tuple(lines)
    g = gmm.fit_gmm(tau[keep], avar[keep], n_samples, dt, terms=terms, lines=[line.shape for line in lines])
    coefficients, errors, fitted = {}, {}, {}
    kinds = {c.kind for c in g.components}
    for s in [s for s in _TERMS if s in terms]:  # every term asked for is in the result (Q with its limit if unseen)
        name, p, c = _TERMS[s]
        a, se = g.coefficient(s)
        if s == "R" and "R" not in kinds:
            continue
        ul = g.upper_limits.get(s)
        if a > 0:
            value = math.sqrt(a)
            unc = None if se is None else se / (2.0 * value)
            note = ""
            if se is None:
                note = "no uncertainty: the parameter is not identified by the curve"
            elif ul is not None:
                note = ("not significant (below 2 sigma): consistent with 0; see upper_limit "
                        "(one-sided 95 %)")
        else:
            value, unc = 0.0, None
            note = "not seen (at the bound 0 or absent from the selected model): see upper_limit (one-sided 95 %)"
        coefficients[int(p)] = c * a
        errors[int(p)] = None if se is None else c * se
        fitted[s] = NoiseTerm(s, name, int(p), c * a, errors[int(p)], value, unc, True, note, rate_unit,
                              None if ul is None else math.sqrt(ul))
    gms = []
    lowpass = None
    for comp in g.components:
        if comp.kind == "GM" and comp.coefficient > 0:
            sig = math.sqrt(comp.coefficient)
            gms.append({
                "sigma": sig,
                "sigma_uncertainty": None if comp.coefficient_error is None else comp.coefficient_error / (2 * sig),
                "correlation_time": comp.tc,
                "correlation_time_uncertainty": comp.tc_error,
            })
        if comp.kind == "LP" and comp.coefficient > 0:
            lowpass = {"time_constant": comp.tc, "time_constant_uncertainty": comp.tc_error,
                       "white_after_filter": math.sqrt(sum(c.coefficient for c in g.components if c.kind == "N"))}
    fitted_lines = [c for c in g.components if c.kind in LINE_KINDS]  # in the order of `lines` (gmm keeps it)
    line_rows = tuple(_line_row(line, comp) for line, comp in zip(lines, fitted_lines))
    return NoiseFit(
        method="gmm", terms=fitted, coefficients=coefficients, coefficient_errors=errors, tau=readonly(g.tau),
        chi2=g.J, dof=g.dof, rate_unit=rate_unit, model=g.model, candidates=g.candidates,
        gauss_markov=tuple(gms), lowpass=lowpass, rolloff=g.rolloff, tau_min=g.tau_min, p_value=g.p_value,
        inflation=g.inflation, gmm=g, lines=line_rows,
    )


def _line_row(line, comp):
    """One line of NoiseFit.lines: what the spectrum measured and the rms amplitude the Allan fit gives it."""
    rms = math.sqrt(comp.coefficient) if comp.coefficient > 0 else 0.0
    unc = None
    if comp.coefficient > 0 and comp.coefficient_error is not None:
        unc = comp.coefficient_error / (2.0 * rms)
    return {
        "kind": comp.kind, "frequency": line.frequency, "width": line.width, "rms": rms, "rms_uncertainty": unc,
        "spectral_rms": math.sqrt(line.power), "peak_ratio": line.peak_ratio, "p_value": line.p_value,
        "note": "" if rms > 0 else "in the spectrum, but the Allan curve gives it no variance (at the bound 0)",
    }

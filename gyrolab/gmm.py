"""Efficient generalized-method-of-moments fit of gyro noise models to Allan variances.

The Allan variances at octave cluster times (twice the Haar wavelet variances)
are the moments; a noise model predicts them (eq. 1 of
:mod:`gyrolab.noise_models`) and predicts their covariance (eq. 2 there). The
estimate minimises

    J(theta) = (v - nu(theta))^T Sigma^-1 (v - nu(theta))                     (G1)

with v the measured Allan variances, nu(theta) the model's and Sigma the
covariance of v *computed for the model being fitted*, iterated: a fit with
relative weights, Sigma from it, refit, Sigma again, ... (Hansen 1982's
efficient GMM; for wavelet variances this is the GMWM of Guerrier, Skaloud,
Stebler & Victoria-Feser, JASA 108, 2013, with the exact finite-sample Sigma of
a Gaussian model in place of their bootstrap or asymptotic one). Fitting in
variance space, not log space, avoids the bias of log-space fits (Vernotte &
Lantz, IEEE TUFFC 59, 2012); using all cluster times with the efficient weights
is what makes the estimate consistent and efficient, which plain least squares
on the Allan variance is not (Guerrier, Molinari & Stebler, IEEE SPL 23(5), 2016).

Coefficients enter nu linearly, so for given time constants (LP's filter, the
Gauss-Markov correlation times) the minimum of (G1) over non-negative
coefficients is a non-negative least-squares problem in the whitened space
(``L^-1 v`` with ``Sigma = L L^T``); the time constants are found by a grid
search on log T followed by Nelder-Mead.

Uncertainties (G2): the sandwich of the efficient GMM, ``Cov(theta) = (D^T
Sigma^-1 D)^-1`` with D the Jacobian of nu at the estimate (over the free
parameters: coefficients above 0 and log time constants), multiplied by
``J / dof`` when the J test rejects the model at 1 % (Hansen's J ~ chi2(dof)
under a correct model, dof = points - free parameters; 1 %, not 5 %, because
J's tail is heavier than chi2's on correct models, see REJECT_LEVEL), and
widened by the model uncertainty of the selection (G5, below). A term at its bound
gets a one-sided 95 % upper limit instead (G3): the unconstrained
generalized-least-squares estimate a_u of its coefficient, with the others held
at the fit, and its standard error s, give ``a_UL = max(a_u, 0) + 1.645 s``. An
N, B or K that is present but below 2 of its sigmas (not significantly above
0; on the coefficient a = value^2 that is a < sigma_a) keeps its value and sigma
and gets ``a + 1.645 sigma_a`` as its limit too.

Model selection (G4): the candidates differ in structure (roll-off, Gauss-Markov
terms, Q); B and K are in all of them, bounded at 0. The one with the lowest
``J + 4.6 p`` (p its parameters by structure: a Gauss-Markov term or the
low-pass 2, so it must lower J by 9.2) is chosen; the penalty is checked by
simulation under the null (``validate/selection.py``: a spurious Gauss-Markov
term in 5 % of N+B+K records), since the chi-square theory does not hold for a
term whose correlation time is undefined when it is absent (Davies 1987).
Candidates are ranked first under one common weight matrix (that of the richest
model), the best few (and the best with each number of Gauss-Markov terms) are
then iterated with their own; every candidate's score is kept. A finalist
whose Gauss-Markov term ends at 0 is the smaller model and named so.

Model uncertainty (G5): the selection is not certain when two finalists score
alike, and B and a Gauss-Markov sigma trade off. Each finalist i gets the weight
``w_i = exp(-(C_i - C_min) / 2)``, normalised (C its criterion; Buckland,
Burnham & Augustin, Biometrics 53, 1997, with this criterion in place of AIC),
and the variance of N, B, K becomes ``sum_i w_i (var_i + (a_i - a_sel)^2)``
(a the coefficient, a_sel the selected model's): the selected value, with the
spread of the alternatives added to its uncertainty.

Model error (G6): when even the selected model is rejected by far (J test p <
FLOOR_LEVEL, 1e-6), the curve holds something no candidate describes (a line
that was not found, a bump of another shape, a warm-up) and its most precise
points, the shortest taus, would steer every term. First the shortest taus are
dropped, one octave at a time up to 64 dt, wherever the worst point is: the
first start that passes the J test at 1 % (or the best, if it is no longer
rejected by far) is kept and the result says so. Where none does, each point's sigma is then
widened by a model error proportional to the model, ``Sigma + eps^2
diag(nu^2)``, with eps the floor that brings J/dof to 1 (a Birge-ratio-like
floor that, unlike a scaled Sigma, also changes the weights), the candidates are
selected again under it and the floor recomputed for the model selected; the
result says so (``model_error``, a note). The covariance of the parameters
then includes the floor.

B's upper limit (G3) is at most the curve's own bound: B's Allan variance, the
flicker plateau, is below the whole curve, so ``min_tau (v + 1.645 sqrt(Sigma_ii))
/ (2 ln 2 / pi)`` bounds it too (what the classic read-off min / 0.664 does with
the point estimate).

Short-tau roll-off: modelled by ``LP`` (white noise through a first-order
low-pass, which is what a DLPF does to the ARW; optionally plus white noise
added after the filter, e.g. output rounding, LSB^2 dt / 12) and, when even the
selected model is rejected (J test p < 1 %) and its worst-fitting point is one
of the two shortest, or the curve bends below the -1/2 line (:func:`_bend`: a
low-pass of any order), the shortest cluster times are dropped one at a time
(at most to tau = 64 dt, or 8 half-way cluster sizes where the curve bends),
refitting the selected structure and, where it bends, the LP ones, until one
passes, and where it bends one octave more (a filter of higher order than LP's
still biases N at the first start that passes): the result records the tau_min
used and why, and a note gives the rejected fit's J/dof. Where the curve bends
slowly, LP's range reaches the half-way cluster size and the Gauss-Markov range
starts there.

Public API
----------
fit_gmm(tau, avar, n_samples, dt, ...) -> GmmFit
octave_avar(rate, dt) -> (tau, avar)   (the moments, without confidence intervals)
GmmFit, Candidate, Component (defined in :mod:`gyrolab.gmm_results`)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._lazy import lazy_import
from ._validate import as_samples, positive
from .errors import GyrolabError, InputError
from .gmm_results import Candidate, Component, GmmFit, component_keys  # noqa: F401 (component_keys re-exported)
from .noise_models import TIMED_KINDS, CovarianceGrid, LineShape, mean_avar
from .units import LINE_KINDS

special = lazy_import("scipy.special")  # the J test's chi-square tail, at the first fit
_kernels = lazy_import("gyrolab._kernels")  # numba: octave_avar's sums
_minimize = lazy_import("gyrolab._minimize")  # numba: the time-constant search, at the first fit

__all__ = ["Candidate", "Component", "GmmFit", "fit_gmm", "octave_avar", "DEFAULT_TERMS"]


def _chi2_sf(x, dof):
    """Upper tail of the chi-square distribution, scipy.stats.chi2.sf(x, dof), without importing scipy.stats."""
    return special.gammaincc(0.5 * dof, 0.5 * x)


#: The IEEE Std 952 terms considered by default (R on request).
DEFAULT_TERMS = ("Q", "N", "B", "K")
#: Penalty per parameter in the selection criterion J + PENALTY * p (G4), p counted by structure (a
#: Gauss-Markov term or the low-pass 2, white noise after the low-pass 1, Q 1): a Gauss-Markov term
#: must lower J by 9.2. Nominally the 1 % point of chi2(2); because the GM's correlation time does
#: not exist under the null (Davies' problem) and J's tail is heavier than chi2's, the level was
#: calibrated by simulation under the null instead (validate/selection.py): on N+B+K records without a
#: Gauss-Markov term (40 seeds each of 2.9 h and 2.8 h at 100 Hz) a GM term lowered J by more than 9.2
#: in 5 % of both (95 % points 8.2 and 7.7): a 5 % false-alarm rate.
PENALTY = -math.log(0.01)  # = chi2.isf(0.01, 2) / 2, the 2-dof closed form
#: Parameters each component adds to a candidate (B, K, R: 1 each, in every candidate alike).
N_PARAMS = {"Q": 1, "N": 1, "B": 1, "K": 1, "R": 1, "GM": 2, "LP": 2, "SIN": 1, "OSC": 1}
#: Level of the J test below which the model is rejected and its covariance inflated (G2): 1 %, not
#: 5 %, because J's tail under a correct model is heavier than chi2(dof) (the longest cluster times,
#: from a handful of clusters, are far from Gaussian): at 5 % the test rejected 15 % of simulated
#: N+B+K records fitted with the true structure (docs/estimator.md, coverage).
REJECT_LEVEL = 0.01
#: The selection rule, as the JSON states it.
SELECTION = ("lowest J + 4.6 x parameters (gyrolab.gmm.PENALTY; a Gauss-Markov term or the low-pass 2, Q or "
             "white noise after the low-pass 1) over the candidates, the penalty calibrated by simulation under "
             "the null (a Gauss-Markov term is selected in 5 % of simulated records without one; chi-square "
             "theory does not hold for it); the finalists' weights exp(-(criterion - best) / 2) widen N's, B's "
             "and K's uncertainty by their spread across the finalists (model averaging, Buckland et al. 1997)")
#: J-test level below which the selected model is "rejected by far" and the model-error floor (G6) is used: far
#: beyond J's tail under a correct model (a p-value this small in 1 of 10^6 records, heavier tail included).
FLOOR_LEVEL = 1e-6
#: Level below which the roll-off rule drops the shortest cluster time.
ROLLOFF_LEVEL = 0.01
#: The roll-off rule never starts the fit above this many samples.
ROLLOFF_MAX_M = 64
#: GMM iterations (Sigma from the last fit, refit).
ITERATIONS = 3
#: Most candidates iterated with their own weights after the common-weight ranking (the best two, and
#: the third when its common-weight score is within PENALTY of the best).
FINALISTS = 3
#: The third finalist must score below the best + PENALTY by this much: a candidate whose extra term ends at its
#: bound is the smaller candidate's fit, one penalty above it to rounding (1e-15) or to how far Nelder-Mead
#: settles its J (fatol 1e-9 J, xatol 1e-4 in log10 T: 1e-9-1e-6), not an alternative, and neither must decide
#: whether it is a finalist.
_TIE = 1e-5
#: Longest cluster size used, as a fraction of the record (at least 4 non-overlapping clusters).
MAX_M_FRACTION = 0.25
_Z95 = 1.6448536269514722  # one-sided 95 %: scipy.special.ndtri(0.95), the normal's 95 % point
#: A present N, B or K whose value (N, B, K themselves, not their squares) is below this many of its
#: stated sigmas gets an upper limit too (G3); by the delta method that is a coefficient a = value^2
#: below SIGNIFICANT / 2 of its sigma.
SIGNIFICANT = 2.0
#: Shortest LP time constant searched, log10(T/dt): 0.03 dt (a DLPF's; the longest is the problem's lp_max).
_LOG_LP_MIN = -1.5
#: Longest LP time constant, and the shortest Gauss-Markov correlation time, in samples, unless the curve
#: shows a longer roll-off (:func:`_bend`): the LP range ends where the GM range starts, so that the two
#: families (both AR(1) sequences) never describe the same thing under two names.
_LP_MAX_SAMPLES = 10.0
#: The curve "bends below the -1/2 line" when m * avar(m) at the shortest cluster time is below this share
#: of its largest value over m <= ROLLOFF_MAX_M (white noise: m * avar(m) is flat; angle quantisation and
#: white noise after a filter raise it at short m, a low-pass of any order lowers it).
BEND_SHARE = 0.8
#: A first-order low-pass of T samples brings m * avar(m) to half its plateau at m = 2.7 T (1 - (T/m)(3 -
#: 4 exp(-m/T) + exp(-2 m/T)) / 2 = 1/2); the LP range reaches the half-way cluster size itself, a margin of
#: 2.7 for a filter of higher order, whose hump is later (a 2nd-order Butterworth's at 1.5-2 T).
_HALF_TO_T = 1.0
#: Where the curve bends, the roll-off rule may start the fit up to this many half-way cluster sizes.
_BEND_STARTS = 8


# ---------------------------------------------------------------------------
# Moments
# ---------------------------------------------------------------------------


def octave_avar(rate, dt):
    """Overlapping Allan variance at m = 1, 2, 4, ... <= n/4 (NIST SP 1065 eq. 11), the GMM's moments.

    The same computation as :func:`gyrolab.allan.allan_deviation` (same
    kernels), without the noise identification and confidence intervals the
    GMM does not need (its weights come from the model).

    Parameters
    ----------
    rate : array_like, shape (n,)
        Rate samples. [u, e.g. deg/s]
    dt : float
        Sample period. [s]

    Returns
    -------
    tau : ndarray
        [s]
    avar : ndarray
        [u^2]
    """
    y = as_samples(rate, "rate", min_len=16)
    dt = positive(dt, "dt", "s")
    n = y.size
    ms = 2 ** np.arange(int(math.floor(math.log2(MAX_M_FRACTION * n))) + 1, dtype=np.int64)
    S = np.empty(n + 1)
    _kernels.centred_cumsum(y, float(np.mean(y)), S)
    sums = _kernels.second_difference_sums(S, ms, True)
    return ms * dt, sums / (2.0 * ms.astype(np.float64) ** 2 * (n - 2 * ms + 1))


def _octave_subset(ms, n):
    """Indices of a subset of cluster sizes about an octave apart (ratio >= 1.9), m <= n/4."""
    keep = []
    last = 0
    for i, m in enumerate(ms):
        if m > MAX_M_FRACTION * n:
            break
        if not keep or m >= 1.9 * last:
            keep.append(i)
            last = m
    return np.array(keep, dtype=np.int64)


# ---------------------------------------------------------------------------
# One model
# ---------------------------------------------------------------------------


class _Problem:
    """The data of one fit: points, grid (for Sigma) and the whitening of the current weights."""

    def __init__(self, ms, avar, n, dt, lines=(), floor=0.0, lp_max=_LP_MAX_SAMPLES):
        self.ms = ms
        self.tau = ms * dt
        self.v = avar
        self.n = n
        self.dt = dt
        self.lines = tuple(lines)  # LineShapes, in the order a candidate's line kinds take them
        self.floor = float(floor)  # the model-error floor epsilon (G6)
        self.lp_max = float(lp_max)  # longest LP time constant, where the GM family starts [samples]
        self.grid = CovarianceGrid(ms, n, dt)
        self._design_cache = {}

    def sigma(self, components):
        """Sigma of the points under a model (eq. 2), plus the model-error floor ``eps^2 diag(nu^2)`` (G6)."""
        out = self.grid.covariance(components)
        if self.floor > 0:
            nu = sum(mean_avar(k, self.tau, self.dt, t, a) for k, a, t in components)
            out = out + np.diag((self.floor * nu) ** 2)
        return out

    def with_floor(self, floor):
        """The same points with another model-error floor (G6)."""
        out = _Problem(self.ms, self.v, self.n, self.dt, self.lines, floor, self.lp_max)
        out.grid, out._design_cache = self.grid, self._design_cache
        return out

    @property
    def line_kinds(self):
        """The component kind of each line: "SIN" for a sinusoid, "OSC" for an oscillator."""
        return tuple("SIN" if shape.time_constant is None else "OSC" for shape in self.lines)

    def shapes(self, kinds):
        """The fixed shapes of a candidate's components: each line kind's LineShape in turn, None elsewhere."""
        out, j = [], 0
        for k in kinds:
            out.append(self.lines[j] if k in LINE_KINDS else None)
            j += k in LINE_KINDS
        return out

    def sub(self, start):
        """The same problem from the start-th cluster time on."""
        return _Problem(self.ms[start:], self.v[start:], self.n, self.dt, self.lines, self.floor, self.lp_max)

    def column(self, kind, tc):
        key = (kind, tc)
        col = self._design_cache.get(key)
        if col is None:
            col = mean_avar(kind, self.tau, self.dt, tc)
            if len(self._design_cache) < 4096:
                self._design_cache[key] = col
        return col

    def design(self, kinds, tcs):
        return np.column_stack([self.column(k, t) for k, t in zip(kinds, tcs)])


#: Eigenvalues of the correlation matrix below this fraction of the largest are raised to it before
#: inverting: the quadrature of eq. 2 is accurate to ~1e-4 relative, so smaller eigenvalues are noise.
_EIG_FLOOR = 1e-9


def _whitener(sigma):
    """Symmetric inverse square root Wh of Sigma (Wh Sigma Wh^T = I), via the correlation matrix's eigenvalues."""
    d = np.sqrt(np.diag(sigma))
    corr = sigma / np.outer(d, d)
    lam, vec = np.linalg.eigh(0.5 * (corr + corr.T))
    lam = np.maximum(lam, _EIG_FLOOR * lam.max())
    return (vec / np.sqrt(lam)) @ vec.T / d[None, :]


def _diag_whitener(prob):
    """Relative weights for the first pass: var(v_m) ~ 2 v_m^2 * 1.5 m / T_m (white-noise edf)."""
    terms = prob.n - 2 * prob.ms + 1
    var = 2.0 * prob.v**2 * np.maximum(1.5 * prob.ms / terms, 1.0 / terms)
    return np.diag(1.0 / np.sqrt(var))


def _tc_bounds(kind, prob):
    """log10 bounds of a time constant [s]."""
    dt = prob.dt
    if kind == "LP":
        return math.log10(dt) + _LOG_LP_MIN, math.log10(prob.lp_max * dt)
    return math.log10(max(2.0 * prob.tau[0], prob.lp_max * dt)), math.log10(prob.n * dt)


def _solve(kinds, prob, Wh, start=None):
    """Minimise (G1) under whitening Wh over non-negative coefficients and (log) time constants.

    The coefficients by NNLS at each set of time constants tried, the time constants from the best point of a
    grid on their log (or from `start`) by Nelder-Mead: compiled, in :mod:`gyrolab._minimize`."""
    timed = [i for i, k in enumerate(kinds) if k in TIMED_KINDS]
    y = Wh @ prob.v
    fixed = prob.shapes(kinds)
    design = np.zeros((prob.tau.size, len(kinds)))  # the columns without a time constant filled once
    for i, (k, t) in enumerate(zip(kinds, fixed)):
        if i not in timed:
            design[:, i] = prob.column(k, t)
    system = (Wh @ design, y, np.ascontiguousarray(Wh), prob.tau, float(prob.dt),
              np.array(timed, dtype=np.int64), np.array([_minimize.CODES[kinds[i]] for i in timed], dtype=np.int64))

    def inner(logtc):
        a, found = np.empty(len(kinds)), np.empty(len(timed))
        J, status = _minimize.objective(np.asarray(logtc, dtype=np.float64), *system, a, found)
        _minimize.check(status)
        tcs = list(fixed)
        for j, i in enumerate(timed):
            tcs[i] = float(found[j])
        return J, a, tcs

    if not timed:
        J, a, tcs = inner([])
        return a, tcs, J
    bounds = [_tc_bounds(kinds[i], prob) for i in timed]
    if start is not None:
        best = np.array([math.log10(start[i]) for i in timed])
        bestJ = inner(best)[0]
    else:
        axes = [np.linspace(lo, hi, 13 if len(timed) == 1 else 9) for lo, hi in bounds]
        mesh = np.meshgrid(*axes, indexing="ij")
        pts = np.column_stack([m.ravel() for m in mesh])
        if len(timed) > 1:  # GM correlation times ordered: count each pair once
            gms = [j for j, i in enumerate(timed) if kinds[i] == "GM"]
            ok = np.ones(len(pts), dtype=bool)
            for a_, b_ in zip(gms[:-1], gms[1:]):
                ok &= pts[:, a_] < pts[:, b_]
            pts = pts[ok]
        Js, status = _minimize.grid(np.ascontiguousarray(pts), *system)
        _minimize.check(status)
        best = pts[int(np.argmin(Js))]
        bestJ = float(Js.min())
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    x, fun, _, status = _minimize.nelder_mead(best, lo, hi, 1e-4, 1e-9 * max(1.0, bestJ), 400, *system,
                                              np.empty((0, len(timed))))
    _minimize.check(status)
    x = np.clip(x, lo, hi) if fun <= bestJ else best
    J, a, tcs = inner(x)
    return a, tcs, J


def _components(kinds, a, tcs):
    return [(k, float(ai), t) for k, ai, t in zip(kinds, a, tcs)]


def _jacobian(kinds, a, tcs, prob):
    """d nu / d theta for free parameters: coefficients a_j > 0 and log time constants of active timed ones."""
    cols, free = [], []
    for i, (k, ai, t) in enumerate(zip(kinds, a, tcs)):
        if ai > 0:
            cols.append(prob.column(k, t))
            free.append((i, "a"))
    for i, (k, ai, t) in enumerate(zip(kinds, a, tcs)):
        if k in TIMED_KINDS and ai > 0:
            h = 1e-4
            up = mean_avar(k, prob.tau, prob.dt, t * math.exp(h), ai)
            dn = mean_avar(k, prob.tau, prob.dt, t * math.exp(-h), ai)
            cols.append((up - dn) / (2.0 * h))
            free.append((i, "logtc"))
    D = np.column_stack(cols) if cols else np.zeros((prob.tau.size, 0))
    return D, free


@dataclass
class _ModelFit:
    kinds: tuple
    a: np.ndarray
    tcs: list
    J: float
    sigma: np.ndarray | None
    Wh: np.ndarray

    @property
    def n_free(self):
        return int(np.sum(self.a > 0)) + sum(1 for k, ai in zip(self.kinds, self.a) if k in TIMED_KINDS and ai > 0)


#: The iteration stops when no parameter moved by more than this (relative) in the last refit: Sigma,
#: quadratic in the parameters, then moves by about twice that, far below its quadrature error.
_SETTLED = 2e-3


def _moved(a0, t0, a1, t1):
    scale = np.maximum(np.abs(a0), np.abs(a1))
    da = np.abs(a1 - a0) / np.where(scale > 0, scale, 1.0)
    dt_ = [abs(x - y) / x for x, y in zip(t0, t1) if isinstance(x, float)]  # time constants (lines' are fixed)
    return max([float(da.max(initial=0.0))] + dt_)


def _iterate(kinds, prob, Wh, start=None, iterations=ITERATIONS):
    """Efficient GMM: fit, Sigma for that fit, refit, ...; returns the last fit with its own Sigma and J.

    Stops after `iterations` refits or once the parameters settle (_SETTLED); J is then evaluated with
    the Sigma of the final estimate (recomputed unless the last refit moved nothing)."""
    a, tcs, J = _solve(kinds, prob, Wh, start)
    sigma = None
    settled = False
    for _ in range(iterations):
        if not np.any(a > 0):
            break
        sigma = prob.sigma(_components(kinds, a, tcs))
        Wh = _whitener(sigma)
        a_new, tcs_new, J = _solve(kinds, prob, Wh, tcs if any(k in TIMED_KINDS for k in kinds) else None)
        settled = _moved(a, tcs, a_new, tcs_new) < _SETTLED
        a, tcs = a_new, tcs_new
        if settled:
            break
    if np.any(a > 0) and not settled:  # J with the Sigma of the final estimate
        sigma = prob.sigma(_components(kinds, a, tcs))
        Wh = _whitener(sigma)
        r = Wh @ (prob.v - prob.design(kinds, tcs) @ a)
        J = float(r @ r)
    return _ModelFit(tuple(kinds), a, tcs, J, sigma, Wh)


def _name(kinds):
    return "+".join(kinds)


def _candidates(terms, lp, max_gm, min_gm=0, line_kinds=()):
    """The candidate models (G4): roll-off (none / LP / LP + white after it) x 0..max_gm Gauss-Markov terms,
    those without a low-pass each with and without Q (selected by the same criterion: a Q must lower J by
    4.6). Q and the low-pass both shape the shortest taus, in opposite directions: together, a Q absorbed
    the misfit of a rounded low-passed rate (rounding a rate is white rate noise, not angle quantisation),
    so a roll-off is one or the other. The spectral lines are in every candidate. B, K (and R) are in
    every candidate: their presence is decided by the non-negativity bound and reported as an upper limit,
    not by selection (selecting them would bias the terms that survive upwards)."""
    out = []
    rolls = [("N",), ("LP",), ("LP", "N")] if lp else [("N",)]
    power = tuple(t for t in ("B", "K", "R") if t in terms)
    for roll in rolls:
        for g in range(min_gm, max_gm + 1) if "GM" in terms else (0,):
            base = roll + power + ("GM",) * g + tuple(line_kinds)
            out.append(base)
            if "Q" in terms and "LP" not in roll:
                out.append(("Q",) + base)
    return out


def _n_params(kinds):
    """Parameters of a candidate by structure (N_PARAMS), whether or not a coefficient ends at its bound."""
    return sum(N_PARAMS[k] for k in kinds)


def _score(J, kinds):
    return J + PENALTY * _n_params(kinds)


def _reduced(fit):
    """The fit with Gauss-Markov terms at 0 dropped: the structure it really has (its J and dof unchanged)."""
    keep = [i for i, (k, ai) in enumerate(zip(fit.kinds, fit.a)) if not (k == "GM" and ai <= 0)]
    if len(keep) == len(fit.kinds):
        return fit
    return _ModelFit(tuple(fit.kinds[i] for i in keep), fit.a[keep], [fit.tcs[i] for i in keep], fit.J,
                     fit.sigma, fit.Wh)


def _select(prob, terms, lp, max_gm, min_gm=0):
    """Rank every candidate under the richest model's Sigma, iterate the best few with their own (G4)."""
    cands = _candidates(terms, lp, max_gm, min_gm, prob.line_kinds)
    richest = max(cands, key=len)
    a0, tcs0, _ = _solve(richest, prob, _diag_whitener(prob))
    if np.any(a0 > 0):
        W_common = _whitener(prob.sigma(_components(richest, a0, tcs0)))
    else:
        W_common = _diag_whitener(prob)
    L = prob.tau.size
    first = []
    for kinds in cands:
        a, tcs, J = _solve(kinds, prob, W_common)
        fit = _ModelFit(tuple(kinds), a, tcs, J, None, W_common)
        first.append((_score(J, kinds), kinds, fit))
    first.sort(key=lambda t: t[0])
    scores = {}
    for crit, kinds, fit in first:
        scores[_name(kinds)] = Candidate(_name(kinds), fit.J, L - fit.n_free,
                                         float(_chi2_sf(fit.J, max(L - fit.n_free, 1))), crit, False)
    finals = {}
    # finalists: the best two under the common weights, a third if it is within one parameter's penalty (not
    # at it: _TIE), and the best with each other number of Gauss-Markov terms (the alternative whose closeness
    # G5 weighs)
    near = first[0][0] + PENALTY - _TIE
    chosen = first[:2] + [f for f in first[2:FINALISTS] if f[0] <= near]
    for g in sorted({kinds.count("GM") for _, kinds, _ in first}):
        if all(kinds.count("GM") != g for _, kinds, _ in chosen):
            chosen.append(next(f for f in first if f[1].count("GM") == g))
    for crit, kinds, fit in chosen:
        own = _iterate(kinds, prob, W_common, start=fit.tcs if any(k in TIMED_KINDS for k in kinds) else None)
        del scores[_name(kinds)]
        own = _reduced(own)  # a Gauss-Markov term at 0 is the smaller candidate, scored as such
        c = _score(own.J, own.kinds)
        name = _name(own.kinds)
        if name not in finals or c < finals[name][0]:
            finals[name] = (c, own)
    best_c = min(c for c, _ in finals.values())
    total = sum(math.exp(-0.5 * (c - best_c)) for c, _ in finals.values())
    for name, (c, own) in finals.items():
        dof = L - own.n_free
        scores[name] = Candidate(name, own.J, dof, float(_chi2_sf(own.J, max(dof, 1))), c, True,
                                 math.exp(-0.5 * (c - best_c)) / total)
    ordered = sorted(finals.values(), key=lambda t: t[0])
    best = ordered[0][1]
    ranked = tuple(sorted(scores.values(), key=lambda c: (not c.own_weights, c.criterion)))
    return best, ranked, [(scores[_name(f.kinds)].weight, f) for _, f in ordered]


# ---------------------------------------------------------------------------
# Public entry
# ---------------------------------------------------------------------------


def fit_gmm(tau, avar, n_samples, dt, *, terms=("Q", "N", "B", "K", "GM"), rolloff="auto", max_gm=1, min_gm=0,
            lines=()):
    """Fit the noise model to overlapping Allan variances by efficient GMM, with model selection.

    Parameters
    ----------
    tau : array_like
        Cluster times, whole multiples of dt. [s]
    avar : array_like
        Overlapping Allan variances at `tau` (NIST SP 1065 eq. 11). [u^2, e.g. (deg/s)^2]
    n_samples : int
        Length of the rate record they came from.
    dt : float
        Sample period. [s]
    terms : sequence of {"Q", "N", "B", "K", "R", "GM"}
        Terms the candidates may contain. N (white, or its low-passed form LP)
        is always present; Q (angle quantisation, whose Allan deviation falls as
        tau^-1) is in half the candidates and kept where it lowers the
        criterion (rounding a *rate* adds white rate noise, not Q, and is not
        mistaken for it); R (rate ramp) only when asked for.
    rolloff : {"auto", "model", "exclude", "none"}
        ``"auto"`` (default): candidates with and without LP, then the exclusion
        rule when even the selected model is rejected; ``"model"``: LP
        candidates, no exclusion; ``"exclude"``: no LP, exclusion rule;
        ``"none"``: neither.

    max_gm : int, default 1
        Most Gauss-Markov terms in a candidate.
    min_gm : int, default 0
        Fewest Gauss-Markov terms in a candidate (e.g. 1 for a sensor known to
        have one; ``validate/selection.py`` uses it to fit the true structure).
    lines : sequence of LineShape, optional
        Spectral lines of the record (:func:`gyrolab.lines.find_lines`, each
        Line's ``shape``): a ``SIN`` (no time constant) or ``OSC`` component
        of that shape in every candidate, its variance fitted like B's.

    Returns
    -------
    GmmFit

    Raises
    ------
    GyrolabError
        Unknown terms or rolloff; n_samples or dt not positive.
    InputError
        Fewer than 4 usable points, or non-positive Allan variances.
    """
    dt = positive(dt, "dt", "s")
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 4:
        raise GyrolabError(f"n_samples must be a whole number >= 4, got {n_samples!r}")
    n = int(n_samples)
    allowed = ("Q", "N", "B", "K", "R", "GM")
    terms = tuple(terms)
    for t in terms:
        if t not in allowed:
            raise GyrolabError(f"unknown noise term {t!r}; choose from {', '.join(map(repr, allowed))}")
    if not (isinstance(min_gm, (int, np.integer)) and isinstance(max_gm, (int, np.integer))
            and 0 <= min_gm <= max_gm):
        raise GyrolabError(f"need whole numbers 0 <= min_gm <= max_gm, got min_gm={min_gm!r}, max_gm={max_gm!r}")
    if min_gm > 0 and "GM" not in terms:
        raise GyrolabError("min_gm > 0 needs 'GM' in terms")
    lines = tuple(lines)
    for shape in lines:
        if not isinstance(shape, LineShape):
            raise GyrolabError(f"lines must be LineShapes (a Line's .shape), got {type(shape).__name__}")
        if not (0.0 < shape.frequency < 0.5 / dt) or not (shape.time_constant is None or shape.time_constant > 0):
            raise GyrolabError(f"a line needs 0 < frequency < the Nyquist frequency {0.5 / dt:g} Hz and a positive "
                               f"time constant (or None), got {shape}")
    if rolloff not in ("auto", "model", "exclude", "none"):
        raise GyrolabError(f"unknown rolloff {rolloff!r}; choose 'auto', 'model', 'exclude' or 'none'")
    tau = np.asarray(tau, dtype=np.float64)
    v = np.asarray(avar, dtype=np.float64)
    if tau.shape != v.shape or tau.ndim != 1:
        raise InputError(f"tau and avar must be 1-D arrays of one length, got {tau.shape} and {v.shape}")
    order = np.argsort(tau)
    tau, v = tau[order], v[order]
    ms_all = np.round(tau / dt).astype(np.int64)
    if np.any(np.abs(ms_all * dt - tau) > 1e-6 * tau) or np.any(ms_all < 1):
        raise InputError("tau must be whole multiples of dt", "pass the cluster times of the Allan result")
    keep = _octave_subset(ms_all, n)
    ms, v = ms_all[keep], v[keep]
    if ms.size < 4:
        raise InputError(f"only {ms.size} Allan points about an octave apart with m <= n/4 (need 4)",
                         "use a longer record")
    if np.any(~np.isfinite(v)) or np.any(v <= 0):
        raise InputError("the Allan variance must be positive and finite at every tau", "check the record")
    model_lp = rolloff in ("auto", "model")
    exclude = rolloff in ("auto", "exclude")
    notes = []
    half = _bend(ms, v, n)
    prob = _Problem(ms, v, n, dt, lines, lp_max=max(_LP_MAX_SAMPLES, _HALF_TO_T * (half or 0.0)))
    fit, cands, finals = _select(prob, terms, model_lp, max_gm, min_gm)
    p = _p_value(fit, prob)
    how = "modelled (LP)" if "LP" in fit.kinds else "none needed (white noise down to the shortest tau)"
    if not model_lp and not exclude:
        how = "not handled (rolloff='none')"
    # where the curve bends below the -1/2 line, the later starts refit the low-pass candidates with the fewest
    # Gauss-Markov terms too (a GM term soaks up a roll-off LP cannot follow), up to _BEND_STARTS half-way
    # cluster sizes: a filter of higher order than LP's misfits most at its hump, past the shortest taus, and
    # is LP-shaped above it; the start chosen, every candidate is selected again there
    structures = [fit.kinds] + ([k for k in _candidates(terms, True, min_gm, min_gm, prob.line_kinds)
                                 if "LP" in k and k != fit.kinds] if half is not None and model_lp else [])
    max_m = max(ROLLOFF_MAX_M, _BEND_STARTS * half) if half is not None else ROLLOFF_MAX_M
    if exclude and p < ROLLOFF_LEVEL and (half is not None or _worst_at_short_end(fit, prob)):
        # the exclusion rule: drop the shortest octaves, one at a time, refitting the selected structure (and
        # the low-pass ones where the curve bends), while the curve bends or the worst-fitting point is one of
        # the two shortest (a misfit elsewhere is not a roll-off)
        tried = [(0, p)] + _later_starts(structures, prob, None if half is not None else _worst_at_short_end,
                                         max_m)
        passed = [t for t in tried if t[1] >= ROLLOFF_LEVEL]
        best = max(tried, key=lambda t: t[1])
        start = passed[0][0] if passed else best[0]
        if not passed and best[1] < FLOOR_LEVEL and not _worst_at_short_end(fit, prob):
            # a bend that no later start explains, the worst point past the shortest taus: not a roll-off
            # (an unmodelled line bends the curve too); the whole curve goes to the rejected-by-far rule below
            start = 0
        # where the curve bends, one octave past the first start that passes: a filter of higher order than LP's
        # still biases N there by up to 1 % with a J the test cannot see (noncentrality 0.5-3), by < 0.1 % an
        # octave later (the pseudo-true N of 1st- and 2nd-order Butterworth filters at 5-50 Hz, 100 Hz-1 kHz)
        margin = bool(passed) and half is not None and prob.ms.size - start > 5
        start += margin
        if start > 0:
            rejected = _rejection(fit, prob, p)
            prob = prob.sub(start)
            fit, cands, finals = _select(prob, terms, model_lp, max_gm, min_gm)
            p = _p_value(fit, prob)
            how = (f"excluded: tau < {ms[start] * dt:g} s dropped, the selected model being rejected "
                   f"(J test p < {ROLLOFF_LEVEL:g}) with them"
                   + ("" if passed else f"; no start up to {ms[len(tried) - 1] * dt:g} s passes, the best kept")
                   + (f" (the curve bends below the -1/2 line: the first start that passes, "
                      f"{ms[start - 1] * dt:g} s, and one octave more)" if margin else "")
                   + ("; the low-pass (LP) is modelled above it" if "LP" in fit.kinds else ""))
            notes.append(f"{rejected}: tau < {ms[start] * dt:g} s left out of the fit (a roll-off"
                         + (", the curve bending below the -1/2 line" if half is not None else "")
                         + f"), and the model chosen again from there: {_name(fit.kinds)}, J test p = {p:.2g}")
    if exclude and p < FLOOR_LEVEL and prob.ms[0] == ms[0]:
        # rejected by far with every point: the shortest octaves again (G6), wherever the worst point is, as long
        # as what they hold (an unmodelled line, a roll-off of another shape) is what no candidate describes
        worst = _worst_tau(fit, prob)
        tried = _later_starts(structures, prob, None, max_m)
        best = max(tried, key=lambda t: t[1], default=(0, 0.0))
        if best[1] >= FLOOR_LEVEL:
            start = next(t for t in tried if t[1] >= min(ROLLOFF_LEVEL, best[1]))[0]
            rejected = _rejection(fit, prob, p)
            prob = prob.sub(start)
            fit, cands, finals = _select(prob, terms, model_lp, max_gm, min_gm)
            p = _p_value(fit, prob)
            how = (f"excluded: tau < {ms[start] * dt:g} s dropped, every candidate being rejected by far with them "
                   f"(the worst point at tau = {worst:g} s: something there that no candidate describes, "
                   "e.g. a line not found or a roll-off of another shape)"
                   + ("; the low-pass (LP) is modelled above it" if "LP" in fit.kinds else ""))
            notes.append(f"{rejected} (rejected by far): tau < {ms[start] * dt:g} s left out of the fit, something "
                         f"there that no candidate describes, and the model chosen again from there: {_name(fit.kinds)}, "
                         f"J test p = {p:.2g}")
    if p < FLOOR_LEVEL:
        # rejected by far (G6): no model of the catalogue describes the curve to its precision; the floor that
        # brings J/dof to 1, then the selection again with it, and the floor again for what it selected
        before = (fit.J, max(prob.tau.size - fit.n_free, 1))
        floor = _model_error(fit, prob)
        prob = prob.with_floor(floor)
        fit, cands, finals = _select(prob, terms, model_lp, max_gm, min_gm)
        refined = _model_error(fit, prob)
        if abs(refined - floor) > 0.1 * floor:
            prob = prob.with_floor(refined)
            fit = _reduced(_iterate(fit.kinds, prob, fit.Wh, start=fit.tcs if any(
                k in TIMED_KINDS for k in fit.kinds) else None))
        p = _p_value(fit, prob)
        if not how.startswith("excluded") and model_lp:  # the roll-off of the model chosen under the floor
            how = "modelled (LP)" if "LP" in fit.kinds else "none needed (white noise down to the shortest tau)"
        notes.append(f"every candidate model is rejected by far (the selected one at J/dof = {before[0] / before[1]:.3g}"
                     f" on {before[1]} dof): a model error of {100 * prob.floor:.2g} % of each Allan variance was "
                     "added to its sigma, the floor that brings J/dof to 1, and the model chosen again with it (G6);"
                     " the terms are what the curve supports within that error")
    return _finish(fit, cands, prob, p, how, tuple(notes), finals, limits=("Q",) if "Q" in terms else ())


def _rejection(fit, prob, p):
    """What a note says of a fit the J test rejects: its model, J/dof, dof and p-value."""
    dof = max(prob.tau.size - fit.n_free, 1)
    return (f"the J test rejects the selected model {_name(fit.kinds)} with every point (J/dof = {fit.J / dof:.3g} on "
            f"{dof} dof, p = {p:.2g}, below {ROLLOFF_LEVEL:g})")


def _later_starts(structures, prob, keep_going=None, max_m=ROLLOFF_MAX_M):
    """(start, J-test p) of the best of `structures` (lowest criterion, G4) refitted from each later cluster time,
    one octave at a time up to `max_m` samples (at least 5 points kept), until a start passes the J test at
    ROLLOFF_LEVEL or ``keep_going(trial_fit, trial_problem)`` is false."""
    tried = []
    for start in range(1, prob.ms.size - 4):
        if prob.ms[start] > max_m:
            break
        trial = prob.sub(start)
        fits = [_iterate(kinds, trial, _diag_whitener(trial)) for kinds in structures]
        t_fit = min(fits, key=lambda f: _score(f.J, f.kinds))
        tried.append((start, _p_value(t_fit, trial)))
        if tried[-1][1] >= ROLLOFF_LEVEL or (keep_going is not None and not keep_going(t_fit, trial)):
            break
    return tried


def _bend(ms, v, n):
    """Whether the curve bends below the -1/2 line at the shortest taus, as a low-pass makes it: None if not,
    else the half-way cluster size [samples], the shortest m at which m * avar(m) reaches half its plateau.

    m * avar(m) is flat for white noise; the curve bends when its value at the shortest m is below
    BEND_SHARE of its largest over m <= ROLLOFF_MAX_M. The plateau is its value where it stops rising by 10 %
    an octave (or its largest over m <= n / 64, at least 64 clusters, if it rises all the way)."""
    w = ms * v
    short = ms <= ROLLOFF_MAX_M
    if short.sum() < 2 or not w[0] < BEND_SHARE * w[short].max():
        return None
    usable = ms <= max(n / 64.0, ms[1])
    rising = np.flatnonzero(w[1:] < 1.1 * w[:-1])
    plateau = w[rising[0] + 1] if rising.size else w[usable].max()
    return float(ms[int(np.argmax(w >= 0.5 * plateau))])


def _model_error(fit, prob):
    """(G6) The floor eps with ``r^T (Sigma + eps^2 diag(nu^2))^-1 r = dof`` for the fit's residuals r, mean nu
    and Sigma without a floor, whatever floor `prob` has (bisection on log eps; J falls as eps grows)."""
    comps = _components(fit.kinds, fit.a, fit.tcs)
    base = prob.with_floor(0.0).sigma(comps)
    nu = prob.design(fit.kinds, fit.tcs) @ fit.a
    r = prob.v - nu
    dof = max(prob.tau.size - fit.n_free, 1)

    def excess(log_eps):
        Wh = _whitener(base + np.diag((math.exp(log_eps) * nu) ** 2))
        z = Wh @ r
        return float(z @ z) - dof

    lo, hi = math.log(1e-6), math.log(10.0)
    if excess(lo) <= 0:
        return 0.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if excess(mid) > 0:
            lo = mid
        else:
            hi = mid
    return math.exp(hi)


def _worst_tau(fit, prob):
    """The cluster time of the largest standardised residual. [s]"""
    z = (prob.v - prob.design(fit.kinds, fit.tcs) @ fit.a) / np.sqrt(np.diag(fit.sigma))
    return float(prob.tau[int(np.argmax(np.abs(z)))])


def _worst_at_short_end(fit, prob):
    """Whether the largest standardised residual (v - nu) / sqrt(Sigma_ii) is at one of the two shortest taus."""
    if fit.sigma is None:
        return False
    z = (prob.v - prob.design(fit.kinds, fit.tcs) @ fit.a) / np.sqrt(np.diag(fit.sigma))
    return int(np.argmax(np.abs(z))) < 2


def _p_value(fit, prob):
    return float(_chi2_sf(fit.J, max(prob.tau.size - fit.n_free, 1)))


def _covariance(fit, prob, p):
    """(G2) for one fit: (covariance of the free parameters, their list, the Jacobian D, the inflation)."""
    dof = prob.tau.size - fit.n_free
    D, free = _jacobian(fit.kinds, fit.a, fit.tcs, prob)
    Wd = fit.Wh @ D
    info = Wd.T @ Wd
    scale = np.sqrt(np.diag(info))
    scale[scale == 0] = 1.0
    cov = np.linalg.pinv(info / np.outer(scale, scale)) / np.outer(scale, scale)
    inflation = 1.0
    if dof > 0 and p < REJECT_LEVEL:
        inflation = fit.J / dof
    return cov * inflation, free, D, inflation


#: Terms whose uncertainty carries the model uncertainty of the selection (G5).
AVERAGED = ("N", "B", "K")


def _kind_moment(fit, free, cov, kind):
    """Summed coefficient of a kind in one fit (N: LP's white level included) and its variance."""
    idx = [i for i, k in enumerate(fit.kinds) if k == kind or (kind == "N" and k == "LP")]
    value = float(sum(fit.a[i] for i in idx))
    pos = [free.index((i, "a")) for i in idx if (i, "a") in free]
    return value, (float(np.sum(cov[np.ix_(pos, pos)])) if pos else 0.0)


def _model_variance(fit, free, cov, finals, prob):
    """(G5) Variance the selection adds to N, B, K: ``sum_i w_i (var_i + (a_i - a_sel)^2) - var_sel`` over the
    finalists i (weights w_i from the criterion, Buckland, Burnham & Augustin, Biometrics 53, 1997), floored
    at 0; none for a term at its bound in the selected model (it gets an upper limit)."""
    own = {kind: _kind_moment(fit, free, cov, kind) for kind in AVERAGED}
    moments = []
    for w, f in finals:
        if f is fit:
            moments.append((w, own))
            continue
        p_f = float(_chi2_sf(f.J, max(prob.tau.size - f.n_free, 1)))
        c_f, free_f, _, _ = _covariance(f, prob, p_f)
        moments.append((w, {kind: _kind_moment(f, free_f, c_f, kind) for kind in AVERAGED}))
    out = {}
    for kind in AVERAGED:
        a_sel, v_sel = own[kind]
        if a_sel <= 0:
            continue
        total = sum(w * (m[kind][1] + (m[kind][0] - a_sel) ** 2) for w, m in moments)
        out[kind] = max(0.0, total - v_sel)
    return out


def _finish(fit, cands, prob, p, how, notes, finals=(), limits=()):
    L = prob.tau.size
    dof = L - fit.n_free
    cov, free, D, inflation = _covariance(fit, prob, p)
    model_variance = _model_variance(fit, free, cov, finals, prob) if len(finals) > 1 else {}
    comps = []
    for i, (k, ai, t) in enumerate(zip(fit.kinds, fit.a, fit.tcs)):
        se = tc_se = None
        if (i, "a") in free:
            j = free.index((i, "a"))
            extra = model_variance.get(k, 0.0) if k != "LP" else 0.0
            se = math.sqrt(max(cov[j, j] + extra, 0.0))
        if (i, "logtc") in free:
            j = free.index((i, "logtc"))
            tc_se = t * math.sqrt(max(cov[j, j], 0.0))
        comps.append(_component(k, float(ai), se, t, tc_se))
    upper = _upper_limits(fit, prob, D, free, inflation, limits)
    for kind in AVERAGED:  # present but not significant (below 2 sigma): its limit too (G3)
        value, var = _kind_moment(fit, free, cov, kind)
        var += model_variance.get(kind, 0.0)
        if value > 0 and var > 0 and value < 0.5 * SIGNIFICANT * math.sqrt(var):
            upper[kind] = value + _Z95 * math.sqrt(var)
    named = [k for k, ai in zip(fit.kinds, fit.a) if not (k in LINE_KINDS and ai <= 0)]  # a line at 0: not seen
    return GmmFit(
        model=_name(named), components=tuple(comps), covariance=cov, free=tuple(free), J=float(fit.J),
        dof=int(dof), p_value=float(p), inflation=float(inflation), tau=prob.tau.copy(), avar=prob.v.copy(),
        sigma=fit.sigma, tau_min=float(prob.tau[0]), rolloff=how, candidates=cands, upper_limits=upper,
        dt=prob.dt, n_samples=prob.n, notes=notes, model_variance=model_variance, model_error=prob.floor,
    )


def _component(kind, a, se, tc, tc_se):
    if kind in LINE_KINDS:  # tc holds the line's fixed LineShape
        return Component(kind, a, se, tc.time_constant, None, tc.frequency)
    return Component(kind, a, se, tc, tc_se)


#: Passes of the upper-limit iteration: Sigma re-evaluated with the term at its current limit.
_UL_PASSES = 3


def _upper_limits(fit, prob, D, free, inflation, candidates=()):
    """One-sided 95 % upper limits (G3) for N, B, K (and Q, R if fitted, or in `candidates`) where absent or at
    the bound.

    The unconstrained GLS estimate a_u of the term's coefficient (the other free parameters refitted
    linearly) and its standard error s give ``a_UL = max(a_u, 0) + 1.645 s``. Weighting with the Sigma
    of the fit itself, which has the term at 0, would make a_UL too small: Sigma then omits the
    term's own variance at the taus where it would show, and weights those points as if they were
    precise. So Sigma is re-evaluated with the term at its current limit and a_UL recomputed, a few
    passes (the Wald limit with the variance taken at the limit, as a score test would).
    """
    out = {}
    present = {k for k, ai in zip(fit.kinds, fit.a) if ai > 0}
    if "LP" in present:
        present.add("N")
    base = _components(fit.kinds, fit.a, fit.tcs)
    r = prob.v - prob.design(fit.kinds, fit.tcs) @ fit.a
    for kind in ("Q", "N", "B", "K", "R"):
        if kind in present or (kind in ("Q", "R") and kind not in fit.kinds and kind not in candidates):
            continue
        col = prob.column(kind, None)
        Wh = fit.Wh
        limit = None
        for _ in range(_UL_PASSES):
            A = Wh @ np.column_stack([D, col])
            scale = np.linalg.norm(A, axis=0)
            scale[scale == 0] = 1.0
            As = A / scale
            info_inv = np.linalg.pinv(As.T @ As)
            delta = info_inv @ (As.T @ (Wh @ r))
            a_u = delta[-1] / scale[-1]
            s = math.sqrt(max(info_inv[-1, -1] * inflation, 0.0)) / scale[-1]
            new = float(max(a_u, 0.0) + _Z95 * s)
            if limit is not None and abs(new - limit) <= 1e-3 * limit:
                limit = new
                break
            limit = new
            if kind == "R":
                break  # R adds no variance: Sigma does not change
            Wh = _whitener(prob.sigma(base + [(kind, limit, None)]))
        if kind == "B" and fit.sigma is not None:  # the curve's own bound (G3): the flicker plateau is below it
            bound = np.min(prob.v + _Z95 * np.sqrt(np.diag(fit.sigma) * inflation)) / prob.column("B", None)[0]
            limit = min(limit, float(bound))
        out[kind] = limit
    return out

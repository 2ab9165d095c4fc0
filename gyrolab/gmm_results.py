"""What the efficient-GMM fit of :mod:`gyrolab.gmm` returns: the fit, its components and its candidate models.

:class:`GmmFit` holds the selected model (its :class:`Component` terms with their
uncertainties, G2 of :mod:`gyrolab.gmm`; upper limits, G3; the model
uncertainty of the selection, G5; the model-error floor, G6) and every
:class:`Candidate` model with its score (G4); it predicts the model's Allan
variance (eq. 1 of :mod:`gyrolab.noise_models`), component by component.
:mod:`gyrolab.gmm` re-exports these names.

Public API
----------
GmmFit, Candidate, Component
component_keys(components) -> the key of each component ("N", "GM1", "OSC1", ...)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .noise_models import LineShape, mean_avar
from .units import LINE_KINDS

__all__ = ["Candidate", "Component", "GmmFit", "component_keys"]


@dataclass(frozen=True)
class Candidate:
    """One candidate model and its score.

    Attributes
    ----------
    name : str
        Components joined by "+", e.g. "LP+N+B+K".
    J : float
        GMM objective (G1) at the fit, with the model's own weights (or the
        common ones, if it was not a finalist: see `own_weights`).
    dof : int
        Points minus free parameters.
    p_value : float
        chi2 survival function of J at dof.
    criterion : float
        ``J + ln(L) * free parameters`` (G4).
    own_weights : bool
        Whether J used the candidate's own iterated Sigma.
    weight : float
        Its selection weight, ``exp(-(criterion - best) / 2)`` normalised over
        the finalists (own weights); 0 for the others (G5).
    """

    name: str
    J: float
    dof: int
    p_value: float
    criterion: float
    own_weights: bool
    weight: float = 0.0


@dataclass(frozen=True)
class Component:
    """One fitted noise component.

    Attributes
    ----------
    kind : str
        "Q", "N", "B", "K", "R", "GM", "LP", "SIN" or "OSC" (see
        :mod:`gyrolab.noise_models`).
    coefficient : float
        Its coefficient a (Q^2, N^2, B^2, K^2, R^2, GM variance, LP white level
        N_f^2, a line's variance). [rate unit^2 s^-n]
    coefficient_error : float or None
        1 sigma (G2); None at the bound.
    tc : float or None
        GM correlation time, LP time constant or an oscillator's damping time
        (measured in the spectrum, not fitted). [s]
    tc_error : float or None
        Its 1 sigma (None for a line's). [s]
    frequency : float or None
        A line's centre frequency (measured in the spectrum). [Hz]
    """

    kind: str
    coefficient: float
    coefficient_error: float | None
    tc: float | None = None
    tc_error: float | None = None
    frequency: float | None = None

    @property
    def shape(self):
        """What :func:`gyrolab.noise_models.mean_avar` takes as `tc`: the time constant, or a line's LineShape."""
        return LineShape(self.frequency, self.tc) if self.kind in LINE_KINDS else self.tc


@dataclass(frozen=True, eq=False)
class GmmFit:
    """Result of :func:`gyrolab.gmm.fit_gmm`.

    Attributes
    ----------
    model : str
        The selected model, e.g. "LP+N+B+K+GM".
    components : tuple of Component
    covariance : ndarray
        Covariance (G2) of the free parameters, in the order of `free`.
    free : tuple of (int, str)
        (component index, "a" or "logtc") of each free parameter.
    J, dof, p_value : float, int, float
        J test of the selected model (own weights).
    inflation : float
        Factor applied to the covariance (J/dof when rejected at 5 %, else 1).
    tau, avar : ndarray
        The points fitted. [s], [rate unit^2]
    sigma : ndarray
        Sigma (eq. 2) of those points under the fitted model. [rate unit^4]
    tau_min : float
        Shortest cluster time fitted. [s]
    rolloff : str
        How the short-tau roll-off was handled.
    candidates : tuple of Candidate
    upper_limits : dict of str -> float
        One-sided 95 % upper limit (G3) of the coefficient of each term that is
        absent or at its bound. [rate unit^2 s^-n]
    dt : float
    n_samples : int
    notes : tuple of str
    model_variance : dict of str -> float
        Variance added to the coefficient of N, B, K by the model uncertainty
        (G5): the spread of the finalists' estimates around the selected one,
        weighted by their selection weights. [rate unit^4 s^-2n]
    model_error : float
        The model-error floor eps (G6): each point's sigma includes ``eps nu``
        (nu the model's Allan variance there); 0 unless every candidate was
        rejected by far.
    """

    model: str
    components: tuple
    covariance: np.ndarray
    free: tuple
    J: float
    dof: int
    p_value: float
    inflation: float
    tau: np.ndarray
    avar: np.ndarray
    sigma: np.ndarray
    tau_min: float
    rolloff: str
    candidates: tuple
    upper_limits: dict
    dt: float
    n_samples: int
    notes: tuple = field(default=())
    model_variance: dict = field(default_factory=dict)
    model_error: float = 0.0

    def mean(self, tau):
        """Model Allan variance at `tau` (eq. 1 of :mod:`gyrolab.noise_models`). [rate unit^2]"""
        return sum(self.component_means(tau).values())

    def component_means(self, tau):
        """Each component's Allan variance at `tau`, keyed "N", "B", ..., "GM1", "GM2" and, numbered
        together, a line's kind: "OSC1", "SIN2". [rate unit^2]"""
        tau = np.asarray(tau, dtype=np.float64)
        return {key: mean_avar(c.kind, tau, self.dt, c.shape, c.coefficient)
                for key, c in zip(component_keys(self.components), self.components)}

    def coefficient(self, kind):
        """Summed coefficient of a kind (N: the white level, LP's included), and its 1 sigma (or None).

        The 1 sigma includes the model uncertainty of the selection (G5, `model_variance`)."""
        idx = [i for i, c in enumerate(self.components) if c.kind == kind or (kind == "N" and c.kind == "LP")]
        if not idx:
            return 0.0, None
        value = sum(self.components[i].coefficient for i in idx)
        pos = [self.free.index((i, "a")) for i in idx if (i, "a") in self.free]
        if not pos:
            return value, None
        var = float(np.sum(self.covariance[np.ix_(pos, pos)])) + self.model_variance.get(kind, 0.0)
        return value, math.sqrt(max(var, 0.0))


def component_keys(components):
    """The key of each component: its kind, Gauss-Markov terms numbered ("GM1", "GM2") and lines numbered
    together ("OSC1", "SIN2"), in the order given."""
    keys, gm, line = [], 0, 0
    for c in components:
        key = c.kind
        if c.kind == "GM":
            gm += 1
            key = f"GM{gm}"
        elif c.kind in LINE_KINDS:
            line += 1
            key = f"{c.kind}{line}"
        keys.append(key)
    return keys

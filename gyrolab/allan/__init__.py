"""Allan deviation with confidence intervals, and the fit of its noise terms (eqs. 13-14).

The paper evaluates its Kalman filter with the non-overlapping Allan variance of
eq. 13 at eight cluster times and fits ``sigma^2(tau) = sum_{n=-2..2} A_n tau^n``
(eq. 14) by least squares. This package computes both, plus what the paper leaves
out: the overlapping estimator (the default), a confidence interval on every
point, the efficient-GMM fit of the noise model with calibrated uncertainties
(the default, :mod:`gyrolab.gmm`), a weighted non-negative least-squares fit,
and the noise terms in three unit systems.

One idea per module:

- :mod:`gyrolab.allan.deviation`: the Allan deviation of a rate record (eq. 13;
  NIST SP 1065 eq. 11), its cluster times and noise identification, and
  :class:`AllanResult`, which writes and reads its own CSV;
- :mod:`gyrolab.allan.edf`: the equivalent degrees of freedom (Greenhall & Riley
  2004) and the chi-square bounds (NIST SP 1065 eq. 45) of each point;
- :mod:`gyrolab.allan.fit`: the noise-term fits (eq. 14; methods gmm, nnls, ols),
  :class:`NoiseTerm` and :class:`NoiseFit`;
- :mod:`gyrolab.allan.readoff`: the classic slope read-offs, a cross-check.

Public API
----------
allan_deviation(rate, dt, taus="octave", ...) -> AllanResult
fit_noise_terms(result, method="gmm", ...) -> NoiseFit
read_off_terms(result) -> dict of ReadOff (classic slope read-offs, a cross-check)
log_taus(n_samples, dt, n_points) -> taus [s] (an n_points log grid)
greenhall_edf(alpha, m, n_phase, d=2, overlapping=True) -> edf (Greenhall & Riley 2004)
convert_term(symbol, value, system, rate_unit) -> (value, unit); UNITS, the table behind it
PAPER_TAUS, GyrolabWarning

Glossary (IEEE Std 952-1997, Annex C; rate in deg/s):
``quantization`` Q [deg], ``angle_random_walk`` N [deg/sqrt(s)] = [deg/s/sqrt(Hz)],
``bias_instability`` B [deg/s], ``rate_random_walk`` K [deg/s/sqrt(s)],
``rate_ramp`` R [deg/s^2].
"""

from __future__ import annotations

from ..units import UNITS, convert_term
# importable from here but not in __all__: NOISE_ID_MIN_POINTS, allan_options, allan_result and cluster_sizes
# (the halves of allan_deviation that gyrolab.streaming shares) and LINE_SPOIL (the fits' line rule)
from .deviation import (  # noqa: F401
    NOISE_ID_MIN_POINTS,
    PAPER_TAUS,
    AllanResult,
    GyrolabWarning,
    allan_deviation,
    allan_options,
    allan_result,
    cluster_sizes,
    log_taus,
)
from .edf import greenhall_edf
from .fit import FIT_METHODS, LINE_SPOIL, NoiseFit, NoiseTerm, fit_noise_terms  # noqa: F401
from .readoff import ReadOff, read_off_terms

__all__ = [
    "FIT_METHODS",
    "PAPER_TAUS",
    "UNITS",
    "AllanResult",
    "GyrolabWarning",
    "NoiseFit",
    "NoiseTerm",
    "ReadOff",
    "allan_deviation",
    "convert_term",
    "fit_noise_terms",
    "greenhall_edf",
    "log_taus",
    "read_off_terms",
]

"""The options of a characterisation, checked once: :func:`check_options` and :class:`Settings`; a bad
option raises :class:`OptionError`, which names the library parameter so that a caller (the command line)
can say it in its own words (its flag)."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from numbers import Integral

from ..allan import FIT_METHODS
from ..errors import InputError, NamesParameters, OptionError  # noqa: F401 (re-exported by gyrolab.characterize)
from ..spikes import OUTLIER_POLICIES, OUTLIER_THRESHOLD
from ..steps import STEP_POLICIES
from ..timing import GAP_POLICIES
from ..units import DEFAULT_TERMS, NAMES


#: Former name of an InputError whose hint names parameters: every gyrolab.errors.InputError does now.
LogInputError = InputError


@dataclass(frozen=True)
class Settings:
    """The checked options of one :func:`characterize` run (see its parameters)."""

    gaps: str = "refuse"
    outliers: str = "keep"
    outlier_threshold: float = OUTLIER_THRESHOLD
    per_decade: int = 10
    confidence: float = 0.683
    method: str = "gmm"
    terms: tuple = DEFAULT_TERMS
    fit_tau_range: tuple | None = None
    steps: str = "note"


#: Most cluster times per decade of the tau grid. At 100 neighbouring cluster times differ by 2.3 %: their
#: overlapping Allan estimates are almost fully correlated, so more add no information, while the GMM fit's
#: covariance grows with the square of the number of points (and the grid's memory with the number).
MAX_PER_DECADE = 100


def one_of(parameter, value, allowed, what):
    if value not in allowed:
        raise OptionError(parameter, f"unknown {what} {{@{parameter}}} {value!r}; choose one of "
                                     f"{', '.join(repr(a) for a in allowed)}")
    return value


def positive_option(parameter, value, unit):
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise OptionError(parameter, f"{{@{parameter}}} must be a positive finite number [{unit}], got {value!r}")
    if v < sys.float_info.min:  # subnormal: its reciprocal (a rate's period) is not a finite number
        raise OptionError(parameter, f"{{@{parameter}}} must be at least {sys.float_info.min:.3g} [{unit}] (its "
                                     f"reciprocal must be a finite number), got {value!r}")
    return v


def settings_from(gaps, outliers, outlier_threshold, per_decade, confidence, method, terms, fit_tau_range,
                  steps="note"):
    """Check every option once; raises OptionError naming the parameter."""
    one_of("steps", steps, STEP_POLICIES, "bias step policy")
    one_of("gaps", gaps, GAP_POLICIES, "gap policy")
    one_of("outliers", outliers, OUTLIER_POLICIES, "outlier policy")
    threshold = OUTLIER_THRESHOLD if outlier_threshold is None else positive_option(
        "outlier_threshold", outlier_threshold, "robust standard deviations")
    if isinstance(per_decade, bool) or not isinstance(per_decade, Integral) or per_decade < 1:
        raise OptionError("per_decade", f"{{@per_decade}} must be a whole number >= 1, got {per_decade!r}")
    if per_decade > MAX_PER_DECADE:
        raise OptionError("per_decade", f"{{@per_decade}} {per_decade} is more than {MAX_PER_DECADE}: cluster times "
                                        "closer than 2.3 % give almost the same Allan deviation (no information), "
                                        f"while the fit's cost grows with their square; use at most {MAX_PER_DECADE}")
    try:
        conf = float(confidence)
    except (TypeError, ValueError):
        conf = math.nan
    if not 0.0 < conf < 1.0:
        raise OptionError("confidence", f"{{@confidence}} must be in (0, 1), e.g. 0.683 or 0.95, got {confidence!r}")
    one_of("method", method, tuple(FIT_METHODS), "fit method")
    terms = tuple(terms)
    if not terms:
        raise OptionError("terms", "{@terms} is empty; give at least one noise term, e.g. N")
    for t in terms:
        one_of("terms", t, tuple(NAMES), "noise term in")
    tau_range = None
    if fit_tau_range is not None:
        try:
            lo, hi = fit_tau_range
        except (TypeError, ValueError):
            raise OptionError("fit_tau_range", f"{{@fit_tau_range}} must be a pair (low, high) [s], "
                                               f"either None, got {fit_tau_range!r}") from None
        lo = None if lo is None else positive_option("fit_tau_range[0]", lo, "s")
        hi = None if hi is None else positive_option("fit_tau_range[1]", hi, "s")
        if lo is not None and hi is not None and lo >= hi:
            raise OptionError("fit_tau_range",
                              f"{{@fit_tau_range[0]}} ({lo:g} s) must be below {{@fit_tau_range[1]}} ({hi:g} s)")
        tau_range = None if lo is None and hi is None else (lo, hi)
    return Settings(gaps=gaps, outliers=outliers, outlier_threshold=threshold, per_decade=int(per_decade),
                    confidence=conf, method=method, terms=terms, fit_tau_range=tau_range, steps=steps)


def check_options(*, gaps="refuse", outliers="keep", outlier_threshold=None, per_decade=10, confidence=0.683,
                  method="gmm", terms=DEFAULT_TERMS, fit_tau_range=None, steps="note"):
    """Check :func:`characterize`'s options without a log (the same checks, the same errors).

    For a caller that runs many logs with one set of options (:mod:`gyrolab.fleet`): a bad option is
    said once, before any log is read.

    Returns
    -------
    Settings

    Raises
    ------
    OptionError
        As :func:`characterize` would.
    """
    return settings_from(gaps, outliers, outlier_threshold, per_decade, confidence, method, terms, fit_tau_range,
                         steps)



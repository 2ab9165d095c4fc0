"""Argument checks shared by the public functions (private)."""

from __future__ import annotations

import numpy as np

from .errors import GyrolabError, InputError


def as_samples(values, name, *, min_len=1):
    """Return `values` as a finite 1-D float64 array, or raise InputError.

    Parameters
    ----------
    values : array_like, shape (n,)
        The samples to check.
    name : str
        The argument's name, used in the message.
    min_len : int
        The fewest samples the caller can work with.
    """
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 1:
        raise InputError(
            f"{name} must be one-dimensional, got shape {arr.shape}",
            "pass one axis at a time, e.g. rate[:, 0]",
        )
    if arr.size < min_len:
        raise InputError(
            f"{name} has {arr.size} samples, at least {min_len} are needed",
            "record a longer log or ask for shorter cluster times",
        )
    finite = np.isfinite(arr)
    if not finite.all():
        bad = np.flatnonzero(~finite)
        raise InputError(
            f"{name} has {bad.size} non-finite samples (NaN or inf), the first at index {bad[0]}",
            "remove or repair those samples before calling (gyrolab never interpolates silently)",
        )
    return arr


def positive(value, name, unit=""):
    """Return `value` as a float if it is finite and > 0, else raise GyrolabError."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise GyrolabError(f"{name} must be a positive number{unit and ' [' + unit + ']'}, got {value!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise GyrolabError(f"{name} must be a positive finite number{unit and ' [' + unit + ']'}, got {value!r}")
    if v < np.finfo(np.float64).tiny:  # subnormal: its reciprocal (a rate's period, say) is not a finite number
        raise GyrolabError(f"{name} must be at least {np.finfo(np.float64).tiny:.3g}{unit and ' [' + unit + ']'} "
                           f"(its reciprocal must be a finite number), got {value!r}")
    return v


def nonnegative(value, name, unit=""):
    """Return `value` as a float if it is finite and >= 0, else raise GyrolabError."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise GyrolabError(f"{name} must be a non-negative number{unit and ' [' + unit + ']'}, got {value!r}") from None
    if not np.isfinite(v) or v < 0:
        raise GyrolabError(f"{name} must be a non-negative finite number{unit and ' [' + unit + ']'}, got {value!r}")
    return v


def choice(value, allowed, name):
    """Return `value` if it is one of `allowed`, else raise GyrolabError listing them."""
    if value not in allowed:
        raise GyrolabError(
            f"unknown {name} {value!r}; choose one of {', '.join(repr(a) for a in allowed)}"
        )
    return value

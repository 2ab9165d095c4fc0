"""Spec limits and the comparison across a fleet's units: fleet median, deviation, robust z, flags.

:func:`read_spec` reads the limits per sensor and term; :func:`compare` fills
fleet.csv's comparison columns and flags a unit far from the fleet
(:data:`ROBUST_Z_LIMIT`) or outside the spec.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from ..characterize import ACCEL, GYRO
from ..errors import InputError
from ..units import NAMES

__all__ = ["MIN_UNITS_FOR_Z", "ROBUST_Z_LIMIT", "compare", "read_spec"]

#: A unit is "far from the fleet" when |0.6745 (x - median) / MAD| exceeds this (Iglewicz & Hoaglin 1993).
ROBUST_Z_LIMIT = 3.5
#: Fewest units for a robust z-score (a median and MAD of fewer say little).
MIN_UNITS_FOR_Z = 5

_SENSORS = {GYRO.key: GYRO, ACCEL.key: ACCEL}


def read_spec(path):
    """Read a spec file: limits per sensor and noise term, in the units of fleet.csv.

    The file is YAML: a mapping of sensor (``gyro``, ``accel``) to a mapping of
    term symbol (``Q``, ``N``, ``B``, ``K``, ``R``) to either a number (the
    largest value allowed) or ``{min: ..., max: ...}`` (either or both)::

        gyro:
          N: 0.3             # deg/sqrt(h)
          B: {max: 10}       # deg/h
        accel:
          N: {max: 0.002}    # m/s/sqrt(s)

    Returns
    -------
    dict
        ``{(sensor, term): (min or None, max or None)}``.

    Raises
    ------
    InputError
        Naming the file and what is wrong.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot be read ({exc.strerror or exc})", "check the spec file's path", file=path) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise InputError(f"is not valid YAML ({getattr(exc, 'problem', None) or exc})",
                         "see the README, Fleets, for the spec file's form", file=path,
                         line=None if mark is None else mark.line + 1) from None
    if not isinstance(data, dict) or not data:
        raise InputError("must map sensors (gyro, accel) to their limits", "e.g. 'gyro: {N: 0.3, B: {max: 10}}'",
                         file=path)
    limits = {}
    for sensor, terms in data.items():
        if sensor not in _SENSORS:
            raise InputError(f"unknown sensor {sensor!r}", f"use one of {', '.join(_SENSORS)}", file=path)
        if not isinstance(terms, dict):
            raise InputError(f"{sensor}: must map term symbols to limits", "e.g. 'N: 0.3' or 'B: {max: 10}'",
                             file=path)
        for term, limit in terms.items():
            if term not in NAMES:
                raise InputError(f"{sensor}: unknown term {term!r}", f"use one of {', '.join(NAMES)}", file=path)
            if isinstance(limit, dict):
                extra = set(limit) - {"min", "max"}
                if extra or not limit:
                    raise InputError(f"{sensor} {term}: a limit has 'min' and/or 'max', got {sorted(limit)}",
                                     "e.g. '{max: 10}'", file=path)
                lo, hi = limit.get("min"), limit.get("max")
            else:
                lo, hi = None, limit
            for what, v in (("min", lo), ("max", hi)):
                if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
                    raise InputError(f"{sensor} {term}: {what} must be a finite number, got {v!r}",
                                     "in the units of fleet.csv", file=path)
            if lo is not None and hi is not None and lo > hi:
                raise InputError(f"{sensor} {term}: min {lo} is above max {hi}", "swap them", file=path)
            limits[(sensor, term)] = (None if lo is None else float(lo), None if hi is None else float(hi))
    return limits


def compare(frame, groups, spec):
    """Fill fleet_median, deviation, robust_z and flags of every ok row, in place.

    The fleet is its units: each group's pooled row, and each log in no group.
    Per sensor, axis and term: the median of the units' values, each row's
    deviation from it, and its robust z = 0.6745 (x - median) / MAD (with at least
    :data:`MIN_UNITS_FOR_Z` units and MAD > 0); flagged beyond
    :data:`ROBUST_Z_LIMIT`, and outside the spec's limits.
    """
    grouped = {n for n, g in groups.items() if g is not None}
    ok = frame["status"] == "ok"
    unit_level = ok & ((frame["kind"] == "unit") | ~frame["log"].isin(grouped))
    flags = [[] for _ in range(len(frame))]
    for key, idx in frame[ok].groupby(["sensor", "axis", "term"]).groups.items():
        values = frame.loc[idx, "value"].astype(float)
        fleet = frame.loc[idx[unit_level[idx].to_numpy()], "value"].astype(float).dropna()
        if fleet.empty:
            continue
        median = float(np.median(fleet))
        mad = float(np.median(np.abs(fleet - median)))
        frame.loc[idx, "fleet_median"] = median
        frame.loc[idx, "deviation"] = values - median
        if fleet.size >= MIN_UNITS_FOR_Z and mad > 0:
            z = 0.6745 * (values - median) / mad
            frame.loc[idx, "robust_z"] = z
            for i, zi in zip(idx, z):
                if math.isfinite(zi) and abs(zi) > ROBUST_Z_LIMIT:
                    flags[frame.index.get_loc(i)].append(f"far from the fleet (robust z {zi:+.1f})")
    if spec:
        for pos, (sensor, term, value, status) in enumerate(
                zip(frame["sensor"], frame["term"], frame["value"], frame["status"])):
            limit = spec.get((sensor, term))
            if status != "ok" or limit is None or value is None or not math.isfinite(float(value)):
                continue
            lo, hi = limit
            if hi is not None and value > hi:
                flags[pos].append(f"above spec max {hi:g}")
            if lo is not None and value < lo:
                flags[pos].append(f"below spec min {lo:g}")
    frame["flags"] = ["; ".join(f) for f in flags]

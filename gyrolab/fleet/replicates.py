"""Replicate runs of one unit: their estimates pooled with a test of agreement.

Which logs are runs of one unit is :func:`gyrolab.fleet.discovery.assign_groups`'s
(a regular expression on their paths, or a manifest); :func:`pool_runs` pools the runs'
estimates of a term by the inverse-variance weighted mean, with the
chi-square test of their spread (:data:`AGREEMENT_P`); :func:`pool_limits`
combines runs of which some state only a one-sided 95 % upper limit (a term
they do not see) into a pooled limit, never a value from the others alone;
:func:`pooled_rows` adds a unit's pooled rows to fleet.csv.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._lazy import lazy_import

special = lazy_import("scipy.special")  # only when replicates are pooled

__all__ = ["AGREEMENT_P", "PooledEstimate", "PooledLimit", "pool_limits", "pool_runs", "pooled_rows"]

#: Replicate runs "agree within their uncertainties" when the chi-square test's p-value is at least this.
AGREEMENT_P = 0.05


@dataclass(frozen=True)
class PooledEstimate:
    """Replicate runs of one unit pooled into one estimate of a term.

    Attributes
    ----------
    value : float
        Inverse-variance weighted mean, sum(w_i x_i) / sum(w_i), w_i = 1/u_i^2.
    uncertainty : float
        Its standard uncertainty, 1 / sqrt(sum w_i).
    runs : int
        Runs pooled (those with a finite value and a positive uncertainty).
    between_run_std : float
        Sample standard deviation of the pooled runs' values (ddof 1; NaN for one run).
    chi2 : float
        sum w_i (x_i - value)^2: whether the runs agree within their stated
        uncertainties, chi-square with `dof` degrees of freedom if they do.
    dof : int
        runs - 1.
    p_value : float
        P(chi-square_dof >= chi2); NaN for one run.
    """

    value: float
    uncertainty: float
    runs: int
    between_run_std: float
    chi2: float
    dof: int
    p_value: float

    @property
    def consistent(self):
        """Whether the runs agree (p-value >= :data:`AGREEMENT_P`); None for one run."""
        return None if self.runs < 2 else bool(self.p_value >= AGREEMENT_P)


def pool_runs(values, uncertainties):
    """Pool replicate estimates of one term: inverse-variance weighted mean and chi-square test.

    Parameters
    ----------
    values, uncertainties : sequence of float
        Each run's estimate and its 1-sigma uncertainty (same unit). Runs with a
        missing or non-finite value, or without a positive finite uncertainty,
        are left out (they cannot be weighted).

    Returns
    -------
    PooledEstimate or None
        None when no run can be weighted.
    """
    x = np.asarray([np.nan if v is None else v for v in values], dtype=float)
    u = np.asarray([np.nan if v is None else v for v in uncertainties], dtype=float)
    keep = np.isfinite(x) & np.isfinite(u) & (u > 0)
    x, u = x[keep], u[keep]
    if x.size == 0:
        return None
    w = 1.0 / u**2
    mean = float(np.sum(w * x) / np.sum(w))
    unc = float(1.0 / np.sqrt(np.sum(w)))
    n = int(x.size)
    chi2 = float(np.sum(w * (x - mean) ** 2))
    dof = n - 1
    spread = float(np.std(x, ddof=1)) if n > 1 else math.nan
    p = float(special.chdtrc(dof, chi2)) if dof > 0 else math.nan  # P(chi-square_dof >= chi2)
    return PooledEstimate(mean, unc, n, spread, chi2, dof, p)


#: One-sided 95 % point of the normal distribution: a measured run's own upper limit is value + this x sigma.
_Z95 = 1.6448536269514722


@dataclass(frozen=True)
class PooledLimit:
    """Replicate runs of one unit of which some state only an upper limit: their pooled one-sided 95 % limit.

    Attributes
    ----------
    upper_limit : float
        The largest of the runs' one-sided 95 % upper limits (a measured run's
        is its value + 1.645 sigma): each run's limit holds with 95 %
        probability, so the largest holds with at least 95 %, whatever the
        runs' dependence. Runs that state only a limit carry no estimate to
        weight, so no tighter limit can be formed from fleet.csv's figures.
    runs : int
        Runs combined.
    limits : int
        Runs that state only an upper limit.
    measured : int
        Runs with a value and an uncertainty.
    conflicts : tuple of (int, int)
        (measured run, limit run) index pairs, in the order given, where the
        measured value lies more than 2 sigma above the other run's limit: the
        runs disagree.
    """

    upper_limit: float
    runs: int
    limits: int
    measured: int
    conflicts: tuple = ()

    @property
    def consistent(self):
        """Whether no measured run lies more than 2 sigma above another run's limit."""
        return not self.conflicts


def pool_limits(values, uncertainties, limits):
    """Combine replicate runs where some state only an upper limit: a pooled limit, never a value.

    A run that does not see a term (value 0 or missing, a one-sided 95 % upper
    limit instead) says the term is small; pooling only the others' values would
    drop that and bias the pooled value upwards (issue 23: K 252 +- 154 "pooled"
    from 1 of 3 runs). The runs are combined as limits instead (:class:`PooledLimit`).

    Parameters
    ----------
    values, uncertainties, limits : sequence of float or None
        Each run's value, 1-sigma uncertainty and upper limit (same unit). A run
        with a value > 0 and an uncertainty > 0 is measured (a limit beside them,
        a term not significant, is ignored: the value and sigma say more); one
        with a limit > 0 and no value > 0 states a limit; others are left out.

    Returns
    -------
    PooledLimit or None
        None when no run states a limit (pool them with :func:`pool_runs`) or
        no run can be used.
    """
    measured, limited = [], []
    for i, (v, u, ul) in enumerate(zip(values, uncertainties, limits)):
        v, u, ul = (_finite(x) for x in (v, u, ul))
        if v is not None and v > 0 and u is not None and u > 0:
            measured.append((i, v, u))
        elif ul is not None and ul > 0 and not (v is not None and v > 0):
            limited.append((i, ul))
    if not limited:
        return None
    own = [v + _Z95 * u for _, v, u in measured] + [ul for _, ul in limited]
    conflicts = tuple((i, j) for i, v, u in measured for j, ul in limited if v - 2.0 * u > ul)
    return PooledLimit(float(max(own)), len(own), len(limited), len(measured), conflicts)


def _finite(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def pooled_rows(rows, groups):
    """One row per unit, sensor, axis and term from its runs' rows (units with two or more runs)."""
    members = {}
    for n, g in groups.items():
        if g is not None:
            members.setdefault(g, []).append(n)
    out = []
    for g, logs in members.items():
        runs = [r for r in rows if r["log"] in logs and r["status"] == "ok"]
        keys = {}
        for r in runs:
            keys.setdefault((r["sensor"], r["axis"], r["term"]), []).append(r)
        for (sensor, axis, term), rs in keys.items():
            base = {"log": g, "kind": "unit", "group": g, "path": "", "sensor": sensor, "axis": axis, "term": term,
                    "term_name": rs[0]["term_name"], "unit": rs[0]["unit"], "status": "ok",
                    "input_sha256": "", "runs": len(rs)}
            limit = pool_limits([r["value"] for r in rs], [r["uncertainty"] for r in rs],
                                [r.get("upper_limit") for r in rs])
            if limit is not None:
                out.append({**base, **_limit_row(limit, rs)})
                continue
            pooled = pool_runs([r["value"] for r in rs], [r["uncertainty"] for r in rs])
            if pooled is None:
                out.append({**base, "message": f"none of the {len(rs)} runs has a value with an uncertainty or an "
                                               "upper limit: not poolable"})
                continue
            left_out = len(rs) - pooled.runs
            message = f"pooled {pooled.runs} of {len(rs)} runs ({', '.join(sorted(r['log'] for r in rs))})"
            if left_out:
                message += f"; {left_out} without a value and uncertainty left out"
            if pooled.runs > 1:
                message += (f"; chi2 = {pooled.chi2:.3g} on {pooled.dof} dof, p = {pooled.p_value:.3g}: "
                            + ("the runs agree" if pooled.consistent else "the runs disagree")
                            + " within their stated uncertainties")
            out.append({**base, "value": pooled.value, "uncertainty": pooled.uncertainty, "message": message,
                        "runs": pooled.runs, "between_run_std": pooled.between_run_std, "chi2": pooled.chi2,
                        "dof": pooled.dof, "p_value": pooled.p_value})
    return out


def _limit_row(limit, rs):
    """The fleet.csv fields of a unit's pooled limit (:func:`pool_limits`), its message saying what was done."""
    names = sorted(r["log"] for r in rs)
    message = (f"upper limit pooled from {limit.runs} of {len(rs)} runs ({', '.join(names)}): {limit.limits} state "
               f"only an upper limit (the term not seen), so the runs are not poolable as a value; the pooled figure "
               "is the largest of the runs' one-sided 95 % upper limits (a measured run's: value + 1.645 sigma), "
               "itself a 95 % limit")
    if limit.runs < len(rs):
        message += f"; {len(rs) - limit.runs} without a value, uncertainty or limit left out"
    if limit.conflicts:
        pairs = ", ".join(f"{rs[i]['log']} above {rs[j]['log']}'s limit" for i, j in limit.conflicts)
        message += f"; the runs disagree (a measured value more than 2 sigma above another run's limit: {pairs})"
    return {"value": None, "uncertainty": None, "upper_limit": limit.upper_limit, "message": message,
            "runs": limit.runs}

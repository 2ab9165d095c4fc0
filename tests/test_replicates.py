"""Tests of gyrolab.fleet.replicates' pooling where runs state only upper limits (issue 23, item 6).

References: the limits' own definition (each run's one-sided 95 % limit holds with probability 0.95, so the
largest of them holds with at least 0.95 whatever the runs' dependence) checked by Monte Carlo on Gaussian
draws, and hand arithmetic on the rows. The pooling of measured runs (weighted mean, chi-square) is
tests/test_fleet.py's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gyrolab.fleet.replicates import pool_limits, pool_runs, pooled_rows

Z95 = 1.6448536269514722  # scipy.stats.norm.ppf(0.95)


def _row(log, value, unc, limit, term="K"):
    return {"log": log, "status": "ok", "sensor": "gyro", "axis": "x", "term": term,
            "term_name": "rate_random_walk", "unit": "deg/h/sqrt(h)", "value": value, "uncertainty": unc,
            "upper_limit": limit}


def test_one_measured_run_and_two_limits_pool_as_a_limit_not_as_the_one_value():
    # issue 23: K 252 +- 154 was "pooled" from 1 of 3 runs, the two limits dropped without a word
    rows = [_row("r1", 252.0, 154.0, None), _row("r2", 0.0, None, 180.0), _row("r3", 0.0, None, 210.0)]
    (unit,) = pooled_rows(rows, {"r1": "u", "r2": "u", "r3": "u"})
    assert unit["value"] is None and unit["uncertainty"] is None
    assert unit["upper_limit"] == pytest.approx(252.0 + Z95 * 154.0, rel=1e-12)  # the largest own limit
    assert unit["runs"] == 3 and "not poolable as a value" in unit["message"] and "2 state only" in unit["message"]
    assert "r1, r2, r3" in unit["message"]


def test_every_run_a_limit_gives_a_pooled_limit_not_nan():
    rows = [_row("a", 0.0, None, 40.0), _row("b", 0.0, None, 55.0), _row("c", None, None, 35.0)]
    (unit,) = pooled_rows(rows, {"a": "u", "b": "u", "c": "u"})
    assert unit["upper_limit"] == 55.0 and unit["value"] is None and unit["runs"] == 3
    assert not any(isinstance(v, float) and math.isnan(v) for v in unit.values())


def test_a_measured_value_far_above_another_runs_limit_is_a_disagreement():
    limit = pool_limits([500.0, 0.0], [50.0, None], [None, 100.0])
    assert limit.conflicts == ((0, 1),) and not limit.consistent
    (unit,) = pooled_rows([_row("a", 500.0, 50.0, None), _row("b", 0.0, None, 100.0)], {"a": "u", "b": "u"})
    assert "the runs disagree" in unit["message"] and "a above b's limit" in unit["message"]
    assert pool_limits([150.0, 0.0], [50.0, None], [None, 100.0]).consistent  # 1 sigma above: no conflict


def test_runs_without_limits_are_pooled_as_before_and_a_run_with_nothing_is_named():
    rows = [_row("a", 10.0, 1.0, None), _row("b", 12.0, 1.0, None)]
    (unit,) = pooled_rows(rows, {"a": "u", "b": "u"})
    expected = pool_runs([10.0, 12.0], [1.0, 1.0])
    assert unit["value"] == expected.value == 11.0 and unit["uncertainty"] == pytest.approx(1 / math.sqrt(2))
    assert pool_limits([10.0, 12.0], [1.0, 1.0], [None, None]) is None
    # a term present but not significant (a limit beside its value and sigma) is a measurement
    assert pool_limits([10.0, 12.0], [6.0, 1.0], [20.0, None]) is None
    (empty,) = pooled_rows([_row("a", None, None, None), _row("b", 0.0, None, None)], {"a": "u", "b": "u"})
    assert "not poolable" in empty["message"] and "value" not in empty


def test_the_pooled_limit_holds_at_least_95_percent_of_the_time():
    # Monte Carlo: three runs of one unit, each estimate Gaussian around the truth with its sigma, each run stating
    # a one-sided 95 % limit (estimate + 1.645 sigma, the estimate clipped at 0 as the fit's bound does) or, when
    # its estimate is below 2 sigma, only that limit; the pooled limit must lie above the truth in >= 95 % of
    # 4000 units (binomial sd 0.34 %: 94 % would be 3 sd low)
    rng = np.random.default_rng(23)
    truth, sigmas = 30.0, np.array([20.0, 40.0, 25.0])
    above = 0
    trials = 4000
    for _ in range(trials):
        est = truth + sigmas * rng.standard_normal(3)
        limits = np.maximum(est, 0.0) + Z95 * sigmas
        seen = est > 2.0 * sigmas
        values = [float(e) if s else 0.0 for e, s in zip(est, seen)]
        uncs = [float(u) if s else None for u, s in zip(sigmas, seen)]
        lims = [None if s else float(ul) for ul, s in zip(limits, seen)]
        pooled = pool_limits(values, uncs, lims)
        bound = pooled.upper_limit if pooled is not None else None
        if bound is None:  # every run measured: the weighted mean's own 95 % limit
            p = pool_runs(values, uncs)
            bound = p.value + Z95 * p.uncertainty
        above += bound > truth
    assert above / trials >= 0.94

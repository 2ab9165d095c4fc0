"""Tracking error and lag against a reference (the rate table's commanded rate)."""

from __future__ import annotations

import numpy as np
import pytest

from gyrolab import InputError
from gyrolab.evaluate import estimate_lag, q_tradeoff, tracking_error
from gyrolab.kalman import equivalent_lowpass, kalman_filter


def test_tracking_error_by_hand():
    ref = np.zeros(4)
    est = np.array([1.0, -1.0, 1.0, -1.0])
    e = tracking_error(est, ref, 0.1)
    assert (e.rmse, e.max_abs, e.mean, e.std) == (1.0, 1.0, 0.0, 1.0)
    assert e.lag is None  # not a filter output


def test_lag_of_a_shifted_ramp_is_recovered():
    dt = 0.1
    t = np.arange(2000) * dt
    ref = np.minimum(t, 100.0) * 0.6  # the paper's ramp, then flat
    delayed = np.interp(t - 1.37, t, ref)
    # the shift is resolved below the sample period (linear interpolation is exact on a ramp)
    assert estimate_lag(delayed, ref, dt) == pytest.approx(1.37, abs=1e-3)


def test_filter_lag_on_a_ramp_matches_the_closed_form():
    # a settled first-order filter lags a ramp by dt (1 - K) / K (gyrolab.kalman.equivalent_lowpass)
    dt, q, r = 0.1, 1e-4, 1e-3
    t = np.arange(4000) * dt
    ramp = 0.6 * t
    filtered = kalman_filter(ramp, q, r).estimate
    expected = equivalent_lowpass(q, r, dt).ramp_lag
    e = tracking_error(filtered, ramp, dt, filter_input=ramp)
    # the start-up transient is a small share of 400 s: 2 % covers it
    assert e.lag == pytest.approx(expected, rel=0.02)
    # the mean error on the ramp is slope x lag
    assert -e.mean == pytest.approx(0.6 * expected, rel=0.02)


def test_constant_reference_has_no_lag():
    ref = np.full(100, 60.0)
    rng = np.random.default_rng(0)
    noisy = ref + rng.normal(0, 0.03, ref.size)
    assert tracking_error(noisy, ref, 0.1, filter_input=noisy).lag is None


def test_q_tradeoff_lag_falls_as_q_rises():
    dt = 0.1
    t = np.arange(1000) * dt
    ref = 0.6 * t
    rng = np.random.default_rng(3)
    measured = ref + rng.normal(0, 0.03, t.size)
    rows = q_tradeoff(measured, ref, dt, 1e-3, [1e-6, 1e-4, 1e-2])
    lags = [row["lag"] for row in rows]
    gains = [row["gain"] for row in rows]
    assert lags[0] > lags[1] > lags[2]
    assert gains[0] < gains[1] < gains[2]


def test_mismatched_lengths_are_refused():
    with pytest.raises(InputError, match="estimate has 3 samples but reference has 2"):
        tracking_error([1.0, 2.0, 3.0], [1.0, 2.0], 0.1)


def test_lag_is_the_exact_minimum_of_the_cost_not_a_tolerance():
    # Reference: the cost evaluated directly on a dense grid of lags (1/1000 of a sample) around
    # the answer; the returned lag must cost no more than any of them (to rounding, 1e-12 relative).
    dt = 0.1
    t = np.arange(1500) * dt
    ref = np.minimum(t, 80.0) * 0.6 + 0.3 * np.sin(t / 7.0)
    noisy = np.interp(t - 2.345, t, ref) + np.random.default_rng(4).normal(0.0, 0.05, t.size)

    def cost(lag):
        keep = t - lag >= 0
        return float(np.mean((noisy[keep] - np.interp(t - lag, t, ref)[keep]) ** 2))

    lag = estimate_lag(noisy, ref, dt)
    assert abs(lag - 2.345) < 0.05
    dense = np.arange(lag - 3 * dt, lag + 3 * dt, dt / 1000)
    assert cost(lag) <= min(cost(g) for g in dense) * (1 + 1e-12)

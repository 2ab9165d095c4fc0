"""The drift model (eqs. 1-6) and the MPU-3050 constants."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gyrolab import InputError
from gyrolab.model import (
    MPU3050,
    apply_drift,
    compensate,
    counts_to_rate,
    drift_error,
    rate_to_counts,
    split_zero_offset,
)


def test_datasheet_constants():
    # the paper's section 1, from the MPU-3000/3050 datasheet
    assert MPU3050.sensitivity == 131.0
    assert MPU3050.temp_coefficient == 0.1 and MPU3050.reference_temperature == 25.0
    assert MPU3050.g_sensitivity == 0.1 and MPU3050.nonlinearity == 0.002
    with pytest.raises(dataclasses.FrozenInstanceError):
        MPU3050.sensitivity = 100.0


def test_counts_round_trip_and_saturation():
    counts = np.array([-32768, -131, 0, 1, 131, 32767], dtype=np.int16)
    rate = counts_to_rate(counts)
    assert rate[4] == 1.0 and rate[1] == -1.0
    np.testing.assert_array_equal(rate_to_counts(rate), counts)
    # beyond +-250 deg/s the register saturates, as the part does
    np.testing.assert_array_equal(rate_to_counts([300.0, -300.0]), [32767, -32768])
    # rounding to the nearest count: half a count below 1 LSB rounds to 1
    assert rate_to_counts(0.6 / 131) == 1 and rate_to_counts(0.4 / 131) == 0


def test_drift_model_eq5_by_hand():
    # N = A0 + (t - 25) * 0.1 + i + 0.1 * a, numbers worked by hand
    assert drift_error(bias=1.0, temperature=30.0, acceleration=2.0, random=0.05) == pytest.approx(
        1.0 + 0.5 + 0.05 + 0.2, abs=1e-15
    )
    # at 25 degC with no acceleration only the bias is left
    assert drift_error(bias=-3.0, temperature=25.0) == -3.0


def test_compensate_inverts_the_forward_model():
    rng = np.random.default_rng(1)
    true = np.linspace(0.0, 60.0, 500)
    temp = 25.0 + rng.uniform(-2, 2, true.size)
    acc = rng.uniform(-1, 1, true.size)
    measured = apply_drift(true, bias=0.7, temperature=temp, acceleration=acc)
    # exact up to rounding: the inverse subtracts the same three terms
    np.testing.assert_allclose(compensate(measured, 0.7, temp, acc), true, atol=1e-12)


def test_zero_offset_split_eq6():
    x = np.array([1.0, 2.0, 3.0, 6.0])
    split = split_zero_offset(x)
    assert split.constant == 3.0
    np.testing.assert_array_equal(split.random, [-2.0, -1.0, 0.0, 3.0])
    assert abs(split.random.mean()) < 1e-15


@pytest.mark.parametrize(
    "bad,match",
    [([], "0 samples"), ([1.0, np.nan, 2.0], "non-finite.*index 1"), ([[1.0, 2.0]], "one-dimensional")],
)
def test_zero_offset_rejects_bad_input(bad, match):
    with pytest.raises(InputError, match=match):
        split_zero_offset(bad)

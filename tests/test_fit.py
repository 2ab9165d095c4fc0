"""Tests of gyrolab.allan.fit_noise_terms, read_off_terms and the unit table."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd
import pytest

from gyrolab.allan import (
    UNITS,
    AllanResult,
    GyrolabWarning,
    NoiseFit,
    allan_deviation,
    convert_term,
    fit_noise_terms,
    read_off_terms,
)
from gyrolab.errors import GyrolabError, InputError

LN2 = math.log(2.0)


def synth(n, dt, N, B, K, rng):
    """White rate (ARW N), flicker rate with two-sided PSD B^2 / (2 pi f) (bias instability B) and random-walk rate (K).

    IEEE Std 952 writes two-sided PSDs: N^2, B^2/(2 pi f), K^2/(2 pi f)^2; the one-sided flicker level is
    h_-1 = B^2 / pi, whose Allan variance 2 ln2 h_-1 = (2 ln2 / pi) B^2 is eq. 14's A_0.
    """
    white = (N / math.sqrt(dt)) * rng.standard_normal(n)
    walk = np.cumsum(K * math.sqrt(dt) * rng.standard_normal(n))
    spec = np.fft.rfft(rng.standard_normal(n))
    f = np.fft.rfftfreq(n, dt)
    gain = np.zeros_like(f)
    gain[1:] = np.sqrt((B**2 / math.pi) / f[1:] / (2.0 * dt))
    return white + walk + np.fft.irfft(spec * gain, n)


def curve_result(tau, avar, edf=None, dt=0.01):
    """An AllanResult holding an exact curve (no noise), for fits that must be exact."""
    tau = np.asarray(tau, dtype=float)
    m = np.round(tau / dt).astype(np.int64)
    edf = np.full(tau.size, 50.0) if edf is None else np.asarray(edf, dtype=float)
    dev = np.sqrt(avar)
    return AllanResult(
        tau=tau, m=m, deviation=dev, ci_low=dev * 0.9, ci_high=dev * 1.1, edf=edf,
        alpha=np.zeros(tau.size, dtype=np.int64), alpha_source=("default",) * tau.size,
        n_terms=np.full(tau.size, 100), dt=dt, n_samples=10**6, overlapping=True, confidence=0.683,
    )


TRUTH = {"N": 0.005, "B": 0.002, "K": 3e-4}  # [deg/sqrt(s)], [deg/s], [deg/s/sqrt(s)]


# ---------------------------------------------------------------- seeded recovery


def test_seeded_recovery_of_n_b_k():
    rng = np.random.default_rng(2024)
    y = synth(2**18, 0.01, TRUTH["N"], TRUTH["B"], TRUTH["K"], rng)
    fit = fit_noise_terms(allan_deviation(y, 0.01), "nnls", terms=("N", "B", "K"))
    assert isinstance(fit, NoiseFit) and fit.method == "nnls"
    for s, true in TRUTH.items():
        term = fit.terms[s]
        assert term.defined and term.uncertainty is not None and term.uncertainty > 0
        # stated 1-sigma is optimistic by ~1.5x on an octave grid (see test_uncertainty_calibration):
        # 4 stated sigma is ~2.7 true sigma, a 0.7 % two-sided miss per term
        assert abs(term.value - true) < 4 * term.uncertainty, (s, term.value, term.uncertainty)
        # and the fit is informative at this record length (2621 s): K, seen over ~2 decades, is worst (~15 %)
        assert term.uncertainty < 0.3 * true, (s, term.uncertainty)
    assert fit.angle_random_walk == fit.terms["N"].value
    assert fit.bias_instability == fit.terms["B"].value
    assert fit.rate_random_walk == fit.terms["K"].value
    assert fit.quantization is None and fit.rate_ramp is None  # not in the model
    assert 0.1 < fit.chi2 / fit.dof < 3  # a correct model: chi2/dof near 1 (below: points are correlated)


def test_uncertainty_calibration():
    # the spread of (estimate - truth) / stated sigma over seeds; the docstring says 1-2.5x
    pulls = []
    for seed in range(10):
        rng = np.random.default_rng(100 + seed)
        y = synth(2**17, 0.01, TRUTH["N"], TRUTH["B"], TRUTH["K"] * 2, rng)
        fit = fit_noise_terms(allan_deviation(y, 0.01), "nnls", terms=("N", "B", "K"))
        for s, true in (("N", TRUTH["N"]), ("B", TRUTH["B"]), ("K", TRUTH["K"] * 2)):
            t = fit.terms[s]
            if t.uncertainty is not None:
                pulls.append((t.value - true) / t.uncertainty)
    pulls = np.array(pulls)
    assert pulls.size >= 27  # a term at the NNLS bound has no sigma; allow one per three terms at most
    rms = np.sqrt(np.mean(pulls**2))
    # honest but optimistic sigmas: rms pull 1.4-1.6 measured over 60 seeds; 0.7..3 fails if they are
    # wildly too small (rms >> 3, e.g. weights from the measured curve: B's rms was 9) or too large
    assert 0.7 < rms < 3.0, pulls
    assert abs(pulls.mean()) < 1.0, pulls  # no gross bias (mean of 30 pulls has sd ~0.3)


# ---------------------------------------------------------------- exact curves


A_TRUE = {-2: 3 * 0.02**2, -1: 0.01**2, 0: (2 * LN2 / math.pi) * 0.003**2, 1: (4e-4) ** 2 / 3, 2: (2e-6) ** 2 / 2}


@pytest.mark.parametrize("method", ["nnls", "ols"])
def test_exact_curve_recovers_coefficients(method):
    tau = 0.01 * 2.0 ** np.arange(20)
    avar = sum(a * tau**p for p, a in A_TRUE.items())
    edf = 1e6 / 2.0 ** np.arange(20)  # realistic: many dof at short tau
    fit = fit_noise_terms(curve_result(tau, avar, edf), method)
    for p, a in A_TRUE.items():
        # noise-free data: the least-squares solution is the truth up to conditioning * eps (~1e-12 seen)
        assert fit.coefficients[p] == pytest.approx(a, rel=1e-10), p
    assert fit.terms["Q"].value == pytest.approx(0.02, rel=1e-10)
    assert fit.terms["N"].value == pytest.approx(0.01, rel=1e-10)
    assert fit.terms["B"].value == pytest.approx(0.003, rel=1e-10)
    assert fit.terms["K"].value == pytest.approx(4e-4, rel=1e-10)
    assert fit.terms["R"].value == pytest.approx(2e-6, rel=1e-10)
    np.testing.assert_allclose(fit.predict(tau), np.sqrt(avar), rtol=1e-10)
    np.testing.assert_allclose(fit.predict_variance(tau), avar, rtol=1e-10)
    per_term = fit.predict_terms(tau)
    np.testing.assert_allclose(sum(v**2 for v in per_term.values()), avar, rtol=1e-10)


def test_tau_range_and_terms_restrict_the_fit():
    tau = 0.01 * 2.0 ** np.arange(20)
    avar = A_TRUE[-1] / tau + A_TRUE[1] * tau
    fit = fit_noise_terms(curve_result(tau, avar), terms=("K", "N"), tau_range=(0.1, 100.0))
    assert list(fit.terms) == ["N", "K"]  # canonical order
    assert fit.tau.min() >= 0.1 and fit.tau.max() <= 100.0 and fit.tau.size == 10
    assert fit.terms["N"].value == pytest.approx(0.01, rel=1e-10)  # exact curve: exact fit
    assert fit.terms["K"].value == pytest.approx(4e-4, rel=1e-10)
    assert fit.bias_instability is None


# ---------------------------------------------------------------- negative coefficients


def bump_curve():
    tau = 0.01 * 2.0 ** np.arange(20)
    avar = A_TRUE[-1] / tau + A_TRUE[1] * tau
    bump = 1e-5 * np.exp(-0.5 * (np.log(tau / 1000.0) / 0.5) ** 2)  # a hump near 1000 s (e.g. a thermal cycle)
    return tau, avar + bump


def test_ols_can_go_negative_and_says_so():
    tau, avar = bump_curve()
    fit = fit_noise_terms(curve_result(tau, avar), "ols")
    negative = [t for t in fit.terms.values() if t.coefficient < 0]
    assert negative, {s: t.coefficient for s, t in fit.terms.items()}
    for t in negative:
        assert not t.defined and t.value is None and t.uncertainty is None
        assert f"A_{t.power}" in t.note and "< 0" in t.note
    frame = fit.to_frame()
    bad = frame[~frame.defined]
    assert len(bad) == 3 * len(negative)  # base, datasheet, si rows
    assert bad.value.isna().all() and (bad.note != "").all()
    assert str(frame.value.dtype) == "Float64"  # missing is pd.NA, not a silent NaN
    # the per-term curves leave the undefined terms out
    assert set(fit.predict_terms(tau)) == {s for s, t in fit.terms.items() if t.coefficient >= 0}


def test_nnls_fit_is_never_negative():
    tau, avar = bump_curve()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GyrolabWarning)  # the bump is outside the model: poor-fit warning
        fit = fit_noise_terms(curve_result(tau, avar), "nnls")
    assert all(t.coefficient >= 0 and t.defined for t in fit.terms.values())
    at_bound = [t for t in fit.terms.values() if t.coefficient == 0]
    for t in at_bound:
        assert t.value == 0.0 and t.uncertainty is None and "bound" in t.note
    assert np.all(fit.predict(tau) > 0)


def test_poor_fit_warns():
    tau, avar = bump_curve()
    with pytest.warns(GyrolabWarning, match=r"fits the Allan curve poorly \(chi2/dof = .* restrict tau_range"):
        fit_noise_terms(curve_result(tau, avar, np.full(tau.size, 1e5)), "nnls", terms=("N", "K"))


def test_predict_warns_where_ols_variance_is_negative():
    tau, avar = bump_curve()
    fit = fit_noise_terms(curve_result(tau, avar), "ols")
    assert fit.coefficients[2] < 0  # the hump drags the ramp term negative, so sigma^2 < 0 far out
    with pytest.warns(GyrolabWarning, match="negative at 1 taus .* deviation set to NaN"):
        dev = fit.predict(np.array([1.0, 1e7]))
    assert dev[0] > 0 and np.isnan(dev[1])
    assert fit.predict_variance(1e7) < 0  # the variance itself is reported as it is


# ---------------------------------------------------------------- units


def test_unit_conversions_against_hand_numbers():
    # hand numbers: sqrt(3600) = 60, 3600, 3600^1.5 = 216000, 3600^2 = 12 960 000
    assert convert_term("N", 0.01) == pytest.approx((0.6, "deg/sqrt(h)"))
    assert convert_term("B", 0.001) == pytest.approx((3.6, "deg/h"))
    assert convert_term("K", 1e-4) == pytest.approx((21.6, "deg/h/sqrt(h)"))
    assert convert_term("Q", 1e-3) == pytest.approx((3.6, "arcsec"))
    assert convert_term("R", 1e-6) == pytest.approx((12.96, "deg/h^2"))
    assert convert_term("N", 0.01, "si") == pytest.approx((0.01 * math.pi / 180, "rad/s/sqrt(Hz)"))
    assert convert_term("K", 1e-4, "base") == (1e-4, "deg/s/sqrt(s)")
    # a record in rad/s: 0.001 rad/s -> 0.001 * 180/pi * 3600 deg/h
    v, unit = convert_term("B", 0.001, "datasheet", rate_unit="rad/s")
    assert v == pytest.approx(0.001 * 180 / math.pi * 3600) and unit == "deg/h"
    assert convert_term("B", 0.001, "si", rate_unit="rad/s") == pytest.approx((0.001, "rad/s"))
    assert convert_term("N", 0.01, "base", rate_unit="rad/s") == (0.01, "rad/sqrt(s)")
    assert set(UNITS) == {"Q", "N", "B", "K", "R"}


def test_fit_frame_uses_the_unit_table():
    tau = 0.01 * 2.0 ** np.arange(20)
    avar = 0.01**2 / tau + (2 * LN2 / math.pi) * 0.001**2 + (1e-4) ** 2 * tau / 3
    fit = fit_noise_terms(curve_result(tau, avar), terms=("N", "B", "K"))
    frame = fit.to_frame()
    assert list(frame.columns) == ["term", "symbol", "system", "value", "uncertainty", "unit", "defined", "note",
                                   "upper_limit"]
    sheet = frame[frame.system == "datasheet"].set_index("symbol")
    assert sheet.loc["N", "value"] == pytest.approx(0.6, rel=1e-9)
    assert sheet.loc["B", "value"] == pytest.approx(3.6, rel=1e-9)
    assert sheet.loc["K", "value"] == pytest.approx(21.6, rel=1e-9)
    assert sheet.loc["K", "unit"] == "deg/h/sqrt(h)"
    assert sheet.loc["N", "term"] == "angle_random_walk"
    value, unc, unit = fit.terms["N"].in_units("si")
    assert value == pytest.approx(0.01 * math.pi / 180, rel=1e-9) and unit == "rad/s/sqrt(Hz)"
    assert isinstance(frame, pd.DataFrame) and len(frame) == 9


# ---------------------------------------------------------------- slope read-offs


def test_read_off_on_white_noise_gives_n_within_ci():
    sigma, dt = 0.05, 0.01
    rng = np.random.default_rng(77)
    res = allan_deviation(sigma * rng.standard_normal(100_000), dt, confidence=0.99)
    ro = read_off_terms(res)
    k1 = int(np.flatnonzero(np.isclose(res.tau, 1.28))[0])  # the octave point nearest 1 s
    # truth N = sigma sqrt(dt); the 99 % CI at tau = 1.28 s, carried to tau = 1 s along the -1/2 line
    # (99 %: a single 1-sigma interval would miss the truth one time in three)
    lo, hi = res.ci_low[k1] * math.sqrt(1.28), res.ci_high[k1] * math.sqrt(1.28)
    assert lo <= sigma * math.sqrt(dt) <= hi
    assert lo <= ro["N"].value <= hi
    # the read-off pools the short taus (edf-weighted), so it is much closer than that: 1 %
    assert ro["N"].value == pytest.approx(sigma * math.sqrt(dt), rel=0.01)
    assert ro["N"].reason is None and ro["N"].taus.size >= 5 and ro["N"].taus[0] == dt


def test_read_off_on_exact_curve():
    tau = 0.01 * 2.0 ** np.arange(26)
    N, B, K = 0.001, 0.001, 1e-5  # [deg/sqrt(s)], [deg/s], [deg/s/sqrt(s)]: -1/2 to 2 s, flat, +1/2 past 1e5 s
    avar = N**2 / tau + (2 * LN2 / math.pi) * B**2 + K**2 * tau / 3
    ro = read_off_terms(curve_result(tau, avar))
    # points with slope within 0.1 of -1/2 (+1/2) still carry some of the flat term: 2.2 % (4.4 %) seen
    assert ro["N"].value == pytest.approx(N, rel=0.05)
    assert ro["K"].value == pytest.approx(K, rel=0.05)
    assert ro["N"].value > N and ro["K"].value > K  # leakage only ever adds
    # on an exact curve min / 0.664 over the flat part lies above B (white and RRW add at the minimum);
    # on a noisy one it can fall below (a read-off, not a bound)
    assert B <= ro["B"].value <= 1.5 * B


def test_read_off_says_when_a_region_is_absent():
    tau = 0.01 * 2.0 ** np.arange(12)
    ro = read_off_terms(curve_result(tau, 0.01**2 / tau))  # pure white: only the -1/2 slope
    assert ro["N"].value == pytest.approx(0.01, rel=1e-12)
    for s in ("B", "K"):
        assert ro[s].value is None and ro[s].taus.size == 0
        assert "no" in ro[s].reason


# ---------------------------------------------------------------- errors


def test_fit_rejects_bad_input():
    tau = 0.01 * 2.0 ** np.arange(6)
    res = curve_result(tau, 1e-4 / tau)
    with pytest.raises(GyrolabError, match="unknown fit method 'lsq'"):
        fit_noise_terms(res, "lsq")
    with pytest.raises(GyrolabError, match="unknown noise term 'X'"):
        fit_noise_terms(res, terms=("N", "X"))
    with pytest.raises(GyrolabError, match="terms is empty"):
        fit_noise_terms(res, terms=())
    with pytest.raises(GyrolabError, match="always fits N"):
        fit_noise_terms(res, terms=("B", "K"))  # gmm: the white level is in every model
    with pytest.raises(InputError, match=r"2 Allan points in tau_range=\(0.1, 0.4\) for 3 terms"):
        fit_noise_terms(res, "nnls", terms=("N", "B", "K"), tau_range=(0.1, 0.4))  # tau = 0.16, 0.32 s
    with pytest.raises(InputError, match=r"only 2 Allan points about an octave apart .*need 4"):
        fit_noise_terms(res, terms=("N", "B", "K"), tau_range=(0.1, 0.4))
    with pytest.raises(GyrolabError, match="tau_range must be a pair"):
        fit_noise_terms(res, tau_range=5.0)
    with pytest.raises(GyrolabError, match="result must be an AllanResult"):
        fit_noise_terms({"tau": tau})
    with pytest.raises(GyrolabError, match="unknown rate_unit"):
        fit_noise_terms(res, rate_unit="rpm")
    with pytest.raises(InputError, match="Allan variance is 0"):
        fit_noise_terms(curve_result(tau, np.zeros(6)), "nnls", terms=("N",))
    with pytest.raises(InputError, match="Allan variance must be positive and finite"):
        fit_noise_terms(curve_result(tau, np.zeros(6)), terms=("N",))
    with pytest.raises(GyrolabError, match="unknown unit system"):
        convert_term("N", 1.0, "imperial")
    with pytest.raises(GyrolabError, match="result must be an AllanResult"):
        read_off_terms(np.ones(4))

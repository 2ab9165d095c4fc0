"""gyrolab.paper: the notebooks' pipeline steps, on seeded simulated logs whose truth is known.

The logs are written in the project's raw-log format into a temporary folder (never data/raw).
Expected values come from the simulation's parameters, from the files' own columns parsed here
with pandas, or from closed forms; tolerances are stated where the noise sets them.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from gyrolab import allan, evaluate, paper, paths
from gyrolab.errors import GyrolabError, InputError
from gyrolab.io import ImuLog, read_imu_log
from gyrolab.simulate import GyroNoise

DT = 0.1  # [s]
BIAS = np.array([-3.34, 1.09, -0.5])  # A0 per axis [deg/s]
ARW = 0.6  # N [deg/sqrt(h)] -> 0.6 / 60 = 0.01 deg/s/sqrt(Hz)
N_BASE = ARW / 60.0  # [deg/s/sqrt(Hz)]
SIGMA = N_BASE / math.sqrt(DT)  # white rate noise per sample [deg/s]
RAMP_S, HOLD_S, TOP_DPS = 50.0, 50.0, 20.0  # the rate table: 0 -> 20 deg/s in 50 s, then 50 s at 20 deg/s
T_START, T_END = 25.0, 30.0  # the die warms linearly during the table run [degC]


@pytest.fixture(scope="module")
def logs(tmp_path_factory, write_simulated_log):
    folder = tmp_path_factory.mktemp("paper_logs")
    white = GyroNoise.from_datasheet(angle_random_walk=ARW)
    n, long_n = 1000, 36_000
    level = {"bias": BIAS, "acceleration": [0.0, 0.0, 1.0]}  # at rest, z up
    static = write_simulated_log(folder, "static", np.zeros((n, 3)), DT, temperature=np.full(n, 25.0),
                                 noise=white, seed=11, **level)
    # 1 h with bias instability, so that the fit finds N and B (qr_from_fit needs B or K for Q)
    noise = write_simulated_log(folder, "noise", np.zeros((long_n, 3)), DT, temperature=np.full(long_n, 25.0),
                                noise=GyroNoise.from_datasheet(angle_random_walk=ARW, bias_instability=20.0), seed=12, **level)
    t = np.arange(n) * DT
    commanded = np.where(t < RAMP_S, TOP_DPS * t / RAMP_S, TOP_DPS)
    true = np.zeros((n, 3))
    true[:, 0] = commanded
    warming = T_START + (T_END - T_START) * t / t[-1]
    table = write_simulated_log(folder, "table", true, DT, bias=BIAS, temperature=warming,
                                acceleration=[1.0, 0.0, 0.0], noise=white, seed=13, commanded=commanded)
    return {"static": static, "noise": noise, "table": table}


# ---------------------------------------------------------------- load_log


def test_load_log_resolves_project_relative_paths():
    log = paper.load_log("data/raw/static_short.csv")
    assert isinstance(log, ImuLog) and log.path == paths.RAW_DIR / "static_short.csv"
    np.testing.assert_array_equal(log.rate("x"), read_imu_log(paths.RAW_DIR / "static_short.csv").rate("x"))
    assert log.temperature is not None and log.reference is None  # a static raw log: no commanded rate


def test_load_log_passes_options_for_other_formats(tmp_path):
    rates = np.arange(20, dtype=float)
    (tmp_path / "plain.csv").write_text("gx\n" + "\n".join(f"{v:g}" for v in rates) + "\n")
    log = paper.load_log(tmp_path / "plain.csv", units="deg/s", sample_rate=50.0)
    np.testing.assert_array_equal(log.rate("x"), rates)  # the first gyro column is "x"
    assert log.dt == 1 / 50.0 and log.time[-1] == pytest.approx(19 / 50.0, rel=1e-15)
    with pytest.raises(GyrolabError, match="unit of the gyro columns"):
        paper.load_log(tmp_path / "plain.csv", sample_rate=50.0)  # no unit: never guessed


# ----------------------------------------------------------- filter_tuning


def test_filter_tuning_reports_r_as_n_squared_over_dt(logs):
    tuning = paper.filter_tuning(logs["noise"])
    assert tuning.dt == DT  # the raw log's period exactly
    assert (tuning.log, tuning.axis) == (str(logs["noise"]), "x")
    n = tuning.terms["N"]
    assert tuning.r == pytest.approx(n ** 2 / tuning.dt, rel=1e-12)  # R = N^2/dt
    # The fit recovers the simulated N: on 36,000 samples its scatter is a few 0.1 %; quantisation
    # (1/131 deg/s) adds (1/131)^2/12 = 4.9e-6 (deg/s)^2 to sigma^2 = 1e-3, i.e. +0.24 % on N. 5 % is generous.
    assert n == pytest.approx(N_BASE, rel=0.05)
    assert tuning.q > 0 and "noise" in tuning.source
    over = paper.filter_tuning(logs["noise"], q=1e-5)
    assert over.q == 1e-5 and over.r == tuning.r and "overridden: Q = 1e-05" in over.source


# ----------------------------------------------------------- rate_table_run


def _columns(path):
    """The file's columns in physical units, computed here from the datasheet constants."""
    c = pd.read_csv(path)
    return {
        "rate": c["gx"].to_numpy() / 131.0,  # [deg/s]
        "temperature": 35.0 + (c["temp"].to_numpy() + 13200.0) / 280.0,  # MPU-3050 register map [degC]
        "a_x": c["ax"].to_numpy() / 256.0,  # ADXL345 full resolution [g]
    }


@pytest.mark.parametrize("phase, size", [("ramp", int(RAMP_S / DT)), ("constant", int(HOLD_S / DT))])
def test_rate_table_run_compensates_with_eq5_and_recovers_the_truth(logs, phase, size):
    q_table = (TOP_DPS / RAMP_S * DT) ** 2  # (table acceleration x dt)^2 [(deg/s)^2]
    tuning = paper.filter_tuning(logs["noise"])
    run = paper.rate_table_run(logs["table"], logs["static"], q_static=tuning.q, r=tuning.r,
                               phase=phase, q_table=q_table)
    static = _columns(logs["static"])
    table = _columns(logs["table"])
    sel = slice(0, size) if phase == "ramp" else slice(size, None)

    # J is the static log's mean (eq. 6), and that mean is A0 within 5 standard errors of 1000 samples
    assert run["bias"] == pytest.approx(np.mean(static["rate"]), rel=1e-12)
    assert run["bias"] == pytest.approx(BIAS[0], abs=5 * SIGMA / math.sqrt(1000))
    assert run["time"].size == size and run["reference"].size == size
    if phase == "ramp":
        np.testing.assert_allclose(run["reference"], TOP_DPS * np.arange(size) * DT / RAMP_S, atol=5e-7)  # 6 decimals
    else:
        np.testing.assert_array_equal(run["reference"], TOP_DPS)

    # eq. 5 by hand: rate - A0 - (t - 25) x 0.1 - 0.1 x a, with the MPU-3050's coefficients
    by_hand = table["rate"][sel] - run["bias"] - 0.1 * (table["temperature"][sel] - 25.0) - 0.1 * table["a_x"][sel]
    np.testing.assert_allclose(run["series"]["compensated (eq. 5)"], by_hand, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(run["series"]["raw"], table["rate"][sel])

    # what is left after compensation is the white noise: RMSE = sigma within 15 %
    # (500 samples: the RMSE's relative scatter is 1/sqrt(2 x 500) = 3.2 %; J's error and the counts add < 1 %)
    assert run["errors"]["compensated (eq. 5)"].rmse == pytest.approx(SIGMA, rel=0.15)
    # the raw rate's mean error is the drift eq. 5 predicts: A0 + 0.1 mean(t - 25) + 0.1 x 1 g
    drift = BIAS[0] + 0.1 * np.mean(table["temperature"][sel] - 25.0) + 0.1 * 1.0
    assert run["errors"]["raw"].mean == pytest.approx(drift, abs=0.01)

    assert (run["r"], run["q_static"], run["q_table"]) == (tuning.r, tuning.q, q_table)
    # the offline smoother beats the causal filter with the same Q (it also uses later samples)
    assert run["errors"]["+ RTS smoother, table Q"].rmse < run["errors"]["+ Kalman, table Q"].rmse
    assert (run["errors"]["+ Kalman, table Q"].lag is None) == (phase == "constant")  # no lag without a ramp


def test_rate_table_run_refuses_a_log_without_reference(logs):
    with pytest.raises(InputError, match="no commanded-rate reference"):
        paper.rate_table_run(logs["static"], logs["static"], q_static=1e-7, r=1e-3, phase="ramp", q_table=1e-3)
    with pytest.raises(GyrolabError, match="phase"):
        paper.rate_table_run(logs["table"], logs["static"], q_static=1e-7, r=1e-3, phase="hold", q_table=1e-3)


# ------------------------------------------------------------------ tables


def _fit(seed, terms, n=20_000):
    rng = np.random.default_rng(seed)
    rate = N_BASE / math.sqrt(DT) * rng.standard_normal(n) + np.cumsum(1e-4 * rng.standard_normal(n))
    return paper.identify_noise(rate, DT, terms=terms)[1]


def test_noise_table_in_datasheet_units_with_gaps_for_unfitted_terms():
    fits = {"all": _fit(1, ("N", "B", "K")), "no B": _fit(2, ("N", "K"))}
    table = paper.noise_table(fits)
    limited = any(t.upper_limit is not None and not t.value for t in fits["all"].terms.values())
    assert table["columns"] == ["term", "unit", "all", "1σ"] + ["95 % upper limit"] * limited + ["no B", "1σ"]
    width = 3 if limited else 2  # "all"'s columns
    rows = {row[0]: row for row in table["rows"]}
    assert list(rows) == ["angle_random_walk (N)", "bias_instability (B)", "rate_random_walk (K)"]
    # IEEE Std 952 datasheet units: 1 deg/s/sqrt(Hz) = 60 deg/sqrt(h), 1 deg/s = 3600 deg/h,
    # 1 deg/s/sqrt(s) = 3600^1.5 deg/h/sqrt(h)
    for symbol, unit, factor in (("N", "deg/sqrt(h)", 60.0), ("B", "deg/h", 3600.0), ("K", "deg/h/sqrt(h)", 3600.0**1.5)):
        row = next(r for r in table["rows"] if r[0].endswith(f"({symbol})"))
        assert row[1] == unit
        term = fits["all"].terms[symbol]
        if term.upper_limit is not None and not term.value:  # not seen (gmm): the limit in its own column
            assert row[2:5] == ["not seen", None, pytest.approx(term.upper_limit * factor, rel=1e-12)]
            continue
        assert row[2] == pytest.approx(term.value * factor, rel=1e-12)
        assert row[3] == (None if term.uncertainty is None else pytest.approx(term.uncertainty * factor, rel=1e-12))
        if limited:
            assert row[4] is None
    assert rows["bias_instability (B)"][2 + width:] == [None, None]  # not fitted in "no B"
    assert rows["angle_random_walk (N)"][2 + width] == pytest.approx(fits["no B"].terms["N"].value * 60.0, rel=1e-12)


def test_error_table_rows_are_the_tracking_errors_in_column_order():
    reference = np.linspace(0.0, 1.0, 8)
    estimate = reference + np.array([1.0, -1.0] * 4)  # error +-1: RMSE 1, max 1, mean 0, std 1
    e = evaluate.tracking_error(estimate, reference, DT)
    table = paper.error_table({"test": e})
    assert table["columns"] == ["series", "RMSE [deg/s]", "max |error| [deg/s]", "mean error [deg/s]",
                                "std [deg/s]", "lag [s]"]
    assert table["rows"] == [["test", pytest.approx(1.0), pytest.approx(1.0), pytest.approx(0.0, abs=1e-15),
                              pytest.approx(1.0), None]]


def test_tradeoff_table_maps_each_field_to_its_column():
    row = {"q": 1.0, "gain": 2.0, "rmse": 3.0, "std": 4.0, "lag": 5.0, "max_abs": 6.0}
    table = paper.tradeoff_table([row])
    assert table["columns"] == ["Q [(deg/s)^2]", "steady gain", "RMSE [deg/s]", "std [deg/s]", "lag [s]",
                                "max |error| [deg/s]"]
    assert table["rows"] == [[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]]


def test_readoff_values_quote_datasheet_units_or_the_reason():
    rng = np.random.default_rng(3)
    result = allan.allan_deviation(SIGMA * rng.standard_normal(20_000), DT, taus="log")
    readoff = allan.read_off_terms(result)
    values = paper.readoff_values(readoff)
    assert values["slope read-off N [deg/sqrt(h)]"] == pytest.approx(readoff["N"].value * 60.0, rel=1e-12)
    assert values["slope read-off N [deg/sqrt(h)]"] == pytest.approx(ARW, rel=0.1)  # white noise: N read at tau = 1 s
    missing = [s for s, item in readoff.items() if item.value is None]
    assert missing  # white noise has no K slope
    for symbol in missing:
        assert values[f"slope read-off {symbol}"] == f"none ({readoff[symbol].reason})"


@pytest.mark.parametrize("seconds, text", [(100.0, "100 s"), (450.0, "7.5 min"), (10_800.0, "3 h")])
def test_duration_text(seconds, text):
    assert paper.duration_text(seconds) == text


def test_a_tuning_names_a_term_not_seen_by_its_upper_limit_as_characterize_does():
    # _fit's record of seed 1: B is not seen (value 0, a one-sided 95 % upper limit), so the sentence says
    # "B < X deg/h", the command line's wording, never "B = 0 deg/h"
    rng = np.random.default_rng(1)
    rate = N_BASE / math.sqrt(DT) * rng.standard_normal(20_000) + np.cumsum(1e-4 * rng.standard_normal(20_000))
    result, fit = paper.identify_noise(rate, DT, terms=("N", "B", "K"))
    b = fit.terms["B"]
    assert not b.value and b.upper_limit is not None
    tuned = paper.tuning_from_fit(result, fit, log="sim.csv", axis="x")
    limit = b.upper_limit * 3600.0  # deg/s -> deg/h
    assert f"B < {limit:.3g} deg/h (not seen: one-sided 95 % upper limit)" in tuned.source
    assert "B = 0" not in tuned.source
    assert f"N = {fit.angle_random_walk * 60.0:.3g} deg/sqrt(h)" in tuned.source  # 1 deg/s/sqrt(Hz) = 60 deg/sqrt(h)

"""Tests of gyrolab.kalibr: Kalibr's imu.yaml from noise terms.

Oracles: Kalibr's documented IMU noise model (Kalibr wiki, "IMU Noise Model"):
a white noise of continuous-time density sigma [unit/sqrt(Hz)] is, sampled at
rate 1/dt, a per-sample standard deviation ``sigma_d = sigma / sqrt(dt)``; a
bias random walk of strength sigma_b [unit/s/sqrt(Hz)] steps by
``sigma_bd = sigma_b * sqrt(dt)`` per sample. Records are drawn here with
numpy from those discrete definitions (not with gyrolab.simulate), and the
YAML is read back with PyYAML.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from gyrolab import GyrolabError
from gyrolab.allan import allan_deviation, fit_noise_terms
from gyrolab.kalibr import (
    KALIBR_KEYS,
    arw_short_tau_readoff,
    axis_values,
    kalibr_values,
    kalibr_yaml_text,
    missing_keys,
    rrw_long_tau_readoff,
    write_kalibr_yaml,
)
from gyrolab.units import convert_term

DT = 0.005  # 200 Hz


def _fit_si(rate_rad, terms, tau_range=None):
    """N or K of a rate record in rad/s, in Kalibr's units, with its 1-sigma uncertainty.

    NNLS, which fits a single term alone (the GMM always fits N): these tests are about Kalibr's units.
    """
    fit = fit_noise_terms(allan_deviation(rate_rad, DT, taus="log", per_decade=8), "nnls", terms=terms,
                          tau_range=tau_range, rate_unit="rad/s")
    sym = terms[0]
    value, unc, unit = fit.terms[sym].in_units("si")
    return value, unc, unit


def test_noise_density_follows_kalibrs_definition():
    # white rate noise of per-sample sigma_d = 0.02 rad/s at 200 Hz: Kalibr's
    # gyroscope_noise_density is sigma_d * sqrt(dt) [rad/s/sqrt(Hz)]
    sigma_d = 0.02
    rate = np.random.default_rng(11).normal(0.0, sigma_d, 400_000)
    value, unc, unit = _fit_si(rate, ("N",))
    assert unit == "rad/s/sqrt(Hz)" == KALIBR_KEYS["gyroscope_noise_density"]
    values = kalibr_values({"x": (value, 0.0)}, 1.0 / DT)
    # 5 stated sigmas: the fit's 1-sigma is optimistic by about 1.6x (correlated Allan points)
    assert abs(values["gyroscope_noise_density"] - sigma_d * math.sqrt(DT)) <= 5 * unc


def test_random_walk_follows_kalibrs_definition():
    # a bias random walk stepping by sigma_bd = 1e-4 rad/s per sample: Kalibr's
    # gyroscope_random_walk is sigma_bd / sqrt(dt) [rad/s^2/sqrt(Hz)] = [rad/(s s sqrt(Hz))]
    sigma_bd = 1e-4
    rate = np.cumsum(np.random.default_rng(12).normal(0.0, sigma_bd, 400_000))
    # Point samples of a random walk have the Allan variance K^2 tau/3 + K^2 dt/(6 m): the second
    # part, 1/(2 m^2) of the first, is the sampling's, not the walk's; from m = 20 on it is < 0.13 %.
    value, unc, unit = _fit_si(rate, ("K",), tau_range=(20 * DT, None))
    assert unit == "rad/s^1.5"  # = rad/s^2/sqrt(Hz): 1/sqrt(Hz) = sqrt(s)
    assert KALIBR_KEYS["gyroscope_random_walk"] == "rad/s^2/sqrt(Hz)"
    values = kalibr_values({"x": (0.0, value)}, 1.0 / DT)
    assert abs(values["gyroscope_random_walk"] - sigma_bd / math.sqrt(DT)) <= 5 * unc  # 5 sigma, as above


def test_gyro_values_are_the_base_terms_in_radians():
    # N = 0.01 deg/sqrt(s) (the MPU-3050's 0.01 (deg/s)/sqrt(Hz)) is 0.01 * pi/180 rad/s/sqrt(Hz)
    assert convert_term("N", 0.01, "si")[0] == pytest.approx(0.01 * math.pi / 180.0, rel=1e-15)
    assert convert_term("K", 2e-4, "si")[0] == pytest.approx(2e-4 * math.pi / 180.0, rel=1e-15)


def test_one_value_per_sensor_the_largest_axis():
    gyro = {"x": (1e-4, 2e-5), "y": (3e-4, 1e-5), "z": (2e-4, 4e-5)}
    accel = {"x": (2e-3, 1e-4), "y": (1e-3, 3e-4)}
    values = kalibr_values(gyro, 99.99999999995, accel=accel, rostopic="/imu")
    assert list(values) == ["accelerometer_noise_density", "accelerometer_random_walk",
                            "gyroscope_noise_density", "gyroscope_random_walk", "rostopic", "update_rate"]
    assert values["gyroscope_noise_density"] == 3e-4 and values["gyroscope_random_walk"] == 4e-5
    assert values["accelerometer_noise_density"] == 2e-3 and values["accelerometer_random_walk"] == 3e-4
    assert values["update_rate"] == 100.0  # float time stamps read as the rate they are
    assert values["rostopic"] == "/imu"
    without = kalibr_values(gyro, 200.0)
    assert "accelerometer_noise_density" not in without and without["rostopic"] == "/imu0"


def test_yaml_text_round_trips_with_units_and_comments(tmp_path):
    values = kalibr_values({"x": (1.7453292519943295e-4, 3.2e-6)}, 200.0,
                           accel={"x": (0.002, 1e-4)}, rostopic="/sensors/imu")
    text = kalibr_yaml_text(values, ["written by a test", "second line"])
    assert text.startswith("# written by a test\n# second line\n")
    assert yaml.safe_load(text) == values  # every value read back exactly
    for key, unit in KALIBR_KEYS.items():
        line = next(line for line in text.splitlines() if line.startswith(key + ":"))
        assert line.endswith(f"# [{unit}]") if unit else "#" not in line
    path = write_kalibr_yaml(tmp_path / "imu.yaml", values, ["written by a test", "second line"])
    assert path.read_text(encoding="utf-8") == text
    # in one step (gyrolab.outputs.atomic_file): a link at the name is replaced, the file it names untouched
    theirs = tmp_path / "theirs.yaml"
    theirs.write_text("a user's file\n")
    link = tmp_path / "linked.yaml"
    link.symlink_to(theirs)
    write_kalibr_yaml(link, values)
    assert not link.is_symlink() and yaml.safe_load(link.read_text()) == values
    assert theirs.read_text() == "a user's file\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["imu.yaml", "linked.yaml", "theirs.yaml"]  # no .tmp left


def test_rrw_long_tau_readoff():
    # Allan variance of a pure rate random walk is K^2 tau / 3 (IEEE Std 952 C.1.4): with that as the
    # upper confidence end the read-off is K itself; added noise raises sigma_hi, and the read-off is
    # taken at the tau where sqrt(3 sigma_hi^2 / tau) is least (a read-off: noisy points can fall below).
    k = 2e-4
    tau = np.array([1.0, 10.0, 100.0, 1000.0])
    pure = SimpleNamespace(tau=tau, ci_high=np.sqrt(k * k * tau / 3.0))
    assert rrw_long_tau_readoff(pure) == pytest.approx(k, rel=1e-15)
    white = 0.01 / np.sqrt(tau)  # N = 0.01 added in quadrature
    mixed = SimpleNamespace(tau=tau, ci_high=np.sqrt(k * k * tau / 3.0 + white**2))
    expected = min(math.sqrt(3.0 * (k * k * t / 3.0 + 1e-4 / t) / t) for t in tau)
    assert rrw_long_tau_readoff(mixed) == pytest.approx(expected, rel=1e-14) and expected > k


def test_bad_values_are_refused():
    with pytest.raises(GyrolabError, match="at least one axis"):
        kalibr_values({}, 100.0)
    with pytest.raises(GyrolabError, match="finite and >= 0, got nan"):
        kalibr_values({"x": (math.nan, 1e-5)}, 100.0)
    with pytest.raises(GyrolabError, match="finite and >= 0, got -1"):
        kalibr_values({"x": (1e-4, 1e-5)}, 100.0, accel={"x": (-1.0, 0.0)})


# ---------------------------------------------------------------------------
# issue 19 (the accelerometer keys), 23 (no 0, no limit as a measurement), 24 (names in the comments)


@pytest.mark.parametrize("name", ["a\nrostopic: /evil", "a\r\nb", "tab\there", "nel\x85ls\u2028ps\u2029",
                                  "bom\ufeffesc\x1b[31m", "del\x7f", "bell\x07: key"])
def test_a_control_character_in_a_comment_never_breaks_the_yaml(name):
    # a log's name goes into a comment line; YAML's line breaks are \n, \r and (YAML 1.1, PyYAML) NEL, LS, PS
    values = kalibr_values({"x": (1e-4, 1e-5)}, 100.0, accel={"x": (2e-3, 1e-4)})
    text = kalibr_yaml_text(values, [f"Log: {name}  sha256 0", "second"])
    assert yaml.safe_load(text) == values  # nothing added, nothing lost
    comments = [line for line in text.splitlines() if line.startswith("#")]
    assert len(comments) == 2 and comments[0].startswith("# Log: ")
    assert not any(ch in text for ch in "\r\x85\u2028\u2029\ufeff\x1b\x7f\x07")
    assert "\\n" in comments[0] or "\n" not in name  # the newline is shown, escaped


def test_a_gyro_only_log_names_the_keys_kalibr_requires_or_takes_given_values():
    without = kalibr_values({"x": (1e-4, 1e-5)}, 100.0)
    assert missing_keys(without) == ("accelerometer_noise_density", "accelerometer_random_walk")
    given = kalibr_values({"x": (1e-4, 1e-5)}, 100.0, accel_given=(2e-3, 3e-4))
    assert missing_keys(given) == ()
    assert given["accelerometer_noise_density"] == 2e-3 and given["accelerometer_random_walk"] == 3e-4
    # every required key a YAML float > 0, as Kalibr's ImuParameters reads them
    loaded = yaml.safe_load(kalibr_yaml_text(given))
    assert all(isinstance(loaded[k], float) and loaded[k] > 0 for k in KALIBR_KEYS if k not in ("rostopic",))
    for bad in ((0.0, 1e-4), (1e-3,), (math.inf, 1e-4), ("1e-3", 1e-4)):
        with pytest.raises(GyrolabError, match="two numbers > 0"):
            kalibr_values({"x": (1e-4, 1e-5)}, 100.0, accel_given=bad)
    with pytest.raises(GyrolabError, match="has an accelerometer"):
        kalibr_values({"x": (1e-4, 1e-5)}, 100.0, accel={"x": (1e-3, 1e-4)}, accel_given=(1e-3, 1e-4))


def _term(value, limit, unit="deg/s"):
    return SimpleNamespace(value=value, upper_limit=limit, rate_unit=unit)


def test_a_term_not_seen_is_written_as_its_limit_and_said_so_never_as_zero():
    curve = SimpleNamespace(tau=np.array([1.0, 10.0, 100.0]), ci_high=np.array([1e-2, 1e-3, 1e-3]))
    # N and K seen: the fit's values, no note
    seen = axis_values(SimpleNamespace(terms={"N": _term(2e-3, None), "K": _term(1e-5, None)}), curve, "gyro x")
    assert (seen.noise_density, seen.random_walk, seen.notes) == (2e-3, 1e-5, ())
    assert not seen.noise_density_is_upper_limit and not seen.random_walk_is_upper_limit
    # neither seen: each its upper limit, flagged as one, with a note per value naming the axis
    limits = axis_values(SimpleNamespace(terms={"N": _term(0.0, 4e-3), "K": _term(0.0, 2e-5)}), curve, "gyro y")
    assert (limits.noise_density, limits.random_walk) == (4e-3, 2e-5)
    assert limits.noise_density_is_upper_limit and limits.random_walk_is_upper_limit
    assert len(limits.notes) == 2 and all(n.startswith("gyro y: ") and "not a measured value" in n
                                          for n in limits.notes)
    # K seen but not significant: its value, and a note giving its limit
    weak = axis_values(SimpleNamespace(terms={"N": _term(2e-3, None), "K": _term(1e-5, 3e-5)}), curve)
    assert weak.random_walk == 1e-5 and "not significant" in weak.notes[0] and "3 x that value" in weak.notes[0]
    # no limit (nnls): the curve's read-offs, said to be read-offs; K's as rrw_long_tau_readoff computes it
    read = axis_values(SimpleNamespace(terms={"N": _term(2e-3, None), "K": _term(0.0, None)}), curve)
    assert read.random_walk == rrw_long_tau_readoff(curve) and "read-off" in read.random_walk_source
    # nothing positive anywhere: refused, not written as 0
    flat = SimpleNamespace(tau=np.array([1.0]), ci_high=np.array([0.0]))
    with pytest.raises(GyrolabError, match="no positive number"):
        axis_values(SimpleNamespace(terms={"N": _term(2e-3, None), "K": _term(0.0, None)}), flat)


def test_the_short_tau_readoff_of_n_is_n_on_a_white_curve():
    # white noise: sigma(tau) = N / sqrt(tau) exactly (IEEE Std 952 C.1.2), so sqrt(tau) sigma = N at every
    # tau; taus below 100 x the shortest are not used (a low-pass lowers them)
    tau = np.logspace(-2, 2, 20)
    white = SimpleNamespace(tau=tau, ci_high=3e-3 / np.sqrt(tau))
    assert arw_short_tau_readoff(white) == pytest.approx(3e-3, rel=1e-12)
    lowpassed = SimpleNamespace(tau=tau, ci_high=np.where(tau < 0.1, 1e-6, 3e-3 / np.sqrt(tau)))
    assert arw_short_tau_readoff(lowpassed) == pytest.approx(3e-3, rel=1e-12)


def test_a_short_white_log_gets_ks_upper_limit_from_the_gmm_fit_with_a_note():
    # 2^16 samples of white noise at 200 Hz (5.5 min): no random walk to see; the GMM gives K's one-sided 95 %
    # upper limit, which Kalibr gets (never 0) flagged as a limit, and N as measured within 5 % (its sigma ~1 %)
    sigma_d = 0.02
    rate = np.random.default_rng(31).normal(0.0, sigma_d, 2**16)
    result = allan_deviation(rate, DT, taus="log")
    fit = fit_noise_terms(result, "gmm", rate_unit="rad/s")
    k = axis_values(fit, result, "gyro z")
    assert fit.terms["K"].value == 0.0 and k.random_walk == fit.terms["K"].upper_limit > 0
    assert k.random_walk_is_upper_limit and not k.noise_density_is_upper_limit
    assert k.noise_density == pytest.approx(sigma_d * math.sqrt(DT), rel=0.05)
    assert any(n.startswith("gyro z: no random walk seen") for n in k.notes)

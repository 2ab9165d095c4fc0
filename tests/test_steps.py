"""gyrolab.steps: bias steps found, located and sized against the simulation's truth; none on step-free noise.

Every record is simulated (:mod:`gyrolab.simulate`, seeded) with a step of
known time and size (:func:`gyrolab.simulate.bias_step`), or none. The
step-free records cover the noises a step must not be confused with: white
noise, flicker (B), rate random walk (K) and Gauss-Markov bumps; a random walk
is not a step. The in-memory and block paths are compared on the same logs,
through :func:`gyrolab.characterize.characterize_path`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from gyrolab.characterize import OptionError, characterize, characterize_path
from gyrolab.io import read_imu_log
from gyrolab.simulate import GyroNoise, bias_step, simulate_noise, simulate_sensor
from gyrolab.steps import STEP_THRESHOLD, block_means, block_size, find_steps

SEED = 20261222
DT = 0.01  # [s]

#: Step-free noises (datasheet units: deg/sqrt(h), deg/h, deg/h/sqrt(h); Gauss-Markov sigma [deg/s], T_c [s]).
NULL_NOISES = {
    "white": (dict(angle_random_walk=1.0), ()),
    "N+B+K": (dict(angle_random_walk=1.0, bias_instability=10.0, rate_random_walk=20.0), ()),
    "random walk": (dict(angle_random_walk=0.1, rate_random_walk=200.0), ()),
    "Gauss-Markov": (dict(angle_random_walk=1.0), ((0.004, 20.0), (0.01, 300.0))),
}


def _record(kind, n, seed):
    noise, bumps = NULL_NOISES[kind]
    return simulate_sensor(n, DT, GyroNoise.from_datasheet(**noise), bumps=bumps, rng=seed)


def _find(x, sizes=None):
    blocks = [x] if sizes is None else (x[i:i + sizes] for i in range(0, x.size, sizes))
    return find_steps(blocks, x.size, lambda lo, hi: x[lo:hi])


@pytest.mark.parametrize("kind", list(NULL_NOISES))
def test_no_step_on_step_free_noise(kind):
    # 50 seeds per noise at 2^15 samples (1024 blocks of 32, as every record of 2^13 samples or more): no step.
    # The largest z measured over 200 seeds of 2^18 samples per noise was 4.9 (white), 4.9 (N+B+K), 5.6
    # (random walk), 5.0 (Gauss-Markov), against the threshold of 7 (docs/estimator.md).
    n = 1 << 15
    worst = 0.0
    for seed in range(50):
        x = _record(kind, n, SEED + seed)
        rep = find_steps([x], n, lambda lo, hi: x[lo:hi], threshold=0.0)  # threshold 0: the largest z found
        assert rep.searched
        worst = max(worst, max(s.significance for s in rep.steps))
    assert worst < STEP_THRESHOLD


def test_a_step_is_located_and_sized_against_the_truth():
    n = 1 << 18
    noise = GyroNoise.from_datasheet(angle_random_walk=1.0, bias_instability=10.0, rate_random_walk=20.0)
    sigma = noise.angle_random_walk / np.sqrt(DT)  # white sigma of one sample [deg/s]
    for seed, (at, size) in enumerate([(700.0, 100 * sigma), (1234.56, -0.5 * sigma), (2500.0, 0.2 * sigma)]):
        x = simulate_noise(n, DT, noise, SEED + seed) + bias_step(n, DT, at, size)
        rep = _find(x)
        assert rep.count == 1
        step = rep.steps[0]
        k = int(np.ceil(at / DT - 1e-9))  # the first sample after the step (bias_step's rule)
        assert abs(step.index - k) <= step.resolution  # within the two blocks searched
        if abs(size) > 10 * sigma:
            assert step.index == k  # a large step: to the sample (the change point of a 100-sigma jump)
        # the size within 4 of its stated sigmas (the noise's window spread; B and K add wander over the windows)
        assert abs(step.size - size) <= 4 * step.uncertainty
        assert step.significance > STEP_THRESHOLD


def test_detection_rate_grows_with_the_step():
    # white noise, steps in the middle 80 %: detected always from 100 sigma / sqrt(n) (the size whose K,
    # size / sqrt(T), is 100 times the white level's sigma / sqrt(T)), never at 20 (the measured curve:
    # docs/estimator.md)
    n = 1 << 16
    sigma = (1.0 / 60) / np.sqrt(DT)
    found = {}
    for rel in (20, 100):
        hits = 0
        for seed in range(20):
            rng = np.random.default_rng(SEED + seed)
            at = rng.uniform(0.1, 0.9) * n * DT
            x = simulate_noise(n, DT, GyroNoise(angle_random_walk=1.0 / 60), rng) + bias_step(
                n, DT, at, rel * sigma / np.sqrt(n))
            hits += _find(x).count == 1
        found[rel] = hits
    assert found == {20: 0, 100: 20}


def test_block_means_and_steps_are_the_same_floats_in_any_blocks():
    n = 100_003
    x = simulate_noise(n, DT, GyroNoise.from_datasheet(angle_random_walk=1.0), SEED) + bias_step(n, DT, 400.0, 0.5)
    b = block_size(n)
    spikes = [5, 50_000, 50_001, n - 1]
    ref = block_means([x], n, b, spikes)
    for size in (1, 7, 4_099, b, b + 1, 3 * b + 2):
        np.testing.assert_array_equal(block_means((x[i:i + size] for i in range(0, n, size)), n, b, spikes), ref)
    # whole blocks summed as rows of one array (the in-memory path) or alone: the same floats as np.sum of each
    y = x.copy()
    y[spikes] = 0.0
    edges = list(range(0, b * (n // b), b)) + [n]
    alone = [np.sum(y[lo:hi]) / (hi - lo - sum(lo <= s < hi for s in spikes)) for lo, hi in zip(edges[:-1], edges[1:])]
    np.testing.assert_array_equal(ref, alone)
    # spikes left out: the mean of a block without them (to rounding: the spike's place is summed as 0)
    assert ref[0] == pytest.approx(np.mean(np.delete(x[:b], 5)), rel=1e-12, abs=0)
    assert _find(x).steps == _find(x, 4_099).steps


def _log(path, n, gx, seed):
    rng = np.random.default_rng(seed)
    noise = GyroNoise.from_datasheet(angle_random_walk=0.6)
    g = [gx] + [simulate_noise(n, DT, noise, rng) for _ in range(2)]
    pd.DataFrame({"t [s]": np.arange(n) * DT, "gx [deg/s]": g[0], "gy [deg/s]": g[1], "gz [deg/s]": g[2]}).to_csv(
        path, index=False, float_format="%.17g")
    return path


def test_a_step_is_reported_alike_in_memory_and_out_of_core_and_split_on_request(tmp_path):
    # issue 23: a 100-sigma bias step gave K 3575 deg/h/sqrt(h), p 0.98, and no word. Now: a note, the JSON's
    # bias_steps, and with steps="split" the longest step-free segment, whose K is the truth's (none)
    n = 200_000
    noise = GyroNoise.from_datasheet(angle_random_walk=0.6)
    sigma = noise.angle_random_walk / np.sqrt(DT)
    gx = simulate_noise(n, DT, noise, SEED) + bias_step(n, DT, 1234.567, 100 * sigma)
    path = _log(tmp_path / "step.csv", n, gx, SEED + 1)
    results = {}
    for steps in ("note", "split"):
        for ooc in (False, True):
            c = characterize_path(path, out_of_core=ooc, chunk_samples=7_001, steps=steps)
            results[steps, ooc] = c
            entry = c.to_dict()["gyro"]["x"]["bias_steps"]
            assert entry["count"] == 1 and entry["policy"] == steps
            st = entry["steps"][0]
            assert st["index"] == 123_457 and st["time_s"] == pytest.approx(1234.57)
            assert abs(st["size"] - 100 * sigma) <= 4 * st["uncertainty"]
            assert any(note.startswith("gyro x: a bias step at t = 1234.57 s (sample 123457) of +10 deg/s")
                       for note in c.notes)
            assert c.to_dict()["gyro"]["y"]["bias_steps"]["count"] == 0
        assert results[steps, False].to_dict()["gyro"]["x"]["bias_steps"] == \
            results[steps, True].to_dict()["gyro"]["x"]["bias_steps"]
    whole, split = results["note", False], results["split", False]
    assert split.to_dict()["gyro"]["x"]["bias_steps"]["analysed_segment"] == {"start": 0, "stop": 123_457,
                                                                              "samples": 123_457}
    assert split.axes[("gyro", "x")].allan.n_samples == 123_457
    k_whole = whole.axes[("gyro", "x")].term("K")[0]
    assert k_whole > 1000  # the step read as a random walk [deg/h/sqrt(h)]
    k_split = split.axes[("gyro", "x")].term("K")
    # the segment has no random walk: K zero or within 2 of its sigmas of zero
    assert k_split[0] == 0.0 or k_split[0] <= 2 * k_split[1]
    n_split = split.axes[("gyro", "x")].term("N")[0]
    assert n_split == pytest.approx(0.6, rel=0.02)  # 123457 samples: N's sigma about 0.3 %
    with pytest.raises(OptionError, match="bias step policy"):
        characterize(read_imu_log(path), steps="cut")

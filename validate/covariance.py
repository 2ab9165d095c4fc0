"""Eq. 2 of gyrolab.noise_models (covariance of the overlapping Allan variances) against Monte Carlo.

For each model, SEEDS records of n samples are simulated, their octave Allan variances computed
(:func:`gyrolab.gmm.octave_avar`), and the empirical variances and neighbour correlations compared
with :func:`gyrolab.noise_models.avar_covariance`. Printed per cluster size: the ratio empirical/model
of the variance with its Monte Carlo standard error (from the sample's fourth moment), and the lag-1
and lag-2 correlations (empirical, model). ``python -m validate.covariance [seeds]``.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from gyrolab.gmm import octave_avar
from gyrolab.noise_models import avar_covariance, mean_avar
from gyrolab.simulate import GyroNoise, gauss_markov, simulate_noise, simulate_sensor

SEEDS = 3000
N_SAMPLES = 2**14
DT = 0.01
_N, _B, _K = 0.01, 0.003, 0.0005  # deg/s-based units


def _nbk(rng):
    return simulate_noise(N_SAMPLES, DT, GyroNoise(angle_random_walk=_N, bias_instability=_B, rate_random_walk=_K), rng)


def _lp_gm(rng):
    warm = 400  # the filter's start-up transient (20 time constants) is cut off
    x = simulate_sensor(N_SAMPLES + warm, DT, GyroNoise(angle_random_walk=_N), lowpass=0.02, rng=rng)[warm:]
    return x + gauss_markov(N_SAMPLES, DT, 0.004, 2.0, rng)


MODELS = {
    "N+B+K": (_nbk, [("N", _N**2, None), ("B", _B**2, None), ("K", _K**2, None)]),
    "LP+GM": (_lp_gm, [("LP", _N**2, 0.02), ("GM", 0.004**2, 2.0)]),
}


def main(argv=None):
    args = sys.argv[1:] if argv is None else argv
    seeds = int(args[0]) if args else SEEDS
    for name, (draw, comps) in MODELS.items():
        rng = np.random.default_rng(20261216)
        samples = []
        for _ in range(seeds):
            tau, avar = octave_avar(draw(rng), DT)
            samples.append(avar)
        A = np.array(samples)
        ms = np.round(tau / DT).astype(np.int64)
        C = avar_covariance(comps, ms, N_SAMPLES, DT)
        mu = sum(mean_avar(k, tau, DT, tc, a) for k, a, tc in comps)
        dev = A - A.mean(0)
        var = np.mean(dev**2, axis=0)
        se = np.sqrt((np.mean(dev**4, axis=0) - var**2) / seeds) / np.diag(C)
        emp = np.corrcoef(A.T)
        sd = np.sqrt(np.diag(C))
        rho = C / np.outer(sd, sd)
        print(f"{name}: {seeds} seeds of {N_SAMPLES} samples, dt = {DT} s")
        print(f"  {'m':>6s} {'mean emp/model':>14s} {'var emp/model':>13s} {'+-MC se':>8s} "
              f"{'rho1 emp':>9s} {'rho1 model':>10s} {'rho2 emp':>9s} {'rho2 model':>10s}")
        z = []
        for i, m in enumerate(ms):
            r1 = (emp[i, i + 1], rho[i, i + 1]) if i + 1 < ms.size else (math.nan, math.nan)
            r2 = (emp[i, i + 2], rho[i, i + 2]) if i + 2 < ms.size else (math.nan, math.nan)
            ratio = var[i] / C[i, i]
            z.append((ratio - 1.0) / se[i])
            print(f"  {m:6d} {A[:, i].mean() / mu[i]:14.4f} {ratio:13.4f} {se[i]:8.4f} "
                  f"{r1[0]:9.3f} {r1[1]:10.3f} {r2[0]:9.3f} {r2[1]:10.3f}")
        z = np.array(z)
        print(f"  variance ratios: rms of (ratio - 1) / se = {np.sqrt(np.mean(z**2)):.2f} "
              f"(about 1 if eq. 2 is right and the points were independent; max |z| {np.max(np.abs(z)):.1f})")


if __name__ == "__main__":
    main()

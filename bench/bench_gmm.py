"""Benchmark: noise identification (Allan + GMM fit + model selection + covariance) on 10^7 samples x 3 axes.

Run with ``python -m bench gmm`` (or ``make bench``). gyrolab's side is the whole identification of
each axis: the octave overlapping Allan variances (:func:`gyrolab.gmm.octave_avar`), the line search
(:func:`gyrolab.lines.find_lines`, a Welch spectrum) and ``fit_noise_terms((tau, avar), method="gmm",
lines=...)`` (every candidate, the iterated exact covariance, the
upper limits); the reference is allantools' ``oadev`` alone (the Allan deviation only, no fit) on the
same octave taus. Issue 9's target is <= 2 s for the three axes on the project machine. Prints
absolute times (best of REPEATS, the first call after a warm-up so that numba's cache is loaded, each
with the covariance's caches emptied so that it costs what a single run does), the best run's stages
(Allan variances, line search, fit), their ratio and os.cpu_count().
"""

from __future__ import annotations

import os
import time

import numpy as np

N_SAMPLES = 10_000_000
DT = 0.01  # [s]
REPEATS = 2
SEED = 20261216


def _axes():
    """Three axes: ARW 0.6 deg/sqrt(h), B 20 deg/h, K 50 deg/h/sqrt(h), a 8 ms low-pass, 1/131 deg/s LSB; the
    third with a 17.3 Hz sinusoid of rms 0.05 deg/s (a line the search finds and the fit models)."""
    from gyrolab.simulate import GyroNoise, simulate_sensor

    noise = GyroNoise.from_datasheet(angle_random_walk=0.6, bias_instability=20.0, rate_random_walk=50.0)
    axes = [simulate_sensor(N_SAMPLES, DT, noise, lowpass=0.008, lsb=1.0 / 131.0, offset=0.3, rng=SEED + k)
            for k in range(3)]
    axes[2] = axes[2] + 0.05 * np.sqrt(2.0) * np.cos(2.0 * np.pi * 17.3 * DT * np.arange(N_SAMPLES) + 0.4)
    return axes


def _identify(axes, stages=None):
    """Each axis's identification; `stages` (a dict), if given, gets each stage's wall time added. [s]"""
    from gyrolab.allan import fit_noise_terms
    from gyrolab.gmm import octave_avar
    from gyrolab.lines import find_lines

    stages = {} if stages is None else stages
    fits = []
    for y in axes:
        t0 = time.perf_counter()
        tau, avar = octave_avar(y, DT)
        t1 = time.perf_counter()
        lines = find_lines(y, DT)
        t2 = time.perf_counter()
        fits.append(fit_noise_terms((tau, avar), method="gmm", n_samples=y.size, dt=DT, lines=lines))
        t3 = time.perf_counter()
        for name, seconds in (("Allan variances", t1 - t0), ("lines", t2 - t1), ("fit", t3 - t2)):
            stages[name] = stages.get(name, 0.0) + seconds
    return fits


def _cold():
    """Empty the covariance's caches of quadrature nodes and unit contrasts: each repeat costs what a single run does."""
    from gyrolab import noise_models

    noise_models._NODE_CACHE.clear()
    noise_models._CONTRAST_CACHE.clear()


def main():
    import allantools

    print(f"bench_gmm: identification of 3 axes x {N_SAMPLES:.0e} samples, os.cpu_count() = {os.cpu_count()}, "
          f"load average before = {os.getloadavg()[0]:.2f}")
    axes = _axes()
    small = [y[:100_000] for y in axes]
    _identify(small)  # warm-up: numba cache, imports
    best, best_stages = float("inf"), {}
    for _ in range(REPEATS):
        _cold()
        stages = {}
        t0 = time.perf_counter()
        fits = _identify(axes, stages)
        elapsed = time.perf_counter() - t0
        if elapsed < best:
            best, best_stages = elapsed, stages
    from gyrolab.gmm import octave_avar

    t_avar = float("inf")
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for y in axes:
            octave_avar(y, DT)
        t_avar = min(t_avar, time.perf_counter() - t0)
    taus = fits[0].gmm.tau
    t0 = time.perf_counter()
    for y in axes:
        allantools.oadev(y, rate=1.0 / DT, data_type="freq", taus=np.asarray(taus))
    t_at = time.perf_counter() - t0
    for k, fit in enumerate(fits):
        n = fit.terms["N"].in_units("datasheet")[0]
        b = fit.terms["B"].in_units("datasheet")[0]
        lines = "".join(f", line {ln['frequency']:.2f} Hz rms {ln['rms']:.4f} deg/s" for ln in fit.lines)
        print(f"  axis {k}: model {fit.model}, N {n:.4f} deg/sqrt(h), B {b:.2f} deg/h, J {fit.chi2:.1f}/{fit.dof}"
              f"{lines}")
    print(f"  gyrolab identification (Allan + lines + GMM + selection + covariance), 3 axes: {best:.2f} s "
          f"(target <= 2 s; of which the Allan variances {t_avar:.2f} s), load average after = "
          f"{os.getloadavg()[0]:.2f}")
    print("  stages of that run, 3 axes: " + ", ".join(f"{k} {v:.2f} s" for k, v in best_stages.items()))
    print(f"  allantools.oadev alone, 3 axes, same taus:                      {t_at:.2f} s")
    print(f"  ratio allantools / gyrolab: {t_at / best:.1f}")


if __name__ == "__main__":
    main()

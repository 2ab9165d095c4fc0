"""Benchmark: gyrolab.kalman_filter / rts_smoother against filterpy on 10^6 samples.

Run with ``python -m bench`` (all benchmarks) or ``python -m bench.bench_kalman``.
Both sides run in this process on the same seeded data with the same q, r, x0,
p0. gyrolab's time is the best of a few repeats; filterpy's per-step loop is
timed once, in chunks of 10^5 samples (its state carries over between
``batch_filter`` calls, so the result is that of one call), and if it passes
60 s it stops and its time is scaled linearly to 10^6, which is printed. Two
more filter cases (a larger gain, and a small q/r = 1e-6 with its long
transient) time filterpy on 2*10^5 samples and scale
(its cost per step does not depend on q or r). Prints both times (wall and this process's CPU
time), their ratios, the largest absolute differences of the estimates and
variances, and os.cpu_count().
"""

from __future__ import annotations

import os
import time

import numpy as np

N_SAMPLES = 1_000_000
SEED = 20240611
REPEATS = 5
CHUNK = 100_000
FILTERPY_BUDGET = 60.0  # stop filterpy after this long and scale [s]
SMALL_N = 200_000  # filterpy samples for the small-q/r case


def _data(q, r, n=N_SAMPLES, seed=SEED):
    """A rate near 30 deg/s that random-walks with increment variance q, read with noise r."""
    rng = np.random.default_rng(seed)
    truth = 30.0 + np.cumsum(rng.normal(0.0, np.sqrt(q), n))
    return truth + rng.normal(0.0, np.sqrt(r), n)


def _best(fn, repeats=REPEATS):
    """Best wall time (perf_counter) and best CPU time (process_time) of a few runs."""
    best = cpu = float("inf")
    out = None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        best = min(best, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return best, cpu, out


def _filterpy_kf(q, r, x0, p0):
    from filterpy.kalman import KalmanFilter

    kf = KalmanFilter(dim_x=1, dim_z=1)
    kf.x = np.array([[x0]])
    kf.P = np.array([[p0]])
    kf.F = np.eye(1)
    kf.H = np.eye(1)
    kf.Q = np.array([[q]])
    kf.R = np.array([[r]])
    return kf


def _filterpy_filter(y, q, r, x0, p0, limit, budget=FILTERPY_BUDGET):
    """filterpy batch_filter over y[:limit] in chunks; stops once `budget` s have passed.

    Returns (wall seconds, CPU seconds, samples done, means, covariances, the
    filter) for the part done.
    """
    kf = _filterpy_kf(q, r, x0, p0)
    means, covs = [], []
    elapsed = cpu = 0.0
    done = 0
    while done < limit and elapsed <= budget:
        stop = min(done + CHUNK, limit)
        t0, c0 = time.perf_counter(), time.process_time()
        mu, cov, _, _ = kf.batch_filter(y[done:stop])
        elapsed += time.perf_counter() - t0
        cpu += time.process_time() - c0
        means.append(mu)
        covs.append(cov)
        done = stop
    return elapsed, cpu, done, np.concatenate(means), np.concatenate(covs), kf


def _line(label, seconds, cpu, note=""):
    print(f"    {label:36s} {seconds:10.4f} s wall {cpu:10.4f} s CPU{note}")


def _ratio(label, wall_ref, cpu_ref, wall, cpu, target=""):
    print(f"    ratio {label:30s} {wall_ref / wall:10.0f}x wall {cpu_ref / cpu:8.0f}x CPU{target}")


def main():
    from gyrolab.kalman import kalman_filter, rts_smoother

    print("bench_kalman: scalar Kalman filter (eqs. 7-12) and RTS smoother, gyrolab vs filterpy 2.0")
    print(f"  os.cpu_count() = {os.cpu_count()}; n = {N_SAMPLES:.0e} samples, seed {SEED}")
    print("  wall = time.perf_counter; CPU = time.process_time of this process (if the two")
    print("  differ a lot, other load shared the machine, and the CPU ratio is the fairer one)")

    # ---- the report's kind of values
    q, r = 1e-4, 1e-2
    y = _data(q, r)
    x0, p0 = float(y[0]), 1.0
    t_g, c_g, res = _best(lambda: kalman_filter(y, q, r, x0=x0, p0=p0))
    t_f, c_f, done, mu, cov, kf = _filterpy_filter(y, q, r, x0, p0, N_SAMPLES)
    scaled = done < N_SAMPLES
    scale = N_SAMPLES / done
    dx = np.max(np.abs(res.estimate[:done] - mu[:, 0, 0]))
    dp = np.max(np.abs(res.variance[:done] - cov[:, 0, 0]))
    print(f"  [filter, q = {q:g}, r = {r:g} (deg/s)^2, q/r = {q / r:g}: settles at sample "
          f"{res.settle_index}, steady gain {res.steady_gain:.4f}]")
    _line("gyrolab.kalman_filter (best of 5)", t_g, c_g)
    note = (f"  (measured on {done:.0e} samples in {t_f:.1f} s, scaled linearly)" if scaled
            else "  (measured once on all samples)")
    _line("filterpy batch_filter", t_f * scale, c_f * scale, note)
    _ratio("filterpy/gyrolab", t_f * scale, c_f * scale, t_g, c_g, "   (target >= 2000x)")
    print(f"    max |estimate difference|          {dx:10.2e} deg/s   (target <= 1e-12)")
    print(f"    max |variance difference|          {dp:10.2e} (deg/s)^2")

    # ---- RTS smoother on the same data (filterpy smooths its own filter output)
    t_gs, c_gs, sm = _best(lambda: rts_smoother(y, q, r, x0=x0, p0=p0), repeats=3)
    t0, c0 = time.perf_counter(), time.process_time()
    xs, ps, _, _ = kf.rts_smoother(mu, cov)
    t_fs, c_fs = time.perf_counter() - t0, time.process_time() - c0
    ref_sm = sm if not scaled else rts_smoother(y[:done], q, r, x0=x0, p0=p0)
    dxs = np.max(np.abs(ref_sm.estimate - xs[:, 0, 0]))
    dps = np.max(np.abs(ref_sm.variance - ps[:, 0, 0]))
    print("  [RTS smoother, same data and q, r]")
    _line("gyrolab.rts_smoother (best of 3)", t_gs, c_gs, "  (includes its forward pass)")
    _line("filterpy rts_smoother", t_fs * scale, c_fs * scale,
          f"  (on {done:.0e} samples, scaled)" if scaled else "  (backward pass only, measured once)")
    _line("filterpy batch_filter + rts_smoother", (t_f + t_fs) * scale, (c_f + c_fs) * scale)
    _ratio("filterpy/gyrolab, backward", t_fs * scale, c_fs * scale, t_gs, c_gs)
    _ratio("filterpy/gyrolab, both", (t_f + t_fs) * scale, (c_f + c_fs) * scale, t_gs, c_gs)
    print(f"    max |estimate difference|          {dxs:10.2e} deg/s")
    print(f"    max |variance difference|          {dps:10.2e} (deg/s)^2")

    # ---- two more filter cases, filterpy on 2*10^5 samples, scaled
    for q, r, why in (
        (3e-4, 1e-2, "a larger gain"),
        (1e-8, 1e-2, "small q/r: a long transient of the Riccati recursion before the gain settles"),
    ):
        _small_case(kalman_filter, q, r, p0, why)


def _small_case(kalman_filter, q, r, p0, why):
    y = _data(q, r)
    x0 = float(y[0])
    t_g, c_g, res = _best(lambda: kalman_filter(y, q, r, x0=x0, p0=p0))
    t_f, c_f, done, mu, _, _ = _filterpy_filter(y, q, r, x0, p0, SMALL_N, budget=float("inf"))
    scale = N_SAMPLES / done
    dx = np.max(np.abs(res.estimate[:done] - mu[:, 0, 0]))
    print(f"  [filter, q = {q:g}, r = {r:g} (deg/s)^2, q/r = {q / r:g}: settles at sample "
          f"{res.settle_index}, steady gain {res.steady_gain:.3e}]")
    print(f"    ({why})")
    _line("gyrolab.kalman_filter (best of 5)", t_g, c_g)
    _line("filterpy batch_filter", t_f * scale, c_f * scale,
          f"  (measured on {done:.0e} samples in {t_f:.1f} s, scaled linearly)")
    _ratio("filterpy/gyrolab", t_f * scale, c_f * scale, t_g, c_g)
    print(f"    max |estimate difference|          {dx:10.2e} deg/s   (first {done:.0e} samples)")


if __name__ == "__main__":
    main()

"""Coverage of gyrolab's GMM noise-term estimates over seeds, on sensor-realistic simulated records.

For each parameter set, SEEDS records are simulated with
:func:`gyrolab.simulate.simulate_sensor` (IEEE N, B, K; optionally a first-order
low-pass, output rounding, a Gauss-Markov bump) and fitted with
``fit_noise_terms((tau, avar), method="gmm", n_samples=n, dt=dt)``. Reported per
set and term: the worst and the rms relative error, the share of seeds whose
truth lies inside the stated 1 sigma and 2 sigma, and, for the seeds where the
term was not seen and got an upper limit instead, the share of upper limits above
the truth. Targets (issue 9): worst |error| N <= 3 %, B <= 20 %; inside 1 sigma
60-76 %, inside 2 sigma >= 90 %; upper limits above the truth >= 90 %.

The truth of N with rounding is the white level the record really has,
``sqrt(N^2 + lsb^2 dt / 12)`` (rounding a rate adds white rate noise).

``python -m validate.coverage [seeds]``.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from gyrolab.allan import fit_noise_terms
from gyrolab.gmm import octave_avar
from gyrolab.simulate import GyroNoise, simulate_sensor

SEEDS = 40
DT = 0.01  # [s], 100 Hz in every set
#: name -> (N [deg/sqrt(h)], B [deg/h], K [deg/h/sqrt(h)], samples, low-pass T [s] or None, LSB [deg/s] or None,
#: Gauss-Markov bumps [(sigma [deg/s], T_c [s])])
SETS = {
    "ideal N+B+K": (1.0, 10.0, 20.0, 2**20, None, None, ()),
    "+ low-pass": (1.0, 10.0, 20.0, 2**20, 0.02, None, ()),
    "+ low-pass + rounding": (1.0, 10.0, 20.0, 2**20, 0.02, 0.05, ()),
    "+ GM bump": (1.0, 10.0, 20.0, 2**20, None, None, ((0.004, 20.0),)),
    "MPU-like (2 h)": (0.6, 20.0, 50.0, 720_000, 0.008, 1.0 / 131.0, ()),
    "ADIS-like (2.8 h)": (2.4, 30.0, 10.0, 1_000_000, 0.005, 0.05, ()),
}
SCALE = {"N": 60.0, "B": 3600.0, "K": 3600.0**1.5}  # base (deg/s units) -> datasheet


def run_set(name, seeds):
    N, B, K, n, lp, lsb, bumps = SETS[name]
    noise = GyroNoise.from_datasheet(angle_random_walk=N, bias_instability=B, rate_random_walk=K)
    n_true = math.sqrt(N**2 + (0.0 if lsb is None else (lsb**2 * DT / 12.0) * 3600.0))
    truth = {"N": n_true, "B": B, "K": K}
    est = {s: [] for s in truth}
    models = {}
    for seed in range(seeds):
        y = simulate_sensor(n, DT, noise, lowpass=lp, lsb=lsb, bumps=bumps, offset=0.37, rng=10_000 + seed)
        tau, avar = octave_avar(y, DT)
        fit = fit_noise_terms((tau, avar), method="gmm", n_samples=n, dt=DT)
        models[fit.model] = models.get(fit.model, 0) + 1
        for s in truth:
            t = fit.terms[s]
            value, unc, _ = t.in_units("datasheet")
            ul = t.upper_limit_in("datasheet")[0]
            est[s].append((value, unc, ul if value == 0 else None))
    return truth, est, models


def summarise(truth, est):
    rows = {}
    for s, tv in truth.items():
        vals = [(v, u) for v, u, ul in est[s] if ul is None and u is not None]
        uls = [ul for v, u, ul in est[s] if ul is not None]
        err = np.array([abs(v / tv - 1.0) for v, _ in vals]) if vals else np.array([np.nan])
        pulls = np.array([(v - tv) / u for v, u in vals]) if vals else np.array([np.nan])
        rows[s] = {
            "with_sigma": len(vals),
            "worst_err": float(np.max(err)),
            "rms_err": float(np.sqrt(np.mean(err**2))),
            "in1": float(np.mean(np.abs(pulls) <= 1.0)),
            "in2": float(np.mean(np.abs(pulls) <= 2.0)),
            "rms_pull": float(np.sqrt(np.mean(pulls**2))),
            "upper_limits": len(uls),
            "ul_above": float(np.mean(np.array(uls) > tv)) if uls else float("nan"),
        }
    return rows


def main(argv=None):
    args = sys.argv[1:] if argv is None else argv
    seeds = int(args[0]) if args else SEEDS
    print(f"GMM coverage, {seeds} seeds per set, dt = {DT} s; errors relative to the truth, "
          "in1/in2: truth inside 1/2 stated sigma; UL: seeds with an upper limit instead, share above the truth")
    header = f"{'set':24s} {'term':4s} {'truth':>8s} {'n_sig':>5s} {'worst':>7s} {'rms':>7s} {'in1':>5s} {'in2':>5s} " \
             f"{'pull':>5s} {'n_UL':>4s} {'UL>t':>5s}"
    print(header)
    for name in SETS:
        t0 = time.perf_counter()
        truth, est, models = run_set(name, seeds)
        rows = summarise(truth, est)
        for s, r in rows.items():
            print(f"{name:24s} {s:4s} {truth[s]:8.3g} {r['with_sigma']:5d} {100 * r['worst_err']:6.1f}% "
                  f"{100 * r['rms_err']:6.1f}% {100 * r['in1']:4.0f}% {100 * r['in2']:4.0f}% {r['rms_pull']:5.2f} "
                  f"{r['upper_limits']:4d} {100 * r['ul_above']:4.0f}%", flush=True)
        picked = ", ".join(f"{m} x{c}" for m, c in sorted(models.items(), key=lambda kv: -kv[1]))
        print(f"{'':24s} models: {picked}  ({time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()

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

With a Gauss-Markov bump, B (flicker) and the bump's sigma trade off, and a
record may not show the bump at all (``validate/selection.py`` measures how
often). Where the selected model has no Gauss-Markov term its B estimates the
B of that structure, not the flicker truth: the *pseudo-true* B, that of the
no-GM model fitted to the exact expected Allan variance of the truth (the value
the estimate converges to when the bump is missed). Row ``B|sel`` compares each
seed with the truth of the structure selected (the flicker B when a GM term is
selected, the pseudo-true B otherwise), so that the calibration of the stated
sigma given the selection is seen apart from the selection's misses; row ``B``
always compares with the flicker truth.

``python -m validate.coverage [seeds [set number ...]]`` (set numbers: positions in SETS, from 0).
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from gyrolab.allan import fit_noise_terms
from gyrolab.gmm import fit_gmm, octave_avar
from gyrolab.noise_models import mean_avar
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
    # the same truths, recorded long enough for the targets: B's efficient sigma falls as 1/sqrt(length) (8.8 %
    # at 2^20 samples, where the worst of 40 seeds exceeds 20 % with probability 0.6 even for an exact sigma),
    # and the bump's noncentrality grows with the length (7.8 at 2^20: found in about half of the records)
    "ideal N+B+K (11.7 h)": (1.0, 10.0, 20.0, 2**22, None, None, ()),
    "+ low-pass + rounding (11.7 h)": (1.0, 10.0, 20.0, 2**22, 0.02, 0.05, ()),
    "+ GM bump (47 h)": (1.0, 10.0, 20.0, 2**24, None, None, ((0.004, 20.0),)),
}
SCALE = {"N": 60.0, "B": 3600.0, "K": 3600.0**1.5}  # base (deg/s units) -> datasheet


def pseudo_true_b(name):
    """B [deg/h] of the no-GM model fitted to the exact expected octave Allan variance of a set's truth, and
    the J of that fit (the noncentrality of the bump: the mean drop of J a GM term buys is about it + 2)."""
    N, B, K, n, lp, lsb, bumps = SETS[name]
    comps = [("LP" if lp else "N", (N / 60.0) ** 2, lp), ("B", (B / 3600.0) ** 2, None),
             ("K", (K / 3600.0**1.5) ** 2, None)] + [("GM", s**2, tc) for s, tc in bumps]
    if lsb is not None:
        comps.append(("N", lsb**2 * DT / 12.0, None))
    ms = 2 ** np.arange(int(math.log2(n / 4)) + 1)
    tau = ms * DT
    avar = sum(mean_avar(k, tau, DT, tc, a) for k, a, tc in comps)
    g = fit_gmm(tau, avar, n, DT, terms=("N", "B", "K"), max_gm=0)
    return math.sqrt(g.coefficient("B")[0]) * 3600.0, g.J


def run_set(name, seeds):
    N, B, K, n, lp, lsb, bumps = SETS[name]
    noise = GyroNoise.from_datasheet(angle_random_walk=N, bias_instability=B, rate_random_walk=K)
    n_true = math.sqrt(N**2 + (0.0 if lsb is None else (lsb**2 * DT / 12.0) * 3600.0))
    truth = {"N": n_true, "B": B, "K": K}
    b_pseudo = pseudo_true_b(name)[0] if bumps else None
    est = {s: [] for s in truth}
    if bumps:
        est["B|sel"] = []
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
        if bumps:
            value, unc, _ = fit.terms["B"].in_units("datasheet")
            ref = B if "GM" in fit.model else b_pseudo
            ul = fit.terms["B"].upper_limit_in("datasheet")[0]
            est["B|sel"].append((value / ref * B, None if unc is None else unc / ref * B,
                                 ul / ref * B if value == 0 else None))
    if bumps:
        truth["B|sel"] = B
        print(f"  ({name}: pseudo-true B of the no-GM structure {b_pseudo:.3g} deg/h; B|sel below is scaled "
              "so that its truth reads as the flicker B)", flush=True)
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
    names = [list(SETS)[int(i)] for i in args[1:]] or list(SETS)
    print(f"GMM coverage, {seeds} seeds per set, dt = {DT} s; errors relative to the truth, "
          "in1/in2: truth inside 1/2 stated sigma; UL: seeds with an upper limit instead, share above the truth")
    header = f"{'set':24s} {'term':4s} {'truth':>8s} {'n_sig':>5s} {'worst':>7s} {'rms':>7s} {'in1':>5s} {'in2':>5s} " \
             f"{'pull':>5s} {'n_UL':>4s} {'UL>t':>5s}"
    print(header)
    for name in names:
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

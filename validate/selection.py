"""Model selection of the GMM (G4 of gyrolab.gmm) under the null and under a Gauss-Markov bump.

For each set, SEEDS records are simulated (seeds independent of ``validate/coverage.py``'s) and fitted
twice with :func:`gyrolab.gmm.fit_gmm`: without Gauss-Markov terms (``max_gm=0``) and with exactly
one (``min_gm=1``, the true structure of the bump set). ``dJ`` is the drop of the GMM objective J
that the Gauss-Markov term buys (each fit with its own iterated weights).

- Under the null (sets without a bump) the share of seeds with ``dJ > 2 * PENALTY`` is the rate at
  which the selection invents a Gauss-Markov term (its two parameters cost 2 * PENALTY = 9.2); the
  95 % point of dJ is the penalty a 5 % false-alarm rate would need.
- With a bump the same share is the power; the fits with the true structure (an oracle the
  estimator does not have) show how well B is identified at all at this record length: their worst
  |error| and stated sigma bound what any selection rule could reach.

``python -m validate.selection [seeds]``.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from gyrolab.gmm import PENALTY, fit_gmm, octave_avar
from gyrolab.simulate import GyroNoise, simulate_sensor

from .coverage import DT, SETS, pseudo_true_b

SEEDS = 40
NULL_SETS = ("ideal N+B+K", "ADIS-like (2.8 h)")
BUMP_SETS = ("+ GM bump",)
_B_SCALE = 3600.0  # deg/s -> deg/h


def _b(fit):
    """B [deg/h] and its 1 sigma (or None) of a GmmFit on a deg/s record."""
    a, se = fit.coefficient("B")
    if a <= 0:
        return 0.0, None
    b = math.sqrt(a)
    return b * _B_SCALE, (None if se is None else se / (2.0 * b) * _B_SCALE)


def run(name, seeds):
    N, B, K, n, lp, lsb, bumps = SETS[name]
    noise = GyroNoise.from_datasheet(angle_random_walk=N, bias_instability=B, rate_random_walk=K)
    rows = []
    for seed in range(seeds):
        y = simulate_sensor(n, DT, noise, lowpass=lp, lsb=lsb, bumps=bumps, offset=0.37, rng=20_000 + seed)
        tau, avar = octave_avar(y, DT)
        g0 = fit_gmm(tau, avar, n, DT, terms=("N", "B", "K"), max_gm=0)
        g1 = fit_gmm(tau, avar, n, DT, terms=("N", "B", "K", "GM"), min_gm=1, max_gm=1)
        rows.append((g0.J - g1.J, _b(g0), _b(g1), "GM" in g1.model))
    return B, rows


def main(argv=None):
    args = sys.argv[1:] if argv is None else argv
    seeds = int(args[0]) if args else SEEDS
    threshold = 2.0 * PENALTY
    print(f"GMM selection, {seeds} seeds per set: dJ = J(no GM) - J(one GM), each with its own weights; "
          f"a GM term is selected when dJ > 2 x PENALTY = {threshold:.1f}")
    for name in NULL_SETS + BUMP_SETS:
        t0 = time.perf_counter()
        b_true, rows = run(name, seeds)
        dj = np.array([r[0] for r in rows])
        q50, q90, q95 = np.percentile(dj, [50, 90, 95])
        share = float(np.mean(dj > threshold))
        kind = "false alarms" if name in NULL_SETS else "power"
        print(f"{name:24s} dJ median {q50:5.2f}, 90 % {q90:5.2f}, 95 % {q95:5.2f}, max {dj.max():5.2f}; "
              f"dJ > {threshold:.1f} ({kind}): {100 * share:.0f} %  ({time.perf_counter() - t0:.0f} s)", flush=True)
        if name in BUMP_SETS:
            b_pseudo, lam = pseudo_true_b(name)
            print(f"{'':24s} noncentrality (J of the no-GM fit to the exact curve) {lam:.1f}; its B {b_pseudo:.3g} deg/h "
                  f"(truth {b_true:g})", flush=True)
            for label, k in (("no GM", 1), ("true structure (oracle)", 2)):
                vals = [r[k] for r in rows]
                err = np.array([abs(v / b_true - 1.0) for v, _ in vals])
                sig = [s for _, s in vals if s is not None]
                pulls = np.array([(v - b_true) / s for v, s in vals if s])
                print(f"{'':24s} B with {label}: worst |error| {100 * err.max():.0f} %, rms {100 * math.sqrt(np.mean(err**2)):.0f} %, "
                      f"median stated sigma {100 * np.median(sig) / b_true:.0f} % of the truth, "
                      f"in 1/2 sigma {100 * np.mean(np.abs(pulls) <= 1):.0f} / {100 * np.mean(np.abs(pulls) <= 2):.0f} %",
                      flush=True)


if __name__ == "__main__":
    main()

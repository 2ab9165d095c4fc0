"""Noise-term estimates on what real sensors show, through the path a user takes (issue 17, item 4).

Each set simulates its own seeded records at 100 Hz, N = 1 deg/sqrt(h), B = 10 deg/h and
K = 20 deg/h/sqrt(h) (``validate/coverage.py``'s ideal set) plus one thing real sensors show:

- ``line``: a narrow line (:func:`gyrolab.simulate.drifting_line`), f0 drawn per seed in 5-45 Hz,
  its peak in the expected Welch spectrum drawn per seed at 10-40x the white floor, its frequency
  wandering by :data:`LINE_EXCURSION` rms with correlation time :data:`LINE_CORRELATION_TIME`;
- ``step``: a bias step (:func:`gyrolab.simulate.bias_step`) of :data:`STEP_SIZE` and random sign at a
  time drawn in the middle 60 % of the record;
- ``rounding``: the rate rounded to an LSB of a fifth of the white noise's per-sample sigma;
- ``short``: a short log, 0.9 h (324,000 samples);
- ``gm``: a Gauss-Markov bump (0.004 deg/s, T_c = 20 s; ``validate/coverage.py``'s).

Three sets of issue 23 have their own rate and truths:

- ``lp20``, ``lp50``: a 1 kHz log (N = 0.0949 deg/sqrt(h), B = 2 deg/h, K = 1 deg/h/sqrt(h), 2^20 samples,
  17.5 min) through a 2nd-order Butterworth low-pass at 20 or 50 Hz (``scipy.signal.butter``/``lfilter``,
  the DLPF of an MPU-6050); its DC gain is 1, so the truth of N, B and K is the simulated one;
- ``quant``: angle quantisation, Q = 17.3 arcsec under N = 6 deg/sqrt(h) (B 10, K 5; 100 Hz, 2^20
  samples): the rate's angle (``cumsum(rate) dt``) rounded to a step ``Q sqrt(12)`` and differenced, which
  adds white angle noise of variance Q^2 when the angle sweeps many steps (the rate has a constant
  :data:`OFFSET`); Q is then a reported term too.

Each record is characterised as ``gyrolab characterize`` does it: an in-memory log (one gyro axis, read at
a stated 100 Hz, as a table without a time column is) through :func:`gyrolab.characterize.characterize`
with 95 % Allan intervals (``confidence=0.95``; the fit does not use them), i.e. the overlapping Allan
deviation on the log grid (``taus="log"``, 10 per decade), the Welch line search, and the GMM fit with
the lines found. The truth of N with rounding is ``sqrt(N^2 + lsb^2 dt / 12)`` (rounding a rate adds
white rate noise); in every other set, the simulated N, B, K (a line or a step is no part of them).

Reported per set and term (N, B, K; the line's rms where there is one, ``L``, and for comparison the
spectrum's own estimate of it, ``Lsp``, which has no sigma): the worst, mean and rms relative error, the
median stated sigma relative to the truth, the share of seeds with the truth inside the stated 1 and 2
sigma (over the seeds with a sigma), the upper limits' share above the truth (over the seeds given a
limit instead), and ``cover``: the share of all seeds whose statement covers the truth (inside 2 sigma,
or an upper limit above it; a line not found, or found without a sigma, covers nothing); the worst record
of each term (its seed, estimate and model) and every upper limit below the truth. Per set: the
share of taus in [1 s, T/10] where the fitted curve lies inside the data's 95 % interval (pooled over
seeds, and the worst seed), and the classic read-off's disagreement with the fit,
``|N - 60 sigma(1 s)| / (60 sigma(1 s))`` (N in deg/sqrt(h), sigma(1 s) the Allan deviation at
tau = 1 s in deg/s, computed at exactly 1 s).

Targets, each printed with PASS/FAIL: N worst <= 5 %, B worst <= 30 %, cover >= 85 % for every term,
curve inside the band at >= 90 % of the taus. A failed target can be the record's, not the estimator's:
the median stated sigma shows when the worst of the seeds cannot meet a worst-error target even with an
exact sigma (the worst |z| of 80 Gaussian draws is 2.6 sigma at the median, above 3.2 one time in ten).

``python -m validate.sets [seeds [set ...]]`` (sets by name, default all).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gyrolab.allan import allan_deviation
from gyrolab.characterize import characterize
from gyrolab.io import ImuLog
from gyrolab.lines import segment_length
from gyrolab.simulate import GyroNoise, bias_step, drifting_line, round_to_lsb, simulate_sensor
from scipy.signal import butter, lfilter
from gyrolab.timing import uniform_timing

#: Records per set by default: all five sets within 10 minutes on a 2-core machine.
SEEDS = 80
DT = 0.01  # [s], 100 Hz unless a set has its own (Scenario.dt)
TRUTH = {"N": 1.0, "B": 10.0, "K": 20.0}  # [deg/sqrt(h)], [deg/h], [deg/h/sqrt(h)]
SCALE = {"N": 60.0, "B": 3600.0, "K": 3600.0**1.5, "Q": 3600.0}  # base (deg/s units) -> datasheet
SIGMA_WHITE = TRUTH["N"] / SCALE["N"] / math.sqrt(DT)  # the white noise's per-sample sigma [deg/s]
OFFSET = 0.37  # a constant bias, so that rounding does not act on a signal centred on a step [deg/s]

LINE_BAND = (5.0, 45.0)  # f0 drawn uniformly in this range [Hz]
LINE_PEAK_RATIO = (10.0, 40.0)  # expected Welch peak over the white floor, drawn uniformly
LINE_EXCURSION = 0.03  # rms wander of the line's frequency [Hz]; about 1.2 Welch bins at 2^20 samples
LINE_CORRELATION_TIME = 30.0  # correlation time of the wander [s]
LINE_MATCH = 0.5  # a line found within this of f0 is the simulated one [Hz]
STEP_SIZE = 3.0 * TRUTH["B"] / SCALE["B"]  # [deg/s], 30 deg/h: about K's slope over a 2^20 record
STEP_WINDOW = (0.2, 0.8)  # the step's time, drawn uniformly in this share of the record
LSB = SIGMA_WHITE / 5.0  # coarse rounding [deg/s]
CURVE_TAUS = (1.0, 0.1)  # the curve check's taus: from 1 s to this share of the record [s, 1]

TARGETS = {"N worst": 0.05, "B worst": 0.30, "cover": 0.85, "curve": 0.90}
LP_TRUTH = {"N": 0.0949, "B": 2.0, "K": 1.0}  # the low-pass sets' [deg/sqrt(h)], [deg/h], [deg/h/sqrt(h)]
QUANT_TRUTH = {"N": 6.0, "B": 10.0, "K": 5.0, "Q": 17.3}  # the quantised set's, Q [arcsec]


@dataclass(frozen=True)
class Scenario:
    """One parameter set: the record's length, its first seed and what it adds to N + B + K.

    Attributes
    ----------
    about : str
        One line for the table.
    samples : int
        Record length. [samples]
    seed : int
        Seed of the first record; record i uses ``seed + i``.
    line : bool
        Add a drifting line (f0, amplitude drawn per seed).
    step : bool
        Add a bias step (time, sign drawn per seed).
    lsb : float or None
        Round the rate to this LSB. [deg/s]
    bumps : tuple of (float, float)
        Gauss-Markov terms (sigma [deg/s], T_c [s]).
    dt : float
        Sample period. [s]
    truth : dict or None
        N, B, K [datasheet units] in place of :data:`TRUTH`.
    lowpass : (int, float) or None
        A Butterworth low-pass's order and cut-off frequency [1, Hz], applied to the rate.
    quantization : float or None
        Q of the angle's quantisation. [arcsec]
    """

    about: str
    samples: int
    seed: int
    line: bool = False
    step: bool = False
    lsb: float | None = None
    bumps: tuple = ()
    dt: float = DT
    truth: dict | None = None
    lowpass: tuple | None = None
    quantization: float | None = None


SETS = {
    "line": Scenario("narrow drifting line, f0 5-45 Hz, 10-40x floor", 2**20, 30_000, line=True),
    "step": Scenario("bias step of 30 deg/h", 2**20, 31_000, step=True),
    "rounding": Scenario("rate rounded, LSB = sigma/5", 2**20, 32_000, lsb=LSB),
    "short": Scenario("short log, 0.9 h", 324_000, 33_000),
    "gm": Scenario("Gauss-Markov bump 0.004 deg/s, 20 s", 2**20, 34_000, bumps=((0.004, 20.0),)),
    "lp20": Scenario("1 kHz, 2nd-order 20 Hz low-pass", 2**20, 35_000, dt=0.001, truth=LP_TRUTH, lowpass=(2, 20.0)),
    "lp50": Scenario("1 kHz, 2nd-order 50 Hz low-pass", 2**20, 36_000, dt=0.001, truth=LP_TRUTH, lowpass=(2, 50.0)),
    "quant": Scenario("angle quantised, Q 17.3 arcsec, N 6", 2**20, 37_000, truth=QUANT_TRUTH, quantization=17.3),
}


def line_peak_density(n, excursion=LINE_EXCURSION, correlation_time=LINE_CORRELATION_TIME):
    """Expected one-sided Welch PSD at f0 of a drifting line of unit variance, as gyrolab.lines computes it.

    ``dt / sum(w^2) * sum_j c_w(j) exp(-psi(j dt))`` with c_w the Hann window's autocorrelation and
    ``psi(h) = (2 pi s T)^2 (exp(-|h|/T) - 1 + |h|/T)`` the variance of the phase's wander over h (an
    Ornstein-Uhlenbeck frequency of rms s, correlation time T); ``1 / (1.5 df)`` without wander. [1/Hz]
    """
    length = segment_length(n)
    w = np.hanning(length + 1)[:-1]
    c = np.correlate(w, w, "full")
    h = np.abs(np.arange(-(length - 1), length)) * DT / correlation_time
    psi = (2.0 * math.pi * excursion * correlation_time) ** 2 * (np.expm1(-h) + h)
    return DT * float(np.sum(c * np.exp(-psi))) / float(np.sum(w**2))


def simulate(scenario, i):
    """Record i of a set and its truth.

    Draws from ``default_rng(seed + i)``: those of :func:`gyrolab.simulate.simulate_sensor`, then f0 and
    the peak ratio (line), or the step's time and sign (step), then the line's own.

    Returns
    -------
    rate : ndarray
        [deg/s]
    truth : dict
        N, B, K [datasheet units]; ``f0`` [Hz], ``line_rms`` [deg/s] and ``peak_ratio`` for a line.
    """
    n, dt = scenario.samples, scenario.dt
    rng = np.random.default_rng(scenario.seed + i)
    truth = dict(scenario.truth or TRUTH)
    noise = GyroNoise.from_datasheet(angle_random_walk=truth["N"], bias_instability=truth["B"],
                                     rate_random_walk=truth["K"])
    x = simulate_sensor(n, dt, noise, bumps=scenario.bumps, offset=OFFSET, rng=rng)
    if scenario.lowpass is not None:
        b, a = butter(scenario.lowpass[0], scenario.lowpass[1], fs=1.0 / dt)
        x = OFFSET + lfilter(b, a, x - OFFSET)  # started at rest on the offset: no start-up transient
    if scenario.quantization is not None:
        step = scenario.quantization / SCALE["Q"] * math.sqrt(12.0)  # [deg]: Q^2 = step^2 / 12
        angle = np.concatenate(([0.0], np.cumsum(x) * dt))
        x = np.diff(np.round(angle / step) * step) / dt
    if scenario.line:
        f0, ratio = rng.uniform(*LINE_BAND), rng.uniform(*LINE_PEAK_RATIO)
        floor = 2.0 * (TRUTH["N"] / SCALE["N"]) ** 2  # one-sided white PSD; flicker adds < 0.1 % above 5 Hz
        rms = math.sqrt(ratio * floor / line_peak_density(n))
        x += drifting_line(n, DT, rms, f0, excursion=LINE_EXCURSION, correlation_time=LINE_CORRELATION_TIME,
                           rng=rng)
        truth.update(f0=f0, line_rms=rms, peak_ratio=ratio)
    if scenario.step:
        when = rng.uniform(*STEP_WINDOW) * n * DT
        x += bias_step(n, DT, when, STEP_SIZE * rng.choice((-1.0, 1.0)))
    if scenario.lsb is not None:
        x = round_to_lsb(x, scenario.lsb)
        truth["N"] = math.sqrt(TRUTH["N"] ** 2 + scenario.lsb**2 * DT / 12.0 * SCALE["N"] ** 2)
    return x, truth


def characterise(name, i, x):
    """What ``gyrolab characterize`` gives for one record: its gyro axis (AllanResult, NoiseFit and all)."""
    log = ImuLog(path=Path(f"simulated/{name}-{i}"), format="csv", sha256="", gyro={"x": x},
                 timing=uniform_timing(x.size, 1.0 / SETS[name].dt))
    return characterize(log, confidence=0.95).axes[("gyro", "x")]


def measure(scenario, axis, x, truth):
    """One record's figures: each term's (value, sigma, upper limit), the line's, the curve check, the read-off."""
    fit, allan = axis.fit, axis.allan
    out = {}
    for s in ("N", "B", "K") + (("Q",) if scenario.quantization is not None else ()):
        term = fit.terms[s]
        value, unc, _ = term.in_units("datasheet")
        ul = term.upper_limit_in("datasheet")[0]
        out[s] = (value, unc, ul if value == 0 else None)
    if scenario.line:
        near = [row for row in fit.lines if abs(row["frequency"] - truth["f0"]) <= LINE_MATCH]
        row = near[0] if near else None
        out["L"] = (row["rms"], row["rms_uncertainty"], None) if row else (None, None, None)
        out["Lsp"] = (row["spectral_rms"], None, None) if row else (None, None, None)
        out["line"] = {"found": row is not None, "kind": row["kind"] if row else None,
                       "peak_ratio": row["peak_ratio"] if row else None, "others": len(fit.lines) - len(near)}
    lo, hi = CURVE_TAUS[0], CURVE_TAUS[1] * x.size * scenario.dt
    band = (allan.tau >= lo) & (allan.tau <= hi)
    curve = fit.predict(allan.tau[band])
    inside = (curve >= allan.ci_low[band]) & (curve <= allan.ci_high[band])
    out["curve"] = (int(inside.sum()), int(band.sum()))
    read_off = 60.0 * float(allan_deviation(x, scenario.dt, taus=[1.0]).deviation[0])
    out["read_off"] = abs(out["N"][0] - read_off) / read_off
    out["model"] = fit.model
    return out


def run_set(name, seeds):
    """Every record of a set: their truths and figures."""
    scenario = SETS[name]
    rows = []
    for i in range(seeds):
        x, truth = simulate(scenario, i)
        rows.append((truth, measure(scenario, characterise(name, i, x), x, truth)))
    return rows


def summarise(rows, term):
    """One term's figures over the seeds (see the module docstring). Truth per seed: the line's is drawn."""
    key = {"L": "line_rms", "Lsp": "line_rms"}.get(term, term)
    err, pulls, uls, sigmas, covered = [], [], [], [], 0  # err: signed relative errors
    at, ul_below = [], []  # the record of each error; the records whose upper limit is below the truth
    for i, (truth, m) in enumerate(rows):
        value, unc, ul = m[term]
        t = truth[key]
        if ul is not None:
            uls.append(ul > t)
            covered += ul > t
            if ul <= t:
                ul_below.append(i)
            continue
        if value is None:
            continue
        err.append(value / t - 1.0)
        at.append(i)
        if unc is not None:
            pulls.append((value - t) / unc)
            sigmas.append(unc / t)
            covered += abs(value - t) <= 2.0 * unc
    nan = float("nan")
    err, pulls = np.array(err), np.abs(np.array(pulls))
    return {
        "values": err.size,
        "with_sigma": pulls.size,
        "worst": float(np.abs(err).max()) if err.size else nan,
        "mean": float(np.mean(err)) if err.size else nan,
        "rms": float(np.sqrt(np.mean(err**2))) if err.size else nan,
        "median_sigma": float(np.median(sigmas)) if sigmas else nan,
        "in1": float(np.mean(pulls <= 1.0)) if pulls.size else nan,
        "in2": float(np.mean(pulls <= 2.0)) if pulls.size else nan,
        "upper_limits": len(uls),
        "ul_above": float(np.mean(uls)) if uls else nan,
        "cover": covered / len(rows),
        "worst_at": at[int(np.argmax(np.abs(err)))] if err.size else None,
        "ul_below": ul_below,
    }


def _verdict(ok):
    return "PASS" if ok else "FAIL"


def report(name, rows, elapsed):
    """Print one set's table and return its verdicts {target: bool}."""
    scenario = SETS[name]
    verdicts, worst, misses = {}, [], []
    terms = ("N", "B", "K") + (("L", "Lsp") if scenario.line else ()) + (("Q",) if scenario.quantization else ())
    for s in terms:
        r = summarise(rows, s)
        if r["worst_at"] is not None and s != "Lsp":
            i = r["worst_at"]
            value, unc, _ = rows[i][1][s]
            sigma = "no sigma" if unc is None else f"+- {unc:.2g}"
            worst.append(f"{s} {scenario.seed + i} ({value:.4g} {sigma}, {rows[i][1]['model']})")
        misses += [f"{s} {scenario.seed + i} ({rows[i][1][s][2]:.3g}, {rows[i][1]['model']})" for i in r["ul_below"]]
        if s == "Lsp":
            r["cover"] = float("nan")  # the spectrum states no sigma
        checks = []
        if s in ("N", "B"):
            limit = TARGETS[f"{s} worst"]
            ok = r["worst"] <= limit
            verdicts[f"{s} worst"] = ok
            checks.append(f"worst<={100 * limit:.0f}% {_verdict(ok)}")
        if s != "Lsp":
            ok = r["cover"] >= TARGETS["cover"]
            verdicts[f"{s} cover"] = ok
            checks.append(f"cover>={100 * TARGETS['cover']:.0f}% {_verdict(ok)}")
        truth = "drawn" if s in ("L", "Lsp") else f"{rows[0][0][s]:.4g}"
        print(f"{name:9s} {s:4s} {truth:>7s} {r['with_sigma']:3d}/{r['values']:<3d} {100 * r['worst']:6.1f}% "
              f"{100 * r['mean']:+6.1f}% {100 * r['rms']:6.1f}% {100 * r['median_sigma']:6.1f}% {100 * r['in1']:4.0f}% {100 * r['in2']:4.0f}% "
              f"{r['upper_limits']:4d} {100 * r['ul_above']:4.0f}% {100 * r['cover']:5.0f}%  {'; '.join(checks)}",
              flush=True)
    inside = sum(m["curve"][0] for _, m in rows)
    total = sum(m["curve"][1] for _, m in rows)
    worst_seed = min(m["curve"][0] / m["curve"][1] for _, m in rows)
    share = inside / total
    verdicts["curve"] = share >= TARGETS["curve"]
    read_off = np.array([m["read_off"] for _, m in rows])
    models = {}
    for _, m in rows:
        models[m["model"]] = models.get(m["model"], 0) + 1
    pad = " " * 10
    print(f"{pad}worst records (seed): {'; '.join(worst)}" + (f"; upper limit below the truth: {'; '.join(misses)}"
                                                        if misses else ""))
    print(f"{pad}fitted curve inside the 95 % band at {100 * share:.1f} % of the taus in [1 s, T/10] "
          f"({total // len(rows)} per seed; worst seed {100 * worst_seed:.0f} %): >= {100 * TARGETS['curve']:.0f} % "
          f"{_verdict(verdicts['curve'])}")
    print(f"{pad}|N - 60 sigma(1 s)| / (60 sigma(1 s)): median {100 * np.median(read_off):.2f} %, "
          f"worst {100 * read_off.max():.2f} %")
    if scenario.line:
        lines = [m["line"] for _, m in rows]
        found = [ln for ln in lines if ln["found"]]
        kinds = {k: sum(ln["kind"] == k for ln in found) for k in ("SIN", "OSC")}
        ratios = np.array([ln["peak_ratio"] for ln in found])
        quartiles = "" if not found else (
            f"; measured peak/floor median {np.median(ratios):.1f} (range {ratios.min():.1f}-{ratios.max():.1f})")
        print(f"{pad}line found in {len(found)}/{len(lines)} seeds (SIN {kinds['SIN']}, OSC {kinds['OSC']})"
              f"{quartiles}; other lines reported: {sum(ln['others'] for ln in lines)}")
    picked = ", ".join(f"{m} x{c}" for m, c in sorted(models.items(), key=lambda kv: -kv[1]))
    print(f"{pad}models: {picked}  ({elapsed:.0f} s)", flush=True)
    return verdicts


def main(argv=None):
    args = sys.argv[1:] if argv is None else list(argv)
    seeds = int(args[0]) if args else SEEDS
    names = args[1:] or list(SETS)
    for name in names:
        if name not in SETS:
            raise SystemExit(f"unknown set {name!r}; choose from {', '.join(SETS)}")
    print(f"Noise terms through gyrolab.characterize, {seeds} seeds per set, dt = {DT} s unless said; truth N {TRUTH['N']} "
          f"deg/sqrt(h), B {TRUTH['B']} deg/h, K {TRUTH['K']} deg/h/sqrt(h) (L: the line's rms [deg/s], drawn per "
          "seed). Errors relative to the truth (worst |error|, mean signed, rms); sig: median stated sigma; in1/in2 over the seeds with a sigma; "
          "UL: seeds with an upper limit instead, share above the truth; cover: seeds whose 2-sigma interval "
          "or upper limit covers the truth")
    for name in names:
        print(f"{name:9s} {SETS[name].about} ({SETS[name].samples} samples at {1.0 / SETS[name].dt:g} Hz"
              + (f"; truth {SETS[name].truth}" if SETS[name].truth else "") + ")")
    print(f"{'set':9s} {'term':4s} {'truth':>7s} {'sig/val':>7s} {'worst':>7s} {'mean':>7s} {'rms':>7s} {'sig':>7s} {'in1':>5s} "
          f"{'in2':>5s} {'n_UL':>4s} {'UL>t':>5s} {'cover':>6s}  targets")
    verdicts = {}
    for name in names:
        t0 = time.perf_counter()
        rows = run_set(name, seeds)
        verdicts[name] = report(name, rows, time.perf_counter() - t0)
    print("summary: " + "; ".join(
        f"{name} {sum(v.values())}/{len(v)} PASS" + ("" if all(v.values()) else
                                                     f" (FAIL: {', '.join(k for k, ok in v.items() if not ok)})")
        for name, v in verdicts.items()), flush=True)
    return verdicts


if __name__ == "__main__":
    main()

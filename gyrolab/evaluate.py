"""Judging a compensated or filtered rate against a reference (the rate table's command).

The paper claims its compensation makes the rate-table measurements "more
accurate" without saying against what; gyrolab measures it against the table's
commanded rate: RMSE, the largest error, the mean error, and the lag a filter
adds on a ramp. :func:`q_tradeoff` shows how the Kalman filter's Q trades noise
for lag.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ._validate import as_samples, positive
from .errors import GyrolabError, InputError
from .kalman import kalman_filter

__all__ = ["TrackingError", "tracking_error", "estimate_lag", "q_tradeoff"]


@dataclass(frozen=True)
class TrackingError:
    """How far a rate estimate is from the reference.

    Attributes
    ----------
    rmse : float
        Root-mean-square error. [deg/s]
    max_abs : float
        Largest absolute error. [deg/s]
    mean : float
        Mean error (estimate - reference): a residual bias, or a lag on a ramp. [deg/s]
    std : float
        Standard deviation of the error about its mean: the noise left. [deg/s]
    lag : float or None
        Delay of a filter's output behind the filter's input
        (:func:`estimate_lag`); None for a series that is not a filter's output,
        or when the reference is constant (a delay is then unobservable). [s]
    """

    rmse: float
    max_abs: float
    mean: float
    std: float
    lag: float | None

    def as_dict(self):
        """The fields as a plain dict (for values files and tables)."""
        return asdict(self)


def _pair(estimate, reference):
    est = as_samples(estimate, "estimate", min_len=2)
    ref = as_samples(reference, "reference", min_len=2)
    if est.shape != ref.shape:
        raise InputError(
            f"estimate has {est.size} samples but reference has {ref.size}",
            "pass the same samples of both (e.g. the same phase of the run)",
        )
    return est, ref


def estimate_lag(estimate, reference, dt, max_lag=None):
    """Delay L of `estimate` behind `reference` that minimises the squared error.

    Finds L in [0, max_lag] minimising ``sum (estimate(t) - reference(t - L))^2``,
    with the reference linearly interpolated between samples, so sub-sample lags
    are resolved. For a steady first-order filter on a ramp this is the filter's
    time constant. A constant reference has no defined lag: 0 is returned.

    Between two whole-sample shifts the interpolated reference is linear in L,
    so the cost is a quadratic in L there: a grid of 201 lags brackets the
    minimum (narrowed by grids of 21 while it spans more than 8 samples),
    and the minimum is then computed exactly from the quadratics of the sample
    intervals in the bracket, not to a tolerance.

    Parameters
    ----------
    estimate, reference : array_like, shape (n,)
        Rate estimate and reference on the same time grid. [deg/s]
    dt : float
        Sample period. [s]
    max_lag : float, optional
        Longest lag searched; default three quarters of the record (the
        comparison then still rests on the last quarter). [s]

    Returns
    -------
    lag : float
        [s]
    """

    est, ref = _pair(estimate, reference)
    dt = positive(dt, "dt", "s")
    if np.ptp(ref) == 0:
        return 0.0
    t = np.arange(ref.size) * dt
    max_lag = 0.75 * t[-1] if max_lag is None else positive(max_lag, "max_lag", "s")
    if max_lag > 0.75 * t[-1]:
        raise GyrolabError(
            f"max_lag = {max_lag:g} s leaves under a quarter of the {t[-1]:g} s record to compare; "
            "pass at most three quarters of the record's duration"
        )

    def cost(lag):
        shifted = np.interp(t - lag, t, ref)
        keep = t - lag >= 0
        return float(np.mean((est[keep] - shifted[keep]) ** 2))

    lo, hi, points = 0.0, max_lag, 201
    while True:
        grid = np.linspace(lo, hi, points)
        points = 21  # the bracket, once found, is narrowed with fewer points
        costs = np.array([cost(g) for g in grid])
        k = int(np.argmin(costs))
        best = float(grid[k])
        lo, hi = float(grid[max(k - 1, 0)]), float(grid[min(k + 1, grid.size - 1)])
        if hi - lo <= 8 * dt:
            break
    # each sample interval [m dt, (m + 1) dt] of the bracket: the lag (m + s) dt, 0 < s < 1, keeps the
    # samples i > m, whose residual est_i - ref(t_i - L) = e_i + s d_i is linear in s
    candidates = [best, lo, hi]
    for m in range(int(lo // dt), int(hi // dt) + 1):
        e = est[m + 1:] - ref[1:ref.size - m]
        d = ref[1:ref.size - m] - ref[:ref.size - m - 1]
        dd = float(d @ d)
        if dd > 0:
            s_min = min(max(-float(e @ d) / dd, 0.0), 1.0)
            lag = (m + s_min) * dt
            if lo <= lag <= hi:
                candidates.append(lag)
        candidates.append(m * dt)  # a whole-sample shift keeps one sample more: its own cost
    candidates = [c for c in candidates if lo <= c <= hi]
    return float(min(candidates, key=cost))


def tracking_error(estimate, reference, dt, *, filter_input=None):
    """Error statistics of a rate estimate against the reference rate.

    The lag is measured between a filter's output and its own input, not against
    the reference: on a ramp a constant bias and a delay produce the same error,
    so only the filter's delay can be told apart.

    Parameters
    ----------
    estimate, reference : array_like, shape (n,)
        Rate estimate (raw, compensated or filtered) and the reference, e.g. the
        rate table's commanded rate. [deg/s]
    dt : float
        Sample period. [s]
    filter_input : array_like, shape (n,), optional
        What the filter that produced `estimate` was fed; give it to measure the
        filter's lag.

    Returns
    -------
    TrackingError
        RMSE, max, mean and std of the error [deg/s], and the lag [s] or None.
    """
    est, ref = _pair(estimate, reference)
    err = est - ref
    lag = None
    if filter_input is not None and np.ptp(ref) > 0:
        lag = estimate_lag(est, _pair(filter_input, ref)[0], dt)
    return TrackingError(
        rmse=float(np.sqrt(np.mean(err**2))),
        max_abs=float(np.max(np.abs(err))),
        mean=float(np.mean(err)),
        std=float(np.std(err)),
        lag=lag,
    )


def q_tradeoff(measured, reference, dt, r, qs, x0=None, p0=1.0):
    """Filter `measured` with each Q in `qs` and measure the error of each.

    The scalar filter's state is the rate itself (eq. 7 with Phi = 1), so a
    small Q says the rate hardly changes: it smooths the noise well but lags a
    ramp; a large Q follows the ramp but passes the noise. This function puts a
    number on that trade.

    Parameters
    ----------
    measured, reference : array_like, shape (n,)
        Measured (compensated) rate and the reference. [deg/s]
    dt : float
        Sample period. [s]
    r : float
        Measurement noise variance R. [(deg/s)^2]
    qs : sequence of float
        Process noise variances Q to try. [(deg/s)^2]
    x0, p0
        Filter start, as for :func:`gyrolab.kalman.kalman_filter`.

    Returns
    -------
    rows : list of dict
        One per Q: ``q``, the steady ``gain``, and the :class:`TrackingError` fields.
    """
    rows = []
    for q in qs:
        res = kalman_filter(measured, q, r, x0=x0, p0=p0)
        row = {"q": float(q), "gain": float(res.gain[-1])}
        row.update(tracking_error(res.estimate, reference, dt, filter_input=measured).as_dict())
        rows.append(row)
    return rows

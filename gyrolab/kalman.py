"""The paper's scalar Kalman filter (eqs. 7-12) and its offline RTS smoother.

The paper models one gyro axis's rate (after removing the constant zero-offset)
as a random walk observed in white noise (eq. 7):

    x_n = Phi * x_{n-1} + w_{n-1},    y_n = C * x_n + v_n,
    Cov(w) = Q,  Cov(v) = R,

with ``Phi = 1`` and ``C = 1``; this module fixes both to 1 (it is the paper's
scalar filter, not a general one). For every measurement the filter predicts and
then updates:

- (8)  ``x_pred = x_hat_{n-1}``
- (10) ``P_pred = P_{n-1} + Q``
- (11) ``K_n = P_pred / (P_pred + R)``
- (9)  ``x_hat_n = x_pred + K_n * (y_n - x_pred)``
- (12) ``P_n = (1 - K_n) * P_pred``, evaluated as ``K_n * R`` (the same number
  in exact arithmetic, without the cancellation of ``1 - K_n`` when K_n -> 1).

Why it is fast: the variance/gain sequence (eqs. 10-12) does not depend on the
data. It is a scalar Riccati recursion that converges to the algebraic Riccati
solution (:func:`steady_state`) and, in floating point, reaches a fixed point
after a transient of about ``15 / sqrt(Q/R)`` steps when Q << R (15 200 steps
at Q/R = 1e-6). The module runs that recursion once, only until it settles,
fills the rest of the gain and variance arrays with the settled values, and then
applies eq. 9 with the precomputed gains in one loop, compiled by numba for
records of 4096 samples or more (:mod:`gyrolab._jit`; interpreted below, with the
same results): no covariance update per sample, and the same floating-point
operations as the per-step recursion, so the result equals it exactly (the
tests compare with filterpy to 1e-12). The backward (RTS) pass is treated the
same way. When ``Q/R`` is so small that the gain never settles within the
record, the recursion simply runs to the end.

Public functions: :func:`kalman_filter`, :func:`rts_smoother`,
:func:`steady_state`, :func:`equivalent_lowpass`, and
the single steps :func:`predict` and :func:`update` on floats (filterpy's
``filterpy.kalman.predict`` / ``update`` in one dimension), for a filter
written out by hand: a loop of them gives :func:`kalman_filter`'s numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ._jit import kernel
from ._validate import as_samples, nonnegative, positive
from .errors import GyrolabError

__all__ = [
    "KalmanResult",
    "SmootherResult",
    "SteadyState",
    "LowPass",
    "kalman_filter",
    "rts_smoother",
    "steady_state",
    "equivalent_lowpass",
    "predict",
    "update",
]

# --------------------------------------------------------------------- results


@dataclass(frozen=True, eq=False)
class KalmanResult:
    """Output of :func:`kalman_filter`. Arrays are read-only; copy to modify.

    Attributes
    ----------
    estimate : ndarray, shape (n,)
        x_hat_n, the filtered rate after each measurement (eq. 9). [deg/s]
    variance : ndarray, shape (n,)
        P_n, the posterior variance (eq. 12). [(deg/s)^2]
    gain : ndarray, shape (n,)
        K_n, the Kalman gain (eq. 11). [1]
    prior_variance : ndarray, shape (n,)
        P_pred_n, the predicted variance (eq. 10). [(deg/s)^2]
    q : float
        Process noise variance Q per step. [(deg/s)^2]
    r : float
        Measurement noise variance R. [(deg/s)^2]
    x0 : float
        State before the first measurement. [deg/s]
    p0 : float
        Variance before the first measurement. [(deg/s)^2]
    steady_gain : float
        K of the algebraic Riccati equation (:func:`steady_state`), the limit of
        ``gain``. [1]
    steady_variance : float
        Posterior P of the algebraic Riccati equation. [(deg/s)^2]
    settle_index : int
        First index from which ``gain`` no longer changes: the recursion has
        reached its floating-point fixed point. That point is where one step's
        contraction, ``(1 - K)^2``, no longer beats rounding, so it agrees
        with `steady_gain` to about ``eps / (2 K)`` relative (measured:
        1e-15 at Q/R = 1e-2, 1e-13 at 1e-6, 1e-12 at 1e-8). Equal to n when
        the gain is still changing at the last sample.
    """

    estimate: np.ndarray
    variance: np.ndarray
    gain: np.ndarray
    prior_variance: np.ndarray
    q: float
    r: float
    x0: float
    p0: float
    steady_gain: float
    steady_variance: float
    settle_index: int


@dataclass(frozen=True, eq=False)
class SmootherResult:
    """Output of :func:`rts_smoother`. Arrays are read-only; copy to modify.

    Attributes
    ----------
    estimate : ndarray, shape (n,)
        Smoothed rate, the estimate given every measurement. [deg/s]
    variance : ndarray, shape (n,)
        Smoothed variance. [(deg/s)^2]
    gain : ndarray, shape (n,)
        Smoother gain ``G_k = P_k / (P_k + Q)``; the last is 0 (no later
        sample), as in filterpy's ``rts_smoother``. [1]
    filtered : KalmanResult
        The forward pass it was computed from.
    """

    estimate: np.ndarray
    variance: np.ndarray
    gain: np.ndarray
    filtered: KalmanResult


class SteadyState(NamedTuple):
    """Solution of the scalar algebraic Riccati equation (see :func:`steady_state`)."""

    gain: float
    prior_variance: float
    posterior_variance: float


class LowPass(NamedTuple):
    """The steady filter seen as a first-order low-pass (see :func:`equivalent_lowpass`)."""

    gain: float
    time_constant: float
    cutoff: float
    ramp_lag: float


# ------------------------------------------------------------------ validation


def _check_qr(q, r):
    try:
        q = positive(q, "q", "(deg/s)^2 per step")
    except GyrolabError as err:
        raise GyrolabError(
            f"{err}; with q = 0 the gain decays to 0 and the filter freezes on its first "
            "estimate, any q > 0 makes it converge to a positive steady gain "
            "(gyrolab.tuning.noise_to_qr derives q from the Allan fit)"
        ) from None
    try:
        r = positive(r, "r", "(deg/s)^2")
    except GyrolabError as err:
        raise GyrolabError(
            f"{err}; r is the measurement-noise variance per sample, N^2 / dt "
            "(gyrolab.tuning.noise_to_qr)"
        ) from None
    return q, r


def _check_start(y, x0, p0):
    p0 = nonnegative(p0, "p0", "(deg/s)^2")
    if x0 is None:
        return float(y[0]), p0
    try:
        x0f = float(x0)
    except (TypeError, ValueError):
        raise GyrolabError(
            f"x0 must be a number [deg/s] or None, got {x0!r}; "
            "pass None to start from the first measurement"
        ) from None
    if not math.isfinite(x0f):
        raise GyrolabError(
            f"x0 must be finite [deg/s], got {x0!r}; "
            "pass None to start from the first measurement"
        )
    return x0f, p0


def _readonly(*arrays):
    for a in arrays:
        a.flags.writeable = False


# ------------------------------------------------------------------- recursion


@kernel()
def _riccati_kernel(q, r, p0, pp, k, p):
    n = k.size
    pv = p0
    p_prev = np.nan
    p_prev2 = np.nan
    for i in range(n):
        ppi = pv + q
        ki = ppi / (ppi + r)
        pv = ki * r
        pp[i] = ppi
        k[i] = ki
        p[i] = pv
        if pv == p_prev or pv == p_prev2:
            j = i
            while j > 0 and k[j - 1] == ki:
                j -= 1
            return i + 1, j
        p_prev2 = p_prev
        p_prev = pv
    return n, n


@kernel()
def _update_kernel(y, k, x, out):
    for i in range(out.size):
        x = x + k[i] * (y[i] - x)
        out[i] = x
    return x


@kernel()
def _backward_variance_kernel(p, g, q, ps, out):
    for j in range(out.size - 1, -1, -1):
        ps = p[j] + g[j] * (ps - (p[j] + q)) * g[j]
        out[j] = ps
    return ps


@kernel()
def _backward_estimate_kernel(x, g, xs, out):
    for j in range(out.size - 1, -1, -1):
        xs = x[j] + g[j] * (xs - x[j])
        out[j] = xs
    return xs


def _riccati(q, r, p0, n):
    """Run eqs. 10-12 until the gain stops changing or n steps are done.

    Returns arrays ``pp, k, p`` (prior variance, gain, posterior variance) of
    length n, filled by the recursion up to ``m`` steps and with the settled
    values after, and ``settle``: the first index from which the gain is
    constant, or ``n`` if it never settles. A floating-point 2-cycle (the gain
    alternating between two neighbouring doubles) counts as settled; the
    constant then differs from the per-step value by one unit in the last place
    at every other sample. The loop is compiled (numba) on long records, so a gain that needs
    10^5 steps to settle (small q/r) costs milliseconds, not seconds.
    """
    pp, k, p = np.empty(n), np.empty(n), np.empty(n)
    m, settle = _riccati_kernel.run(n, q, r, p0, pp, k, p)
    pp[m:], k[m:], p[m:] = pp[m - 1], k[m - 1], p[m - 1]
    return pp, k, p, settle


def _forward(y, q, r, x0, p0):
    """Filter `y`; returns (estimate, variance, gain, prior_variance, settle)."""
    n = y.size
    prior, gain, variance, settle = _riccati(q, r, p0, n)
    # eq. 9 as written, one step per sample with the precomputed gain
    est = np.empty(n)
    _update_kernel.run(n, y, gain, x0, est)
    return est, variance, gain, prior, settle


# ---------------------------------------------------------------------- public


def predict(x, P, F=1.0, Q=0.0):
    """One prediction step (eqs. 8 and 10) on floats: the prior of the next sample.

    The one-dimensional case of filterpy's ``filterpy.kalman.predict(x, P, F,
    Q)`` (without its control input and fading memory)::

        x_pred = F x,    P_pred = F P F + Q.

    With the paper's ``F = Phi = 1`` this is eq. 8 (``x_pred = x_hat``) and eq.
    10 (``P_pred = P + Q``), the same floating-point operations as
    :func:`kalman_filter`.

    Parameters
    ----------
    x : float
        State estimate x_hat_{n-1}. [deg/s]
    P : float
        Its variance P_{n-1}, >= 0. [(deg/s)^2]
    F : float
        State transition Phi; the paper's is 1. [1]
    Q : float
        Process noise variance per step, >= 0. [(deg/s)^2 per step]

    Returns
    -------
    x : float
        Prior state x_pred. [deg/s]
    P : float
        Prior variance P_pred. [(deg/s)^2]

    Examples
    --------
    >>> predict(2.0, 0.5, Q=0.1)
    (2.0, 0.6)
    """
    x, P, F = _finite(x, "x", "deg/s"), nonnegative(P, "P", "(deg/s)^2"), _finite(F, "F", "1")
    Q = nonnegative(Q, "Q", "(deg/s)^2 per step")
    return F * x, F * P * F + Q


def update(x, P, z, R, H=1.0):
    """One measurement update (eqs. 11, 9 and 12) on floats: the posterior.

    The one-dimensional case of filterpy's ``filterpy.kalman.update(x, P, z, R,
    H)``, returning ``(x, P)``::

        S = H P H + R,    K = P H / S,
        x_hat = x + K (z - H x),    P_post = (1 - K H) P.

    ``P_post`` is evaluated as ``K R / H`` (equal to ``(1 - K H) P`` in exact
    arithmetic, without the cancellation of ``1 - K H`` when K H -> 1); with
    the paper's ``H = C = 1`` that is ``K R``, the operation
    :func:`kalman_filter` uses. filterpy evaluates the Joseph form
    ``(1 - K H)^2 P + K^2 R``, the same number to rounding. With ``H = 0`` the
    measurement carries no information and ``(x, P)`` come back unchanged.

    Parameters
    ----------
    x : float
        Prior state x_pred. [deg/s]
    P : float
        Prior variance P_pred, >= 0. [(deg/s)^2]
    z : float
        The measurement y_n. [deg/s]
    R : float
        Measurement noise variance, > 0. [(deg/s)^2]
    H : float
        Measurement matrix C; the paper's is 1. [1]

    Returns
    -------
    x : float
        Posterior state x_hat_n. [deg/s]
    P : float
        Posterior variance P_n. [(deg/s)^2]

    Examples
    --------
    >>> update(0.0, 1.0, z=1.0, R=1.0)
    (0.5, 0.5)
    """
    x, P = _finite(x, "x", "deg/s"), nonnegative(P, "P", "(deg/s)^2")
    z, R, H = _finite(z, "z", "deg/s"), positive(R, "R", "(deg/s)^2"), _finite(H, "H", "1")
    if H == 0.0:
        return x, P
    k = P * H / (H * P * H + R)  # eq. 11
    return x + k * (z - H * x), k * R / H  # eqs. 9 and 12


def _finite(value, name, unit):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise GyrolabError(f"{name} must be a number [{unit}], got {value!r}") from None
    if not math.isfinite(v):
        raise GyrolabError(f"{name} must be finite [{unit}], got {value!r}")
    return v


def kalman_filter(measurements, q, r, x0=None, p0=1.0):
    """The paper's scalar Kalman filter (eqs. 7-12), Phi = C = 1.

    For each measurement it predicts (eqs. 8, 10), then updates (eqs. 11, 9,
    12), starting from ``(x0, p0)``: the convention of filterpy's
    ``KalmanFilter.batch_filter``. The result equals the per-step recursion;
    the gains are computed once, only until they settle, and applied in one
    loop (see the module's docstring).

    Parameters
    ----------
    measurements : array_like, shape (n,)
        y_n, the measured rate, one axis. [deg/s]
    q : float
        Q, variance of the state's random-walk increment per sample (eq. 7).
        Must be > 0: with Q = 0 the gain decays to 0 like 1/n and the filter
        freezes on its early estimate; any Q > 0 makes the Riccati recursion
        converge to a positive steady gain. :func:`gyrolab.tuning.noise_to_qr` derives it
        from Allan-variance noise terms. [(deg/s)^2 per step]
    r : float
        R, variance of the measurement noise (eq. 7), > 0. [(deg/s)^2]
    x0 : float or None
        State before the first measurement. None (the default) takes the first
        measurement: this is what the paper's ``K_0 = 1`` amounts to, the first
        estimate equals the first measurement (``gain[0]`` is still
        ``(p0 + q) / (p0 + q + r)``, but the first innovation is 0). [deg/s]
    p0 : float
        P_0, variance before the first measurement, >= 0; the paper's is 1.
        [(deg/s)^2]

    Returns
    -------
    KalmanResult
        estimate, variance, gain and prior_variance per sample, plus q, r, x0,
        p0, the steady gain and variance and the index where the gain settles.

    Raises
    ------
    InputError
        If `measurements` is empty, not 1-D or holds NaN/inf.
    GyrolabError
        If q <= 0, r <= 0, p0 < 0 or x0 is not finite.

    See Also
    --------
    steady_state, equivalent_lowpass : the settled filter in closed form.
    rts_smoother : the offline, lag-free counterpart.

    Examples
    --------
    >>> import numpy as np
    >>> y = 5.0 + np.random.default_rng(0).normal(0.0, 0.1, 1000)
    >>> res = kalman_filter(y, q=1e-4, r=1e-2)
    >>> round(res.steady_gain, 4)
    0.0951
    """
    y = as_samples(measurements, "measurements")
    q, r = _check_qr(q, r)
    x0, p0 = _check_start(y, x0, p0)
    est, var, gain, prior, settle = _forward(y, q, r, x0, p0)
    ss = steady_state(q, r)
    _readonly(est, var, gain, prior)
    return KalmanResult(
        estimate=est,
        variance=var,
        gain=gain,
        prior_variance=prior,
        q=q,
        r=r,
        x0=x0,
        p0=p0,
        steady_gain=ss.gain,
        steady_variance=ss.posterior_variance,
        settle_index=int(settle),
    )


def rts_smoother(measurements, q, r, x0=None, p0=1.0):
    """Offline Rauch-Tung-Striebel smoother for the paper's model (eq. 7).

    Runs :func:`kalman_filter` forward, then the RTS backward pass (Rauch, Tung
    & Striebel 1965; Simon, *Optimal State Estimation*, 2006, sec. 9.4.2), with
    Phi = 1, exactly as filterpy's ``KalmanFilter.rts_smoother``: for
    ``k = n-2 .. 0``

        P_pred = P_k + Q,    G_k = P_k / P_pred,
        xs_k = x_k + G_k (xs_{k+1} - x_k),
        Ps_k = P_k + G_k^2 (Ps_{k+1} - P_pred),

    from ``xs_{n-1} = x_{n-1}``, ``Ps_{n-1} = P_{n-1}``. Each estimate uses
    the whole record, so the smoother has no lag (unlike the filter, see
    :func:`equivalent_lowpass`) but cannot run in real time. The backward gain
    is data-independent and constant wherever the forward gain has settled; the
    backward pass applies the precomputed gains in one loop.

    It takes the measurements, not a :class:`KalmanResult`, so the forward
    pass it relies on is always the matching one; that pass is returned as
    ``filtered``.

    Parameters
    ----------
    measurements : array_like, shape (n,)
        y_n, the measured rate, one axis. [deg/s]
    q : float
        Q, state increment variance per sample, > 0. [(deg/s)^2 per step]
    r : float
        R, measurement noise variance, > 0. [(deg/s)^2]
    x0 : float or None
        State before the first measurement; None takes the first
        measurement, as in :func:`kalman_filter`. [deg/s]
    p0 : float
        Variance before the first measurement, >= 0. [(deg/s)^2]

    Returns
    -------
    SmootherResult
        estimate, variance and gain per sample, and the forward KalmanResult.

    Raises
    ------
    InputError, GyrolabError
        As :func:`kalman_filter`.
    """
    filt = kalman_filter(measurements, q, r, x0=x0, p0=p0)
    x, p = filt.estimate, filt.variance
    n = x.size
    s = min(filt.settle_index, n)

    # Smoother gain: P_k / (P_k + Q) for k < n-1, constant where P is (k >= s).
    gain = np.empty(n)
    gain[n - 1] = 0.0
    t = min(s, n - 1)
    gain[:t] = p[:t] / (p[:t] + q)
    if t < n - 1:
        gain[t : n - 1] = p[t] / (p[t] + q)

    # Smoothed variance, backward: data-independent. In the steady region
    # (k >= s) iterate until the floating-point fixed point (or 2-cycle), then
    # fill; below s, step by step.
    var = np.empty(n)
    var[n - 1] = p[n - 1]
    ps = float(p[n - 1])
    k = n - 2
    if k >= s:
        pk = float(p[s])
        ppk = pk + q
        g = float(gain[s])
        prev = prev2 = math.nan
        while k >= s:
            ps = pk + g * (ps - ppk) * g
            var[k] = ps
            if ps == prev or ps == prev2:
                var[s:k] = ps
                k = s - 1
                break
            prev2, prev = prev, ps
            k -= 1
    if k >= 0:
        _backward_variance_kernel.run(n, p, gain, q, ps, var[: k + 1])

    # Smoothed estimate, backward: xs_k = x_k + G_k (xs_{k+1} - x_k), one
    # step per sample with the precomputed gains.
    est = np.empty(n)
    est[n - 1] = x[n - 1]
    if n > 1:
        _backward_estimate_kernel.run(n, x, gain, float(x[n - 1]), est[: n - 1])

    _readonly(est, var, gain)
    return SmootherResult(estimate=est, variance=var, gain=gain, filtered=filt)


def steady_state(q, r):
    """Steady gain and variances of the scalar filter: the algebraic Riccati equation.

    With Phi = C = 1 the recursion of eqs. 10-12 converges, for any P_0 >= 0,
    to the positive root of ``P_pred^2 - Q P_pred - Q R = 0``:

        P_pred = (Q + sqrt(Q^2 + 4 Q R)) / 2,
        K = P_pred / (P_pred + R),
        P = (1 - K) P_pred = K R.

    For Q << R, ``K ~ sqrt(Q/R)``.

    Parameters
    ----------
    q : float
        Q, state increment variance per sample, > 0. [(deg/s)^2 per step]
    r : float
        R, measurement noise variance, > 0. [(deg/s)^2]

    Returns
    -------
    SteadyState
        Named tuple ``(gain, prior_variance, posterior_variance)``:
        K [1], P_pred [(deg/s)^2], P [(deg/s)^2].
    """
    q, r = _check_qr(q, r)
    pp = 0.5 * (q + math.sqrt(q * q + 4.0 * q * r))
    k = pp / (pp + r)
    return SteadyState(gain=k, prior_variance=pp, posterior_variance=k * r)


def equivalent_lowpass(q, r, dt):
    """The settled filter as a first-order low-pass: time constant, cut-off, lag.

    Once the gain has settled at K (:func:`steady_state`), eq. 9 is the
    exponential smoother ``x_n = (1 - K) x_{n-1} + K y_n``, transfer function
    ``H(z) = K / (1 - (1 - K) z^-1)``. Then

    - time constant: its impulse response ``K (1 - K)^n`` decays as
      ``exp(-n dt / tau)``, ``tau = -dt / ln(1 - K)`` (about ``dt / K`` for
      small K);
    - -3 dB cut-off: ``|H(e^{jw})|^2 = 1/2`` at
      ``cos w = (1 + (1 - K)^2 - 2 K^2) / (2 (1 - K))``, ``f_c = w / (2 pi dt)``;
      inf when the filter attenuates less than 3 dB up to Nyquist
      (``K >= 2 (sqrt(2) - 1) = 0.83``);
    - ramp lag: fed a ramp of slope s, its output settles to the ramp delayed
      by ``(1 - K) / K`` samples (its group delay at DC), i.e. it reads
      ``s * ramp_lag`` low with ``ramp_lag = dt (1 - K) / K``. On the paper's
      rate table (0 to 60 deg/s in 100 s, s = 0.6 deg/s^2) that is the rate
      error the filter adds during the acceleration.

    Parameters
    ----------
    q : float
        Q, state increment variance per sample, > 0. [(deg/s)^2 per step]
    r : float
        R, measurement noise variance, > 0. [(deg/s)^2]
    dt : float
        Sample period, > 0. [s]

    Returns
    -------
    LowPass
        Named tuple ``(gain, time_constant, cutoff, ramp_lag)``: K [1],
        tau [s], f_c [Hz], ramp lag [s].
    """
    dt = positive(dt, "dt", "s")
    k = steady_state(q, r).gain
    a = 1.0 - k
    tau = -dt / math.log1p(-k) if k < 1.0 else 0.0
    cos_w = (1.0 + a * a - 2.0 * k * k) / (2.0 * a) if a > 0.0 else -math.inf
    cutoff = math.acos(cos_w) / (2.0 * math.pi * dt) if cos_w >= -1.0 else math.inf
    return LowPass(gain=k, time_constant=tau, cutoff=cutoff, ramp_lag=dt * a / k)

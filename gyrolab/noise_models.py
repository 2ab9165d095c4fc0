"""Gyro noise components, their exact Allan variances and the covariance of the estimated ones.

Every component is described by one function: the generalised covariance
``G(h)`` of the *angle* (the integrated rate, ``X(t) = int_0^t omega``), so that
for any two contrasts ``sum_p alpha_p X(t_p)`` and ``sum_q beta_q X(s_q)`` whose
weights annihilate constants and straight lines (as the second differences of the
Allan variance do) ``Cov = sum_pq alpha_p beta_q G(t_p - s_q)`` (Matheron's
intrinsic random functions; for white rate noise this is the familiar
``G = -D/2`` with the structure function ``D(h) = E[(X(t+h) - X(t))^2]``). Two
things follow from G alone:

- the mean of the overlapping Allan variance at ``tau = m dt``,
  ``E[sigma^2(tau)] = (6 G(0) - 8 G(tau) + 2 G(2 tau)) / (2 tau^2)`` (eq. 1 below);
- the covariance of two estimated Allan variances (eq. 2 below), because each is
  the mean of the squares of a Gaussian filtered sequence.

Components (IEEE Std 952-1997 Annex C; coefficients ``a`` are the variances the
fit estimates, rate in [u] = e.g. deg/s):

====== ================================ ============================== ==========================
kind   process                          G(h)                            E sigma^2(tau)
====== ================================ ============================== ==========================
``Q``  angle quantisation, white angle  ``a [h = 0]``, a = Q^2 [u^2 s^2] ``3 a / tau^2``
``N``  white rate (ARW), PSD N^2        ``-a |h| / 2``, a = N^2           ``a / tau``
``B``  flicker rate, PSD B^2/(2 pi f)   ``a h^2 ln|h| / (2 pi)``          ``(2 ln 2 / pi) a``
``K``  random-walk rate, PSD K^2/(2pi f)^2 ``a |h|^3 / 12``               ``a tau / 3``
``R``  rate ramp (deterministic)        (none: adds no variance)        ``a tau^2 / 2``
``GM`` first-order Gauss-Markov, var a, (eq. 3)                         (from eq. 1)
       correlation time T [s]
``LP`` white noise N_f^2 through a      (eq. 4)                         -> a / tau for tau >> T
       first-order low-pass of time
       constant T [s]
``SIN`` sinusoid of rms a^(1/2) at f0   (eq. 5), rho = 1                (eq. 6)
       [Hz], random phase (IEEE 952
       C.2.6's sinusoidal noise)
``OSC`` stochastic oscillator: a line   (eq. 5)                         (from eq. 1)
       at f0 [Hz] of FWHM 1/(pi T)
       [Hz], variance a (a wandering
       or damped line)
====== ================================ ============================== ==========================

Lines (``SIN``, ``OSC``) are the real part of the complex AR(1) sequence
``z_k = rho e^(i theta) z_(k-1) + e_k``, ``theta = 2 pi f0 dt``, ``rho = exp(-dt/T)``:
rate autocovariance ``a rho^|k| cos(theta k)``, a Lorentzian line of FWHM
``1/(pi T)`` at f0 for the oscillator and, with ``rho = 1``, a sinusoid of rms
``sqrt(a)`` and random phase. With ``phi = rho e^(i theta)`` and ``x = |h| / dt``
the sum of n samples has the GM form with a complex phi, so

    G(h) = -(dt^2 a / 2) Re[x (1 + phi) / (1 - phi) + 2 phi^(x+1) / (1 - phi)^2]      (eq. 5)

(its constant dropped), whose mean Allan variance for the sinusoid is IEEE Std
952's ``Omega0^2 (sin^2(pi f0 tau) / (pi f0 tau))^2`` for the point-sampled
record, ``Omega0 = sqrt(2 a)`` its peak:

    E sigma^2(tau) = 2 a sin^4(pi f0 tau) / (m^2 sin^2(pi f0 dt)),  m = tau / dt     (eq. 6)

(the continuous-time form with Omega0 / sinc(f0 dt) in place of Omega0). A line's
frequency and width are measured in the spectrum (:mod:`gyrolab.lines`), not
fitted: the octave Allan variances barely constrain them; its variance a is a
coefficient like B's. In eq. 2 the line's oscillating part ``phi^x`` enters the
exactly-summed pairs only: beyond them its contrast oscillates against smooth
ones (its cross terms average out) and its share of the variance falls as
1 / tau^2, like Q's; its smooth part (the ``x`` term, a white-noise level) enters
every pair. Beyond the filters' overlap every lag sees the oscillating part
alone, ``c_ab = -Re(beta phi^d) / (2 m_a m_b)`` at d lags past it on either side,
``beta = phi (1 - phi^m_a)^2 (1 - phi^m_b)^2 / (1 - phi)^2``: the oscillator's own
variance there and its covariance with another line (primed),

    sum_d n_ab(k_d) Re(beta phi^d) Re(beta' phi'^d) / (2 m_a m_b)^2                    (eq. 7)

is summed lag by lag (while ``(rho rho')^d > 1e-8``), and so are its cross
terms with the other lines; its cross terms there with the long-memory
components oscillate against smooth ones and are left out. The
sinusoid's amplitude is not random, so the square of its own contrast, which a
Gaussian line of zero width would give as variance that never averages down, is
left out of eq. 2 (its cross terms with the noise stay).

The flicker and random-walk forms are those of interval-averaged continuous
processes, which gyrolab's simulator produces exactly; ``GM`` and ``LP`` are the
discrete AR(1) sequence ``y_k = phi y_{k-1} + e_k``, ``phi = exp(-dt/T)``, exactly:
its rate autocovariance ``a phi^|k|`` gives the variance of a sum of n samples
``V(n) = a [n (1+phi)/(1-phi) - 2 phi (1 - phi^n)/(1-phi)^2]`` and
``G(h) = -dt^2 V(|h|/dt) / 2`` (eq. 3), rewritten without its quadratic part
(which every contrast annihilates) so that long correlation times lose no
precision. ``LP`` is the same AR(1) with ``a = N_f^2 (1-phi) / ((1+phi) dt)``,
i.e. white noise of level N_f through ``y_k = phi y_{k-1} + (1-phi) x_k``: the
sensor's DLPF, whose Allan variance tends to ``N_f^2 / tau`` (eq. 4).

Covariance (eq. 2). The overlapping estimate at cluster size m is
``hat sigma^2(m) = (1/T_m) sum_{i<T_m} z_{m,i}^2`` with ``T_m = n - 2m + 1`` and
``z_{m,i} = (X_{i+2m} - 2 X_{i+m} + X_i) / (sqrt 2 tau)``. For a Gaussian process
``Cov(z^2, w^2) = 2 Cov(z, w)^2`` (Isserlis), so, exactly for the finite record,

    Cov(hat sigma^2(m_a), hat sigma^2(m_b))
        = 2 / (T_a T_b) sum_k n_ab(k) c_ab(k)^2,
    c_ab(k) = Cov(z_{a,i}, z_{b,i+k}) = sum_pq alpha_p alpha_q G(k dt + q tau_b - p tau_a) / (2 tau_a tau_b),

with ``alpha = (1, -2, 1)`` and ``n_ab(k)`` the number of index pairs (i, i + k)
inside both sums. This is the time-domain (Parseval) form of Percival & Walden
(2000, ch. 8)'s ``2/M int |H_a(f)|^2 |H_b(f)|^2 S(f)^2 df``, with the finite
number of terms kept exactly. The sum over k is evaluated exactly term by term
where the filters are short (``2 (m_a + m_b) <= EXACT_LAGS``) and otherwise by
Gauss-Legendre quadrature of the piecewise-smooth summand on panels that break
at every kink of c_ab (the lags ``p m_a - q m_b``) and at the kinks of n_ab, graded
towards them; long-memory components (B, GM, LP) add their tails up to the ends of
the record. Q's delta-shaped G only enters the exactly-summed pairs (beyond them
its share of the variance is below (3 Q^2 / tau^2) / (N^2 / tau) ~ 1e-3 of N's
for any real gyro) and R, deterministic, enters none. ``tests/test_gmm.py``
checks eq. 2 against the empirical covariance of simulated records.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from ._lazy import lazy_import
from .units import FLICKER_FLOOR, LINE_KINDS  # lines: a variance and a fixed, measured LineShape

_gmm_kernels = lazy_import("gyrolab._gmm_kernels")  # numba: at the first covariance or timed mean

__all__ = [
    "KINDS",
    "LINEAR_KINDS",
    "TIMED_KINDS",
    "LINE_KINDS",
    "LineShape",
    "line_white_level",
    "EXACT_LAGS",
    "generalised_covariance",
    "mean_avar",
    "avar_covariance",
    "CovarianceGrid",
]

#: Every component kind (see the module docstring).
KINDS = ("Q", "N", "B", "K", "R", "GM", "LP", "SIN", "OSC")
#: Kinds whose Allan variance is a power law with a fixed shape (one coefficient).
LINEAR_KINDS = ("Q", "N", "B", "K", "R")
#: Kinds with a time constant T [s] besides their coefficient.
TIMED_KINDS = ("GM", "LP")
#: Pairs whose two filters span at most this many lags are summed exactly.
EXACT_LAGS = 512

_ALPHA = np.array([1.0, -2.0, 1.0])
_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)
_GRADE = 8.0  # panel widths grow by this factor away from each kink
_TAIL_GROWTH = 4.0  # and by this factor along the long-memory tails
_LONG_MEMORY = ("B", "GM", "LP")


def _e3(z):
    """exp(-z) - 1 + z - z^2/2 for z >= 0, without cancellation (Taylor series below 0.1)."""
    z = np.asarray(z, dtype=np.float64)
    out = np.empty_like(z)
    small = z < 0.1
    zs = z[small]
    out[small] = zs**3 * (-1.0 / 6.0 + zs * (1.0 / 24.0 + zs * (-1.0 / 120.0 + zs * (1.0 / 720.0 + zs * (
        -1.0 / 5040.0 + zs / 40320.0)))))
    zl = z[~small]
    out[~small] = np.expm1(-zl) + zl - 0.5 * zl * zl
    return out


def _ar1_parts(dt, tc):
    """(phi, 1 - phi, c1 = 1 - phi^2 - 2 phi u) for u = dt/tc, all without cancellation."""
    u = dt / tc
    phi = math.exp(-u)
    one_minus = -math.expm1(-u)
    if u < 1e-3:
        c1 = u**3 / 3.0 - u**4 / 3.0 + 11.0 * u**5 / 60.0 - 13.0 * u**6 / 180.0
    else:
        c1 = -math.expm1(-2.0 * u) - 2.0 * u * phi
    return phi, one_minus, c1


@dataclass(frozen=True)
class LineShape:
    """Where a spectral line sits and how wide it is (a ``SIN`` or ``OSC`` component's fixed shape).

    Attributes
    ----------
    frequency : float
        Centre frequency f0. [Hz]
    time_constant : float or None
        Damping time T of the oscillator, FWHM ``1 / (pi T)`` [Hz]; None for a
        sinusoid (``SIN``). [s]
    """

    frequency: float
    time_constant: float | None = None

    def phi(self, dt):
        """The complex AR(1) coefficient ``rho e^(i 2 pi f0 dt)`` of eq. 5."""
        rho = 1.0 if self.time_constant is None else math.exp(-dt / self.time_constant)
        return rho * complex(math.cos(2.0 * math.pi * self.frequency * dt), math.sin(2.0 * math.pi * self.frequency * dt))


def _line_parts(shape, dt):
    """(slope of G's |h| part per unit coefficient [s], phi, 1 / (1 - phi)^2) of eq. 5."""
    phi = shape.phi(dt)
    slope = -0.5 * dt * ((1.0 + phi) / (1.0 - phi)).real
    return slope, phi, 1.0 / (1.0 - phi) ** 2


def line_white_level(shape, dt):
    """The white-noise level N^2 [u^2 s] a line of unit variance adds at long cluster times: eq. 5's |h| part,
    ``dt Re[(1 + phi) / (1 - phi)]`` (0 for a sinusoid); its Allan variance tends to this over tau."""
    return -2.0 * _line_parts(shape, dt)[0]


def _line_g(shape, h, dt):
    """Eq. 5 per unit coefficient at lags h [s]."""
    h = np.abs(np.asarray(h, dtype=np.float64))
    slope, phi, inv2 = _line_parts(shape, dt)
    return slope * h - dt * dt * (phi * inv2 * np.exp(np.log(phi) * (h / dt))).real


def generalised_covariance(kind, a, h, dt, tc=None):
    """Generalised covariance G(h) of the angle for one noise component (module docstring's table).

    Parameters
    ----------
    kind : {"Q", "N", "B", "K", "R", "GM", "LP", "SIN", "OSC"}
    a : float
        The component's coefficient: Q^2 [u^2 s^2], N^2 [u^2 s], B^2 [u^2],
        K^2 [u^2 / s], R^2 [u^2 / s^2], GM variance [u^2], LP white level
        N_f^2 [u^2 s], a line's variance (its rms squared) [u^2] (u: the
        rate's unit).
    h : array_like
        Lags. [s]
    dt : float
        Sample period. [s]
    tc : float or LineShape, optional
        Correlation time of GM, time constant of LP [s]; a line's
        :class:`LineShape`.

    Returns
    -------
    ndarray
        G(h) up to a quadratic polynomial in h (which contrasts annihilate). [u^2 s^2]
    """
    h = np.abs(np.asarray(h, dtype=np.float64))
    if kind == "N":
        return -0.5 * a * h
    if kind == "B":
        out = np.zeros_like(h)
        pos = h > 0
        out[pos] = a / (2.0 * math.pi) * h[pos] ** 2 * np.log(h[pos])
        return out
    if kind == "K":
        return a * h**3 / 12.0
    if kind == "Q":
        return np.where(h < 0.5 * dt, a, 0.0)
    if kind == "R":
        return np.zeros_like(h)
    if kind in LINE_KINDS:
        return a * _line_g(tc, h, dt)
    phi, one_minus, c1 = _ar1_parts(dt, tc)
    x = h / dt
    bracket = x * c1 + 2.0 * phi * _e3(h / tc)
    if kind == "GM":  # eq. 3: V(n) with the quadratic term dropped
        return -0.5 * dt * dt * a / one_minus**2 * bracket
    if kind == "LP":  # eq. 4: a = N_f^2, AR(1) variance N_f^2 (1 - phi) / ((1 + phi) dt)
        return -0.5 * dt * a / (one_minus * (1.0 + phi)) * bracket
    raise ValueError(f"unknown noise component {kind!r}")


def mean_avar(kind, tau, dt, tc=None, a=1.0):
    """Expected overlapping Allan variance of one component (eq. 1), ``(6 G(0) - 8 G(tau) + 2 G(2 tau)) / (2 tau^2)``.

    Parameters
    ----------
    kind : str
        See :func:`generalised_covariance`.
    tau : array_like
        Cluster times, whole multiples of dt. [s]
    dt : float
        Sample period. [s]
    tc : float or LineShape, optional
        Time constant of GM / LP [s]; a line's :class:`LineShape`.
    a : float, default 1
        Coefficient (see :func:`generalised_covariance`).

    Returns
    -------
    ndarray
        [u^2]
    """
    tau = np.asarray(tau, dtype=np.float64)
    if kind in TIMED_KINDS:  # compiled: the kernel the time-constant search (gyrolab._minimize) calls
        flat = tau if tau.ndim == 1 and tau.flags.c_contiguous else np.ascontiguousarray(tau).ravel()
        return _gmm_kernels.ar1_mean_avar(flat, float(dt), float(tc), _gmm_kernels.CODES[kind], float(a)).reshape(
            tau.shape)
    if kind == "R":
        return a * tau**2 / 2.0
    if kind == "B":  # exact for the unlimited 1/f law; avoids log cancellation
        return np.full(tau.shape, a * FLICKER_FLOOR**2)  # the flicker plateau, 2 ln2 / pi
    if kind == "N":
        return a / tau
    if kind == "K":
        return a * tau / 3.0
    if kind == "Q":
        return 3.0 * a / tau**2
    if kind in LINE_KINDS:  # eq. 1 from eq. 5 (eq. 6 for the sinusoid)
        g0, g1, g2 = (_line_g(tc, x, dt) for x in (np.zeros_like(tau), tau, 2.0 * tau))
        return a * (6.0 * g0 - 8.0 * g1 + 2.0 * g2) / (2.0 * tau**2)
    raise ValueError(f"unknown noise component {kind!r}")




def _pair_nodes(ma, mb, ta, tb, long_memory):
    """Lags k (real) and weights w * n_ab(k) so that sum_nodes weight f(k) ~ sum_k n_ab(k) f(k).

    ma <= mb, so ta >= tb; n_ab(k) = tb - k (k >= 0), tb (tb - ta <= k < 0),
    ta + k (k < tb - ta), for -(ta - 1) <= k <= tb - 1. The lags where the two
    filters overlap are summed exactly when they span at most EXACT_LAGS lags,
    else by Gauss-Legendre panels graded (x8) towards every kink of c_ab (the
    lags p ma - q mb) and of n_ab; long-memory components add panels growing by
    x4 along both tails (compiled: :func:`gyrolab._gmm_kernels.pair_nodes`).
    """
    return _gmm_kernels.pair_nodes(ma, mb, ta, tb, bool(long_memory), EXACT_LAGS, _GL_X, _GL_W, _GRADE,
                                   _TAIL_GROWTH)


_NODE_CACHE = {}
_NODE_CACHE_SIZE = 16  # node sets kept (a few MB each at 10^7 samples)
_CONTRAST_CACHE = OrderedDict()
#: Bytes of unit contrasts kept (:meth:`CovarianceGrid.unit_contrast`): at 10^6 samples (49 cluster sizes,
#: 0.4-0.5 M nodes) the dozen components one log's three fits ask for; at 10^8 (1.2 M nodes) five of them.
_CONTRAST_CACHE_BYTES = 48 * 2**20
_SCRATCH = threading.local()  # each thread's table of unit contrasts (CovarianceGrid._rows)
#: Rows of that table: the components of the largest candidates (Q, N, B, K, a GM or LP term, a line).
_SCRATCH_ROWS = 6
_CACHE_LOCK = threading.Lock()  # both caches: a Dask worker with several threads fits several axes at once


class CovarianceGrid:
    """The quadrature nodes of eq. 2 for one tau grid and record length, built once and reused.

    Parameters
    ----------
    ms : array_like of int
        Cluster sizes, increasing. [samples]
    n : int
        Length of the rate record.
    dt : float
        Sample period. [s]
    """

    def __init__(self, ms, n, dt):
        self.ms = np.asarray(ms, dtype=np.int64)
        self.n = int(n)
        self.dt = float(dt)
        self.terms = self.n - 2 * self.ms + 1
        self._nodes = {}

    def _key(self, long_memory):
        # what the nodes depend on, EXACT_LAGS included: a cache keyed without it would answer a changed
        # EXACT_LAGS with the old nodes
        return tuple(self.ms.tolist()), self.n, self.dt, bool(long_memory), EXACT_LAGS

    def nodes(self, long_memory):
        """(k, weight, offsets, tau_a, tau_b, pairs) for the pairs a <= b, cached (also across grids: the
        axes of one log share their record length)."""
        key = self._key(long_memory)
        if key not in self._nodes and key in _NODE_CACHE:
            self._nodes[key] = _NODE_CACHE[key]
        if key not in self._nodes:
            L = self.ms.size
            pairs, ks, ws = [], [], []
            for i in range(L):
                for j in range(i, L):
                    k, w = _pair_nodes(int(self.ms[i]), int(self.ms[j]), int(self.terms[i]), int(self.terms[j]),
                                       long_memory)
                    pairs.append((i, j))
                    ks.append(k)
                    ws.append(w)
            offsets = np.concatenate(([0], np.cumsum([k.size for k in ks]))).astype(np.int64)
            pa = np.array([p[0] for p in pairs])
            pb = np.array([p[1] for p in pairs])
            self._nodes[key] = (np.concatenate(ks), np.concatenate(ws), offsets,
                                self.ms[pa] * self.dt, self.ms[pb] * self.dt, (pa, pb))
            with _CACHE_LOCK:
                if len(_NODE_CACHE) >= _NODE_CACHE_SIZE:
                    _NODE_CACHE.pop(next(iter(_NODE_CACHE)))
                _NODE_CACHE[key] = self._nodes[key]
        return self._nodes[key]

    def covariance(self, components):
        """Eq. 2 for a model: see :func:`avar_covariance`."""
        active = [(kind, float(a), tc) for kind, a, tc in components if a > 0 and kind != "R"]
        long_memory = any(kind in _LONG_MEMORY for kind, _, _ in active)
        k, w, offsets, _, _, (pa, pb) = self.nodes(long_memory)
        table, rows = self._rows(active, long_memory, k.size)
        coefs = np.array([a for _, a, _ in active], dtype=np.float64)
        sines = [j for j, (kind, _, _) in enumerate(active) if kind == "SIN"]
        sums = _gmm_kernels.pair_sums(w, offsets, table, rows, coefs)  # each pair by one thread: the same bits
        if sines:  # a sinusoid's amplitude is not random: no variance of its own, only its cross terms (eq. 5)
            sums = sums - _gmm_kernels.pair_sums(w, offsets, table, rows[sines], coefs[sines])
        lines = [(kind, a, tc) for kind, a, tc in active if kind in LINE_KINDS]
        for i, (kind_i, a_i, tc_i) in enumerate(lines):  # lines beyond the filters' overlap (eq. 7)
            for kind_j, a_j, tc_j in lines[i:]:
                if kind_i == "SIN" and kind_j == "SIN":
                    continue
                sums = sums + (1.0 if tc_j is tc_i else 2.0) * a_i * a_j * self.line_tail(tc_i, tc_j)
        L = self.ms.size
        cov = np.empty((L, L))
        vals = 2.0 * sums / (self.terms[pa] * self.terms[pb])
        cov[pa, pb] = vals
        cov[pb, pa] = vals
        return cov

    def _rows(self, active, long_memory, size):
        """This thread's table of unit contrasts holding `active`'s components, and their rows in it.

        The table (:data:`_SCRATCH_ROWS` rows or more, one per component) is reused from call to call:
        a fit evaluates the same components with new coefficients many times, and the three axes of a
        log the same power-law kinds, so a component already in the table is not copied again; a new
        one takes the row used longest ago by a component the model does not use.
        """
        keys = [(*self._key(long_memory), kind, tc if kind in TIMED_KINDS or kind in LINE_KINDS else None)
                for kind, _, tc in active]
        s = _SCRATCH
        if getattr(s, "table", None) is None or s.table.shape[1] != size or s.table.shape[0] < len(active):
            s.table = np.empty((max(len(active), _SCRATCH_ROWS), size))
            s.keys = [None] * s.table.shape[0]
            s.last = [0] * s.table.shape[0]
            s.clock = 0
        s.clock += 1
        rows = [s.keys.index(key) if key in s.keys else -1 for key in keys]
        for j, (kind, _, tc) in enumerate(active):
            if rows[j] < 0:
                free = [r for r in range(len(s.keys)) if r not in rows]
                r = min(free, key=lambda r: s.last[r])
                s.keys[r] = None  # a copy cut short by an exception leaves no stale key behind
                s.table[r] = self.unit_contrast(kind, tc, long_memory)
                s.keys[r] = keys[j]
                rows[j] = r
        for r in rows:
            s.last[r] = s.clock
        return s.table, np.array(rows, dtype=np.int64)

    def unit_contrast(self, kind, tc, long_memory):
        """c_ab(k) of one component of coefficient 1 at every node of :meth:`nodes` (eq. 2), cached.

        A model's c_ab is the coefficient-weighted sum of its components' (c_ab is
        linear in each coefficient), so a fit that re-weights the same components
        with new coefficients, or the three axes of one log, evaluate each
        component's nine-term sums once. Kept in a cache of at most
        :data:`_CONTRAST_CACHE_BYTES`, least recently used first out.
        """
        tc = float(tc) if kind in TIMED_KINDS else (tc if kind in LINE_KINDS else None)
        key = (*self._key(long_memory), kind, tc)
        with _CACHE_LOCK:
            c = _CONTRAST_CACHE.get(key)
            if c is not None:
                _CONTRAST_CACHE.move_to_end(key)
                return c
        k, _, offsets, tau_a, tau_b, _ = self.nodes(long_memory)
        if kind in LINE_KINDS:
            c = self._line_contrast(tc, long_memory)
            c.flags.writeable = False
            with _CACHE_LOCK:
                _CONTRAST_CACHE[key] = c
            return c
        time_constant, pref, c1, phi = 1.0, 0.0, 0.0, 0.0
        if tc is not None:
            phi, one_minus, c1 = _ar1_parts(self.dt, tc)
            time_constant = tc
            pref = -0.5 * self.dt**2 / one_minus**2 if kind == "GM" else -0.5 * self.dt / (one_minus * (1.0 + phi))
        c = _gmm_kernels.unit_contrasts(k, offsets, tau_a, tau_b, self.dt, _gmm_kernels.CODES[kind],
                                        time_constant, pref, c1, phi)
        c.flags.writeable = False  # shared by every later caller
        with _CACHE_LOCK:
            _CONTRAST_CACHE[key] = c
            size = sum(v.nbytes for v in _CONTRAST_CACHE.values())
            while size > _CONTRAST_CACHE_BYTES and len(_CONTRAST_CACHE) > 1:
                size -= _CONTRAST_CACHE.popitem(last=False)[1].nbytes
        return c


    def _line_contrast(self, shape, long_memory):
        """c_ab(k) of a line of unit variance (eq. 5): its |h| part at every node (a multiple of N's), its
        oscillating part at the nodes of the exactly-summed pairs inside the filters' overlap."""
        slope, phi, inv2 = _line_parts(shape, self.dt)
        c = -2.0 * slope * self.unit_contrast("N", None, long_memory)
        k, _, offsets, tau_a, tau_b, _ = self.nodes(long_memory)
        counts = np.diff(offsets)
        ma = np.repeat(np.rint(tau_a / self.dt), counts)
        mb = np.repeat(np.rint(tau_b / self.dt), counts)
        near = (2.0 * (ma + mb) <= EXACT_LAGS) & (k >= -2.0 * mb) & (k <= 2.0 * ma)
        kn, an, bn = k[near], ma[near], mb[near]
        log_phi = np.log(phi)
        acc = np.zeros(kn.size)
        for p, alpha_p in enumerate(_ALPHA):
            for q, alpha_q in enumerate(_ALPHA):
                x = np.abs(kn + q * bn - p * an)
                acc += alpha_p * alpha_q * (phi * inv2 * np.exp(log_phi * x)).real
        c = c.copy()
        c[near] += -self.dt**2 * acc / (2.0 * an * bn * self.dt**2)
        return c


    def line_tail(self, shape, other=None):
        """Eq. 7 for lines of unit variance: each pair's ``sum_k n_ab(k) c_ab(k) c'_ab(k)`` over the lags beyond
        the filters' overlap, `shape`'s contrast c and `other`'s c' (`shape`'s again by default), in the
        exactly-summed pairs (0 in the others); cached with the contrasts.

        The sum runs over the record's lags, or while ``(rho rho')^d`` exceeds 1e-8 (one of the two must
        be an oscillator: two sinusoids never decay, and eq. 2 has no term for them).
        """
        other = shape if other is None else other
        key = ("tail", tuple(self.ms.tolist()), self.n, self.dt, EXACT_LAGS, shape, other)
        with _CACHE_LOCK:
            c = _CONTRAST_CACHE.get(key)
        if c is not None:
            return c
        parts = [_line_parts(s, self.dt) for s in (shape, other)]
        decay = abs(parts[0][1]) * abs(parts[1][1])
        reach = int(min(self.n, math.ceil(math.log(1e-8) / math.log(decay)) + 1))
        d = np.arange(1, reach + 1, dtype=np.float64)
        powers = [np.exp(np.log(phi) * d) for _, phi, _ in parts]
        out = []
        for i in range(self.ms.size):
            for j in range(i, self.ms.size):
                ma, mb = int(self.ms[i]), int(self.ms[j])
                if 2 * (ma + mb) > EXACT_LAGS:
                    out.append(0.0)
                    continue
                ta, tb = int(self.terms[i]), int(self.terms[j])
                c = [(phi * inv2 * (1.0 - phi**ma) ** 2 * (1.0 - phi**mb) ** 2 * pw).real / (2.0 * ma * mb)
                     for (_, phi, inv2), pw in zip(parts, powers)]
                right = tb - 2 * ma - d  # n_ab at k = 2 m_a + d >= 0: t_b - k
                k_left = -2.0 * mb - d  # n_ab at k < 0: t_b where k >= t_b - t_a, else t_a + k
                left = np.where(k_left >= tb - ta, tb, ta + k_left)
                out.append(float(np.sum(c[0] * c[1] * (np.clip(right, 0, None) + np.clip(left, 0, None)))))
        c = np.array(out)
        c.flags.writeable = False
        with _CACHE_LOCK:
            _CONTRAST_CACHE[key] = c
        return c


def avar_covariance(components, ms, n, dt):
    """Covariance matrix of the overlapping Allan variances of a Gaussian noise model (eq. 2).

    Parameters
    ----------
    components : sequence of (kind, a, tc)
        The model: kind (see :data:`KINDS`), coefficient a (see
        :func:`generalised_covariance`) and time constant tc [s] (None for the
        power-law kinds).
    ms : array_like of int
        Cluster sizes, increasing. [samples]
    n : int
        Length of the rate record.
    dt : float
        Sample period. [s]

    Returns
    -------
    ndarray, shape (len(ms), len(ms))
        ``Cov(hat sigma^2(m_a), hat sigma^2(m_b))``. [u^4]

    Notes
    -----
    Repeated evaluations on one grid should use :class:`CovarianceGrid`, which
    builds the quadrature nodes once; each component's contribution to ``c_ab``
    (for a unit coefficient) is evaluated once per grid and time constant and
    kept (:meth:`CovarianceGrid.unit_contrast`), so that a model differing only in
    its coefficients costs one weighted sum over the nodes.
    """
    return CovarianceGrid(ms, n, dt).covariance(components)

"""Compiled kernels behind :mod:`gyrolab.allan` (private).

All kernels work on ``S``, the cumulative sum of the mean-removed rate
(``S[0] = 0``, ``S[i] = sum_{k < i} (y_k - mean(y))``), so that a cluster sum of
``m`` samples starting at ``i`` is ``S[i + m] - S[i]``: streaming passes over
``S`` replace the per-tau copies a vectorised numpy version would make.

Parallel work is split over blocks of the sample index, not over taus, so that
both cores stay busy whatever the tau grid, and the blocks' partial sums are
added at the end (which also keeps rounding errors small). Compiled by numba
with ``cache=True``; ``python -m gyrolab._warmup`` fills the cache at install
time.

Threads (:func:`parallel_threads`): a busy core must never make a call slower
than one thread would be. numba splits a ``prange`` into one equal share per
thread, so a thread that shares its core with another process finishes last
and the call waits for it. The parallel calls therefore run with as many
threads as there are idle cores in the process's CPU set (runnable tasks from
``/proc/loadavg``), one thread below :data:`PARALLEL_MIN_SAMPLES`, and chunks
of :data:`PARALLEL_CHUNK` iterations handed out as threads free up
(``numba.set_parallel_chunksize``), so that a slowed thread takes fewer blocks.
The GMM's covariance kernels (:mod:`gyrolab.noise_models`) run under the same rule.

Each parallel kernel is a :class:`Twin`: the same function compiled twice, with
``prange`` over blocks (parallel) and as a plain loop that releases the GIL
(serial). A call that gets one thread runs the serial one, so that several
Python threads can each analyse a record at once (a record's axes, in
:mod:`gyrolab.characterize.pipeline`) without two parallel launches meeting in
numba's thread pool, which only some of its threading layers allow. Both twins
add the blocks' partial sums in the same order, so they give the same bits.
"""

from __future__ import annotations

import contextlib
import os
import threading
import types

import numba
import numpy as np
from numba import njit, prange

__all__ = []

#: Samples per work block of the overlapping sum (8192 float64 = 64 KiB, cache-sized).
BLOCK = 8192
#: Cluster means per work block of the noise identification.
ID_BLOCK = 65536
#: Sums the noise identification collects per cluster size (see _id_block_ew and _id_block_v).
_N_ID_SUMS = 10
#: Fewest samples for which the parallel kernels use more than one thread (below, handing
#: the work to the thread pool costs more than it saves; see ``make bench``, threads).
PARALLEL_MIN_SAMPLES = 1 << 17
#: prange iterations (work blocks) handed to a thread at a time.
PARALLEL_CHUNK = 4


def idle_cores():
    """Cores of this process's CPU set that neither another process nor another piece of this one's work takes.

    The other processes' load is the instantaneous count of runnable tasks in
    ``/proc/loadavg`` less this process's own runnable threads (its thread
    pools spin-wait runnable for a moment after their work, OpenMP's after a
    numba parallel region, which is no load); this process's own load is the
    number of threads inside :func:`working` other than the caller (a thread
    waiting for the GIL still has its work to do, though it is not runnable).
    Where ``/proc`` cannot be read, the other processes count as none. At least 1.
    """
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cpus = os.cpu_count() or 1
    running = _runnable()
    others = 0 if running is None else max(0, running - _running_threads())
    mine = _working.count - (1 if getattr(_working.local, "inside", False) else 0)
    return max(1, min(cpus, cpus - others - mine))


class _Working:
    """The threads doing a piece of this process's work (:func:`working`): a count, and each thread's own flag."""

    def __init__(self):
        self.lock = threading.Lock()
        self.count = 0
        self.local = threading.local()


_working = _Working()


@contextlib.contextmanager
def working():
    """While open, the calling thread counts as one core's work in every other thread's :func:`idle_cores`.

    :func:`gyrolab._threads.run_all` opens it around each call its threads make.
    """
    with _working.lock:
        _working.count += 1
    _working.local.inside = True
    try:
        yield
    finally:
        _working.local.inside = False
        with _working.lock:
            _working.count -= 1


def _runnable():
    """The machine's runnable tasks now (``/proc/loadavg``'s fourth field), or None where it cannot be read."""
    try:
        with open("/proc/loadavg", encoding="ascii") as f:
            return int(f.read().split()[3].split("/")[0])
    except (OSError, ValueError, IndexError):
        return None


def _running_threads():
    """This process's threads in the runnable state (from ``/proc/self/task``; 1, the caller, where that fails)."""
    try:
        tasks = os.listdir("/proc/self/task")
    except OSError:
        return 1
    n = 0
    for task in tasks:
        try:
            with open(f"/proc/self/task/{task}/stat", "rb") as f:
                stat = f.read()
        except OSError:  # the thread ended meanwhile
            continue
        n += stat[stat.rindex(b")") + 2:stat.rindex(b")") + 3] == b"R"
    return max(n, 1)


def choose_threads(n_samples):
    """Threads for a parallel call on `n_samples` samples: 1 for small records, else the idle cores.

    Never more than the calling thread's ``numba.get_num_threads()``, so that a
    caller's share of the cores (a fleet worker's ``numba.set_num_threads``) holds.
    """
    if n_samples < PARALLEL_MIN_SAMPLES:
        return 1
    share = numba.get_num_threads()
    if share == 1:  # the share decides: no need to look at the machine
        return 1
    return max(1, min(share, idle_cores()))


@contextlib.contextmanager
def parallel_threads(n_samples):
    """Run the enclosed numba calls with :func:`choose_threads` threads and dynamic chunks."""
    previous = numba.get_num_threads()
    numba.set_num_threads(choose_threads(n_samples))
    chunk = numba.set_parallel_chunksize(PARALLEL_CHUNK)
    try:
        yield
    finally:
        numba.set_parallel_chunksize(chunk)
        numba.set_num_threads(previous)


class Twin:
    """A kernel compiled parallel (``prange`` over blocks) and serial (a plain loop, GIL released).

    Calling it with the record's length picks the twin: serial where
    :func:`choose_threads` gives one thread (a short record, a busy machine, or
    a thread whose numba share is one: ``numba.set_num_threads(1)``), else
    parallel under :func:`parallel_threads`. The serial twin is a copy of the
    function under its own name, so that numba's on-disk cache (keyed by the
    function's name and signature, not by its options) holds both.

    Parameters
    ----------
    func : callable
        The kernel in numba's subset of Python, its block loop a ``prange``.
    """

    def __init__(self, func):
        serial = types.FunctionType(func.__code__, func.__globals__, func.__name__ + "_serial",
                                    func.__defaults__, func.__closure__)
        serial.__qualname__ = func.__qualname__ + "_serial"
        self.parallel = njit(cache=True, parallel=True)(func)
        self.serial = njit(cache=True, nogil=True)(serial)
        self.__doc__ = func.__doc__

    def __call__(self, n_samples, *args):
        """The kernel on `args`, for a record of `n_samples` samples."""
        if choose_threads(n_samples) == 1:
            return self.serial(*args)
        with parallel_threads(n_samples):
            return self.parallel(*args)


@njit(cache=True, nogil=True)
def centred_cumsum(y, mean, out):
    """Fill ``out`` (length n + 1) with the cumulative sum of ``y - mean``.

    Plain sequential summation suffices: a second difference
    ``S[i+2m] - 2 S[i+m] + S[i]`` only sees the rounding errors made over its own
    span of 2m steps (about ``sqrt(2m)`` ulps of ``|S|``), and removing the mean
    keeps ``|S|`` small. Against an extended-precision reference the Allan
    variance of 10^7 white samples came out within 2e-14 relative.
    """
    n = y.shape[0]
    out[0] = 0.0
    s = 0.0
    for i in range(n):
        s += y[i] - mean
        out[i + 1] = s


@njit(cache=True, nogil=True)
def centred_cumsum_in_place(buf, mean):
    """:func:`centred_cumsum` of ``y = buf[1:]`` written over it: ``buf`` (length n + 1) becomes S, the same bits."""
    n = buf.shape[0] - 1
    s = 0.0
    for i in range(n):
        s += buf[i + 1] - mean
        buf[i + 1] = s
    buf[0] = 0.0


@njit(cache=True, nogil=True)
def _pairwise(a, lo, n, mean, squares):
    """numpy's pairwise sum of ``a[lo:lo + n]`` (``squares``: of ``(a - mean)**2``), operation for operation.

    numpy's ``add.reduce`` over a contiguous float64 array: under 8 terms a plain sum; up to 128, eight
    running sums over the terms in strides of 8, added as ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7)),
    then the rest one by one; above, the two halves (the first a multiple of 8) summed so and added.
    No ``fastmath``: every operation rounds as numpy's does.
    """
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            d = a[i] - mean if squares else a[i]
            res += d * d if squares else d
        return res
    if n <= 128:
        r = np.empty(8)
        for j in range(8):
            d = a[lo + j] - mean if squares else a[lo + j]
            r[j] = d * d if squares else d
        i = 8
        while i < n - (n % 8):
            for j in range(8):
                d = a[lo + i + j] - mean if squares else a[lo + i + j]
                r[j] += d * d if squares else d
            i += 8
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        while i < n:
            d = a[lo + i] - mean if squares else a[lo + i]
            res += d * d if squares else d
            i += 1
        return res
    half = n // 2
    half -= half % 8
    return _pairwise(a, lo, half, mean, squares) + _pairwise(a, lo + half, n - half, mean, squares)


def mean_std(x):
    """``np.mean(x)`` and ``np.std(x)`` of a 1-D float64 array, bit for bit, in one compiled pass each.

    The same pairwise sums as numpy's (:func:`_pairwise`), without numpy's temporary array of the
    deviations (8 bytes per sample) and with the GIL released, so that the axes computed in threads
    side by side neither double that memory nor wait for each other. Another dtype or layout: numpy's.
    """
    if x.dtype != np.float64 or x.ndim != 1 or not x.flags.c_contiguous or x.size == 0:
        return float(np.mean(x)), float(np.std(x))
    n = x.shape[0]
    mean = (0.0 + _pairwise(x, 0, n, 0.0, False)) / n
    return mean, float(np.sqrt((0.0 + _pairwise(x, 0, n, mean, True)) / n))


# ---------------------------------------------------------------------------
# Allan variance sums
# ---------------------------------------------------------------------------


@njit(cache=True, fastmath={"reassoc"})
def _overlapping_block(S, i0, length, m):
    """sum_{i=i0}^{i0+length-1} (S[i+2m] - 2 S[i+m] + S[i])**2, on slices so that it vectorises."""
    a = S[i0 : i0 + length]
    b = S[i0 + m : i0 + m + length]
    c = S[i0 + 2 * m : i0 + 2 * m + length]
    acc = 0.0
    for i in range(length):
        d = c[i] - 2.0 * b[i] + a[i]
        acc += d * d
    return acc


def _overlapping_sums_body(S, ms, count):
    nt = ms.shape[0]
    nblk = (count.max() + BLOCK - 1) // BLOCK
    part = np.zeros((nblk, nt))
    for q in prange(nblk):
        i0 = q * BLOCK
        for k in range(nt):
            m = ms[k]
            length = min(BLOCK, count[k] - i0)
            if length > 0:
                part[q, k] = _overlapping_block(S, i0, length, m)
    out = np.zeros(nt)
    for k in range(nt):
        for q in range(nblk):
            out[k] += part[q, k]
    return out


def _nonoverlapping_sums_body(S, ms):
    n = S.shape[0] - 1
    out = np.zeros(ms.shape[0])
    for k in prange(ms.shape[0]):
        m = ms[k]
        acc = 0.0
        for j in range(n // m - 1):
            i = j * m
            d = S[i + 2 * m] - 2.0 * S[i + m] + S[i]
            acc += d * d
        out[k] = acc
    return out


_overlapping_sums = Twin(_overlapping_sums_body)
_nonoverlapping_sums = Twin(_nonoverlapping_sums_body)


def second_difference_sums(S, ms, overlapping, count=None):
    """Sums of squared second differences of cluster sums, per cluster size.

    For each ``m = ms[k]`` returns ``sum_i (S[i + 2m] - 2 S[i + m] + S[i])**2``
    over ``i = 0, 1, ..., n - 2m`` (overlapping, NIST SP 1065 eq. 11; only
    over ``i < count[k]`` when `count` is given, ``count[k] <= n - 2m + 1``:
    the terms of one window of a longer S) or over
    ``i = 0, m, 2m, ...`` while ``i + 2m <= n`` (non-overlapping, the paper's
    eq. 13; n/m terms per m, so cheap). Requires ``2 m <= n``. The overlapping
    sums run block by block over i, every tau per block while the block is in
    cache; within a block the compiler may reassociate (vectorise) the
    additions, which changes the result only by rounding.
    """
    ms = np.ascontiguousarray(ms, dtype=np.int64)
    n = S.shape[0] - 1
    if overlapping:
        if count is None:
            count = S.shape[0] - 2 * ms
        return _overlapping_sums(n, S, ms, np.ascontiguousarray(count, dtype=np.int64))
    return _nonoverlapping_sums(n, S, ms)


# ---------------------------------------------------------------------------
# Lag-1 autocorrelation noise identification
# ---------------------------------------------------------------------------


@njit(cache=True)
def _lag1(sum_x, sum_xx, sum_xy, first, last, length):
    """Lag-1 autocorrelation (Riley & Greenhall 2004, eq. 2) of a series x_0..x_{L-1} from its sums.

    ``sum_xy = sum_{j<L-1} x_j x_{j+1}``; the mean is removed by expansion,
    ``sum (x_j - mu)(x_{j+1} - mu) = sum_xy - mu (2 sum_x - first - last) + (L - 1) mu^2``.
    NaN when the series is constant.
    """
    mu = sum_x / length
    den = sum_xx - length * mu * mu
    num = sum_xy - mu * (2.0 * sum_x - first - last) + (length - 1) * mu * mu
    if not den > 0.0:
        return np.nan
    return num / den


@njit(cache=True)
def _rho(r1):
    if np.isnan(r1):
        return np.nan
    if r1 <= -1.0:
        return -np.inf  # perfectly alternating series: the bluest noise there is
    return r1 / (1.0 + r1)


@njit(cache=True)
def _id_finish(S, m, sums, dmax):
    """rho and d for one cluster size from its block sums; d = -1 where undefined (see lag1_finish)."""
    M = (S.shape[0] - 1) // m
    return lag1_finish(S[0], S[m], S[2 * m], S[3 * m], S[(M - 3) * m], S[(M - 2) * m], S[(M - 1) * m],
                       S[M * m], m, M, sums, dmax)


@njit(cache=True)
def lag1_finish(s0, s1, s2, s3, sl3, sl2, sl1, sl0, m, M, sums, dmax):
    """rho and d for one cluster size from its block sums and the S values at its first and last four cluster edges.

    ``s0..s3 = S[0], S[m], S[2m], S[3m]`` and ``sl3..sl0 = S[(M-3)m] .. S[Mm]``
    (M = n // m cluster means); `sums` as :func:`lag1_block_sums` adds them up
    over j = 3 .. M-1. d = -1 where undefined. d = 0 uses the linearly
    detrended means r_j = e_j - a - b t_j, whose sums follow from those of e by
    expansion; d = 1 uses w = diff(e) (the ACF ignores diff(r) - diff(e) = -b,
    a constant); d = 2 uses v = diff(w), where the line cancels exactly.
    """
    inv_m = 1.0 / m
    tbar = 0.5 * (M - 1)
    # the first three means (j = 0, 1, 2), which the blocks leave out
    e0 = (s1 - s0) * inv_m
    e1 = (s2 - s1) * inv_m
    e2 = (s3 - s2) * inv_m
    w1 = e1 - e0
    w2 = e2 - e1
    v2 = w2 - w1
    sum_e = sums[0] + (e0 + e1 + e2)
    sum_te = sums[1] + (-tbar * e0 + (1.0 - tbar) * e1 + (2.0 - tbar) * e2)
    sum_ee = sums[2] + (e0 * e0 + e1 * e1 + e2 * e2)
    sum_ep = sums[3] + (e0 * e1 + e1 * e2)
    sum_w = sums[4] + (w1 + w2)
    sum_ww = sums[5] + (w1 * w1 + w2 * w2)
    sum_wp = sums[6] + w1 * w2
    sum_v = sums[7] + v2
    sum_vv = sums[8] + v2 * v2
    sum_vp = sums[9]
    # the last three
    el = (sl0 - sl1) * inv_m
    el2 = (sl1 - sl2) * inv_m
    el3 = (sl2 - sl3) * inv_m
    wl = el - el2
    vl = wl - (el2 - el3)
    # d = 0: residuals of the least-squares line a + b t_j, t_j = j - tbar
    stt = M * (M * M - 1.0) / 12.0
    b = sum_te / stt
    a = sum_e / M
    t_last = M - 1 - tbar
    rr = sum_ee - M * a * a - b * b * stt
    # sums over j = 0..M-2 of e_j, e_{j+1}, t_j e_j, t_j e_{j+1}, t_j, t_j^2
    se0 = sum_e - el
    se1 = sum_e - e0
    ste0 = sum_te - t_last * el
    ste1 = (sum_te + tbar * e0) - se1
    st = -0.5 * (M - 1)
    stt1 = stt - t_last * t_last
    rp = (sum_ep - a * (se0 + se1) - b * (ste0 + se0 + ste1)
          + (M - 1) * a * a + 2.0 * a * b * st + b * b * stt1 + a * b * (M - 1) + b * b * st)
    r_first = e0 - a + b * tbar
    r_last = el - a - b * t_last
    sum_r = sum_e - M * a  # 0 up to rounding; the expansion removes what is left
    rho = _rho(_lag1(sum_r, rr, rp, r_first, r_last, M))
    if np.isnan(rho):
        return np.nan, -1
    if rho < 0.25 or dmax == 0:
        return rho, 0
    rho = _rho(_lag1(sum_w, sum_ww, sum_wp, w1, wl, M - 1))
    if np.isnan(rho):
        return np.nan, -1
    if rho < 0.25 or dmax == 1:
        return rho, 1
    rho = _rho(_lag1(sum_v, sum_vv, sum_vp, v2, vl, M - 2))
    if np.isnan(rho):
        return np.nan, -1
    return rho, 2


#: Samples of S per work item of the small cluster sizes' noise identification: the items of one span of
#: S, one per m <= ID_SPAN_MAX_M, follow each other, so that S is read from memory once for all of them.
ID_SPAN = 65536
#: Largest m whose noise-identification items are spans of S (larger m: ID_BLOCK cluster means per item).
ID_SPAN_MAX_M = 4096
#: Cluster means per pass of the compiled sums (their edges copied to a buffer of this length + 4).
_ID_RUN = 2048


@njit(cache=True, nogil=True)
def _cluster_edges(S, m, j0, j1, buf):
    """Copy S at the cluster edges (j0 - 3) m, (j0 - 2) m, ..., j1 m to `buf` and return that part of it."""
    count = j1 - j0 + 4
    at = np.uint64((j0 - 3) * m)  # unsigned: no test for a negative index (from the end) per load
    step = np.uint64(m)
    for i in range(count):
        buf[i] = S[at]
        at += step
    return buf[:count]


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _ew_run(E, t0):
    """Sums of x t, x^2, x_{-1} x, u^2, u_{-1} u over the cluster sums x_i = E[i + 4] - E[i + 3].

    u = diff(x) and t = t0 + i.

    Reassociated (vectorised); each sum is of one m's own terms in a fixed order, so its bits depend on m alone.
    """
    count = E.shape[0] - 4
    s_te = s_ee = s_ep = s_ww = s_wp = 0.0
    t = t0  # exact: t0 is a whole number or a half
    for i in range(count):
        x = E[i + 4] - E[i + 3]
        x1 = E[i + 3] - E[i + 2]
        x2 = E[i + 2] - E[i + 1]
        u = x - x1
        u1 = x1 - x2
        s_te += t * x
        s_ee += x * x
        s_ep += x1 * x
        s_ww += u * u
        s_wp += u1 * u
        t += 1.0
    return s_te, s_ee, s_ep, s_ww, s_wp


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _v_run(E):
    """Sums of v^2 and v_{-1} v over v = the second difference of the cluster sums of :func:`_ew_run`."""
    count = E.shape[0] - 4
    s_vv = s_vp = 0.0
    for i in range(count):
        x = E[i + 4] - E[i + 3]
        x1 = E[i + 3] - E[i + 2]
        x2 = E[i + 2] - E[i + 1]
        x3 = E[i + 1] - E[i]
        v = (x - x1) - (x1 - x2)
        v1 = (x1 - x2) - (x2 - x3)
        s_vv += v * v
        s_vp += v1 * v
    return s_vv, s_vp


@njit(cache=True, nogil=True)
def _id_block_ew(S, m, j0, j1, tbar, out):
    """Add to `out` the sums over cluster means j0 <= j < j1 (j0 >= 3) that d = 0 and d = 1 need.

    With e_j = (S[(j+1)m] - S[jm]) / m, w_j = e_j - e_{j-1}, t_j = j - tbar:
    out[0:7] += [sum e, sum t e, sum e^2, sum e_{j-1} e_j, sum w, sum w^2, sum w_{j-1} w_j].
    sum e and sum w telescope (to an end minus a start); the others are summed over the
    cluster sums m e_j, _ID_RUN means at a time, and scaled by 1/m or 1/m^2 at the end.
    """
    if j1 <= j0:
        return
    buf = np.empty(min(_ID_RUN, j1 - j0) + 4)
    s_te = s_ee = s_ep = s_ww = s_wp = 0.0
    for a in range(j0, j1, _ID_RUN):
        b = min(a + _ID_RUN, j1)
        if m == 1:  # the edges are S itself (a separate call, for S of any writability)
            te, ee, ep, ww, wp = _ew_run(S[a - 3 : b + 1], a - tbar)
        else:
            te, ee, ep, ww, wp = _ew_run(_cluster_edges(S, m, a, b, buf), a - tbar)
        s_te += te
        s_ee += ee
        s_ep += ep
        s_ww += ww
        s_wp += wp
    inv_m = 1.0 / m
    inv_m2 = inv_m * inv_m
    out[0] += (S[j1 * m] - S[j0 * m]) * inv_m
    out[1] += s_te * inv_m
    out[2] += s_ee * inv_m2
    out[3] += s_ep * inv_m2
    out[4] += (S[j1 * m] - S[(j1 - 1) * m]) * inv_m - (S[j0 * m] - S[(j0 - 1) * m]) * inv_m  # e_{j1-1} - e_{j0-1}
    out[5] += s_ww * inv_m2
    out[6] += s_wp * inv_m2


@njit(cache=True, nogil=True)
def _id_block_v(S, m, j0, j1, out):
    """Add to `out` the sums over cluster means j0 <= j < j1 (j0 >= 3) that d = 2 needs.

    With v_j = w_j - w_{j-1} (see :func:`_id_block_ew`): out[7:10] += [sum v, sum v^2, sum v_{j-1} v_j];
    sum v telescopes to w_{j1-1} - w_{j0-1}.
    """
    if j1 <= j0:
        return
    buf = np.empty(min(_ID_RUN, j1 - j0) + 4)
    s_vv = s_vp = 0.0
    for a in range(j0, j1, _ID_RUN):
        b = min(a + _ID_RUN, j1)
        if m == 1:
            vv, vp = _v_run(S[a - 3 : b + 1])
        else:
            vv, vp = _v_run(_cluster_edges(S, m, a, b, buf))
        s_vv += vv
        s_vp += vp
    inv_m = 1.0 / m
    w_last = (S[j1 * m] - S[(j1 - 1) * m]) - (S[(j1 - 1) * m] - S[(j1 - 2) * m])
    w_first = (S[j0 * m] - S[(j0 - 1) * m]) - (S[(j0 - 1) * m] - S[(j0 - 2) * m])
    out[7] += (w_last - w_first) * inv_m
    out[8] += s_vv * (inv_m * inv_m)
    out[9] += s_vp * (inv_m * inv_m)


def _noise_id_body(S, ms, item_k, item_j0, item_j1, ok, dmax):
    # The sums of e and w for every tau, then those of v only where d = 1 does not settle it (rho >= 0.25
    # after one difference), which needs noise redder than a rate random walk. Each m's items are added in
    # their order in the arrays (j increasing), whichever thread computed them.
    n = S.shape[0] - 1
    nt = ms.shape[0]
    nitem = item_k.shape[0]
    part = np.zeros((nitem, _N_ID_SUMS))
    for q in prange(nitem):
        m = ms[item_k[q]]
        tbar = 0.5 * (n // m - 1)
        _id_block_ew(S, m, item_j0[q], item_j1[q], tbar, part[q])
    sums = np.zeros((nt, _N_ID_SUMS))
    for q in range(nitem):
        sums[item_k[q]] += part[q]
    rho = np.full(nt, np.nan)
    dout = np.full(nt, -1, dtype=np.int64)
    more = np.zeros(nt, dtype=np.bool_)
    for k in range(nt):
        if ok[k]:
            r, d = _id_finish(S, ms[k], sums[k], min(dmax, 1))
            rho[k] = r
            dout[k] = d
            more[k] = dmax > 1 and d == 1 and r >= 0.25
    again = np.flatnonzero(more[item_k])
    for p in prange(again.shape[0]):
        q = again[p]
        _id_block_v(S, ms[item_k[q]], item_j0[q], item_j1[q], part[q])
    for p in range(again.shape[0]):
        q = again[p]
        sums[item_k[q], 7:] += part[q, 7:]
    for k in range(nt):
        if more[k]:
            r, d = _id_finish(S, ms[k], sums[k], dmax)
            rho[k] = r
            dout[k] = d
    return rho, dout


_noise_id = Twin(_noise_id_body)


def warm_start():
    """Pay numba's one-time start in this process now (its typing and lowering registries and BLAS check, 0.2-0.5 s
    at a process's first compiled call, whatever the call), by loading one small kernel from the cache."""
    centred_cumsum(np.zeros(1), 0.0, np.empty(2))


def warm_twins():
    """Compile both twins of every kernel here into the cache (:mod:`gyrolab._warmup`): which one a call runs
    depends on the machine's load at that moment, so both must be ready. And :func:`mean_std`'s kernel."""
    y = np.random.default_rng(0).standard_normal(4096)
    read_only = y.copy()
    read_only.flags.writeable = False
    for x in (y, read_only):
        mean_std(x)
    S = np.empty(y.size + 1)
    centred_cumsum(y, float(np.mean(y)), S)
    centred_cumsum_in_place(S.copy(), 0.0)
    ms = np.array([1, 2, 4], dtype=np.int64)
    count = S.shape[0] - 2 * ms
    ok = np.ones(3, dtype=np.bool_)
    items = np.zeros(3, dtype=np.int64)
    for twin in (_overlapping_sums.parallel, _overlapping_sums.serial):
        twin(S, ms, count)
    for twin in (_nonoverlapping_sums.parallel, _nonoverlapping_sums.serial):
        twin(S, ms)
    for twin in (_noise_id.parallel, _noise_id.serial):
        twin(S, ms, np.arange(3, dtype=np.int64), items + 3, items + 100, ok, 2)


def lag1_block_sums(S, m, j0, j1, tbar, out):
    """Add to `out` (10 floats) the noise-ID sums over the cluster means j0 <= j < j1, j0 >= 3.

    Reads ``S[(j0 - 3) m] .. S[j1 m]`` only, so `S` may be a window of the
    cumulative sum: pass indices relative to the window's start and
    `tbar` = (M - 1) / 2 minus the window's first cluster index (gyrolab.streaming
    does). See :func:`lag1_finish` for what follows.
    """
    _id_block_ew(S, m, j0, j1, tbar, out)
    _id_block_v(S, m, j0, j1, out)


def lag1_noise_id(S, ms, min_points, dmax):
    """Lag-1 autocorrelation noise identification on non-overlapping cluster means.

    The algorithm of allantools' ``autocorr_noise_id(data_type="freq", dmin=0)``
    (Riley & Greenhall 2004): average the rate in clusters of m samples, remove a
    least-squares straight line, then difference until ``rho = r1 / (1 + r1) <
    0.25`` or ``d == dmax`` (at most 2). One pass over the M = n // m cluster
    means per m for the sums of d = 0 and 1, and a second one for d = 2 only at
    the m that need it (the sums of :func:`lag1_block_sums`). The means of an
    m <= ID_SPAN_MAX_M are cut at the spans of ID_SPAN samples of S, every such
    m's part of one span after the other, so that S comes from memory once for
    all of them; a larger m's, into blocks of ID_BLOCK means. Each m's sums
    depend on that m alone, not on the others in `ms`. Returns ``rho`` and
    ``d`` per m; ``d = -1`` (and rho NaN) where fewer than `min_points`
    cluster means exist or a series is exactly constant.
    """
    ms = np.ascontiguousarray(ms, dtype=np.int64)
    n = S.shape[0] - 1
    big_m = n // ms
    ok = big_m >= max(int(min_points), 4)
    spans = np.flatnonzero(ok & (ms <= ID_SPAN_MAX_M))
    # span c holds the means j with max(3, c ID_SPAN // m) <= j < max(3, (c + 1) ID_SPAN // m), at most M
    edges = np.arange(-(-n // ID_SPAN) + 1, dtype=np.int64) * ID_SPAN
    cut = np.clip(edges[:, None] // ms[spans], 3, big_m[spans])
    ks = [np.broadcast_to(spans, cut[1:].shape).ravel()]
    j0s, j1s = [cut[:-1].ravel()], [cut[1:].ravel()]
    for k in np.flatnonzero(ok & (ms > ID_SPAN_MAX_M)):
        starts = np.arange(3, big_m[k], ID_BLOCK)
        ks.append(np.full(starts.size, k))
        j0s.append(starts)
        j1s.append(np.minimum(starts + ID_BLOCK, big_m[k]))
    item_k, item_j0, item_j1 = (np.concatenate(x).astype(np.int64) for x in (ks, j0s, j1s))
    keep = item_j1 > item_j0
    return _noise_id(n, S, ms, item_k[keep], item_j0[keep], item_j1[keep], ok, int(dmax))

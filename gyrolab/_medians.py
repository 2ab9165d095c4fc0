"""Medians of large series: by selection in memory, bounded by a histogram of exact counts from blocks (private).

The spike rule's medians are compiled kernels (:mod:`gyrolab._jit`, released GIL, no
shared state, so that several axes run in threads): the exact median of a series'
first differences, and of their distances from it, selected in one pass over the
series (:func:`difference_order`); and the moving median of a short window, taken
only where the range of the samples around it could put a sample past a limit
(:func:`window_flags`).

The time-stamp checks (:mod:`gyrolab.timing`, :mod:`gyrolab.streaming`) and the
spike checks (:mod:`gyrolab.spikes`) take their medians from here, so that the
array and the block paths share one way of computing them.
"""

from __future__ import annotations

import math

import numpy as np

from . import _jit

__all__ = ["BRACKET_SAMPLE", "MEDIAN_BITS", "WINDOW_BLOCK", "Histogram", "difference_order", "median_inplace", "window_flags"]

#: Mantissa bits that resolve a histogram bin: a bin spans a factor 1 + 2^-MEDIAN_BITS. [1]
MEDIAN_BITS = 10
_SHIFT = 52 - MEDIAN_BITS
_N_BINS = 1 << (64 - _SHIFT)


def _keys(x):
    """Monotone bin keys of float64 values: the sign, exponent and top MEDIAN_BITS mantissa bits."""
    u = np.ascontiguousarray(x, dtype=np.float64).view(np.uint64)
    neg = u >> np.uint64(63) == 1
    k = np.where(neg, ~u, u | np.uint64(1 << 63))
    return (k >> np.uint64(_SHIFT)).astype(np.int64)


@_jit.kernel(nogil=True)
def _count_keys(u, counts):
    """Histogram.add compiled: the keys of _keys (`u` the values' bits), each counted in `counts`."""
    top = np.uint64(1) << np.uint64(63)
    shift = np.uint64(_SHIFT)
    for i in range(u.size):
        w = u[i]
        k = ~w if w >= top else w | top
        counts[np.int64(k >> shift)] += 1


@_jit.kernel(nogil=True)
def _count_distances(d, centre, lo, hi, counts):
    """Histogram.add_distances compiled: the keys of ``|d - centre|`` counted, the zeros and d's range in [lo, hi]."""
    top = np.uint64(1) << np.uint64(63)
    shift = np.uint64(_SHIFT)
    value = np.empty(1)
    bits = value.view(np.uint64)
    zeros = 0
    vmin = math.inf
    vmax = -math.inf
    for i in range(d.size):
        v = d[i]
        if v >= lo and v <= hi:
            vmin = min(vmin, v)
            vmax = max(vmax, v)
        a = abs(v - centre)
        zeros += a == 0.0
        value[0] = a
        w = bits[0]
        k = ~w if w >= top else w | top
        counts[np.int64(k >> shift)] += 1
    return zeros, vmin, vmax


def _bin_edges(key):
    """The value range [lo, hi] of a bin (both edges inclusive, as floats)."""
    k = np.uint64(key) << np.uint64(_SHIFT)
    top = np.uint64((1 << _SHIFT) - 1)
    vals = []
    for raw in (k, k | top):
        u = raw & np.uint64((1 << 63) - 1) if raw >> np.uint64(63) == 1 else ~raw
        vals.append(float(np.array([u], dtype=np.uint64).view(np.float64)[0]))
    return min(vals), max(vals)


class Histogram:
    """Exact counts of float64 values per bin of relative width 2^-MEDIAN_BITS.

    The 2^22 counts (32 MiB of address space) are allocated zeroed by the
    system and only the pages of bins that occur are ever written, so the
    resident memory is that of the bins in use (a few pages for a rate or an
    interval series), plus a block's ``bincount`` over its own range of bins.
    """

    def __init__(self):
        self.counts = np.zeros(_N_BINS, dtype=np.int64)
        self.n = 0

    def add(self, x):
        if x.size >= _jit.COMPILE_FROM:  # counted one by one, compiled; below, by numpy over the block's range
            _count_keys.compiled(np.ascontiguousarray(x, dtype=np.float64).view(np.uint64), self.counts)
            self.n += x.size
        elif x.size:
            keys = _keys(x)
            low = int(keys.min())
            counts = np.bincount(keys - low)
            used = np.flatnonzero(counts)
            self.counts[low + used] += counts[used]
            self.n += x.size

    def add_distances(self, d, centre, lo, hi):
        """Count ``|d - centre|`` (rounded as ``np.abs(d - centre)``); return how many are 0 and the smallest and
        largest of `d` within ``[lo, hi]`` (inf and -inf when none is)."""
        d = np.ascontiguousarray(d, dtype=np.float64)
        if d.size >= _jit.COMPILE_FROM:
            zeros, vmin, vmax = _count_distances.compiled(d, float(centre), float(lo), float(hi), self.counts)
            self.n += d.size
            return int(zeros), float(vmin), float(vmax)
        inside = d[(d >= lo) & (d <= hi)]
        a = np.abs(d - centre)
        self.add(a)
        if not inside.size:
            return int(np.count_nonzero(a == 0.0)), math.inf, -math.inf
        return int(np.count_nonzero(a == 0.0)), float(inside.min()), float(inside.max())

    def median(self):
        """(estimate, bound): the median lies within ``bound`` of ``estimate``.

        The median's rank(s) fall in known bins (the counts are exact); the
        estimate is the middle of the range they span and the bound half its
        width, at most ``2^-(MEDIAN_BITS + 1) * |median|`` when both ranks share
        a bin (plus half the distance between two bins otherwise).
        """
        used = np.flatnonzero(self.counts)
        cum = np.cumsum(self.counts[used])
        ranks = (self.n // 2,) if self.n % 2 else (self.n // 2 - 1, self.n // 2)
        keys = [int(used[np.searchsorted(cum, r, side="right")]) for r in ranks]
        lo = _bin_edges(keys[0])[0]
        hi = _bin_edges(keys[-1])[1]
        # plus a few ulp, so that the rounding of the estimate and of products with it stays inside
        return 0.5 * (lo + hi), 0.5 * (hi - lo) + 4.0 * float(np.spacing(max(abs(lo), abs(hi))))


def median_inplace(a):
    """Median of `a`, reordering `a` (no copy)."""
    n = a.size
    k = n // 2
    if n % 2:
        a.partition(k)
        return float(a[k])
    a.partition([k - 1, k])
    return 0.5 * (float(a[k - 1]) + float(a[k]))




# ---------------------------------------------------------------------------
# exact medians of a series' first differences, and the moving median of a window, in one compiled pass each

#: Values of the series sampled (at an even stride) to bracket an order statistic before the exact pass. [1]
BRACKET_SAMPLE = 1 << 16
#: Half-width of the bracket, in standard deviations of the sample rank of the order statistic (a miss only
#: costs a second, slower selection). [1]
BRACKET_SIGMAS = 6.0
#: Samples per block of the moving-median check's range bound; a window reaches at most one block either side.
WINDOW_BLOCK = 16


def difference_order(x, centre, k1, k2):
    """Order statistics `k1` <= `k2` (0-based) of the first differences of `x`, or of their distances from `centre`.

    The values are ``v_i = x[i+1] - x[i]`` (`centre` None) or
    ``|x[i+1] - x[i] - centre|``, each rounded as ``np.diff`` and
    ``np.abs(d - centre)`` round them; they are never stored. One pass counts
    the values below a bracket taken from an evenly strided sample of
    :data:`BRACKET_SAMPLE` of them and keeps those inside it; the order
    statistics are selected among those. When the bracket misses (never seen
    on noise; possible on data built against the stride), the differences are
    made and selected in place. Every way selects the same values: an order
    statistic is one number.

    Parameters
    ----------
    x : ndarray of float64, shape (n,), n >= 2
        The series. [u]
    centre : float or None
        [u]
    k1, k2 : int
        Ranks, ``0 <= k1 <= k2 < n - 1``.

    Returns
    -------
    (float, float)
        The k1-th and k2-th smallest values (NaN, NaN when a difference is not a number). [u]
    """
    x = np.ascontiguousarray(x, dtype=np.float64)
    mode, c = (0, 0.0) if centre is None else (1, float(centre))
    k1, k2 = int(k1), int(k2)
    m = x.size - 1
    if not 0 <= k1 <= k2 < m:
        raise ValueError(f"difference_order: ranks {k1}, {k2} outside 0..{m - 1}")
    stride = max(1, m // BRACKET_SAMPLE)
    picked = _sampled.run(m, x, mode, c, stride)
    if np.isnan(picked[-1]):
        return math.nan, math.nan
    if stride == 1:  # every value sampled: selected among them
        return _kth(picked, k1), _kth(picked[k1:], k2 - k1)
    s = picked.size
    # the bracket: sample ranks around where k1 and k2 fall, widened by BRACKET_SIGMAS of their binomial spread
    reach = int(BRACKET_SIGMAS * math.sqrt(0.25 * s)) + 2
    r1, r2 = (k1 * s) // m - reach, (k2 * s) // m + reach
    lo = _kth(picked, r1) if r1 > 0 else -math.inf
    hi = _kth(picked[max(r1, 0):], r2 - max(r1, 0)) if r2 < s - 1 else math.inf
    cap = min(m + 1, 2 * (r2 - r1 + 1) * stride + 1024)
    counts, kept = _bracketed.run(m, x, mode, c, lo, hi, cap)
    below, above, at_lo, at_hi, inside = (int(v) for v in counts)
    if below + above + at_lo + at_hi + inside != m:
        return math.nan, math.nan
    found, done = [], 0  # kept[:done] holds values below the last order statistic selected among them
    for k in (k1, k2):
        r = k - below
        if 0 <= r < at_lo:
            found.append(lo)
        elif 0 <= r - at_lo < inside <= cap - 1:
            found.append(_kth(kept[done:], r - at_lo - done))
            done = r - at_lo
        elif 0 <= r - at_lo - inside < at_hi:
            found.append(hi)
        else:  # outside the bracket
            d = np.diff(x)
            if mode:
                np.subtract(d, c, out=d)
                np.abs(d, out=d)
            d.partition([k1, k2])
            return float(d[k1]), float(d[k2])
    return float(found[0]), float(found[1])


@_jit.kernel(nogil=True)
def _sampled(x, mode, c, stride):
    """difference_order's values at every `stride`-th difference (the last NaN when any of all is NaN, stride 1)."""
    m = x.size - 1
    s = (m + stride - 1) // stride
    picked = np.empty(s)
    for j in range(s):
        i = j * stride
        v = x[i + 1] - x[i]
        if mode == 1:
            v = abs(v - c)
        if v != v:
            picked[s - 1] = v
            return picked
        picked[j] = v
    return picked


@_jit.kernel(nogil=True)
def _bracketed(x, mode, c, lo, hi, cap):
    """Counts of difference_order's values below lo, above hi, equal to lo, equal to hi (if not lo) and strictly
    between, and (the first cap - 1 of) those between."""
    m = x.size - 1
    kept = np.empty(cap)
    below = 0
    above = 0
    at_lo = 0
    at_hi = 0
    inside = 0
    distinct = hi != lo
    for i in range(m):  # counted without branches: the comparisons are as likely true as false
        v = x[i + 1] - x[i]
        if mode == 1:
            v = abs(v - c)
        below += v < lo
        above += v > hi
        at_lo += v == lo
        at_hi += (v == hi) & distinct
        kept[min(inside, cap - 1)] = v
        inside += (v > lo) & (v < hi)
    counts = np.empty(5, dtype=np.int64)
    counts[0] = below
    counts[1] = above
    counts[2] = at_lo
    counts[3] = at_hi
    counts[4] = inside
    return counts, kept[:min(inside, cap - 1)]


def _kth(a, k):
    """The k-th smallest of `a` (0-based), `a` reordered so that ``a[:k] <= a[k] <= a[k+1:]``."""
    if a.size < _jit.COMPILE_FROM:
        a.partition(k)
        return float(a[k])
    return float(_select.compiled(a, k))


@_jit.kernel(nogil=True)
def _select(a, k):
    """_kth compiled: Hoare's selection, pivots the median of three (numpy's selection where they keep missing)."""
    lo = 0
    hi = a.size - 1
    rounds = 0
    while hi > lo:
        rounds += 1
        if rounds > 100:
            a[lo:hi + 1] = np.partition(a[lo:hi + 1], k - lo)
            return a[k]
        p0 = a[lo]
        p1 = a[(lo + hi) // 2]
        p2 = a[hi]
        pivot = max(min(p0, p1), min(max(p0, p1), p2))
        i = lo
        j = hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                t = a[i]
                a[i] = a[j]
                a[j] = t
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return a[k]
    return a[k]


def window_flags(x, lo, hi, half, limit, floor, bound, n=None):
    """Samples ``lo <= j < hi`` of `x` that lie more than `limit` from the median of ``x[j - half : j + half + 1]``.

    The median is taken exactly (an order statistic of ``2 half + 1``
    samples) only where the range of the samples within
    :data:`WINDOW_BLOCK` of the window's block and its two neighbours could
    hold a distance of `floor` (a distance from the median never exceeds the
    range of the window); elsewhere no sample can be judged near the limit.

    Parameters
    ----------
    x : ndarray of float64, shape (n,)
        [u]
    lo, hi : int
        The samples judged, ``half <= lo``, ``hi <= n - half``.
    half : int
        Half-width of the window, at most :data:`WINDOW_BLOCK`. [samples]
    limit : float
        [u]
    floor : float
        No sample whose distance is below this needs its median (at most ``limit - bound``, less a rounding
        margin). [u]
    bound : float
        Distances within `bound` of `limit` are counted (0: none). [u]
    n : int, optional
        Length of the record `x` is part of (default ``x.size``): compiled from
        :data:`gyrolab._jit.COMPILE_FROM` samples on, so that a record read in small
        blocks is judged as fast as one in memory (the same results either way). [samples]

    Returns
    -------
    index : ndarray of int
        The flagged samples, ascending.
    dev : ndarray of float
        Their distances from their windows' medians. [u]
    ambiguous : int
        Samples whose distance lies within `bound` of `limit` (0 when `bound` is 0).
    """
    x = np.ascontiguousarray(x, dtype=np.float64)
    if not 0 <= half <= WINDOW_BLOCK or lo < half or hi > x.size - half:
        raise ValueError(f"window_flags: samples {lo}..{hi} with half-width {half} outside 0..{x.size}")
    if hi <= lo:
        return np.zeros(0, dtype=np.int64), np.zeros(0), 0
    return _window_flags.run(x.size if n is None else n, x, int(lo), int(hi), int(half), float(limit), float(floor), float(bound))


@_jit.kernel(nogil=True)
def _window_flags(x, lo, hi, half, limit, floor, bound):
    """window_flags' pass: blocks of WINDOW_BLOCK samples from lo - half, their ranges bounding the distances."""
    base = lo - half
    stop = hi + half
    n_blocks = (stop - base + WINDOW_BLOCK - 1) // WINDOW_BLOCK
    bmin = np.empty(n_blocks)
    bmax = np.empty(n_blocks)
    low8 = np.empty(WINDOW_BLOCK // 2)
    high8 = np.empty(WINDOW_BLOCK // 2)
    for t in range(n_blocks):
        a = base + t * WINDOW_BLOCK
        if a + WINDOW_BLOCK <= stop:  # a whole block: a tree of pairwise comparisons (no chain of dependences)
            for q in range(WINDOW_BLOCK // 2):
                u = x[a + q]
                w = x[a + q + WINDOW_BLOCK // 2]
                low8[q] = u if u < w else w
                high8[q] = u if u > w else w
            width = WINDOW_BLOCK // 4
            while width >= 1:
                for q in range(width):
                    u = low8[q]
                    w = low8[q + width]
                    low8[q] = u if u < w else w
                    u = high8[q]
                    w = high8[q + width]
                    high8[q] = u if u > w else w
                width //= 2
            bmin[t] = low8[0]
            bmax[t] = high8[0]
        else:
            low = x[a]
            high = x[a]
            for i in range(a + 1, stop):
                v = x[i]
                low = v if v < low else low
                high = v if v > high else high
            bmin[t] = low
            bmax[t] = high
    width = 2 * half + 1
    window = np.empty(width)
    cap = 64
    index = np.empty(cap, dtype=np.int64)
    dev = np.empty(cap)
    found = 0
    ambiguous = 0
    for t in range(n_blocks):
        low = bmin[t]
        high = bmax[t]
        if t > 0:
            low = min(low, bmin[t - 1])
            high = max(high, bmax[t - 1])
        if t + 1 < n_blocks:
            low = min(low, bmin[t + 1])
            high = max(high, bmax[t + 1])
        if not high - low >= floor:  # every window of the block's samples lies in [low, high]
            continue
        for j in range(max(lo, base + t * WINDOW_BLOCK), min(hi, base + (t + 1) * WINDOW_BLOCK)):
            v = x[j]
            if not max(v - low, high - v) >= floor:
                continue
            for i in range(width):  # insertion sort of the window
                w = x[j - half + i]
                p = i
                while p > 0 and window[p - 1] > w:
                    window[p] = window[p - 1]
                    p -= 1
                window[p] = w
            d = abs(v - window[half])
            if bound > 0.0 and abs(d - limit) <= bound:
                ambiguous += 1
            if d > limit:
                if found == cap:
                    cap *= 2
                    grown = np.empty(cap, dtype=np.int64)
                    grown[:found] = index[:found]
                    index = grown
                    grown_dev = np.empty(cap)
                    grown_dev[:found] = dev[:found]
                    dev = grown_dev
                index[found] = j
                dev[found] = d
                found += 1
    return index[:found].copy(), dev[:found].copy(), ambiguous

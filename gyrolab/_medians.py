"""Medians of large series: by in-place selection in memory, bounded by a histogram of exact counts from blocks (private).

The time-stamp checks (:mod:`gyrolab.timing`, :mod:`gyrolab.streaming`) and the
spike checks (:mod:`gyrolab.spikes`) take their medians from here, so that the
array and the block paths share one way of computing them.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MEDIAN_BITS", "Histogram", "median_inplace"]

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
        if x.size:
            keys = _keys(x)
            low = int(keys.min())
            counts = np.bincount(keys - low)
            used = np.flatnonzero(counts)
            self.counts[low + used] += counts[used]
            self.n += x.size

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



"""Compiled kernels behind :mod:`gyrolab.lines` (private): the Welch segments, their power, the floor's medians.

Each does what lines.py's numpy expressions do, the same floating-point operations in
the same order, so both give the same bits (``tests/test_lines.py`` compares them);
lines.py calls these where a spectrum is large enough to repay loading them (a few
ms per process from numba's cache) and the numpy expressions below that:

- :func:`windowed`: ``(float32(x) - float32(mean)) * window`` for a batch of
  half-overlapping segments, read from the record in place (numpy first copies each
  batch to float32, then multiplies);
- :func:`add_power`: ``total += sum over segments of (re^2 + im^2)``, the squares
  and their sum in float32 as numpy forms them, the segments added in float64 in
  order;
- :func:`floor_medians`: the running medians of the floor (S2 of lines.py) at
  its anchor bins, the bins of a line left out where enough others remain, a
  window's median the mean of its two middle values when it has an even count.

Compiled by numba with ``cache=True``, GIL released (a log's axes run in threads).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = []


@njit(cache=True, nogil=True)
def windowed(x, first, hop, mean, window, out):
    """Segment ``first + s`` (samples ``(first + s) * hop`` on) into ``out[s]``, mean removed and windowed in float32."""
    m32 = np.float32(mean)
    n = window.shape[0]
    for s in range(out.shape[0]):
        base = (first + s) * hop
        seg = x[base:base + n]
        row = out[s]
        for j in range(n):  # on 1-D views, so that it vectorises
            row[j] = (np.float32(seg[j]) - m32) * window[j]


@njit(cache=True, nogil=True)
def add_power(f, total, scratch):
    """``total += sum over rows of (f.real**2 + f.imag**2)`` (float32 power, float64 sum over the rows in order)."""
    rows, cols = f.shape
    first = f[0]
    for j in range(cols):
        scratch[j] = np.float64(np.float32(first[j].real * first[j].real) + np.float32(first[j].imag * first[j].imag))
    for i in range(1, rows):
        row = f[i]
        for j in range(cols):
            v = row[j]
            scratch[j] += np.float64(np.float32(v.real * v.real) + np.float32(v.imag * v.imag))
    for j in range(cols):
        total[j] += scratch[j]


@njit(cache=True, nogil=True)
def _median(values):
    """numpy's median: the middle value, or the mean of the two middle ones; NaN if any value is NaN."""
    for v in values:
        if np.isnan(v):
            return np.nan
    s = np.sort(values)
    n = s.shape[0]
    if n % 2:
        return s[n // 2]
    return (s[n // 2 - 1] + s[n // 2]) / 2.0


@njit(cache=True, nogil=True)
def floor_medians(psd, keep, anchors, half, least):
    """At each anchor i, the median of ``psd[i - h : i + h + 1]`` (h = half[j], clipped to the spectrum) over the
    bins `keep` flags, or over every bin of the window where fewer than `least` are flagged."""
    n = psd.shape[0]
    out = np.empty(anchors.shape[0])
    buf = np.empty(n)
    for j in range(anchors.shape[0]):
        i, h = anchors[j], half[j]
        lo, hi = max(0, i - h), min(n, i + h + 1)
        count = 0
        for b in range(lo, hi):
            if keep[b]:
                buf[count] = psd[b]
                count += 1
        out[j] = _median(buf[:count].copy() if count >= least else psd[lo:hi].copy())
    return out


def warm():
    """Compile every kernel here into the cache with the argument types lines.py passes (:mod:`gyrolab._warmup`)."""
    x = np.zeros(64)
    x.flags.writeable = False  # lines.py hands the record over read-only, whatever it was
    windowed(x, 0, 8, 0.0, np.ones(16, dtype=np.float32), np.empty((2, 16), dtype=np.float32))
    add_power(np.ones((2, 9), dtype=np.complex64), np.zeros(9), np.empty(9))
    floor_medians(np.ones(40), np.ones(40, dtype=np.bool_), np.array([0, 20], dtype=np.int64),
                  np.array([8, 8], dtype=np.int64), 8)

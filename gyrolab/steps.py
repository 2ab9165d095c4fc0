"""Bias steps in a rate record: found from block means, located to the sample, sized, with their significance.

A bias step (a sensor's offset that jumps: a knock, a power glitch, a
temperature-triggered re-trim) is no noise term: the Allan deviation reads
it as rate random walk (``K = size / sqrt(T)`` over a record of ``T``
seconds, :func:`gyrolab.simulate.bias_step`). This module finds such steps so
that the user is told, and the caller may analyse the longest step-free
segment instead.

The rule (:func:`find_steps`), the same whether the record is in memory or
read back in blocks from disk:

1. The record is cut into ``J`` blocks of ``b`` samples (about
   :data:`STEP_BLOCKS` of them; the last takes the remainder) and each
   block's mean is taken over its samples that are not spikes (the spike
   check's flags, so that a glitch left in is no step).
2. For window sizes ``w = 1, 2, 4, ...`` blocks (up to ``J / MIN_WINDOWS``),
   at every block boundary ``j`` the difference ``D_w(j)`` of the mean of the
   ``w`` blocks after and the ``w`` blocks before is compared with the
   spread of ``D_w`` over the whole record: ``z = |D_w(j) - median(D_w)| /
   (1.4826 MAD(D_w))``. The spread is the noise's own (the Allan deviation at
   ``tau = w b dt`` up to a factor ``sqrt(2)``, taken robustly so that the
   few windows a step touches do not inflate it), whatever its kind: white,
   flicker, random walk, Gauss-Markov; a slow ramp shifts the median, not
   the spread. A random walk's excursions are as frequent at every boundary,
   a step's stands out at one.
3. The largest ``z`` over windows and boundaries is a step when it exceeds
   :data:`STEP_THRESHOLD`; the windows that straddle it are then left out
   and the next largest judged (binary segmentation), up to :data:`MAX_STEPS`.
4. Each step is located as the change point (the largest absolute
   cumulative sum about the mean) of the block means of its windows, then to
   the sample as the change point of the two blocks around that boundary, and
   sized as the mean of the ``w`` blocks after it minus the
   ``w`` before it (the block holding it left out), with the noise's spread
   at that window as its uncertainty.

The threshold's false-alarm rate and the detection rate against the step's
size are measured on simulated records in ``tests/test_steps.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._medians import median_inplace

__all__ = [
    "JUDGED_SAMPLES",
    "MAX_STEPS",
    "MIN_WINDOWS",
    "STEP_BLOCKS",
    "STEP_POLICIES",
    "STEP_THRESHOLD",
    "BiasStep",
    "StepReport",
    "find_steps",
]

#: Samples per block when a series in memory is read as blocks (the bias steps' means of an array). [samples]
JUDGED_SAMPLES = 1 << 18
#: What to do with a bias step: say so (a note and the JSON), or also analyse the longest step-free segment.
STEP_POLICIES = ("note", "split")
#: Blocks a record is cut into for the step search (fewer for records shorter than MIN_BLOCK_SAMPLES each). [1]
STEP_BLOCKS = 1024
#: Fewest samples in a block. [samples]
MIN_BLOCK_SAMPLES = 8
#: The largest window spans at most 1 / MIN_WINDOWS of the blocks, so that the spread of D_w is taken over at
#: least this many independent windows. [1]
MIN_WINDOWS = 32
#: A step stands out by more than this many robust sigmas of D_w. [1]
STEP_THRESHOLD = 7.0
#: Most steps reported per record.
MAX_STEPS = 8
# 1 / Phi^-1(3/4): turns a median absolute deviation into a Gaussian sigma.
_MAD_TO_SIGMA = 1.482602218505602


@dataclass(frozen=True)
class BiasStep:
    """One bias step.

    Attributes
    ----------
    index : int
        The first sample after the step (the record's numbering). [samples]
    size : float
        Mean after minus mean before. [unit of x]
    uncertainty : float
        The noise's spread of that difference (one sigma, robust). [unit of x]
    significance : float
        How far the step stands out of the noise, in robust sigmas of the window difference. [1]
    window : int
        Samples on each side the size was taken over. [samples]
    resolution : int
        Samples the location was searched over (two blocks). [samples]
    """

    index: int
    size: float
    uncertainty: float
    significance: float
    window: int
    resolution: int


@dataclass(frozen=True)
class StepReport:
    """The bias steps of one record and how they were looked for.

    Attributes
    ----------
    steps : tuple of BiasStep
        In order of the record.
    n : int
        Samples of the record. [samples]
    block : int
        Samples per block of the search. [samples]
    threshold : float
        :data:`STEP_THRESHOLD` or the caller's. [1]
    searched : bool
        False when the record was too short, or its block means constant, for a search.
    """

    steps: tuple
    n: int
    block: int
    threshold: float
    searched: bool = True

    @property
    def count(self):
        """Number of steps."""
        return len(self.steps)

    def segments(self):
        """The step-free runs of samples as ``(start, stop)`` pairs (stop exclusive)."""
        edges = [0] + [s.index for s in self.steps] + [self.n]
        return [(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]

    def longest_segment(self):
        """The longest step-free run ``(start, stop)`` (the first if tied)."""
        return max(self.segments(), key=lambda ab: ab[1] - ab[0])


def block_size(n):
    """Samples per block of the step search of a record of `n` samples (:data:`STEP_BLOCKS` blocks, at least
    :data:`MIN_BLOCK_SAMPLES` samples each)."""
    return max(MIN_BLOCK_SAMPLES, n // STEP_BLOCKS)


def block_means(blocks, n, b, exclude=()):
    """The mean of every block of `b` samples of a record given in blocks of any size, spikes left out.

    Each block's samples are gathered whole and summed by one ``np.sum`` (whole
    blocks within a given one as the rows of one ``np.sum(axis=1)``, which
    sums each row as it sums that row alone), so the means are the same floats
    whatever the sizes of the blocks given.

    Parameters
    ----------
    blocks : iterable of ndarray
        The record in order. [u]
    n : int
        Its length. [samples]
    b : int
        Samples per block; the last block takes the remainder. [samples]
    exclude : array_like of int
        Samples left out (the spikes).

    Returns
    -------
    ndarray, shape (n // b,)
        [u]
    """
    J = n // b
    sums, counts = np.zeros(J), np.full(J, b, dtype=np.int64)
    counts[-1] = n - (J - 1) * b
    skip = np.unique(np.asarray(exclude, dtype=np.int64))  # sorted: a block's spikes found by bisection

    def skipped(lo, hi):
        return skip[np.searchsorted(skip, lo):np.searchsorted(skip, hi)] - lo

    pending, start, j = [], 0, 0  # samples of block j gathered so far, and the first sample of block j
    for block in blocks:
        block = np.asarray(block, dtype=np.float64)
        while block.size:
            q = min(block.size // b, J - 1 - j) if not pending else 0
            if q > 1:  # whole blocks before the last: summed row by row, as np.sum sums each alone
                rows = block[:q * b].reshape(q, b)
                bad = skipped(start, start + q * b)
                if bad.size:
                    rows = rows.copy()
                    rows.reshape(-1)[bad] = 0.0
                    counts[j:j + q] -= np.bincount(bad // b, minlength=q)
                sums[j:j + q] = np.sum(rows, axis=1)
                block, start, j = block[q * b:], start + q * b, j + q
                continue
            stop = start + (counts[j] if j < J else 0)
            have = sum(p.size for p in pending)
            take = min(block.size, stop - start - have)
            pending.append(block[:take])
            block = block[take:]
            if have + take == stop - start:
                values = np.concatenate(pending) if len(pending) > 1 else pending[0]
                bad = skipped(start, stop)
                if bad.size:
                    values = values.copy()
                    values[bad] = 0.0
                sums[j] = np.sum(values)
                counts[j] -= bad.size
                pending, start, j = [], stop, j + 1
    with np.errstate(invalid="ignore", divide="ignore"):
        means = sums / counts
    if not np.all(counts > 0):  # a block of spikes only: the mean of its neighbours' means
        good = counts > 0
        means[~good] = np.interp(np.flatnonzero(~good), np.flatnonzero(good), means[good])
    return means


def find_steps(blocks, n, read, *, exclude=(), threshold=STEP_THRESHOLD):
    """The bias steps of a record (see the module's rule).

    Parameters
    ----------
    blocks : iterable of ndarray
        The record in order, in blocks of any size (read once). [u]
    n : int
        Its length. [samples]
    read : callable
        ``read(lo, hi)`` returns the samples ``lo:hi`` (two blocks of the search, to locate a step). [u]
    exclude : array_like of int
        Samples left out of the means (the spikes).
    threshold : float
        In robust sigmas of the window difference. [1]

    Returns
    -------
    StepReport
    """
    b = block_size(n)
    J = n // b
    if J < 2 * MIN_WINDOWS:
        return StepReport((), n, b, threshold, searched=False)
    y = block_means(blocks, n, b, exclude)
    c = np.concatenate([[0.0], np.cumsum(y)])
    scales, diffs = [], []
    w = 1
    while w <= J // MIN_WINDOWS:
        j = np.arange(w, J - w + 1)
        d = ((c[j + w] - c[j]) - (c[j] - c[j - w])) / w  # mean of the w blocks after j minus the w before
        work = d.copy()
        med = median_inplace(work)
        np.subtract(d, med, out=work)
        np.abs(work, out=work)
        sigma = _MAD_TO_SIGMA * median_inplace(work)
        if sigma == 0.0:
            sigma = float(np.std(d))
        if sigma > 0.0:
            scales.append((w, j, med, sigma))
            diffs.append(np.abs(d - med) / sigma)
        w *= 2
    if not scales:
        return StepReport((), n, b, threshold, searched=False)
    found = []
    for _ in range(MAX_STEPS):
        best = None
        for (w, j, med, sigma), z in zip(scales, diffs):
            k = int(np.argmax(z))
            if z[k] > threshold and (best is None or z[k] > best[0]):
                best = (float(z[k]), w, int(j[k]), sigma)
        if best is None:
            break
        z, w, boundary, sigma = best
        for (w2, j2, _, _), zz in zip(scales, diffs):
            zz[np.abs(j2 - boundary) <= w2] = 0.0  # the windows that straddle it (and its two blocks)
        found.append(_located(read, y, n, b, boundary, w, z, sigma, exclude))
    found.sort(key=lambda s: s.index)
    return StepReport(tuple(found), n, b, threshold)


def _located(read, y, n, b, boundary, w, z, sigma, exclude):
    """The step near block boundary `boundary`: its sample (the change point of the two blocks around it) and
    size (the w blocks after its block minus the w before)."""
    J = y.size
    lo_b, hi_b = max(0, boundary - w), min(J, boundary + w)  # first the block: the change point of the means
    if hi_b - lo_b > 2:
        s = np.cumsum(y[lo_b:hi_b] - np.mean(y[lo_b:hi_b]))[:-1]
        boundary = lo_b + 1 + int(np.argmax(np.abs(s)))
    lo, hi = (boundary - 1) * b, min(n, (boundary + 1) * b) if boundary + 1 < J else n
    x = np.array(read(lo, hi), dtype=np.float64)
    skip = np.asarray(exclude, dtype=np.int64)
    skip = skip[(skip >= lo) & (skip < hi)] - lo
    if skip.size:  # a spike is no change point
        x[skip] = np.median(np.delete(x, skip)) if skip.size < x.size else 0.0
    s = np.cumsum(x - np.mean(x))[:-1]  # s[k - 1]: the cumulative sum of the first k samples
    index = lo + 1 + int(np.argmax(np.abs(s)))
    held = min(index // b, J - 1)  # the block holding the step, left out of the size
    before, after = y[max(0, held - w):held], y[held + 1:held + 1 + w]
    if not before.size or not after.size:  # at the record's edge: the boundary's own windows
        before, after = y[max(0, boundary - w):boundary], y[boundary:boundary + w]
    size = float(np.mean(after) - np.mean(before))
    return BiasStep(index=int(index), size=size, uncertainty=sigma, significance=z,
                    window=int(min(before.size, after.size) * b), resolution=int(hi - lo))


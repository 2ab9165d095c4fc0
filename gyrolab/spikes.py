"""Spikes in a series: found robustly, in memory or from blocks, and replaced by one rule.

- :func:`find_outliers`: single-sample spikes, found robustly from the first
  difference (median absolute deviation, threshold ``k`` robust sigmas, default
  8): the scale by :func:`spike_scale`, the spikes by :func:`flag_spikes`
  (which judges the first and last samples too); and :func:`replace_outliers`,
  which replaces exactly those samples by the median of their nearest good
  neighbours (:func:`spike_replacements`).
- :func:`streaming_outliers`: the same check in three passes over a series
  given in blocks (a log larger than memory), the same rule on a median and
  MAD bounded by a histogram of exact counts.

Spike policies (see :data:`OUTLIER_POLICIES`): ``"keep"`` (leave them in,
reported) and ``"exclude"`` (replace each, reported).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._medians import Histogram, median_inplace
from ._validate import positive
from .errors import GyrolabError, InputError

__all__ = [
    "OUTLIER_POLICIES",
    "OUTLIER_THRESHOLD",
    "OutlierReport",
    "StreamingOutliers",
    "find_outliers",
    "flag_spikes",
    "replace_outliers",
    "spike_replacements",
    "spike_scale",
    "streaming_outliers",
]

#: What to do with spikes: leave them in, or replace each by the median of its
#: nearest good neighbours (reported, never silent).
OUTLIER_POLICIES = ("keep", "exclude")
#: Default spike threshold, in robust standard deviations of the first difference.
OUTLIER_THRESHOLD = 8.0

# 1 / Phi^-1(3/4): turns a median absolute deviation into a Gaussian sigma.
_MAD_TO_SIGMA = 1.482602218505602


@dataclass(frozen=True)
class OutlierReport:
    """Single-sample spikes found in one series.

    Attributes
    ----------
    index : ndarray of int, shape (count,)
        Indices of the spike samples.
    threshold : float
        The threshold used, in robust standard deviations of the first difference. [1]
    scale : float
        That robust standard deviation, ``1.4826 * MAD(diff(x))``. [unit of x]
    excess : ndarray of float, shape (count,)
        How far each spike stands out: the smaller of its two differences
        (to the sample before and after), in units of `scale`. [1]
    """

    index: np.ndarray
    threshold: float
    scale: float
    excess: np.ndarray

    @property
    def count(self):
        """Number of spikes."""
        return int(self.index.size)


def find_outliers(x, threshold=OUTLIER_THRESHOLD):
    """Find single-sample spikes in a series.

    The robust scale of the first difference ``d = diff(x)``,
    ``s = 1.4826 * median(|d - median(d)|)``, computed exactly, is judged by
    the rule :func:`streaming_outliers` applies to the same
    scale bounded from blocks: :func:`spike_scale` (the scale) and
    :func:`flag_spikes` (which samples are spikes).

    Sample ``i`` is a spike when it differs from both neighbours, in the same
    direction, by more than `threshold` robust standard deviations of the first
    difference: ``|x[i] - x[i-1]| > k s``, ``|x[i+1] - x[i]| > k s`` and the two
    differences have opposite signs. Differencing makes the test insensitive to
    slow drift (bias instability, random walk), the median makes ``s``
    insensitive to the spikes themselves, and requiring both sides rejects steps
    (a genuine change of rate shows one large difference, a glitch two). With
    white Gaussian noise and k = 8 a false alarm has a probability below 1e-14
    per sample. When the MAD is 0 (coarsely quantised, mostly constant data)
    ``s`` falls back to the standard deviation of ``d``. The first sample, which
    has one neighbour, is a spike when it differs from each of the next two
    samples, in the same direction, by more than ``k s``; the last likewise
    from the two before it.

    Parameters
    ----------
    x : array_like, shape (n,)
        The series, e.g. an angular rate. [any unit]
    threshold : float
        k, in robust standard deviations. [1]

    Returns
    -------
    OutlierReport
    """
    k = positive(threshold, "outlier threshold", "robust standard deviations")
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 1:
        raise GyrolabError(f"find_outliers takes one series, got shape {x.shape}")
    empty = OutlierReport(np.zeros(0, dtype=np.int64), k, 0.0, np.zeros(0))
    if x.size < 3:
        return empty
    d = np.diff(x)
    work = d.copy()  # one scratch array, reused; medians by in-place selection
    med = median_inplace(work)
    np.subtract(d, med, out=work)
    np.abs(work, out=work)
    scale, _ = spike_scale(median_inplace(work), lambda: float(np.std(d)))
    del work
    if scale == 0.0:
        return empty
    index, excess = flag_spikes(d, k * scale, scale)
    return OutlierReport(index, k, scale, excess)


def spike_scale(mad, std, mad_bound=0.0):
    """The scale the spike threshold is in: the one rule of :func:`find_outliers` and the streaming check.

    ``1.4826 * mad``, the Gaussian standard deviation a median absolute
    deviation of the first difference stands for; when the MAD is 0 (coarsely
    quantised, mostly constant data), the first difference's standard
    deviation ``std()``. A scale of 0 (a constant series) means no spikes.

    Parameters
    ----------
    mad : float
        Median absolute deviation of the first difference. [unit of x]
    std : callable
        ``std()``, the first difference's standard deviation (ddof 0), asked only when the MAD is 0. [unit of x]
    mad_bound : float
        How far the exact MAD may lie from `mad` (0 when it is exact). [unit of x]

    Returns
    -------
    (float, float)
        The scale and how far the exact one may lie from it (0 when `std` is used). [unit of x]
    """
    scale = _MAD_TO_SIGMA * mad
    if scale != 0.0:
        return scale, _MAD_TO_SIGMA * mad_bound
    return std(), 0.0


def flag_spikes(d, limit, scale, *, first=True, last=True):
    """The spikes among the samples a run of first differences surrounds: the one spike rule of both paths.

    With ``d[j] = x[s + j + 1] - x[s + j]`` for a run of ``m`` differences
    starting at sample ``s``, the samples ``s + 1 .. s + m - 1`` are judged
    (each has both its differences in the run): a spike differs from both
    neighbours by more than `limit` with opposite signs. When `first`, ``d[0]``
    is the series' first difference and sample ``s`` (the first sample) is
    judged too: it is a spike when it differs from each of the next two
    samples by more than `limit`, in the same direction (``d[0]`` and
    ``d[0] + d[1]`` beyond `limit` with one sign); when `last`, the last
    sample likewise, from ``d[-1]`` and ``d[-2] + d[-1]``. As inside, a
    sample flagged next to another keeps a good neighbour unless three in a
    row are flagged.

    Parameters
    ----------
    d : ndarray, shape (m,)
        The run of first differences. [unit of x]
    limit : float
        ``k * scale``. [unit of x]
    scale : float
        The robust scale (:func:`spike_scale`), for the excess. [unit of x]
    first, last : bool
        Whether the run starts at the series' first difference, ends at its last.

    Returns
    -------
    index : ndarray of int
        The spikes, counted from sample ``s``, ascending.
    excess : ndarray of float
        How far each stands out: the smaller of its two differences (at an edge, to the next two samples), in
        units of `scale`. [1]
    """
    big = (d > limit) | (d < -limit)  # |d| > limit, without a float temporary the size of d
    cand = np.flatnonzero(big[:-1] & big[1:])
    left, right = d[cand], d[cand + 1]
    keep = np.sign(left) != np.sign(right)
    index = (cand[keep] + 1).astype(np.int64)
    excess = np.minimum(np.abs(left[keep]), np.abs(right[keep])) / scale
    if d.size < 2:
        return index, excess
    if first and (edge := _edge_excess(float(d[0]), float(d[0] + d[1]), limit)):
        index = np.concatenate([[0], index]).astype(np.int64)
        excess = np.concatenate([[edge / scale], excess])
    if last and (edge := _edge_excess(float(d[-1]), float(d[-2] + d[-1]), limit)):
        index = np.concatenate([index, [d.size]]).astype(np.int64)
        excess = np.concatenate([excess, [edge / scale]])
    return index, excess


def _edge_excess(near, far, limit):
    """The smaller of an edge sample's differences to its next two samples, if both exceed `limit` with one sign."""
    if abs(near) > limit and abs(far) > limit and (near > 0) == (far > 0):
        return min(abs(near), abs(far))
    return 0.0


def replace_outliers(x, index, *, out=None):
    """Replace the given samples by the median of their nearest good neighbours.

    Each sample in `index` takes the median of the up-to-four samples at
    ``i-2, i-1, i+1, i+2`` that are not themselves in `index` (fewer at the
    ends): :func:`spike_replacements` on the array. This is the
    ``outliers='exclude'`` policy: one sample per spike is changed, the
    sampling stays uniform, and the caller reports how many.

    Parameters
    ----------
    x : array_like, shape (n,)
        The series. [any unit]
    index : array_like of int
        The samples to replace (e.g. ``find_outliers(x).index``).
    out : ndarray, optional
        Write into this array (may be `x` itself) instead of a copy.

    Returns
    -------
    ndarray, shape (n,)
        The series with those samples replaced.
    """
    x = np.asarray(x, dtype=np.float64)
    index = np.asarray(index, dtype=np.int64)
    y = x.copy() if out is None else out
    if index.size:
        y[index] = spike_replacements(index, x.size, lambda lo, hi: x[lo:hi])
    return y


def spike_replacements(index, n, read):
    """The values the ``outliers='exclude'`` policy gives the spikes `index` of a series: the one replacement rule.

    Each spike ``i`` takes the median of the up-to-four samples at ``i-2, i-1,
    i+1, i+2`` that lie in the series and are not spikes themselves; the
    samples are read through `read`, so that a series in memory and one on
    disk are replaced alike.

    Parameters
    ----------
    index : array_like of int
        The spikes. [samples]
    n : int
        Length of the series. [samples]
    read : callable
        ``read(lo, hi)`` returns the samples ``lo:hi`` of the series (at most 5). [any unit]

    Returns
    -------
    ndarray of float, shape (len(index),)
        The replacement of each spike. [unit of the series]

    Raises
    ------
    InputError
        A spike whose four neighbours are all spikes (or outside the series): not an isolated glitch.
    """
    index = np.asarray(index, dtype=np.int64)
    values = np.empty(index.size)
    if not index.size:
        return values
    if index.min() < 0 or index.max() >= n:
        raise GyrolabError(f"outlier indices must lie in [0, {n}), got {index.min()}..{index.max()}")
    flagged = np.unique(index)
    near = index[:, None] + np.array([-2, -1, 1, 2])
    pos = np.minimum(np.searchsorted(flagged, near), flagged.size - 1)
    good = (near >= 0) & (near < n) & (flagged[pos] != near)
    for k, i in enumerate(index.tolist()):
        nb = near[k][good[k]]
        if not nb.size:
            raise InputError(
                f"sample {i} and all its neighbours within two samples are spikes; there is nothing to replace "
                "it with",
                "inspect the log: this is not an isolated glitch; use {@outliers=keep}",
            )
        lo = max(0, i - 2)
        y = read(lo, min(n, i + 3))
        values[k] = float(np.median(y[nb - lo]))
    return values


# ---------------------------------------------------------------------------
# Spikes
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class StreamingOutliers:
    """What :func:`streaming_outliers` found, and how far its robust scale may be off.

    Attributes
    ----------
    report : OutlierReport
        The spikes, as :func:`find_outliers` reports them, with
        the estimated scale.
    scale_bound : float
        The scale of :func:`find_outliers` lies within this of
        ``report.scale``. [unit of x]
    ambiguous : int
        First differences within ``threshold * scale_bound`` of the spike limit,
        which the exact scale could class otherwise (0: the spikes are exactly
        those ``find_outliers`` finds).
    """

    report: OutlierReport
    scale_bound: float
    ambiguous: int


def _differences(blocks):
    """The first differences of a series given in blocks, block by block (the carry across blocks included)."""
    last = None
    for block in blocks:
        x = np.asarray(block, dtype=np.float64)
        if x.ndim != 1:
            raise GyrolabError(f"series blocks must be 1-D, got shape {x.shape}")
        if not x.size:
            continue
        d = np.diff(x) if last is None else np.diff(np.concatenate([[last], x]))
        last = float(x[-1])
        yield d


def streaming_outliers(blocks, threshold=OUTLIER_THRESHOLD):
    """The spike check of :func:`find_outliers` in three passes over a series given in blocks.

    The same rule, :func:`spike_scale` and
    :func:`flag_spikes` (the first and last samples judged as
    there), on a robust scale ``s = 1.4826 * median(|d - median(d)|)``,
    ``d = diff(x)``, bounded here rather than computed exactly. Pass 1 counts d
    in a histogram of exact counts (bins of relative width 2^-10,
    :data:`MEDIAN_BITS`), which bounds median(d) to a bin; values in the
    median's bin are tracked in pass 2, so a median that many samples share
    exactly (quantised data) comes out exact. Pass 2 counts ``|d - median|``
    the same way: the MAD is bounded by its bin plus the median's bound
    (``|d - a|`` moves by at most ``|a - b|`` when a becomes b). Pass 3 flags
    the spikes with the estimated ``s``. Relative error of ``s``: about
    ``2^-11 (1 + |median(d)| / MAD)``; with it, the spikes are exactly
    ``find_outliers``' unless a difference lies within ``k * scale_bound`` of
    the limit (counted in ``ambiguous``).

    Parameters
    ----------
    blocks : callable
        ``blocks()`` returns a fresh iterable of the series' blocks, in order
        (called three times), e.g. ``lambda: (c.gyro["x"] for c in iter_imu_chunks(path))``. [any unit]
    threshold : float
        k, in robust standard deviations. [1]

    Returns
    -------
    StreamingOutliers

    Notes
    -----
    Memory: two histograms (32 MiB of address space each, only the pages of
    bins in use resident), a few copies of two blocks, and the spikes found.
    """
    k = positive(threshold, "outlier threshold", "robust standard deviations")
    # pass 1: median of d, and sums about the first difference for the std fallback
    h = Histogram()
    c = None
    s1 = s2 = 0.0
    for d in _differences(blocks()):
        h.add(d)
        if c is None and d.size:
            c = float(d[0])
        if d.size:
            e = d - c
            s1 += float(np.sum(e))
            s2 += float(np.dot(e, e))
    n_d = h.n
    if n_d < 2:
        return _no_spikes(k)
    med, med_b = h.median()
    lo, hi = med - med_b, med + med_b
    # pass 2: |d - med| counted; the values in the median's range tracked (exact when they are all one)
    h2 = Histogram()
    zeros = 0
    vmin, vmax = math.inf, -math.inf
    for d in _differences(blocks()):
        inside = d[(d >= lo) & (d <= hi)]
        if inside.size:
            vmin, vmax = min(vmin, float(inside.min())), max(vmax, float(inside.max()))
        a = np.abs(d - med)
        zeros += int(np.count_nonzero(a == 0.0))
        h2.add(a)
    if vmin == vmax:  # every value in the median's bins is the same: that is the median, exactly
        if med != vmin:
            return _outliers_exact_median(blocks, k, vmin, n_d, s1, s2)
        med_b = 0.0
    mad, mad_b = (0.0, 0.0) if 2 * zeros > n_d else h2.median()
    return _flag(blocks, k, *spike_scale(mad, _std(n_d, s1, s2), mad_b + med_b))


def _no_spikes(k):
    return StreamingOutliers(OutlierReport(np.zeros(0, dtype=np.int64), k, 0.0, np.zeros(0)), 0.0, 0)


def _std(n, s1, s2):
    """The standard deviation (ddof 0) from sums about a value, when asked."""
    return lambda: math.sqrt(max(s2 / n - (s1 / n) ** 2, 0.0))


def _outliers_exact_median(blocks, k, median, n_d, s1, s2):
    """Pass 2 again with the median known exactly (all values in its bins equal)."""
    h2 = Histogram()
    zeros = 0
    for d in _differences(blocks()):
        a = np.abs(d - median)
        zeros += int(np.count_nonzero(a == 0.0))
        h2.add(a)
    mad, mad_b = (0.0, 0.0) if 2 * zeros > n_d else h2.median()
    return _flag(blocks, k, *spike_scale(mad, _std(n_d, s1, s2), mad_b))


def _flag(blocks, k, scale, scale_b):
    """Pass 3: :func:`flag_spikes` on runs of differences, each overlapping the next by one.

    A run is judged when the next block arrives (then it is not the series' last), or at the end;
    it starts at sample `s`, and the first run also judges the first sample once it holds two differences.
    """
    if scale == 0.0:
        return _no_spikes(k)
    limit = k * scale
    found, excess = [], []
    ambiguous = 0
    run, s, first = None, 0, True

    def judge(last):
        index, exc = flag_spikes(run, limit, scale, first=first, last=last)
        found.append(s + index)
        excess.append(exc)

    for d in _differences(blocks()):
        if not d.size:
            continue
        ambiguous += int(np.count_nonzero(np.abs(np.abs(d) - limit) <= k * scale_b))
        if run is None:
            run = d
        elif run.size < 2:  # the first sample needs two differences to be judged
            run = np.concatenate([run, d])
        else:
            judge(last=False)
            s += run.size - 1
            run, first = np.concatenate([run[-1:], d]), False
    if run is not None:
        judge(last=True)
    idx = np.concatenate(found).astype(np.int64) if found else np.zeros(0, dtype=np.int64)
    exc = np.concatenate(excess) if excess else np.zeros(0)
    return StreamingOutliers(OutlierReport(idx, k, scale, exc), scale_b, ambiguous)

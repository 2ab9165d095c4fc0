"""Spikes in a series: found robustly, in memory or from blocks, and replaced by one rule.

- :func:`find_outliers`: spikes and glitches of up to :data:`MAX_RUN` samples
  in a row, found robustly (a sample more than ``k`` robust sigmas of the
  first difference, its median absolute deviation, from the median of the
  eleven samples around it; default k = 8): the scale by :func:`spike_scale`, the
  spikes by :func:`flag_spikes` (which judges the first and last samples
  too); and :func:`replace_outliers`, which replaces exactly those samples by
  the median of the good samples around their run (:func:`spike_replacements`).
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

from ._medians import Histogram, difference_order, window_flags
from ._validate import positive
from .errors import GyrolabError, InputError

__all__ = [
    "OUTLIER_POLICIES",
    "OUTLIER_THRESHOLD",
    "MAX_RUN",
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
#: Longest run of consecutive samples judged as one glitch (a bus error a few samples long). [samples]
MAX_RUN = 5

# 1 / Phi^-1(3/4): turns a median absolute deviation into a Gaussian sigma.
_MAD_TO_SIGMA = 1.482602218505602


@dataclass(frozen=True)
class OutlierReport:
    """Spikes and short glitches found in one series.

    Attributes
    ----------
    index : ndarray of int, shape (count,)
        Indices of the flagged samples (a glitch's every sample), ascending.
    threshold : float
        The threshold used, in robust standard deviations of the first difference. [1]
    scale : float
        That robust standard deviation, ``1.4826 * MAD(diff(x))``. [unit of x]
    excess : ndarray of float, shape (count,)
        How far each flagged sample stands out of the median of its window
        of eleven samples, in units of `scale`. [1]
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
    """Find spikes and short glitches (runs of up to :data:`MAX_RUN` samples) in a series.

    The robust scale of the first difference ``d = diff(x)``,
    ``s = 1.4826 * median(|d - median(d)|)``, computed exactly (selected in a
    pass over x, :func:`gyrolab._medians.difference_order`), is judged by
    the rule :func:`streaming_outliers` applies to the same scale bounded from
    blocks: :func:`spike_scale` (the scale) and :func:`flag_spikes` (which
    samples are spikes).

    Sample ``j`` is a spike when it lies more than `threshold` robust
    standard deviations of the first difference, ``k s``, from the median of the
    ``2 MAX_RUN + 1 = 11`` samples centred on it (a Hampel filter with a global
    scale). A glitch of up to :data:`MAX_RUN` samples in a row leaves that
    median on the good samples, so every sample of it is flagged, at any size;
    after a genuine change of rate (a step) at least six of the eleven agree
    with the sample, so it is not; slow drift (bias instability, random walk)
    moves the median with it. The median makes ``s`` insensitive to the spikes
    themselves. With white Gaussian noise (``s = sqrt(2) sigma``; a sample's
    distance from the median of its window, itself included, has a sigma of
    0.98 sigma) and k = 8 a sample is flagged when it stands 11.6 of those
    sigmas out, a probability of 5e-31. When the MAD is 0 (coarsely
    quantised, mostly constant data) ``s`` falls back to the standard
    deviation of ``d``. At the record's edges the window is the
    first (last) eleven samples: up to five samples at the start that differ
    from the rest are flagged, six are a step.

    Parameters
    ----------
    x : array_like, shape (n,)
        The series, e.g. an angular rate. [any unit]
    threshold : float
        k, in robust standard deviations. [1]

    Returns
    -------
    OutlierReport

    Raises
    ------
    GyrolabError
        A NaN in `x` (the readers refuse non-finite values before this).
    """
    k = positive(threshold, "outlier threshold", "robust standard deviations")
    x = np.ascontiguousarray(x, dtype=np.float64)
    if x.ndim != 1:
        raise GyrolabError(f"find_outliers takes one series, got shape {x.shape}")
    empty = OutlierReport(np.zeros(0, dtype=np.int64), k, 0.0, np.zeros(0))
    if x.size < 3:
        return empty
    med = _median_of_differences(x, None)
    if math.isnan(med):
        bad = np.flatnonzero(~np.isfinite(x))
        raise GyrolabError(f"find_outliers takes finite values; sample {int(bad[0])} is {x[bad[0]]}")
    scale, _ = spike_scale(_median_of_differences(x, med), lambda: float(np.std(np.diff(x))))
    if scale == 0.0:
        return empty
    index, excess, _ = flag_spikes([x], k * scale, scale)
    return OutlierReport(index, k, scale, excess)


def _median_of_differences(x, centre):
    """The median of ``np.diff(x)`` (`centre` None) or of ``|np.diff(x) - centre|``, exactly (NaN for a NaN)."""
    m = x.size - 1
    a, b = difference_order(x, centre, (m - 1) // 2, m // 2)
    return a if m % 2 else 0.5 * (a + b)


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


def flag_spikes(blocks, limit, scale, bound=0.0):
    """The spikes and glitches of a series given in blocks: the one rule of both paths (see :func:`find_outliers`).

    Sample ``j`` is flagged when it lies more than `limit` from the median of
    the ``2 MAX_RUN + 1`` samples centred on it (the first or last that many
    at the series' edges). The blocks are judged in buffers that overlap by
    ``2 MAX_RUN`` samples, so that every sample is judged once with its whole
    window, whatever the block sizes (the in-memory check passes the array as
    one block). A window's median is taken only where the range of the
    samples around it could hold a distance beyond ``limit - bound``
    (:func:`gyrolab._medians.window_flags`); no other sample can be flagged or
    ambiguous, so the flags are those of every window's median. The samples
    must be finite.

    Parameters
    ----------
    blocks : iterable of ndarray
        The series in order. [unit of x]
    limit : float
        ``k * scale``. [unit of x]
    scale : float
        The robust scale (:func:`spike_scale`), for the excess. [unit of x]
    bound : float
        How far the exact limit may lie from `limit` (0 when it is exact). [unit of x]

    Returns
    -------
    index : ndarray of int
        The flagged samples, ascending.
    excess : ndarray of float
        How far each stands out of its window's median, in units of `scale`. [1]
    ambiguous : int
        Samples whose distance from their window's median lies within `bound` of `limit` (0 when `bound` is 0).
    """
    width = 2 * MAX_RUN + 1
    # no sample whose window's range is below this can lie beyond the limit or within `bound` of it (a margin
    # far above the rounding of the distances)
    floor = (limit - bound) - 2.0 ** -40 * (limit + bound)
    found, excess = [], []
    ambiguous = 0
    buf, base, judged = np.zeros(0), 0, 0  # buf holds samples base..; samples before `judged` are judged

    def judge(lo, hi, centre=None):
        """Samples lo..hi-1 of buf (buffer numbering), each against the window centred on itself or on `centre`."""
        nonlocal ambiguous
        if hi <= lo:
            return
        if centre is None:
            j, dev, amb = window_flags(buf, lo, hi, MAX_RUN, limit, floor, bound, n=base + buf.size)
            ambiguous += amb
        else:
            med = np.partition(buf[centre - MAX_RUN:centre + MAX_RUN + 1], MAX_RUN)[MAX_RUN]
            dev = np.abs(buf[lo:hi] - med)
            if bound:
                ambiguous += int(np.count_nonzero(np.abs(dev - limit) <= bound))
            j = np.flatnonzero(dev > limit)
            dev = dev[j]
            j = j + lo
        found.append(base + j)
        excess.append(dev / scale)

    for block in blocks:
        block = np.asarray(block, dtype=np.float64)
        if not block.size:
            continue
        buf = np.concatenate([buf, block]) if buf.size else np.ascontiguousarray(block)
        n_now = base + buf.size
        if n_now < width:
            continue
        if judged == 0:  # the first samples: the window of the first `width`
            judge(0, MAX_RUN, MAX_RUN)
            judged = MAX_RUN
        end = n_now - MAX_RUN  # samples with a whole centred window in the buffer
        judge(judged - base, end - base)
        judged = max(judged, end)
        keep = min(judged - MAX_RUN - base, buf.size - width)  # the last window's samples stay
        if keep > 0:
            buf, base = buf[keep:], base + keep
    n = base + buf.size
    if n >= 3:
        if n < width:  # a short series: one window, all of it
            med = float(np.median(buf))
            dev = np.abs(buf - med)
            hit = np.flatnonzero(dev > limit)
            found.append(hit)
            excess.append(dev[hit] / scale)
            if bound:
                ambiguous += int(np.count_nonzero(np.abs(dev - limit) <= bound))
        else:  # the last samples: the window of the last `width`
            judge(judged - base, buf.size, buf.size - 1 - MAX_RUN)
    if not found:
        return np.zeros(0, dtype=np.int64), np.zeros(0), ambiguous
    return np.concatenate(found).astype(np.int64), np.concatenate(excess), ambiguous


def replace_outliers(x, index, *, out=None):
    """Replace the given samples by the median of their nearest good neighbours.

    Each run of consecutive samples in `index` takes the median of the up-to-four
    samples just outside it, two before and two after, that are not themselves
    in `index` (fewer at the ends): :func:`spike_replacements` on the array.
    This is the ``outliers='exclude'`` policy: the flagged samples are changed,
    the sampling stays uniform, and the caller reports how many.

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

    The flagged samples form runs of consecutive samples; every sample of a
    run takes the median of the up-to-four samples at ``a-2, a-1`` and
    ``b+1, b+2`` (the run being ``a .. b``) that lie in the series and are not
    flagged themselves. The samples are read through `read`, so that a series
    in memory and one on disk are replaced alike.

    Parameters
    ----------
    index : array_like of int
        The spikes. [samples]
    n : int
        Length of the series. [samples]
    read : callable
        ``read(lo, hi)`` returns the samples ``lo:hi`` of the series (at most ``MAX_RUN + 4``). [any unit]

    Returns
    -------
    ndarray of float, shape (len(index),)
        The replacement of each spike. [unit of the series]

    Raises
    ------
    InputError
        More than :data:`MAX_RUN` flagged samples in a row, or a run with no good sample around it: not a
        glitch.
    """
    index = np.asarray(index, dtype=np.int64)
    values = np.empty(index.size)
    if not index.size:
        return values
    if index.min() < 0 or index.max() >= n:
        raise GyrolabError(f"outlier indices must lie in [0, {n}), got {index.min()}..{index.max()}")
    flagged = np.unique(index)
    cut = np.flatnonzero(np.diff(flagged) != 1)
    starts = flagged[np.concatenate([[0], cut + 1])]
    stops = flagged[np.concatenate([cut, [flagged.size - 1]])] + 1
    run_value = np.empty(starts.size)
    for r, (a, b) in enumerate(zip(starts.tolist(), stops.tolist())):
        near = np.array([a - 2, a - 1, b, b + 1])
        pos = np.minimum(np.searchsorted(flagged, near), flagged.size - 1)
        nb = near[(near >= 0) & (near < n) & (flagged[pos] != near)]
        if b - a > MAX_RUN or not nb.size:
            what = f"samples {a}..{b - 1} ({b - a} in a row) are" if b - a > 1 else f"sample {a} is"
            raise InputError(
                f"{what} all spikes, with no good sample within two samples of them"
                if not nb.size and b - a <= MAX_RUN else
                f"{what} all spikes: longer than a glitch ({MAX_RUN} samples at most); there is nothing to "
                "replace them with",
                "inspect the log: this is not an isolated glitch; use {@outliers=keep}",
            )
        lo = max(0, a - 2)
        y = read(lo, min(n, b + 2))
        run_value[r] = float(np.median(y[nb - lo]))
    values[:] = run_value[np.searchsorted(starts, index, side="right") - 1]
    return values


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
        if last is None:
            d = np.diff(x)
        else:  # x[0] - last, then np.diff(x): np.diff of the two joined, without joining them
            d = np.empty(x.size)
            d[0] = x[0] - last
            np.subtract(x[1:], x[:-1], out=d[1:])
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
    the spikes with the estimated ``s`` (when the MAD is 0, a pass before it
    takes the standard deviation of d). Relative error of ``s``: about
    ``2^-11 (1 + |median(d)| / MAD)``; with it, the spikes are exactly
    ``find_outliers``' unless a difference lies within ``k * scale_bound`` of
    the limit (counted in ``ambiguous``).

    Parameters
    ----------
    blocks : callable
        ``blocks()`` returns a fresh iterable of the series' blocks, in order
        (called three times; once more for a median many differences share exactly, and once for a MAD of 0),
        e.g. ``lambda: (c.gyro["x"] for c in iter_imu_chunks(path))``. [any unit]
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
    # pass 1: median of d
    h = Histogram()
    for d in _differences(blocks()):
        h.add(d)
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
        z, low, high = h2.add_distances(d, med, lo, hi)
        zeros, vmin, vmax = zeros + z, min(vmin, low), max(vmax, high)
    if vmin == vmax:  # every value in the median's bins is the same: that is the median, exactly
        if med != vmin:
            return _outliers_exact_median(blocks, k, vmin, n_d)
        med_b = 0.0
    mad, mad_b = (0.0, 0.0) if 2 * zeros > n_d else h2.median()
    return _flag(blocks, k, *spike_scale(mad, _std(blocks, n_d), mad_b + med_b))


def _no_spikes(k):
    return StreamingOutliers(OutlierReport(np.zeros(0, dtype=np.int64), k, 0.0, np.zeros(0)), 0.0, 0)


def _std(blocks, n):
    """The first difference's standard deviation (ddof 0), from sums about its first value: a pass, when asked."""

    def std():
        c = None
        s1 = s2 = 0.0
        for d in _differences(blocks()):
            if c is None and d.size:
                c = float(d[0])
            if d.size:
                e = d - c
                s1 += float(np.sum(e))
                s2 += float(np.dot(e, e))
        return math.sqrt(max(s2 / n - (s1 / n) ** 2, 0.0))

    return std


def _outliers_exact_median(blocks, k, median, n_d):
    """Pass 2 again with the median known exactly (all values in its bins equal)."""
    h2 = Histogram()
    zeros = 0
    for d in _differences(blocks()):
        zeros += h2.add_distances(d, median, math.inf, -math.inf)[0]
    mad, mad_b = (0.0, 0.0) if 2 * zeros > n_d else h2.median()
    return _flag(blocks, k, *spike_scale(mad, _std(blocks, n_d), mad_b))


def _flag(blocks, k, scale, scale_b):
    """Pass 3: :func:`flag_spikes` on the series' blocks, with the limit's bound."""
    if scale == 0.0:
        return _no_spikes(k)
    index, excess, ambiguous = flag_spikes(blocks(), k * scale, scale, k * scale_b)
    return StreamingOutliers(OutlierReport(index, k, scale, excess), scale_b, ambiguous)

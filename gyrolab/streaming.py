"""Allan deviation and log checks for records larger than memory, computed from blocks.

Everything here takes an iterable of blocks of a record (numpy arrays, e.g.
from :func:`gyrolab.io.iter_imu_chunks`) and needs memory bounded by the block
size, not by the record's length:

- :func:`streaming_allan`: the overlapping (or non-overlapping) Allan
  deviation with the same taus, confidence intervals, edf and noise
  identification as :func:`gyrolab.allan.allan_deviation`, equal to it to
  rounding (1e-9 relative is tested; 1e-14 to 1e-11 is measured).
- :class:`TimingAccumulator` / :func:`streaming_timing`: the time-stamp check
  of :func:`gyrolab.timing.check_timing`, the same verdict
  (:func:`gyrolab.timing.judge_timing`) on statistics gathered block by
  block, exact except for the median interval, which a histogram of exact
  counts bounds to 2^-11 relative.
- :class:`AllanSpool`: a record spooled to a temporary file, read back for
  the passes above and the Allan deviation of a segment of it; what
  :func:`gyrolab.characterize.characterize_path` feeds, one per axis, in one
  pass over a log.
- :func:`streaming_moments`: mean, standard deviation, minimum, maximum.

The temporary file of :func:`streaming_allan` is an unnamed file
(:func:`tempfile.TemporaryFile`, ``O_TMPFILE`` on Linux): the system frees it
when the pass ends, fails, is interrupted or the process is killed.
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import replace

import numpy as np

from ._lazy import lazy_import
from .allan import NOISE_ID_MIN_POINTS, allan_options, allan_result, cluster_sizes
from ._medians import MEDIAN_BITS, Histogram
from ._validate import positive
from .errors import GyrolabError, InputError
from .timing import GAP_FACTOR, RATE_TOLERANCE, judge_timing

_kernels = lazy_import("gyrolab._kernels")  # numba: only computing needs it

__all__ = [
    "BLOCK_SAMPLES",
    "MAX_GAPS",
    "MEDIAN_BITS",
    "AllanSpool",
    "TimingAccumulator",
    "streaming_allan",
    "streaming_moments",
    "streaming_timing",
]

#: Default samples per block of the passes over the temporary file (8 MiB of float64).
BLOCK_SAMPLES = 1 << 20
_F8 = 8  # bytes per float64


class _Store:
    """A float64 array on an unnamed temporary file, read and written by explicit positioned I/O.

    No memory map: the file's pages stay in the page cache, not in this
    process's resident set.
    """

    def __init__(self, directory):
        self._file = tempfile.TemporaryFile(dir=directory, prefix="gyrolab-S-")
        self._fd = self._file.fileno()

    def write(self, start, values):
        view = memoryview(np.ascontiguousarray(values, dtype=np.float64)).cast("B")
        offset = start * _F8
        while view.nbytes:
            done = os.pwrite(self._fd, view, offset)
            view, offset = view[done:], offset + done

    def read(self, start, out):
        """Fill `out` (float64) with the values from index `start` on."""
        view = memoryview(out).cast("B")
        offset = start * _F8
        while view.nbytes:
            done = os.preadv(self._fd, [view], offset)
            if done == 0:
                raise GyrolabError(f"temporary file ended at value {offset // _F8}; was it truncated?")
            view, offset = view[done:], offset + done
        return out

    def close(self):
        self._file.close()


def _as_block(block, start, name):
    y = np.asarray(block, dtype=np.float64)
    if y.ndim != 1:
        raise InputError(f"{name} block at sample {start} has shape {y.shape}; blocks must be 1-D")
    if y.size and not np.isfinite(y).all():
        i = start + int(np.flatnonzero(~np.isfinite(y))[0])
        raise InputError(
            f"{name} sample {i} is {float(y[i - start])}",
            "remove or repair non-finite samples (gyrolab never interpolates silently)",
        )
    return y


def streaming_allan(blocks, dt, taus="octave", *, overlapping=True, per_decade=10, confidence=0.683,
                    block_samples=BLOCK_SAMPLES, tmp_dir=None):
    """Allan deviation of a rate record given in blocks, as :func:`gyrolab.allan.allan_deviation` computes it.

    The same estimator (NIST SP 1065 eq. 11, or the paper's eq. 13 when
    ``overlapping=False``), tau grid (:func:`gyrolab.allan.cluster_sizes`), noise
    identification, edf and chi-square intervals (NIST SP 1065 eq. 45); the
    result equals the in-memory one to rounding (the mean and the sums are
    added in another order: 1e-9 relative is tested on white, flicker and
    random-walk records, and agreement is typically 1e-12).

    Parameters
    ----------
    blocks : iterable of array_like, each shape (k,)
        The rate record in order, in blocks of any sizes (read once). [deg/s]
        (any unit: the deviation comes out in the input's unit)
    dt : float or callable
        Sample period [s], or a function of no arguments returning it, called
        once the blocks are read (e.g. ``lambda: timing.report().dt`` with a
        :class:`TimingAccumulator` fed from the same blocks).
    taus, overlapping, per_decade, confidence
        As :func:`gyrolab.allan.allan_deviation`.
    block_samples : int, default 2**20
        Samples per block of the passes over the temporary file (L below).
    tmp_dir : str or Path, optional
        Folder of the temporary file (default: the system's, ``TMPDIR``); it
        needs ``8 (n + 1)`` bytes of disk.

    Returns
    -------
    AllanResult

    Raises
    ------
    InputError
        Fewer than 2 samples, a non-finite sample (naming its index), a block
        that is not 1-D, no tau fitting the record.
    GyrolabError
        Bad options, as :func:`gyrolab.allan.allan_deviation`.

    Notes
    -----
    Three passes, the last two those of :meth:`AllanSpool.allan`. (1) The
    blocks are written as float64 to an unnamed temporary file
    (:class:`AllanSpool`) and summed (the mean: ``math.fsum`` of the blocks'
    sums). (2) The file is turned in place into the centred cumulative sum
    ``S[i] = sum_{k<i} (y_k - mean)`` (``S[0] = 0``; sample k sits at slot
    k + 1, which S[k + 1] overwrites). (3) S is read in windows
    ``S[i0 : i0 + 3L]``, i0 = 0, L, 2L, ...: for every m <= L/2 the window holds
    S[i], S[i+m], S[i+2m] for the L start indices i of its block, and the
    cluster edges the noise identification needs; for m > L/2 the two far
    windows ``S[i0+m : i0+m+L]`` and ``S[i0+2m : i0+2m+L]`` are read too, and
    the M + 1 edges ``S[jm]`` (M = n // m < n / L) are kept. Each read is an
    explicit positioned read into a reused buffer, so the file's pages stay in
    the page cache and out of this process's resident memory.

    Memory: ``8 * 6 L`` bytes of buffers (a window of 3L values and the far
    reads' 3L) plus the kept edges, ``8 (n / m + 1)`` bytes per m > L/2
    (under ``8 * 2 n / L * n_taus`` in all): 48 MiB for the default
    L = 2^20 and a few kB of edges at n = 10^8, whatever n (plus pass 1's
    float64 copy of one block, and the numba kernels' partial sums, ``8 * L /
    8192`` bytes per tau and call). Disk: ``8 (n + 1)`` bytes, freed at the
    end (also on error, interrupt or kill: the file has no name).
    """
    later = dt if callable(dt) else None
    allan_options(1.0 if later else dt, overlapping, confidence)  # bad options before the blocks are read
    if int(block_samples) < 16:
        raise GyrolabError(f"block_samples must be an integer >= 16, got {block_samples!r}")
    with AllanSpool(tmp_dir) as spool:
        for block in blocks:
            spool.add(block)
        if spool.n < 2:
            raise InputError(f"rate has {spool.n} samples; at least 2 are needed", "give a longer record")
        if later:
            dt = positive(later(), "dt", "s")
        return spool.allan(dt, taus, overlapping=overlapping, per_decade=per_decade, confidence=confidence,
                           block_samples=block_samples)


class AllanSpool:
    """A rate record spooled to an unnamed temporary file, for the passes of a streaming analysis.

    :meth:`add` the blocks in order (one pass over a log can feed one spool
    per axis); then read the samples back (:meth:`blocks`, e.g. for
    :func:`gyrolab.spikes.streaming_outliers` or :func:`streaming_moments`), replace some
    (:meth:`replace`, the ``outliers='exclude'`` policy), and finally compute
    the Allan deviation of the whole record or of a segment of it
    (:meth:`allan`, which turns the file into its cumulative sum: the
    samples are gone after it). :func:`streaming_allan` is ``add`` + ``allan``.

    Sample k sits at slot k + 1 of the file (8 bytes each, float64), slot 0
    holds 0; the file has no name (``O_TMPFILE``), so the system frees it on
    :meth:`close`, on an error, interrupt or kill.

    Parameters
    ----------
    tmp_dir : str or Path, optional
        Folder of the temporary file (default: the system's); it needs
        ``8 (n + 1)`` bytes of disk.
    """

    def __init__(self, tmp_dir=None):
        self._store = _Store(tmp_dir)
        self._store.write(0, np.zeros(1))
        self.n = 0
        self._partial = []  # the blocks' sums, while the samples are those added
        self._consumed = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        """Free the temporary file."""
        self._store.close()

    def add(self, block):
        """Append the next block of samples (1-D, finite). [any unit]"""
        y = _as_block(block, self.n, "rate")
        if y.size:
            self._store.write(self.n + 1, y)
            if self._partial is not None:
                self._partial.append(float(np.sum(y)))
            self.n += y.size

    def _range(self, start, stop):
        stop = self.n if stop is None else int(stop)
        start = int(start)
        if not 0 <= start <= stop <= self.n:
            raise GyrolabError(f"sample range {start}..{stop} is not within the {self.n} samples spooled")
        if self._consumed:
            raise GyrolabError("the spooled samples were turned into their cumulative sum by allan(); spool again")
        return start, stop

    def blocks(self, start=0, stop=None, size=BLOCK_SAMPLES):
        """The samples ``start:stop`` (default all), in new float64 blocks of `size`."""
        start, stop = self._range(start, stop)
        for a in range(start, stop, size):
            yield self._store.read(a + 1, np.empty(min(size, stop - a)))

    def read(self, start, stop):
        """The samples ``start:stop`` as one array (for a few: a spike's neighbours)."""
        start, stop = self._range(start, stop)
        return self._store.read(start + 1, np.empty(stop - start))

    def replace(self, index, values):
        """Overwrite the samples at `index` (sample numbers) with `values`."""
        self._range(0, None)
        index = np.asarray(index, dtype=np.int64)
        values = np.asarray(values, dtype=np.float64)
        if index.size and (index.min() < 0 or index.max() >= self.n):
            raise GyrolabError(f"sample indices must lie in [0, {self.n}), got {index.min()}..{index.max()}")
        for i, v in zip(index.tolist(), values.tolist()):
            self._store.write(i + 1, np.array([v]))
        if index.size:
            self._partial = None

    def allan(self, dt, taus="octave", *, start=0, stop=None, overlapping=True, per_decade=10, confidence=0.683,
              block_samples=BLOCK_SAMPLES):
        """The Allan deviation of the samples ``start:stop`` (default all), as :func:`streaming_allan`'s.

        Consumes the spool: the samples of the file are overwritten by their
        cumulative sum (nothing can be read back afterwards).

        Parameters
        ----------
        dt : float
            Sample period. [s]
        taus, overlapping, per_decade, confidence, block_samples
            As :func:`streaming_allan`.
        start, stop : int
            The segment, in sample numbers (stop exclusive).

        Returns
        -------
        AllanResult
        """
        dt, overlapping, confidence = allan_options(dt, overlapping, confidence)
        L = int(block_samples)
        if L < 16:
            raise GyrolabError(f"block_samples must be an integer >= 16, got {block_samples!r}")
        start, stop = self._range(start, stop)
        n = stop - start
        if n < 2:
            raise InputError(f"rate has {n} samples; at least 2 are needed", "give a longer record")
        if start == 0 and stop == self.n and self._partial is not None:
            mean = math.fsum(self._partial) / n
        else:
            mean = math.fsum(float(np.sum(b)) for b in self.blocks(start, stop, L)) / n
        ms = cluster_sizes(taus, n, dt, per_decade)
        store = _Offset(self._store, start)  # slot `start` holds S[0] = 0: sample start - 1 is not needed
        self._consumed = True
        store.write(0, np.zeros(1))
        _cumsum_in_place(store, n, mean, L)
        sums, rho, d = _sums(store, n, ms, overlapping, L)
        return allan_result(ms, sums, rho, d, n, dt, overlapping, confidence)


class _Offset:
    """A :class:`_Store` seen from slot `base` on (a segment's cumulative sum, in place)."""

    def __init__(self, store, base):
        self._store, self._base = store, base

    def write(self, start, values):
        self._store.write(self._base + start, values)

    def read(self, start, out):
        return self._store.read(self._base + start, out)


def streaming_moments(blocks):
    """Count, mean, standard deviation (ddof 0), minimum and maximum of a series given in blocks.

    The mean is ``math.fsum`` of the blocks' sums / n; the variance sums the
    squares about the first sample (shifted sums: exact to rounding unless
    the spread is far below the distance of the mean from the first value).

    Parameters
    ----------
    blocks : iterable of array_like
        [any unit]

    Returns
    -------
    (int, float, float, float, float)
        n, mean, std, min, max (NaN without samples).
    """
    n, c = 0, None
    s1, s2 = [], []
    lo, hi = math.inf, -math.inf
    for block in blocks:
        x = np.asarray(block, dtype=np.float64)
        if not x.size:
            continue
        if c is None:
            c = float(x[0])
        e = x - c
        s1.append(float(np.sum(e)))
        s2.append(float(np.dot(e, e)))
        lo, hi = min(lo, float(x.min())), max(hi, float(x.max()))
        n += x.size
    if n == 0:
        return 0, math.nan, math.nan, math.nan, math.nan
    m1 = math.fsum(s1) / n
    var = max(math.fsum(s2) / n - m1 * m1, 0.0)
    return n, c + m1, math.sqrt(var), lo, hi


def _cumsum_in_place(store, n, mean, L):
    """Pass 2: slot k + 1 holds y_k; overwrite it with S[k + 1]."""
    y = np.empty(L)
    s = np.empty(L + 1)
    carry = 0.0
    for a in range(0, n, L):
        k = min(L, n - a)
        store.read(a + 1, y[:k])
        _kernels.centred_cumsum(y[:k], mean, s[: k + 1])
        s[1 : k + 1] += carry
        store.write(a + 1, s[1 : k + 1])
        carry = float(s[k])


def _sums(store, n, ms, overlapping, L):
    """Pass 3: the second-difference sums and the noise identification per m, from windows of S."""
    nt = ms.size
    sums = np.zeros(nt)
    big_m = n // ms
    ident = big_m >= max(NOISE_ID_MIN_POINTS, 4)
    m_small = L // 2  # largest m read from the window alone
    small = ms <= m_small
    id_sums = np.zeros((nt, 10))
    edges = [dict() for _ in range(nt)]  # small m: S at the first and last four cluster edges
    edge_pos = [
        (0, m, 2 * m, 3 * m, (M - 3) * m, (M - 2) * m, (M - 1) * m, M * m) if ok else ()
        for m, M, ok in zip(ms.tolist(), big_m.tolist(), ident)
    ]
    decimated = {k: np.empty(int(big_m[k]) + 1) for k in np.flatnonzero(~small)}  # S[jm], j = 0..M
    span = L + 4 * m_small
    window = np.empty(span)
    far = np.empty(3 * L)
    one = np.ones(1, dtype=np.int64)
    small_k = np.flatnonzero(small)
    for i0 in range(0, n + 1, L):
        w = window[: min(span, n + 1 - i0)]
        store.read(i0, w)
        if overlapping:  # every small m in one call, each over the block's start indices i0 <= i < i0 + L
            count = np.clip(n - 2 * ms[small_k] + 1 - i0, 0, L)
            if count.max() > 0:
                sums[small_k] += _kernels.second_difference_sums(w, ms[small_k], True, count)
        for k in range(nt):
            m, M = int(ms[k]), int(big_m[k])
            if not small[k]:
                j_first = -(-i0 // m)
                for j in range(j_first, min(M, (i0 + L - 1) // m) + 1):
                    decimated[k][j] = w[j * m - i0]
                if overlapping:
                    cnt = min(L, n - 2 * m + 1 - i0)
                    if cnt > 0:
                        # [S[i0:], S[i0+m:], S[i0+2m:]] side by side: cluster size cnt on it is m on S
                        far[:cnt] = w[:cnt]
                        store.read(i0 + m, far[cnt : 2 * cnt])
                        store.read(i0 + 2 * m, far[2 * cnt : 3 * cnt])
                        sums[k] += _kernels.second_difference_sums(far[: 3 * cnt], one * cnt, True)[0]
                continue
            m_arr = one * m
            if not overlapping:
                a = -(-i0 // m) * m
                cnt = min(M - 2, (i0 + L - 1) // m) - a // m + 1
                if cnt > 0:
                    sub = w[a - i0 : a - i0 + (cnt + 1) * m + 1]
                    sums[k] += _kernels.second_difference_sums(sub, m_arr, False)[0]
            if ident[k]:
                for p in edge_pos[k]:
                    if i0 <= p < i0 + L:
                        edges[k][p] = float(w[p - i0])
                j0 = max(3, -(-i0 // m) + 3)
                j1 = min(M, -(-(i0 + L) // m) + 3)
                if j1 > j0:
                    base = j0 - 3
                    _kernels.lag1_block_sums(
                        w[base * m - i0 :], m, 3, j1 - base, 0.5 * (M - 1) - base, id_sums[k]
                    )
    rho = np.full(nt, np.nan)
    d = np.full(nt, -1, dtype=np.int64)
    for k in range(nt):
        m, M = int(ms[k]), int(big_m[k])
        if not small[k]:
            sd = decimated[k]
            if not overlapping:
                sums[k] = _kernels.second_difference_sums(sd, one, False)[0]
            if ident[k]:
                r, dd = _kernels.lag1_noise_id(sd, one, NOISE_ID_MIN_POINTS, 2)
                rho[k], d[k] = r[0], dd[0]
        elif ident[k]:
            e = [edges[k][p] for p in edge_pos[k]]
            rho[k], d[k] = _kernels.lag1_finish(*e, m, M, id_sums[k], 2)
    return sums, rho, d


# ---------------------------------------------------------------------------
# Time stamps
# ---------------------------------------------------------------------------

#: Intervals longer than this many times the first block's median are kept one by one (gap candidates). [1]
_CANDIDATE_FACTOR = 1.25
#: Most gap candidates kept (32 bytes each). A log with more gaps is refused.
MAX_GAPS = 1 << 20
#: Intervals per run summarised by its shortest and longest (where a refusal for scatter looks). [1]
_RUN = 4096


class TimingAccumulator:
    """The time-stamp check of :func:`gyrolab.timing.check_timing`, fed block by block.

    :meth:`add` each block of stamps in order, then :meth:`report`, which is
    :func:`gyrolab.timing.judge_timing` (the one verdict, with its messages)
    on the statistics gathered here. They are exact (to rounding) but for the
    median interval: the count of samples, the span, the gaps (intervals
    longer than ``GAP_FACTOR`` times the median), the rate from the gap-free
    segments, the jitter (RMS and largest), the first stamp not later than the
    one before. The median is bounded by a histogram of exact counts to
    ``2^-11`` relative (:data:`MEDIAN_BITS`); an interval within that of the
    gap threshold could be classed otherwise than ``check_timing`` would, and
    the report's last note says how many there are (none in a timer-driven
    log).

    Memory: the histogram's pages in use (32 MiB of address space, a few
    pages resident for stamps), 32 bytes per interval longer than 1.25 times
    the first block's median interval (at most :data:`MAX_GAPS`), a list entry
    per run of blocks of at least 4096 intervals (its shortest and longest
    interval), and a few copies of one block.

    Parameters
    ----------
    expected_rate : float, optional
        The stated sample rate, checked as :func:`gyrolab.timing.check_timing` checks it. [Hz]
    file : str or Path, optional
        The log's path, for messages.
    line_of : callable, optional
        ``line_of(i)`` gives the file line (1-based) of sample `i`, for messages.
    stamps : callable, optional
        ``stamps(start, stop)`` gives the stamps ``start:stop`` again (e.g.
        :meth:`AllanSpool.read` of a spool of them). Only a refusal for
        scattered intervals uses it, to name the first irregular one exactly;
        without it, the refusal names the run of at most ``4096`` + one block
        of samples it lies in.
    tolerance : float
        Relative tolerance on `expected_rate`. [1]
    """

    def __init__(self, expected_rate=None, *, file=None, line_of=None, stamps=None, tolerance=RATE_TOLERANCE):
        self.expected_rate = expected_rate
        self.file = file
        self.line_of = line_of
        self.tolerance = tolerance
        self._reread = stamps
        self.hist = Histogram()
        self.n = 0
        self.first = self.last = None
        self.c = None  # provisional interval (median of the first block's), the centre of the sums
        self.not_later = 0
        self.backwards = 0
        self.first_bad = None
        self._bad_stamps = None  # the first stamp not later than the one before, and that one
        self._non_finite = None  # (index, value) of the first non-finite stamp
        self.cand_index, self.cand_d, self.cand_t, self.cand_after = [], [], [], []
        self._runs = []  # [first interval, count, shortest, longest <= 1.25 c] of runs of blocks, each >= _RUN
        self._edges = {}  # sample -> its stamp, at the ends of the gap-free segments (set by gaps)
        self._median = None
        self._gap_limit, self._regular, self._ambiguous = None, None, 0
        self.n_small = 0  # intervals <= 1.25 c: their count, sums about c, min and max
        self.sum_small = self.sum2_small = 0.0
        self.min_small, self.max_small = math.inf, -math.inf

    def add(self, time):
        """Add the next block of stamps. [s]

        Raises
        ------
        InputError
            A non-finite stamp, as soon as :func:`gyrolab.timing.judge_timing` refuses it.
        """
        t = np.asarray(time, dtype=np.float64)
        if t.ndim != 1:
            raise GyrolabError(f"time blocks must be 1-D, got shape {t.shape}")
        if not t.size:
            return
        self._median = None
        if self._non_finite is None and not np.isfinite(t).all():
            i = int(np.flatnonzero(~np.isfinite(t))[0])
            self._non_finite = (self.n + i, float(t[i]))
        if self._non_finite is not None:  # nothing more is summed: the verdict is a refusal
            self.n += t.size
            if self.n >= 2:
                self.report()
            return
        carried = self.last is not None
        s = np.concatenate([[self.last], t]) if carried else t  # stamps from the one before the first interval
        base = self.n - 1 if carried else self.n  # index of s[0]: interval j is from sample base + j to the next
        if self.first is None:
            self.first = float(t[0])
        self.n += t.size
        self.last = float(t[-1])
        d = s[1:] - s[:-1]
        if not d.size:
            return
        bad = d <= 0
        if bad.any():
            if self.first_bad is None:
                j = int(np.argmax(bad))
                self.first_bad = base + j + 1
                self._bad_stamps = (float(s[j + 1]), float(s[j]))
            self.not_later += int(np.count_nonzero(bad))
            self.backwards += int(np.count_nonzero(d < 0))
        self.hist.add(d)
        if self.c is None:
            self.c = float(np.median(d))
        big = d > _CANDIDATE_FACTOR * self.c
        if big.any():
            idx = np.flatnonzero(big)
            self.cand_index.append(base + idx)
            self.cand_d.append(d[idx])
            self.cand_t.append(s[idx])
            self.cand_after.append(s[idx + 1])
            if sum(a.size for a in self.cand_index) > MAX_GAPS:
                raise InputError(
                    f"more than {MAX_GAPS} intervals are longer than {_CANDIDATE_FACTOR} times the first "
                    f"block's median interval ({self.c:.6g} s)",
                    "so many gaps cannot be listed in a streaming check: the log is too irregular for Allan "
                    "analysis as uniform samples, or its first block is unrepresentative (check a segment "
                    "with read_imu_log)",
                    file=self.file,
                )
        small = d[~big] - self.c
        shortest, longest = float(d.min()), -math.inf
        if small.size:
            self.n_small += small.size
            self.sum_small += float(np.sum(small))
            self.sum2_small += float(np.dot(small, small))
            kept = d[~big]
            longest = float(kept.max())
            self.min_small = min(self.min_small, float(kept.min()))
            self.max_small = max(self.max_small, longest)
        run = self._runs[-1] if self._runs else None
        if run is not None and run[1] < _RUN:
            run[1] += d.size
            run[2], run[3] = min(run[2], shortest), max(run[3], longest)
        else:
            self._runs.append([base, d.size, shortest, longest])

    def report(self):
        """The :class:`gyrolab.timing.TimingReport` of all stamps added: :func:`gyrolab.timing.judge_timing`'s.

        Its notes end with one on the streaming check: the median's bound,
        and how many intervals lie that close to the gap threshold.

        Raises
        ------
        InputError
            As :func:`gyrolab.timing.judge_timing`; and, of this check, a
            median interval far below the first block's (whose intervals
            decided which ones were kept as gap candidates).
        """
        rep = judge_timing(self, self.expected_rate, file=self.file, line_of=self.line_of,
                           tolerance=self.tolerance)
        median, bound = self.median()
        note = (f"streaming check: median interval {median:.9g} s within {bound:.3g} s (histogram of exact "
                f"counts); {self._ambiguous} interval(s) that close to the gap threshold")
        return replace(rep, notes=rep.notes + (note,))

    # What gyrolab.timing.judge_timing asks (see there).

    def non_finite(self):
        return self._non_finite

    def median(self):
        if self._median is None:
            self._median = self.hist.median()
        return self._median

    def not_increasing(self):
        if self.first_bad is None:
            return None
        stamp, before = self._bad_stamps
        return self.first_bad, stamp, before, self.backwards, self.not_later - self.backwards

    def gaps(self, limit):
        median, bound = self.median()
        if GAP_FACTOR * (median - bound) <= _CANDIDATE_FACTOR * self.c:
            raise InputError(
                f"the median interval ({median:.6g} s) is far below the first block's ({self.c:.6g} s)",
                "the first block is unrepresentative for a streaming check; check the log with read_imu_log",
                file=self.file,
            )
        ci = np.concatenate(self.cand_index) if self.cand_index else np.zeros(0, dtype=np.int64)
        cd = np.concatenate(self.cand_d) if self.cand_d else np.zeros(0)
        ct = np.concatenate(self.cand_t) if self.cand_t else np.zeros(0)
        gap = cd > limit
        self._gap_limit, self._regular = limit, cd[~gap]
        self._ambiguous = int(np.count_nonzero(np.abs(cd - limit) <= GAP_FACTOR * bound))
        gi, gap_seconds, gap_time = ci[gap], cd[gap], ct[gap]
        after = np.concatenate(self.cand_after)[gap] if self.cand_after else np.zeros(0)
        self._edges = {0: self.first, self.n - 1: self.last}
        self._edges.update(zip((gi + 1).tolist(), after.tolist()))
        self._edges.update(zip(gi.tolist(), gap_time.tolist()))
        covered = (self.last - self.first) - math.fsum(gap_seconds.tolist())
        return gi, gap_seconds.astype(np.float64), gap_time.astype(np.float64), covered

    def jitter(self, dt, before):
        reg = self._regular
        shift = dt - self.c  # sums about c moved to dt
        ss = self.sum2_small - 2.0 * shift * self.sum_small + self.n_small * shift * shift
        ss += float(np.dot(reg - dt, reg - dt))
        lo = min([self.min_small] + ([float(reg.min())] if reg.size else []))
        hi = max([self.max_small] + ([float(reg.max())] if reg.size else []))
        return max(ss, 0.0), max(hi - dt, dt - lo)

    def first_irregular(self, dt, limit):
        # The candidates are kept one by one: the first irregular one is known exactly.
        ci = np.concatenate(self.cand_index) if self.cand_index else np.zeros(0, dtype=np.int64)
        cd = np.concatenate(self.cand_d) if self.cand_d else np.zeros(0)
        odd = np.flatnonzero((np.abs(cd - dt) > limit) & ~(cd > self._gap_limit))
        exact = int(ci[odd[0]]) + 1 if odd.size else None
        # The other intervals: the first run whose shortest or longest one lies that far from dt.
        for first, count, shortest, longest in self._runs:
            if exact is not None and exact <= first + 1:
                break
            if dt - shortest > limit or longest - dt > limit:
                if self._reread is None:
                    return first + 1, first + count if exact is None else min(exact, first + count)
                d = np.diff(self._reread(first, first + count + 1))
                j = np.flatnonzero((np.abs(d - dt) > limit) & ~(d > self._gap_limit))
                found = first + int(j[0]) + 1 if j.size else first + count
                return (found, found) if exact is None or found < exact else (exact, exact)
        return (exact, exact) if exact is not None else (1, 1)

    def segment_dt(self, start, stop):
        """The sample period of the gap-free segment ``start:stop``, as ``check_timing`` finds it there.

        ``(t[stop - 1] - t[start]) / (stop - start - 1)``, from the stamps kept
        at the ends of the gap-free segments (the same floats, so the same
        result as :func:`gyrolab.timing.check_timing` on the segment's stamps).
        Call :meth:`report` first.

        Parameters
        ----------
        start, stop : int
            A segment between gaps (``start`` 0 or a sample after a gap,
            ``stop`` a sample after a gap or n).

        Returns
        -------
        float
            [s]
        """
        first, last = self._edges.get(int(start)), self._edges.get(int(stop) - 1)
        if first is None or last is None or stop - start < 2:
            raise GyrolabError(f"samples {start}..{stop - 1} are not the ends of a gap-free segment")
        return float(last - first) / (stop - start - 1)


def streaming_timing(blocks, expected_rate=None, *, file=None, line_of=None, tolerance=RATE_TOLERANCE):
    """:class:`TimingAccumulator` over an iterable of stamp blocks: the streaming :func:`gyrolab.timing.check_timing`.

    Parameters
    ----------
    blocks : iterable of array_like
        Time stamps in order, in blocks. [s]
    expected_rate, file, line_of, tolerance
        As :class:`TimingAccumulator`.

    Returns
    -------
    gyrolab.timing.TimingReport
    """
    acc = TimingAccumulator(expected_rate, file=file, line_of=line_of, tolerance=tolerance)
    for block in blocks:
        acc.add(block)
    return acc.report()

"""Allan deviation and log checks for records larger than memory, computed from blocks.

Everything here takes an iterable of blocks of a record (numpy arrays, e.g.
from :func:`gyrolab.io.iter_imu_chunks`) and needs memory bounded by the block
size, not by the record's length:

- :func:`streaming_allan`: the overlapping (or non-overlapping) Allan
  deviation with the same taus, confidence intervals, edf and noise
  identification as :func:`gyrolab.allan.allan_deviation`, equal to it to
  rounding (1e-9 relative is tested; 1e-12 is typical).
- :class:`TimingAccumulator` / :func:`streaming_timing`: the time-stamp check
  of :func:`gyrolab.timing.check_timing`, exact except for its median
  interval, which a histogram of exact counts bounds to 2^-10 relative.
- :class:`OutlierAccumulator` / :func:`streaming_outliers`: the spike rule of
  :func:`gyrolab.timing.find_outliers`, with its median and MAD bounded the
  same way, in two passes over the record.

The temporary file of :func:`streaming_allan` is an unnamed file
(:func:`tempfile.TemporaryFile`, ``O_TMPFILE`` on Linux): the system frees it
when the pass ends, fails, is interrupted or the process is killed.
"""

from __future__ import annotations

import math
import os
import tempfile

import numpy as np

from . import _kernels
from .allan import NOISE_ID_MIN_POINTS, allan_options, allan_result, cluster_sizes
from .errors import GyrolabError, InputError

__all__ = ["streaming_allan", "BLOCK_SAMPLES"]

#: Default samples per block of the passes over the temporary file (8 MiB of float64).
BLOCK_SAMPLES = 1 << 21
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
    dt : float
        Sample period. [s]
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
    Three passes. (1) The blocks are written as float64 to an unnamed
    temporary file and summed (the mean: ``math.fsum`` of the blocks' sums).
    (2) The file is turned in place into the centred cumulative sum
    ``S[i] = sum_{k<i} (y_k - mean)`` (``S[0] = 0``; sample k sits at slot
    k + 1, which S[k + 1] overwrites). (3) S is read in windows
    ``S[i0 : i0 + 5L]``, i0 = 0, L, 2L, ...: for every m <= L the window holds
    S[i], S[i+m], S[i+2m] for the L start indices i of its block, and the
    cluster edges the noise identification needs; for m > L the two far
    windows ``S[i0+m : i0+m+L]`` and ``S[i0+2m : i0+2m+L]`` are read too, and
    the M + 1 edges ``S[jm]`` (M = n // m < n / L) are kept. Each read is an
    explicit positioned read into a reused buffer, so the file's pages stay in
    the page cache and out of this process's resident memory.

    Memory: about ``8 * (8 L + 2 n / L * n_taus_over_L)`` bytes besides the
    caller's block, i.e. 64 MiB for the default L = 2^20 whatever n (plus
    pass 1's copy of one block as float64, and the numba kernels' partial sums,
    ``8 * L / 8192`` bytes per call). Disk: ``8 (n + 1)`` bytes, freed at the
    end (also on error, interrupt or kill: the file has no name).
    """
    dt, overlapping, confidence = allan_options(dt, overlapping, confidence)
    L = int(block_samples)
    if L < 16:
        raise GyrolabError(f"block_samples must be an integer >= 16, got {block_samples!r}")
    store = _Store(tmp_dir)
    try:
        n, mean = _spool(blocks, store)
        ms = cluster_sizes(taus, n, dt, per_decade)
        _cumsum_in_place(store, n, mean, L)
        sums, rho, d = _sums(store, n, ms, overlapping, L)
    finally:
        store.close()
    return allan_result(ms, sums, rho, d, n, dt, overlapping, confidence)


def _spool(blocks, store):
    """Pass 1: write the samples at slots 1..n and return n and their mean."""
    n = 0
    partial = []
    store.write(0, np.zeros(1))
    for block in blocks:
        y = _as_block(block, n, "rate")
        if not y.size:
            continue
        store.write(n + 1, y)
        partial.append(float(np.sum(y)))
        n += y.size
    if n < 2:
        raise InputError(f"rate has {n} samples; at least 2 are needed", "give a longer record")
    return n, math.fsum(partial) / n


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

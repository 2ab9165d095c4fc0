"""The noise identification's compiled sums (gyrolab._kernels): against numpy's sums of the same series, and the
same bits whatever the threads, the other cluster sizes of the call or the writability of S."""

from __future__ import annotations

import numpy as np
import pytest

from gyrolab import _kernels


def _cumsum(y):
    S = np.empty(y.size + 1)
    _kernels.centred_cumsum(y, float(np.mean(y)), S)
    return S


def _reference_sums(S, m, j0, j1, tbar):
    """The 10 sums of lag1_block_sums written out with numpy, term by term, over the means j0 <= j < j1."""
    edges = S[(j0 - 3) * m : j1 * m + 1 : m]  # S at the cluster edges (j0 - 3) m .. j1 m
    e_all = np.diff(edges) / m  # e_{j0-3} .. e_{j1-1}
    w_all = np.diff(e_all)  # w_{j0-2} ..
    v_all = np.diff(w_all)  # v_{j0-1} ..
    e, e_prev = e_all[3:], e_all[2:-1]
    w, w_prev = w_all[2:], w_all[1:-1]
    v, v_prev = v_all[1:], v_all[:-1]
    t = np.arange(j0, j1) - tbar
    terms = [e, t * e, e * e, e_prev * e, w, w * w, w_prev * w, v, v * v, v_prev * v]
    return np.array([x.sum() for x in terms]), np.array([np.abs(x).sum() for x in terms])


@pytest.mark.parametrize("m", [1, 2, 3, 7, 64, 5000])
def test_block_sums_match_numpy(m):
    # white noise plus a random walk plus a drift, so that no sum is near zero by symmetry alone
    rng = np.random.default_rng(4)
    n = 40 * m + 5000 * (m < 100)
    y = rng.standard_normal(n) + 0.05 * np.cumsum(rng.standard_normal(n)) + 1e-3 * np.arange(n)
    S = _cumsum(y)
    M = n // m
    for j0, j1 in ((3, M), (3, 4), (5, M - 2), (3 + M // 3, M)):  # whole, one mean, inner, a later window
        out = np.zeros(10)
        _kernels.lag1_block_sums(S, m, j0, j1, 0.5 * (M - 1), out)
        ref, size = _reference_sums(S, m, j0, j1, 0.5 * (M - 1))
        # rounding only: the kernel telescopes sum e, sum w and sum v (an end minus a start) and adds the
        # others in another order, numpy pairwise; either way the error is a few ulps of the sum of |terms|
        # per term at most (<= 5000 terms here: 1e-12 of it); a wrong term or index is O(1) of it
        assert np.all(np.abs(out - ref) <= 1e-12 * (size + np.abs(S).max() / m)), (j0, j1, out - ref)


def test_a_window_of_s_gives_the_sums_of_the_whole():
    # gyrolab.streaming passes a window of S with indices relative to its start and tbar shifted
    rng = np.random.default_rng(5)
    n, m = 30_000, 3
    S = _cumsum(rng.standard_normal(n) + 0.01 * np.cumsum(rng.standard_normal(n)))
    M = n // m
    whole, part = np.zeros(10), np.zeros(10)
    j0, j1 = 2000, 7000
    _kernels.lag1_block_sums(S, m, j0, j1, 0.5 * (M - 1), whole)
    base = j0 - 3
    window = S[base * m : j1 * m + 1].copy()
    _kernels.lag1_block_sums(window, m, 3, j1 - base, 0.5 * (M - 1) - base, part)
    # the same terms: equal up to the rounding of t = j - tbar (exact here: integers and halves) and of the
    # reassociated sums over the same runs of means, which start at the same mean: the same bits
    assert np.array_equal(whole, part)


def test_noise_id_same_bits_whatever_the_threads_the_other_m_and_writability(monkeypatch):
    rng = np.random.default_rng(6)
    n = (1 << 18) + 777  # several spans of S, not a whole number of them
    y = rng.standard_normal(n) + 1e-3 * np.cumsum(rng.standard_normal(n)) + 1e-7 * np.cumsum(np.cumsum(
        rng.standard_normal(n)))
    S = _cumsum(y)
    ms = np.unique(np.round(np.logspace(0, np.log10(n / 40), 45)).astype(np.int64))
    assert ms.max() > _kernels.ID_SPAN_MAX_M  # both kinds of work items
    monkeypatch.setattr(_kernels, "choose_threads", lambda n_samples: 1)
    serial = _kernels.lag1_noise_id(S, ms, 30, 2)
    assert np.sum(serial[1] == 2) > 0 and np.sum(serial[1] == 0) > 0  # the d = 2 pass ran too
    monkeypatch.setattr(_kernels, "choose_threads", lambda n_samples: 2)
    parallel = _kernels.lag1_noise_id(S, ms, 30, 2)
    assert np.array_equal(serial[0], parallel[0], equal_nan=True) and np.array_equal(serial[1], parallel[1])
    # each m on its own, and every other m, give that m's bits
    alone = [_kernels.lag1_noise_id(S, ms[k : k + 1], 30, 2) for k in range(0, ms.size, 7)]
    assert np.array_equal(np.concatenate([a[0] for a in alone]), serial[0][::7], equal_nan=True)
    odd = _kernels.lag1_noise_id(S, ms[1::2], 30, 2)
    assert np.array_equal(odd[0], serial[0][1::2], equal_nan=True)
    S.flags.writeable = False  # a read-only S compiles and gives the same bits
    monkeypatch.setattr(_kernels, "choose_threads", lambda n_samples: 1)
    frozen = _kernels.lag1_noise_id(S, ms, 30, 2)
    assert np.array_equal(frozen[0], serial[0], equal_nan=True) and np.array_equal(frozen[1], serial[1])

"""gyrolab.allan.greenhall_edf against allantools.edf_greenhall, and the chi-square bounds against scipy.stats.

The two implement the same algorithm (Greenhall & Riley 2004, unmodified variances) independently;
every case of it is reached here: the exact basic sum with F = m and with F = inf (case 2.1a/b),
the Table 2/3 asymptotes (2.2, 3.2), the J_max re-scaled sums (2.3, 3.3) and alpha = 2's closed
form (4.2), for d = 1 and 2, overlapping and not, small and large m and N.
"""

from __future__ import annotations

import itertools

import allantools
import numpy as np
import pytest
from scipy.stats import chi2

from gyrolab import GyrolabError
from gyrolab.allan import greenhall_edf
from gyrolab.allan.edf import chi2_bounds

ALPHAS = (-2, -1, 0, 1, 2)
MS = (1, 2, 3, 7, 16, 33, 34, 50, 51, 100, 333, 1000, 4096)
NS = (40, 101, 1000, 5001, 100_001, 1_080_001)


def _cases():
    for alpha, d, overlapping, m, n in itertools.product(ALPHAS, (1, 2), (True, False), MS, NS):
        if alpha + 2 * d <= 1 or n <= (d + 1) * m + 1:  # outside the algorithm, or no difference at all
            continue
        yield alpha, d, overlapping, m, n


def test_matches_allantools_in_every_case():
    checked = 0
    for alpha, d, overlapping, m, n in _cases():
        ours = greenhall_edf(alpha, m, n, d=d, overlapping=overlapping)
        try:
            ref = allantools.edf_greenhall(alpha=alpha, d=d, m=m, N=n, overlapping=overlapping, modified=False)
        except NotImplementedError:  # alpha = 2 with too few clusters: no case in either
            assert ours is None and alpha == 2, (alpha, d, overlapping, m, n)
            continue
        # the same formulas on the same doubles; numpy sums the basic sum pairwise where allantools
        # adds term by term, which moves the result by a few ulp at most
        assert ours == pytest.approx(ref, rel=1e-12), (alpha, d, overlapping, m, n)
        checked += 1
    assert checked > 800  # the grid really exercised the algorithm, not only its refusals


def test_white_rate_noise_edf_is_near_the_nist_approximation():
    # NIST SP 1065 Table 5 (white FM, overlapping ADEV): edf ~ [3(N-1)/(2m) - 2(N-2)/N] 4m^2/(4m^2+5)
    # (an empirical fit, close to Greenhall's values once m is a few tens; at m ~ 10 it is ~8 % off)
    n = 100_001
    for m in (100, 1000):
        approx = (3 * (n - 1) / (2 * m) - 2 * (n - 2) / n) * 4 * m**2 / (4 * m**2 + 5)
        assert greenhall_edf(0, m, n) == pytest.approx(approx, rel=0.01), m  # an approximation: 1 %


def test_out_of_range_is_refused():
    with pytest.raises(GyrolabError, match="alpha \\+ 2 d > 1"):
        greenhall_edf(-1, 4, 1000, d=1)
    with pytest.raises(GyrolabError, match="m must be a whole number >= 1"):
        greenhall_edf(0, 0, 1000)


def test_chi2_bounds_match_scipy_stats():
    dev = np.array([1.0, 2.0, 0.5, 3.0])
    edf = np.array([1.0, 2.7, 40.0, 5e4])
    for confidence in (0.683, 0.95):
        lo, hi = chi2_bounds(dev, edf, confidence)
        tail = 0.5 * (1 - confidence)
        # NIST SP 1065 eq. 45 with scipy.stats' chi-square quantiles
        np.testing.assert_allclose(lo, dev * np.sqrt(edf / chi2.isf(tail, edf)), rtol=1e-10)
        np.testing.assert_allclose(hi, dev * np.sqrt(edf / chi2.ppf(tail, edf)), rtol=1e-10)

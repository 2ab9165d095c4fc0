"""Compile gyrolab's numba kernels once into their on-disk cache (run by `make venv`).

Without this the first call in every new process would pay the compilation
(about a second per kernel); numba's cache (its ``*.nbi`` and ``*.nbc``
files in the package's ``__pycache__`` folder, beside the sources) makes later processes load the machine code.
numba compiles one version per argument type, and a read-only array is a type
of its own: the logs gyrolab reads hand out read-only arrays, so every kernel is
run here on a writable and on a read-only record. (Without the read-only pass
the first `make report` compiled ``centred_cumsum`` and the Kalman update
inside a notebook.)
"""

from __future__ import annotations

import numpy as np

from . import _gmm_kernels, _jit, _kernels, _lines_kernels, _medians, allan, kalman, simulate, spikes


def main():
    rng = np.random.default_rng(0)
    writable = rng.standard_normal(max(4096, _jit.COMPILE_FROM))  # long enough for gyrolab._jit to compile
    read_only = writable.copy()
    read_only.flags.writeable = False
    for y in (writable, read_only):
        allan.allan_deviation(y, 0.01, taus="octave")
        allan.allan_deviation(y, 0.01, taus="octave", overlapping=False)
        kalman.kalman_filter(y, 1e-9, 1.0)
        kalman.rts_smoother(y, 1e-9, 1.0)
        allan.fit_noise_terms(allan.allan_deviation(y, 0.01), method="gmm")  # gyrolab._gmm_kernels, ._minimize
        simulate.first_order_lowpass(y, 0.01, 0.02)  # simulate's first-order recursion
        spikes.find_outliers(y)  # the spike rule's kernels in gyrolab._medians: selection, moving median
        spikes.streaming_outliers(lambda: (y,))  # and the histogram's count
        _medians.Histogram().add(y)
    long = rng.standard_normal(1 << 18)  # long enough to select among sampled differences, and to count them
    spikes.find_outliers(long)
    spikes.streaming_outliers(lambda: (long,))
    _kernels.warm_twins()
    _gmm_kernels.warm_twins()  # the GMM covariance's parallel and serial twins
    _lines_kernels.warm()  # the Welch spectrum's and its floor's kernels (used from 64 segments up)
    print("gyrolab: numba kernels compiled and cached")


if __name__ == "__main__":
    main()

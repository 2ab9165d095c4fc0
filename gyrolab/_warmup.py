"""Compile gyrolab's numba kernels once into their on-disk cache (run by `make venv`).

Without this the first call in every new process would pay the compilation
(about a second); numba's cache makes later processes load the machine code.
"""

from __future__ import annotations

import numpy as np

from . import allan, kalman


def main():
    rng = np.random.default_rng(0)
    y = rng.standard_normal(4096)
    allan.allan_deviation(y, 0.01, taus="octave")
    allan.allan_deviation(y, 0.01, taus="octave", overlapping=False)
    kalman.rts_smoother(y, 1e-9, 1.0)
    allan.fit_noise_terms(allan.allan_deviation(y, 0.01), method="gmm")  # gyrolab._gmm_kernels
    print("gyrolab: numba kernels compiled and cached")


if __name__ == "__main__":
    main()

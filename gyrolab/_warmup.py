"""Compile gyrolab's numba kernels once into their on-disk cache (run by `make venv`)."""

from __future__ import annotations

import numpy as np


def main():
    from . import allan

    rng = np.random.default_rng(0)
    allan.allan_deviation(rng.standard_normal(4096), 0.01, taus="octave")
    print("gyrolab: numba kernels compiled and cached")


if __name__ == "__main__":
    main()

"""gyrolab: characterise and de-noise MEMS gyroscopes.

Reproduces *Compensation of MEMS gyroscope error based on Kalman filter* (an
MPU-3050's drift model, zero-offset separation, a scalar Kalman filter, Allan
variance and a least-squares fit of its noise terms) and extends it to any gyro
log. The modules:

- :mod:`gyrolab.model`: datasheet constants, counts <-> deg/s, the drift model (eqs. 1-6);
- :mod:`gyrolab.kalman`: the scalar Kalman filter and RTS smoother (eqs. 7-12);
- :mod:`gyrolab.allan`: Allan deviation with confidence intervals and the noise-term fit (eqs. 13-14);
- :mod:`gyrolab.simulate`: seeded MPU-3050 logs from physical noise parameters.

Glossary (IEEE Std 952-1997 symbols): ``quantization`` Q, ``angle_random_walk`` N,
``bias_instability`` B, ``rate_random_walk`` K, ``rate_ramp`` R.

The most used names are importable from the top level, e.g. ``gyrolab.allan_deviation``;
submodules load on first use so that ``import gyrolab`` stays quick.
"""

from __future__ import annotations

import importlib

from .errors import GyrolabError, InputError

__version__ = "0.1.0"

_LAZY = {
    "model": None,
    "kalman": None,
    "allan": None,
    "simulate": None,
    "plotting": None,
    "io": None,
    "evaluate": None,
    "explore": None,
    "experiments": None,
    "paper": None,
    "report": None,
    "MPU3050": "model",
    "GyroSpec": "model",
    "counts_to_rate": "model",
    "rate_to_counts": "model",
    "drift_error": "model",
    "apply_drift": "model",
    "compensate": "model",
    "split_zero_offset": "model",
    "kalman_filter": "kalman",
    "rts_smoother": "kalman",
    "noise_to_qr": "kalman",
    "steady_state": "kalman",
    "equivalent_lowpass": "kalman",
    "allan_deviation": "allan",
    "fit_noise_terms": "allan",
    "read_off_terms": "allan",
    "log_taus": "allan",
    "convert_term": "units",
    "units": None,
    "AllanResult": "allan",
    "NoiseFit": "allan",
    "GyrolabWarning": "allan",
    "GyroNoise": "simulate",
    "simulate_noise": "simulate",
    "simulate_log": "simulate",
    "ImuLog": "io",
    "read_imu_log": "io",
    "Explorer": "explore",
}

__all__ = ["GyrolabError", "InputError", "__version__", *_LAZY]


def __getattr__(name):
    if name not in _LAZY:
        raise AttributeError(f"module 'gyrolab' has no attribute {name!r}")
    module = _LAZY[name]
    if module is None:
        value = importlib.import_module(f".{name}", __name__)
    else:
        value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)

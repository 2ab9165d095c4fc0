"""gyrolab: characterise and de-noise MEMS gyroscopes.

Reproduces *Compensation of MEMS gyroscope error based on Kalman filter* (an
MPU-3050's drift model, zero-offset separation, a scalar Kalman filter, Allan
variance and a least-squares fit of its noise terms) and extends it to any gyro
log. The modules:

- :mod:`gyrolab.model`: datasheet constants, counts <-> deg/s, the drift model (eqs. 1-6);
- :mod:`gyrolab.kalman`: the scalar Kalman filter and RTS smoother (eqs. 7-12);
- :mod:`gyrolab.allan`: Allan deviation with confidence intervals and the noise-term fit (eqs. 13-14);
- :mod:`gyrolab.simulate`: seeded MPU-3050 logs from physical noise parameters;
- :mod:`gyrolab.units`: the unit systems and names of the noise terms;
- :mod:`gyrolab.tuning`: noise terms -> the filter's Q, R and T_c, and the Allan minimum;
- :mod:`gyrolab.characterize`: a log's noise characterised (the library of ``gyrolab characterize``).

Glossary (IEEE Std 952-1997 symbols): ``quantization`` Q, ``angle_random_walk`` N,
``bias_instability`` B, ``rate_random_walk`` K, ``rate_ramp`` R; for an
accelerometer ``velocity_random_walk`` N, ``acceleration_random_walk`` K
(:data:`gyrolab.units.ACCEL_NAMES`).

Units convention: an attribute or argument named after a term holds it in
**base units**, those of the record it describes (for a rate in deg/s: N
[deg/sqrt(s)], B [deg/s], K [deg/s/sqrt(s)]; for an accelerometer in m/s^2,
SI: N [m/s^2/sqrt(Hz)], B [m/s^2], K [m/s^3/sqrt(Hz)]). So
``GyroNoise.angle_random_walk`` and ``NoiseFit.angle_random_walk`` are the
same kind of number. Datasheet units (N [deg/sqrt(h)], B [deg/h], K
[deg/h/sqrt(h)]) appear only where a name says so:
``GyroNoise.from_datasheet``, ``convert_term(..., "datasheet")``,
``NoiseTerm.in_units("datasheet")``, the report's tables and the command line.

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
    "units": None,
    "tuning": None,
    "characterize": None,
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
    "steady_state": "kalman",
    "equivalent_lowpass": "kalman",
    "noise_to_qr": "tuning",
    "qr_from_fit": "tuning",
    "allan_minimum": "tuning",
    "allan_deviation": "allan",
    "fit_noise_terms": "allan",
    "read_off_terms": "allan",
    "log_taus": "allan",
    "convert_term": "units",
    "AllanResult": "allan",
    "NoiseFit": "allan",
    "GyrolabWarning": "allan",
    "GyroNoise": "simulate",
    "AccelNoise": "simulate",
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

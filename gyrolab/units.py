"""Units of the noise terms: the one table every part of gyrolab converts with.

A term fitted on a rate record in deg/s has "base" units derived from it
(N [deg/sqrt(s)] = [(deg/s)/sqrt(Hz)], B [deg/s], K [deg/s/sqrt(s)], ...);
datasheets quote N [deg/sqrt(h)], B [deg/h], K [deg/h/sqrt(h)]; SI uses rad.
"""

from __future__ import annotations

import math

from ._validate import choice

__all__ = ["STANDARD_GRAVITY", "UNITS", "SYMBOLS", "NAMES", "convert_term"]

#: Standard gravity g0 (CGPM 1901; ISO 80000-3): turns accelerations in g into m/s^2. [m/s^2]
STANDARD_GRAVITY = 9.80665

#: IEEE Std 952 symbol -> API name (the glossary of gyrolab/__init__.py).
NAMES = {
    "Q": "quantization",
    "N": "angle_random_walk",
    "B": "bias_instability",
    "K": "rate_random_walk",
    "R": "rate_ramp",
}
#: API name -> symbol.
SYMBOLS = {name: symbol for symbol, name in NAMES.items()}

_DEG = math.pi / 180.0

#: Units of the noise terms for a rate in deg/s: the base unit, then
#: (unit, factor) for the datasheet and SI systems; value_in_system = factor * base value.
UNITS = {
    "Q": {"base": "deg", "datasheet": ("arcsec", 3600.0), "si": ("rad", _DEG)},
    "N": {"base": "deg/sqrt(s)", "datasheet": ("deg/sqrt(h)", 60.0), "si": ("rad/s/sqrt(Hz)", _DEG)},
    "B": {"base": "deg/s", "datasheet": ("deg/h", 3600.0), "si": ("rad/s", _DEG)},
    "K": {"base": "deg/s/sqrt(s)", "datasheet": ("deg/h/sqrt(h)", 3600.0**1.5), "si": ("rad/s^1.5", _DEG)},
    "R": {"base": "deg/s^2", "datasheet": ("deg/h^2", 3600.0**2), "si": ("rad/s^2", _DEG)},
}
_SYSTEMS = ("base", "datasheet", "si")
_RATE_UNITS = ("deg/s", "rad/s")


def convert_term(symbol, value, system="datasheet", rate_unit="deg/s"):
    """Express a noise term given in base units in another unit system.

    Parameters
    ----------
    symbol : {"Q", "N", "B", "K", "R"}
        The term (IEEE Std 952 symbols).
    value : float
        Its value in base units: those of the rate record, e.g. N [deg/sqrt(s)]
        for a rate in deg/s (see :data:`UNITS`).
    system : {"base", "datasheet", "si"}, default "datasheet"
        Target system: datasheet units (Q [arcsec], N [deg/sqrt(h)], B [deg/h],
        K [deg/h/sqrt(h)], R [deg/h^2]) or SI (rad, rad/s/sqrt(Hz), rad/s,
        rad/s^1.5, rad/s^2).
    rate_unit : {"deg/s", "rad/s"}, default "deg/s"
        Unit of the rate record the term was fitted on.

    Returns
    -------
    (float, str)
        The value and its unit.

    Examples
    --------
    >>> convert_term("N", 0.01)  # 0.01 deg/s/sqrt(Hz)
    (0.6, 'deg/sqrt(h)')
    """
    choice(symbol, tuple(UNITS), "noise term symbol")
    choice(system, _SYSTEMS, "unit system")
    choice(rate_unit, _RATE_UNITS, "rate_unit")
    factor, unit = _factor(symbol, system, rate_unit)
    return factor * float(value), unit


def _factor(symbol, system, rate_unit):
    row = UNITS[symbol]
    to_deg = 1.0 if rate_unit == "deg/s" else 1.0 / _DEG
    if system == "base":
        unit = row["base"] if rate_unit == "deg/s" else row["base"].replace("deg", "rad")
        return 1.0, unit
    unit, factor = row[system]
    return factor * to_deg, unit

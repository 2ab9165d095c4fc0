"""Units and names of the noise terms: the one table every part of gyrolab converts with.

Convention (the glossary of :mod:`gyrolab`): an attribute or argument named
after a noise term (``angle_random_walk``, ``bias_instability``, ...) holds
the term in **base units**, those derived from the record it describes: for a
gyro rate in deg/s, N [deg/sqrt(s)] = [(deg/s)/sqrt(Hz)], B [deg/s], K
[deg/s/sqrt(s)], ...; for an accelerometer in m/s^2 the SI units N
[m/s^2/sqrt(Hz)], B [m/s^2], K [m/s^3/sqrt(Hz)]. Datasheet units (N
[deg/sqrt(h)], B [deg/h], K [deg/h/sqrt(h)]) and SI (rad) appear only where a
name says so: :func:`convert_term` with ``system="datasheet"``,
``GyroNoise.from_datasheet``, the report's and the command line's tables.
"""

from __future__ import annotations

import math

from ._validate import choice
from .errors import GyrolabError

__all__ = [
    "ACCEL_NAMES",
    "ACCEL_RATE_UNIT",
    "ACCEL_UNITS",
    "DEFAULT_TERMS",
    "FLICKER_FLOOR",
    "LINE_KINDS",
    "NAMES",
    "RATE_UNITS",
    "STANDARD_GRAVITY",
    "SYMBOLS",
    "SYSTEMS",
    "UNITS",
    "convert_term",
    "term_factor",
]

#: Standard gravity g0 (CGPM 1901; ISO 80000-3): turns accelerations in g into m/s^2. [m/s^2]
STANDARD_GRAVITY = 9.80665

#: IEEE Std 952 symbol -> API name of a gyro's term (the glossary of gyrolab/__init__.py).
NAMES = {
    "Q": "quantization",
    "N": "angle_random_walk",
    "B": "bias_instability",
    "K": "rate_random_walk",
    "R": "rate_ramp",
}
#: Noise terms fitted by default (by ``gyrolab characterize``; the fits are
#: non-negative, so a term the data do not show comes out 0, with an upper
#: limit from method "gmm"). The rate ramp
#: R is left out: in a static log an upturn at long tau is what the rate random
#: walk K describes (and what Kalibr needs), and R competes with K for it.
DEFAULT_TERMS = ("Q", "N", "B", "K")
#: API name -> symbol.
SYMBOLS = {name: symbol for symbol, name in NAMES.items()}
#: The noise-component kinds of a spectral line (gyrolab.noise_models): a sinusoid and a stochastic
#: oscillator; their coefficient is the line's variance, their rms a rate in the record's own unit.
LINE_KINDS = ("SIN", "OSC")
#: IEEE Std 952 symbol -> name of an accelerometer's term (IEEE Std 1293 wording:
#: the white noise of a specific force integrates to a velocity random walk).
ACCEL_NAMES = {
    "Q": "quantization",
    "N": "velocity_random_walk",
    "B": "bias_instability",
    "K": "acceleration_random_walk",
    "R": "acceleration_ramp",
}

#: sqrt(2 ln 2 / pi) = 0.6643: the flat floor of the Allan deviation of flicker
#: rate noise of coefficient B, sigma = 0.664 B (IEEE Std 952-1997, C.1.3).
FLICKER_FLOOR = math.sqrt(2.0 * math.log(2.0) / math.pi)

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
#: Units of an accelerometer's terms, from a record in m/s^2: base and SI are the same.
ACCEL_UNITS = {
    "Q": "m/s",
    "N": "m/s^2/sqrt(Hz)",
    "B": "m/s^2",
    "K": "m/s^3/sqrt(Hz)",
    "R": "m/s^3",
}
#: The unit systems of :func:`convert_term`.
SYSTEMS = ("base", "datasheet", "si")
#: Gyro rate units a noise-term fit accepts.
RATE_UNITS = ("deg/s", "rad/s")
#: The accelerometer's unit, the one :func:`convert_term` also accepts.
ACCEL_RATE_UNIT = "m/s^2"


def convert_term(symbol, value, system="datasheet", rate_unit="deg/s"):
    """Express a noise term given in base units in another unit system.

    Parameters
    ----------
    symbol : {"Q", "N", "B", "K", "R"}
        The term (IEEE Std 952 symbols).
    value : float
        Its value in base units: those of the rate record, e.g. N [deg/sqrt(s)]
        for a rate in deg/s (see :data:`UNITS`), N [m/s^2/sqrt(Hz)] for an
        accelerometer in m/s^2 (see :data:`ACCEL_UNITS`).
    system : {"base", "datasheet", "si"}, default "datasheet"
        Target system: datasheet units (Q [arcsec], N [deg/sqrt(h)], B [deg/h],
        K [deg/h/sqrt(h)], R [deg/h^2]) or SI (rad, rad/s/sqrt(Hz), rad/s,
        rad/s^1.5, rad/s^2). An accelerometer's terms have "base" = "si" and no
        datasheet system.
    rate_unit : {"deg/s", "rad/s", "m/s^2"}, default "deg/s"
        Unit of the record the term was fitted on.

    Returns
    -------
    (float, str)
        The value and its unit.

    Examples
    --------
    >>> convert_term("N", 0.01)  # 0.01 deg/s/sqrt(Hz)
    (0.6, 'deg/sqrt(h)')
    """
    factor, unit = term_factor(symbol, system, rate_unit)
    return factor * float(value), unit


def term_factor(symbol, system="datasheet", rate_unit="deg/s"):
    """The factor and unit that take a term from base units to `system`.

    ``value_in_system = factor * value_in_base_units`` (see :func:`convert_term`,
    whose arguments these are).

    Returns
    -------
    (float, str)
        The factor [1] and the unit in `system`.
    """
    choice(symbol, tuple(UNITS), "noise term symbol")
    choice(system, SYSTEMS, "unit system")
    choice(rate_unit, (*RATE_UNITS, ACCEL_RATE_UNIT), "rate_unit")
    if rate_unit == ACCEL_RATE_UNIT:
        if system == "datasheet":
            raise GyrolabError(
                "an accelerometer's noise terms have no datasheet unit system in gyrolab; "
                "ask for system 'si' (or 'base', the same)"
            )
        return 1.0, ACCEL_UNITS[symbol]
    row = UNITS[symbol]
    to_deg = 1.0 if rate_unit == "deg/s" else 1.0 / _DEG
    if system == "base":
        unit = row["base"] if rate_unit == "deg/s" else row["base"].replace("deg", "rad")
        return 1.0, unit
    unit, factor = row[system]
    return factor * to_deg, unit

"""What differs between a gyro and an accelerometer, as data: one :class:`SensorKind` per sensor
(:data:`GYRO`, :data:`ACCEL`): names, units, which values go to Kalibr, whether the filter is tuned."""

from __future__ import annotations

from dataclasses import dataclass

from .. import components
from ..units import ACCEL_NAMES, ACCEL_RATE_UNIT, NAMES, convert_term




@dataclass(frozen=True)
class SensorKind:
    """What :func:`characterize` needs to know about one kind of sensor.

    Attributes
    ----------
    key : str
        Short name: the ``sensor`` column of allan.csv, the first half of the
        keys of :attr:`Characterization.axes`.
    section : str
        Its section in characterization.json.
    rate_unit : str
        Unit of its samples, and of its Allan deviation.
    names : dict of str to str
        IEEE Std 952 symbol -> the term's name in the JSON.
    system : str
        Unit system of the values reported (JSON ``value``, the table, the
        plot's labels), see :func:`gyrolab.units.convert_term`.
    systems : tuple of str
        Unit systems each term is also written in, in the JSON.
    kalibr_keys : (str, str)
        Kalibr's keys for its noise density N and random walk K.
    labels : dict of str to str
        Symbol -> short label of the terminal table's columns.
    axis_prefix : str
        Prefix of an axis name in the table (``gx``).
    required : bool
        At least one axis must be live (True: every axis constant is an
        error); dead (constant) axes are reported and skipped either way.
    tunes_filter : bool
        Whether the paper's Kalman filter (a rate in deg/s) is tuned from its terms.
    """

    key: str
    section: str
    rate_unit: str
    names: dict
    system: str
    systems: tuple
    kalibr_keys: tuple
    labels: dict
    axis_prefix: str
    required: bool
    tunes_filter: bool

    def term_unit(self, symbol):
        """The unit a term of this sensor is reported in (its :attr:`system`)."""
        return convert_term(symbol, 0.0, self.system, self.rate_unit)[1]

    def in_system(self, symbol, value, system=None):
        """`value` (base units, None passes) in `system` (default :attr:`system`): (value, unit)."""
        system = system or self.system
        converted, unit = convert_term(symbol, 0.0 if value is None else value, system, self.rate_unit)
        return (None if value is None else converted), unit

    def component_labels(self, fit):
        """Each component of a fit of this sensor and its label in :attr:`system` (:func:`gyrolab.components.label`).

        Returns
        -------
        dict of str -> (gyrolab.gmm.Component, str)
            Keyed as :meth:`gyrolab.allan.NoiseFit.components` ("N", "GM1", "LP", ...).
        """
        return {key: (comp, components.label(key, comp, self.system, self.rate_unit))
                for key, (comp, _) in fit.components(fit.tau).items()}


#: A gyro: rate in deg/s, terms reported in datasheet units (and SI and base), tunes the filter.
GYRO = SensorKind(
    key="gyro",
    section="gyro",
    rate_unit="deg/s",
    names=NAMES,
    system="datasheet",
    systems=("datasheet", "si", "base"),
    kalibr_keys=("gyroscope_noise_density", "gyroscope_random_walk"),
    labels={"N": "ARW N", "B": "BI B", "K": "RRW K"},
    axis_prefix="g",
    required=True,
    tunes_filter=True,
)
#: An accelerometer: specific force in m/s^2, terms in SI; a constant axis is skipped.
ACCEL = SensorKind(
    key="accel",
    section="accelerometer",
    rate_unit=ACCEL_RATE_UNIT,
    names=ACCEL_NAMES,
    system="si",
    systems=(),
    kalibr_keys=("accelerometer_noise_density", "accelerometer_random_walk"),
    labels={"N": "VRW", "B": "BI", "K": "RW"},
    axis_prefix="a",
    required=False,
    tunes_filter=False,
)



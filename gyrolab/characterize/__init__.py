"""Characterise the noise of an IMU log: the library behind ``gyrolab characterize``.

:func:`characterize` takes an :class:`gyrolab.io.ImuLog` and returns a typed
:class:`Characterization`: per sensor and axis the Allan deviation
(:class:`gyrolab.allan.AllanResult`), the noise-term fit of eq. 14
(:class:`gyrolab.allan.NoiseFit`), the slope read-offs, the Allan minimum
(:func:`gyrolab.tuning.allan_minimum`), the paper's filter settings
(:func:`gyrolab.tuning.qr_from_fit`) and the Kalibr values; plus the log's
timing, the gap and spike handling, and notes. :func:`write_outputs` writes
``characterization.json`` (from :meth:`Characterization.to_dict`),
``allan.csv``, ``allan.png`` and ``kalibr_imu.yaml``.

What differs between a gyro and an accelerometer (names, units, which values
go to Kalibr, whether the filter is tuned) is data: one :class:`SensorKind` per
sensor (:data:`GYRO`, :data:`ACCEL`), not branches.

The package's rooms: :mod:`.sensors` (the sensor kinds), :mod:`.options` (the
options, checked once), :mod:`.results` (the typed result and its JSON),
:mod:`.pipeline` (the analysis, in memory or out of core), :mod:`.files` (the
delivered files and the figure), :mod:`.curve` (``gyrolab fit``'s published
curves), :mod:`.summary` (the text both commands print).

Options are checked in :mod:`.options`, once; a bad one raises
:class:`OptionError`, which names the parameter so that a caller (the command
line) can say it in its own words (its flag).
"""

from __future__ import annotations

from .sensors import ACCEL, GYRO, SensorKind
from .options import (
    DEFAULT_TERMS,
    FIT_METHODS,
    LogInputError,
    NamesParameters,
    OptionError,
    Settings,
    check_options,
)
from .results import AxisCharacterization, Characterization, DeadAxis, GapHandling, LogSummary, Outliers
from .pipeline import (
    IN_MEMORY_BYTES_PER_SAMPLE,
    KALIBR_KINDS,
    MEMORY_FRACTION,
    MIN_SAMPLES,
    available_memory,
    characterize,
    characterize_path,
    memory_plan,
)
from .files import OUTPUT_FILES, allan_figure, check_outputs, write_outputs
from .summary import model_line, summary_table
from .curve import CURVE_OUTPUT_FILES, CURVE_UNITS, CurveFit, curve_figure, fit_curve, read_curve, write_curve_outputs

__all__ = [
    "ACCEL",
    "DEFAULT_TERMS",
    "FIT_METHODS",
    "GYRO",
    "MIN_SAMPLES",
    "LogInputError",
    "NamesParameters",
    "OUTPUT_FILES",
    "AxisCharacterization",
    "CURVE_OUTPUT_FILES",
    "CURVE_UNITS",
    "Characterization",
    "CurveFit",
    "DeadAxis",
    "GapHandling",
    "LogSummary",
    "OptionError",
    "Outliers",
    "SensorKind",
    "Settings",
    "IN_MEMORY_BYTES_PER_SAMPLE",
    "KALIBR_KINDS",
    "MEMORY_FRACTION",
    "allan_figure",
    "available_memory",
    "characterize",
    "characterize_path",
    "check_options",
    "check_outputs",
    "curve_figure",
    "fit_curve",
    "memory_plan",
    "model_line",
    "read_curve",
    "summary_table",
    "write_curve_outputs",
    "write_outputs",
]

"""How the outputs show a fitted noise component: its label and its colour, one table keyed by kind.

A fit's components (:meth:`gyrolab.allan.NoiseFit.components`: the IEEE Std 952
terms Q, N, B, K, R, the Gauss-Markov terms GM1, GM2, ..., the low-pass LP, the
spectral lines SIN and OSC) are drawn in the Allan plots and named in the
terminal's model line and the Kalibr file's notes. Every kind of
:data:`gyrolab.noise_models.KINDS` has one entry in :data:`STYLES`: the function
that writes its label from the fitted values, in the unit system asked for
(:func:`gyrolab.units.convert_term`), and its colours (one per instance of a kind
that can occur more than once), fixed so that a term has the same colour on every
axis and in every figure. A new kind needs one entry here and nothing else; a
component of a kind without one is still shown, with its key and coefficient and
a grey line.

Public API
----------
STYLES : dict of kind -> Style
label(key, component, system="datasheet", rate_unit="deg/s") -> str
color(key, kind) -> str
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields
from typing import Callable

from .units import LINE_KINDS, convert_term

__all__ = ["STYLES", "Style", "GENERIC_COLOR", "label", "color"]


@dataclass(frozen=True)
class Style:
    """How one kind of component is shown.

    Attributes
    ----------
    label : callable
        ``label(key, component, convert) -> str``: `component` a
        :class:`gyrolab.gmm.Component` (kind, coefficient, tc, ...), `convert`
        ``(symbol, value in base units) -> (value, unit)`` in the unit system
        asked for, with the units of the IEEE term named (B's for a rate).
    colors : tuple of str
        Matplotlib colours: the first for the kind's first instance (key
        "GM1", or the bare kind), the next for the second, cycling.
    """

    label: Callable
    colors: tuple


def _term(key, component, convert):
    """An IEEE Std 952 term: ``N = 0.3 deg/sqrt(h)`` (coefficient = term^2; negative: an OLS A_n < 0)."""
    if not component.coefficient >= 0:
        return f"{key}: undefined (negative coefficient)"
    value, unit = convert(component.kind, math.sqrt(component.coefficient))
    return f"{key} = {value:.3g} {unit}"


def _gauss_markov(key, component, convert):
    """A first-order Gauss-Markov term: its standard deviation (a rate, in B's unit) and correlation time."""
    sigma, unit = convert("B", math.sqrt(max(component.coefficient, 0.0)))
    return f"{key}: sigma {sigma:.3g} {unit}, T {component.tc:.3g} s"


def _lowpass(key, component, convert):
    """White noise through a first-order low-pass: its white level (N's unit) and the time constant."""
    level, unit = convert("N", math.sqrt(max(component.coefficient, 0.0)))
    return f"{key}: N {level:.3g} {unit} low-passed, T {component.tc:.3g} s"


def _line(key, component, convert):
    """A spectral line: its rms (a rate, in the record's unit) and frequency; an oscillator also its width (FWHM)."""
    rms, unit = convert("B", math.sqrt(max(component.coefficient, 0.0)))
    text = f"{key}: rms {rms:.3g} {unit} at {component.frequency:.4g} Hz"
    if component.kind == "OSC" and component.tc:
        text += f", FWHM {1.0 / (math.pi * component.tc):.3g} Hz"  # a damped line of damping time T
    return text


#: Kind -> how it is shown. The IEEE terms in the order of the fits; colours from matplotlib's tab10
#: without blue (tab:blue, C0, is the Allan deviation the fit is drawn over).
STYLES = {
    "Q": Style(_term, ("tab:brown",)),
    "N": Style(_term, ("tab:orange",)),
    "B": Style(_term, ("tab:green",)),
    "K": Style(_term, ("tab:red",)),
    "R": Style(_term, ("tab:purple",)),
    "GM": Style(_gauss_markov, ("tab:pink", "tab:cyan", "magenta")),
    "LP": Style(_lowpass, ("goldenrod",)),
    "SIN": Style(_line, ("tab:olive", "darkolivegreen")),
    "OSC": Style(_line, ("slateblue", "darkslateblue")),
}
#: The colour of a component whose kind has no entry in :data:`STYLES`.
GENERIC_COLOR = "tab:gray"


def _generic(key, component, convert):
    """A kind without an entry: its key, kind and the fitted parameters as they are."""
    parts = [f"coefficient {component.coefficient:.3g}"]
    for f in fields(component):
        value = getattr(component, f.name)
        if f.name in ("kind", "coefficient") or f.name.endswith("_error") or value is None:
            continue
        parts.append(f"{f.name} {value:.3g}" if isinstance(value, numbers.Real) else f"{f.name} {value}")
    return f"{key} ({component.kind}): " + ", ".join(parts)


def label(key, component, system="datasheet", rate_unit="deg/s"):
    """The legend label of one fitted component, its values in `system`.

    Parameters
    ----------
    key : str
        Its key in the fit ("N", "GM2", ...; :meth:`gyrolab.allan.NoiseFit.components`).
    component : gyrolab.gmm.Component
        Its kind and fitted values (base units of `rate_unit`).
    system : {"datasheet", "si", "base"}, default "datasheet"
        Unit system of the values (see :func:`gyrolab.units.convert_term`; an
        accelerometer has "si" and "base" only).
    rate_unit : {"deg/s", "rad/s", "m/s^2"}, default "deg/s"
        Unit of the record the fit was made on.

    Returns
    -------
    str
        E.g. ``"N = 0.3 deg/sqrt(h)"``, ``"GM1: sigma 14.4 deg/h, T 20 s"``,
        ``"LP: N 0.3 deg/sqrt(h) low-passed, T 0.05 s"``.
    """
    # a line's rms is a rate: in the record's own unit (deg/s, m/s^2), not in B's datasheet deg/h
    units = "base" if component.kind in LINE_KINDS else system

    def convert(symbol, value):
        return convert_term(symbol, value, units, rate_unit)

    style = STYLES.get(component.kind)
    return (_generic if style is None else style.label)(key, component, convert)


def color(key, kind):
    """The fixed colour of a component: by its kind, and for "GM2" etc. by its number within the kind.

    Parameters
    ----------
    key : str
        Its key in the fit ("K", "GM2", ...).
    kind : str
        Its kind ("K", "GM", ...).

    Returns
    -------
    str
        A matplotlib colour; :data:`GENERIC_COLOR` for a kind without an entry.
    """
    style = STYLES.get(kind)
    if style is None:
        return GENERIC_COLOR
    number = key[len(kind):] if key.startswith(kind) else ""
    index = int(number) - 1 if number.isdigit() and int(number) > 0 else 0
    return style.colors[index % len(style.colors)]

"""A table's column names: which are the gyro, accelerometer and time axes, and the unit each one states.

Columns are found by their usual names (``gx``, ``gyro_x``, ``w_RS_S_x``, ``ωx``,
``angular_velocity.x`` ...; time: ``t``, ``time``, ``timestamp``, ``stamp``,
optionally with a unit suffix ``_s``, ``_ms``, ``_us``, ``_ns``) or named
explicitly, by name or 1-based number. A unit written in the header
(``gx [deg/s]``, ``#timestamp [ns]``, ``gyro_x_dps``, ``gx_dps``) or in a units row under it
(:func:`header_columns`) is read here; gyrolab never guesses one. A column whose
name is not recognised but whose unit is a rate's (``yaw [deg/s]``) is left out
with a note that names it (:attr:`Columns.notes`). A temperature column is only ever
named (``temperature_column``); its unit, in brackets or a units row (``temp [degC]``,
``temperature (K)``) or as the name's last word (``temp_C``, ``temp_degF``), is one of
:data:`TEMPERATURE_UNITS` (:meth:`Columns.temperature_unit`), degC where none is stated.
"""

from __future__ import annotations

import re

from ..errors import InputError, ParameterText
from .options import canonical_unit
from .sniff import fitted, split_fields

__all__ = ["Columns", "header_columns", "TEMPERATURE_UNITS"]

#: A temperature column's units: (offset, factor) turning its numbers into degC as ``(x + offset) * factor``.
TEMPERATURE_UNITS = {"degC": (0.0, 1.0), "K": (-273.15, 1.0), "degF": (-32.0, 5.0 / 9.0)}
# their spellings, lowered, without blanks, with the degree sign as 'deg' ('°C', 'deg C', 'celsius', 'K')
_TEMPERATURE_SPELLINGS = {
    "degC": {"degc", "c", "celsius", "degcelsius", "degreec", "degreesc", "degreecelsius", "degreescelsius", "centigrade"},
    "K": {"k", "kelvin", "degk"},
    "degF": {"degf", "f", "fahrenheit", "degfahrenheit", "degreef", "degreesf", "degreefahrenheit",
             "degreesfahrenheit"},
}

# 'ω' (and 'Ω', lowered) is the symbol of an angular rate: 'ωx', 'ω_y'
_GYRO_WORDS = {"g", "gyr", "gyro", "gyros", "gyroscope", "w", "omega", "ω", "angular", "angvel", "rate"}
_ACCEL_WORDS = {"a", "acc", "accel", "accelerometer", "acceleration", "linear", "lin"}
_TIME_WORDS = {"t", "time", "timestamp", "stamp", "ts", "timestamps"}
# Unit suffixes after the axis letter of a rate column's name ('gyro_x_dps', 'accel_x_g').
_SUFFIX_UNITS = {
    "dps": "deg/s", "degps": "deg/s", "degs": "deg/s", "rads": "rad/s", "radps": "rad/s",
    "g": "g", "mps2": "m/s^2", "ms2": "m/s^2", "lsb": "counts", "raw": "counts", "counts": "counts",
}


def _split_unit(name):
    """'gx [deg/s]' -> ('gx', 'deg/s'); 'gx' -> ('gx', None)."""
    m = re.match(r"^(.*?)\s*[\[(]([^\])]*)[\])]\s*$", name)
    if m:
        return m.group(1).strip(), m.group(2).strip()
    return name.strip(), None


def _same_unit(text):
    """A unit's canonical name if gyrolab knows it (so 'dps' and 'deg/s' compare equal), else the text."""
    return canonical_unit(text, ("deg/s", "rad/s", "counts", "m/s^2", "g", "s", "ms", "us", "ns")) or text


def _tokens(name):
    spaced = re.sub(r"(?<=[a-z])(?=[A-Z])", "_", name)
    return [t for t in re.split(r"[^0-9a-zA-Zµμω]+", spaced.lower()) if t]


def _axis_of(name, words, exclude=frozenset()):
    """The axis letter if `name` looks like a rate column of that kind, else None."""
    toks = _tokens(name)
    if not toks or any(t in exclude for t in toks[:-1]):
        return None
    last = toks[-1]
    if last in ("x", "y", "z"):
        return last if any(t in words for t in toks[:-1]) else None
    if len(toks) == 1 and len(last) >= 2 and last[-1] in "xyz" and last[:-1] in words:
        return last[-1]
    if len(toks) >= 2 and last[-1] in "xyz" and last[:-1] in words:
        return last[-1]
    return None


def _time_unit_of(name):
    """(is a time column, unit or None) from a bare column name."""
    toks = _tokens(name)
    if not toks or toks[0] not in _TIME_WORDS:
        return False, None
    rest = toks[1:]
    if not rest:
        return True, None
    if len(rest) == 1:
        unit = canonical_unit(rest[0], ("s", "ms", "us", "ns"))
        if unit is not None:
            return True, unit
    return False, None


class Columns:
    """The names of a table's columns, what each one is and the unit its name states.

    Parameters
    ----------
    names : list of str
        The header's names, in column order (numbers as text for a table without one).
    path : Path
        The table, for the messages.
    numbered : bool
        Whether the table has no header line (its columns are known by number only).
    units : list of str, optional
        The unit of each column from a units row under the header ('' where it states none).

    Attributes
    ----------
    notes : list of str
        What a reader should be told about the columns (a units row taken, a rate column
        left out); :func:`gyrolab.io.table.plan_table` adds them to ``inferred["notes"]``.

    Raises
    ------
    InputError
        If a name appears twice, or a units row contradicts a unit in the header.
    """

    def __init__(self, names, path, numbered, units=None):
        self.raw = list(names)
        self.path = path
        self.numbered = numbered
        self.notes = []
        self.bare = []
        self.stem = []  # the name without a unit suffix, for recognising axes
        self.unit = []
        for k, raw in enumerate(self.raw):
            bare, unit = _split_unit(raw.lstrip("#").strip().strip('"').strip("'"))
            stem = bare
            toks = _tokens(bare)
            if unit is None and len(toks) >= 2 and toks[-1] in _SUFFIX_UNITS and (
                    (len(toks) >= 3 and toks[-2] in ("x", "y", "z"))
                    or _axis_of("_".join(toks[:-1]), _GYRO_WORDS | _ACCEL_WORDS) is not None):
                unit = _SUFFIX_UNITS[toks[-1]]  # 'gyro_x_dps', 'accel_x_g', 'gx_dps'
                stem = "_".join(toks[:-1])
            row_unit = units[k].strip("[]()").strip() if units is not None and units[k] else None
            if row_unit and unit is not None and _same_unit(row_unit) != _same_unit(unit):
                raise InputError(
                    f"the units row under the header says {row_unit!r}, the header's name says {unit!r}",
                    "make them agree (or leave the unit out of one of them)", file=path, column=raw,
                )
            self.bare.append(bare)
            self.stem.append(stem)
            self.unit.append(unit or row_unit)
        seen = {}
        for i, b in enumerate(self.raw):
            if b in seen and not numbered and b != "":  # empty names: columns no one can name
                raise InputError(
                    f"column name {b!r} appears twice (columns {seen[b] + 1} and {i + 1})",
                    "rename one of them in the header",
                    file=path,
                )
            seen[b] = i

    def listing(self):
        """The columns, for a message: their names quoted, or how many for a table without header."""
        return ", ".join(repr(r) for r in self.raw) if not self.numbered else f"{len(self.raw)} unnamed columns"

    def resolve(self, spec, what):
        """Index of the column named or numbered `spec`."""
        text = str(spec).strip()
        if text.isdigit():
            k = int(text)
            if not 1 <= k <= len(self.raw):
                raise InputError(
                    f"{what} column number {k} is out of range (the table has {len(self.raw)} columns)",
                    "columns are numbered from 1",
                    file=self.path,
                    column=k,
                )
            return k - 1
        if self.numbered:
            raise InputError(
                f"{what} column {text!r} named, but the table has no header line",
                "add a header line, or give the columns by number (1-based), e.g. {@columns=4,5,6}",
                file=self.path,
            )
        for i, (raw, bare) in enumerate(zip(self.raw, self.bare)):
            if text in (raw, bare, raw.lstrip("#").strip()):
                return i
        lowered = [i for i, b in enumerate(self.bare) if b.lower() == text.lower()]
        if len(lowered) == 1:
            return lowered[0]
        raise InputError(
            f"{what} column {text!r} is not among the columns",
            f"the columns are {self.listing()}",
            file=self.path,
        )

    def temperature_unit(self, i):
        """The unit of temperature column i: a key of :data:`TEMPERATURE_UNITS`, ``"degC"`` where none is stated.

        The unit is the one in brackets or in a units row (``temp [degC]``, ``temperature (K)``), else
        the name's last word when it is a temperature unit's (``temp_C``, ``temperature_degF``).

        Raises
        ------
        InputError
            The header states a unit that is not a temperature's (naming the file and column).
        """
        unit = self.unit[i]
        if unit is None:
            toks = _tokens(self.bare[i])
            last = toks[-1] if len(toks) >= 2 else ""
            return _temperature_unit(last) or "degC"
        canon = _temperature_unit(unit)
        if canon is None:
            raise InputError(
                f"unit {unit!r} in the header is not a temperature unit gyrolab knows "
                f"(expected one of {', '.join(TEMPERATURE_UNITS)})",
                "fix the header, or name another column with {@temperature_column}",
                file=self.path, column=self.raw[i],
            )
        return canon

    def find_gyro(self):
        """The gyro columns recognised by name, {axis: index} (an accelerometer's words excluded).

        A column left out whose unit is an angular rate's (deg/s, rad/s) is named in :attr:`notes`.
        """
        found = self._find_rates(_GYRO_WORDS, "gyro", _ACCEL_WORDS - {"a"}, "columns")
        if found:
            rates = [i for i, u in enumerate(self.unit)
                     if i not in found.values() and u is not None and canonical_unit(u, ("deg/s", "rad/s"))]
            if rates:
                names = ", ".join(repr(self.raw[i]) for i in rates)
                picked = [*found.values()][:2] + [rates[0]]  # at most 3 gyro columns
                simple = all(re.fullmatch(r"[\w.\-]+", self.bare[i]) for i in picked)
                # by name when each is one word (a shell takes it as typed), else by 1-based number
                chosen = ",".join(self.bare[i] if simple else str(i + 1) for i in picked)
                self.notes.append(ParameterText(
                    f"column{'s' if len(rates) > 1 else ''} {names} state{'' if len(rates) > 1 else 's'} a rate "
                    f"unit but {'are' if len(rates) > 1 else 'is'} not named as a gyro axis: left out (the gyro "
                    f"columns read are {', '.join(repr(self.raw[i]) for i in found.values())}; to read "
                    f"{'them' if len(rates) > 1 else 'it'}, name the gyro columns with {{@columns}}, e.g. "
                    f"{{@columns={chosen}}})"
                ))
        return found

    def find_accel(self):
        """The accelerometer columns recognised by name, {axis: index} (a gyro's words excluded)."""
        return self._find_rates(_ACCEL_WORDS, "accelerometer", _GYRO_WORDS - {"g", "rate"}, "accel_columns")

    def _find_rates(self, words, kind, exclude, parameter):
        """Auto-detected {axis: index} for gyro or accel columns; `parameter` names them when several fit."""
        found = {}
        for i, stem in enumerate(self.stem):
            axis = _axis_of(stem, words, exclude)
            if axis is not None:
                found.setdefault(axis, []).append(i)
        for axis, idx in found.items():
            if len(idx) > 1:
                names = ", ".join(repr(self.raw[i]) for i in idx)
                raise InputError(
                    f"several columns look like the {kind} {axis} axis: {names}",
                    f"name the ones to use with {{@{parameter}}}",
                    file=self.path,
                )
        return {a: found[a][0] for a in sorted(found)}

    def find_time(self, exclude=None):
        """The time column recognised by name (index), or None.

        Column `exclude` (the temperature column, ``T [degC]``) is not one unless it states a time unit.
        """
        def stated(i):
            return _time_unit_of(self.bare[i])[1] is not None or (
                self.unit[i] is not None and canonical_unit(self.unit[i], ("s", "ms", "us", "ns")) is not None)

        hits = [i for i, b in enumerate(self.bare) if _time_unit_of(b)[0] and (i != exclude or stated(i))]
        if len(hits) > 1:
            raise InputError(
                f"several columns look like time: {', '.join(repr(self.raw[i]) for i in hits)}",
                "name the one to use with {@time_column} (or 'none' to use {@sample_rate})",
                file=self.path,
            )
        return hits[0] if hits else None

    def unit_of(self, i, kinds):
        """Canonical unit from the header of column i (None when it states none)."""
        unit = self.unit[i]
        if unit is None:
            if "s" in kinds:
                return _time_unit_of(self.bare[i])[1]
            return None
        canon = canonical_unit(unit, kinds)
        if canon is None:
            raise InputError(
                f"unit {unit!r} in the header is not one gyrolab knows (expected one of {', '.join(kinds)})",
                "fix the header, or rename the column and give the unit as an option",
                file=self.path,
                column=self.raw[i],
            )
        return canon

    def axis_keys(self, indices):
        """Keys for explicitly named columns: the axis letter when recognisable, else the column's name."""
        names = []
        for i in indices:
            axis = _axis_of(self.stem[i], _GYRO_WORDS | _ACCEL_WORDS)
            names.append(axis if axis is not None else (self.raw[i] if not self.numbered else f"col{i + 1}"))
        if len(set(names)) != len(names):
            names = [self.raw[i] if not self.numbered else f"col{i + 1}" for i in indices]
        return names


def _temperature_unit(text):
    """A temperature unit's canonical name (a key of :data:`TEMPERATURE_UNITS`), or None."""
    key = text.strip().lower().replace(" ", "").replace("°", "deg").replace("º", "deg")
    for canon, spellings in _TEMPERATURE_SPELLINGS.items():
        if key in spellings:
            return canon
    return None


def header_columns(lines, delim, header_line, data_line, path):
    """The :class:`Columns` of a header line, with the units of a units row under it if there is one.

    Parameters
    ----------
    lines : list of (int, str)
        The head's lines (:func:`gyrolab.io.sniff.sniff_lines`).
    delim : str
        The field delimiter.
    header_line, data_line : int
        The header's line and the first data line (:func:`gyrolab.io.sniff.find_header`); a
        non-blank line between them is a units row.
    path : Path
        The table, for the messages.

    Returns
    -------
    Columns
        Its :attr:`~Columns.notes` say where a units row was found and what it said.
    """
    text = dict(lines)
    names = split_fields(text[header_line], delim)
    if data_line in text:  # as many names as the rows have fields (a delimiter ending every line)
        names = fitted(names, len(split_fields(text[data_line], delim)))
    between = [n for n in range(header_line + 1, data_line) if text.get(n, "").strip()]
    if not between:
        return Columns(names, path, numbered=False)
    units = fitted(split_fields(text[between[0]], delim), len(names))
    cols = Columns(names, path, numbered=False, units=units)
    cols.notes.append(
        f"line {between[0]} is a units row under the header ({', '.join(u or '-' for u in units)}): "
        "each column's unit taken from it, as if written in the header"
    )
    return cols

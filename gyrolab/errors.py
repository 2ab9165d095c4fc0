"""The one exception family gyrolab raises for input it cannot handle.

Every message says what was wrong, where (file, line, column when the input is a
file), and what to do about it.

A message that tells the caller to change an option names the library's parameter,
never a command-line flag: it is written as a template where ``{@name}`` stands for
the parameter (``{@name=value}`` for the parameter given a value). ``str(error)``
says it in the library's words (``skip_rows``, ``gaps='split'``);
:meth:`NamesParameters.named` says it in a caller's own (the command line's flag,
followed by the value), and :attr:`NamesParameters.parameters` lists the
parameters named. Only the command line spells its flags (its table of them,
parameter -> flag, is read off its parser). :class:`InputError` and :class:`OptionError` are such errors, and
:class:`ParameterText` is such a sentence outside an error (a reader's note).
"""

from __future__ import annotations

import re

__all__ = ["GyrolabError", "InputError", "OptionError", "NamesParameters", "ParameterText", "render_parameters"]


# "{@name}" or "{@name=value}"; a name may index one end of a pair ("fit_tau_range[0]").
_PARAMETER = re.compile(r"\{@([A-Za-z_][A-Za-z_0-9]*(?:\[[0-9]\])?)(?:=([^{}]*))?\}")
# A value written bare in the library's words: a number, or a placeholder in capitals (HZ).
_BARE = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?|[A-Z][A-Z_0-9]*")


def render_parameters(template, names=None):
    """A message template with its parameters named.

    Parameters
    ----------
    template : str
        Text where ``{@name}`` stands for a parameter and ``{@name=value}`` for the
        parameter given a value; any other text is kept as it is.
    names : dict of str -> str, optional
        A caller's name for each parameter (e.g. ``{"skip_rows": "-s"}``).
        Without one, a parameter is said as the library's keyword.

    Returns
    -------
    str
        ``{@skip_rows}`` as ``skip_rows`` and ``{@gaps=split}`` as ``gaps='split'``
        (a number or a placeholder in capitals bare: ``sample_rate=100``); with
        `names`, as ``-s`` and ``-g split`` (for ``{"skip_rows": "-s", "gaps": "-g"}``).
    """

    def sub(match):
        name, value = match.group(1), match.group(2)
        if names and name in names:
            return names[name] if value is None else f"{names[name]} {value}"
        if value is None:
            return name
        return f"{name}={value}" if _BARE.fullmatch(value) else f"{name}={value!r}"

    return _PARAMETER.sub(sub, template)


def _named_in(*templates):
    """The parameters the templates name, in order, each once."""
    found = []
    for template in templates:
        for match in _PARAMETER.finditer(template or ""):
            if match.group(1) not in found:
                found.append(match.group(1))
    return tuple(found)


class NamesParameters:
    """Mixin of the errors (and sentences) whose message names library parameters.

    ``str()`` names them as the library's keywords; :meth:`named` says the same
    with a caller's own names for them (e.g. the command line's flags).
    """

    def named(self, names):
        """The message with `names` (parameter -> a caller's name for it, e.g. its flag) for the parameters."""
        raise NotImplementedError

    @property
    def parameters(self):
        """The parameters the message names, in order (tuple of str; empty when it names none)."""
        raise NotImplementedError


class GyrolabError(ValueError):
    """Base class of gyrolab's errors about bad input or bad options.

    It subclasses :class:`ValueError`, so ``except ValueError`` catches it too.
    """


class InputError(NamesParameters, GyrolabError):
    """Bad input data, located in a file when it came from one.

    Parameters
    ----------
    what : str
        What was wrong, e.g. ``"sample 17 is NaN"``.
    hint : str, optional
        What to do about it, e.g. ``"drop or interpolate the missing samples"``;
        a parameter to change is written ``{@name}`` (see :func:`render_parameters`),
        e.g. ``"lower {@skip_rows}"``.
    file, line, column : optional
        Where: the file's path, the 1-based line number and the column's name
        or 1-based number.

    Attributes
    ----------
    what, hint : str
        In the library's words.
    what_template, hint_template : str
        As given, for :meth:`named`.
    """

    def __init__(self, what, hint=None, *, file=None, line=None, column=None):
        self.what_template = what
        self.hint_template = hint
        self.what = render_parameters(what)
        self.hint = None if hint is None else render_parameters(hint)
        self.file = None if file is None else str(file)
        self.line = line
        self.column = column
        super().__init__(self._format(self.what, self.hint))

    def _format(self, what, hint):
        where = []
        if self.file is not None:
            where.append(self.file)
        if self.line is not None:
            where.append(f"line {self.line}")
        if self.column is not None:
            where.append(f"column {self.column}")
        text = (", ".join(where) + ": " if where else "") + what
        if hint:
            text += f"; {hint}"
        return text

    def named(self, names):
        hint = None if self.hint_template is None else render_parameters(self.hint_template, names)
        return self._format(render_parameters(self.what_template, names), hint)

    @property
    def parameters(self):
        return _named_in(self.what_template, self.hint_template)


class OptionError(NamesParameters, GyrolabError):
    """A bad option of a gyrolab function, naming its parameter.

    Parameters
    ----------
    parameter : str
        The parameter at fault, e.g. ``"per_decade"`` (``"fit_tau_range[0]"`` for
        one end of a range).
    template : str
        The message, the parameters it names written ``{@name}`` (see
        :func:`render_parameters`), e.g. ``"{@per_decade} must be a whole number >= 1"``.

    Attributes
    ----------
    parameter : str
    template : str
    """

    def __init__(self, parameter, template):
        self.parameter = parameter
        self.template = template
        super().__init__(render_parameters(template))

    def __reduce__(self):  # pickled (a Dask worker's error) with its two arguments, not its message
        return type(self), (self.parameter, self.template), self.__dict__

    def named(self, names):
        return render_parameters(self.template, names)

    @property
    def parameters(self):
        return _named_in(self.template)


class ParameterText(NamesParameters, str):
    """A sentence that names library parameters, outside an error (a reader's note, a time source).

    It is the ``str`` of the sentence in the library's words (what a JSON file
    records); :meth:`named` says it with a caller's names for the parameters.

    Parameters
    ----------
    template : str
        The sentence, each parameter written ``{@name}`` (see :func:`render_parameters`).
    """

    def __new__(cls, template):
        text = super().__new__(cls, render_parameters(template))
        text.template = template
        return text

    def named(self, names):
        return render_parameters(self.template, names)

    @property
    def parameters(self):
        return _named_in(self.template)

"""The one exception family gyrolab raises for input it cannot handle.

Every message says what was wrong, where (file, line, column when the input is a
file), and what to do about it.
"""

from __future__ import annotations

__all__ = ["GyrolabError", "InputError"]


class GyrolabError(ValueError):
    """Base class of gyrolab's errors about bad input or bad options.

    It subclasses :class:`ValueError`, so ``except ValueError`` catches it too.
    """


class InputError(GyrolabError):
    """Bad input data, located in a file when it came from one.

    Parameters
    ----------
    what : str
        What was wrong, e.g. ``"sample 17 is NaN"``.
    hint : str, optional
        What to do about it, e.g. ``"drop or interpolate the missing samples"``.
    file, line, column : optional
        Where: the file's path, the 1-based line number and the column's name
        or 1-based number.
    """

    def __init__(self, what, hint=None, *, file=None, line=None, column=None):
        self.what = what
        self.hint = hint
        self.file = None if file is None else str(file)
        self.line = line
        self.column = column
        super().__init__(self._format())

    def _format(self):
        where = []
        if self.file is not None:
            where.append(self.file)
        if self.line is not None:
            where.append(f"line {self.line}")
        if self.column is not None:
            where.append(f"column {self.column}")
        text = (", ".join(where) + ": " if where else "") + self.what
        if self.hint:
            text += f"; {self.hint}"
        return text

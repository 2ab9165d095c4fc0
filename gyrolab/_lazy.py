"""Deferred imports: a module named at the top of a file, imported on first use (private).

gyrolab's heavy dependencies cost time at every start of a notebook kernel or of
the ``gyrolab`` command: numba about 0.3 s to import (and 0.5 s more at the first
compiled call), pandas 0.4 s, scipy.special 0.2 s, papermill and nbconvert a
second or more. Most users of a module need only some of its functions, so a
module states such a dependency once, at its top, with :func:`lazy_import`::

    from ._lazy import lazy_import

    pd = lazy_import("pandas")  # only the table readers need it
    kalman = lazy_import("gyrolab.kalman")  # numba: only the filtering functions need it

and the import runs when an attribute is first read (``pd.read_csv``), in
whichever function needs it. This is the one mechanism gyrolab uses instead of
imports inside functions: the dependency stays where a reader (and
``tests/test_architecture.py``, which counts ``lazy_import("gyrolab.x")`` as an
import of ``gyrolab.x``) looks for it. The package itself loads its submodules
by name in the same spirit (PEP 562 ``__getattr__`` in ``gyrolab/__init__.py``).

Use it for a module whose attributes are read inside functions; a name needed
while the importing module itself runs (a base class, a decorator, a default
argument) needs an ordinary import, as does ``from X import name``.
"""

from __future__ import annotations

import importlib
import sys

__all__ = ["LazyModule", "lazy_import"]


class LazyModule:
    """Stands for a module until its first attribute is read, then imports it.

    Attributes are looked up on the imported module every time (the import
    itself runs once: :func:`importlib.import_module` caches it in
    ``sys.modules``), so the stand-in behaves as the module for reading
    attributes and calling its functions. It is not a module object:
    ``isinstance(x, types.ModuleType)`` is False for it.
    """

    __slots__ = ("_lazy_name", "_lazy_module")

    def __init__(self, name):
        self._lazy_name = name
        self._lazy_module = None

    def _load(self):
        module = self._lazy_module
        if module is None:
            module = self._lazy_module = importlib.import_module(self._lazy_name)
        return module

    def __getattr__(self, attr):
        return getattr(self._load(), attr)

    def __dir__(self):
        return dir(self._load())

    def __repr__(self):
        state = "imported" if self._lazy_module is not None else "imported on first use"
        return f"<module {self._lazy_name!r} ({state})>"


def lazy_import(name):
    """The module `name`, or a stand-in that imports it when an attribute is first read.

    Parameters
    ----------
    name : str
        Absolute module name, e.g. ``"pandas"``, ``"scipy.special"``, ``"gyrolab.kalman"``.

    Returns
    -------
    module or LazyModule
        The module itself when it is already imported, else a :class:`LazyModule`.
        A misspelt name fails at first use, with the usual ``ModuleNotFoundError``.
    """
    module = sys.modules.get(name)
    return module if module is not None else LazyModule(name)

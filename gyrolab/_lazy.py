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

The optional dependencies (``pip install 'gyrolab[fleet]'``, ``[ros]``, ``[flight]``,
``[report]``, ``[lab]``; ``pyproject.toml``) are all imported through it, so a
missing one is said in one line, where it is first needed: importing a module
of :data:`EXTRAS` that is not installed raises :class:`MissingExtra`, a
:class:`gyrolab.errors.GyrolabError` (the command line prints it as its one
error line, a fleet as that log's failure) and a :class:`ModuleNotFoundError`
(``except ImportError`` still catches it), e.g. ``a fleet of logs needs Dask,
which is not installed: pip install 'gyrolab[fleet]'``. An import of such a
module outside this mechanism can say the same with :func:`missing_extra`.
"""

from __future__ import annotations

import importlib
import sys

from .errors import GyrolabError

__all__ = ["EXTRAS", "LazyModule", "MissingExtra", "lazy_import", "missing_extra"]

#: The optional dependencies, by top-level module: (the extra of pyproject.toml that installs it,
#: what in gyrolab needs it, the package's name as its users know it).
EXTRAS = {
    "dask": ("fleet", "a fleet of logs needs", "Dask"),
    "distributed": ("fleet", "a fleet of logs needs", "Dask"),
    "rosbags": ("ros", "a ROS bag needs", "rosbags"),
    "pyulog": ("flight", "a PX4 ULog needs", "pyulog"),
    "pymavlink": ("flight", "an ArduPilot DataFlash log needs", "pymavlink"),
    "papermill": ("report", "the report needs", "papermill"),
    "nbformat": ("report", "the report needs", "nbformat"),
    "nbconvert": ("report", "the report needs", "nbconvert"),
    "traitlets": ("report", "the report needs", "traitlets"),
    "IPython": ("report", "the report's notebooks need", "IPython"),
    "ipywidgets": ("lab", "the explorer's controls need", "ipywidgets"),
}


class MissingExtra(GyrolabError, ModuleNotFoundError):
    """An optional dependency is not installed: the message says which extra installs it.

    Attributes
    ----------
    name : str
        The module that could not be imported (as :class:`ModuleNotFoundError`'s).
    extra : str
        The extra of ``pip install 'gyrolab[extra]'`` that installs it.
    """

    def __init__(self, name, extra, message):
        super().__init__(message)
        self.name = name
        self.extra = extra


def missing_extra(exc):
    """The :class:`MissingExtra` that says how to install the module `exc` did not find, or None.

    Parameters
    ----------
    exc : ModuleNotFoundError
        From an import.

    Returns
    -------
    MissingExtra or None
        None when the missing module is not one of :data:`EXTRAS` (a broken installation, a
        misspelt name: the original error says more then).

    Examples
    --------
    ::

        try:
            from rosbags.rosbag1.reader import Reader
        except ModuleNotFoundError as exc:
            raise (missing_extra(exc) or exc) from None
    """
    top = (getattr(exc, "name", None) or "").partition(".")[0]
    if top not in EXTRAS or isinstance(exc, MissingExtra):
        return None
    extra, needs, package = EXTRAS[top]
    return MissingExtra(exc.name, extra, f"{needs} {package}, which is not installed: pip install 'gyrolab[{extra}]'")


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
            try:
                module = self._lazy_module = importlib.import_module(self._lazy_name)
            except ModuleNotFoundError as exc:
                missing = missing_extra(exc)
                if missing is None:
                    raise
                raise missing from None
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
        A misspelt name fails at first use, with the usual ``ModuleNotFoundError``; a
        module of :data:`EXTRAS` that is not installed, with :class:`MissingExtra`.
    """
    module = sys.modules.get(name)
    return module if module is not None else LazyModule(name)

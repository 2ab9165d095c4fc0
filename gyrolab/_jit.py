"""Kernels compiled by numba when a record is large enough to repay it, and run as Python below.

Importing numba costs about 0.13 s and a process's first compiled call 0.2-0.5 s
more (numba builds its typing and lowering registries and loads scipy.linalg
for BLAS; measured on the report's notebooks), whatever the record's length.
The scalar filter's loops on the report's 1000- and 2000-sample logs take
milliseconds as plain Python. A :class:`Kernel` is the plain function; it is
compiled (``numba.njit(cache=True)``, numba imported then) at its first call on
:data:`COMPILE_FROM` samples or more, and interpreted below that. The choice
depends on the length alone, never on what ran before, and the two paths give
the same floating-point results: the kernels using a :class:`Kernel` do
IEEE-754 arithmetic only (no ``fastmath``), which numba compiles without
reordering or fusing, so each operation rounds as in Python
(tests/test_kalman.py compares both paths bit for bit).
"""

from __future__ import annotations

import functools

from ._lazy import lazy_import

numba = lazy_import("numba")

__all__ = ["COMPILE_FROM", "Kernel", "kernel"]

#: Fewest samples for which a kernel runs compiled: below, interpreting it costs less than
#: numba's start-up (a 4096-sample scalar filter: about 5 ms in Python).
COMPILE_FROM = 4096


class Kernel:
    """A function that numba compiles for records of :data:`COMPILE_FROM` samples or more.

    Parameters
    ----------
    func : callable
        The kernel, written in numba's subset of Python (loops over arrays).
    **options
        Passed to ``numba.njit`` (``cache=True`` unless given).
    """

    def __init__(self, func, **options):
        functools.update_wrapper(self, func)
        self.py_func = func
        self._options = {"cache": True, **options}
        self._compiled = None

    @property
    def compiled(self):
        """The numba dispatcher, made (and numba imported) on first access."""
        if self._compiled is None:
            self._compiled = numba.njit(**self._options)(self.py_func)
        return self._compiled

    def run(self, n, *args):
        """Call the kernel on a record of `n` samples: compiled from :data:`COMPILE_FROM` on, else as Python."""
        return (self.compiled if n >= COMPILE_FROM else self.py_func)(*args)


def kernel(**options):
    """Decorator: ``@kernel()`` makes a :class:`Kernel` (numba options as for ``numba.njit``)."""
    return functools.partial(Kernel, **options)

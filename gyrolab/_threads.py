"""Independent pieces of work (a record's axes) in threads, each piece's warnings kept apart (private).

:func:`run_all` runs the calls in up to `threads` daemon threads, each with a
numba share of one thread, so that the compiled kernels run their serial twins
(:class:`gyrolab._kernels.Twin`, GIL released) side by side. The thread that
takes the last call gets the caller's share back, so that its kernels go
parallel again as soon as the cores are idle (:func:`gyrolab._kernels.choose_threads`
counts the other threads still at work: each call runs inside
:func:`gyrolab._kernels.working`); only one thread ever holds a share above
one, so no two parallel launches meet. The results come
back in the calls' order and an exception is raised as the first failing call
(in that order) raised it, so that the outcome never depends on which thread
finished first. With one thread the calls run in the calling thread, one after
the other, as they would without this module.

:func:`noting_warnings` records the warnings a computation raises. Python's
``warnings.catch_warnings`` swaps module-wide state and so cannot be used from
two threads at once; while :func:`run_all` runs, the warnings module's
``showwarning`` is one router that hands each warning to the list of the
thread that raised it. Rule: code run through :func:`run_all` must not enter
``warnings.catch_warnings`` itself (it would swap the router out for the
other threads' warnings).
"""

from __future__ import annotations

import contextlib
import threading
import warnings

from ._lazy import lazy_import

numba = lazy_import("numba")
_kernels = lazy_import("gyrolab._kernels")  # numba: the kernels' count of the threads at work

__all__ = ["Outcome", "attempt", "ignoring_warnings", "noting_warnings", "run_all"]

_local = threading.local()
_router_lock = threading.Lock()


def _recorded(compute):
    """``compute()`` and the warnings it raised (every one, repeats included), from any thread."""
    if getattr(_local, "routed", False):
        caught = []
        outer, _local.caught = getattr(_local, "caught", None), caught
        try:
            return compute(), caught
        finally:
            _local.caught = outer
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        return compute(), caught


def noting_warnings(label, notes, compute):
    """``compute()``, its warnings appended to `notes` as ``label: message`` (every warning, repeats included)."""
    result, caught = _recorded(compute)
    notes.extend(f"{label}: {w.message}" for w in caught)
    return result


def ignoring_warnings(category, compute):
    """``compute()`` with its warnings of `category` dropped and any other raised again, from any thread
    (``warnings.catch_warnings`` with an "ignore" filter would drop every thread's warnings of that category)."""
    result, caught = _recorded(compute)
    for w in caught:
        if not issubclass(w.category, category):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return result


@contextlib.contextmanager
def _routed():
    """While open, every thread's warnings go to its own :func:`noting_warnings` list (else shown as usual)."""
    with _router_lock, warnings.catch_warnings():
        warnings.simplefilter("always")
        shown = warnings.showwarning

        def route(message, category, filename, lineno, file=None, line=None):
            caught = getattr(_local, "caught", None)
            if caught is None:
                shown(message, category, filename, lineno, file, line)
            else:
                caught.append(warnings.WarningMessage(message, category, filename, lineno, file, line))

        warnings.showwarning = route
        yield


class Outcome:
    """What a call gave: its value, or the exception it raised (:meth:`get` raises it)."""

    __slots__ = ("value", "error")

    def __init__(self, value=None, error=None):
        self.value, self.error = value, error

    def get(self):
        """The value; the call's exception raised again if it failed."""
        if self.error is not None:
            raise self.error
        return self.value


def attempt(call):
    """``call()`` as an :class:`Outcome`: a failure kept for the caller to raise in its own order."""
    try:
        return Outcome(call())
    except Exception as exc:  # noqa: BLE001 - kept, and raised by Outcome.get
        return Outcome(error=exc)


def run_all(calls, threads):
    """``[call() for call in calls]``, in up to `threads` threads.

    Parameters
    ----------
    calls : sequence of callable
        Independent calls (no call reads what another writes).
    threads : int
        Most threads; 1 (or a single call) runs them here, in order.

    Returns
    -------
    list
        The calls' results, in order.

    Raises
    ------
    BaseException
        What the first failing call (in order) raised; the others are finished first.
    """
    calls = list(calls)
    threads = max(1, min(int(threads), len(calls)))
    if threads == 1:
        return [call() for call in calls]
    results = [None] * len(calls)
    errors = [None] * len(calls)
    queue = iter(range(len(calls)))
    take = threading.Lock()
    share = numba.get_num_threads()

    def work():
        _local.routed = True
        numba.set_num_threads(1)
        while True:
            with take:
                i = next(queue, None)
            if i is None:
                return
            if i == len(calls) - 1:
                numba.set_num_threads(share)
            try:
                with _kernels.working():
                    results[i] = calls[i]()
            except BaseException as exc:  # noqa: BLE001 - handed to the caller below, in the calls' order
                errors[i] = exc

    with _routed():
        workers = [threading.Thread(target=work, daemon=True, name=f"gyrolab-axis-{k}") for k in range(threads)]
        for w in workers:
            w.start()
        for w in workers:
            while w.is_alive():
                w.join(0.1)  # a short wait, so that Ctrl-C reaches the main thread at once
    for exc in errors:
        if exc is not None:
            raise exc
    return results

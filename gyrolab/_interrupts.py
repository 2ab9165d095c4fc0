"""A command's interrupts: SIGINT and SIGTERM become KeyboardInterrupt, and are remembered (private).

:func:`gyrolab.cli.main` holds an :class:`Interrupts` while it runs. Every writer
stages its files and swaps them in under :func:`gyrolab.outputs.deferred_signals`,
so an interrupt anywhere leaves the previous outputs whole; the signal received,
not the exception it surfaced as, says that the run was interrupted (an interrupt
inside an import or a numba kernel can surface as another exception).
"""

from __future__ import annotations

import signal
import sys
import threading

__all__ = ["Interrupts"]


class Interrupts:
    """SIGINT and SIGTERM raise KeyboardInterrupt and are remembered, while a command runs (main thread only).

    A KeyboardInterrupt raised inside a C callback (numba's compiler caching its objects) is
    swallowed by Python as "unraisable": it is dropped silently here and raised again at the next
    stage (:meth:`check`), so the run still ends with one line and exit 130.
    """

    active = None

    def __init__(self):
        self.received = []
        self.previous = {}
        self.hook = sys.unraisablehook
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                if signal.getsignal(sig) is not signal.SIG_IGN:  # ignored by the parent (nohup, `&`): stays so
                    self.previous[sig] = signal.signal(sig, self._handle)
            sys.unraisablehook = self._unraisable
            Interrupts.active = self

    def _handle(self, signum, frame):
        self.received.append(signum)
        raise KeyboardInterrupt

    def _unraisable(self, unraisable):
        if self.received and issubclass(unraisable.exc_type, KeyboardInterrupt):
            return
        self.hook(unraisable)

    @classmethod
    def check(cls):
        """Raise KeyboardInterrupt if a signal arrived (and was swallowed on the way)."""
        if cls.active is not None and cls.active.received:
            raise KeyboardInterrupt

    def restore(self):
        for sig, handler in self.previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
        if self.previous:
            sys.unraisablehook = self.hook
            Interrupts.active = None

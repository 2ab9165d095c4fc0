"""The fleet's one-line progress bar on a terminal."""

from __future__ import annotations

import sys
import time

__all__ = ["FleetProgress"]


class FleetProgress:
    """A one-line progress bar of the fleet on a terminal: done, failed, remaining, time left.

    Parameters
    ----------
    enabled : bool
        Draw at all (the command line: when stderr is a terminal and no quiet mode is asked for).
    stream : file, optional
        Default ``sys.stderr``.
    """

    width = 24

    def __init__(self, enabled, stream=None):
        self.enabled = bool(enabled)
        self.stream = stream or sys.stderr
        self.begin(0)

    def begin(self, total):
        """Start counting a fleet of `total` logs (:func:`gyrolab.fleet.run_fleet` calls it)."""
        self.total = total
        self.start = time.perf_counter()
        self.done = self.failed = self.skipped = self.computed = 0

    def update(self, result):
        """Count one finished log (a :class:`gyrolab.fleet.LogResult`) and redraw."""
        if result.status == "ok":
            self.done += 1
        else:
            self.failed += 1
        if result.skipped:
            self.skipped += 1
        else:
            self.computed += 1
        self.draw()

    def line(self):
        """The bar as text."""
        finished = self.done + self.failed
        remaining = self.total - finished
        elapsed = time.perf_counter() - self.start
        if remaining == 0:
            left = "done"
        elif self.computed:
            left = f"{_clock(elapsed / self.computed * remaining)} left"
        else:
            left = "time left unknown"
        filled = int(self.width * finished / max(self.total, 1))
        bar = "#" * filled + "." * (self.width - filled)
        skipped = f" ({self.skipped} up to date)" if self.skipped else ""
        return (f"gyrolab: fleet [{bar}] {self.done} done{skipped}, {self.failed} failed, {remaining} remaining, "
                f"{_clock(elapsed)} elapsed, {left}")

    def draw(self):
        if self.enabled:
            self.stream.write("\r" + self.line() + "\033[K")
            self.stream.flush()

    def close(self):
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def _clock(seconds):
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"

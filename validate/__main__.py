"""Run every validation in turn (``python -m validate`` or ``make validate``); ``python -m validate coverage`` runs one.

Each runs with its defaults; ``python -m validate.<name> [seeds ...]`` takes that module's own arguments.
"""

from __future__ import annotations

import importlib
import sys
import time

MODULES = ("covariance", "selection", "coverage", "sets")


def main(argv=None):
    names = (argv if argv is not None else sys.argv[1:]) or MODULES
    for name in names:
        if name not in MODULES:
            raise SystemExit(f"unknown validation {name!r}; choose from {', '.join(MODULES)}")
    for name in names:
        print(f"\n=== {name} ===", flush=True)
        start = time.perf_counter()
        importlib.import_module(f"validate.{name}").main([])  # its defaults, not this command's arguments
        print(f"({name}: {time.perf_counter() - start:.0f} s)", flush=True)


if __name__ == "__main__":
    main()

"""Run every benchmark in turn (``python -m bench`` or ``make bench``).

Each module prints the absolute times of gyrolab and of the reference tool,
their ratio and the machine's core count; ratios are only compared within one
run, never across machines. ``python -m bench kalman allan`` runs a subset.
"""

from __future__ import annotations

import importlib
import os
import platform
import sys
import time

MODULES = ("kalman", "allan", "characterize", "read", "report", "gmm", "streaming", "ros", "fleet", "threads", "command", "spikes")


def main(argv=None):
    names = (argv if argv is not None else sys.argv[1:]) or MODULES
    print(f"gyrolab benchmarks on {platform.node()}: {os.cpu_count()} cores, Python {platform.python_version()}")
    for name in names:
        if name not in MODULES:
            raise SystemExit(f"unknown benchmark {name!r}; choose from {', '.join(MODULES)}")
        print(f"\n=== {name} ===", flush=True)
        start = time.perf_counter()
        importlib.import_module(f"bench.bench_{name}").main()
        print(f"({name}: {time.perf_counter() - start:.1f} s in all)", flush=True)


if __name__ == "__main__":
    main()

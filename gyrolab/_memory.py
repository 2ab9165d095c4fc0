"""How much memory this machine has, and how much this process may still use (private)."""

from __future__ import annotations

import os
from pathlib import Path

#: Assumed when the system says nothing (no sysconf, no /proc). [bytes]
FALLBACK = 1 << 33


def physical_memory():
    """The machine's physical memory (``os.sysconf``), or :data:`FALLBACK` where it cannot be read. [bytes]"""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return FALLBACK


def available_memory():
    """Memory this process may still use: MemAvailable of /proc/meminfo, within a cgroup's limit. [bytes]

    Falls back on :func:`physical_memory` where /proc is not there.
    """
    avail = None
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError):
        pass
    if avail is None:
        avail = physical_memory()
    for limit_file, usage_file in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                                   ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                                    "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        try:
            limit = Path(limit_file).read_text().strip()
            used = int(Path(usage_file).read_text().strip())
        except (OSError, ValueError):
            continue
        if limit.isdigit() and int(limit) < 1 << 60:
            avail = min(avail, max(int(limit) - used, 0))
        break
    return avail

"""gyrolab's benchmarks: `make bench` runs every module's main() in one process."""

#: Source of ``peak_kb()`` for a child process's script: the process's own peak resident set size
#: (VmHWM) [kB]. ru_maxrss would also count the parent's memory at fork time (Linux carries it across
#: exec), which is what a big parent would report.
PEAK_KB_SOURCE = r"""
import resource

def peak_kb():
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
"""

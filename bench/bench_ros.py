"""Benchmark: peak memory of reading ROS logs out of core, against their message count (ROS 1 bag, MCAP).

Run with ``python -m bench`` (all benchmarks) or ``python -m bench.bench_ros``
(``--messages N`` sets the smaller log; the larger has 4 N).

What is measured: a ROS 1 bag and an MCAP file of sensor_msgs/msg/Imu (written
by :func:`gyrolab.io.write_imu_bag`, 2 kHz stamps, in a temporary folder
deleted afterwards) of N and 4 N messages, each read by a child process whose
peak resident memory is its own ``ru_maxrss`` from ``os.wait4``:

- gyrolab's out-of-core reader, :func:`gyrolab.io.iter_imu_chunks`: every
  block of samples decoded, converted and dropped, then the file hashed
  (what ``gyrolab characterize --out-of-core`` reads before its spools);
- for the ROS 1 bag, the reference: rosbags' own indexed reader
  (``rosbags.rosbag1.Reader``, which gyrolab used before), opened and every
  message's bytes iterated, not decoded.

The growth of the peak between N and 4 N messages, over 3 N, is the memory a
reader keeps per message; extrapolated to the long log of the issue (13,210 s
at 2 kHz: 26.4 M messages). The machine may be shared: times are noisy; the
memory is not.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RATE = 2000.0  # [Hz]
LONG_LOG = 13_210 * 2000  # messages of the 13,210 s, 2 kHz MCAP of allan_variance_ros' issue #5

_WRITE = r"""
import sys, numpy as np
from gyrolab.io import write_imu_bag
path, n, rate = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
rng = np.random.default_rng(20261216)
write_imu_bag(path, np.arange(n) / rate, 0.01 * rng.standard_normal((n, 3)))
"""

_GYROLAB = r"""
import sys
from gyrolab.io import iter_imu_chunks
log = iter_imu_chunks(sys.argv[1])
n = sum(len(chunk) for chunk in log)
log.files()
print(n)
"""

_ROSBAGS = r"""
import sys
from rosbags.rosbag1 import Reader
with Reader(sys.argv[1]) as reader:
    n = sum(1 for _ in reader.messages())
print(n)
"""


def _child(code, path):
    """Run `code` on `path` in a child; (messages it read, wall seconds, peak RSS [MB])."""
    start = time.perf_counter()
    child = subprocess.Popen([sys.executable, "-c", code, str(path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(child.pid, 0)  # the rusage of this child alone
    seconds = time.perf_counter() - start
    out, err = child.stdout.read().decode(), child.stderr.read().decode()
    child.stdout.close()
    child.stderr.close()
    if os.waitstatus_to_exitcode(status):
        raise SystemExit(f"reading {path} failed:\n{err}")
    return int(out.split()[-1]), seconds, usage.ru_maxrss * 1024 / 1e6


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m bench.bench_ros", description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=float, default=1e6, help="messages of the smaller log (default 10^6)")
    args = parser.parse_args([] if argv is None and __name__ != "__main__" else argv)
    sizes = (int(args.messages), 4 * int(args.messages))
    print(f"sensor_msgs/msg/Imu at {RATE:g} Hz, {sizes[0]:,} and {sizes[1]:,} messages; peak RSS of a child "
          "process that reads the whole log (os.wait4); the machine may be shared: times are noisy")
    with tempfile.TemporaryDirectory(prefix="gyrolab-bench-ros-") as tmp:
        bag = (("gyrolab, chunk by chunk", _GYROLAB), ("rosbags' indexed reader", _ROSBAGS))
        for suffix, readers in ((".bag", bag), (".mcap", (("gyrolab (rosbags' MCAP reader)", _GYROLAB),))):
            paths = []
            for n in sizes:
                path = Path(tmp) / f"imu{n}{suffix}"
                start = time.perf_counter()
                subprocess.run([sys.executable, "-c", _WRITE, str(path), str(n), str(RATE)], check=True)
                print(f"wrote {path.name}: {path.stat().st_size / 1e6:.0f} MB in {time.perf_counter() - start:.1f} s",
                      flush=True)
                paths.append(path)
            for label, code in readers:
                runs = [_child(code, p) for p in paths]
                for (read, seconds, rss), n in zip(runs, sizes):
                    if read != n:
                        raise SystemExit(f"{label} read {read} of {n} messages")
                    print(f"  {suffix:5} {label:<32} {n:>10,} messages  {seconds:6.1f} s  "
                          f"{n / seconds / 1e3:6.0f} k messages/s  peak RSS {rss:6.0f} MB", flush=True)
                per_message = (runs[1][2] - runs[0][2]) * 1e6 / (sizes[1] - sizes[0])
                print(f"  {suffix:5} {label:<32} grows {per_message:6.1f} bytes per message: "
                      f"{runs[0][2] + per_message * (LONG_LOG - sizes[0]) / 1e6:,.0f} MB extrapolated to "
                      f"{LONG_LOG / 1e6:.1f} M messages (13,210 s at 2 kHz)", flush=True)
            for p in paths:
                p.unlink()


if __name__ == "__main__":
    main(sys.argv[1:])

"""Benchmark: reading a 10^6-row CSV (and its ``.gz``) in one pass vs the two passes it took before.

:func:`gyrolab.io.read_imu_log` opens a text table once: pandas parses the
bytes that the SHA-256 and the ragged-row check see in the same pass
(``gyrolab.io.table``). The reference, timed in the same run on the same
file, is what the reader did before (issue 10): ``pandas.read_csv`` on the
path, then a second pass over the file (decompressing a ``.gz`` again) that
hashed the bytes on disk and counted delimiters and newlines per 4 MiB block
with numpy. ``pandas alone`` (no hash, no check) is the floor.

Times are the minimum and median of ``REPEATS`` alternating runs; the file is
in the page cache (a cold cache would favour the one pass more: one read from
the disk instead of two). On a shared machine compare the ratios only.
"""

from __future__ import annotations

import gzip
import hashlib
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

N_ROWS = 10**6
REPEATS = 7
_BLOCK = 1 << 22


def _write(path):
    import numpy as np

    rng = np.random.default_rng(3)
    g = rng.normal(0.0, 0.05, (N_ROWS, 3))
    t = np.arange(N_ROWS) * 0.01
    with open(path, "w", encoding="ascii") as f:
        f.write("t [s],gx [deg/s],gy [deg/s],gz [deg/s]\n")
        for start in range(0, N_ROWS, 100_000):
            block = np.column_stack([t[start:start + 100_000], g[start:start + 100_000]])
            f.write("\n".join(",".join(repr(float(v)) for v in row) for row in block) + "\n")


def _pandas(path):
    import numpy as np
    import pandas as pd

    return pd.read_csv(path, header=None, skiprows=1, usecols=[0, 1, 2, 3],
                       dtype={i: np.float64 for i in range(4)}, engine="c", compression="infer")


def _second_pass(path, nfields=4):
    """The former second pass: hash the bytes on disk, count delimiters and newlines per block (numpy)."""
    import numpy as np

    digest = hashlib.sha256()
    scratch = np.empty(_BLOCK, dtype=bool)
    with open(path, "rb") as raw:
        class Hashing:
            def read(self, n=-1):
                data = raw.read(n)
                digest.update(data)
                return data

        f = gzip.GzipFile(fileobj=Hashing(), mode="rb") if path.suffix == ".gz" else Hashing()
        f.read(1 << 16)  # (the header line, in the former code a readline)
        ragged = False
        while block := f.read(_BLOCK):
            arr = np.frombuffer(block, dtype=np.uint8)
            eq = scratch[: arr.size]
            lines = int(np.count_nonzero(np.equal(arr, 10, out=eq)))
            delims = int(np.count_nonzero(np.equal(arr, 44, out=eq)))
            ragged |= delims != (nfields - 1) * lines
    return digest.hexdigest(), ragged


def _two_passes(path):
    _pandas(path)
    return _second_pass(path)


def _stats(values):
    return f"min {min(values):6.3f} s, median {statistics.median(values):6.3f} s"


def main():
    from gyrolab.io import read_imu_log

    tmp = Path(tempfile.mkdtemp(prefix="gyrolab-bench-read-"))
    try:
        csv = tmp / "log.csv"
        _write(csv)
        gz = tmp / "log.csv.gz"
        with open(csv, "rb") as src, gzip.open(gz, "wb", compresslevel=6) as dst:
            shutil.copyfileobj(src, dst)
        print(f"{N_ROWS:.0e} rows x 4 columns: CSV {csv.stat().st_size / 1e6:.0f} MB, .gz {gz.stat().st_size / 1e6:.0f} MB; "
              f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
        for path in (csv, gz):
            assert read_imu_log(path).sha256 == _second_pass(path)[0]  # the same hash either way
            times = {"one pass (read_imu_log)": [], "two passes (before)": [], "pandas alone": []}
            for _ in range(REPEATS):
                for label, fn in (("one pass (read_imu_log)", read_imu_log), ("two passes (before)", _two_passes),
                                  ("pandas alone", _pandas)):
                    t0 = time.perf_counter()
                    fn(path)
                    times[label].append(time.perf_counter() - t0)
            one, two, floor = (times[k] for k in times)
            print(f"{path.name:11s} one pass {_stats(one)}; two passes {_stats(two)}; pandas alone {_stats(floor)}")
            print(f"{'':11s} two passes / one pass = {min(two) / min(one):.2f} (min), "
                  f"{statistics.median(two) / statistics.median(one):.2f} (median); "
                  f"one pass / pandas alone = {min(one) / min(floor):.2f} (min)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()

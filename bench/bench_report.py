"""Cold `make report` against its floor, in one run, and where the time goes.

The floor: as many notebooks as the report has, each of which only imports
numpy and matplotlib and saves one figure, each executed by papermill and
rendered to HTML by nbconvert in a process of its own (what
``python -m gyrolab.report run`` does for a real notebook). The report: a cold
`make -j1 report` into a temporary report folder (REPORT_DIR=...), the ratio the
project aims to keep <= 1.5x. The floor and the serial build run back to back,
REPEATS times (``GYROLAB_BENCH_REPEATS``, default 3), so that each ratio compares
two measurements taken under the same load; the ratio is given as min and
median over the repeats, with the load average at each, and also in CPU time (of
every process each build waited for: kernels, papermill, nbconvert), which other
processes on a shared machine disturb much less than wall time. Then one cold
`make -j2 report`, a second `make report` that finds nothing to do, and each
notebook's own time from make's log of the serial runs (median), so a slow one
shows.
"""

from __future__ import annotations

import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_notebook

from gyrolab import paths
from gyrolab.report import REPORT_NOTEBOOKS

#: One process per notebook: execute with papermill, render with nbconvert, as the report does.
_FLOOR_RUN = """
import sys
import nbformat, papermill
from nbconvert import HTMLExporter
src, out = sys.argv[1], sys.argv[2]
papermill.execute_notebook(src, out + ".ipynb", progress_bar=False, kernel_name="python3", cwd=sys.argv[3])
body, _ = HTMLExporter(template_name="lab").from_notebook_node(nbformat.read(out + ".ipynb", as_version=4))
open(out + ".html", "w", encoding="utf-8").write(body)
"""


def _floor_notebook(path):
    nb = new_notebook(
        cells=[
            new_code_cell(
                "import numpy as np\nimport matplotlib.pyplot as plt\n"
                "x = np.linspace(0, 1, 100)\nfig, ax = plt.subplots()\nax.plot(x, np.sin(x))\n"
                "fig.savefig('floor.png')\nplt.show()"
            )
        ]
    )
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, path)


def _cpu():
    use = resource.getrusage(resource.RUSAGE_CHILDREN)
    return use.ru_utime + use.ru_stime


def _time(cmd, **kw):
    """Run `cmd`; its wall time, its output, and the CPU time of it and all it waited for [s]."""
    start, cpu = time.perf_counter(), _cpu()
    done = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw)
    if done.returncode:
        tail = "\n".join(done.stdout.splitlines()[-30:])
        raise SystemExit(f"{' '.join(cmd)} failed (exit {done.returncode}); its last lines:\n{tail}")
    return time.perf_counter() - start, done.stdout, _cpu() - cpu


def _floor(nb, tmp, n):
    """Wall and CPU time of the n floor notebooks, one process each."""
    runs = [_time([sys.executable, "-c", _FLOOR_RUN, str(nb), str(tmp / f"out{i}"), str(tmp)]) for i in range(n)]
    return sum(r[0] for r in runs), sum(r[2] for r in runs)


def _load():
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def _per_notebook(log):
    """(folder name, notebook, seconds) per notebook, from gyrolab.report's own timing lines."""
    out = []
    for line in log.splitlines():
        m = re.match(r"gyrolab report: notebooks/(\S+) -> (\S+) \(([\d.]+) s\)", line)
        if m:
            out.append((Path(m.group(2)).name, m.group(1), float(m.group(3))))
    return out


def main():
    n = len(REPORT_NOTEBOOKS)
    repeats = int(os.environ.get("GYROLAB_BENCH_REPEATS", "3"))
    rows, per_nb = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        nb = tmp / "floor.ipynb"
        _floor_notebook(nb)
        for r in range(repeats):
            load = _load()
            floor, floor_cpu = _floor(nb, tmp, n)
            report_dir = tmp / f"report-j1-{r}"
            cold, log, cold_cpu = _time(["make", "-j1", "report", f"REPORT_DIR={report_dir}"], cwd=paths.PROJECT_DIR)
            rows.append((floor, cold, floor_cpu, cold_cpu))
            for name, notebook, t in _per_notebook(log):
                per_nb.setdefault((name, notebook), []).append(t / (floor / n))
            print(f"  repeat {r + 1}/{repeats}: floor {floor:6.1f} s, cold make -j1 report {cold:6.1f} s "
                  f"-> {cold / floor:.2f}x; CPU time {floor_cpu:.1f} s and {cold_cpu:.1f} s -> "
                  f"{cold_cpu / floor_cpu:.2f}x  (load average {load:.1f} -> {_load():.1f})", flush=True)
        cold_j2, *_ = _time(["make", "-j2", "report", f"REPORT_DIR={tmp / 'report-j2'}"], cwd=paths.PROJECT_DIR)
        floor_j2 = statistics.median(f for f, *_ in rows)
        noop, *_ = _time(["make", "report", f"REPORT_DIR={tmp / 'report-j1-0'}"], cwd=paths.PROJECT_DIR)
    ratios = [c / f for f, c, *_ in rows]
    cpu_ratios = [c / f for _, _, f, c in rows]
    floor_med = statistics.median(f for f, *_ in rows)
    print(f"cores: {os.cpu_count()}; notebooks: {n}; repeats: {repeats}")
    print(f"floor  ({n} x papermill + nbconvert HTML, one process each, import numpy+matplotlib, "
          f"one figure): median {floor_med:7.1f} s ({floor_med / n:.1f} s per notebook)")
    print(f"cold make -j1 report / floor, back to back: min {min(ratios):.2f}x, median "
          f"{statistics.median(ratios):.2f}x (aim: <= 1.5x); in CPU time (less sensitive to other "
          f"processes on a shared machine): min {min(cpu_ratios):.2f}x, median {statistics.median(cpu_ratios):.2f}x")
    print(f"cold make -j2 report: {cold_j2:7.1f} s  -> {cold_j2 / floor_j2:.2f}x the median floor")
    print(f"second make report (nothing changed): {noop:.2f} s")
    print("per notebook, serial runs (gyrolab.report's own timing), median over the repeats:")
    for (name, notebook), xs in per_nb.items():
        print(f"  {name:<12} {notebook:<26} {statistics.median(xs):5.2f}x a floor notebook")

"""Cold `make report` against its floor, and where the time goes.

The floor: as many notebooks as the report has, each of which only imports
numpy and matplotlib and saves one figure, each executed by papermill and
rendered to HTML by nbconvert in a process of its own (what
``python -m gyrolab.report run`` does for a real notebook). The report: a cold
`make report` into a temporary report folder (REPORT_DIR=...), serially (-j1,
the ratio the project aims to keep <= 1.5x) and with -j2. Then each notebook's
own time, from make's log of the serial run, so a slow one shows.
"""

from __future__ import annotations

import os
import re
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


def _time(cmd, **kw):
    start = time.perf_counter()
    done = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw)
    if done.returncode:
        tail = "\n".join(done.stdout.splitlines()[-30:])
        raise SystemExit(f"{' '.join(cmd)} failed (exit {done.returncode}); its last lines:\n{tail}")
    return time.perf_counter() - start, done.stdout


def main():
    n = len(REPORT_NOTEBOOKS)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        nb = tmp / "floor.ipynb"
        _floor_notebook(nb)
        floor = sum(_time([sys.executable, "-c", _FLOOR_RUN, str(nb), str(tmp / f"out{i}"), str(tmp)])[0]
                    for i in range(n))
        cold, logs = {}, {}
        for jobs in (1, 2):
            report_dir = tmp / f"report-j{jobs}"
            cold[jobs], logs[jobs] = _time(
                ["make", f"-j{jobs}", "report", f"REPORT_DIR={report_dir}"], cwd=paths.PROJECT_DIR
            )
        noop, _ = _time(["make", "report", f"REPORT_DIR={tmp / 'report-j1'}"], cwd=paths.PROJECT_DIR)
    print(f"cores: {os.cpu_count()}; notebooks: {n}")
    print(f"floor  ({n} x papermill + nbconvert HTML, one process each, import numpy+matplotlib, "
          f"one figure): {floor:7.1f} s ({floor / n:.1f} s per notebook)")
    for jobs, t in cold.items():
        print(f"cold make -j{jobs} report: {t:7.1f} s  -> {t / floor:.2f}x the floor"
              + (" (aim: <= 1.5x)" if jobs == 1 else ""))
    print(f"second make report (nothing changed): {noop:.2f} s")
    print("per notebook, serial run (gyrolab.report's own timing):")
    for line in logs[1].splitlines():
        m = re.match(r"gyrolab report: notebooks/(\S+) -> (\S+) \(([\d.]+) s\)", line)
        if m:
            print(f"  {Path(m.group(2)).name:<12} {m.group(1):<26} {float(m.group(3)):6.1f} s"
                  f"  ({float(m.group(3)) / (floor / n):.2f}x a floor notebook)")

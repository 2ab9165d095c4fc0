"""Cold `make report` against the kernel start-up floor.

The floor: papermill executing as many notebooks as the report has, each of
which only imports numpy and matplotlib and draws one plot. The report: a cold
`make report` into a temporary report folder (REPORT_DIR=...), the same number
of notebooks, serially (-j1) and with -j2.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_notebook

from gyrolab import paths
from gyrolab.report import REPORT_NOTEBOOKS


def _floor_notebook(path):
    nb = new_notebook(
        cells=[
            new_code_cell(
                "import numpy as np\nimport matplotlib.pyplot as plt\n"
                "x = np.linspace(0, 1, 100)\nplt.plot(x, np.sin(x))\nplt.show()"
            )
        ]
    )
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, path)


def _time(cmd, **kw):
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, **kw)
    return time.perf_counter() - start


def main():
    n = len(REPORT_NOTEBOOKS)
    papermill = Path(sys.executable).with_name("papermill")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        nb = tmp / "floor.ipynb"
        _floor_notebook(nb)
        floor = sum(_time([str(papermill), str(nb), str(tmp / f"out{i}.ipynb")]) for i in range(n))
        cold = {}
        for jobs in (1, 2):
            report_dir = tmp / f"report-j{jobs}"
            cold[jobs] = _time(
                ["make", f"-j{jobs}", "report", f"REPORT_DIR={report_dir}"], cwd=paths.PROJECT_DIR
            )
        noop = _time(["make", "report", f"REPORT_DIR={tmp / 'report-j1'}"], cwd=paths.PROJECT_DIR)
    print(f"cores: {os.cpu_count()}; notebooks: {n}")
    print(f"floor  (papermill x{n}, import numpy+matplotlib, one plot): {floor:7.1f} s")
    for jobs, t in cold.items():
        print(f"cold make -j{jobs} report: {t:7.1f} s  -> {t / floor:.2f}x the floor (aim: <= 1.5x)")
    print(f"second make report (nothing changed): {noop:.2f} s")

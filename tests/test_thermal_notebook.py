"""notebooks/thermal.ipynb as its reader sees it: the parameters cell, the executed notebook's outputs and page,
and the claims its prose makes about the heater run.

The run here sets ``axis = "z"`` (tests/test_thermal_experiment.py runs the defaults and checks the values file),
so that a parameter other than the default reaches the figures and the captions. The heater's switch-off time
is read from data/params/thermal.json with the json module, not from gyrolab.experiments, which builds the log.
"""

from __future__ import annotations

import ast
import json
import re

import numpy as np
import pytest

from gyrolab import paths
from gyrolab.allan.dynamic import dynamic_allan_deviation
from gyrolab.report import load_values, run_notebook
from gyrolab.thermal import fit_thermal
from gyrolab.thermal_log import read_thermal_log

NOTEBOOK = paths.NOTEBOOK_DIR / "thermal.ipynb"
PARAMS = json.loads((paths.DATA_DIR / "params" / "thermal.json").read_text(encoding="utf-8"))
#: TeX in a markdown cell: a display formula $$...$$ or an inline $...$ (no "$" inside either).
TEX = re.compile(r"\$\$[^$]+\$\$|\$[^$\n]+\$")


def _source(cell):
    return "".join(cell["source"])


def test_the_parameters_cell_holds_plain_literals_each_with_its_unit():
    nb = json.loads(NOTEBOOK.read_text(encoding="utf-8"))
    first = nb["cells"][1]
    assert first["cell_type"] == "code" and "parameters" in first["metadata"].get("tags", [])
    lines = [line for line in _source(first).splitlines() if line.strip()]
    names = []
    for line in lines:
        code, sep, comment = line.partition("  # ")
        assert sep, f"no comment saying what {line!r} is"
        assert re.search(r"\[[^\]]+\]", comment), f"no [unit] or [kind] in the comment of {line!r}"
        (statement,) = ast.parse(code).body
        assert isinstance(statement, ast.Assign), line
        ast.literal_eval(statement.value)  # papermill and the reader replace a literal, never an expression
        names.append(statement.targets[0].id)
    assert "out_dir" in names and "log" in names


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    """The notebook run by papermill on the z axis: (executed notebook, values, page HTML)."""
    out = run_notebook(NOTEBOOK, tmp_path_factory.mktemp("report") / "thermal", {"axis": "z"}, progress=False)
    nb = json.loads((out / "thermal.ipynb").read_text(encoding="utf-8"))
    return nb, load_values(out / "thermal.values.json"), (out / "thermal.html").read_text(encoding="utf-8")


@pytest.mark.notebook
def test_the_reader_sees_no_warning_no_file_list_and_every_figure_once(executed):
    nb, values, _ = executed
    pngs = 0
    for i, cell in enumerate(nb["cells"]):
        for out in cell.get("outputs", []):
            # a library's warning, numpy's "invalid value" included, reaches the reader as a stderr stream
            assert out["output_type"] != "error", (i, out.get("ename"))
            assert not (out["output_type"] == "stream" and out["name"] == "stderr"), (i, "".join(out["text"]))
            text = "".join(out.get("data", {}).get("text/plain", ""))
            assert "PosixPath(" not in text, (i, text)  # the files show_figure/save_values wrote are not for the reader
            pngs += "image/png" in out.get("data", {})
    assert pngs == len(values["figures"]) == 4
    assert "the z axis" in values["captions"]["thermal_davar"]  # the parameter reached the captions


@pytest.mark.notebook
def test_every_formula_is_mathml_on_the_page(executed):
    nb, _, html = executed
    formulas = [tex for cell in nb["cells"] if cell["cell_type"] == "markdown" for tex in TEX.findall(_source(cell))]
    assert len(formulas) >= 2  # eq. 3 and the bias polynomial at least
    assert html.count("<math") == len(formulas)
    shown = re.sub(r"<annotation[^>]*>.*?</annotation>", "", html, flags=re.S)  # MathML may keep its TeX source
    for tex in formulas:
        assert tex not in shown, tex


def test_the_heat_maps_prose_holds_on_every_axis():
    """The notebook says: at the longest tau the raw windows are brightest around the heater's switch-off, and
    with bias(T) removed those windows come down. Down means by 10x at least: the raw windows there hold a drift of
    0.2-0.3 deg/s over the window, the compensated ones the bias wander, 0.664 B = 0.0037 deg/s for B = 20 deg/h."""
    off = PARAMS["temperature"]["heater_off_s"]  # [s]
    tlog = read_thermal_log(paths.RAW_DIR / "thermal.csv")
    log, temperature = tlog.log, tlog.temperature
    fit = fit_thermal(temperature, log.gyro, dt=log.dt)
    compensated = fit.compensate(log.gyro, temperature)
    for axis in ("x", "y", "z"):
        raw = dynamic_allan_deviation(log.gyro[axis], log.dt, 600.0, 150.0)  # the notebook's defaults [s]
        comp = dynamic_allan_deviation(compensated[axis], log.dt, 600.0, 150.0)
        brightest = int(np.argmax(raw.deviation[:, -1]))
        assert abs(raw.time[brightest] - off) < raw.window / 2, (axis, raw.time[brightest])  # the window holds it
        assert comp.deviation[brightest, -1] < raw.deviation[brightest, -1] / 10, axis

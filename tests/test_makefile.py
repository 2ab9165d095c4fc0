"""The make graph is the report's graph: every raw log and the tuning each notebook reads, and its fixed parameters."""

from __future__ import annotations

import json
import re
import shutil
import subprocess

import papermill as pm
import pytest

from gyrolab import paths
from gyrolab.report import REPORT_NOTEBOOKS

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="needs make")

TUNING = "reports/tuning/tuning.values.json"


def _rules():
    """Target name -> (prerequisites, recipe text) from make's database."""
    db = subprocess.run(
        ["make", "-pqR", "-f", "Makefile", "REPORT_DIR=reports"],
        cwd=paths.PROJECT_DIR, capture_output=True, text=True, check=False,
    ).stdout
    rules, current = {}, None
    for line in db.splitlines():
        m = re.match(r"^reports/(\w+)/\1\.values\.json: (.*)$", line)
        if m:
            current = m.group(1)
            rules[current] = (m.group(2).split(), [])
        elif current and line.startswith("\t"):
            rules[current][1].append(line)
        elif current and not line.strip():
            current = None
    return {name: (prereq, "\n".join(recipe)) for name, (prereq, recipe) in rules.items()}


def test_every_default_input_is_a_prerequisite():
    rules = _rules()
    assert set(rules) == {e.name for e in REPORT_NOTEBOOKS}
    for entry in REPORT_NOTEBOOKS:
        prereq, _ = rules[entry.name]
        params = pm.inspect_notebook(str(paths.NOTEBOOK_DIR / entry.notebook))
        inputs = [json.loads(p["default"]) for p in params.values()
                  if p["default"].startswith(('"data/raw/', '"reports/'))]
        assert inputs, f"{entry.notebook} reads no raw log?"
        for path in inputs:
            assert path in prereq, f"{entry.notebook} reads {path} but make does not know"
        assert f"notebooks/{entry.notebook}" in prereq


def test_the_tuning_node_comes_first_and_the_filtering_notebooks_read_it():
    rules = _rules()
    assert REPORT_NOTEBOOKS[0].name == "tuning"
    assert "data/raw/static_long.csv" in rules["tuning"][0]
    readers = [e for e in REPORT_NOTEBOOKS
               if "tuning" in pm.inspect_notebook(str(paths.NOTEBOOK_DIR / e.notebook))]
    assert {e.name for e in readers} == {"walkthrough", "fig2", "fig3", "fig4", "fig5"}
    for entry in readers:
        prereq, recipe = rules[entry.name]
        assert TUNING in prereq
        # the recipe hands the notebook this report's tuning, not the parameter's default
        assert f"-p tuning {TUNING}" in recipe


def test_fixed_parameters_are_in_the_recipes():
    rules = _rules()
    for entry in REPORT_NOTEBOOKS:
        _, recipe = rules[entry.name]
        for key, value in entry.parameters.items():
            assert f"-p {key} {value}" in recipe, (entry.name, recipe)
    # Figs 4 and 5: one notebook, two phases
    assert {e.notebook for e in REPORT_NOTEBOOKS if e.name in ("fig4", "fig5")} == {"rate_table.ipynb"}
    assert [e.parameters["phase"] for e in REPORT_NOTEBOOKS if e.name in ("fig4", "fig5")] == ["ramp", "constant"]


def test_the_thermal_log_feeds_the_thermal_node_and_the_walkthrough():
    """Both files of the heater run (the meta file holds the sensors' constants and the truth), for the thermal
    node and for the walkthrough's temperature section; the thermal node filters nothing, so reads no tuning."""
    rules = _rules()
    thermal_log = {"data/raw/thermal.csv", "data/raw/thermal.meta.json"}
    for name in ("thermal", "walkthrough"):
        assert thermal_log <= set(rules[name][0]), name
    assert TUNING not in rules["thermal"][0]
    assert [e.notebook for e in REPORT_NOTEBOOKS if e.name == "thermal"] == ["thermal.ipynb"]

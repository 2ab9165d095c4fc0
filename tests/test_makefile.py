"""The make graph knows every raw log each notebook reads, so a changed log re-runs it."""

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


def _prerequisites():
    db = subprocess.run(
        ["make", "-pqR", "-f", "Makefile", "REPORT_DIR=reports"],
        cwd=paths.PROJECT_DIR, capture_output=True, text=True, check=False,
    ).stdout
    rules = {}
    for line in db.splitlines():
        m = re.match(r"^reports/(\w+)/\1\.values\.json: (.*)$", line)
        if m:
            rules[m.group(1)] = m.group(2).split()
    return rules


def test_every_default_log_is_a_prerequisite():
    rules = _prerequisites()
    assert set(rules) == {name for name, _ in REPORT_NOTEBOOKS}
    for name, notebook in REPORT_NOTEBOOKS:
        params = pm.inspect_notebook(str(paths.NOTEBOOK_DIR / notebook))
        logs = [json.loads(p["default"]) for p in params.values()
                if p["default"].startswith('"data/raw/')]
        assert logs, f"{notebook} reads no raw log?"
        for log in logs:
            assert log in rules[name], f"{notebook} reads {log} but make does not know"
        assert f"notebooks/{notebook}" in rules[name]

"""The report machinery: values files, atomic notebook runs, the index page."""

from __future__ import annotations

import json

import nbformat
import numpy as np
import pytest
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

from gyrolab import GyrolabError
from gyrolab.report import NotebookFailed, build_index, load_values, run_notebook, save_values


def _notebook(path, body):
    params = new_code_cell('out_dir = "unused"  # output folder\nfail = False  # raise in cell 2')
    params.metadata["tags"] = ["parameters"]
    nb = new_notebook(
        cells=[
            new_markdown_cell("# A tiny notebook"),
            params,
            new_code_cell(body),
        ]
    )
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, path)
    return path


BODY = """
from gyrolab.report import save_values
if fail:
    raise RuntimeError("asked to fail")
save_values(out_dir, "tiny", {"title": "Tiny", "quoted": {"answer": 42}, "figures": []})
"""


def test_values_file_is_deterministic_and_plain(tmp_path):
    values = {"b": np.float64(0.1), "a": np.arange(3), "t": {"x": np.int64(2)}}
    p1 = save_values(tmp_path / "one", "v", values)
    p2 = save_values(tmp_path / "two", "v", values)
    assert p1.read_bytes() == p2.read_bytes()
    assert load_values(p1) == {"a": [0, 1, 2], "b": 0.1, "t": {"x": 2}}
    # keys are sorted so that dict order cannot change the bytes
    assert list(json.loads(p1.read_text())) == ["a", "b", "t"]


def test_values_refuse_nan(tmp_path):
    with pytest.raises(GyrolabError, match="NaN"):
        save_values(tmp_path, "v", {"x": float("nan")})


def test_failed_notebook_keeps_previous_output(tmp_path):
    nb = _notebook(tmp_path / "tiny.ipynb", BODY)
    out = tmp_path / "report" / "tiny"
    run_notebook(nb, out, progress=False)
    values = out / "tiny.values.json"
    html = out / "tiny.html"
    assert load_values(values)["quoted"] == {"answer": 42}
    assert "Traceback" not in html.read_text()
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    with pytest.raises(NotebookFailed, match=r"failed in cell 3 \(which starts `from gyrolab.report import save_values`\): RuntimeError: asked to fail") as info:
        run_notebook(nb, out, {"fail": True}, progress=False)
    # the cell's traceback comes along, without terminal colour codes
    assert 'raise RuntimeError("asked to fail")' in info.value.traceback
    assert "\x1b[" not in info.value.traceback
    # the previous good output is intact, file for file
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    failed = out.with_name("tiny.failed.ipynb")
    assert "asked to fail" in failed.read_text()
    # no staging folders left behind
    assert sorted(p.name for p in out.parent.iterdir()) == ["tiny", "tiny.failed.ipynb"]


def test_executed_notebook_has_no_timing_metadata(tmp_path):
    nb = _notebook(tmp_path / "tiny.ipynb", BODY)
    out = run_notebook(nb, tmp_path / "r" / "tiny", progress=False)
    text = (out / "tiny.ipynb").read_text()
    assert "start_time" not in text and "duration" not in text


def test_index_links_figures_and_tables(tmp_path):
    save_values(
        tmp_path / "fig1",
        "fig1",
        {
            "title": "Fig. 1",
            "caption": "A caption",
            "figures": ["fig1"],
            "tables": {"Errors": {"columns": ["what", "rmse [deg/s]"], "rows": [["raw", 0.5]]}},
            "quoted": {"samples": 1000},
        },
    )
    page = build_index(tmp_path, ["fig1"]).read_text()
    assert "<img src='fig1/fig1.png'" in page
    assert "href='fig1/fig1.html'" in page
    assert "<td>raw</td><td>0.5</td>" in page
    assert "samples: 1000" in page


def test_index_without_outputs_says_what_to_do(tmp_path):
    with pytest.raises(GyrolabError, match="make report"):
        build_index(tmp_path)


def test_rebuild_is_byte_identical(tmp_path):
    body = BODY + """
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
from gyrolab.plotting import save_figure
fig, ax = plt.subplots()
ax.plot([0, 1, 2], [1, 0, 1])
paths = save_figure(fig, out_dir, "tiny")
"""
    nb = _notebook(tmp_path / "tiny.ipynb", body)
    out = tmp_path / "report" / "tiny"
    run_notebook(nb, out, progress=False)
    first = {p.name: p.read_bytes() for p in out.iterdir()}
    run_notebook(nb, out, progress=False)
    second = {p.name: p.read_bytes() for p in out.iterdir()}
    assert sorted(first) == ["tiny.html", "tiny.ipynb", "tiny.png", "tiny.svg", "tiny.values.json"]
    assert first == second
    # the executed notebook shows the final folder, not the staging one
    assert ".staging" not in first["tiny.ipynb"].decode()

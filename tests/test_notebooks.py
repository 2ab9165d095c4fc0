"""Every report notebook executed end to end through papermill, and the report built.

The report is built once into a temporary folder (module fixture); each test then
checks what one notebook produced: its figures, its values within the ranges the
experiments' parameters imply, its HTML. A notebook that raises fails the build
with the cell's traceback (NotebookFailed carries the cell and the error).
"""

from __future__ import annotations

import json

import nbformat
import pytest

from gyrolab import paths
from gyrolab.report import REPORT_NOTEBOOKS, NotebookFailed, build, load_values

pytestmark = pytest.mark.notebook

# Small parameters where a notebook has a cost knob; the logs are the committed ones.
SMALL = {"walkthrough": {"replicates": 60, "q_sweep_decades": [-8, -5, -2]},
         "fig3": {"per_decade": 5}, "fig4": {"q_sweep_decades": [-7, -4, -1]},
         "fig5": {"q_sweep_decades": [-7, -4, -1]}}


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    try:
        build(out, SMALL, progress=False)
    except NotebookFailed as exc:  # show the cell's traceback, not only its last line
        pytest.fail(f"{exc}\n{exc.traceback}", pytrace=False)
    return out


def values(report, name):
    return load_values(report / name / f"{name}.values.json")


@pytest.mark.parametrize("name,notebook", REPORT_NOTEBOOKS)
def test_notebook_outputs(report, name, notebook):
    v = values(report, name)
    assert v["title"]
    for fig in v.get("figures", []):
        for suffix in ("png", "svg"):
            path = report / name / f"{fig}.{suffix}"
            assert path.stat().st_size > 1000, path
    html = (report / name / f"{name}.html").read_text()
    assert "Traceback" not in html
    executed = nbformat.read(report / name / f"{name}.ipynb", as_version=4)
    assert any(c.get("outputs") for c in executed.cells if c.cell_type == "code")


def test_index_links_every_notebook(report):
    page = (report / "index.html").read_text()
    for name, _ in REPORT_NOTEBOOKS:
        assert f"href='{name}/{name}.html'" in page


def test_fig1_quotes_the_zero_offset(report):
    q = values(report, "fig1")["quoted"]
    assert q["samples"] == 1000 and q["dt [s]"] == pytest.approx(0.1)
    # the simulated x bias is -3.34 deg/s plus bias instability; J must be near it
    assert -3.6 < q["zero-offset J [deg/s]"] < -3.1
    # N = 0.6 deg/sqrt(h) = 0.01 deg/s/sqrt(Hz) at dt = 0.1 s: per-sample std ~0.032 deg/s
    assert 0.02 < q["std of S [deg/s]"] < 0.05


def test_fig2_filter_lowers_the_noise(report):
    q = values(report, "fig2")["quoted"]
    assert q["std after [deg/s]"] < 0.5 * q["std before [deg/s]"]
    assert 0 < q["steady gain"] < 1


def test_fig4_filter_lag_is_reported(report):
    v = values(report, "fig4")
    rows = {r[0]: r for r in v["tables"]["Error against the commanded rate"]["rows"]}
    lag = v["tables"]["Error against the commanded rate"]["columns"].index("lag [s]")
    # the static Q makes the filter lag the ramp by far more than the table Q does
    assert rows["+ Kalman, static Q"][lag] > 5 * rows["+ Kalman, table Q"][lag]
    # the offline smoother has (almost) no lag
    assert rows["+ RTS smoother, table Q"][lag] < 0.1


def test_notebooks_committed_clean():
    for path in sorted(paths.NOTEBOOK_DIR.glob("*.ipynb")):
        nb = json.loads(path.read_text())
        first_code = next(c for c in nb["cells"] if c["cell_type"] == "code")
        assert "parameters" in first_code["metadata"].get("tags", []), path
        for cell in nb["cells"]:
            if cell["cell_type"] == "code":
                assert not cell["outputs"] and cell["execution_count"] is None, path

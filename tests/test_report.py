"""The report machinery: values files, atomic notebook runs, the index page."""

from __future__ import annotations

import dataclasses
import json

import nbformat
import numpy as np
import pytest
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

from gyrolab import GyrolabError, InputError, paths
from gyrolab.report import NotebookFailed, build_index, load_values, run_notebook, save_values, table_from_rows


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


def test_a_values_file_is_replaced_in_one_step(tmp_path, monkeypatch):
    # gyrolab.outputs.atomic_file: a write that fails (here the disk, mid-file) leaves the old file whole and no
    # temporary file; a notebook run by hand writes straight into its out_dir, where a reader may be looking
    from pathlib import Path

    path = save_values(tmp_path, "v", {"answer": 1})
    before = path.read_bytes()

    def full_disk(self, text, encoding=None):
        Path.write_bytes(self, text[:3].encode())
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "write_text", full_disk)
    with pytest.raises(OSError, match="No space"):
        save_values(tmp_path, "v", {"answer": 2})
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v.values.json"]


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
    assert "<td>samples</td><td>1000</td>" in page  # a label without a unit: a count
    assert "<figcaption>fig1 (" in page  # no caption given: the file's name


def test_index_shows_quoted_numbers_by_section_in_order_with_units_and_limits(tmp_path):
    from gyrolab.report import Quoted

    quoted = Quoted()
    quoted.section("2. Zero-offset separation (eq. 6)")
    quoted["zero-offset J [deg/s]"] = -3.3
    quoted["std of S [deg/s]"] = 0.033
    quoted.section("5. Noise terms (eq. 14)")
    quoted["GMM fit N [deg/sqrt(h)]"] = 0.6
    quoted["GMM fit N 1-sigma [deg/sqrt(h)]"] = 0.0016
    quoted["GMM fit B 95 % upper limit [deg/h]"] = 4.0
    save_values(tmp_path / "w", "w", {"title": "W", "figures": ["w_1"], "captions": {"w_1": "What it shows."},
                                      "quoted": quoted})
    stored = load_values(tmp_path / "w" / "w.values.json")
    assert list(stored["quoted"]) == sorted(quoted)  # the mapping keeps sorted keys (the same bytes)
    page = build_index(tmp_path, ["w"]).read_text()
    assert "<figcaption>What it shows. (" in page
    first, second = page.index("<h4>2. Zero-offset"), page.index("<h4>5. Noise terms")
    assert first < second
    # stated order, not sorted: J before the std of S; the unit in a column of its own
    zero = page[first:second]
    assert zero.index("<td>zero-offset J</td><td>-3.3</td><td>deg/s</td>") < zero.index("<td>std of S</td>")
    # the uncertainty shares its value's row, an upper limit has a column of its own
    noise = page[second:]
    assert "<th>quantity</th><th>value</th><th>1σ</th><th>95 % upper limit</th><th>unit</th>" in noise
    assert "<td>GMM fit N</td><td>0.6</td><td>0.0016</td><td>&ndash;</td><td>deg/sqrt(h)</td>" in noise
    assert "<td>GMM fit B</td><td>not seen</td><td>&ndash;</td><td>4</td><td>deg/h</td>" in noise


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
import warnings
warnings.warn("shown with the kernel's file for this cell, which names the kernel's process id")
paths  # shown as the cell's result: paths in the run's staging folder, whose name is unique per run
"""
    nb = _notebook(tmp_path / "tiny.ipynb", body)
    out = tmp_path / "report" / "tiny"
    run_notebook(nb, out, progress=False)
    first = {p.name: p.read_bytes() for p in out.iterdir()}
    run_notebook(nb, out, progress=False)
    second = {p.name: p.read_bytes() for p in out.iterdir()}
    # besides the outputs: gyrolab's manifest of them and the folder's build lock (gyrolab.outputs)
    assert sorted(first) == [".gyrolab-build.lock", ".gyrolab-manifest.json", "tiny.html", "tiny.ipynb", "tiny.png",
                             "tiny.svg", "tiny.values.json"]
    assert first == second
    # the executed notebook shows the final folder, not the staging one, in its parameters and outputs
    assert "gyrolab-staging" not in first["tiny.ipynb"].decode()
    assert str(out / "tiny.png") in first["tiny.ipynb"].decode()
    assert "ipykernel/" in first["tiny.ipynb"].decode() and "ipykernel_" not in first["tiny.ipynb"].decode()


# ---------------------------------------------------------------------------
# the tuning node's values file and Allan curve


def _tuning_inputs(log="data/raw/x.csv", axis="y"):
    """A record, its Allan deviation and NNLS fit, and a Tuning of it with set numbers."""
    import dataclasses

    from gyrolab import allan, tuning

    rng = np.random.default_rng(8)
    dt = 0.1
    rate = 0.03 * rng.standard_normal(20_000) + np.cumsum(2e-5 * rng.standard_normal(20_000))
    result = allan.allan_deviation(rate, dt, taus="log")
    fit = allan.fit_noise_terms(result, method="nnls", terms=("N", "B", "K"))
    tuned = dataclasses.replace(tuning.qr_from_fit(fit, result), q=1e-7, r=1e-3, correlation_time=12.5,
                                source="R = N^2/dt, Q = K^2 dt, from a test record", log=log, axis=axis)
    return result, fit, tuned


def test_tuning_round_trips_the_allan_curve_bit_for_bit(tmp_path):
    from gyrolab import allan
    from gyrolab.report import load_tuning, save_tuning

    result, fit, tuning = _tuning_inputs()
    path = save_tuning(tmp_path / "tuning", tuning)
    back = load_tuning(path, axis="y")
    assert back == tuning  # the one Tuning type, written and read back
    assert (back.q, back.r, back.correlation_time, back.source, back.log, back.axis, back.dt) == (
        1e-7, 1e-3, 12.5, tuning.source, "data/raw/x.csv", "y", 0.1)
    stored = load_values(path)["tuning"]
    assert (stored["N"], stored["K"]) == (fit.angle_random_walk, fit.rate_random_walk or 0.0)
    for field in ("tau", "m", "deviation", "ci_low", "ci_high", "edf", "alpha", "n_terms"):
        np.testing.assert_array_equal(getattr(back.allan, field), getattr(result, field), err_msg=field)
    assert back.allan.alpha_source == result.alpha_source
    assert (back.allan.dt, back.allan.n_samples, back.allan.overlapping) == (0.1, 20_000, True)
    # so a re-fit on the stored curve is the fit made on the computed one
    refit = allan.fit_noise_terms(back.allan, method="nnls", terms=("N", "B", "K"))
    assert refit.angle_random_walk == fit.angle_random_walk
    assert back.terms["N"] == fit.angle_random_walk


def test_tuning_of_another_axis_or_a_missing_file_is_refused(tmp_path):
    from gyrolab.report import load_tuning, save_tuning

    result, fit, tuning = _tuning_inputs(log="x.csv", axis="x")
    path = save_tuning(tmp_path / "tuning", dataclasses.replace(tuning, correlation_time=None))
    assert load_tuning(path).correlation_time is None
    with pytest.raises(GyrolabError, match="names no log or no axis"):
        save_tuning(tmp_path / "unnamed", dataclasses.replace(tuning, log=None))
    with pytest.raises(InputError, match=r"the tuning is of the x axis, not z.*-p axis z"):
        load_tuning(path, axis="z")
    with pytest.raises(InputError, match=r"no tuning values file.*make .*notebooks/tuning.ipynb"):
        load_tuning(tmp_path / "elsewhere" / "tuning.values.json")
    save_values(tmp_path / "fig1", "fig1", {"title": "not a tuning"})
    with pytest.raises(InputError, match="not a tuning node's values file"):
        load_tuning(tmp_path / "fig1" / "fig1.values.json")


def test_a_notebook_that_writes_no_values_file_fails_and_keeps_the_old_output(tmp_path):
    nb = _notebook(tmp_path / "tiny.ipynb", BODY)
    out = tmp_path / "report" / "tiny"
    run_notebook(nb, out, progress=False)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    silent = _notebook(tmp_path / "silent.ipynb", "x = 1")
    with pytest.raises(NotebookFailed, match=r"wrote no tiny.values.json"):
        run_notebook(silent, out, progress=False)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


@pytest.mark.notebook
def test_report_on_a_users_log_tunes_on_that_log_first(tmp_path):
    from gyrolab import paper
    from gyrolab.report import build_for_log

    log = paths.RAW_DIR / "static_short.csv"  # any static log will do; this one is 100 s
    index = build_for_log(log, tmp_path / "out", progress=False)
    page = index.read_text()
    for name in ("tuning", "fig1", "fig2", "fig3"):
        assert f"href='{name}/{name}.html'" in page
    # fig2 filters with the Q and R identified on the user's log, not on the project's long log
    expected = paper.filter_tuning(log)
    fig2 = load_values(tmp_path / "out" / "fig2" / "fig2.values.json")["quoted"]
    assert (fig2["Q [(deg/s)^2]"], fig2["R [(deg/s)^2]"]) == (expected.q, expected.r)


def test_table_from_rows_takes_the_first_rows_keys_and_refuses_others():
    rows = [{"term": "N", "value": 0.6}, {"term": "B", "value": None}]
    assert table_from_rows(rows) == {"columns": ["term", "value"], "rows": [["N", 0.6], ["B", None]]}
    with pytest.raises(GyrolabError, match=r"row 1 has the columns \['term', 'unit'\]"):
        table_from_rows([{"term": "N", "value": 0.6}, {"term": "B", "unit": "deg/h"}])
    with pytest.raises(GyrolabError, match="no rows"):
        table_from_rows([])


QUIET_BODY = """
import signal
from gyrolab.report import save_values
# a SIGINT after this cell (jupyter_client's default interrupts every kernel it shuts down) leaves a mark
signal.signal(signal.SIGINT, lambda *_: open(out_dir + "/../interrupted", "w").close())
save_values(out_dir, "tiny", {"title": "Tiny", "quoted": {"answer": 42}, "figures": []})
"""


def test_a_good_run_is_quiet(tmp_path, capfd):
    # a successful build prints no alarm: ipykernel warns of TCP without encryption at every start, and
    # logs "KeyboardInterrupt caught in kernel" when the SIGINT sent before a shutdown lands in a handler
    import glob
    import tempfile

    before = set(glob.glob(f"{tempfile.gettempdir()}/gyrolab-kernel-*"))
    nb = _notebook(tmp_path / "tiny.ipynb", QUIET_BODY)
    run_notebook(nb, tmp_path / "r" / "tiny", progress=False)
    err = capfd.readouterr().err  # the kernel's stderr is this process's
    assert "without encryption" not in err and "KeyboardInterrupt" not in err and "ERROR" not in err, err
    assert not (tmp_path / "r" / "interrupted").exists()  # shut down without an interrupt
    assert set(glob.glob(f"{tempfile.gettempdir()}/gyrolab-kernel-*")) == before  # its sockets' folder removed


def test_a_notebook_page_loads_nothing_from_another_host(tmp_path):
    # the page is read offline: no script or stylesheet from a CDN (nbconvert's lab template loads require.js
    # and MathJax from one), and its math is MathML typeset at build time, none left as TeX
    import re

    body = BODY + '\nfrom IPython.display import Markdown, display\ndisplay(Markdown("shown: $\\\\tau_0$"))\n'
    nb = _notebook(tmp_path / "tiny.ipynb", body)
    book = nbformat.read(nb, as_version=4)
    book.cells[0].source = "# A tiny notebook\n\nThe Allan variance $\\sigma^2(\\tau)$:\n\n$$\\sigma^2 = \\frac{N^2}{\\tau}$$"
    nbformat.write(book, nb)
    out = run_notebook(nb, tmp_path / "r" / "tiny", progress=False)
    page = (out / "tiny.html").read_text()
    assert re.findall(r"<(?:script|link|img|iframe)[^>]*(?:src|href)=['\"]?(?:https?:)?//", page) == []
    assert "<script" not in page  # nothing runs, so nothing can fetch
    assert page.count("<math ") == 3  # two formulas in the Markdown cell, one in the displayed Markdown
    assert "$" not in re.sub(r"<style.*?</style>|<pre>.*?</pre>", "", page, flags=re.S)  # but in the code shown

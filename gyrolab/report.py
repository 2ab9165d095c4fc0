"""Build the HTML report: execute the parameterised notebooks and index them.

Each notebook is executed by papermill into a staging folder, its timing
metadata removed, rendered to HTML, and only then swapped into place, so a
notebook that fails leaves the previous good output where it was. The
notebooks write their figures (PNG and SVG) and the numbers they quote (a
``<name>.values.json`` file, see :func:`save_values`); :func:`build_index` reads
those back into ``index.html``: nothing in the report is typed by hand.

Command line (what ``make report`` calls)::

    python -m gyrolab.report run notebooks/fig3_allan.ipynb reports/fig3 [-p name value ...]
    python -m gyrolab.report index reports

The report is a small graph: ``notebooks/tuning.ipynb`` identifies the long
static log's noise terms and the filter's Q, R and T_c once, a
:class:`gyrolab.tuning.Tuning` (:func:`save_tuning`), and every notebook that
filters reads it back with :func:`load_tuning` from the path in its ``tuning``
parameter.
"""

from __future__ import annotations

import argparse
import base64
import copy
import functools
import io
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from typing import NamedTuple

import numpy as np

from . import mathml, page, paths
from ._lazy import lazy_import
from .errors import GyrolabError, InputError
from .outputs import MANIFEST, OutputFolder, atomic_file, atomic_write_text, build_lock, check_output_folder
from .paths import resolve
from .report_index import Quoted, table_html, table_text, write_index
from .tuning import Tuning

# Loaded when first used (gyrolab._lazy): every notebook kernel imports this module (save_values,
# load_tuning, show_figure) and never loads papermill or nbconvert, which only the runner uses; the
# runner (`python -m gyrolab.report run`, one process per notebook) never loads matplotlib, IPython or
# the paper's pipeline.
nbformat = lazy_import("nbformat")
pm = lazy_import("papermill")
nbconvert = lazy_import("nbconvert")
nbconvert_preprocessors = lazy_import("nbconvert.preprocessors")
traitlets_config = lazy_import("traitlets.config")
traitlets = lazy_import("traitlets")
jinja2 = lazy_import("jinja2")
kernel_managers = lazy_import("jupyter_client.manager")
plt = lazy_import("matplotlib.pyplot")
ipython_display = lazy_import("IPython.display")
allan = lazy_import("gyrolab.allan")  # AllanResult, the format of the tuning node's curve file
plotting = lazy_import("gyrolab.plotting")
paper = lazy_import("gyrolab.paper")

__all__ = [
    "save_values",
    "load_values",
    "show_figure",
    "show_table",
    "table_from_rows",
    "table_html",
    "Quoted",
    "save_tuning",
    "load_tuning",
    "tuning_values_path",
    "run_notebook",
    "old_report_folder",
    "build_index",
    "build",
    "NotebookFailed",
    "REPORT_NOTEBOOKS",
]

class ReportNotebook(NamedTuple):
    """One node of the report: its output folder's name, notebook file and fixed parameters."""

    name: str
    notebook: str
    parameters: dict


#: The notebooks of the report, in the order they run and the index shows
#: them: the tuning first, since the others read its values file. Fig. 4 and
#: Fig. 5 are one notebook run on the two phases of the rate-table log; the
#: thermal node identifies eq. 3's temperature term from the heater run. The
#: Makefile states the same graph (a test checks that they agree).
REPORT_NOTEBOOKS = (
    ReportNotebook("tuning", "tuning.ipynb", {}),
    ReportNotebook("walkthrough", "00-walkthrough.ipynb", {}),
    ReportNotebook("fig1", "fig1_random_before.ipynb", {}),
    ReportNotebook("fig2", "fig2_random_after.ipynb", {}),
    ReportNotebook("fig3", "fig3_allan.ipynb", {}),
    ReportNotebook("fig4", "rate_table.ipynb", {"phase": "ramp"}),
    ReportNotebook("fig5", "rate_table.ipynb", {"phase": "constant"}),
    ReportNotebook("thermal", "thermal.ipynb", {}),
)


class NotebookFailed(GyrolabError):
    """A notebook raised while papermill executed it.

    Attributes
    ----------
    traceback : str
        The failing cell's traceback, as the kernel printed it (colours removed).
    """

    def __init__(self, message, traceback=""):
        super().__init__(message)
        self.traceback = traceback


def _plain(value):
    """Convert numpy scalars and arrays, recursively, into JSON-serialisable values."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        v = float(value)
        if not math.isfinite(v):
            raise GyrolabError(
                f"a quoted value is {v}; a report must not quote NaN or inf: "
                "quote None with a reason instead"
            )
        return v
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, Path):
        return str(value)
    return value


def save_values(out_dir, name, values):
    """Write the numbers a notebook quotes to ``out_dir/<name>.values.json``.

    The report reads this file back; a notebook never has its numbers typed
    into the report by hand. Keys are sorted and floats written with full
    precision, so identical results give identical bytes. The file is replaced
    in one step (:func:`gyrolab.outputs.atomic_write_text`): a reader sees the
    old values or the new ones.

    Parameters
    ----------
    out_dir : str or Path
        The notebook's output folder (its ``out_dir`` parameter); created if missing.
    name : str
        The notebook's short name, e.g. ``"fig3"``.
    values : dict
        JSON-like data: ``title`` and ``caption`` (str), ``figures`` (list of
        file stems written with :func:`gyrolab.plotting.save_figure`),
        ``quoted`` (dict of label -> number or string, shown as a list), and
        ``tables`` (dict of title -> {"columns": [...], "rows": [[...], ...]}).

    Returns
    -------
    Path
        The file written.
    """
    out = resolve(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.values.json"
    if isinstance(values.get("quoted"), Quoted):  # the order the notebook stated them in, for the index
        values = {**values, "quoted_sections": values["quoted"].sections()}
    text = json.dumps(_plain(values), indent=2, sort_keys=True, allow_nan=False) + "\n"
    return atomic_write_text(path, text)


def load_values(path):
    """Read a values file written by :func:`save_values`."""
    return json.loads(Path(path).read_text(encoding="utf-8"))


def tuning_values_path(report_dir):
    """Where the tuning node writes its values file in a report folder."""
    return Path(report_dir) / "tuning" / "tuning.values.json"


def save_tuning(out_dir, tuning):
    """Write the tuning node's values file and its Allan curve (``tuning_allan.csv``).

    Parameters
    ----------
    out_dir : str or Path
        The tuning notebook's output folder.
    tuning : gyrolab.tuning.Tuning
        From :func:`gyrolab.paper.tuning_from_fit` with its ``log`` and
        ``axis``: Q, R, T_c, the fitted terms and the Allan deviation of the
        long log they were fitted to.

    Returns
    -------
    Path
        The values file.

    Raises
    ------
    GyrolabError
        If the tuning does not name its log and axis.
    """
    if tuning.log is None or tuning.axis is None:
        raise GyrolabError("save_tuning: the tuning names no log or no axis; pass log= and axis= to "
                           "gyrolab.paper.tuning_from_fit")
    out = resolve(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    result, axis = tuning.allan, tuning.axis
    with atomic_file(out / "tuning_allan.csv") as tmp:
        result.to_csv(tmp)  # read back bit for bit (AllanResult.read_csv), so a re-fit gives the same numbers
    t_c = tuning.correlation_time
    quoted = Quoted()  # in the order the index shows them
    for label, value in (("Q [(deg/s)^2]", tuning.q), ("R [(deg/s)^2]", tuning.r),
                         ("T_c of the bias-instability stand-in [s]", t_c if t_c is not None else "no B found"),
                         ("dt [s]", tuning.dt), ("log", tuning.log), ("axis", axis)):
        quoted[label] = value
    values = {
        "title": f"Filter tuning: noise terms of the {axis}-axis long static log and the Q, R they give",
        "short": "Tuning",
        "caption": ("The one place the report derives the scalar filter's Q and R: the overlapping Allan "
                    "deviation of the long static log (eq. 13), the efficient-GMM fit of N, B, K and the "
                    "Gauss-Markov candidates (eq. 14, gyrolab.gmm), and Q, R and T_c from them. Figs 2-5 and the walkthrough read these values. "
                    + tuning.source),
        "figures": ["tuning"],
        "captions": {"tuning": "The long static log's Allan deviation with its band, the GMM fit of eq. 14 and each "
                               "fitted term's line. Look for: the fit following the data over the whole tau range; "
                               "N and K set R and Q, B's stand-in adds to Q."},
        "quoted": quoted,
        "tuning": {"q": tuning.q, "r": tuning.r, "t_c": t_c, "N": tuning.terms["N"],
                   "K": tuning.terms.get("K") or 0.0, "dt": tuning.dt, "source": tuning.source,
                   "terms": tuning.terms, "log": tuning.log, "axis": axis, "allan_csv": "tuning_allan.csv",
                   "allan": {"n_samples": result.n_samples, "overlapping": result.overlapping,
                             "confidence": result.confidence}},
    }
    return save_values(out, "tuning", values)


def load_tuning(path, axis=None):
    """Read the tuning node's values file (what figs 2-5 and the walkthrough do).

    Parameters
    ----------
    path : str or Path
        ``reports/tuning/tuning.values.json`` or another report's; relative to
        the project folder or absolute. (To override Q or R, run the tuning
        notebook with its ``q_dps2`` / ``r_dps2`` parameters.)
    axis : str, optional
        The gyro axis the caller filters; refused if the tuning is of another.

    Returns
    -------
    gyrolab.tuning.Tuning
        As the tuning node saved it, its Allan deviation rebuilt from the
        node's CSV bit for bit.

    Raises
    ------
    InputError
        If the file is missing (with the command that writes it), is not a
        tuning node's values file, or tunes another axis than `axis`.
    """
    path = resolve(path)
    if not path.is_file():
        raise InputError(
            "no tuning values file",
            f"run `make {_shown(path)}` (or `python -m gyrolab.report run notebooks/tuning.ipynb "
            f"{_shown(path.parent)}`) first",
            file=path,
        )
    stored = load_values(path).get("tuning")
    if not isinstance(stored, dict):
        raise InputError("not a tuning node's values file (no 'tuning' entry)",
                         "pass the values file notebooks/tuning.ipynb wrote", file=path)
    if axis is not None and axis != stored["axis"]:
        raise InputError(
            f"the tuning is of the {stored['axis']} axis, not {axis}",
            f"run notebooks/tuning.ipynb with `-p axis {axis}` and pass its values file",
            file=path,
        )
    meta = stored["allan"]
    curve = allan.AllanResult.read_csv(path.parent / stored["allan_csv"], dt=stored["dt"],
                                       n_samples=meta["n_samples"], overlapping=meta["overlapping"],
                                       confidence=meta["confidence"])
    return Tuning(
        q=float(stored["q"]), r=float(stored["r"]), correlation_time=stored["t_c"], source=stored["source"],
        terms=dict(stored["terms"]), allan=curve, log=stored["log"], axis=stored["axis"],
    )


def show_figure(fig, out_dir=None, name=None):
    """Lay a notebook's figure out once, save it for the report, and show that PNG.

    A figure with a constrained layout re-solves it at every draw, and a
    notebook's inline backend draws the figure twice more to show it. Here
    the layout is solved once and frozen, the figure is written by
    :func:`gyrolab.plotting.save_figure` (PNG and SVG, reproducible) and the
    notebook shows the PNG just written, at the size the inline backend would
    have shown (the figure's size at 100 dpi). The figure is then closed.

    Parameters
    ----------
    fig : matplotlib Figure
    out_dir : str or Path, optional
        The notebook's output folder; None shows the figure without saving it.
    name : str, optional
        File stem (with `out_dir`): ``out_dir/<name>.png`` and ``.svg``.

    Returns nothing, so that a cell ending with it shows the figure alone (no ``Out:`` line of paths).
    """
    plotting.plain_log_labels(fig)  # before the layout is solved: the labels' sizes are part of it
    engine = fig.get_layout_engine()
    if engine is not None:
        # solved at the resolution the PNG is drawn at: drawing it then reuses the renderer with its
        # measured texts instead of measuring every label again
        shown_dpi = fig.dpi
        fig.set_dpi(plotting.STYLE["savefig.dpi"] if out_dir is not None else shown_dpi)
        engine.execute(fig)
        # keep the positions just solved. No engine at all, not the "none" placeholder: savefig
        # draws a figure that has any engine once more before printing it (PNG and SVG each)
        fig.set_layout_engine(None)
        if fig.get_layout_engine() is not None:  # the caller's rcParams ask for a default engine
            fig.set_layout_engine("none")
        fig.set_dpi(shown_dpi)
    if out_dir is not None:
        png = plotting.save_figure(fig, resolve(out_dir), name)[0].read_bytes()
    else:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", metadata={"Software": None})
        png = buf.getvalue()
    width = round(fig.get_figwidth() * 100)
    plt.close(fig)
    ipython_display.display(ipython_display.Image(png, width=width))


#: The folder ipykernel writes each cell's code to (its process id in the name), as warnings show it.
_KERNEL_FOLDER = re.compile(r"ipykernel_\d+")


def _strip_volatile(nb, staging, out_dir):
    """Remove what changes from run to run: timings, random cell ids, the staging path.

    Papermill records start and end times; nbformat gives cells random ids;
    the injected ``out_dir`` names the staging folder, whose name is unique to
    the run, and so do the outputs that show a path in it (the files
    :func:`show_figure` and :func:`save_values` return); a warning names the
    cell by the kernel's file for it, ``/tmp/ipykernel_<pid>/<hash>.py``. Cell
    ids become their position, the staging path the final output folder as a
    reader should see it (relative to the project when inside it, in the
    injected cell and the outputs alike, so that a build in another clone gives
    the same bytes), and the kernel's folder ``ipykernel`` without the process id.
    """

    shown = _shown(out_dir)

    def stable(text):
        return _KERNEL_FOLDER.sub("ipykernel", text.replace(str(staging), str(shown)))

    nb.metadata.pop("papermill", None)
    for i, cell in enumerate(nb.cells):
        cell.metadata.pop("papermill", None)
        cell.metadata.pop("execution", None)
        cell["id"] = f"cell-{i}"
        if "injected-parameters" in cell.metadata.get("tags", []):
            cell.source = cell.source.replace(str(staging), str(shown))
        for output in cell.get("outputs", []):
            if isinstance(output.get("text"), str):
                output["text"] = stable(output["text"])
            for mime, value in output.get("data", {}).items():
                if mime.startswith("text/") and isinstance(value, str):
                    output["data"][mime] = stable(value)
    return nb


def _shown(path):
    """A path as the report shows it: relative to the project folder when inside it."""
    path = Path(path)
    return path.relative_to(paths.PROJECT_DIR) if path.is_relative_to(paths.PROJECT_DIR) else path


def _failed_cell(executed):
    """Say which cell of the source notebook raised, counted from 1 as Jupyter shows them."""
    nb = nbformat.read(executed, as_version=4)
    added = {"injected-parameters", "papermill-error-cell-tag"}
    source_cells = [c for c in nb.cells if not added & set(c.metadata.get("tags", []))]
    for number, cell in enumerate(source_cells, 1):
        if any(o.get("output_type") == "error" for o in cell.get("outputs", [])):
            first = next((line for line in cell.source.splitlines() if line.strip()), "")
            return f"cell {number} (which starts `{first.strip()[:60]}`)"
    return "an unknown cell"


#: The notebook pages' template: nbconvert's "lab" page without what it would fetch from a CDN
#: (require.js, MathJax, mermaid) or any widget manager; math is MathML already (:mod:`gyrolab.mathml`).
_OFFLINE_TEMPLATE = """{%- extends 'lab/index.html.j2' -%}
{%- block html_head_js -%}{%- endblock html_head_js -%}
{%- block jupyter_widgets -%}{%- endblock jupyter_widgets -%}
{%- block html_head_js_mathjax -%}{%- endblock html_head_js_mathjax -%}
{%- block html_head_js_mermaidjs -%}{%- endblock html_head_js_mermaidjs -%}
{%- block extra_css -%}<style type="text/css">math { font-size: 1.15em; }</style>{%- endblock extra_css -%}
"""


def _with_mathml(nb):
    """A copy of `nb` whose Markdown (cells and ``text/markdown`` outputs) has its math as MathML."""
    nb = copy.deepcopy(nb)
    for cell in nb.cells:
        if cell.cell_type == "markdown":
            cell.source = mathml.markdown_with_mathml(cell.source)
        for output in cell.get("outputs", []):
            if isinstance(output.get("data", {}).get("text/markdown"), str):
                output["data"]["text/markdown"] = mathml.markdown_with_mathml(output["data"]["text/markdown"])
    return nb


def _export_html(nb, path):
    """Render the executed notebook as a page that loads nothing from another host.

    Exercise answers (cells tagged ``answer``) stay out of the page; math is
    typeset at build time as MathML (:mod:`gyrolab.mathml`), and the page has
    no script from a CDN (:data:`_OFFLINE_TEMPLATE`): it reads the same offline.
    """
    config = traitlets_config.Config()
    config.TagRemovePreprocessor.remove_cell_tags = {"answer"}
    config.TagRemovePreprocessor.enabled = True
    exporter = nbconvert.HTMLExporter(
        template_name="lab", config=config, template_file="gyrolab_offline.html.j2",
        extra_loaders=[jinja2.DictLoader({"gyrolab_offline.html.j2": _OFFLINE_TEMPLATE})],
    )
    exporter.register_preprocessor(nbconvert_preprocessors.TagRemovePreprocessor(config=config), enabled=True)
    body, _ = exporter.from_notebook_node(_with_mathml(nb))
    Path(path).write_text(body, encoding="utf-8")


@functools.cache
def _kernel_manager_class():
    """The kernel manager papermill starts each notebook's kernel with: one that keeps a good run quiet.

    Two defaults of jupyter_client make a successful build print alarms. Its kernels talk over TCP on
    the loopback, which ipykernel warns at every start is unencrypted; and it interrupts a kernel
    (SIGINT) before every shutdown request, which ipykernel logs as an error ("KeyboardInterrupt
    caught in kernel") when the signal lands inside a message handler. Here the kernel's channels are
    Unix sockets (IPC transport) in a private folder made for the kernel and removed after it, and a
    kernel is not interrupted when it is shut down: papermill shuts it down after the notebook ran,
    with nothing running to interrupt. A kernel that does not exit on the shutdown request is still
    killed after jupyter_client's wait, and Ctrl-C at the terminal reaches the kernel's process
    group directly.
    """

    class QuietKernelManager(kernel_managers.AsyncKernelManager):
        transport = traitlets.CaselessStrEnum(["tcp", "ipc"], default_value="ipc", config=True)

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            # absolute, so the runner and the kernel (started in the notebook's folder) name the same
            # sockets; short, for the 107-byte limit of a socket's path
            self._socket_dir = tempfile.mkdtemp(prefix="gyrolab-kernel-")
            self.ip = os.path.join(self._socket_dir, "k")

        async def _async_interrupt_kernel(self):
            if not self.shutting_down:
                await super()._async_interrupt_kernel()

        async def _async_cleanup_resources(self, restart=False):
            await super()._async_cleanup_resources(restart=restart)
            if not restart:
                shutil.rmtree(self._socket_dir, ignore_errors=True)

    return QuietKernelManager


def run_notebook(notebook, out_dir, parameters=None, *, name=None, progress=True):
    """Execute one notebook with papermill and publish its outputs atomically.

    The notebook runs with its ``out_dir`` parameter pointing at a staging
    folder of a :class:`gyrolab.outputs.OutputFolder` in `out_dir`, unique to
    the run. On success its files (the executed notebook, timing metadata
    removed, its HTML rendering, the figures and the values file) are swapped
    into `out_dir` as one set, replacing only what gyrolab wrote there before;
    a file of the user's in `out_dir` (a log, notes) is never touched, and one
    under a name gyrolab writes is refused. On failure (an error, an
    interrupt, or no ``<name>.values.json`` written) `out_dir` is left
    untouched, the failed notebook is kept at ``<out_dir>.failed.ipynb`` and
    :class:`NotebookFailed` names the notebook and the cell. A second run on
    the same `out_dir` waits for the first (:func:`gyrolab.outputs.build_lock`).

    Parameters
    ----------
    notebook : str or Path
        The notebook to execute (relative to the project folder, or absolute).
    out_dir : str or Path
        Where its outputs go, e.g. ``reports/fig3``.
    parameters : dict, optional
        Overrides for the notebook's ``parameters`` cell (``out_dir`` is set here).
    name : str, optional
        Output file stem; defaults to `out_dir`'s name.
    progress : bool
        Show papermill's cell progress bar on stderr.

    Returns
    -------
    Path
        `out_dir`, now holding the new outputs.
    """
    notebook = resolve(notebook)
    out_dir = resolve(out_dir)
    name = name or out_dir.name
    if not notebook.is_file():
        raise GyrolabError(f"{notebook}: no such notebook; see REPORT_NOTEBOOKS in gyrolab/report.py")
    failed = out_dir.with_name(out_dir.name + ".failed.ipynb")
    inputs = [notebook] + [Path(v) for v in (parameters or {}).values() if isinstance(v, str) and os.path.isabs(v)]
    # One build of a folder at a time (a second waits); the outputs are staged in a folder unique to
    # this run and swapped in as one set (gyrolab.outputs): only files gyrolab wrote there are replaced.
    with build_lock(out_dir, what=f"the notebook {name}"), \
            OutputFolder(out_dir, writer=f"gyrolab report {name}", inputs=inputs, adopt=_notebook_folder(name)) as tx:
        if not (out_dir / MANIFEST).exists() and not (out_dir / f"{name}.values.json").exists() \
                and old_report_folder(out_dir, name):
            _say(f"note: {_shown(out_dir)}: a report folder from before manifests, without {name}.values.json, "
                 "recognised as gyrolab's by its files: rebuilt")
        staging = tx.staging
        params = dict(parameters or {})
        params["out_dir"] = str(staging)
        executed = staging / f"{name}.ipynb"
        try:
            # One write, at the end (or of the failed notebook, at the error), not papermill's default
            # of the whole notebook, figures included, before and after every cell.
            executed_nb = pm.execute_notebook(
                str(notebook),
                str(executed),
                parameters=params,
                cwd=str(notebook.parent),
                progress_bar=progress,
                kernel_name="python3",
                request_save_on_cell_execute=False,
                kernel_manager_class=_kernel_manager_class(),
            )
        except pm.PapermillExecutionError as exc:
            _keep_failed(executed, failed)
            raise NotebookFailed(
                f"{_shown(notebook)} failed in {_failed_cell(failed)}: {exc.ename}: {exc.evalue}; "
                f"the previous output in {out_dir} is left as it was, "
                f"the failed notebook with its traceback is {failed}",
                traceback=re.sub(r"\x1b\[[0-9;]*m", "", "\n".join(exc.traceback or [])),
            ) from None
        if not (staging / f"{name}.values.json").is_file():
            _keep_failed(executed, failed)
            raise NotebookFailed(
                f"{_shown(notebook)} ran but wrote no {name}.values.json (save_values(out_dir, {name!r}, ...)); "
                f"the previous output in {out_dir} is left as it was, the executed notebook is {failed}"
            )
        nb = _strip_volatile(executed_nb, staging, out_dir)
        nbformat.write(nb, executed)
        _export_html(nb, staging / f"{name}.html")
        if failed.is_file() and not failed.is_symlink():
            failed.unlink()
    return out_dir


def _notebook_folder(name):
    """The adopt test of :class:`gyrolab.outputs.OutputFolder` for a report folder from before manifests.

    A folder with no manifest is gyrolab's when it holds the notebook's
    values file, or (a run that stopped before writing it, or an older
    gyrolab) when :func:`old_report_folder` recognises every file in it.
    """
    def adopt(folder):
        values = Path(folder) / f"{name}.values.json"
        return (values.is_file() and not values.is_symlink()) or old_report_folder(folder, name)
    return adopt


def old_report_folder(folder, name):
    """Whether `folder` is demonstrably a report folder of notebook `name` that gyrolab wrote before manifests.

    It is when it holds the executed notebook ``<name>.ipynb`` (a cell tagged
    ``injected-parameters`` setting ``out_dir``: papermill ran it for
    gyrolab) and every other file is one the report writes, recognised by its
    content: each ``.png`` is embedded in that notebook's outputs (the figures
    are displayed from the bytes saved), each ``.svg`` is a figure's vector
    twin (an SVG beside such a PNG), ``<name>.html`` is the notebook's
    rendering (it embeds the same figures, or is a JupyterLab page when there
    are none), ``<name>.values.json`` is JSON and ``tuning_allan.csv`` has the
    tuning node's header. Any other file, a link, a hard-linked file or a
    sub-folder (gyrolab's own staging folders and lock aside) makes the folder
    not demonstrably gyrolab's: then nothing in it is replaced
    (:func:`gyrolab.outputs.check_output_folder` refuses, in one line).

    Parameters
    ----------
    folder : str or Path
    name : str
        The notebook's output name (``fig3``, ``tuning``, ...).

    Returns
    -------
    bool
    """
    folder = Path(folder)
    try:
        entries = [e for e in os.scandir(folder) if not e.name.startswith(".gyrolab-")]
        if not all(e.is_file(follow_symlinks=False) and e.stat(follow_symlinks=False).st_nlink == 1 for e in entries):
            return False
        files = {e.name for e in entries}
        if f"{name}.ipynb" not in files:
            return False
        nb = json.loads((folder / f"{name}.ipynb").read_text(encoding="utf-8"))
        cells = nb.get("cells", []) if isinstance(nb, dict) else []
        if not any("injected-parameters" in (c.get("metadata", {}).get("tags") or [])
                   and "out_dir" in "".join(c.get("source", "")) for c in cells if isinstance(c, dict)):
            return False
        images = {"".join(data).replace("\n", "") for c in cells if isinstance(c, dict)
                  for o in c.get("outputs", []) or [] if isinstance(o, dict)
                  for data in [(o.get("data") or {}).get("image/png")] if data}
        pngs = {f for f in files if f.endswith(".png")}
        for f in pngs:
            if base64.b64encode((folder / f).read_bytes()).decode() not in images:
                return False
        for f in files - pngs - {f"{name}.ipynb"}:
            head = (folder / f).read_bytes()[: 1 << 16]
            if f.endswith(".svg"):
                ok = f[:-4] + ".png" in pngs and b"<svg" in head
            elif f == f"{name}.html":
                ok = head.lstrip().lower().startswith(b"<!doctype html") and (
                    any(i[:200].encode() in (folder / f).read_bytes() for i in images) or b"jp-Notebook" in head)
            elif f == f"{name}.values.json":
                ok = isinstance(json.loads((folder / f).read_text(encoding="utf-8")), dict)
            elif f == "tuning_allan.csv":
                ok = head.split(b"\n", 1)[0].decode("ascii", "replace").strip() == ",".join(allan.AllanResult.CSV_COLUMNS)
            else:
                ok = False
            if not ok:
                return False
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return True


def _keep_failed(executed, failed):
    """Keep the failed notebook beside its folder (a new file renamed over an old one, never through a link)."""
    if executed.is_file() and not (failed.is_symlink() or failed.is_dir()):
        os.replace(executed, failed)


def table_from_rows(rows):
    """A values-file table from a list of dicts of equal keys (the first row's keys are the columns).

    Parameters
    ----------
    rows : list of dict
        One dict per row, column name -> value (number, string or None).

    Returns
    -------
    dict
        ``{"columns": [...], "rows": [[...], ...]}``, for :func:`show_table` and :func:`save_values`.

    Raises
    ------
    GyrolabError
        If `rows` is empty or a row's keys differ from the first row's.
    """
    if not rows:
        raise GyrolabError("table_from_rows: no rows; a table needs at least one")
    columns = list(rows[0])
    for i, row in enumerate(rows):
        if list(row) != columns:
            raise GyrolabError(f"table_from_rows: row {i} has the columns {list(row)}, the first row {columns}")
    return {"columns": columns, "rows": [list(row.values()) for row in rows]}


def show_table(table):
    """Display a values-file table in a notebook as the report's index shows it (:func:`table_html`).

    Parameters
    ----------
    table : dict
        ``columns``, ``rows`` and optionally ``note``, as for :func:`table_html`.
    """
    ipython_display.display({"text/html": table_html(table), "text/plain": table_text(table)}, raw=True)


_PAPER_INTRO = (
    "Reproduction of <em>Compensation of MEMS gyroscope error based on Kalman filter</em> "
    "(MPU-3050: drift model, zero-offset separation, scalar Kalman filter, Allan variance and the "
    "noise-term fit, static and rate-table tests, Figs 1-5), and eq. 3's temperature term identified from a "
    "simulated heater run, from the raw logs in <code>data/raw</code>. "
    "Every figure links to the executed notebook that drew it; every number comes from that "
    "notebook's values file."
)


def build_index(report_dir, names=None, *, intro=None):
    """Write ``report_dir/index.html`` from the notebooks' values files and figures.

    Parameters
    ----------
    report_dir : str or Path
        The report folder holding one sub-folder per notebook.
    names : sequence of str, optional
        Which sub-folders, in order; default: every one of
        :data:`REPORT_NOTEBOOKS`. Each must hold its values file: a missing one
        is refused, never left out of the page.
    intro : str, optional
        The page's opening paragraph (HTML); default: the paper reproduction's.

    Returns
    -------
    Path
        The index written (atomically: a reader never sees half a page).
    """
    report_dir = resolve(report_dir)
    if names is None:
        names = [e.name for e in REPORT_NOTEBOOKS]
        if not any((report_dir / n / f"{n}.values.json").is_file() for n in names):
            raise GyrolabError(f"{report_dir}: no notebook outputs to index; run `make report` first")
    if not names:
        raise GyrolabError(f"{report_dir}: no notebook outputs to index; run `make report` first")
    missing = [n for n in names if not (report_dir / n / f"{n}.values.json").is_file()]
    if missing:
        # an index without a section would look complete: refused instead
        raise GyrolabError(f"{report_dir / missing[0] / (missing[0] + '.values.json')}: missing, so index.html is "
                           f"not built (notebooks not run: {', '.join(missing)}); run `make report`")
    sections = [(name, load_values(report_dir / name / f"{name}.values.json")) for name in names]
    return write_index(report_dir, sections, intro=intro or _PAPER_INTRO,
                       title="gyrolab report: Compensation of MEMS gyroscope error based on Kalman filter")


def build(report_dir, parameters=None, *, names=None, progress=True, intro=None):
    """Execute the report's notebooks in turn and write the index (what ``gyrolab report`` does).

    Parameters
    ----------
    report_dir : str or Path
        Output folder.
    parameters : dict, optional
        Either one dict of overrides applied to every notebook that declares the
        parameter, or {name: {param: value}} per notebook. Papermill ignores
        nothing silently: overrides for a parameter a notebook does not declare
        are dropped for that notebook only. Each notebook's fixed parameters
        (:data:`REPORT_NOTEBOOKS`) come first, and its ``tuning`` parameter
        points at this report's tuning node.
    names : sequence of str, optional
        Subset of :data:`REPORT_NOTEBOOKS` names to run; a notebook that reads
        the tuning needs "tuning" among them, or its output already in `report_dir`.
    progress : bool
        Show progress on stderr.
    intro : str, optional
        The index page's opening paragraph (HTML).

    Returns
    -------
    Path
        The index page.

    Raises
    ------
    gyrolab.outputs.OutputError
        `report_dir` holds files gyrolab did not write under the names it
        writes, or is not a folder. A second build of the same `report_dir`
        waits for the first (:func:`gyrolab.outputs.build_lock`).
    """
    report_dir = resolve(report_dir)
    with build_lock(report_dir, what="the report", on_wait=_say if progress else None):
        return _build(report_dir, parameters, names, progress, intro)


def _say(message):
    print(f"gyrolab report: {message}", file=sys.stderr, flush=True)


def _build(report_dir, parameters, names, progress, intro):
    selected = [e for e in REPORT_NOTEBOOKS if names is None or e.name in names]
    parameters = parameters or {}
    per_notebook = bool(parameters) and set(parameters) <= {e.name for e in REPORT_NOTEBOOKS}
    for i, entry in enumerate(selected, 1):
        nb_path = paths.NOTEBOOK_DIR / entry.notebook
        declared = set(pm.inspect_notebook(str(nb_path)))
        wanted = parameters.get(entry.name, {}) if per_notebook else parameters
        given = {**entry.parameters, "tuning": str(tuning_values_path(report_dir)), **wanted}
        params = {k: v for k, v in given.items() if k in declared}
        if progress:
            print(f"[{i}/{len(selected)}] {entry.notebook} -> {report_dir / entry.name}", file=sys.stderr, flush=True)
        run_notebook(nb_path, report_dir / entry.name, params, name=entry.name, progress=progress)
    return build_index(report_dir, [e.name for e in selected], intro=intro)


#: The notebooks that apply to any static log (``gyrolab report --log``): the
#: tuning node first, on the same log, since Figs 2 and 3 filter with its Q and R.
STATIC_NOTEBOOKS = ("tuning", "fig1", "fig2", "fig3")


def build_for_log(log, out_dir, *, axis="x", read_options=None, progress=True):
    """The report of the paper's static test (Figs 1-3) on a user's own log.

    What ``gyrolab report --log LOG --out DIR`` does: the log is read once here
    (so a bad log fails with one clear message before any notebook starts),
    then the tuning node identifies its noise terms and Q, R, and the
    static-test notebooks run on it with that tuning and `read_options` passed
    as their ``log_options`` parameter.

    Parameters
    ----------
    log : str or Path
        A static log in any format :func:`gyrolab.io.read_imu_log` reads,
        relative to the working directory or absolute. Never modified.
    out_dir : str or Path
        Report folder (relative to the working directory or absolute).
    axis : str
        Gyro axis: "x", "y", "z" (by position) or a column name.
    read_options : dict, optional
        :func:`gyrolab.io.read_imu_log` keyword arguments (None values dropped).
    progress : bool
        Show progress on stderr.

    Returns
    -------
    Path
        The index page.
    """
    log = Path(log).expanduser().absolute()
    out_dir = Path(out_dir).expanduser().absolute()
    options = {k: v for k, v in (read_options or {}).items() if v is not None}
    check_output_folder(out_dir, inputs=[log])  # e.g. out_dir inside the bag folder read: refused before any write
    paper.load_log(log, **options).rate(axis)  # fail here, clearly, not inside a notebook
    parameters = {"log": str(log), "long_log": str(log), "axis": axis, "log_options": options}
    intro = (
        f"The static-test analysis of <em>Compensation of MEMS gyroscope error based on Kalman filter</em> "
        f"(zero-offset separation, scalar Kalman filter, Allan deviation and noise terms; the paper's Figs 1-3) "
        f"applied to <code>{page.escape(log)}</code>, axis {page.escape(axis)}."
    )
    return build(out_dir, parameters, names=STATIC_NOTEBOOKS, progress=progress, intro=intro)


def _parse_param(text):
    """Notebook parameter values from the command line: JSON literals, else strings."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def main(argv=None):
    """``python -m gyrolab.report``: run one notebook, or write the index."""
    parser = argparse.ArgumentParser(prog="python -m gyrolab.report", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="execute one notebook into an output folder")
    run.add_argument("notebook")
    run.add_argument("out_dir", help="the node's output folder, named as the node (reports/fig3: its values "
                                     "file is fig3.values.json; see REPORT_NOTEBOOKS)")
    run.add_argument("-p", "--parameter", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"))
    run.add_argument("--no-progress", action="store_true")
    index = sub.add_parser("index", help="write index.html from the notebooks' outputs")
    index.add_argument("report_dir")
    locked = sub.add_parser("locked", help="run a command holding the report folder's build lock (make report)")
    locked.add_argument("report_dir")
    locked.add_argument("cmd", nargs=argparse.REMAINDER, help="the command, after --")
    args = parser.parse_args(argv)
    try:
        if args.command == "locked":
            cmd = args.cmd[1:] if args.cmd[:1] == ["--"] else args.cmd
            if not cmd:
                raise GyrolabError("locked: give the command to run after --")
            # a second `make report` in the same clone waits here for the first, then finds it up to date
            with build_lock(resolve(args.report_dir), what="make report", on_wait=_say):
                # close_fds=False: a sub-make keeps the jobserver pipe of a `make -j` above it
                return subprocess.run(cmd, check=False, close_fds=False).returncode
        if args.command == "run":
            params = {k: _parse_param(v) for k, v in args.parameter}
            start = time.perf_counter()
            out = run_notebook(args.notebook, args.out_dir, params, progress=not args.no_progress)
            print(f"gyrolab report: {args.notebook} -> {out} ({time.perf_counter() - start:.1f} s)", file=sys.stderr)
        else:
            print(f"gyrolab report: wrote {build_index(args.report_dir)}", file=sys.stderr)
    except GyrolabError as exc:
        if getattr(exc, "traceback", ""):
            print(exc.traceback, file=sys.stderr)
        print(f"gyrolab report: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        # run_notebook stages its outputs (gyrolab.outputs): an interrupt leaves the previous ones whole
        print("gyrolab report: error: interrupted; previous outputs kept", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())

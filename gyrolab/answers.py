"""Exercise answers that stay closed until the reader opens them, after *Run All* too.

JupyterLab and Notebook 7 show a cell's output again whenever the cell runs,
whatever its ``outputs_hidden`` metadata says, and render a Markdown cell in
full (``source_hidden`` reset) when *Run All* reaches it. An HTML
``<details>`` element is the one fold that every front end keeps closed until
clicked (JupyterLab, Notebook 7, nbconvert's pages, GitHub), so an answer's
text goes inside one: a Markdown answer is written as a ``<details>`` block in
the notebook, and a code answer runs inside :func:`hidden_answer`, which
gathers what the code prints and shows into one closed ``<details>``. The code
itself stays collapsed by the cell's ``source_hidden`` metadata, which running
a cell leaves alone.

Example, a notebook cell tagged ``answer``::

    # Answer 2
    with hidden_answer("Answer 2"):
        print(kalman.steady_state(1e-4, 1e-3))
"""

from __future__ import annotations

import base64
import contextlib

from . import page
from ._lazy import lazy_import

capture = lazy_import("IPython.utils.capture")
ipython_display = lazy_import("IPython.display")

__all__ = ["hidden_answer", "answer_html"]


def answer_html(title, text="", images=(), html_parts=()):
    """One closed ``<details>`` block holding an answer's output.

    Parameters
    ----------
    title : str
        What the closed block shows, e.g. ``"Answer 2"`` (text: escaped here).
    text : str
        What the answer printed (shown as preformatted text, escaped).
    images : sequence of str
        PNG images, base64-encoded, shown after the text.
    html_parts : sequence of str
        Rich outputs already in HTML (a table from :func:`gyrolab.report.show_table`), shown last.

    Returns
    -------
    str
        ``<details><summary>title (click to show)</summary>...</details>``.
    """
    body = [f"<pre>{page.escape(text.rstrip())}</pre>"] if text.strip() else []
    body += [f"<img src='data:image/png;base64,{png}'>" for png in images]
    body += list(html_parts)
    return (f"<details><summary><b>{page.escape(title)}</b> (click to show)</summary>"
            + "".join(body) + "</details>")


@contextlib.contextmanager
def hidden_answer(title):
    """Run a code answer and show what it prints and displays folded in one closed block.

    Everything the body prints (stdout and stderr) and displays (figures, tables)
    is captured; when the body ends, one output is displayed: HTML, the
    :func:`answer_html` block a notebook front end keeps closed until clicked,
    and a plain-text twin (the text and a line per other output) for a
    text-only viewer. An exception in the body propagates as usual, and what was
    printed before it is shown unfolded, with the traceback.

    Parameters
    ----------
    title : str
        The closed block's label, e.g. ``"Answer 2"``.
    """
    cap = capture.capture_output(stdout=True, stderr=True, display=True)
    captured = cap.__enter__()
    try:
        yield
    except BaseException:
        cap.__exit__(None, None, None)
        captured.show()  # unfolded, before the traceback: the reader needs both to mend the answer
        raise
    cap.__exit__(None, None, None)
    text = captured.stdout + captured.stderr
    images, rich, plain = [], [], [text]
    for output in captured.outputs:
        data = output.data
        if "image/png" in data:
            png = data["image/png"]
            images.append(png if isinstance(png, str) else base64.b64encode(png).decode())
            plain.append("[figure]")
        elif "text/html" in data:
            rich.append(data["text/html"])
            plain.append(data.get("text/plain", ""))
        else:
            plain.append(data.get("text/plain", ""))
    ipython_display.display({
        "text/html": answer_html(title, text, images, rich),
        "text/plain": f"{title}:\n" + "\n".join(p.rstrip() for p in plain if p.strip()),
    }, raw=True)

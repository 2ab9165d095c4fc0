"""The report's index page, and the numbers a notebook quotes, kept in the order it states them.

:func:`write_index` turns the notebooks' values files (:func:`gyrolab.report.save_values`)
into ``index.html``: per notebook its title, caption, figures (each with the caption
its notebook gave it), tables, and the numbers it quotes. A notebook records those
numbers in a :class:`Quoted`, section by section, so that the index shows them as
one table per section in the order the notebook presents them, each number with
its unit, uncertainty and upper limit in columns of their own; a values file keeps
``quoted`` as a plain mapping (sorted keys: the same bytes for the same numbers)
and the order beside it in ``quoted_sections``.

Label conventions, read by :func:`quoted_tables`: a label ends with its unit in
brackets (``"zero-offset J [deg/s]"``; no brackets: a pure number or a count); the
1-sigma uncertainty of ``"X [u]"`` is ``"X 1-sigma [u]"``, and a term the fit did
not see is quoted as ``"X 95 % upper limit [u]"``.
"""

from __future__ import annotations

import html
import re

from . import page
from .errors import GyrolabError
from .outputs import OutputFolder

__all__ = ["Quoted", "quoted_tables", "table_html", "table_text", "write_index"]

#: How a label names its companions: the uncertainty and the upper limit of the number it names.
SIGMA, LIMIT = "1-sigma", "95 % upper limit"
_UNIT = re.compile(r"^(.*?)\s*\[([^\[\]]*)\]$")


class Quoted(dict):
    """The numbers a notebook quotes, label -> value, remembering the section each was stated in.

    A dict (read and written as one), plus :meth:`section`, which names the
    section the next labels belong to, and :meth:`sections`, the labels by
    section in the order they were first set. :func:`gyrolab.report.save_values`
    stores the mapping as ``quoted`` and the order as ``quoted_sections``.

    Examples
    --------
    >>> quoted = Quoted()
    >>> quoted.section("2. Zero-offset separation (eq. 6)")
    >>> quoted["zero-offset J [deg/s]"] = -3.34
    >>> quoted.sections()
    [{'title': '2. Zero-offset separation (eq. 6)', 'labels': ['zero-offset J [deg/s]']}]
    """

    def __init__(self):
        super().__init__()
        self._order = []  # (section, label), in the order first set
        self._current = ""

    def section(self, title):
        """Name the section that the labels set from now on belong to."""
        self._current = str(title)

    def __setitem__(self, label, value):
        if label not in self:
            self._order.append((self._current, label))
        super().__setitem__(label, value)

    def sections(self):
        """The labels by section, in the order first set: ``[{"title": str, "labels": [str, ...]}, ...]``."""
        out = []
        for title, label in self._order:
            if label not in self:
                continue
            if not out or out[-1]["title"] != title:
                out.append({"title": title, "labels": []})
            out[-1]["labels"].append(label)
        return out


def _split_unit(label):
    match = _UNIT.match(label)
    return (match.group(1), match.group(2)) if match else (label, None)


def quoted_tables(values):
    """A values file's quoted numbers as tables, one per section, in the order the notebook stated them.

    Parameters
    ----------
    values : dict
        A values file: ``quoted`` (label -> value) and optionally
        ``quoted_sections`` (from :meth:`Quoted.sections`); without it, one
        table of every label in sorted order.

    Returns
    -------
    list of (str, dict)
        (section title, ``{"columns", "rows"}``) pairs. Columns: quantity,
        value, then "1σ" and "95 % upper limit" where a row of the section has
        one, and unit; a label's uncertainty and upper limit share its row.
    """
    quoted = values.get("quoted") or {}
    sections = values.get("quoted_sections") or [{"title": "", "labels": list(quoted)}]
    tables = []
    for section in sections:
        rows, placed = [], {}
        for label in section["labels"]:
            name, unit = _split_unit(label)
            for companion, column in ((SIGMA, 2), (LIMIT, 3)):
                if name.endswith(" " + companion) and name[: -len(companion) - 1] in placed:
                    placed[name[: -len(companion) - 1]][column] = quoted[label]
                    break
            else:
                if name.endswith(" " + LIMIT):  # a limit without its value: the term was not seen
                    name = name[: -len(LIMIT) - 1]
                    placed[name] = [name, "not seen", None, quoted[label], unit]
                else:
                    placed[name] = [name, quoted[label], None, None, unit]
                rows.append(placed[name])
        keep = [0, 1] + [c for c in (2, 3) if any(r[c] is not None for r in rows)] + [4]
        header = ["quantity", "value", "1σ", "95 % upper limit", "unit"]
        tables.append((section["title"], {"columns": [header[c] for c in keep],
                                          "rows": [[r[c] for c in keep] for r in rows]}))
    return tables


def table_html(table):
    """A values-file table (``{"columns", "rows", "note"?}``) as HTML: the index's and the notebooks' one renderer.

    Parameters
    ----------
    table : dict
        ``columns`` (list of str), ``rows`` (lists of numbers, strings or
        None), optionally ``note`` (str), as :func:`gyrolab.report.save_values` stores tables.

    Returns
    -------
    str
        A ``<table>``, followed by the note as a paragraph if there is one;
        numbers to 4 significant digits, None and a non-finite number as a dash
        (:func:`gyrolab.page.format_value`).
    """
    head = page.row(page.cell(page.escape(c), header=True) for c in table["columns"])
    rows = [page.row(page.cell(page.format_value(v)) for v in row) for row in table["rows"]]
    note = f"<p class='quoted'>{page.escape(table['note'])}</p>" if table.get("note") else ""
    return page.table([head, *rows]) + note


def table_text(table):
    """The same table as aligned plain text (what a terminal or a text-only front end shows)."""
    cells = [[str(c) for c in table["columns"]]]
    cells += [[html.unescape(page.format_value(v)) for v in row] for row in table["rows"]]
    widths = [max(len(r[i]) for r in cells) for i in range(len(cells[0]))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in cells]
    return "\n".join(lines + ([table["note"]] if table.get("note") else []))


def _figure(name, stem, caption):
    shown = page.escape(caption) if caption else page.escape(stem)
    return (f"<figure><a href='{name}/{name}.html'><img src='{name}/{stem}.png' alt='{page.escape(caption or stem)}'>"
            f"</a><figcaption>{shown} (<a href='{name}/{stem}.svg'>SVG</a>, "
            f"<a href='{name}/{stem}.png'>PNG</a>)</figcaption></figure>")


def _section(name, v):
    """One notebook's section of the index, from its values file `v`."""
    parts = [f"<section id='{name}'><h2>{page.escape(v.get('title', name))}</h2>"]
    if v.get("caption"):
        parts.append(f"<p>{page.escape(v['caption'])}</p>")
    captions = v.get("captions", {})
    parts += [_figure(name, stem, captions.get(stem)) for stem in v.get("figures", [])]
    for table_title, table in v.get("tables", {}).items():
        parts.append(f"<h3>{page.escape(table_title)}</h3>{table_html(table)}")
    if v.get("quoted"):
        tables = quoted_tables(v)
        parts.append("<h3>Numbers quoted</h3>" if len(tables) == 1 else "<h3>Numbers quoted, by section</h3>")
        for title, table in tables:
            parts.append((f"<h4>{page.escape(title)}</h4>" if title else "") + table_html(table))
    parts.append(
        f"<p class='nb'>Executed notebook: <a href='{name}/{name}.html'>{name}.html</a> "
        f"(<a href='{name}/{name}.ipynb'>.ipynb</a>), numbers: "
        f"<a href='{name}/{name}.values.json'>{name}.values.json</a></p></section>"
    )
    return "".join(parts)


def write_index(report_dir, sections, *, title, intro):
    """Write ``report_dir/index.html``, one section per values file, in one step.

    Parameters
    ----------
    report_dir : Path
        The report folder, holding one sub-folder per notebook.
    sections : list of (str, dict)
        (notebook name, its values file's contents), in the order shown.
    title : str
        The page's title (text).
    intro : str
        The opening paragraph (HTML).

    Returns
    -------
    Path
        The index written (a reader never sees half a page).
    """
    if not sections:
        raise GyrolabError(f"{report_dir}: no notebook outputs to index; run `make report` first")
    nav = "".join(f"<a href='#{name}'>{page.escape(v.get('short', name))}</a>" for name, v in sections)
    text = page.document(
        title, ["<h1>gyrolab report</h1>", f"<p>{intro}</p>", f"<nav>{nav}</nav>",
                *(_section(name, v) for name, v in sections)],
        style="report",
    )
    names = [name for name, _ in sections]
    # only index.html is this transaction's: the notebooks' folders have their own manifests
    with OutputFolder(report_dir, writer="gyrolab report index", replace_all=False,
                      adopt=lambda folder: any((folder / n / f"{n}.values.json").is_file() for n in names)) as tx:
        tx.write_text("index.html", text)
    return report_dir / "index.html"

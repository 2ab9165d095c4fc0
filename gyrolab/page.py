"""gyrolab's HTML pages, drawn by one renderer: the page, its stylesheet, tables, cells, escaping.

Two pages are written with it: the report's ``index.html``
(:func:`gyrolab.report.build_index`) and a fleet's ``fleet.html``
(:mod:`gyrolab.fleet.page`). A page is plain HTML with its stylesheet inline,
no script and nothing fetched, so it reads the same from a folder, an archive
or a web server; the same input gives the same bytes (the report is rebuilt
byte for byte).

Content passed to :func:`cell`, :func:`row`, :func:`table` and
:func:`document` is HTML already: text from outside (a log's name, a message,
a caption) goes through :func:`escape` first, numbers through
:func:`format_value`.
"""

from __future__ import annotations

import html
import math

__all__ = ["STYLES", "escape", "format_value", "cell", "row", "table", "document"]

#: The stylesheet of each page, by the page's kind.
STYLES = {
    "report": """
body { font-family: system-ui, sans-serif; max-width: 980px; margin: 2em auto; padding: 0 1em;
       color: #222; line-height: 1.45; }
h1 { margin-bottom: 0.2em; } h2 { border-bottom: 1px solid #ddd; padding-bottom: 0.2em; margin-top: 2em; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.92em; color: #444; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f4f4f4; } td:first-child, th:first-child { text-align: left; }
.quoted { font-size: 0.92em; } .nb { font-size: 0.9em; }
nav a { margin-right: 1em; }
""",
    "fleet": """
body { font-family: system-ui, sans-serif; margin: 2em; color: #222; max-width: 80em; }
table { border-collapse: collapse; font-size: 0.9em; margin: 0.5em 0 1.5em; }
th, td { border-bottom: 1px solid #ddd; padding: 0.2em 0.6em; text-align: right; }
th { background: #f4f4f4; } td.l, th.l { text-align: left; }
tr.flag td { background: #fdecea; } tr.unit td { font-weight: 600; } tr.run td.l:first-child { padding-left: 1.5em; }
.err { color: #b00020; } .note { color: #555; font-size: 0.9em; }
svg text { font-size: 10px; fill: #444; }
""",
}


def escape(value):
    """`value` as HTML text: ``&``, ``<``, ``>`` and both quotes escaped (safe in an attribute too)."""
    return html.escape(str(value))


def format_value(value, digits=4, missing="&ndash;"):
    """A table cell's value as HTML: a number to `digits` significant digits, a text escaped.

    Parameters
    ----------
    value : float, int, bool, str or None
    digits : int
        Significant digits of a float.
    missing : str
        What None and a non-finite float (NaN, inf: no value) show, as HTML.

    Returns
    -------
    str
        ``yes`` / ``no`` for a bool, an int in full, a float in ``g`` format.
    """
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return missing
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return escape(value)


def cell(content, *, cls=None, header=False):
    """One ``<td>`` (``<th>`` with `header`) holding `content` (HTML), of class `cls` if given."""
    tag = "th" if header else "td"
    attribute = "" if cls is None else f" class='{cls}'"
    return f"<{tag}{attribute}>{content}</{tag}>"


def row(cells, *, cls=None):
    """One ``<tr>`` of `cells` (rendered by :func:`cell`), of class `cls` if given."""
    attribute = "" if cls is None else f" class='{cls}'"
    return f"<tr{attribute}>{''.join(cells)}</tr>"


def table(rows, *, sep=""):
    """A ``<table>`` of `rows` (rendered by :func:`row`, the header row first), `sep` between them."""
    return "<table>" + sep.join(rows) + sep + "</table>"


def document(title, parts, *, style, sep=""):
    """A whole page: `parts` (HTML) in its body, `sep` between them, the stylesheet ``STYLES[style]`` inline.

    Parameters
    ----------
    title : str
        The page's title (text: escaped here).
    parts : iterable of str
        The body's blocks, in order.
    style : str
        A key of :data:`STYLES`.
    sep : str
        Between the head's two halves and the body's blocks (``"\\n"``: one block a line).

    Returns
    -------
    str
        From ``<!DOCTYPE html>`` to ``</html>`` and a final newline.
    """
    head = f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{escape(title)}</title>"
    body = f"<style>{STYLES[style]}</style></head><body>"
    return sep.join([head, body, *parts]) + "</body></html>\n"

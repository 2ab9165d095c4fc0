"""TeX math in Markdown typeset at build time as MathML, so that a page shows it with no script.

A notebook's Markdown writes math as Jupyter does, ``$...$`` inline and
``$$...$$`` displayed; JupyterLab typesets it with MathJax in the browser.
The report's pages are read offline and from a folder, where a MathJax
fetched from a CDN never arrives: there each formula is converted once, when
the page is built, to MathML (latex2mathml), which every current browser
draws natively. A formula the converter cannot read stops the build with the
formula named, rather than leaving raw TeX on the page. Code (fenced blocks
and inline code spans) is left as written.
"""

from __future__ import annotations

import re

from ._lazy import lazy_import
from .errors import GyrolabError

converter = lazy_import("latex2mathml.converter")

__all__ = ["markdown_with_mathml", "tex_to_mathml"]

#: Code in Markdown, where a dollar is a dollar: fenced blocks, then inline spans.
_CODE = re.compile(r"(```.*?```|~~~.*?~~~|`[^`\n]*`)", re.S)
#: Displayed math ``$$...$$`` (group 1), then inline ``$...$`` on one line (group 2); ``\$`` is a dollar.
_MATH = re.compile(r"\$\$(.+?)\$\$|(?<!\\)\$([^$\n]+?)(?<!\\)\$", re.S)
#: A TeX command left in the MathML as text: one the converter does not know.
_UNKNOWN = re.compile(r">(\\[A-Za-z]+)<")


def tex_to_mathml(tex, display=False):
    """One TeX formula as a MathML ``<math>`` element.

    Parameters
    ----------
    tex : str
        The formula without its dollars, e.g. ``r"\\sigma^2(\\tau)"``.
    display : bool
        Displayed (a block of its own) rather than inline.

    Returns
    -------
    str
        ``<math ... display="block|inline">...</math>`` on one line.

    Raises
    ------
    GyrolabError
        If the converter cannot read the formula (the formula is quoted).
    """
    try:
        out = converter.convert(tex.strip(), display="block" if display else "inline").replace("\n", "")
    except Exception as exc:  # the converter raises its own several types on TeX it cannot read
        raise GyrolabError(f"cannot typeset the formula ${tex}$ as MathML ({type(exc).__name__}: {exc}); "
                           "write it with the commands latex2mathml knows") from None
    unknown = _UNKNOWN.search(out)  # a command the converter does not know comes out as its own name
    if unknown:
        raise GyrolabError(f"cannot typeset the formula ${tex}$ as MathML: {unknown.group(1)} is not a command "
                           "latex2mathml knows; write it with one it does")
    return out


def markdown_with_mathml(text):
    """Markdown with every ``$...$`` and ``$$...$$`` formula replaced by its MathML.

    Parameters
    ----------
    text : str
        A Markdown cell's source or a ``text/markdown`` output.

    Returns
    -------
    str
        The same Markdown, its formulas as inline HTML (``<math>`` elements), its code untouched.
    """
    parts = _CODE.split(text)  # odd positions are code
    for i in range(0, len(parts), 2):
        parts[i] = _MATH.sub(lambda m: tex_to_mathml(m.group(1), True) if m.group(1) is not None
                             else tex_to_mathml(m.group(2)), parts[i])
    return "".join(parts)

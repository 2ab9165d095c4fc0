"""gyrolab.mathml: a Markdown cell's TeX typeset as MathML at build time, its code untouched."""

from __future__ import annotations

import pytest

from gyrolab import GyrolabError
from gyrolab.mathml import markdown_with_mathml, tex_to_mathml

pytest.importorskip("latex2mathml")


def test_inline_and_displayed_math_become_mathml():
    out = markdown_with_mathml("rate $\\omega_k$ and\n\n$$\\sigma^2(\\tau) = \\frac{N^2}{\\tau}$$\n")
    assert "$" not in out
    assert out.count("<math ") == 2
    assert 'display="inline"' in out and 'display="block"' in out
    assert "<mfrac>" in out and "<msub><mi>&#x003C9;</mi><mi>k</mi></msub>" in out  # omega_k, as MathML


def test_code_and_escaped_dollars_stay_as_written():
    text = "costs `$5 $6` and \\$3\n\n```\n$x$\n```\n"
    assert markdown_with_mathml(text) == text


def test_a_formula_the_converter_cannot_read_is_refused_by_name():
    # latex2mathml writes an unknown command as text; left there it would show raw TeX on the page
    with pytest.raises(GyrolabError, match=r"\\notacommand is not a command latex2mathml knows"):
        tex_to_mathml("\\notacommand{x}")

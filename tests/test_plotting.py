"""gyrolab.plotting: plain-text log labels (no mathtext) that match matplotlib's own choice of ticks."""

from __future__ import annotations

import re

import matplotlib.figure
import matplotlib.mathtext
import numpy as np
import pytest
from matplotlib.ticker import FuncFormatter, LogFormatterSciNotation

from gyrolab import allan, plotting
from gyrolab.report import show_table, table_html

_SUP = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _from_mathtext(label):
    """matplotlib's mathtext label, e.g. '$\\mathdefault{3\\times10^{-3}}$', written as Unicode text."""
    if not label:
        return ""
    m = re.fullmatch(r"\$\\mathdefault\{(?:(\d+)\\times)?10\^\{(-?\d+)\}\}\$", label)
    assert m, label
    power = "10" + m.group(2).translate(_SUP)
    return power if m.group(1) is None else f"{m.group(1)}×{power}"


def _labels(fig):
    fig.canvas.draw()
    return [[t.get_text() for t in getter(minor=minor)]
            for ax in fig.axes for getter in (ax.get_xticklabels, ax.get_yticklabels) for minor in (False, True)]


def _figure():
    fig = matplotlib.figure.Figure()
    spans = (([1e-3, 1e3], [1e-14, 1e2]), ([2.0, 30.0], [3e-3, 4.5e-2]), ([0.2, 0.9], [1.0, 5.0]))
    for i, (x, y) in enumerate(spans):
        ax = fig.add_subplot(1, 3, i + 1)
        ax.loglog(x, y)
    return fig


def test_plain_log_labels_match_matplotlibs_ticks_in_unicode():
    # reference: matplotlib's own labels (which ticks, which text) on the same figure, converted
    # from mathtext by the rule above: decades 10^k, minor ticks c x 10^k where matplotlib labels them
    fig = _figure()
    expected = [[_from_mathtext(t) for t in labels] for labels in _labels(fig)]
    assert any("×" in t for labels in expected for t in labels)  # the narrow axes label minor ticks
    plotting.plain_log_labels(fig)
    assert _labels(fig) == expected


def test_saved_figures_need_no_mathtext(tmp_path, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError(f"mathtext parsed: {args[1:2]}")

    monkeypatch.setattr(matplotlib.mathtext.MathTextParser, "parse", refuse)
    y = np.random.default_rng(0).standard_normal(4096)
    ax = plotting.plot_allan(allan.allan_deviation(y, 0.01))
    ax.semilogy()
    written = plotting.save_figure(ax.figure, tmp_path, "allan")
    assert [p.suffix for p in written] == [".png", ".svg"] and all(p.stat().st_size > 0 for p in written)


def test_a_formatter_the_caller_chose_is_kept():
    fig = matplotlib.figure.Figure()
    ax = fig.add_subplot()
    ax.loglog([1.0, 100.0], [1.0, 100.0])
    mine = FuncFormatter(lambda v, _pos: f"<{v:g}>")
    ax.xaxis.set_major_formatter(mine)
    plotting.plain_log_labels(fig)
    assert ax.xaxis.get_major_formatter() is mine
    assert type(ax.yaxis.get_major_formatter()) is plotting.PlainLogFormatter
    assert type(ax.yaxis.get_minor_formatter()) is plotting.PlainLogFormatter
    assert isinstance(ax.yaxis.get_major_formatter(), LogFormatterSciNotation)


def test_show_table_shows_the_index_html_and_aligned_text(monkeypatch):
    shown = []
    monkeypatch.setattr("IPython.display.display", lambda obj, raw=False: shown.append((obj, raw)))
    table = {"columns": ["tau [s]", "sigma [deg/s]", "n"], "rows": [[0.1, 0.0123456, 9], [10.0, None, 1]],
             "note": "dash: not enough clusters"}
    show_table(table)
    (bundle, raw), = shown
    assert raw and bundle["text/html"] == table_html(table)
    assert "<td>0.01235</td>" in bundle["text/html"] and "&ndash;" in bundle["text/html"]
    lines = bundle["text/plain"].splitlines()
    assert lines[0].split() == ["tau", "[s]", "sigma", "[deg/s]", "n"]
    assert lines[1].split() == ["0.1", "0.01235", "9"] and lines[2].split() == ["10", "–", "1"]
    assert len({len(line) for line in lines[:3]}) == 1  # columns aligned
    assert lines[3] == "dash: not enough clusters"


@pytest.mark.parametrize("value, text", [(1e-3, "10⁻³"), (1.0, "10⁰"), (100.0, "10²"), (-1e-2, "−10⁻²")])
def test_decade_labels(value, text):
    fmt = plotting.PlainLogFormatter()
    assert fmt(value) == text

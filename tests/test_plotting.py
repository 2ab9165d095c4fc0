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


def test_a_short_log_axis_has_more_than_one_label():
    # an Allan panel over 0.003-0.03 deg/s holds one decade tick (0.01): its 2 and 5 ticks are labelled too,
    # while an axis of many decades keeps them unlabelled (the labels would crowd)
    import matplotlib.pyplot as plt

    from gyrolab.plotting import fast_log_ticks

    fig, (short, long) = plt.subplots(1, 2)
    short.plot([1, 10], [0.003, 0.03])
    long.plot([1, 10], [1e-4, 1e2])
    for ax in (short, long):
        fast_log_ticks(ax)
        ax.set_xlim(1, 10)
    short.set_ylim(0.003, 0.03)
    long.set_ylim(1e-4, 1e2)
    fig.canvas.draw()

    def labels(ax):
        low, high = ax.get_ylim()
        return [t.get_text() for t in ax.yaxis.get_majorticklabels() + ax.yaxis.get_minorticklabels()
                if t.get_text() and low <= t.get_position()[1] <= high]

    assert sorted(labels(short), key=float) == ["0.005", "0.01", "0.02"]
    assert labels(long) == ["0.0001", "0.001", "0.01", "0.1", "1", "10", "100"]
    plt.close(fig)


def test_a_long_series_is_drawn_as_bin_means_and_their_envelope():
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(5)
    values = rng.standard_normal(10_001)
    values[7777] = 40.0  # one spike: the envelope must keep it
    t = np.arange(values.size) * 0.01
    ax = plotting.plot_series(t, values, label="S", max_points=1000)
    (line,) = ax.get_lines()
    per = 21  # ceil(10001 / 500) samples a bin; the last bin holds the 5 left over
    assert line.get_label() == f"S: mean of {per}-sample bins, band: their min to max"
    assert line.get_xdata().size == -(-values.size // per)
    assert line.get_ydata()[0] == pytest.approx(values[:per].mean(), rel=1e-12)
    assert line.get_ydata()[-1] == pytest.approx(values[-5:].mean(), rel=1e-12)
    (band,) = ax.collections
    top = band.get_paths()[0].vertices[:, 1]
    assert top.max() == 40.0 and top.min() == values.min()
    short = plotting.plot_series(t[:500], values[:500], max_points=1000)  # short: sample by sample, as given
    assert short.get_lines()[0].get_ydata().size == 500 and not short.collections
    plt.close("all")

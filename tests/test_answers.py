"""gyrolab.answers: an answer's output gathered into one closed <details> block."""

from __future__ import annotations

import base64

import pytest

from gyrolab import answers

IPython = pytest.importorskip("IPython")


def test_answer_html_is_closed_and_escaped():
    html = answers.answer_html("Answer <2>", "a < b\n", images=["QUJD"], html_parts=["<table></table>"])
    assert html.startswith("<details><summary><b>Answer &lt;2&gt;</b> (click to show)</summary>")
    assert "<pre>a &lt; b</pre>" in html
    assert "<img src='data:image/png;base64,QUJD'>" in html
    assert html.endswith("<table></table></details>")
    assert " open" not in html  # a <details> without `open` starts closed


@pytest.fixture
def shell():
    """An IPython shell, as in a notebook's kernel: capture_output gathers displays only inside one."""
    from IPython.core.interactiveshell import InteractiveShell

    yield InteractiveShell.instance()
    InteractiveShell.clear_instance()


def test_hidden_answer_gathers_prints_and_displays(shell, monkeypatch):
    shown, display = [], IPython.display.display
    png = b"\x89PNG fake"
    with answers.hidden_answer("Answer 3"):
        print("differences: 91")
        display(IPython.display.Image(png, format="png"))
        monkeypatch.setattr(IPython.display, "display", lambda obj, raw=False: shown.append((obj, raw)))
    ((bundle, raw),) = shown  # one output, the folded block, and nothing printed outside it
    assert raw is True
    assert "<pre>differences: 91</pre>" in bundle["text/html"]
    assert base64.b64encode(png).decode() in bundle["text/html"]
    assert bundle["text/plain"] == "Answer 3:\ndifferences: 91\n[figure]"


def test_hidden_answer_lets_an_error_through(shell, capsys, monkeypatch):
    shown = []
    monkeypatch.setattr(IPython.display, "display", lambda obj, raw=False: shown.append(obj))
    with pytest.raises(ZeroDivisionError):
        with answers.hidden_answer("Answer 5"):
            print("before the error")
            1 / 0
    assert "before the error" in capsys.readouterr().out  # shown unfolded, beside the traceback
    assert shown == []

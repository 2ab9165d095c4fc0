"""What the command prints never carries a control character from a log: escapes instead (gyrolab._terminal)."""

import numpy as np

from cli_run import one_error_line, run_cli
from gyrolab._terminal import printable


def test_printable_escapes_controls_and_keeps_text():
    assert printable("a\tb\nc") == "a\tb\nc"
    assert printable("gx\x1b[31m red\r\x07") == "gx\\x1b[31m red\\x0d\\x07"
    assert printable("x\u202ey") == "x\\u202ey"  # a right-to-left override
    assert printable("\x9b2J") == "\\x9b2J"  # the one-byte CSI of C1
    assert printable("deg/s, µ, 25 °C, π") == "deg/s, µ, 25 °C, π"  # letters and signs stay


def _table(path, header, n=5000, seed=1):
    rng = np.random.default_rng(seed)
    rows = "\n".join(f"{0.01 * i:.2f},{g:.6f}" for i, g in enumerate(0.01 * rng.standard_normal(n)))
    path.write_text(f"t,{header}\n{rows}\n", encoding="utf-8")
    return path


def test_a_header_with_an_escape_sequence_is_printed_escaped(tmp_path, capsys):
    # the header names the column in the summary and notes; the terminal must see it as text
    log = _table(tmp_path / "esc.csv", "gx\x1b]0;owned\x07")
    status, out, err = run_cli(["characterize", log, "--columns", "2", "--units", "deg/s", "--time-column", "t",
                                "--time-unit", "s", "--no-plot", "--out", tmp_path / "out"], capsys)
    assert "\x1b" not in out + err and "\x07" not in out + err
    assert "gx\\x1b]0;owned\\x07" in out  # the header is in the summary, as text: the check above is not vacuous
    assert status == 0, err


def test_an_error_naming_a_file_with_a_carriage_return_is_one_visible_line(tmp_path, capsys):
    log = tmp_path / "bad\rname.csv"
    log.write_text("t,gx\n0,1\n0.01,abc\n", encoding="utf-8")
    status, out, err = run_cli(["characterize", log, "--columns", "gx", "--units", "deg/s", "--no-plot",
                                "--out", tmp_path / "out"], capsys)
    assert status == 2
    line = one_error_line(err)
    assert "\r" not in err and "bad\\x0dname.csv" in line

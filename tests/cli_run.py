"""Running the ``gyrolab`` command in-process for the tests, and reading its one error line."""

from gyrolab.cli import main


def run_cli(argv, capsys):
    """``gyrolab ARGV`` through :func:`gyrolab.cli.main`: (exit status, stdout, stderr)."""
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def one_error_line(err):
    """The single line a refusal prints on stderr (asserting it is one, without a traceback or a plea to report)."""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and "please report" not in err, err
    return lines[0]

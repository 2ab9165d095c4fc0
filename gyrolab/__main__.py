"""The ``gyrolab`` command's entry point: the interrupt handler first, then the command line.

The console script (``pyproject.toml`` ``[project.scripts]``) and ``python -m
gyrolab`` start here. Its first statements install a SIGINT/SIGTERM handler,
before :mod:`gyrolab.cli` and what it needs (numpy, and in a command pandas,
numba, matplotlib) are imported, which takes a second or more: an interrupt
in that time ends the process at once with the one line ``gyrolab: error:
interrupted; previous outputs kept`` and exit status 128 + signal number (130
for SIGINT), not with a Python traceback. Nothing has been written by then, so
leaving at once (``os._exit``) keeps the previous outputs by construction.
Once :func:`gyrolab.cli.main` runs, its own handler takes over (an interrupt
raises ``KeyboardInterrupt``, the output folder's transaction is rolled back,
the same line, the same status); after it returned, the run is complete and a
late interrupt is ignored, so the exit status is the run's.

Run as ``python -m gyrolab`` (or ``-m gyrolab.cli``) an interrupted run can
end killed by SIGINT (status -2, a shell shows 130) after the one line: CPython
marks a KeyboardInterrupt that ends code run from a string (``exec`` of the
code that dataclasses, namedtuple or numba generate) as unhandled even when it
is caught, and under ``-m`` then re-raises SIGINT at exit; the console script
runs as a script file, where the mark is not consulted, and ends with 130.

What comes before this module is the interpreter's: a signal that lands while
Python itself starts (its ``site`` import, about 0.1 s on a loaded machine
with an editable install) kills the process silently (status -2, which a
shell shows as 130) or, inside ``site``, with the interpreter's traceback.

Importing this module installs the handler: it is the program's entry, for
the console script and ``-m`` only (a notebook or a test calls
:func:`gyrolab.cli.main`). It imports only ``atexit``, ``os``, ``signal`` and ``sys`` (and ``gyrolab``, whose
``__init__`` imports :mod:`gyrolab.errors` only).
"""

import atexit
import os
import signal
import sys

__all__ = ["main"]

_LINE = b"gyrolab: error: interrupted; previous outputs kept\n"
_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _interrupted(signum, frame):
    # before gyrolab.cli.main runs nothing is written; after it returned (the instant before main() below
    # ignores signals) its folders hold their new sets, complete: the line says so
    outputs = sys.modules.get("gyrolab.outputs")
    done = outputs.committed_folders() if outputs is not None else []
    line = _LINE if not done else (
        _LINE.decode().rstrip("\n") + f", except in {', '.join(map(str, done))}, whose new set was complete "
        "already\n").encode()
    try:
        sys.stdout.flush()  # what the command printed (its table) is not lost
    except (OSError, RuntimeError, ValueError):  # a write the signal interrupted: cannot be completed here
        pass
    os.write(2, line)
    os._exit(128 + signum)


def _install():
    """Catch SIGINT and SIGTERM with :func:`_interrupted` (a signal the parent set to be ignored stays so)."""
    for sig in _SIGNALS:
        if signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, _interrupted)


if __name__ != "__mp_main__":  # a worker spawned by multiprocessing re-imports this module under that name
    _install()


def main(argv=None):
    """Run the ``gyrolab`` command (:func:`gyrolab.cli.main`) and return its exit status.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        0; 1 when some logs of a fleet failed; 2 on bad input; 128 + signal number when interrupted.
    """
    leave = []
    count = getattr(atexit, "_ncallbacks", None)  # CPython's count of the exit handlers registered so far
    if count is not None and count() == 0:
        atexit.register(_leave_now, leave)  # the first registered is the last to run
    from gyrolab.cli import main as cli_main

    status = cli_main(argv)
    for sig in _SIGNALS:  # the run is over: an interrupt now must not turn its status into 130
        if signal.getsignal(sig) is _interrupted:
            signal.signal(sig, signal.SIG_IGN)
    leave.append(status)
    return status


def _leave_now(leave):
    """At exit, once every other handler has run (threads joined, files closed), leave with the run's status.

    The interpreter's own teardown of the modules' objects (numba's typing tables, pyarrow's pools) takes
    0.3-0.4 s after the run and changes nothing it wrote. Registered only where it is the first exit
    handler (a handler registered before the command started, a coverage tool's say, would be skipped), and
    not used after a run that did not return (an uncaught error) nor when the standard streams cannot be
    flushed (a closed pipe): there Python ends the process as it would.
    """
    if not leave:
        return
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):
        return
    os._exit(0 if leave[0] is None else int(leave[0]))  # sys.exit's reading of the status


if __name__ == "__main__":
    sys.exit(main())

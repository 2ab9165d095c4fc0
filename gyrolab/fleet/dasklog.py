"""Dask's own messages kept off the terminal while a fleet runs: into a log file when one is asked for, else nowhere.

A fleet says what happened in gyrolab's own lines (a failed log's row and
message, a refusal, "interrupted"); what Dask logs on the way (a worker's
"Compute Failed", the scheduler's "workers died", a nanny's restart, a
heartbeat's traceback after an interrupt) goes to the log file or is dropped:

- in the calling process (the client, and the embedded cluster's scheduler and
  nannies), :class:`DaskLogs` hands the records of the loggers :data:`LOGGERS`
  to the log file, or to nothing, and gives the loggers back as they were when
  the last fleet of the process ends;
- in each worker process of the embedded cluster, :func:`dask_setup` (Dask's
  preload hook, this module named as the workers' preload, :data:`PRELOAD`)
  points the process's stderr at the log file (or ``os.devnull``), so that
  what a worker writes there (its logging, multiprocessing's traceback of a
  worker stopped mid-task) does not reach the terminal; and it leaves Ctrl-C
  (SIGINT, which a terminal sends to every process of the command) to the
  calling process, which stops the cluster, and SIGTERM to its default;
- Python's resource tracker, which warns of the semaphores of a killed worker
  when the command exits (and removes them), starts with its stderr on
  ``os.devnull`` (:func:`start_resource_tracker`).

What a fleet of an existing cluster's workers logs stays theirs.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading

__all__ = ["LOGGERS", "LOG_FILE_VARIABLE", "PRELOAD", "DaskLogs", "dask_setup", "hold", "release", "start_resource_tracker"]

#: The loggers whose records a fleet keeps off the terminal (Dask's, and those of the libraries its event
#: loop runs on), with all their descendants.
LOGGERS = ("distributed", "dask", "tornado", "bokeh", "asyncio")
#: The environment variable that tells a worker process of the embedded cluster its log file ("" for none).
LOG_FILE_VARIABLE = "GYROLAB_DASK_LOG"
#: The workers' preload (Dask's ``preload``): this module, whose :func:`dask_setup` each worker runs as it starts.
PRELOAD = __name__
#: Dask's own format of a log line.
_FORMAT = "%(asctime)s - %(name)s - %(levelname)s - %(message)s"

_lock = threading.Lock()


class _Fanout(logging.Handler):
    """The handler the loggers get while fleets run: each record to every running fleet's log file."""

    def __init__(self):
        super().__init__()
        self.files = []

    def emit(self, record):
        for handler in list(self.files):
            handler.handle(record)


class DaskLogs:
    """Dask's log records in this process to `path` (appended) or to nothing, from :meth:`start` to :meth:`stop`.

    Fleets of one process (threads of a notebook) share the loggers' one
    replacement: the first :meth:`start` takes the loggers' handlers off (each
    logger of :data:`LOGGERS` and their descendants that have handlers of their
    own), the last :meth:`stop` puts them back; meanwhile every record goes to
    the log file of each fleet running.

    Parameters
    ----------
    path : str or Path, optional
        The log file (appended; its folder made if missing); None: the records are dropped.
    """

    _fanout = None
    _saved = None
    _users = 0

    def __init__(self, path=None):
        self.path = None if path is None else os.fspath(path)
        self.handler = None
        self.running = False

    def start(self):
        """Take Dask's loggers off the terminal (and open the log file); returns self."""
        if self.running:
            return self
        handler = None
        if self.path is not None:
            os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)  # OUT/dask.log: OUT made first
            handler = logging.FileHandler(self.path, mode="a", encoding="utf-8")
            handler.setFormatter(logging.Formatter(_FORMAT))
        with _lock:
            cls = type(self)
            if cls._users == 0:
                cls._fanout = _Fanout()
                cls._saved = _take_loggers(cls._fanout)
            cls._users += 1
            if handler is not None:
                cls._fanout.files.append(handler)
        self.handler, self.running = handler, True
        return self

    def stop(self):
        """Close the log file; the last fleet to stop gives the loggers back their handlers."""
        if not self.running:
            return
        with _lock:
            cls = type(self)
            if self.handler is not None:
                cls._fanout.files.remove(self.handler)
            cls._users -= 1
            if cls._users == 0:
                _give_back(cls._saved)
                cls._fanout = cls._saved = None
        if self.handler is not None:
            self.handler.close()
        self.running = False


def _take_loggers(target):
    """Give each of LOGGERS, and each descendant with handlers, only `target`; what to give back."""
    saved = []
    names = [n for n in list(logging.root.manager.loggerDict) if n.split(".")[0] in LOGGERS]
    for name in dict.fromkeys([*LOGGERS, *names]):
        logger = logging.getLogger(name)
        top = name in LOGGERS
        if top or logger.handlers:
            saved.append((logger, list(logger.handlers), logger.propagate))
            logger.handlers = [target]
            if top:
                logger.propagate = False  # not on to the root logger (and Python's last-resort handler on stderr)
    return saved


def _give_back(saved):
    for logger, handlers, propagate in saved:
        logger.handlers = handlers
        logger.propagate = propagate


def dask_setup(worker):
    """Dask's preload hook, run by each worker process of the embedded cluster as it starts.

    Points the process's stderr (file descriptor 2, so what Dask's logging,
    Python and C libraries write there) at the log file named by
    :data:`LOG_FILE_VARIABLE` (appended), or at ``os.devnull``; ignores SIGINT
    (the calling process, which a terminal's Ctrl-C reaches too, stops the
    cluster) and gives SIGTERM its default action (a worker spawned afresh
    re-imports the command's entry point, which catches it).

    Parameters
    ----------
    worker : distributed.Worker
        Unused (Dask passes it).
    """
    path = os.environ.get(LOG_FILE_VARIABLE) or os.devnull
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.dup2(fd, 2)
    finally:
        os.close(fd)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


@contextlib.contextmanager
def _stderr_on_devnull():
    """File descriptor 2 of this process on os.devnull for the block (a child process started in it inherits it)."""
    saved = os.dup(2)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


def start_resource_tracker():
    """Start Python's multiprocessing resource tracker, if it is not running, with its stderr on os.devnull.

    The tracker outlives the fleet (one per process); all it writes is, at the
    process's exit, a warning for each semaphore a killed worker left, which it
    then removes. The process's stderr is on ``os.devnull`` only while the
    tracker starts (microseconds; a line another thread writes then is lost).
    """
    from multiprocessing import resource_tracker

    with _stderr_on_devnull():
        resource_tracker.ensure_running()


#: The DaskLogs a client's fleet holds, by the client's id, until close_cluster releases it.
_held = {}


def hold(client, logs):
    """Keep `logs` (a started :class:`DaskLogs`) running until :func:`release` of `client`."""
    with _lock:
        _held[id(client)] = logs


def release(client):
    """Stop the :class:`DaskLogs` held for `client`, if any (after the client and its cluster closed)."""
    with _lock:
        logs = _held.pop(id(client), None)
    if logs is not None:
        logs.stop()

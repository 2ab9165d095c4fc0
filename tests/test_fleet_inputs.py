"""A fleet's inputs, workers, units and Dask's noise: each fault one line, before the cluster starts or after it stops.

- every log is checked as a single run checks it before anything opens it: a
  FIFO, a device, a link that loops or leads nowhere are refused in one line
  (they hung a fleet for ever);
- the embedded cluster starts no more workers than cores and logs, and says so;
- a manifest that puts a log in two units, and a grouping that matches no log,
  are refused in one line;
- a bad reading option is refused by a fleet in the words a single log's read
  says it (one check, :func:`gyrolab.io.options.option_values`): once, before
  any log runs, when no log could take it; as that log's failure, with its
  name, when it depends on the log;
- Dask's messages (a worker's "Compute Failed", the scheduler's "workers
  died", a heartbeat's traceback, the leaked-semaphore warning) stay off the
  terminal, into a log file when asked, and an interrupt (SIGINT or SIGTERM to
  the whole command, as a terminal sends them) ends in one line: a fleet run as
  a subprocess on a few tiny logs.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from cli_run import one_error_line, run_cli
from gyrolab.errors import GyrolabError, InputError, OptionError
from gyrolab.fleet import run_fleet
from gyrolab.fleet import cluster as fleet_cluster
from gyrolab.fleet.cluster import close_cluster, embedded_cluster, worker_count
from gyrolab.fleet.dasklog import LOGGERS, DaskLogs
from gyrolab.fleet.discovery import assign_groups, check_input, find_logs

SEED = 20261222
N_SAMPLES = 4000  # 40 s at 100 Hz: a short Allan curve, a cheap task


def _write_log(path, seed):
    """A 3-axis CSV log of white rate noise (0.05 deg/s), seeded."""
    rng = np.random.default_rng(seed)
    cols = {"t [s]": np.arange(N_SAMPLES) / 100.0}
    for axis in "xyz":
        cols[f"g{axis} [deg/s]"] = 0.05 * rng.standard_normal(N_SAMPLES)
    path.parent.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(cols).to_csv(path, index=False, float_format="%.9g")
    return path


@pytest.fixture()
def logs(tmp_path):
    return [_write_log(tmp_path / "logs" / f"{name}.csv", SEED + k) for k, name in enumerate("abc")]


# ---------------------------------------------------------------------------
# inputs


def _fifo(path):
    os.mkfifo(path)
    return path


def _loop(path):
    os.symlink(path.name, path)  # a link to itself
    return path


def _dangling(path):
    os.symlink("nowhere.csv", path)
    return path


@pytest.mark.parametrize("make, said", [
    (_fifo, "is not a regular file (a FIFO)"),
    (_loop, "is a symbolic link that loops"),
    (_dangling, "is a symbolic link to 'nowhere.csv', which does not exist"),
])
def test_a_log_no_reader_should_open_is_refused_in_a_folder_and_by_name(tmp_path, logs, make, said):
    bad = make(tmp_path / "logs" / "bad.csv")
    for specs in ([tmp_path / "logs"], [logs[0], bad]):  # found in a folder, or named
        with pytest.raises(InputError) as caught:
            find_logs(specs)
        text = str(caught.value)
        assert said in text and str(bad) in text and "\n" not in text, text


def test_a_device_given_as_a_log_is_refused_before_the_fleet_starts(tmp_path, logs):
    # /dev/zero never ends: the fleet read it for ever; now refused before anything is written or started
    out = tmp_path / "out"
    with pytest.raises(InputError, match="a character device"):
        run_fleet([*logs, "/dev/zero"], out, plot=False, workers=1)
    assert not out.exists()


def test_a_regular_log_and_a_bag_folder_pass_the_check(tmp_path, logs):
    check_input(logs[0])
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    check_input(bag)
    with pytest.raises(InputError, match="not a ROS 2 bag"):
        check_input(tmp_path / "logs")  # a folder is a fleet's to walk, not a log


# ---------------------------------------------------------------------------
# reading options: one check for a log and a fleet

#: Every reading flag of `gyrolab characterize` with a value no log could take: refused before any log runs.
NO_LOG_TAKES = [
    ["--columns", "1,2,3,4"], ["--columns", "gx,gx"], ["--columns", ","],
    ["--units", "furlongs/fortnight"], ["--sensitivity", "-131"], ["--sample-rate", "0"],
    ["--time-unit", "fortnights"], ["--accel-columns", "1,2,3,4"], ["--accel-columns", "ax, ax"],
    ["--accel-units", "stone"], ["--accel-sensitivity", "0"], ["--skip-rows", "-1"], ["--delimiter", "#"],
]
#: Those with a value this log cannot take (another log could): that log's failure in a fleet.
THIS_LOG_CANNOT_TAKE = [["--time-column", "stamp_ns"], ["--topic", "/imu"], ["--columns", "wx,wy,wz"]]


def _single_and_fleet(tmp_path, capsys, flags, *fleet_flags):
    """(status, error line) of `gyrolab characterize LOG FLAGS` and of the fleet of LOG's folder."""
    log = _write_log(tmp_path / "logs" / "a.csv", SEED)
    quick = ["--no-plot", "--per-decade", "5", "-q"]
    single = run_cli(["characterize", log, "--out", tmp_path / "one", *flags, *quick], capsys)
    fleet = run_cli(["characterize", log.parent, "--out", tmp_path / "fleet", *flags, *quick, *fleet_flags], capsys)
    return (single[0], one_error_line(single[2])), (fleet[0], one_error_line(fleet[2]))


@pytest.mark.parametrize("flags", NO_LOG_TAKES, ids=[" ".join(f) for f in NO_LOG_TAKES])
def test_a_value_no_log_could_take_is_said_by_a_fleet_as_by_one_log(tmp_path, capsys, flags):
    (status, line), (fleet_status, fleet_line) = _single_and_fleet(tmp_path, capsys, flags)
    assert status == fleet_status == 2
    assert fleet_line == line, (line, fleet_line)  # the same words, said once for the whole fleet
    assert line.startswith("gyrolab: error: ") and flags[0] in line and "_" not in flags[0], line
    assert not (tmp_path / "fleet").exists() and not (tmp_path / "one").exists()


def test_an_unknown_delimiter_is_refused_for_a_parquet_log_too(tmp_path):
    # the delimiter is checked with the other options, whatever the format: a Parquet log ignored it
    import pyarrow as pa
    import pyarrow.parquet as pq
    from gyrolab.errors import OptionError
    from gyrolab.io import read_imu_log

    log = tmp_path / "a.parquet"
    pq.write_table(pa.table({"gx": np.zeros(200), "gy": np.zeros(200), "gz": np.zeros(200)}), log)
    with pytest.raises(OptionError, match="unknown delimiter '#'") as refused:
        read_imu_log(log, sample_rate=100.0, delimiter="#")
    assert refused.value.parameter == "delimiter"


@pytest.mark.parametrize("flags", THIS_LOG_CANNOT_TAKE, ids=[" ".join(f) for f in THIS_LOG_CANNOT_TAKE])
def test_a_value_this_log_cannot_take_is_its_failure_in_the_same_words(tmp_path, capsys, client, flags):
    (status, line), (fleet_status, fleet_line) = _single_and_fleet(
        tmp_path, capsys, flags, "--scheduler", client.scheduler.address)
    assert (status, fleet_status) == (2, 1)  # a refusal of one log; a fleet's log that failed
    said = line.removeprefix("gyrolab: error: ")
    assert fleet_line == f"gyrolab: error: a.csv: {said}", (line, fleet_line)  # the log's name, then the same
    assert str(tmp_path / "logs" / "a.csv") in said


def test_the_checks_are_the_readers_own(tmp_path):
    # the fleet's check and read_imu_log's reject the same values with the same OptionError, naming the parameter
    from gyrolab.fleet import check_read_options
    from gyrolab.io import read_imu_log

    log = _write_log(tmp_path / "a.csv", SEED)
    for options in ({"columns": ["gx", "gy", "gz", "gx"]}, {"accel_columns": "ax,ay,az,ax"},
                    {"temperature_column": "t", "skip_rows": 2.5}, {"sensitivity": float("nan")}):
        with pytest.raises(OptionError) as fleet:
            check_read_options(options)
        with pytest.raises(OptionError) as one:
            read_imu_log(log, **options)
        assert str(fleet.value) == str(one.value) and fleet.value.parameter == one.value.parameter
        assert "\n" not in str(fleet.value)


def test_an_option_that_is_not_a_reading_option_is_refused_before_any_log_runs(tmp_path, logs):
    out = tmp_path / "out"
    with pytest.raises(OptionError) as caught:
        run_fleet(logs, out, read_options={"colums": "gx,gy,gz"}, plot=False, workers=1)
    assert str(caught.value).startswith("colums is not an option of reading a log; the options are columns, ")
    assert not out.exists()


# ---------------------------------------------------------------------------
# workers


@pytest.mark.parametrize("asked, logs, cores, count, note", [
    (None, 40, 2, 2, None),  # one per core by default, said nowhere: nothing was asked
    (None, 1, 8, 1, None),
    (1000, 40, 2, 2, "workers=1000 lowered to 2: no more worker processes than the 2 cores or the 40 logs"),
    (8, 3, 16, 3, "workers=8 lowered to 3: no more worker processes than the 3 logs"),
    (4, 40, 2, 2, "workers=4 lowered to 2: no more worker processes than the 2 cores"),
    (2, 40, 2, 2, None),
    (1, 40, 8, 1, None),
])
def test_workers_are_capped_at_the_cores_and_the_logs_and_a_lowered_count_is_said(monkeypatch, asked, logs, cores,
                                                                                   count, note):
    monkeypatch.setattr(fleet_cluster, "available_cores", lambda: cores)
    got, said = worker_count(asked, logs)
    assert got == count
    assert (None if said is None else str(said)) == note
    if note:
        assert said.named({"workers": "--workers"}).startswith(f"--workers {asked} lowered")


def _probe(path):
    """In a worker process: a record of Dask's logger, and bytes on stderr, both to be kept off the terminal."""
    logging.getLogger("distributed.worker").error("probe from the worker's logger")
    print("probe on the worker's stderr", file=sys.stderr, flush=True)
    return os.getpid()


def test_the_embedded_cluster_keeps_dask_off_the_terminal_and_in_the_log_file(tmp_path, capfd):
    # asked for 1000 workers, it starts one per core; what Dask logs, in this process or a worker, goes to the
    # log file, none of it to this process's stderr, and the loggers are given back when the cluster closes
    before = {name: list(logging.getLogger(name).handlers) for name in LOGGERS}
    log = tmp_path / "dask.log"
    cluster, client, environ = embedded_cluster(1000, log_file=log)
    try:
        assert len(cluster.workers) == fleet_cluster.available_cores()
        pid = client.submit(_probe, str(log), pure=False).result(timeout=120)
        assert pid != os.getpid()
        logging.getLogger("distributed.scheduler").error("probe from the scheduler's logger")
    finally:
        close_cluster(client, cluster)
        fleet_cluster.restore_environ(environ)
    text = log.read_text()
    for probe in ("probe from the worker's logger", "probe on the worker's stderr", "probe from the scheduler's logger"):
        assert probe in text, text
    captured = capfd.readouterr()
    assert "probe" not in captured.err and "probe" not in captured.out, captured.err
    assert {name: list(logging.getLogger(name).handlers) for name in LOGGERS} == before


def test_fleets_of_one_process_share_the_loggers_and_the_last_gives_them_back(tmp_path):
    before = list(logging.getLogger("distributed").handlers)
    first, second = DaskLogs(tmp_path / "1.log").start(), DaskLogs(tmp_path / "2.log").start()
    logging.getLogger("distributed.client").warning("both")
    first.stop()
    logging.getLogger("distributed.client").warning("second only")
    assert logging.getLogger("distributed").handlers != before  # the second fleet still runs
    second.stop()
    assert logging.getLogger("distributed").handlers == before
    assert "both" in (tmp_path / "1.log").read_text() and "second only" not in (tmp_path / "1.log").read_text()
    assert "both" in (tmp_path / "2.log").read_text() and "second only" in (tmp_path / "2.log").read_text()


# ---------------------------------------------------------------------------
# units


NAMES = ["u1_run1.csv", "u1_run2.csv", "single.csv"]
PATHS = [f"logs/{n}" for n in NAMES]


@pytest.mark.parametrize("text, said", [
    ("log,unit\nu1_run1.csv,A\nu1_run1.csv,B\n", "line 3: gives the log 'u1_run1.csv' the unit 'B', where line 2 "
                                                "gave it 'A'"),
    ("log,unit\nu1_run1.csv,A\nlogs/u1_run1.csv,B\n", "puts the log logs/u1_run1.csv in 2 units: line 2 "
                                                     "('u1_run1.csv') says 'A', line 3 ('logs/u1_run1.csv') says 'B'"),
    ("log,unit\nother.csv,A\n", "names none of the 3 logs of this run"),
    ("log,unit\n", "holds no row under its header"),
])
def test_a_manifest_that_gives_a_log_two_units_or_names_none_is_one_line(tmp_path, text, said):
    manifest = tmp_path / "manifest.csv"
    manifest.write_text(text)
    with pytest.raises(InputError) as caught:
        assign_groups(NAMES, PATHS, manifest=manifest)
    message = str(caught.value)
    assert said in message and str(manifest) in message and "\n" not in message, message


def test_a_row_repeated_with_the_same_unit_is_taken_once(tmp_path):
    manifest = tmp_path / "manifest.csv"
    manifest.write_text("log,unit\nu1_run1.csv,A\nu1_run1.csv,A\nu1_run2.csv,A\n")
    groups, notes = assign_groups(NAMES, PATHS, manifest=manifest)
    assert groups == {"u1_run1.csv": "A", "u1_run2.csv": "A", "single.csv": None} and notes == []


@pytest.mark.parametrize("pattern", [r"unit(\d+)", r"(\d*)$"])  # no match; only empty matches
def test_a_group_by_that_matches_no_log_is_one_line(pattern):
    with pytest.raises(OptionError) as caught:
        assign_groups(NAMES, PATHS, group_by=pattern)
    text = caught.value.named({"group_by": "--group-by"})
    assert text.startswith(f"--group-by {pattern!r} matches none of the 3 logs' paths"), text


def test_a_group_by_that_leaves_logs_alone_says_which():
    groups, notes = assign_groups(NAMES, PATHS, group_by=r"(u\d)_run")
    assert groups == {"u1_run1.csv": "u1", "u1_run2.csv": "u1", "single.csv": None}
    assert [str(n) for n in notes] == ["group_by leaves 1 of 3 logs in no unit, each standing alone: single.csv"]


def test_both_groupings_at_once_are_refused(tmp_path):
    with pytest.raises(GyrolabError, match="give one of them"):
        assign_groups(NAMES, PATHS, group_by="u", manifest=tmp_path / "m.csv")


# ---------------------------------------------------------------------------
# the command line, as a subprocess: interrupts and dying workers

#: The command line with the fleet's task replaced: "sleep" marks that it started and sleeps; "die" kills the
#: worker running a.csv and raises an unexpected error in b.csv (the others run as usual).
DRIVER = '''
import os, signal, sys, time
from pathlib import Path

import gyrolab.fleet
from gyrolab.cli import main
from gyrolab.fleet import run_log


def task(t):
    mode, marks = os.environ["PROBE_MODE"], Path(os.environ["PROBE_MARKS"])
    (marks / t.name).touch()
    if mode == "sleep":
        time.sleep(600)
    if t.name == "a.csv":
        os.kill(os.getpid(), signal.SIGKILL)
    if t.name == "b.csv":
        raise RuntimeError("a probe's unexpected error")
    return run_log(t)


if __name__ == "__main__":
    gyrolab.fleet.run_fleet.__kwdefaults__["task"] = task
    sys.exit(main(sys.argv[1:]))
'''


def _start(tmp_path, logs, mode, *extra):
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    marks = tmp_path / "marks"
    marks.mkdir()
    env = dict(os.environ, PROBE_MODE=mode, PROBE_MARKS=str(marks))
    # a session of its own: the signal goes to the whole command (its workers and fork server), as a terminal's
    proc = subprocess.Popen([sys.executable, str(driver), "characterize", *map(str, logs), "--out",
                             str(tmp_path / "out"), "--no-plot", "--per-decade", "5", "--workers", "2", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    return proc, marks


def _wait_for(marks, proc, count, limit=300):
    """Until `count` tasks have started (each marks its log), the process ends, or `limit` seconds pass."""
    deadline = time.monotonic() + limit
    while len(list(marks.iterdir())) < count and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)


@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupt_of_a_running_fleet_is_one_line(tmp_path, logs, signum, status):
    proc, marks = _start(tmp_path, logs, "sleep")
    try:
        _wait_for(marks, proc, 2)  # both workers in a task
        assert proc.poll() is None, proc.communicate()
        assert len(list(marks.iterdir())) == 2  # the tasks run (and sleep): the signal lands in a running fleet
        os.killpg(proc.pid, signum)
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert err == "gyrolab: error: interrupted; previous outputs kept\n", err
    assert proc.returncode == status


def test_a_dying_worker_and_an_unexpected_error_leave_only_gyrolabs_lines(tmp_path, logs):
    proc, _ = _start(tmp_path, logs, "die")
    try:
        out, err = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 1, err
    lines = err.splitlines()
    assert len(lines) == 2 and all(line.startswith("gyrolab: error: ") for line in lines), err
    assert "a.csv: its worker died on both attempts" in err and "b.csv: unexpected RuntimeError" in err, err
    for noise in ("Traceback", "ERROR", "Compute Failed", "leaked", "distributed."):
        assert noise not in err and noise not in out, (noise, err)
    assert "fleet: 3 log(s), 1 ok" in out, out

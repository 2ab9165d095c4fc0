"""Refusals are refusals, and nothing a user owns is replaced (issues 22 item 2, 24 items 1, 4 and 6).

Every case is a refusal: one line on stderr, exit status 2 (or, found while a
log of a fleet runs, exit 1 with the log's row in fleet.csv), no traceback,
nothing written, the user's files as they were. The fleets run on the tests'
in-process Dask cluster (the ``client`` fixture of conftest.py), reached by its
address as a user's ``--scheduler``.
"""

from __future__ import annotations

import errno
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gyrolab.cli import main
from cli_run import one_error_line as _one_line, run_cli as _run
from gyrolab.errors import GyrolabError
from gyrolab.fleet import FLEET_FILES, RUN_FILE, run_fleet, run_log
from gyrolab.outputs import MANIFEST, NAME_MAX, fitting_name

SEED = 20261222
N = 3000  # 30 s at 100 Hz: a short curve, a cheap task
OPTS = ["--per-decade", "5", "--no-plot", "-q"]


def _log(path, seed=SEED):
    rng = np.random.default_rng(seed)
    t = np.arange(N) / 100.0
    frame = pd.DataFrame({"t [s]": t, **{f"g{a} [deg/s]": 0.05 * rng.standard_normal(N) for a in "xyz"}})
    path.parent.mkdir(parents=True, exist_ok=True)
    frame.to_csv(path, index=False, float_format="%.9g")
    return path






def _snapshot(folder):
    """{relative name: bytes} of every file under `folder` (nothing when it does not exist)."""
    folder = Path(folder)
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _leftovers(folder):
    return [p.name for p in Path(folder).rglob("*") if p.name.startswith(".gyrolab-staging-") or ".tmp" in p.name]


@pytest.fixture()
def logs(tmp_path):
    return [_log(tmp_path / "logs" / f"imu{k}.csv", SEED + k) for k in range(2)]


# ---------------------------------------------------------------------------
# fleets: refused before any log runs


def _fleet_case(tmp, logs, kind, fleet):
    """(the --out to give, the logs to give, a fragment of the one line); `fleet(out)` runs a first fleet."""
    out = tmp / "out"
    if kind == "out is the logs' folder":
        return logs[0].parent, logs, "is the folder of the log"
    if kind == "a log inside out":
        inner = [_log(out / "sub" / p.name, SEED + k) for k, p in enumerate(logs)]
        return out, inner, "lies inside the output folder"
    if kind == "out is a file":
        out.write_text("mine\n")
        return out, logs, "is a file, not a folder"
    if kind in FLEET_FILES:  # the user's own fleet.csv (or .parquet, .html) in --out
        out.mkdir()
        (out / kind).write_text("mine\n")
        return out, logs, f"{kind}: was not written by gyrolab"
    fleet(out)
    if kind == "run.json edited":
        path = out / logs[0].name / RUN_FILE
        record = json.loads(path.read_text())
        record["rows"][0]["value"] = 1.0  # a value changed by hand
        path.write_text(json.dumps(record))
        return out, logs, "run.json: was not written by gyrolab"
    if kind == "an output edited":
        (out / logs[1].name / "allan.csv").write_text("mine\n")
        return out, logs, "allan.csv: was not written by gyrolab"
    if kind == "run.json of another log":
        other = _log(tmp / "other" / logs[0].name, SEED + 7)  # the same name, another log
        return out, [other, logs[1]], "holds the run of another log"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["out is the logs' folder", "a log inside out", "out is a file", *FLEET_FILES,
                                  "run.json edited", "an output edited", "run.json of another log"])
def test_a_fleet_refuses_in_one_line_before_any_log_runs(tmp_path, logs, client, capsys, kind):
    address = client.scheduler.address

    def fleet(out):
        assert main(["characterize", *map(str, logs), "--out", str(out), "--scheduler", address, *OPTS]) == 0

    out, given, fragment = _fleet_case(tmp_path, logs, kind, fleet)
    before = {p: p.read_bytes() for p in given}
    snapshot = _snapshot(tmp_path)
    status, _, err = _run(["characterize", *given, "--out", out, "--scheduler", address, *OPTS], capsys)
    assert status == 2
    assert fragment in _one_line(err)
    assert _snapshot(tmp_path) == snapshot  # nothing written, nothing replaced
    assert all(p.read_bytes() == b for p, b in before.items())


def _plants_a_run_json(task):
    """The fleet's task, after a foreign run.json appeared in the log's folder while the fleet ran."""
    with open(Path(task.out_dir).parent.parent / "attempts.txt", "a") as f:
        f.write(task.name + "\n")
    os.makedirs(task.out_dir, exist_ok=True)
    Path(task.out_dir, RUN_FILE).write_text("{}\n")
    return run_log(task)


def test_a_refusal_found_while_a_log_runs_is_its_row_and_not_retried(tmp_path, logs, client):
    out = tmp_path / "out"
    result = run_fleet(logs, out, options={"per_decade": 5}, plot=False, client=client, task=_plants_a_run_json)
    assert [r.name for r in result.failed] == [logs[0].name, logs[1].name]
    for r in result.failed:
        assert "run.json: was not written by gyrolab" in r.message and "unexpected" not in r.message
    rows = pd.read_csv(out / "fleet.csv")
    assert sorted(rows["status"]) == ["error", "error"]
    assert sorted((tmp_path / "attempts.txt").read_text().split()) == sorted(p.name for p in logs)  # once each


def test_a_rerun_with_other_options_redoes_the_logs(tmp_path, logs, client, capsys):
    # the documented choice (docs/outputs.md, Fleets): the fingerprint says which logs' options changed
    address = client.scheduler.address
    out = tmp_path / "out"
    argv = ["characterize", *logs, "--out", out, "--scheduler", address, "--no-plot", "-q"]
    assert _run([*argv, "--per-decade", "5"], capsys)[0] == 0
    status, _, err = _run([*argv, "--per-decade", "6"], capsys)
    assert status == 0, err
    for p in logs:
        record = json.loads((out / p.name / RUN_FILE).read_text())
        assert record["status"] == "ok" and record["options"]["characterize"]["per_decade"] == 6
    status, stdout, _ = _run([*argv[:-1], "--per-decade", "6"], capsys)
    assert status == 0 and "2 ok (2 up to date, skipped)" in stdout


@pytest.mark.parametrize("force", [False, True])
def test_logs_moved_since_are_the_same_logs(tmp_path, logs, client, capsys, force):
    # run.json records the old path; with the old path gone the log is not another one
    address = client.scheduler.address
    out = tmp_path / "out"
    assert _run(["characterize", *logs, "--out", out, "--scheduler", address, *OPTS], capsys)[0] == 0
    moved = tmp_path / "moved"
    (tmp_path / "logs").rename(moved)
    argv = ["characterize", *(moved / p.name for p in logs), "--out", out, "--scheduler", address, *OPTS]
    status, _, err = _run([*argv, *(["--force"] if force else [])], capsys)
    assert status == 0, err


def test_a_full_disk_during_the_summary_keeps_the_previous_one(tmp_path, logs, client, monkeypatch):
    import gyrolab.fleet.run as run_module

    out = tmp_path / "out"
    run_fleet(logs, out, options={"per_decade": 5}, plot=False, client=client)
    before = {name: (out / name).read_bytes() for name in FLEET_FILES}

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(out / "fleet.html"))

    monkeypatch.setattr(run_module, "render_page", full)
    with pytest.raises(run_module.OutputError, match="no space left on the device"):
        run_fleet(logs, out, options={"per_decade": 5}, plot=False, client=client, force=True)
    assert {name: (out / name).read_bytes() for name in FLEET_FILES} == before
    assert _leftovers(out) == []


def test_a_scheduler_that_cannot_be_reached_leaves_no_output_folder(tmp_path, logs):
    # a closed loopback port: a port the system gave out and that nobody listens on now
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "deep" / "out"
    with pytest.raises(GyrolabError, match="127.0.0.1"):
        run_fleet(logs, out, options={"per_decade": 5}, plot=False, scheduler=f"tcp://127.0.0.1:{port}",
                  connect_timeout=2.0)
    assert not (tmp_path / "deep").exists()


# ---------------------------------------------------------------------------
# gyrolab fit and gyrolab simulate: a file gyrolab did not write is never replaced

CURVE = "tau [s],adev\n0.01,0.0100\n0.02,0.0071\n0.04,0.0050\n0.08,0.0036\n0.16,0.0026\n0.32,0.0019\n"
FIT = ["--units", "deg/s", "--samples", "100000", "--sample-rate", "100", "--no-plot", "-q"]


@pytest.mark.parametrize("kind, fragment", [
    ("terms.json", "terms.json: was not written by gyrolab"),
    ("allan.png", "allan.png: was not written by gyrolab"),
    ("out is a file", "is a file, not a folder"),
    ("curve inside out", "would overwrite the input"),
])
def test_fit_never_replaces_a_users_file(tmp_path, capsys, kind, fragment):
    curve = tmp_path / "curve.csv"
    curve.write_text(CURVE)
    out = tmp_path / "out"
    if kind == "out is a file":
        out.write_text("mine\n")
    elif kind == "curve inside out":
        out.mkdir()
        curve = out / "terms.json"
        curve.write_text(CURVE)
    else:
        out.mkdir()
        (out / kind).write_text("mine\n")
    snapshot = _snapshot(tmp_path)
    argv = ["fit", curve, *FIT, "--out", out]
    if kind == "allan.png":
        argv.remove("--no-plot")
    status, _, err = _run(argv, capsys)
    assert status == 2
    assert fragment in _one_line(err)
    assert _snapshot(tmp_path) == snapshot


def test_fit_writes_its_outputs_with_a_manifest_and_replaces_them(tmp_path, capsys):
    curve = tmp_path / "curve.csv"
    curve.write_text(CURVE)
    out = tmp_path / "out"
    for _ in range(2):  # the second run replaces the first run's files
        status, _, err = _run(["fit", curve, *FIT, "--out", out], capsys)
        assert status == 0, err
    manifest = json.loads((out / MANIFEST).read_text())
    assert sorted(manifest["files"]) == ["terms.json"] and manifest["writer"].startswith("gyrolab fit")
    assert sorted(p.name for p in out.iterdir()) == sorted([MANIFEST, "terms.json"])


@pytest.mark.parametrize("truth, force, fragment", [
    ('{"generator": "gyrolab simulate (0.1.0)"}', False, "exists (the truth file of x.csv); pass --force"),
    ('{"mine": 1}', False, "exists (the truth file of x.csv); pass --force"),
    ('{"mine": 1}', True, "is not a truth file gyrolab wrote"),
])
def test_simulate_never_replaces_a_truth_file_unasked_or_not_its_own(tmp_path, capsys, truth, force, fragment):
    (tmp_path / "x.truth.json").write_text(truth)
    status, _, err = _run(["simulate", tmp_path / "x.csv", "--samples", "1000", *(["--force"] if force else [])],
                          capsys)
    assert status == 2
    assert fragment in _one_line(err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.truth.json"]
    assert (tmp_path / "x.truth.json").read_text() == truth


def test_simulate_with_force_replaces_its_own_log_and_truth(tmp_path, capsys):
    argv = ["simulate", tmp_path / "x.csv", "--samples", "1000", "-q"]
    assert _run(argv, capsys)[0] == 0
    status, _, err = _run([*argv, "--force", "--seed", "1"], capsys)
    assert status == 0, err
    assert json.loads((tmp_path / "x.truth.json").read_text())["seed"] == 1


# ---------------------------------------------------------------------------
# names


@pytest.mark.parametrize("stem_bytes", [240, 244, 245, 251])
def test_simulate_a_long_name_writes_or_says_it_is_too_long(tmp_path, capsys, stem_bytes):
    # a 240-byte stem once failed in the temporary folder's name; <stem>.truth.json is the stem + 11 bytes
    out = tmp_path / ("s" * stem_bytes + ".csv")
    status, _, err = _run(["simulate", out, "--samples", "1000", "-q"], capsys)
    if stem_bytes + len(".truth.json") <= NAME_MAX:
        assert status == 0, err
        assert out.is_file() and (tmp_path / ("s" * stem_bytes + ".truth.json")).is_file()
        assert _leftovers(tmp_path) == []
    else:
        assert status == 2
        assert "is 256 bytes" in _one_line(err) or "is 262 bytes" in _one_line(err)
        assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name, suffix", [("a" * 10, ".gyrolab"), ("a" * 247, ".gyrolab"), ("a" * 248, ".gyrolab"),
                                          ("é" * 200, ".gyrolab"), ("b" * 400, "")])
def test_fitting_name_keeps_short_names_and_cuts_long_ones_apart(name, suffix):
    short = fitting_name(name, suffix)
    assert len(short.encode()) <= NAME_MAX and short.endswith(suffix)
    if len((name + suffix).encode()) <= NAME_MAX:
        assert short == name + suffix
    else:  # a different name after the cut stays a different short name, and the same name the same one
        assert short != fitting_name(name[:-1] + "z", suffix) and short == fitting_name(name, suffix)
        short.encode().decode()  # never cut inside a character


def test_fit_default_output_folder_of_a_long_curve_name_is_shortened(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    curve = tmp_path / ("c" * 250 + ".csv")
    curve.write_text(CURVE)
    status, _, err = _run(["fit", curve, *FIT], capsys)
    assert status == 0, err
    (folder,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    assert folder.name == fitting_name(curve.name, ".gyrolab") and (folder / "terms.json").is_file()


def test_names_with_newlines_quotes_and_markup_are_quoted_in_csv_and_escaped_in_html(tmp_path, client, capsys):
    names = ['a<b>"q",c.csv', "new\nline.csv"]
    logs = [_log(tmp_path / "logs" / n, SEED + k) for k, n in enumerate(names)]
    out = tmp_path / "out"
    status, _, err = _run(["characterize", *logs, "--out", out, "--scheduler", client.scheduler.address, *OPTS],
                          capsys)
    assert status == 0, err
    assert sorted(pd.read_csv(out / "fleet.csv")["log"].unique()) == sorted(names)  # quoted: read back whole
    assert sorted(pd.read_parquet(out / "fleet.parquet")["log"].unique()) == sorted(names)
    html = (out / "fleet.html").read_text()
    assert "<b>" not in html and "a&lt;b&gt;&quot;q&quot;,c.csv" in html
    assert "new\nline" not in html and "new\\nline.csv" in html  # the newline shown, not a line break


# ---------------------------------------------------------------------------
# messages


@pytest.mark.parametrize("argv, fragment", [
    (["characterize", "{log}", "--per-decade", "1000000000"], "--per-decade 1000000000 is more than 100"),
    (["characterize", "{log}", "--sample-rate", "1e-320", "--time-column", "none"],
     "--sample-rate must be at least 2.23e-308"),
    (["fit", "{curve}", "--units", "deg/s", "--samples", "100000", "--sample-rate", "1e-320"],
     "--sample-rate must be at least 2.23e-308"),
    (["fit", "{curve}", "--units", "deg/s", "--samples", "100000", "--sample-rate", "100", "--out", "{file}"],
     "is a file, not a folder"),
    (["characterize", "{log}", "{log2}", "--out", "{file}"], "is a file, not a folder"),
    (["characterize", "{log}", "--out", "{file}"], "is a file, not a folder"),
])
def test_messages_are_one_line_without_warnings(tmp_path, capsys, recwarn, argv, fragment):
    values = {"log": _log(tmp_path / "a.csv"), "log2": _log(tmp_path / "b.csv", SEED + 1),
              "curve": tmp_path / "curve.csv", "file": tmp_path / "file"}
    values["curve"].write_text(CURVE)
    values["file"].write_text("mine\n")
    status, _, err = _run([a.format(**values) for a in argv], capsys)
    assert status == 2
    assert fragment in _one_line(err)
    assert [w for w in recwarn if issubclass(w.category, RuntimeWarning)] == []
    assert (tmp_path / "file").read_text() == "mine\n"


def test_a_closed_stdout_ends_quietly_as_unix_tools_do(tmp_path):
    # `gyrolab ... | head` where head has gone: exit 128 + SIGPIPE, nothing on stderr
    proc = subprocess.Popen([sys.executable, "-m", "gyrolab", "simulate", str(tmp_path / "x.csv"), "--samples",
                             "1000"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=tmp_path)
    proc.stdout.close()  # before the command prints (its imports alone take longer than this)
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert err == ""
    assert (tmp_path / "x.csv").is_file()  # the outputs were complete before the line was printed


def test_report_shows_papermill_bars_only_on_a_terminal(tmp_path, capsys, monkeypatch):
    import gyrolab.report

    seen = {}

    def build_for_log(log, out, **kwargs):
        seen.update(kwargs)
        return Path(out) / "index.html"

    monkeypatch.setattr(gyrolab.report, "build_for_log", build_for_log)
    status, _, err = _run(["report", "--log", _log(tmp_path / "a.csv"), "--out", tmp_path / "r"], capsys)
    assert status == 0, err
    assert seen["progress"] is False  # pytest's stderr is not a terminal

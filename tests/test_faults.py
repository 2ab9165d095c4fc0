"""Faults a hostile user (or bad luck) brings: foreign files and links in --out, interrupts, a full disk, FIFOs.

The promise tested (issue 10): gyrolab deletes or replaces only what it wrote
(gyrolab.outputs' manifest); an interrupted or failed run leaves the previous
set of outputs complete, never a mix, and no temporary file; every failure is
one line on stderr naming the file, exit status 2 (130 for SIGINT).
"""

from __future__ import annotations

import hashlib
import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gyrolab import outputs
from gyrolab import GyrolabError
from gyrolab.characterize import OUTPUT_FILES, characterize, write_outputs
from cli_run import one_error_line as _one_line, run_cli as _run
from gyrolab.io import file_sha256, read_imu_log, write_imu_bag
from gyrolab.outputs import MANIFEST, OutputError, OutputFolder

SEED = 11
HEADER = "t [s],gx [deg/s],gy [deg/s],gz [deg/s]"

def _log(path, n=400, seed=SEED, scale=0.05, accel=False):
    """A 100 Hz CSV of white gyro noise [deg/s]; with `accel`, an accelerometer too (gravity on z [m/s^2])."""
    rng = np.random.default_rng(seed)
    g = rng.normal(0.0, scale, (n, 6 if accel else 3))
    if accel:
        g[:, 5] += 9.80665
    header = HEADER + (",ax [m/s^2],ay [m/s^2],az [m/s^2]" if accel else "")
    rows = [",".join(repr(float(v)) for v in (i * 0.01, *g[i])) for i in range(n)]
    path.write_text(header + "\n" + "\n".join(rows) + "\n", encoding="utf-8")
    return path



def _snapshot(folder):
    """{relative name: bytes} of every file under `folder` (links reported as such)."""
    out = {}
    for p in sorted(Path(folder).rglob("*")):
        rel = p.relative_to(folder).as_posix()
        if p.is_symlink():
            out[rel] = ("link", os.readlink(p))
        elif p.is_file():
            out[rel] = p.read_bytes()
    return out

def _leftovers(folder):
    """Staging folders and temporary files gyrolab might have left."""
    return [p.name for p in Path(folder).rglob("*")
            if p.name.startswith(".gyrolab-staging-") or p.name.endswith(".tmp")]

@pytest.fixture()
def char(tmp_path):  # with an accelerometer, so that the set holds every file (kalibr_imu.yaml needs one)
    log = read_imu_log(_log(tmp_path / "log.csv", accel=True))
    return characterize(log)

# ---------------------------------------------------------------------------
# the manifest: only what gyrolab wrote is replaced

def test_rerun_replaces_own_files_and_lists_them(tmp_path, char):
    out = tmp_path / "out"
    write_outputs(char, out, plot=False)
    manifest = json.loads((out / MANIFEST).read_text())
    assert sorted(manifest["files"]) == sorted(n for n in OUTPUT_FILES if n != "allan.png")
    for name, entry in manifest["files"].items():
        assert entry["sha256"] == file_sha256(out / name)
    (out / "notes.txt").write_text("mine\n")  # a user's file beside the outputs is left alone
    write_outputs(char, out, plot=False)
    assert (out / "notes.txt").read_text() == "mine\n"
    assert _leftovers(out) == []

@pytest.mark.parametrize("name", ["allan.csv", "kalibr_imu.yaml"])
def test_foreign_file_where_gyrolab_writes_is_refused(tmp_path, capsys, name):
    log = _log(tmp_path / "log.csv")
    out = tmp_path / "out"
    out.mkdir()
    (out / name).write_text("the user's own file\n")
    before = _snapshot(out)
    status, _, err = _run(["characterize", log, "--out", out, "--no-plot", "-q"], capsys)
    assert status == 2
    line = _one_line(err)
    assert str(out / name) in line and "manifest" in line
    assert _snapshot(out) == before

def test_changed_output_is_not_replaced(tmp_path, char):
    out = tmp_path / "out"
    write_outputs(char, out, plot=False)
    (out / "allan.csv").write_text("edited by hand\n")
    with pytest.raises(OutputError, match="allan.csv"):
        write_outputs(char, out, plot=False)
    assert (out / "allan.csv").read_text() == "edited by hand\n"

def test_symlink_in_out_is_refused_and_its_target_untouched(tmp_path, capsys):
    log = _log(tmp_path / "log.csv")
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim.png"
    victim.write_bytes(b"precious")
    (out / "allan.png").symlink_to(victim)
    status, _, err = _run(["characterize", log, "--out", out, "-q"], capsys)
    assert status == 2
    assert "symbolic link" in _one_line(err)
    assert victim.read_bytes() == b"precious"
    assert (out / "allan.png").is_symlink()

def test_hard_link_to_an_output_is_refused(tmp_path, char):
    out = tmp_path / "out"
    write_outputs(char, out, plot=False)
    other = tmp_path / "kept.json"
    os.link(out / "characterization.json", other)
    before = other.read_bytes()
    with pytest.raises(OutputError, match="hard links"):
        write_outputs(char, out, plot=False)
    assert other.read_bytes() == before

def test_out_that_is_a_file_says_so(tmp_path, capsys):
    log = _log(tmp_path / "log.csv")
    target = tmp_path / "afile"
    target.write_text("x")
    status, _, err = _run(["characterize", log, "--out", target, "-q"], capsys)
    assert status == 2
    line = _one_line(err)
    assert str(target) in line and "is a file" in line

def test_out_inside_a_bag_folder_is_refused(tmp_path, capsys):
    bag = tmp_path / "bag"
    rng = np.random.default_rng(SEED)
    n = 300
    write_imu_bag(bag, np.arange(n) * 0.01, rng.normal(0, 0.05, (n, 3)), None, storage="sqlite3")
    before = _snapshot(bag)
    status, _, err = _run(["characterize", bag, "--out", bag / "results", "-q"], capsys)
    assert status == 2
    assert "inside the input" in _one_line(err)
    assert _snapshot(bag) == before

def test_output_named_like_the_input_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    log = _log(out / "allan.csv")  # the input itself sits where an output would go
    before = log.read_bytes()
    status, _, err = _run(["characterize", log, "--out", out, "--no-plot", "-q"], capsys)
    assert status == 2
    _one_line(err)
    assert log.read_bytes() == before

# ---------------------------------------------------------------------------
# a set, not files: failures and interrupts leave the previous set whole

def test_write_error_keeps_previous_set(tmp_path, char, monkeypatch):
    out = tmp_path / "out"
    write_outputs(char, out, plot=False)
    before = _snapshot(out)

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(out / "x"))

    import gyrolab.characterize.files as ch  # where write_outputs looks the writer up

    monkeypatch.setattr(ch, "kalibr_yaml_text", full)  # the last file of the set fails
    with pytest.raises(OutputError, match="no space left"):
        write_outputs(char, out, plot=False)
    assert _snapshot(out) == before
    assert _leftovers(out) == []

def test_interrupt_during_the_swap_is_held_until_the_set_is_complete(tmp_path, char, monkeypatch):
    out = tmp_path / "out"
    write_outputs(char, out, plot=False)
    real_replace = os.replace
    calls = []

    def replace_and_interrupt(src, dst):
        real_replace(src, dst)
        if not calls:
            calls.append(dst)
            signal.raise_signal(signal.SIGINT)  # arrives between the first rename and the next

    monkeypatch.setattr(outputs.os, "replace", replace_and_interrupt)
    new = characterize(read_imu_log(_log(tmp_path / "log2.csv", seed=SEED + 1)))
    with pytest.raises(KeyboardInterrupt):
        write_outputs(new, out, plot=False, inputs=[])
    monkeypatch.setattr(outputs.os, "replace", real_replace)
    doc = json.loads((out / "characterization.json").read_text())
    assert doc["input"]["name"] == "log2.csv"  # the new set, complete
    manifest = json.loads((out / MANIFEST).read_text())
    assert "pending" not in manifest
    for name, entry in manifest["files"].items():
        assert entry["sha256"] == file_sha256(out / name)
    assert _leftovers(out) == []

def test_a_commit_killed_half_way_is_finished_by_the_next_run(tmp_path):
    out = tmp_path / "out"
    with OutputFolder(out, writer="test") as tx:
        tx.write_text("a.txt", "old a\n")
        tx.write_text("b.txt", "old b\n")
    # what a SIGKILL after the journal and the first rename leaves:
    tx = OutputFolder(out, writer="test").__enter__()
    tx.write_text("a.txt", "new a\n")
    tx.write_text("b.txt", "new b\n")
    staged = tx.staging
    files = {n: {"sha256": hashlib.sha256((staged / n).read_bytes()).hexdigest(), "bytes": (staged / n).stat().st_size}
             for n in ("a.txt", "b.txt")}
    journal = {"format": "gyrolab-outputs/1", "writer": "test", "files": files,
               "pending": {"staging": staged.name, "remove": []}}
    (out / MANIFEST).write_text(json.dumps(journal))
    os.replace(staged / "a.txt", out / "a.txt")
    outputs.check_output_folder(out, ["a.txt", "b.txt"])  # a check before the next run: both are gyrolab's
    with OutputFolder(out, writer="test", replace_all=False) as tx2:  # the next run recovers first
        tx2.write_text("c.txt", "c\n")
    assert (out / "a.txt").read_text() == "new a\n"  # rolled forward: the new set, complete
    assert (out / "b.txt").read_text() == "new b\n"
    assert json.loads((out / MANIFEST).read_text())["files"].keys() == {"a.txt", "b.txt", "c.txt"}
    assert _leftovers(out) == []

def _cli(*args, **kwargs):
    return subprocess.Popen([sys.executable, "-m", "gyrolab.cli", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kwargs)

def _gyrolab(*args):
    """The ``gyrolab`` command as a user runs it: the console script (make venv), else ``python -m gyrolab``."""
    script = Path(sys.executable).with_name("gyrolab")
    cmd = [str(script)] if script.is_file() else [sys.executable, "-m", "gyrolab"]
    return subprocess.Popen([*cmd, *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


# Moments in the run of `gyrolab characterize`, each told by what the kernel shows of the process
# (/proc), not by a time since it started: on a loaded machine the interpreter alone can take a
# second to start, and a fixed sleep then hit another moment than the one meant (the former test,
# with sleeps of 1-3.5 s, once saw the signal land before any handler of gyrolab's: see below). And
# through the console script, not `python -m gyrolab.cli` as before: under -m, CPython ends a run whose
# interrupt landed in code run by exec (dataclasses, numba) with SIGINT (-2) even after the one line
# and exit(130) (see gyrolab/__main__.py), the other way the former test failed under load.
def _handler_installed(pid, seen):
    # gyrolab.__main__ catches SIGTERM as well as SIGINT; the interpreter alone catches only SIGINT
    status = Path(f"/proc/{pid}/status").read_text()
    caught = int(next(line.split()[1] for line in status.splitlines() if line.startswith("SigCgt:")), 16)
    return bool(caught & (1 << (signal.SIGTERM - 1)))


def _importing_numpy(pid, seen):
    return "_multiarray_umath" in Path(f"/proc/{pid}/maps").read_text()


def _log_open(pid, seen):
    names = {os.path.basename(os.readlink(f"/proc/{pid}/fd/{fd}")) for fd in _fds(pid)}
    return "log2.csv" in names


def _analysing(pid, seen):
    # the log was open (read) and is closed again: the analysis runs, nothing is written yet
    seen["read"] = seen.get("read", False) or _log_open(pid, seen)
    return seen["read"] and not _log_open(pid, seen)


def _fds(pid):
    out = []
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            os.readlink(f"/proc/{pid}/fd/{fd}")
            out.append(fd)
        except OSError:
            pass
    return out


MOMENTS = {
    # (what must have happened, then how long to wait [s])
    "start-up +0.05 s": (_handler_installed, 0.05),
    "start-up +0.3 s": (_handler_installed, 0.3),
    "start-up +1 s": (_handler_installed, 1.0),
    "importing numpy": (_importing_numpy, 0.0),
    "reading the log": (_log_open, 0.0),
    "mid-computation": (_analysing, 0.0),
}


def _wait_for(proc, moment, timeout=120.0):
    """Poll /proc until `moment` (a MOMENTS test) holds; False if the process ended first."""
    seen = {}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            return False
        try:
            if moment(proc.pid, seen):
                return True
        except (OSError, StopIteration):  # the process is ending, or /proc not yet filled in
            pass
        time.sleep(0.001)
    raise AssertionError(f"{moment.__name__} not seen in {timeout} s")


def test_an_interrupt_while_the_read_overlaps_the_imports_lands_after_them(monkeypatch):
    # raised inside an import, an interrupt can leave the import's lock taken while the reading thread
    # imports too, which then waits for ever
    from gyrolab import _kernels
    from gyrolab.characterize import pipeline

    done = []

    def warm_start():  # the signal arrives in the middle of the imports
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
        done.append("imports finished")

    monkeypatch.setattr(_kernels, "warm_start", warm_start)
    with pytest.raises(KeyboardInterrupt):
        pipeline._read_while_warming(lambda: time.sleep(0.2))
    assert done == ["imports finished"]


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="the moments are read from Linux's /proc")
@pytest.mark.parametrize("moment", list(MOMENTS))
def test_sigint_at_any_moment_ends_with_one_line_and_130(tmp_path, capsys, moment):
    """SIGINT from the first statement of gyrolab on: exit 130, one line, the previous outputs intact.

    The moments are told by /proc, so that a loaded machine cannot shift them. Before gyrolab's
    first statement the interpreter itself is starting (its `site` import, ~0.1 s here), which no
    program can change: there a signal kills the process silently (a shell shows status 130) or
    with the interpreter's traceback. From the handler on (gyrolab.__main__, before numpy, pandas
    and numba are imported) every moment is gyrolab's. The run can finish before the signal lands
    (a fast machine, a late moment): then it exits 0 with the new set complete, never a mix.
    """
    test, delay = MOMENTS[moment]
    log = _log(tmp_path / "log.csv", n=20000)
    out = tmp_path / "out"
    status, _, err = _run(["characterize", log, "--out", out, "--no-plot", "-q"], capsys)
    assert status == 0, err
    before = _snapshot(out)
    log2 = _log(tmp_path / "log2.csv", n=200000, seed=SEED + 5)
    proc = _gyrolab("characterize", log2, "--out", out, "--no-plot", "-q")
    try:
        reached = _wait_for(proc, test)
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "Traceback" not in err
    if proc.returncode == 130:
        assert _one_line(err) == "gyrolab: error: interrupted; previous outputs kept"
        assert _snapshot(out) == before
    else:
        # finished before the signal landed (only a late moment on a fast machine can): the new set,
        # complete, and the interrupt ignored after it
        assert reached and delay >= 1.0, f"{moment}: exit {proc.returncode}, {err!r}"
        assert proc.returncode == 0 and err == "", err
        doc = json.loads((out / "characterization.json").read_text())
        assert doc["input"]["name"] == "log2.csv"
        manifest = json.loads((out / MANIFEST).read_text())
        assert all(entry["sha256"] == hashlib.sha256((out / name).read_bytes()).hexdigest()
                   for name, entry in manifest["files"].items())
    assert _leftovers(out) == []


def test_an_interrupt_held_back_during_the_swap_says_the_new_set_is_complete(tmp_path, capsys, monkeypatch):
    """A SIGINT that lands while the set is swapped in is delivered after the swap: exit 130, and the line
    does not claim the previous outputs were kept (the folder holds the new set, complete)."""
    log = _log(tmp_path / "log.csv")
    out = tmp_path / "out"
    status, _, err = _run(["characterize", log, "--out", out, "--no-plot", "-q"], capsys)
    assert status == 0, err
    real_replace = os.replace
    sent = []

    def replace(src, dst):
        real_replace(src, dst)
        if not sent and Path(dst).name == MANIFEST:  # the journal: the first rename of the swap
            sent.append(dst)
            signal.raise_signal(signal.SIGINT)  # held back by deferred_signals until the swap is done

    monkeypatch.setattr(outputs.os, "replace", replace)
    log2 = _log(tmp_path / "log2.csv", seed=SEED + 1)
    status, _, err = _run(["characterize", log2, "--out", out, "--no-plot", "-q"], capsys)
    assert status == 130 and sent
    line = _one_line(err)
    assert line.startswith("gyrolab: error: interrupted; previous outputs kept, except in ") and str(out) in line
    assert json.loads((out / "characterization.json").read_text())["input"]["name"] == "log2.csv"
    assert _leftovers(out) == []


# ---------------------------------------------------------------------------
# a full disk (a real one: a 1 MiB tmpfs)

@pytest.fixture()
def small_disk(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("mounting a 1 MiB tmpfs needs root (the full-disk test runs as root, e.g. in CI)")
    mnt = tmp_path / "disk"
    mnt.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mnt)], capture_output=True,
                          text=True)
    if done.returncode != 0:
        pytest.skip(f"mount -t tmpfs failed ({done.stderr.strip()}): no full-disk test here")
    yield mnt
    subprocess.run(["umount", str(mnt)], check=True)

def test_full_disk_names_the_file_and_keeps_the_previous_set(tmp_path, small_disk, capsys):
    log = _log(tmp_path / "log.csv")
    out = small_disk / "out"
    status, _, err = _run(["characterize", log, "--out", out, "--no-plot", "-q"], capsys)
    assert status == 0, err
    before = _snapshot(out)
    filler = small_disk / "filler"
    with open(filler, "wb", buffering=0) as f:  # fill the disk to its last block (unbuffered)
        try:
            while True:
                f.write(b"\0" * 4096)

        except OSError as exc:
            assert exc.errno == errno.ENOSPC
    status, _, err = _run(["characterize", log, "--out", out, "-q"], capsys)
    assert status == 2
    line = _one_line(err)
    assert "no space left" in line and str(out) in line
    assert _snapshot(out) == before
    assert _leftovers(out) == []

# ---------------------------------------------------------------------------
# inputs that are not regular files

def test_fifo_as_log_is_refused_up_front(tmp_path):
    fifo = tmp_path / "log.csv"
    os.mkfifo(fifo)
    proc = _cli("characterize", fifo, "--out", tmp_path / "out", "-q")
    try:
        _, err = proc.communicate(timeout=60)  # hung forever before
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 2
    line = _one_line(err)
    assert str(fifo) in line and "not a regular file" in line


def test_outputs_of_a_gyrolab_before_manifests_are_replaced(tmp_path, char):
    """A folder written before manifests existed (characterization.json with gyrolab_version) is adopted."""
    out = tmp_path / "out"
    write_outputs(char, out, plot=False)
    (out / MANIFEST).unlink()
    (out / "mine.txt").write_text("kept\n")
    write_outputs(char, out, plot=False)
    assert MANIFEST in os.listdir(out) and (out / "mine.txt").read_text() == "kept\n"


def test_a_second_build_waits_or_is_refused(tmp_path):
    with outputs.build_lock(tmp_path / "r"):
        with pytest.raises(OutputError, match="another gyrolab process"):
            with outputs.build_lock(tmp_path / "r", wait=False):
                pass
    with outputs.build_lock(tmp_path / "r", wait=False):  # released with the first
        pass


# ---------------------------------------------------------------------------
# the report: a user's files in its folders, concurrent builds, a partial index

SLOW_BODY = """
import time
from gyrolab.report import save_values
time.sleep(pause)
save_values(out_dir, "tiny", {"title": "Tiny", "quoted": {"answer": 42}, "figures": []})
"""


def _tiny_notebook(path, body=SLOW_BODY):
    import nbformat
    from nbformat.v4 import new_code_cell, new_notebook

    params = new_code_cell('out_dir = "unused"  # output folder\npause = 0.0  # [s]\nlog = ""  # a log it reads')
    params.metadata["tags"] = ["parameters"]
    nb = new_notebook(cells=[params, new_code_cell(body)])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, path)
    return path


def _report_is_complete(out):
    manifest = json.loads((out / MANIFEST).read_text())
    assert "pending" not in manifest
    assert sorted(manifest["files"]) == ["tiny.html", "tiny.ipynb", "tiny.values.json"]
    for name, entry in manifest["files"].items():
        assert entry["sha256"] == file_sha256(out / name)
    assert json.loads((out / "tiny.values.json").read_text())["quoted"] == {"answer": 42}
    assert _leftovers(out) == []


@pytest.mark.notebook
def test_a_users_log_inside_the_notebook_folder_survives(tmp_path):
    """`report --log OUT/fig1/mylog.csv --out OUT` deleted the log: now only gyrolab's files are replaced."""
    from gyrolab.report import run_notebook

    nb = _tiny_notebook(tmp_path / "tiny.ipynb")
    out = tmp_path / "report" / "tiny"
    out.mkdir(parents=True)
    log = _log(out / "mylog.csv")
    sibling = out / "notes.txt"
    sibling.write_text("mine\n")
    before = log.read_bytes()
    for _ in range(2):  # a first build and a rebuild
        run_notebook(nb, out, {"log": str(log)}, progress=False)
    assert log.read_bytes() == before and sibling.read_text() == "mine\n"
    _report_is_complete(out)


@pytest.mark.notebook
def test_a_users_file_under_a_report_name_is_refused(tmp_path):
    from gyrolab.report import run_notebook

    nb = _tiny_notebook(tmp_path / "tiny.ipynb")
    out = tmp_path / "report" / "tiny"
    out.mkdir(parents=True)
    (out / "tiny.html").write_text("my own page\n")
    with pytest.raises(OutputError, match="tiny.html"):
        run_notebook(nb, out, progress=False)
    assert (out / "tiny.html").read_text() == "my own page\n"
    assert _leftovers(out) == []


@pytest.mark.notebook
def test_two_concurrent_builds_end_with_a_complete_report(tmp_path):
    nb = _tiny_notebook(tmp_path / "tiny.ipynb")
    out = tmp_path / "report" / "tiny"
    cmd = [sys.executable, "-m", "gyrolab.report", "run", str(nb), str(out), "--no-progress", "-p", "pause", "2"]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [p.communicate(timeout=300) for p in procs]
    for p, (_, err) in zip(procs, results):
        assert p.returncode == 0, err  # the second waited for the first (the folder's build lock)
    _report_is_complete(out)


FIGURE_BODY = """
from matplotlib.figure import Figure
from gyrolab.report import save_values, show_figure
fig = Figure(figsize=(2, 1.5))
fig.add_subplot().plot([0, 1], [1, 0])
show_figure(fig, out_dir, "tiny_curve")
save_values(out_dir, "tiny", {"title": "Tiny", "quoted": {"answer": 42}, "figures": ["tiny_curve"]})
"""


def _old_report_folder(tmp_path):
    """A notebook folder as a gyrolab before manifests left it: no manifest, and (a run stopped short) no values file."""
    from gyrolab.report import run_notebook

    nb = _tiny_notebook(tmp_path / "tiny.ipynb", body=FIGURE_BODY)
    out = tmp_path / "report" / "tiny"
    run_notebook(nb, out, progress=False)
    (out / MANIFEST).unlink()
    (out / "tiny.values.json").unlink()
    assert sorted(os.listdir(out)) == [".gyrolab-build.lock", "tiny.html", "tiny.ipynb", "tiny_curve.png",
                                       "tiny_curve.svg"]
    return nb, out


@pytest.mark.notebook
def test_an_old_report_folder_without_its_values_file_is_rebuilt_with_a_note(tmp_path, capsys):
    """Before, refused until `make clean`; its files are all recognisably gyrolab's, so it is rebuilt."""
    from gyrolab.report import old_report_folder, run_notebook

    nb, out = _old_report_folder(tmp_path)
    assert old_report_folder(out, "tiny")
    run_notebook(nb, out, progress=False)
    line = _one_line(capsys.readouterr().err)
    assert "note:" in line and "before manifests" in line and "rebuilt" in line
    manifest = json.loads((out / MANIFEST).read_text())
    assert sorted(manifest["files"]) == ["tiny.html", "tiny.ipynb", "tiny.values.json", "tiny_curve.png",
                                         "tiny_curve.svg"]
    assert _leftovers(out) == []


@pytest.mark.notebook
@pytest.mark.parametrize("foreign", ["notes.txt", "tiny_mine.png", "tiny.html"])
def test_an_old_report_folder_with_a_foreign_file_is_not_adopted(tmp_path, foreign):
    """A file gyrolab does not recognise as its own (a user's note, a hand-made figure, a page of the user's
    under the report's name) makes the old folder not demonstrably gyrolab's: refused, nothing deleted."""
    from gyrolab.report import old_report_folder, run_notebook

    nb, out = _old_report_folder(tmp_path)
    (out / foreign).write_bytes(b"\x89PNG\r\n\x1a\nmine" if foreign.endswith(".png") else b"<p>mine</p>\n")
    before = _snapshot(out)
    assert not old_report_folder(out, "tiny")
    with pytest.raises(OutputError, match=r"tiny\.(html|ipynb)"):
        run_notebook(nb, out, progress=False)
    assert _snapshot(out) == before
    assert _leftovers(out) == []


def test_the_index_refuses_while_a_values_file_is_missing(tmp_path):
    from gyrolab.report import build_index, save_values

    save_values(tmp_path / "fig1", "fig1", {"title": "Fig. 1", "figures": []})
    with pytest.raises(GyrolabError, match=r"fig2\.values\.json: missing"):
        build_index(tmp_path, ["fig1", "fig2"])
    assert not (tmp_path / "index.html").exists()


# ---------------------------------------------------------------------------
# one line, naming the file, for every reachable failure


def _messages_case(tmp, kind):
    """(argv after 'characterize', the file the message must name, a fragment it must hold)."""
    import gzip

    log = _log(tmp / "log.csv", n=3000)
    if kind == "utf16":
        p = tmp / "u16.csv"
        p.write_bytes(log.read_text().encode("utf-16"))
        return [p], p, "UTF-16"
    if kind == "decimal comma":
        p = tmp / "comma.csv"
        p.write_text(log.read_text().replace(",", ";").replace(".", ","))
        return [p], p, "decimal commas"
    if kind == "gzip cut short":
        p = tmp / "cut.csv.gz"
        p.write_bytes(gzip.compress(log.read_bytes() * 20, mtime=0)[:70_000])
        return [p], p, "ends before its end-of-stream marker"
    if kind == "gzip crc":
        data = bytearray(gzip.compress(log.read_bytes(), mtime=0))
        data[-6] ^= 0xFF  # a byte of the CRC-32 in the trailer
        p = tmp / "crc.csv.gz"
        p.write_bytes(bytes(data))
        return [p], p, "CRC check failed"
    if kind == "1e300 sample":
        lines = log.read_text().splitlines()
        cells = lines[100].split(",")
        cells[1] = "1e300"
        lines[100] = ",".join(cells)
        p = tmp / "huge.csv"
        p.write_text("\n".join(lines) + "\n")
        return [p], p, "overflows"
    if kind == "sample rate 1e-300":
        return [log, "--time-column", "none", "--sample-rate", "1e-300"], log, "overflows"
    if kind == "ROS 1 bag cut short":
        bag = write_imu_bag(tmp / "imu.bag", np.arange(500) * 0.01, np.zeros((500, 3)) + 0.1, None)
        data = Path(bag).read_bytes()
        Path(bag).write_bytes(data[: len(data) // 2])
        return [bag], Path(bag), "rosbag reindex"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["utf16", "decimal comma", "gzip cut short", "gzip crc", "1e300 sample",
                                  "sample rate 1e-300", "ROS 1 bag cut short"])
def test_one_line_naming_the_file(tmp_path, capsys, kind):
    argv, named, fragment = _messages_case(tmp_path, kind)
    before = named.read_bytes()
    status, _, err = _run(["characterize", *argv, "--out", tmp_path / "out", "--no-plot", "-q"], capsys)
    assert status == 2
    line = _one_line(err)
    assert str(named) in line and fragment in line, line
    assert "ros2 bag reindex" not in line
    assert named.read_bytes() == before
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv, fragment", [
    (["--samples", "100000000000000"], "more than fit in this machine's memory"),
    (["--samples", "1000", "--seed", "-1"], "--seed must be a whole number >= 0"),
    (["--sample-rate", "1e300", "--duration", "1e300"], "more samples than can be counted"),
])
def test_simulate_refuses_absurd_requests_in_one_line(tmp_path, capsys, argv, fragment):
    status, _, err = _run(["simulate", tmp_path / "x.csv", *argv], capsys)
    assert status == 2
    assert fragment in _one_line(err)
    assert list(tmp_path.iterdir()) == []


def test_simulate_into_a_missing_folder_names_it(tmp_path, capsys):
    status, _, err = _run(["simulate", tmp_path / "nowhere" / "x.csv", "--samples", "1000"], capsys)
    assert status == 2
    assert f"{tmp_path / 'nowhere'}: the folder for x.csv does not exist" in _one_line(err)


def test_an_unrelated_meta_json_beside_a_csv_is_ignored_with_a_note(tmp_path):
    log = _log(tmp_path / "log.csv")
    (tmp_path / "log.meta.json").write_text('{"camera": "not gyrolab"}')
    read = read_imu_log(log)
    assert read.format == "csv"
    assert any("log.meta.json" in n and "not a gyrolab raw-log meta" in n for n in read.inferred["notes"])


def test_saturated_samples_get_a_note(tmp_path):
    rng = np.random.default_rng(SEED)
    counts = np.round(rng.normal(0.0, 20.0, (2000, 3)))
    counts[::100, 0] = 32767  # pinned at the int16 limit, as a saturated MPU-6050 reports
    rows = [",".join(repr(float(v)) for v in (i * 0.01, *counts[i])) for i in range(2000)]
    p = tmp_path / "counts.csv"
    p.write_text("t [s],gx [counts],gy [counts],gz [counts]\n" + "\n".join(rows) + "\n")
    char = characterize(read_imu_log(p, sensitivity=131.0))
    assert any("gyro x: 20 sample(s) at the int16 full scale" in n for n in char.notes)
    assert not any(n.startswith("gyro y:") and "full scale" in n for n in char.notes)


# ---------------------------------------------------------------------------
# dead axes and --axes


def test_a_dead_axis_is_reported_and_the_live_ones_analysed(tmp_path, capsys):
    rng = np.random.default_rng(SEED)
    g = rng.normal(0.0, 0.05, (3000, 3))
    g[:, 0] = 0.0  # x is dead
    p = tmp_path / "dead.csv"
    p.write_text(HEADER + "\n" + "\n".join(",".join(repr(float(v)) for v in (i * 0.01, *g[i]))
                                           for i in range(3000)) + "\n")
    out = tmp_path / "out"
    status, stdout, err = _run(["characterize", p, "--out", out, "--no-plot"], capsys)
    assert status == 0, err
    doc = json.loads((out / "characterization.json").read_text())
    assert doc["dead_axes"]["gyro"]["x"]["constant_value"] == 0.0
    assert sorted(doc["gyro"]) == ["y", "z"]
    assert "gx    dead: constant 0 deg/s" in stdout


def test_axes_chooses_axes_of_a_bag(tmp_path, capsys):
    rng = np.random.default_rng(SEED)
    bag = write_imu_bag(tmp_path / "imu.mcap", np.arange(3000) * 0.01, rng.normal(0, 0.05, (3000, 3)), None)
    out = tmp_path / "out"
    status, _, err = _run(["characterize", bag, "--axes", "xz", "--out", out, "--no-plot", "-q"], capsys)
    assert status == 0, err
    assert sorted(json.loads((out / "characterization.json").read_text())["gyro"]) == ["x", "z"]
    status, _, err = _run(["characterize", bag, "--axes", "w", "--out", out, "--no-plot", "-q"], capsys)
    assert status == 2 and "no gyro axis 'w'" in _one_line(err)


@pytest.mark.notebook
def test_report_log_inside_its_own_output_folder_is_kept(tmp_path, capsys):
    """The issue's data loss: `gyrolab report --log OUT/fig1/mylog.csv --out OUT` deleted the log and a sibling."""
    import shutil

    from gyrolab import paths

    out = tmp_path / "OUT"
    (out / "fig1").mkdir(parents=True)
    log = out / "fig1" / "mylog.csv"
    shutil.copyfile(paths.RAW_DIR / "static_short.csv", log)  # a static log, 100 s
    shutil.copyfile(paths.RAW_DIR / "static_short.meta.json", out / "fig1" / "mylog.meta.json")
    sibling = out / "fig1" / "notes.txt"
    sibling.write_text("mine\n")
    before = log.read_bytes()
    status, stdout, err = _run(["report", "--log", log, "--out", out], capsys)
    assert status == 0, err
    assert log.read_bytes() == before and sibling.read_text() == "mine\n"
    assert (out / "fig1" / "fig1.values.json").is_file() and (out / "index.html").is_file()
    assert _leftovers(out) == []

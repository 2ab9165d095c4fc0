"""Same outputs, bit for bit, before and after a refactor: the working tree against a base commit (issue 18, item 7).

::

    python -m validate.same_outputs [--base REV] [--keep]

checks out REV (default ``HEAD``) as a ``git worktree`` in a temporary folder
(removed afterwards), writes a few seeded logs once, and runs the same
``gyrolab`` commands with the base's code and with the working tree's code (two
processes of this interpreter, each with its own ``PYTHONPATH``, run side by
side). Each process calls :func:`gyrolab.cli.main` once per command, as the
console script does, so the interpreter starts and the numba kernels load once
per side; the base's kernels are compiled once in its fresh worktree (about 15 s).

The commands:

- ``gyrolab characterize LOG --no-plot``, in memory and with ``--out-of-core``, on
  four simulated logs (:mod:`gyrolab.simulate`: N + B + K; a low-pass and output
  rounding; a Gauss-Markov bump, as Parquet; a wandering spectral line,
  :func:`gyrolab.simulate.drifting_line`) and on the project's raw logs
  (``data/raw``, read where they are; in memory only, as gyrolab reads a raw log,
  and the refusal of ``--out-of-core`` for one);
- ``gyrolab simulate`` with a few option sets (text tables, Parquet, counts, no time
  column, a ROS 1 bag), and a few of its refusals.

Compared: each command's exit status, stdout and stderr; the set of files it
wrote; ``characterization.json`` without the fields that legitimately differ
(:data:`IGNORED_FIELDS`: the version, the input's path); ``allan.csv``,
``kalibr_imu.yaml`` and every simulated file byte for byte, and the output
folder's manifest without its files' hashes, after the version
string ``gyrolab X.Y.Z`` of each side is written as ``gyrolab <version>``. The
first differences of each file are printed. Exit status 0 when every output is
the same, 1 otherwise (a command that crashed on either side differs), 2 when
the comparison could not run (an unknown REV, a side whose process failed).

``--keep`` leaves the temporary folder (logs and both sides' outputs) for a look.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from gyrolab import paths
from gyrolab.simulate import GyroNoise, drifting_line, simulate_sensor

#: characterization.json fields that differ between two versions without a change of result.
IGNORED_FIELDS = (("gyrolab_version",), ("input", "path"))

#: The output folder's manifest (gyrolab.outputs): its list of files is compared, not their hashes.
MANIFEST = ".gyrolab-manifest.json"

#: Differences printed per file.
SHOWN = 5

DT = 0.01  # sample period of the simulated logs [s] (100 Hz)
SAMPLES = 60_000  # samples per simulated log (10 min): a line, a bump and the low-pass are all resolved
NOISE = dict(angle_random_walk=0.6, bias_instability=20.0, rate_random_walk=50.0)  # [deg/sqrt(h), deg/h, deg/h/sqrt(h)]

#: The simulated logs: name -> (file suffix, simulate_sensor options, line (rms [deg/s], f0 [Hz]) or None).
LOGS = {
    "nbk": (".csv", {}, None),
    "lowpass_rounded": (".csv", {"lowpass": 0.02, "lsb": 1 / 131, "offset": 0.3}, None),
    "gauss_markov": (".parquet", {"bumps": ((0.02, 5.0),)}, None),
    "line": (".csv", {}, (0.05, 17.0)),
}

#: `gyrolab simulate` runs: file name -> options (each also gets --seed 3 unless it says otherwise).
SIMULATIONS = {
    "default.csv": ["--samples", "20000"],
    "counts.tsv": ["--samples", "20000", "--units", "counts", "--bias", "0.5,-0.2,0.1"],
    "accel.parquet": ["--duration", "120", "--sample-rate", "200", "--accel-noise-density", "0.002",
                      "--accel-random-walk", "1e-4", "--axes", "xz"],
    "rad.txt": ["--samples", "5000", "--units", "rad/s", "--no-time", "--seed", "11"],
    "imu.bag": ["--samples", "3000", "--accel-noise-density", "0.002"],
}

#: `gyrolab simulate` refusals: name -> arguments (their messages and status are compared).
REFUSALS = {
    "exists": ["simulate", "default.csv", "--samples", "100"],
    "both_lengths": ["simulate", "x.csv", "--samples", "100", "--duration", "10"],
    "bad_axes": ["simulate", "x.csv", "--samples", "100", "--axes", "xx"],
    "bad_suffix": ["simulate", "x.xlsx", "--samples", "100"],
    "bag_units": ["simulate", "x.bag", "--samples", "100", "--units", "rad/s"],
}

# Run under either side's code: only gyrolab.cli.main(argv), which every version has.
DRIVER = r'''
import contextlib, io, json, sys, traceback
from pathlib import Path

tree, jobs_file, results_file = sys.argv[1:4]
import gyrolab
from gyrolab.cli import main

where = Path(gyrolab.__file__).resolve()
if Path(tree).resolve() not in where.parents:
    sys.exit(f"gyrolab was imported from {where}, not from {tree}")
results = {}
for name, argv in json.loads(Path(jobs_file).read_text()):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = main(argv)
        except SystemExit as exc:
            status = exc.code
        except BaseException:
            traceback.print_exc()
            status = "crashed"
    results[name] = {"status": status, "stdout": out.getvalue(), "stderr": err.getvalue(),
                     "version": gyrolab.__version__}
Path(results_file).write_text(json.dumps(results, indent=1))
'''


def write_logs(folder):
    """Write the seeded simulated logs (:data:`LOGS`) into `folder`; returns their paths by name."""
    written = {}
    for i, (name, (suffix, options, line)) in enumerate(LOGS.items()):
        rng = np.random.default_rng(1800 + i)
        noise = GyroNoise.from_datasheet(**NOISE)
        columns = {"t [s]": np.arange(SAMPLES) * DT}
        for axis in "xyz":
            x = simulate_sensor(SAMPLES, DT, noise, rng=rng, **options)
            if line is not None:
                x = x + drifting_line(SAMPLES, DT, line[0], line[1], excursion=0.05, rng=rng)
            columns[f"g{axis} [deg/s]"] = x
        path = folder / f"{name}{suffix}"
        if suffix == ".parquet":
            pq.write_table(pa.table(columns), path)
        else:
            table = np.column_stack(list(columns.values()))
            np.savetxt(path, table, fmt="%.17g", delimiter=",", header=",".join(columns), comments="")
        written[name] = path
    return written


def jobs(logs):
    """The commands, in order, as (name, argv): characterize each log both ways, simulate, the refusals."""
    raw = [name for name, path in logs.items() if path.parent == paths.RAW_DIR]
    out = []
    for name, path in logs.items():
        out.append((f"characterize {name}", ["characterize", str(path), "--out", name, "--no-plot"]))
        if name not in raw:  # a raw log is read whole; its refusal of --out-of-core is compared below
            out.append((f"characterize {name} --out-of-core",
                        ["characterize", str(path), "--out", f"{name}.ooc", "--no-plot", "--out-of-core"]))
    if raw:
        out.append((f"characterize refusal {raw[0]} --out-of-core",
                    ["characterize", str(logs[raw[0]]), "--out", f"{raw[0]}.ooc", "--out-of-core"]))
    for name, options in SIMULATIONS.items():
        seed = [] if "--seed" in options else ["--seed", "3"]
        out.append((f"simulate {name}", ["simulate", name, *options, *seed]))
    out += [(f"simulate refusal {name}", argv) for name, argv in REFUSALS.items()]
    return out


def _start(tree, work, job_list):
    """Start one side: the driver under `tree`'s code, in `work` (its outputs' folder)."""
    work.mkdir()
    (work / "jobs.json").write_text(json.dumps(job_list))
    env = {**os.environ, "PYTHONPATH": str(tree), "MPLBACKEND": "Agg"}
    return subprocess.Popen([sys.executable, "-c", DRIVER, str(tree), "jobs.json", "results.json"],
                            cwd=work, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _files(folder):
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())


def _drop(doc, field):
    node = doc
    for key in field[:-1]:
        node = node.get(key) if isinstance(node, dict) else None
    if isinstance(node, dict):
        node.pop(field[-1], None)


def _json_differences(a, b, where=""):
    """Paths at which two parsed JSON documents differ, with both values (NaN equals NaN)."""
    if isinstance(a, dict) and isinstance(b, dict):
        found = []
        for key in list(a) + [k for k in b if k not in a]:
            if key not in a or key not in b:
                found.append((f"{where}/{key}", a.get(key, "<absent>"), b.get(key, "<absent>")))
            else:
                found += _json_differences(a[key], b[key], f"{where}/{key}")
        if not found and list(a) != list(b):
            found.append((f"{where} (key order)", list(a), list(b)))
        return found
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [(f"{where} (length)", len(a), len(b))]
        found = []
        for i, (x, y) in enumerate(zip(a, b)):
            found += _json_differences(x, y, f"{where}[{i}]")
        return found
    same = type(a) is type(b) and (a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b)))
    return [] if same else [(where or "/", a, b)]


def _text_differences(a, b):
    """The first differing lines of two byte strings, as (line number, old, new)."""
    old, new = a.decode("utf-8", "replace").splitlines(), b.decode("utf-8", "replace").splitlines()
    found = [(i + 1, x, y) for i, (x, y) in enumerate(zip(old, new)) if x != y]
    if len(old) != len(new):
        found.append((min(len(old), len(new)) + 1, f"<{len(old)} lines>", f"<{len(new)} lines>"))
    if not found:  # same lines: line endings or bytes that do not decode
        found.append((0, f"<{len(a)} bytes>", f"<{len(b)} bytes>"))
    return found


def _unversioned(data, version):
    """`data` with this side's version, as the files write it, replaced by ``<version>``."""
    for text in (f"gyrolab {version}", f"gyrolab simulate ({version})"):
        data = data.replace(text.encode(), text.replace(version, "<version>").encode())
    return data


def compare_file(old, new, versions):
    """Differences between the base's file `old` and the working tree's `new`: a list of lines to print."""
    a, b = (_unversioned(path.read_bytes(), version) for path, version in zip((old, new), versions))
    if old.name in ("characterization.json", MANIFEST):
        docs = [json.loads(x) for x in (a, b)]
        for doc in docs:
            if old.name == MANIFEST:  # the files it lists, not their hashes: the files themselves are compared
                doc["files"] = sorted(doc.get("files", {}))
            for field in IGNORED_FIELDS:
                _drop(doc, field)
        if json.dumps(docs[0]) == json.dumps(docs[1]):
            return []
        return [f"{path}: {x!r} -> {y!r}" for path, x, y in _json_differences(*docs)[:SHOWN]] or [
            "the same values, written differently"]
    if a == b:
        return []
    if b"\0" in a or b"\0" in b:  # a bag or Parquet: where the bytes part
        first = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), min(len(a), len(b)))
        return [f"binary files differ from byte {first} ({len(a)} and {len(b)} bytes)"]
    return [f"line {n}: {x!r} -> {y!r}" for n, x, y in _text_differences(a, b)[:SHOWN]]


def compare(base_dir, new_dir, job_list):
    """Compare both sides' results and files; print a line per command and its first differences.

    Returns
    -------
    int
        The number of commands whose outputs differ.
    """
    results = [json.loads((d / "results.json").read_text()) for d in (base_dir, new_dir)]
    job_list = dict(job_list)
    differing = 0
    for name in job_list:
        old, new = results[0][name], results[1][name]
        versions = (old["version"], new["version"])
        problems = []
        if old["status"] != new["status"]:
            problems.append(f"exit status: {old['status']!r} -> {new['status']!r}")
        for key in ("stdout", "stderr"):
            if old[key] != new[key]:
                problems += [f"{key} line {n}: {x!r} -> {y!r}"
                             for n, x, y in _text_differences(old[key].encode(), new[key].encode())[:SHOWN]]
        problems += [f"crashed under the {side}:\n{r['stderr']}" for side, r in (("base", old), ("working tree", new))
                     if r["status"] == "crashed"]
        for out in _outputs(job_list[name]):
            a, b = base_dir / out, new_dir / out
            files = [_files(p) if p.is_dir() else [""] if p.exists() else [] for p in (a, b)]
            if files[0] != files[1]:
                problems.append(f"{out}: files written {files[0]} -> {files[1]}")
            for rel in (f for f in files[0] if f in files[1]):
                problems += [f"{out}/{rel}: {d}" if rel else f"{out}: {d}"
                             for d in compare_file(a / rel, b / rel, versions)]
        differing += bool(problems)
        print(f"{'same     ' if not problems else 'DIFFERENT'} {name}", flush=True)
        for line in problems:
            print("    " + line.replace("\n", "\n    "))
    own = {"jobs.json", "results.json"}
    files = [[f for f in _files(d) if f not in own] for d in (base_dir, new_dir)]
    if files[0] != files[1]:
        differing += 1
        print(f"DIFFERENT files in the folder the commands wrote into: {sorted(set(files[0]) ^ set(files[1]))}")
    return differing


def _outputs(argv):
    """What a command writes, relative to its folder: characterize's --out; simulate's log and truth file."""
    if argv[0] == "characterize":
        return [argv[argv.index("--out") + 1]]
    if argv[1] in SIMULATIONS:
        return [argv[1], argv[1].rsplit(".", 1)[0] + ".truth.json"]
    return []  # a refusal: its message and status are compared, and the files of the folder it would write into


def _git(*args, cwd=paths.PROJECT_DIR):
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m validate.same_outputs",
                                     description="gyrolab's outputs with the working tree's code against a base "
                                                 "commit's, bit for bit")
    parser.add_argument("--base", metavar="REV", default="HEAD", help="the commit to compare with (default HEAD)")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder (logs, both sides' outputs)")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    root = paths.PROJECT_DIR
    rev = _git("rev-parse", "--verify", "--quiet", f"{args.base}^{{commit}}")
    if rev.returncode != 0:
        print(f"same_outputs: {args.base!r} is not a commit of {root}", file=sys.stderr)
        return 2
    commit = rev.stdout.strip()
    dirty = _git("status", "--porcelain", "--", "gyrolab").stdout.strip()
    print(f"base {args.base} = {commit[:12]}; working tree {root}"
          + (" (with uncommitted changes to gyrolab/)" if dirty else " (gyrolab/ as committed)"), flush=True)
    tmp = Path(tempfile.mkdtemp(prefix="gyrolab-same-outputs-"))
    base_tree = tmp / "base"
    try:
        added = _git("worktree", "add", "--detach", "--quiet", str(base_tree), commit)
        if added.returncode != 0:
            print(f"same_outputs: git worktree add failed: {added.stderr.strip()}", file=sys.stderr)
            return 2
        logs = write_logs(tmp)
        logs.update({p.stem: p for p in sorted(paths.RAW_DIR.glob("*.csv")) if not p.stem.endswith(".reference")
                     and (p.with_suffix(".meta.json")).exists()})
        job_list = jobs(logs)
        sides = [_start(base_tree, tmp / "out-base", job_list), _start(root, tmp / "out-new", job_list)]
        logs_out = [p.communicate()[0] for p in sides]
        for label, p, text in zip(("base", "working tree"), sides, logs_out):
            if p.returncode != 0:
                print(f"same_outputs: the {label}'s run failed (status {p.returncode}):\n{text}", file=sys.stderr)
                return 2
        differing = compare(tmp / "out-base", tmp / "out-new", job_list)
    finally:
        _git("worktree", "remove", "--force", str(base_tree))
        _git("worktree", "prune")
        if args.keep:
            print(f"kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    total = len(job_list)
    print(f"{total - differing} of {total} commands give the same outputs as {args.base} ({commit[:12]}); "
          f"{time.perf_counter() - start:.0f} s")
    return 1 if differing else 0


if __name__ == "__main__":
    sys.exit(main())

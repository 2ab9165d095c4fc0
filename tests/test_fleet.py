"""Fleets of logs (gyrolab.fleet, ``gyrolab characterize LOG LOG ...``): names, pooling, resumption, Dask.

Most tests run on one in-process Dask cluster (threads, started once for the
module); one runs the embedded process cluster with a task that kills its
worker, and one starts a real ``dask scheduler`` and ``dask worker`` as
subprocesses on 127.0.0.1.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from distributed import Client

from gyrolab.characterize import OUTPUT_FILES
from gyrolab.cli import main as cli_main
from gyrolab.errors import GyrolabError, InputError
from gyrolab.outputs import MANIFEST
from gyrolab.fleet import (
    AGREEMENT_P,
    COLUMNS,
    FLEET_FILES,
    RUN_FILE,
    find_logs,
    log_names,
    pool_runs,
    read_spec,
    run_fleet,
    run_log,
)

SEED = 20261216
N_SAMPLES = 4000  # 40 s at 100 Hz: a short Allan curve, enough for N (and a cheap task)
RATE = 100.0
OPTS = {"per_decade": 5}  # fewer cluster times: faster, and not the default (so it is passed through)
READ = {}


def _write_log(path, seed, sigma=0.05):
    """A 3-axis CSV log: white rate noise of `sigma` [deg/s] plus a small random walk, seeded."""
    rng = np.random.default_rng(seed)
    t = np.arange(N_SAMPLES) / RATE
    cols = {"t [s]": t}
    for axis in "xyz":
        cols[f"g{axis} [deg/s]"] = sigma * rng.standard_normal(N_SAMPLES) + np.cumsum(1e-4 * rng.standard_normal(N_SAMPLES))
    path.parent.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(cols).to_csv(path, index=False, float_format="%.9g")
    return path


def _bad_log(path):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("t [s],gx [deg/s]\n0,1\n0.01,2\n")  # 2 samples: characterize refuses (< 100)
    return path




@pytest.fixture()
def logs(tmp_path):
    folder = tmp_path / "logs"
    return [_write_log(folder / f"unit{i}.csv", SEED + i) for i in range(3)]


# ---------------------------------------------------------------------------
# names and paths


def test_colliding_names_get_their_parent_folders_and_stay_stable(tmp_path):
    a, b, c = tmp_path / "a" / "imu.csv", tmp_path / "b" / "imu.csv", tmp_path / "c" / "other.csv"
    names = log_names([a, b, c])
    assert names == ["a--imu.csv", "b--imu.csv", "other.csv"]
    assert log_names([c, b, a]) == names[::-1]  # the order given does not change a log's name
    # a log named like a fleet file would be shadowed by it
    assert log_names([tmp_path / "x" / "fleet.csv"]) == ["x--fleet.csv"]
    # same parents all the way up except the root's child: still distinct
    deep = log_names([tmp_path / "p" / "q" / "imu.csv", tmp_path / "r" / "q" / "imu.csv"])
    assert deep == ["p--q--imu.csv", "r--q--imu.csv"]


def test_find_logs_expands_folders_and_patterns_and_skips_sidecars_and_outputs(tmp_path):
    d = tmp_path / "d"
    _write_log(d / "one.csv", 1)
    _write_log(d / "sub" / "two.csv", 2)
    (d / "one.truth.json").write_text("{}")
    (d / "raw.csv").write_text("x")
    (d / "raw.meta.json").write_text("{}")
    (d / "raw.reference.csv").write_text("x")  # a raw log's reference file is not a log
    _write_log(d / "old.csv.gyrolab" / "allan.csv", 3)  # a single run's output folder
    _write_log(d / "out" / "allan.csv", 4)  # the fleet's own output folder
    found = find_logs([d], exclude=d / "out")
    assert [p.relative_to(d).as_posix() for p in found] == ["one.csv", "raw.csv", "sub/two.csv"]
    assert find_logs([str(d / "*.csv"), d / "one.csv"]) == [d / "one.csv", d / "raw.csv", d / "raw.reference.csv"]
    with pytest.raises(GyrolabError, match="no such file"):
        find_logs([d / "missing.csv"])
    with pytest.raises(GyrolabError, match="matches no file"):
        find_logs([str(d / "*.parquet")])


# ---------------------------------------------------------------------------
# pooling replicates


def test_pool_runs_matches_the_weighted_mean_and_chi_square_by_hand():
    # values 1, 2, 4 with sigma 1, 1, 2: weights 1, 1, 1/4, sum 9/4.
    pooled = pool_runs([1.0, 2.0, 4.0], [1.0, 1.0, 2.0])
    mean = (1.0 + 2.0 + 4.0 / 4.0) / 2.25  # 16/9
    chi2 = (1 - mean) ** 2 + (2 - mean) ** 2 + (4 - mean) ** 2 / 4.0
    assert pooled.value == pytest.approx(mean, rel=1e-15)
    assert pooled.uncertainty == pytest.approx(1.0 / 1.5, rel=1e-15)
    assert pooled.chi2 == pytest.approx(chi2, rel=1e-14)
    assert chi2 == pytest.approx(17.0 / 9.0, rel=1e-14)
    assert pooled.dof == 2
    # chi-square with 2 degrees of freedom has the closed-form survival function exp(-x/2)
    assert pooled.p_value == pytest.approx(math.exp(-chi2 / 2.0), rel=1e-12)
    assert pooled.between_run_std == pytest.approx(math.sqrt(((1 - 7 / 3) ** 2 + (2 - 7 / 3) ** 2 + (4 - 7 / 3) ** 2) / 2))
    assert pooled.consistent is (math.exp(-chi2 / 2.0) >= AGREEMENT_P)
    # runs without an uncertainty cannot be weighted; one run: no test
    one = pool_runs([3.0, 5.0, None], [0.5, None, 1.0])
    assert (one.value, one.uncertainty, one.runs, one.dof) == (3.0, 0.5, 1, 0)
    assert math.isnan(one.p_value) and one.consistent is None
    assert pool_runs([1.0], [0.0]) is None


def test_pool_runs_disagreement_is_detected():
    # two runs 10 sigma apart: chi2 = (10/sqrt(2))^2 = 50 on 1 dof, p ~ 1.5e-12
    pooled = pool_runs([0.0, 10.0], [1.0, 1.0])
    assert pooled.chi2 == pytest.approx(50.0)
    assert pooled.p_value < 1e-10 and pooled.consistent is False


# ---------------------------------------------------------------------------
# spec files


def test_read_spec_accepts_numbers_and_ranges_and_names_the_file_on_errors(tmp_path):
    good = tmp_path / "spec.yaml"
    good.write_text("gyro:\n  N: 0.3\n  B: {min: 1, max: 10}\naccel:\n  N: {max: 0.002}\n")
    assert read_spec(good) == {("gyro", "N"): (None, 0.3), ("gyro", "B"): (1.0, 10.0), ("accel", "N"): (None, 0.002)}
    for text, what in [("gyro: [1, 2]\n", "must map term"), ("gyros:\n  N: 1\n", "unknown sensor"),
                       ("gyro:\n  X: 1\n", "unknown term"), ("gyro:\n  N: {max: high}\n", "finite number"),
                       ("gyro:\n  N: {min: 2, max: 1}\n", "above max"), ("gyro: {N: [\n", "not valid YAML")]:
        bad = tmp_path / "bad.yaml"
        bad.write_text(text)
        with pytest.raises(InputError, match=what) as info:
            read_spec(bad)
        assert str(bad) in str(info.value)


# ---------------------------------------------------------------------------
# the fleet on the in-process cluster


def test_fleet_rows_equal_single_runs_and_a_failed_log_is_one_row(tmp_path, logs, client):
    bad = _bad_log(tmp_path / "logs" / "short.csv")
    out = tmp_path / "out"
    result = run_fleet([tmp_path / "logs"], out, options=OPTS, plot=False, client=client)
    assert [r.name for r in result.results] == ["short.csv", "unit0.csv", "unit1.csv", "unit2.csv"]
    assert [r.status for r in result.results] == ["error", "ok", "ok", "ok"]
    table = pd.read_csv(out / "fleet.csv", keep_default_na=False, na_values=[""])
    assert list(table.columns) == list(COLUMNS)
    parquet = pd.read_parquet(out / "fleet.parquet")
    assert list(parquet.columns) == list(COLUMNS) and len(parquet) == len(table)
    failed = table[table["log"] == "short.csv"]
    assert len(failed) == 1 and failed["status"].item() == "error"
    assert "at least 100" in failed["message"].item() and "\n" not in failed["message"].item()
    assert (out / "fleet.html").is_file()
    # only the record of the failure (and the manifest saying gyrolab wrote it)
    assert sorted(p.name for p in (out / "short.csv").iterdir()) == [MANIFEST, RUN_FILE]

    # Each log as a single run of the command (the same absolute path and options): the same bytes.
    for log in logs:
        single = tmp_path / "single" / log.name
        assert cli_main(["characterize", str(log.resolve()), "--out", str(single), "--no-plot", "--per-decade", "5",
                         "--quiet"]) == 0
        # kalibr_imu.yaml is written only with an accelerometer: the same files, the same bytes
        for name in ("characterization.json", "allan.csv", "kalibr_imu.yaml"):
            assert (out / log.name / name).exists() == (single / name).exists(), (log.name, name)
            if (single / name).exists():
                assert (out / log.name / name).read_bytes() == (single / name).read_bytes(), (log.name, name)
        # fleet.csv holds the numbers of characterization.json (written with full precision)
        gyro = json.loads((single / "characterization.json").read_text())["gyro"]
        rows = table[(table["log"] == log.name)]
        assert len(rows) == 3 * 4  # 3 axes x the default terms Q, N, B, K
        for _, r in rows.iterrows():
            entry = gyro[r["axis"]]["terms"][r["term_name"]]
            assert r["unit"] == entry["unit"]
            if entry["value"] is None:
                assert math.isnan(r["value"])
            else:
                assert r["value"] == entry["value"]
            assert r["status"] == "ok" and r["input_sha256"] == json.loads(
                (single / "characterization.json").read_text())["input"]["sha256"]
    del bad


def test_rerun_skips_up_to_date_logs_and_redoes_changed_ones(tmp_path, logs, client):
    out = tmp_path / "out"
    first = run_fleet(logs, out, options=OPTS, plot=False, client=client)
    assert not first.skipped and not first.failed
    stamps = {p.name: (out / p.name / "allan.csv").stat().st_mtime_ns for p in logs}
    again = run_fleet(logs, out, options=OPTS, plot=False, client=client)
    assert len(again.skipped) == 3
    assert {p.name: (out / p.name / "allan.csv").stat().st_mtime_ns for p in logs} == stamps  # not rewritten
    pd.testing.assert_frame_equal(again.table, first.table)  # the stored rows are the computed ones

    _write_log(logs[1], SEED + 99)  # a changed input
    changed = run_fleet(logs, out, options=OPTS, plot=False, client=client)
    assert [r.skipped for r in changed.results] == [True, False, True]
    other = run_fleet(logs, out, options={"per_decade": 6}, plot=False, client=client)  # changed options
    assert not other.skipped
    forced = run_fleet(logs, out, options={"per_decade": 6}, plot=False, client=client, force=True)
    assert not forced.skipped
    (out / logs[0].name / "allan.csv").unlink()  # an output gone
    assert [r.skipped for r in run_fleet(logs, out, options={"per_decade": 6}, plot=False,
                                         client=client).results] == [False, True, True]


def test_a_rerun_that_changes_the_memory_choice_redoes_the_log(tmp_path, logs, client):
    # The two paths write different characterization.json files (processing names the path and why), so
    # --out-of-core and --max-memory are part of what a rerun must match; the budget only when it decides.
    out = tmp_path / "out"

    def run(**memory):
        result = run_fleet(logs[:1], out, options=OPTS, plot=False, client=client, **memory)
        assert not result.failed
        doc = json.loads((out / logs[0].name / "characterization.json").read_text())
        return result.results[0].skipped, doc["processing"]

    skipped, in_memory = run(out_of_core=False)
    assert not skipped and in_memory["mode"] == "in-memory"
    assert run(out_of_core=False)[0]
    skipped, out_of_core = run(out_of_core=True)
    assert not skipped and out_of_core["mode"] == "out-of-core"
    assert out_of_core != in_memory  # the outputs differ: why the choice is in the fingerprint
    assert run(out_of_core=True, memory_limit=1 << 20)[0]  # a budget changes nothing once the path is asked for
    skipped, automatic = run(memory_limit=1 << 40)  # the automatic choice: in memory, for another reason
    assert not skipped and automatic["mode"] == "in-memory" and automatic["reason"] != in_memory["reason"]
    assert run(memory_limit=1 << 40)[0]
    skipped, small = run(memory_limit=1 << 20)  # another budget, which here changes the path
    assert not skipped and small["mode"] == "out-of-core"
    record = json.loads((out / logs[0].name / RUN_FILE).read_text())
    assert record["options"]["memory"] == {"out_of_core": None, "memory_limit": float(1 << 20)}


def test_replicates_are_pooled_per_unit_and_outliers_and_spec_are_flagged(tmp_path, client):
    folder = tmp_path / "logs"
    runs = [_write_log(folder / f"u{u}_run{k}.csv", SEED + 10 * u + k) for u in (1, 2) for k in (1, 2)]
    singles = [_write_log(folder / f"s{i}.csv", SEED + 100 + i) for i in range(4)]
    loud = _write_log(folder / "loud.csv", SEED + 200, sigma=0.5)  # ten times the white noise
    spec = tmp_path / "spec.yaml"
    spec.write_text("gyro:\n  N: {max: 1.0}\n")
    out = tmp_path / "out"
    result = run_fleet([folder], out, options=OPTS, plot=False, client=client, group_by=r"^.*/(u\d)_run",
                       spec=spec)
    t = result.table
    assert result.groups["u1_run1.csv"] == "u1" and result.groups["s0.csv"] is None
    pooled = t[(t["kind"] == "unit") & (t["log"] == "u1") & (t["axis"] == "x") & (t["term"] == "N")]
    assert len(pooled) == 1
    members = t[(t["group"] == "u1") & (t["kind"] == "log") & (t["axis"] == "x") & (t["term"] == "N")]
    assert len(members) == 2
    w = 1.0 / members["uncertainty"].to_numpy() ** 2
    # numpy's weighted average as the independent reference
    assert pooled["value"].item() == pytest.approx(np.average(members["value"], weights=w), rel=1e-12)
    assert pooled["uncertainty"].item() == pytest.approx(1.0 / math.sqrt(w.sum()), rel=1e-12)
    assert pooled["runs"].item() == 2 and pooled["dof"].item() == 1
    assert pooled["between_run_std"].item() == pytest.approx(np.std(members["value"], ddof=1), rel=1e-12)

    # 7 units (u1, u2, s0..s3, loud): the loud one's N is ~10x the others', far from the fleet,
    # and above the spec's 1.0 deg/sqrt(h) (white noise 0.5 deg/s at 100 Hz is N = 0.5/sqrt(100) deg/s/sqrt(Hz)
    # = 3 deg/sqrt(h); the others' 0.3 deg/sqrt(h) are inside it).
    n_rows = t[(t["term"] == "N") & (t["status"] == "ok")]
    for axis in "xyz":
        units = n_rows[(n_rows["axis"] == axis) & ((n_rows["kind"] == "unit") | (n_rows["group"] == ""))]
        assert sorted(units["log"]) == ["loud.csv", "s0.csv", "s1.csv", "s2.csv", "s3.csv", "u1", "u2"]
        x = units["value"].to_numpy()
        median = np.median(x)
        z = 0.6745 * (x - median) / np.median(np.abs(x - median))  # Iglewicz & Hoaglin's modified z, by hand
        assert units["robust_z"].to_numpy() == pytest.approx(z, rel=1e-12)
        for (_, r), zi in zip(units.iterrows(), z):
            assert ("far from the fleet" in r["flags"]) is bool(abs(zi) > 3.5), (r["log"], r["flags"])
            assert ("above spec max 1" in r["flags"]) is (r["log"] == "loud.csv"), (r["log"], r["flags"])
        assert abs(z[list(units["log"]).index("loud.csv")]) > 100  # 10x the noise, where the others agree to ~1 %
    loud_x = n_rows[(n_rows["log"] == "loud.csv") & (n_rows["axis"] == "x")]
    assert loud_x["value"].item() == pytest.approx(3.0, rel=0.1)  # 10 % for a 40 s log's fit
    html = (out / "fleet.html").read_text()
    assert "loud.csv" in html and "robust z" in html and 'href="s0.csv/characterization.json"' in html
    del runs, singles, loud


def test_manifest_groups_logs_and_reports_rows_that_match_nothing(tmp_path, logs, client):
    manifest = tmp_path / "manifest.csv"
    manifest.write_text("log,unit\nunit0.csv,A\nunit1.csv,A\nelsewhere.csv,B\n")
    result = run_fleet(logs, tmp_path / "out", options=OPTS, plot=False, client=client, manifest=manifest)
    assert result.groups == {"unit0.csv": "A", "unit1.csv": "A", "unit2.csv": None}
    assert any("elsewhere.csv" in n for n in result.notes)
    assert set(result.table.loc[result.table["kind"] == "unit", "log"]) == {"A"}


def test_unexpected_errors_are_retried_once_then_fail_only_that_log(tmp_path, logs, client):
    attempts = tmp_path / "attempts.txt"

    def flaky(task):  # local: pickled by value, runs in the in-process workers
        if task.name == "unit1.csv":
            with open(attempts, "a") as f:
                f.write("x")
            raise RuntimeError("simulated crash")
        return run_log(task)

    result = run_fleet(logs, tmp_path / "out", options=OPTS, plot=False, client=client, task=flaky)
    assert attempts.read_text() == "xx"  # the first try and one retry
    assert [r.status for r in result.results] == ["ok", "error", "ok"]
    assert "RuntimeError" in result.results[1].message and "simulated crash" in result.results[1].message


def test_the_largest_logs_run_first_and_results_keep_the_given_order(tmp_path, client):
    # The last logs to finish should be short ones, not a long log started when the others were done.
    sizes = {"a.csv": 0.5, "b.csv": 0.05, "c.csv": 0.005}  # fewer leading zeros, fewer bytes: a < b < c
    logs = [_write_log(tmp_path / "logs" / name, SEED + k, sigma=sigma) for k, (name, sigma) in enumerate(sizes.items())]
    assert logs[0].stat().st_size < logs[1].stat().st_size < logs[2].stat().st_size
    started = tmp_path / "started.txt"

    def record(task):  # local: pickled by value, runs in the in-process workers
        with open(started, "a") as f:
            f.write(task.name + "\n")
        return run_log(task)

    result = run_fleet(logs, tmp_path / "out", options=OPTS, plot=False, client=client, task=record)
    order = started.read_text().split()
    assert sorted(order[:2]) == ["b.csv", "c.csv"] and order[2] == "a.csv"  # 2 threads: the two largest first
    assert [r.name for r in result.results] == ["a.csv", "b.csv", "c.csv"]


# ---------------------------------------------------------------------------
# the command line


def test_cli_exit_status_and_a_single_log_stays_a_single_run(tmp_path, logs, client, capsys):
    address = client.scheduler.address
    out = tmp_path / "out"
    opts = ["--no-plot", "--per-decade", "5", "--out", str(out), "--scheduler", address]
    logs = [str(p) for p in logs]
    assert cli_main(["characterize", *logs, *opts]) == 0
    assert {p.name for p in out.iterdir()} == {*FLEET_FILES, MANIFEST, *(Path(p).name for p in logs)}
    _bad_log(tmp_path / "short.csv")
    assert cli_main(["characterize", *logs, str(tmp_path / "short.csv"), *opts]) == 1
    err = capsys.readouterr().err
    assert "short.csv" in err and "at least 100" in err
    # usage errors: exit 2 before any log runs
    assert cli_main(["characterize", *logs, *opts, "--per-decade", "0"]) == 2
    assert "--per-decade" in capsys.readouterr().err
    assert cli_main(["characterize", str(tmp_path / "nothing*.csv"), *opts]) == 2
    assert "matches no file" in capsys.readouterr().err
    assert cli_main(["characterize", *logs, *opts, "--group-by", "("]) == 2
    assert "--group-by" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.json").write_text("{}")  # a folder is a fleet of the logs it holds: here none
    assert cli_main(["characterize", str(empty), *opts]) == 2
    err = capsys.readouterr().err
    assert "holds no log" in err and len(err.strip().splitlines()) == 1

    # One log: exactly today's outputs, straight into --out, nothing of a fleet.
    single = tmp_path / "single"
    assert cli_main(["characterize", logs[0], "--out", str(single), "--quiet"]) == 0
    # (besides gyrolab.outputs' manifest of them)
    # (kalibr_imu.yaml needs an accelerometer, which these logs do not have)
    assert sorted(p.name for p in single.iterdir() if p.name != ".gyrolab-manifest.json") == sorted(
        n for n in OUTPUT_FILES if n != "kalibr_imu.yaml")


@pytest.mark.parametrize("flags, named", [
    (["--columns", ","], "--columns"),  # a spec naming no column
    (["--columns", "gx,gy,gz,gw"], "--columns"),
    (["--columns", "gx,gx"], "--columns"),
    (["--units", "furlongs"], "--units"),
    (["--accel-units", "lbf"], "--accel-units"),
    (["--time-unit", "fortnight"], "--time-unit"),
    (["--sample-rate", "-100"], "--sample-rate"),
    (["--sensitivity", "0"], "--sensitivity"),
    (["--skip-rows", "-1"], "--skip-rows"),
    (["--delimiter", "#"], "--delimiter"),
    (["--max-memory", "-1"], "--max-memory"),
])
def test_reading_options_no_log_could_take_are_one_usage_error_before_any_log(tmp_path, logs, flags, named,
                                                                              capsys):
    out = tmp_path / "out"
    assert cli_main(["characterize", *map(str, logs), "--out", str(out), "--no-plot", "--workers", "1",
                     *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and named in err[0], err
    assert not out.exists() or not any(out.iterdir())  # no log ran


def test_a_column_one_log_lacks_fails_that_log_only(tmp_path, logs, client):
    other = tmp_path / "logs" / "other.csv"
    pd.read_csv(logs[0]).rename(columns={"gx [deg/s]": "wx [deg/s]"}).to_csv(other, index=False)
    result = run_fleet([*logs[:1], other], tmp_path / "out", read_options={"columns": "gx [deg/s]"},
                       options=OPTS, plot=False, client=client)
    assert [r.status for r in result.results] == ["ok", "error"]
    assert "gx [deg/s]" in result.results[1].message


def test_a_worker_gives_each_log_a_share_of_its_memory_limit(client):
    # On a Dask worker the budget is MEMORY_FRACTION of the worker's memory limit (per thread);
    # outside one, None (characterize_path then takes a share of the memory available).
    from gyrolab.characterize import MEMORY_FRACTION
    from gyrolab.fleet.tasks import worker_memory_budget

    limits = {w["id"]: w["memory_limit"] for w in client.scheduler_info()["workers"].values()}
    budget = client.submit(worker_memory_budget, pure=False).result()
    assert budget in {MEMORY_FRACTION * limit for limit in limits.values()} and budget > 0
    assert worker_memory_budget() is None


def test_run_log_goes_out_of_core_when_the_log_exceeds_its_budget(tmp_path, logs):
    # outside a worker, with a budget of 1 MiB: out of core; the rows are those of the in-memory run
    from gyrolab.fleet import LogTask

    def task(name, **kw):
        return LogTask(name=name, path=str(logs[0]), out_dir=str(tmp_path / name), read_options={}, options=OPTS,
                       plot=False, fingerprint={}, **kw)

    small = run_log(task("small", memory_limit=1 << 20))
    big = run_log(task("big", memory_limit=1 << 40))
    modes = [json.loads((tmp_path / n / "characterization.json").read_text())["processing"]["mode"]
             for n in ("small", "big")]
    assert modes == ["out-of-core", "in-memory"]
    assert small.status == big.status == "ok" and len(small.rows) == len(big.rows) == 12
    for a, b in zip(small.rows, big.rows):
        assert (a["axis"], a["term"]) == (b["axis"], b["term"])
        # values to 1e-9 relative (tests/test_outofcore.py: out of core equals in memory)
        assert (a["value"] is None and b["value"] is None) or math.isclose(a["value"], b["value"], rel_tol=1e-9)


# ---------------------------------------------------------------------------
# real processes


def test_embedded_cluster_survives_a_worker_that_dies(tmp_path, logs):
    die = _write_log(tmp_path / "logs" / "die.csv", SEED + 7, sigma=0.005)  # more leading zeros: the largest
    assert die.stat().st_size > max(p.stat().st_size for p in logs)

    def killer(task):  # local: pickled by value into the worker processes
        if task.name == "die.csv":
            os._exit(13)
        return run_log(task)

    # die.csv first (the fleet runs the largest logs first): its two deaths overlap with the other logs' runs
    # instead of following them
    result = run_fleet([die, *logs], tmp_path / "out", options=OPTS, plot=False, workers=2, task=killer)
    status = {r.name: r.status for r in result.results}
    assert status == {"unit0.csv": "ok", "unit1.csv": "ok", "unit2.csv": "ok", "die.csv": "error"}, [
        (r.name, r.message) for r in result.results]  # the messages say how an innocent log failed
    assert "worker died" in result.results[0].message


def test_a_script_read_from_stdin_is_told_why_the_embedded_cluster_cannot_start(tmp_path, logs):
    # Workers re-import the main script from its path, and '<stdin>' is none: every worker failed to start
    # and Dask said only "Nanny failed to start". Refused first, in one line that says what to do.
    script = f"from gyrolab.fleet import run_fleet\nrun_fleet([{str(logs[0])!r}], {str(tmp_path / 'out')!r}, plot=False)\n"
    done = subprocess.run([sys.executable, "-"], input=script, capture_output=True, text=True, timeout=120)
    assert done.returncode == 1
    assert "cannot start from a main script at '<stdin>'" in done.stderr and "Nanny" not in done.stderr, done.stderr
    assert not (tmp_path / "out").exists()  # nothing written


def test_the_command_line_fleet_runs_in_a_fresh_interpreter(tmp_path, logs):
    # As a user runs it: a new process in which nothing has imported distributed yet. Its import registers
    # its configuration defaults; entered before that, the cluster's dask.config.set removed them on exit and
    # every worker's registration failed (KeyError 'distributed'): this test's process imports distributed
    # at the top, so only a fresh interpreter shows it.
    out = tmp_path / "out"
    code = "import sys; from gyrolab.cli import main; sys.exit(main(sys.argv[1:]))"
    done = subprocess.run([sys.executable, "-c", code, "characterize", *map(str, logs[:2]), "--out", str(out),
                           "--no-plot", "--workers", "2", "--per-decade", "5", "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "KeyError" not in done.stderr and "Traceback" not in done.stderr, done.stderr
    table = pd.read_csv(out / "fleet.csv")
    assert sorted(set(table["log"])) == ["unit0.csv", "unit1.csv"] and set(table["status"]) == {"ok"}
    # the forked workers' files are a single run's, byte for byte
    for log in logs[:2]:
        single = tmp_path / "single" / log.name
        assert cli_main(["characterize", str(log.resolve()), "--out", str(single), "--no-plot", "--per-decade", "5",
                         "--quiet"]) == 0
        # kalibr_imu.yaml is written only with an accelerometer: the same files, the same bytes
        for name in ("characterization.json", "allan.csv", "kalibr_imu.yaml"):
            assert (out / log.name / name).exists() == (single / name).exists(), (log.name, name)
            if (single / name).exists():
                assert (out / log.name / name).read_bytes() == (single / name).read_bytes(), (log.name, name)


def test_the_command_line_and_a_single_log_do_not_import_dask(tmp_path, logs):
    # The command line imports gyrolab.fleet for every run (is_single_log); Dask is deferred to the fleet's
    # first use of it, so `gyrolab --help` and a single log do not pay for it. A fresh interpreter: this
    # test's process has imported Dask at the top.
    code = (
        "import sys\n"
        "from gyrolab.cli import main\n"
        "try:\n"
        "    main(['--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "print(sorted(m for m in ('dask', 'distributed') if m in sys.modules))\n"
        "assert main(['characterize', sys.argv[1], '--out', sys.argv[2], '--no-plot', '--quiet']) == 0\n"
        "print(sorted(m for m in ('dask', 'distributed') if m in sys.modules))\n"
    )
    done = subprocess.run([sys.executable, "-c", code, str(logs[0]), str(tmp_path / "single")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-2:] == ["[]", "[]"], done.stdout


def test_embedded_workers_see_the_environment_of_each_call(tmp_path, logs, monkeypatch):
    # The workers fork from a server that outlives the call and kept the environment it started with; each
    # call hands its own environment to its workers (a TMPDIR for the spools, say, set between two fleets).
    def record(task):  # local: pickled by value into the worker processes
        result = run_log(task)
        Path(task.out_dir, "probe.txt").write_text(os.environ.get("GYROLAB_TEST_PROBE", "unset"))
        return result

    for value in ("first", "second"):
        monkeypatch.setenv("GYROLAB_TEST_PROBE", value)
        out = tmp_path / value
        run_fleet(logs[:2], out, options=OPTS, plot=False, workers=2, task=record)
        assert [(out / p.name / "probe.txt").read_text() for p in logs[:2]] == [value, value]


def test_the_embedded_cluster_leaves_the_calling_process_environment_as_it_was(tmp_path, logs, monkeypatch):
    # Dask's nannies set OMP_NUM_THREADS=1 (and more) in the calling process before starting a worker, and
    # leave them: a notebook's later subprocesses would inherit them. And the workers do not get Dask's
    # MALLOC_TRIM_THRESHOLD_ (it fixes glibc's mmap threshold: every array's pages fault in afresh), nor
    # its profiler (it samples the task's thread for a dashboard the embedded cluster does not have).
    def record(task):  # local: pickled by value into the worker processes
        result = run_log(task)
        import dask

        profiled = dask.config.get("distributed.worker.profile.enabled")
        Path(task.out_dir, "malloc.txt").write_text(os.environ.get("MALLOC_TRIM_THRESHOLD_", "unset") + f" {profiled}")
        return result

    for key in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MALLOC_TRIM_THRESHOLD_"):
        monkeypatch.delenv(key, raising=False)
    monkeypatch.setenv("PYTHONHASHSEED", "17")
    before = dict(os.environ)
    run_fleet(logs[:2], tmp_path / "out", options=OPTS, plot=False, workers=2, task=record)
    assert dict(os.environ) == before
    assert [(tmp_path / "out" / p.name / "malloc.txt").read_text() for p in logs[:2]] == ["unset False"] * 2


def test_embedded_workers_give_each_log_their_share_of_the_cores(tmp_path, logs):
    # A log on a 1-worker cluster has every core, as a single run: numba's kernels and pyarrow's decoding
    # both (Dask sets OMP_NUM_THREADS=1 in its workers, which alone would leave pyarrow on one thread);
    # on as many workers as cores, one each.
    def record(task):  # local: pickled by value into the worker processes
        import numba
        import pyarrow

        result = run_log(task)
        Path(task.out_dir, "threads.txt").write_text(f"{numba.get_num_threads()} {pyarrow.cpu_count()}")
        return result

    cores = os.cpu_count()
    for workers in (1, cores):
        out = tmp_path / f"w{workers}"
        run_fleet(logs[:2], out, options=OPTS, plot=False, workers=workers, task=record)
        share = max(1, cores // workers)
        assert [(out / p.name / "threads.txt").read_text() for p in logs[:2]] == [f"{share} {share}"] * 2


def _wait_for_file(path, proc, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.is_file() and path.stat().st_size > 0:
            return
        if proc.poll() is not None:
            raise RuntimeError(f"{proc.args[0]} exited with {proc.returncode}")
        time.sleep(0.1)
    raise TimeoutError(f"{path} not written within {timeout} s")


def test_fleet_on_a_dask_scheduler_and_worker_started_as_subprocesses(tmp_path, logs):
    dask = str(Path(sys.executable).with_name("dask"))
    scheduler_file = tmp_path / "scheduler.json"
    procs = []
    try:
        # --port 0: a free port chosen by the OS, written to the scheduler file; the HTTP servers (health,
        # metrics), which --no-dashboard leaves running, on 127.0.0.1 too, not on every interface
        procs.append(subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                       "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(scheduler_file)],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        _wait_for_file(scheduler_file, procs[0], 60)
        address = json.loads(scheduler_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(subprocess.Popen([dask, "worker", address, "--host", "127.0.0.1", "--nworkers", "1",
                                       "--nthreads", "1", "--no-dashboard", "--dashboard-address", "127.0.0.1:0",
                                       "--no-nanny"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with Client(address, timeout=60) as c:
            c.wait_for_workers(1, timeout=60)
        result = run_fleet(logs[:2], tmp_path / "out", options=OPTS, scheduler=address)  # with plots
        assert [r.status for r in result.results] == ["ok", "ok"]
        single = tmp_path / "single"
        assert cli_main(["characterize", str(logs[0].resolve()), "--out", str(single),
                         "--per-decade", "5", "--quiet"]) == 0
        for name in OUTPUT_FILES:  # another process, another machine's worth of state: the same bytes
            assert (tmp_path / "out" / logs[0].name / name).exists() == (single / name).exists(), name
            if (single / name).exists():
                assert (tmp_path / "out" / logs[0].name / name).read_bytes() == (single / name).read_bytes()
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

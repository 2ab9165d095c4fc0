"""validate/sets.py runs and prints its table (a smoke test: the measured figures are `make validate`'s).

Run as a user runs it, ``python -m validate.sets 2 short``, in a child whose working directory is the
project's root (``validate`` is a folder of scripts there, not part of the installed package).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_sets_harness_runs_two_seeds_of_one_set_and_prints_the_table():
    done = subprocess.run([sys.executable, "-m", "validate.sets", "2", "short"], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert "term   truth" in out and "targets" in out
    rows = [line.split()[:2] for line in out.splitlines() if line.startswith("short ") and "%" in line]
    assert [term for _, term in rows] == ["N", "B", "K"]
    assert "worst<=5%" in out and "cover>=85%" in out and "taus in [1 s, T/10]" in out
    assert "60 sigma(1 s)" in out and "models:" in out
    assert out.strip().splitlines()[-1].startswith("summary: short ")


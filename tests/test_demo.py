"""``make demo``: (slow) a fresh demo run prints the committed trials again (the table
benchmarks/README.md quotes from them is checked by ``tests/test_doc_blocks.py``)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from benchmarks import report

REPO = Path(__file__).resolve().parents[1]
#: The per-trial file of the demo run the README quotes (``outputs/demo/trials.csv``).
DEMO_TRIALS = REPO / "benchmarks" / "results" / "demo_trials.csv"


@pytest.mark.slow
def test_a_fresh_demo_gives_the_committed_trials(tmp_path):
    """Everything from nothing (demonstrations, in-hand data, estimator, both policies, every
    arm's trials) in an empty folder: the same per-trial outcomes as the committed run (about
    10 min on 2 cores)."""
    import subprocess

    out = tmp_path / "demo"
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks.demo", "--out", str(out), "--no-progress"],
        cwd=REPO,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    fresh = report.read_trials(out / "trials.csv")
    assert fresh == report.read_trials(DEMO_TRIALS)

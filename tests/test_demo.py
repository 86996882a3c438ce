"""``make demo``: the table benchmarks/README.md quotes is the one the demo's trials give, and
(slow) a fresh demo run prints those trials again."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

from benchmarks import report

REPO = Path(__file__).resolve().parents[1]
#: The per-trial file of the demo run the README quotes (``outputs/demo/trials.csv``).
DEMO_TRIALS = REPO / "benchmarks" / "results" / "demo_trials.csv"
BLOCK = re.compile(r"<!-- demo:begin -->\n(.*?)<!-- demo:end -->", re.S)


@pytest.mark.docs
def test_the_readme_quotes_the_demo_its_trials_give():
    """A table edited by hand, or left stale by a change to what the demo prints, fails here."""
    text = (REPO / "benchmarks" / "README.md").read_text()
    m = BLOCK.search(text)
    assert m, "benchmarks/README.md has no demo block"
    assert m.group(1).strip() == report.tables_markdown(report.read_trials(DEMO_TRIALS)).strip()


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

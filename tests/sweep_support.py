"""What the sweep's test modules share: the tiny profile, the results reader, the command line
(the tiny local sweep itself is the session fixture ``local_run`` in ``conftest.py``)."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

from benchmarks.config import SweepConfig, profile

REPO = Path(__file__).resolve().parents[1]


def tiny(**kw) -> SweepConfig:
    """The tiny profile on the peg."""
    return profile("tiny", tasks=("peg",), **kw)


def rows(path):
    """The rows of a results / trials CSV."""
    with open(path) as f:
        return list(csv.DictReader(f))


def cli(*args: str) -> subprocess.CompletedProcess:
    """``python -m benchmarks.sweep ARGS`` from the repository root, headless, one thread."""
    env = {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-m", "benchmarks.sweep", *args],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )

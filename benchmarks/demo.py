"""``make demo``: the quick profile of the paper's experiment on PegInsertion, from nothing.

Collects expert demonstrations, trains the Diffusion Policy baseline, evaluates vanilla DP and
GrOMP + DP on the same seeds, and prints the summary table and the paths of the figures.
Extra arguments are passed to :mod:`benchmarks.sweep` (e.g. ``--tasks usb`` or ``--trials 5``).
"""

from __future__ import annotations

import sys

from benchmarks import sweep


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    defaults = ["--profile", "quick", "--tasks", "peg", "--out", "outputs/demo"]
    given = {a for a in args if a.startswith("--")}
    merged: list[str] = []
    for i in range(0, len(defaults), 2):
        if defaults[i] not in given:
            merged += defaults[i : i + 2]
    return sweep.main(merged + args)


if __name__ == "__main__":
    sys.exit(main())

"""``make demo``: the quick profile of the paper's experiment on PegInsertion, from nothing.

Collects the expert demonstrations and the tactile in-hand dataset, trains the in-hand pose
estimator and, at 10 and 20 demonstrations, the Diffusion Policy baseline; runs every arm on the
same 10 seeds per count (``dp``, ``gromp`` - the package's default GrOMP - and ``gromp-paper`` -
the paper's method exactly - on the estimator, ``gromp-oracle`` as an upper bound, the ``hold``
and ``expert`` controls); prints the table (success with 95 % Wilson intervals, each GrOMP minus
DP with the exact McNemar p-value, side by side), the time of each stage and the figure paths.
Extra arguments are passed to :mod:`benchmarks.sweep` (e.g. ``--tasks usb`` or ``--trials 5``).
"""

from __future__ import annotations

import sys

from . import sweep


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
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.demo"))

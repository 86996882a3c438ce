"""Misuse table: nothing lost, nothing silently wrong.

    python -m benchmarks.misuse [--only NAME ...] [--list] [--json PATH]

Every case does one misuse in a scratch folder (rerunning a trainer over finished work,
interrupting a save, flipping bytes in a dataset, editing a saved model, sending an overflowing
or out-of-workspace command, passing a bad argument) and checks what happened: the misuse must
be refused with a clear one-line message that names the file or argument, and every file that
existed before must be bit-identical after; or, where the input is legitimate but extreme, the
result must be the right one. The table printed is ``| case | outcome |`` (Markdown); the exit
status is 1 if any case was not handled.

Each case is also a test in ``tests/test_misuse.py`` (with finer assertions); this script is
the quotable summary. It runs in a minute or two on one core (tiny datasets and models).

The registry of cases and the checks they share are in :mod:`benchmarks.misuse_checks`; the
cases themselves in :mod:`benchmarks.misuse_cases_data` (bandit files, overflowing poses,
datasets, the collect command) and :mod:`benchmarks.misuse_cases_pipeline` (the DP trainer,
manifolds, the GrOMP wrapper, the sweep), which register them in the table's order as they are
imported. This module runs them and prints the table; it re-exports every name of the three.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

from . import misuse_cases_pipeline  # noqa: F401 (registers the trainer, manifold and sweep cases)
from .misuse_cases_data import PEG_ID  # (importing it registers the bandit and data cases)
from .misuse_checks import (
    CASES,
    QUOTE_CHARS,
    Case,
    NotHandled,
    Result,
    case,
    expect_cli_refusal,
    expect_refusal,
    snapshot,
)
from .provenance import reports_provenance

#: The public names (the cases register themselves in :data:`CASES` when their modules are
#: imported above: the data cases first, then the pipeline cases).
__all__ = [
    "CASES",
    "Case",
    "NotHandled",
    "PEG_ID",
    "QUOTE_CHARS",
    "Result",
    "case",
    "expect_cli_refusal",
    "expect_refusal",
    "snapshot",
]


# ---------------------------------------------------------------------- driver


def run_cases(names: Sequence[str] | None = None) -> list[Result]:
    """Run the cases (all, or those named) each in a fresh scratch folder."""
    selected = [c for c in CASES if names is None or c.name in names]
    if names is not None:
        unknown = sorted(set(names) - {c.name for c in CASES})
        if unknown:
            raise ValueError(f"unknown case(s) {unknown}; --list shows them")
    results = []
    for c in selected:
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory(prefix=f"misuse-{c.name}-") as d:
            try:
                outcome, ok = c.run(Path(d)), True
            except NotHandled as e:
                outcome, ok = f"NOT HANDLED: {e}", False
            outcome = outcome.replace(os.path.realpath(d), "<tmp>").replace(d, "<tmp>")
        results.append(Result(c.name, c.misuse, ok, outcome, time.perf_counter() - t0))
    return results


def format_table(results: Sequence[Result]) -> str:
    """The Markdown ``| case | outcome |`` table."""
    rows = ["| case | outcome |", "|---|---|"]
    for r in results:
        cell = r.outcome.replace("|", "\\|")
        rows.append(f"| {r.misuse.replace('|', chr(92) + '|')} | {cell} |")
    n_ok = sum(r.handled for r in results)
    rows.append("")
    rows.append(f"{n_ok}/{len(results)} cases handled")
    return "\n".join(rows)


@reports_provenance
def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.misuse", description=__doc__.split("\n")[0]
    )
    p.add_argument("--only", nargs="+", metavar="NAME", help="run only these cases")
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    p.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = p.parse_args(argv)
    if args.list:
        for c in CASES:
            print(f"{c.name:32s} {c.misuse}")
        return 0
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    results = run_cases(args.only)
    print(format_table(results))
    if args.json:
        from gromp_envs.atomic_files import atomic_write_json

        atomic_write_json(Path(args.json), [asdict(r) for r in results])
    return 0 if all(r.handled for r in results) else 1


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.misuse"))

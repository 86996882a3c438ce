"""Run a registered study of the experiment kernel (:mod:`benchmarks.study_kernel`).

Usage::

    python -m benchmarks.study --list      # the studies, each with its --set fields and defaults
    python -m benchmarks.study NAME --out DIR [--set FIELD=VALUE ...] [--workers N]
    python -m benchmarks.study NAME --import mypkg.studies ...   # a study your module registers

``NAME`` is a registered study (``--list`` prints them), its settings the study's preset with
``--set`` changes (``--set episodes=20 --set 'tasks=["peg"]'``). The run resumes: rows already
in ``DIR/rows.jsonl`` are reused, a ``DIR`` of other settings or another simulator is refused.
The tables are printed and written to ``DIR/tables.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import sys

from gromp_envs.cli_args import positive_int
from gromp_envs.configuration import add_set_argument, apply_assignments

from .provenance import reports_provenance
from .study_kernel import get_study, run_study, study_names


@reports_provenance
def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.study", description=__doc__.split("\n")[0]
    )
    p.add_argument("name", nargs="?", help="registered study (see --list)")
    p.add_argument("--list", action="store_true", help="list the registered studies")
    p.add_argument("--out", default=None, help="output folder (default outputs/study-NAME)")
    p.add_argument("--workers", type=positive_int, default=1)
    p.add_argument(
        "--import",
        dest="modules",
        action="append",
        default=[],
        metavar="MODULE",
        help="import MODULE first (repeatable): a module of yours that registers studies",
    )
    add_set_argument(p, "episodes=20")
    args = p.parse_args(argv)
    for module in args.modules:
        try:
            importlib.import_module(module)
        except ImportError as err:
            p.error(f"--import {module}: {err}")
    if args.list or args.name is None:
        for name in study_names():
            study = get_study(name)
            print(f"{name:20s} {study.description}")
            settings = ", ".join(
                f"{k}={v!r}" for k, v in dataclasses.asdict(study.config_cls()).items()
            )
            print(f"{'':20s} --set fields: {settings}")
        return 0
    try:
        study = get_study(args.name)
    except KeyError as err:
        print(f"error: {err.args[0]}", file=sys.stderr)
        return 2
    try:
        config = apply_assignments(study.config_cls(), args.set or [])
    except (TypeError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    out = args.out or f"outputs/study-{study.name}"
    try:
        run = run_study(study, config, out, workers=args.workers)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(run.text)
    return 0


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.study"))

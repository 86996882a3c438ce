"""The ``gromp-collect`` command line (``python -m gromp_envs.data.collect``).

See :mod:`gromp_envs.data.collect` for what is collected, how it is seeded and written.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from gromp_envs.cli_errors import UsageError, run_cli
from gromp_envs.data.collect import collect_demos
from gromp_envs.data.schema import EXPERT_STYLES, TASKS, check_dataset_id
from gromp_envs.layout import TACTILE_MODES

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m gromp_envs.data.collect",
        description="Collect GrOMP expert demonstrations or an in-hand pose dataset.",
    )
    p.add_argument("--task", required=True, choices=sorted(TASKS), help="assembly task")
    p.add_argument(
        "--episodes",
        type=int,
        default=100,
        help="successful demonstrations (demos) or handling sessions (inhand)",
    )
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument(
        "--data-dir",
        default=None,
        help="datasets root (default: $MINARI_DATASETS_PATH or ~/.minari/datasets)",
    )
    p.add_argument("--dataset-id", default=None, help="override the dataset id / output file")
    p.add_argument(
        "--tactile-rgb",
        action="store_true",
        help="also record raw gel images (demos; always on for inhand)",
    )
    p.add_argument(
        "--tactile",
        choices=TACTILE_MODES,
        default=None,
        help="tactile pipeline of the env (default: the env's, flow)",
    )
    p.add_argument(
        "--style",
        choices=EXPERT_STYLES,
        default="clean",
        help="expert style of the demonstrations (demos only; default clean)",
    )
    p.add_argument(
        "--realism",
        choices=realism_names(),
        default="ideal",
        help="realism rung of the env (default ideal); a rung other than ideal goes into the "
        "default dataset id",
    )
    p.add_argument("--kind", choices=("demos", "inhand"), default="demos")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true", help="continue an interrupted collection")
    g.add_argument(
        "--overwrite",
        action="store_true",
        help="discard an interrupted collection / replace an existing dataset",
    )
    p.add_argument("--no-progress", action="store_true", help="disable the progress bar")
    return p


def _check_args(args: argparse.Namespace) -> None:
    """Validate every argument before anything is built or collected (one-line errors)."""
    if args.episodes < 1:
        raise UsageError(f"--episodes must be >= 1, got {args.episodes}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    if args.data_dir is not None and Path(args.data_dir).expanduser().is_file():
        raise UsageError(f"--data-dir {args.data_dir!r} is a file, not a folder")
    if args.dataset_id is not None:
        if args.kind == "demos":
            check_dataset_id(args.dataset_id, "--dataset-id")
        elif not str(args.dataset_id).endswith(".npz") or Path(args.dataset_id).is_dir():
            raise UsageError(
                f"--dataset-id {args.dataset_id!r}: an in-hand dataset is an .npz file path"
            )
    if args.kind == "inhand" and args.style != "clean":
        raise UsageError("--style applies to demonstrations (--kind demos) only")


def realism_names() -> list[str]:
    """The realism rungs ``--realism`` accepts."""
    from gromp_envs.core.realism import RUNGS

    return list(RUNGS)


def _env_kwargs(args: argparse.Namespace) -> dict[str, Any] | None:
    """The env keywords of ``--tactile``/``--realism`` (the default ids of a rung other than
    ``ideal`` carry it: :meth:`~gromp_envs.tasks.registry.TaskSpec.dataset_id`)."""
    kwargs: dict[str, Any] = {}
    if args.tactile:
        kwargs["tactile"] = args.tactile
    if args.realism != "ideal":
        kwargs["realism"] = args.realism
    return kwargs or None


def _main(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    _check_args(args)
    env_kwargs = _env_kwargs(args)
    start = time.perf_counter()
    try:
        if args.kind == "demos":
            summary = collect_demos(
                args.task,
                args.episodes,
                args.seed,
                data_dir=args.data_dir,
                dataset_id=args.dataset_id,
                tactile_rgb=args.tactile_rgb,
                style=args.style,
                resume=args.resume,
                overwrite=args.overwrite,
                env_kwargs=env_kwargs,
                progress=not args.no_progress,
            )
            print(summary.format())
        else:
            from gromp_envs.data.inhand import collect_inhand

            isum = collect_inhand(
                args.task,
                args.episodes,
                args.seed,
                data_dir=args.data_dir,
                path=args.dataset_id,
                resume=args.resume,
                overwrite=args.overwrite,
                env_kwargs=env_kwargs,
                progress=not args.no_progress,
            )
            print(isum.format())
    except RuntimeError as err:  # the expert failed too often: reported like a user error
        raise UsageError(str(err)) from None
    print(f"done in {time.perf_counter() - start:.1f} s")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Command line; returns the exit status (2 with one line on stderr for a user error,
    130 when interrupted; finished episodes are kept for ``--resume``)."""
    return run_cli(
        _main,
        argv,
        prog="python -m gromp_envs.data.collect",
        interrupted="finished episodes are kept; rerun with --resume to continue",
    )

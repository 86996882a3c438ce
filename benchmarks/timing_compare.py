"""Two sweep runs' costs side by side, stage by stage: ``python -m benchmarks.timing_compare``.

Usage::

    python -m benchmarks.timing_compare BEFORE_DIR AFTER_DIR [--labels old new]

Reads the ``timing.json`` each :mod:`benchmarks.sweep` run writes (every job's start, end and
seconds) and prints one Markdown table: per stage (:func:`benchmarks.report.timing_stages`) the
number of jobs, the sum of job seconds and the stage's wall span of each run, and the ratio
after / before of both; then the in-hand stages together (older sweeps recorded the estimator's
frames inside its training job), every rollout together, and the whole run's wall time. A stage
one run does not have (an arm it did not run) shows ``-``. Compare runs of the same command on
the same machine with nothing else running: the ratio is the figure, not the absolute time.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .provenance import reports_provenance
from .report import job_cost, load_json, timing_stages

#: Job kinds (the first part of a ``timing.json`` job key) summed into one row, so that runs
#: that split the work otherwise compare.
GROUPS = {
    "in-hand data and estimator, together": ("frames", "ihp"),
    "rollouts, every arm": ("eval",),
}


def _groups(jobs: dict[str, dict]) -> dict[str, tuple[int, float, float]]:
    out = {}
    for name, kinds in GROUPS.items():
        cost = job_cost([t for k, t in jobs.items() if k.split("/")[0] in kinds])
        if cost is not None:
            out[name] = cost
    return out


def _cell(x: tuple[int, float, float] | None) -> str:
    return "-" if x is None else f"{x[0]} / {x[1]:.0f} s / {x[2]:.0f} s"


def _ratio(a: tuple[int, float, float] | None, b: tuple[int, float, float] | None) -> str:
    if a is None or b is None or a[1] <= 0 or a[2] <= 0:
        return "-"
    return f"{b[1] / a[1]:.2f} / {b[2] / a[2]:.2f}"


def compare_markdown(
    before: Path, after: Path, labels: tuple[str, str] = ("before", "after")
) -> str:
    """The side-by-side table of two sweep output folders (see the module docstring).

    Raises:
        FileNotFoundError: a folder without ``timing.json``.
        ValueError: a run that recorded no finished job.
    """
    runs = []
    for path in (before, after):
        if not (Path(path) / "timing.json").exists():
            raise FileNotFoundError(f"{path}: no timing.json (not a sweep output folder?)")
        timing = load_json(Path(path) / "timing.json")
        jobs = timing.get("jobs", {})
        stages = timing_stages(jobs)
        if not stages:
            raise ValueError(f"{path}: timing.json records no finished job")
        runs.append((timing, stages, _groups(jobs)))
    (t0, s0, g0), (t1, s1, g1) = runs
    head = f"| stage | {labels[0]}: jobs / job-s / wall | {labels[1]}: jobs / job-s / wall |"
    lines = [head + f" {labels[1]} / {labels[0]}: job-s / wall |", "|---|---|---|---|"]
    for name in [*s0, *(n for n in s1 if n not in s0)]:
        a, b = s0.get(name), s1.get(name)
        lines.append(f"| {name} | {_cell(a)} | {_cell(b)} | {_ratio(a, b)} |")
    for name in GROUPS:
        a, b = g0.get(name), g1.get(name)
        lines.append(f"| *{name}* | {_cell(a)} | {_cell(b)} | {_ratio(a, b)} |")
    w0, w1 = t0["wall_seconds"], t1["wall_seconds"]
    lines.append(
        f"| **the whole run, wall** | {w0 / 60:.1f} min | {w1 / 60:.1f} min | {w1 / w0:.2f} |"
    )
    for label, t in zip(labels, (t0, t1), strict=True):
        prov = t.get("provenance") or {}
        where = f"code {prov['revision']}" if prov.get("revision") else "no provenance recorded"
        lines.append(f"\n{label}: {t['workers']} worker(s) ({t['backend']}), {where}")
    return "\n".join(lines)


@reports_provenance
def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.timing_compare", description=__doc__.split("\n")[0]
    )
    p.add_argument("before", type=Path, help="sweep output folder of the earlier run")
    p.add_argument("after", type=Path, help="sweep output folder of the later run")
    p.add_argument("--labels", nargs=2, default=("before", "after"), metavar=("OLD", "NEW"))
    args = p.parse_args(argv)
    try:
        print(compare_markdown(args.before, args.after, tuple(args.labels)))
    except (OSError, ValueError, KeyError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.timing_compare"))

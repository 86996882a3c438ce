"""Figures and tables of a sweep: ``python -m benchmarks.report RESULTS_DIR``.

Reads what :mod:`benchmarks.sweep` wrote (``results.csv``, ``cells/*.json``, ``config.json``,
``data.json``) and writes, next to them:

- ``summary.md``: the provenance of the numbers (profile, judge version, tactile mode, in-hand
  source, manifold variant, demonstration style, datasets and estimator), then per task and
  over all tasks, for every demonstration count and pooled over counts and replications: each
  arm's success rate ``k/n`` with its 95 % Wilson interval, and the paired GrOMP-minus-DP
  difference (same seeds) with Newcombe's 95 % interval and the exact McNemar p-value
  (:mod:`benchmarks.stats`). Controls are checked: ``hold`` must be 0, ``expert`` near 1;
- ``tables.md`` and ``trials.csv``: the same tables alone (what a README quotes) and the
  compact per-trial file they are computed from (:func:`tables_markdown`, :func:`read_trials`;
  ``benchmarks/results/`` holds the committed ones and ``make check-docs`` compares);
- ``success_vs_demos.png``: success rate against demonstration count per arm and task, with
  the Wilson interval as a band (the paper's left panels);
- ``bandit_q.png``: the ``gromp`` arm's bandit values Q(i) over the trial horizon, averaged
  over replications (the paper's right panels);
- ``projection_loss.png``: the projection-loss priors ``L_proj^i`` per task (paper Fig. 3a);
- ``actions.png``: diffused vs projected actions of one GrOMP rollout (paper Fig. 3c);
- ``off_manifold.png``: the object's off-manifold error over the episode per arm (beyond the
  paper).

Size: one report: tables, checks and figures read the same result rows.
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402

from gromp_envs.atomic_files import read_json  # noqa: E402

from . import stats  # noqa: E402
from .provenance import describe  # noqa: E402

#: Colours and labels of the known arms (others get the default cycle).
ARM_STYLE: dict[str, tuple[str, str]] = {
    "dp": ("Diffusion Policy", "tab:orange"),
    "gromp": ("GrOMP + DP", "tab:blue"),
    "gromp-paper": ("GrOMP + DP, the paper's method", "tab:red"),
    "gromp-oracle": ("GrOMP + DP, oracle T_to (bound)", "tab:cyan"),
    "gromp-tool": ("GrOMP + DP, tool frame", "tab:purple"),
    "hold": ("hold (control)", "tab:gray"),
    "expert": ("expert (ceiling)", "tab:green"),
}
#: The pair compared in the tables: first minus second.
COMPARISON = ("gromp", "dp")
#: The expert control should succeed at least this often (else the judge or expert is off).
EXPERT_FLOOR = 0.95

_INT_COLUMNS = (
    "replication",
    "count",
    "trial",
    "seed",
    "success",
    "steps",
    "dim",
    "upper_bound",
    "judge_version",
)


def load_rows(out_dir: Path) -> list[dict]:
    path = Path(out_dir) / "results.csv"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: run `python -m benchmarks.sweep` first")
    with path.open() as f:
        rows = list(csv.DictReader(f))
    if rows and "arm" not in rows[0]:
        raise ValueError(f"{path} is from an older sweep format (no 'arm' column); rerun it")
    for line, r in enumerate(rows, start=2):
        try:
            for k in _INT_COLUMNS:
                r[k] = int(r[k])
            for k in ("residual_mean", "residual_final"):
                r[k] = float(r[k])
        except (TypeError, ValueError, KeyError):
            raise ValueError(
                f"{path}, line {line}: a row cut short or edited ({k}={r.get(k)!r}); rerun "
                "`python -m benchmarks.sweep` with the same --out to rewrite it"
            ) from None
    return rows


#: Columns of the compact per-trial file (``trials.csv``) a document's tables are checked
#: against: everything the tables are computed from.
TRIAL_COLUMNS = ("task", "replication", "count", "trial", "seed", "arm", "success", "steps")


def write_trials(rows: list[dict], path: Path) -> None:
    """The trials of ``rows`` in :data:`TRIAL_COLUMNS` (a few kB: small enough to commit)."""
    with Path(path).open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TRIAL_COLUMNS)
        for r in rows:
            w.writerow([r[k] for k in TRIAL_COLUMNS])


def read_columns(
    path: Path,
    columns: tuple[str, ...],
    ints: tuple[str, ...] = (),
    floats: tuple[str, ...] = (),
    what: str = "trials file",
) -> list[dict]:
    """Rows of a CSV file whose header must be exactly ``columns``, with ``ints`` and
    ``floats`` converted: the one reader of the compact per-trial files that documents' tables
    are checked against (this module's and the regime map's).

    Raises:
        ValueError: a file with other columns (the message names the expected ones).
    """
    with Path(path).open() as f:
        reader = csv.DictReader(f)
        if tuple(reader.fieldnames or ()) != tuple(columns):
            raise ValueError(f"{path}: not a {what} (columns {tuple(columns)})")
        rows = list(reader)
    for r in rows:
        for k in ints:
            r[k] = int(r[k])
        for k in floats:
            r[k] = float(r[k])
    return rows


def read_trials(path: Path) -> list[dict]:
    """:func:`write_trials`' file back as rows.

    Raises:
        ValueError: a file without :data:`TRIAL_COLUMNS`.
    """
    ints = ("replication", "count", "trial", "seed", "success", "steps")
    return read_columns(path, TRIAL_COLUMNS, ints)


def _comparisons(rows: list[dict]) -> tuple[dict, dict, dict | None]:
    """The success table, GrOMP - DP and (when that arm ran) the paper's GrOMP - DP."""
    paper = any(r["arm"] == "gromp-paper" for r in rows)
    return (
        success_table(rows),
        paired_table(rows),
        paired_table(rows, "gromp-paper", "dp") if paper else None,
    )


def _task_blocks(rows: list[dict], arms: list[str], tasks: list[str], compared=None):
    """``(task, title, table lines)`` per task and, for several tasks, pooled."""
    table, paired, paper_paired = compared or _comparisons(rows)
    for task in [*tasks, "all"] if len(tasks) > 1 else tasks:
        counts = sorted(n for n in table[task][arms[0]] if n != "all") + ["all"]
        title = "All tasks (pooled)" if task == "all" else task
        yield task, title, task_table(task, table, paired, arms, counts, paper_paired)


def tables_markdown(rows: list[dict], arms: list[str] | None = None) -> str:
    """The success tables of ``rows``: per task and (for several tasks) pooled, every arm's
    rate per count with its Wilson interval and the paired GrOMP - DP columns; the tables
    ``summary.md`` prints, without its provenance and notes (what a README quotes)."""
    lines: list[str] = []
    for _task, title, table in _task_blocks(rows, arms or arm_order(rows), task_order(rows)):
        lines += [f"**{title}**", "", *table, ""]
    return "\n".join(lines).strip() + "\n"


def load_cells(out_dir: Path) -> list[dict]:
    from .sweep_store import read_cell

    return [read_cell(p) for p in sorted((Path(out_dir) / "cells").glob("*.json"))]


def load_json(path: Path) -> dict:
    return read_json(path) if path.exists() else {}


def task_order(rows: list[dict], config: dict | None = None) -> list[str]:
    """Tasks in the configuration's order (else in order of appearance)."""
    present = list(dict.fromkeys(r["task"] for r in rows))
    order = list((config or {}).get("tasks", []))
    return [t for t in order if t in present] + [t for t in present if t not in order]


def arm_order(rows: list[dict], config: dict | None = None) -> list[str]:
    """Arms in the configuration's order (else in order of appearance)."""
    present = list(dict.fromkeys(r["arm"] for r in rows))
    if config and "arms" in config:
        return [a for a in config["arms"] if a in present] + [
            a for a in present if a not in config["arms"]
        ]
    return present


def success_table(rows: list[dict]) -> dict:
    """``{task: {arm: {count: Proportion}}}`` plus ``"all"`` counts (pooled over counts and
    replications) and an ``"all"`` task (pooled over tasks)."""
    groups: dict = defaultdict(list)
    for r in rows:
        for task in (r["task"], "all"):
            for count in (r["count"], "all"):
                groups[(task, r["arm"], count)].append(r["success"])
    table: dict = defaultdict(lambda: defaultdict(dict))
    for (task, arm, count), succ in groups.items():
        table[task][arm][count] = stats.proportion(int(sum(succ)), len(succ))
    return table


def paired_table(rows: list[dict], a: str = COMPARISON[0], b: str = COMPARISON[1]) -> dict:
    """``{task: {count: PairedComparison}}`` of arm ``a`` minus arm ``b`` on shared seeds
    (with ``"all"`` pooled entries as in :func:`success_table`).

    Raises:
        ValueError: if two paired trials do not share their seed.
    """
    by_key: dict = defaultdict(dict)
    for r in rows:
        if r["arm"] in (a, b):
            by_key[(r["task"], r["replication"], r["count"], r["trial"])][r["arm"]] = r
    groups: dict = defaultdict(lambda: ([], []))
    for (task, _rep, count, _trial), pair in sorted(by_key.items(), key=lambda kv: str(kv[0])):
        if a not in pair or b not in pair:
            continue
        if pair[a]["seed"] != pair[b]["seed"]:
            raise ValueError(
                f"{task} count {count}: trials of {a} and {b} do not share their seed "
                f"({pair[a]['seed']} vs {pair[b]['seed']})"
            )
        for t in (task, "all"):
            for c in (count, "all"):
                groups[(t, c)][0].append(pair[a]["success"])
                groups[(t, c)][1].append(pair[b]["success"])
    table: dict = defaultdict(dict)
    for (task, count), (xa, xb) in groups.items():
        table[task][count] = stats.paired_comparison(xa, xb)
    return table


def settled_arms(cells: list[dict], arm: str = "gromp") -> dict[str, list[int]]:
    """The greedy dimension of each replication's ``arm`` bandit after its last finished
    cell, per task."""
    last: dict = {}
    for c in cells:
        cell = c["cell"]
        if arm not in c.get("arms", {}) or not c["arms"][arm].get("bandit_history"):
            continue
        key = (cell["task"], cell["replication"])
        if key not in last or cell["index"] > last[key]["cell"]["index"]:
            last[key] = c
    dims: dict[str, list[int]] = defaultdict(list)
    for (task, _rep), c in sorted(last.items()):
        q = np.asarray(c["arms"][arm]["bandit_history"])[-1]
        dims[task].append(int(np.argmax(q)))
    return dims


def provenance(out_dir: Path, rows: list[dict]) -> list[str]:
    """Markdown lines saying what the numbers were computed with."""
    record = load_json(out_dir / "config.json")
    config = record.get("config", {})
    data = load_json(out_dir / "data.json")
    judges = sorted({r["judge_version"] for r in rows})
    sources = {r["arm"]: r["inhand"] for r in rows}
    lines = [
        f"- profile `{config.get('name', '?')}`; tasks {', '.join(config.get('tasks', []))}; "
        f"demonstration counts {config.get('demo_counts')}; {config.get('trials_per_count')} "
        f"trials per count and arm, all arms on the same seeds; {config.get('replications')} "
        f"replication(s); master seed {config.get('seed')}",
        f"- judge version {', '.join(map(str, judges))} (`env.unwrapped.check_success()` after "
        f"the horizon of {config.get('max_predictions')} predictions x "
        f"{config.get('actions_per_prediction')} actions)",
        f"- tactile mode `{config.get('tactile')}`; demonstrations: scripted expert, style "
        f"`{config.get('demo_style')}`, pool of {config.get('demo_pool')}",
        "- in-hand pose source per arm: " + ", ".join(f"`{a}` {s}" for a, s in sources.items()),
        f"- manifold variant `{config.get('manifold')}`; bandit prior from "
        f"{config.get('prior_demos')} demos, gamma {config.get('bandit_step_size')}, epsilon "
        f"{config.get('bandit_epsilon')}, K {config.get('bandit_trials_per_update')}",
        f"- Diffusion Policy preset `{config.get('dp_profile')}`"
        + (
            f", {config['dp_train_steps']} training steps"
            if config.get("dp_train_steps")
            else " (its training steps)"
        ),
    ]
    expected = {
        (t, r, c)
        for t in config.get("tasks", [])
        for r in range(int(config.get("replications") or 1))
        for c in config.get("demo_counts") or []
    }
    done = {(r["task"], int(r["replication"]), int(r["count"])) for r in rows}
    missing = sorted(expected - done)
    if missing:
        shown = ", ".join(f"{t} r{r} n{c}" for t, r, c in missing[:6])
        more = f" and {len(missing) - 6} more" if len(missing) > 6 else ""
        lines.insert(
            0,
            f"- **incomplete**: {len(expected) - len(missing)} of {len(expected)} cells finished "
            f"(missing {shown}{more}); the tables below pool the finished cells only - rerun the "
            "sweep's command to complete them",
        )
    lines.append(
        f"- GrOMP arms: `gromp` the package's default (manifold `{config.get('manifold')}`, its "
        f"default projection, bandit rule `{config.get('bandit_rule') or 'default'}`, the "
        "in-hand estimate held per chunk and gated); `gromp-paper` the paper's method exactly; "
        f"Diffusion Policy in-hand input `{config.get('dp_inhand')}`, frame "
        f"`{config.get('dp_frame')}`; realism `{config.get('realism', 'ideal')}`"
    )
    prov = load_json(out_dir / "timing.json").get("provenance")
    if prov:
        lines.append(describe(prov))
    for task in task_order(rows, config):
        if task not in data:
            continue
        demos = data[task].get("demos")
        if demos:
            lines.append(
                f"- {task}: demonstrations `{demos['dataset_id']}` ({demos['episodes']} "
                f"episodes, digest {demos['digest'][:12]})"
            )
        est = data[task].get("estimator")
        if est:
            m = est.get("metrics") or {}
            err = (
                f"held-out error y {m['mae_y_mm']:.2f} mm, z {m['mae_z_mm']:.2f} mm, theta "
                f"{m['mae_theta_deg']:.2f} deg"
                if {"mae_y_mm", "mae_z_mm", "mae_theta_deg"} <= set(m)
                else "given by --ihp-dir"
            )
            lines.append(
                f"- {task}: in-hand estimator digest {est['digest'][:12]}"
                + (
                    f", trained on `{Path(est['dataset']).name}` "
                    f"({config.get('ihp_sessions')} sessions, "
                    f"{config.get('ihp_rollouts', 0)} rollouts per expert kind, "
                    f"{config.get('ihp_epochs')} epochs)"
                    if est.get("dataset")
                    else ""
                )
                + f"; {err}"
            )
    return lines


def _arm_header(arm: str) -> str:
    return {"gromp-oracle": "gromp-oracle (bound)", "hold": "hold (control)"}.get(
        arm, "expert (ceiling)" if arm == "expert" else arm
    )


def task_table(
    task: str,
    table: dict,
    paired: dict,
    arms: list[str],
    counts: list[Any],
    paper_paired: dict | None = None,
) -> list[str]:
    """The Markdown rows of one task: every arm's rate per count, GrOMP - DP and (when the
    ``gromp-paper`` arm ran) the paper's GrOMP - DP, paired."""
    pairs = [("GrOMP - DP (paired, p)", paired)]
    if paper_paired:
        pairs.append(("GrOMP (paper) - DP (paired, p)", paper_paired))
    pairs = [(h, p) for h, p in pairs if task in p]
    head = [_arm_header(a) for a in arms] + [h for h, _ in pairs]
    lines = ["| demos | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    for n in counts:
        cols = [table[task][a][n].format() if n in table[task].get(a, {}) else "–" for a in arms]
        for _, p in pairs:
            cols.append(p[task][n].format() if n in p[task] else "–")
        label = "all" if n == "all" else str(n)
        lines.append(f"| {label} | " + " | ".join(cols) + " |")
    return lines


def control_checks(table: dict, tasks: list[str]) -> list[str]:
    """Warnings when the controls contradict the judge (hold > 0) or the ceiling (expert)."""
    notes = []
    for task in tasks:
        hold = table[task].get("hold", {}).get("all")
        if hold is not None and hold.successes > 0:
            notes.append(
                f"- **{task}: the `hold` control passed {hold.successes}/{hold.trials}.** A hand "
                "that never moves must fail; the judge accepts states the task never reached, "
                "so this task's success rates are not meaningful."
            )
        expert = table[task].get("expert", {}).get("all")
        if expert is not None and expert.rate < EXPERT_FLOOR:
            notes.append(
                f"- {task}: the `expert` ceiling reached only {expert.format()} (below "
                f"{EXPERT_FLOOR:.0%}) under this horizon and judge."
            )
    return notes


#: Stage names of the sweep's job kinds (the first part of a ``timing.json`` job key).
_STAGE_NAMES = {
    "demos": "demonstrations",
    "frames": "in-hand frames (sessions, rollouts)",
    "ihp": "in-hand estimator training",
    "train": "DP training",
}


def job_cost(jobs: list[dict]) -> tuple[int, float, float] | None:
    """``(finished jobs, sum of their seconds, wall span from the first start to the last end)``
    of ``timing.json`` job records; ``None`` when none finished."""
    done = [t for t in jobs if "end" in t]
    if not done:
        return None
    span = max(t["end"] for t in done) - min(t["start"] for t in done)
    return len(done), sum(t.get("seconds", 0.0) for t in done), span


def timing_stages(jobs: dict[str, dict]) -> dict[str, tuple[int, float, float]]:
    """The stages of a sweep's last run (the ``jobs`` of its ``timing.json``) in the order they
    started: ``name -> job_cost``; a rollout stage is one arm's (``rollouts `dp```)."""
    stages: dict[str, list[dict]] = defaultdict(list)
    for key, t in jobs.items():
        parts = key.split("/")
        stages[_STAGE_NAMES.get(parts[0], f"rollouts `{parts[-1]}`")].append(t)
    out = {}
    for name, ts in sorted(stages.items(), key=lambda kv: min(t["start"] for t in kv[1])):
        cost = job_cost(ts)
        if cost is not None:
            out[name] = cost
    return out


def timing_lines(out_dir: Path) -> list[str]:
    """Stages of the last sweep run (``timing.json``): compute per stage and the wall time."""
    timing = load_json(Path(out_dir) / "timing.json")
    if not timing.get("jobs"):
        return []
    lines = [
        f"Last run: {timing['wall_seconds'] / 60:.1f} min wall on {timing['workers']} "
        f"worker(s) ({timing['backend']}){'' if timing.get('completed') else ', interrupted'}; "
        "compute per stage (jobs, sum of job seconds, wall span):",
        "",
    ]
    for name, (n, total, span) in timing_stages(timing["jobs"]).items():
        lines.append(f"- {name}: {n} job(s), {total:.0f} s, {span:.0f} s wall")
    return lines


def coverage_lines(cells: list[dict], tasks: list[str]) -> list[str]:
    """Per task and GrOMP arm: in how many cells the manifold was too thin at the prior's
    dimension on held-out demonstrations (``TaskManifold.coverage``), with the message of the
    largest count."""
    found: dict = defaultdict(list)
    for c in cells:
        for arm, result in c.get("arms", {}).items():
            if "coverage_warning" in result:
                found[(c["cell"]["task"], arm)].append((c["cell"]["count"], result))
    lines = []
    for task in tasks:
        for (t, arm), entries in found.items():
            if t != task:
                continue
            warned = [(n, r["coverage_warning"]) for n, r in entries if r["coverage_warning"]]
            if warned:
                n, message = max(warned, key=lambda e: e[0])
                lines.append(
                    f"- {task} `{arm}`: {len(warned)}/{len(entries)} cells; at {n} demos: {message}"
                )
    return lines


def summary_markdown(out_dir: Path, rows: list[dict], cells: list[dict]) -> str:
    config = load_json(out_dir / "config.json").get("config", {})
    compared = _comparisons(rows)
    table = compared[0]
    arms = arm_order(rows, config)
    settled = settled_arms(cells)
    seconds: dict = defaultdict(list)
    for c in cells:
        seconds[c["cell"]["task"]].append(c["seconds"] + (c.get("train_seconds") or 0.0))
    tasks = task_order(rows, config)
    lines = ["# Sweep summary", "", *provenance(out_dir, rows), ""]
    lines += [
        "Cells: `k/n = rate [95% Wilson interval]`. The `GrOMP - DP` column is the paired "
        "difference of success rates, the default GrOMP minus DP on the same seeds, with "
        "Newcombe's 95% interval, the exact McNemar p-value and the discordant pairs "
        "(GrOMP-only : DP-only successes); `GrOMP (paper) - DP` the same for the paper's "
        "method (`gromp-paper`). `gromp-oracle` reads the simulator's true in-hand pose and "
        "`expert` the true state: upper bounds, not results.",
        "",
    ]
    checks = control_checks(table, tasks)
    if checks:
        lines += ["## Control checks", "", *checks, ""]
    for task, title, task_lines in _task_blocks(rows, arms, tasks, compared):
        lines += [f"## {title}", "", *task_lines, ""]
        if task != "all":
            task_rows = [r for r in rows if r["task"] == task]
            res = {
                a: np.mean([r["residual_mean"] for r in task_rows if r["arm"] == a]) for a in arms
            }
            lines += [
                "Mean off-manifold residual of the object pose: "
                + ", ".join(f"{a} {v:.3f}" for a, v in res.items())
                + f". `gromp` bandit's settled dimension per replication: "
                f"{settled.get(task, [])}. Mean compute per cell: {np.mean(seconds[task]):.0f} s "
                "(training and rollouts of every arm, summed over workers).",
                "",
            ]
    coverage = coverage_lines(cells, tasks)
    if coverage:
        lines += [
            "## Manifold coverage",
            "",
            "Cells whose manifold was too thin at the prior's dimension on held-out "
            "demonstrations (`TaskManifold.coverage()`; the bandit may still pick another):",
            "",
            *coverage,
            "",
        ]
    timing = timing_lines(out_dir)
    if timing:
        lines += ["## Timing", "", *timing, ""]
    return "\n".join(lines)


def make_report(out_dir: str | Path) -> dict[str, Path]:
    """Write all figures and ``summary.md``; returns their paths by name."""
    out = Path(out_dir)
    if out.is_file():  # results.csv itself, say
        raise ValueError(f"{out} is a file: give the sweep's output folder (holding results.csv)")
    rows, cells = load_rows(out), load_cells(out)
    if not rows:
        raise ValueError(f"{out / 'results.csv'} holds no trials yet")
    if not cells:
        raise ValueError(
            f"{out / 'cells'} holds no finished cells: the report needs the sweep's whole folder"
        )
    paths = {
        "success": out / "success_vs_demos.png",
        "bandit": out / "bandit_q.png",
        "priors": out / "projection_loss.png",
        "actions": out / "actions.png",
        "off_manifold": out / "off_manifold.png",
        "summary": out / "summary.md",
        "tables": out / "tables.md",
        "trials": out / "trials.csv",
    }
    from .report_figures import (
        plot_actions,
        plot_bandit,
        plot_off_manifold,
        plot_priors,
        plot_success,
        subtitle,
    )

    config = load_json(out / "config.json").get("config", {})
    plot_success(rows, paths["success"], subtitle(out, rows), config)
    plot_bandit(cells, paths["bandit"])
    plot_priors(cells, paths["priors"])
    plot_actions(cells, paths["actions"])
    plot_off_manifold(cells, paths["off_manifold"])
    paths["summary"].write_text(summary_markdown(out, rows, cells))
    paths["tables"].write_text(tables_markdown(rows, arm_order(rows, config)))
    write_trials(rows, paths["trials"])
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Figures and summary table of a sweep.")
    parser.add_argument("results", help="a sweep's output directory (holding results.csv)")
    args = parser.parse_args(argv)
    try:
        paths = make_report(args.results)
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(paths["summary"].read_text())
    for name, path in paths.items():
        print(f"{name:>13}: {path}")
    return 0


def cli() -> int:
    """Console entry point (``gromp-report``): :func:`main` with one-line errors for bad input."""
    from gromp_envs.cli_errors import run_cli

    return run_cli(main, prog="gromp-report")


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.report"))

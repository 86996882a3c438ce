"""The regime map: where GrOMP helps, task by task and rung by rung of the realism ladder.

Usage::

    python -m benchmarks.regime_map [--rungs ideal lab field] [--settings paper ours]
        [--tasks peg nut usb battery] [--counts 20] [--trials 20] [--workers 2]
        [--out outputs/regime-map] [--dir RUNG:SETTING=PATH ...] [--report-only]

For every rung (:data:`gromp_envs.core.realism.RUNGS`) and Diffusion Policy setting it runs one
:mod:`benchmarks.sweep` (the one experiment loop; resumable, so an interrupted map continues)
into ``<out>/<rung>-<setting>``, all arms on the same seeds:

- ``paper``: the paper's DP (shear and proprioception, tool frame) on kinesthetic
  demonstrations (``--dp-inhand none --style kinesthetic``);
- ``ours``: the object-frame DP on the tactile in-hand estimate, clean demonstrations (the
  quick profile's default).

Arms: ``dp``, ``gromp`` (the package's default), ``gromp-paper`` (the paper's method exactly),
``gromp-oracle`` (a bound), ``hold`` and ``expert``. ``--dir RUNG:SETTING=PATH`` reads a sweep
that already ran with those settings instead of running it (the check that it did is the
``realism`` and ``dp_frame`` columns of its results).

``--trials-file F --dir RUNG:SETTING=PATH`` updates a map: the tasks of that re-run sweep
(e.g. one task after a change of its physics) replace theirs in ``F``; everything else is kept,
and the merged ``<out>/regime_trials.csv`` is written (``regime_map.json`` names both sources).

``--trials-file`` alone reports from the compact per-trial file a run writes
(``<out>/regime_trials.csv``; the one behind the tables in benchmarks/README.md is
``benchmarks/results/regime_trials.csv``, and a test re-derives the quoted tables from it).

Printed (and written to ``<out>/regime_map.md``): per task and rung, ``k/n [95 % Wilson]`` of
every arm in both settings, the paired difference ``gromp - dp`` (Newcombe interval, exact
McNemar p) and the DP's mean off-manifold residual (the object pose's distance from the scoring
manifold at the GrOMP arm's dimension, normalised twist units). Figures: ``regime_success.png``
(success against rung, one panel per task) and ``regime_effect.png`` (the GrOMP effect against
the DP's residual).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks import stats
from benchmarks.report import load_rows, paired_table, read_columns, success_table
from gromp_envs.cli_args import positive_int

from .provenance import reports_provenance

#: DP settings: the sweep flags of each (see the module docstring) and the DP's frame.
SETTINGS: dict[str, tuple[tuple[str, ...], str]] = {
    "paper": (("--dp-inhand", "none", "--style", "kinesthetic"), "tool"),
    "ours": ((), "object"),
}
#: The arms every sweep of the map runs.
ARMS = ("dp", "gromp", "gromp-paper", "gromp-oracle", "hold", "expert")


def sweep_argv(
    rung: str, setting: str, out: Path, tasks: list[str], counts: list[int], trials: int, workers
) -> list[str]:
    """The ``benchmarks.sweep`` command line of one (rung, setting) sweep of the map."""
    argv = ["--profile", "quick", "--tasks", *tasks, "--counts", *map(str, counts)]
    argv += ["--trials", str(trials), "--arms", *ARMS, "--realism", rung, "--out", str(out)]
    argv += list(SETTINGS[setting][0])
    if workers:
        argv += ["--workers", str(workers)]
    return argv


def check_sweep(rows: list[dict], rung: str, setting: str, path: Path) -> None:
    """ValueError unless the sweep at ``path`` ran at ``rung`` with ``setting``'s DP."""
    frame = SETTINGS[setting][1]
    for r in rows:
        found = r.get("realism") or "ideal"  # sweeps from before the ladder ran at ideal
        if found != rung:
            raise ValueError(f"{path} ran at realism {found!r}, not {rung!r}")
        if r["arm"] == "dp" and r["dp_frame"] != frame:
            raise ValueError(f"{path}: its DP is {r['dp_frame']}-frame, {setting!r} is {frame}")


#: Columns of the map's compact per-trial file (``regime_trials.csv``): what the tables are
#: computed from, so that a quoted table can be re-derived and checked without the sweeps.
TRIAL_COLUMNS = (
    "rung",
    "setting",
    "task",
    "replication",
    "count",
    "trial",
    "seed",
    "arm",
    "success",
    "residual_mean",
)


def write_trials(runs: dict[tuple[str, str], list[dict]], path: Path) -> None:
    """The per-trial outcomes of every sweep of the map, in :data:`TRIAL_COLUMNS`."""
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(TRIAL_COLUMNS)
        for (rung, setting), rows in runs.items():
            for r in rows:
                w.writerow(
                    [rung, setting]
                    + [r[k] for k in TRIAL_COLUMNS[2:-1]]
                    + [f"{float(r['residual_mean']):.6f}"]
                )


def read_trials(path: Path) -> dict[tuple[str, str], list[dict]]:
    """:func:`write_trials`' file back as ``{(rung, setting): rows}``.

    Raises:
        ValueError: a file without the map's columns.
    """
    rows = read_columns(
        path,
        TRIAL_COLUMNS,
        ("replication", "count", "trial", "seed", "success"),
        ("residual_mean",),
        "regime-map trials file",
    )
    runs: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in rows:
        runs[(r["rung"], r["setting"])].append(r)
    return dict(runs)


def merge_tasks(old: list[dict], new: list[dict]) -> list[dict]:
    """``old`` trials with every task that ``new`` has replaced by ``new``'s trials of it (the
    tasks keep their first-seen order; a task only in ``new`` comes last)."""
    replaced = {r["task"] for r in new}
    order = list(dict.fromkeys([r["task"] for r in old] + [r["task"] for r in new]))
    by_task: dict[str, list[dict]] = defaultdict(list)
    for r in [r for r in old if r["task"] not in replaced] + new:
        by_task[r["task"]].append(r)
    return [r for t in order for r in by_task[t]]


def report(
    runs: dict[tuple[str, str], list[dict]], rungs: list[str], settings: list[str]
) -> tuple[dict, list[str], list[str], str]:
    """The summary, the rungs and settings present (in the order asked) and the Markdown."""
    summary = summarise(runs)
    rungs = [r for r in rungs if any(k[0] == r for k in runs)]
    settings = [s for s in settings if any(k[1] == s for k in runs)]
    return summary, rungs, settings, markdown(summary, rungs, settings)


def summarise(runs: dict[tuple[str, str], list[dict]]) -> dict[str, Any]:
    """``{task: {rung: {setting: {...}}}}``: per arm ``Proportion``, the paired ``gromp - dp``
    and ``gromp-paper - dp`` comparisons and the DP's mean residual, with an ``"all"`` task
    (pooled); the sweep report's own :func:`~benchmarks.report.success_table` and
    :func:`~benchmarks.report.paired_table` (pooled over counts) do the counting and pairing.

    Raises:
        ValueError: two paired trials that do not share their seed.
    """
    from gromp_envs.tasks.registry import task_names

    out: dict = defaultdict(lambda: defaultdict(dict))
    for (rung, setting), rows in runs.items():
        table = success_table(rows)
        paired = {}
        for other in ("gromp", "gromp-paper"):
            try:
                paired[other] = paired_table(rows, other, "dp")
            except ValueError as err:
                raise ValueError(f"{rung} {setting}: unpaired seeds: {err}") from None
        present = {r["task"] for r in rows}
        for task in [t for t in task_names() if t in present] + ["all"]:
            dp = [
                r["residual_mean"] for r in rows if r["arm"] == "dp" and task in ("all", r["task"])
            ]
            out[task][rung][setting] = {
                "arms": {arm: by_count["all"] for arm, by_count in table[task].items()},
                "paired": {other: p[task]["all"] for other, p in paired.items() if task in p},
                "dp_residual": float(np.mean(dp)) if dp else float("nan"),
            }
    return out


def _cell(p: stats.Proportion | None) -> str:
    return "" if p is None else f"{p.successes}/{p.trials} [{p.low:.2f}, {p.high:.2f}]"


def _diff(c: stats.PairedComparison | None) -> str:
    if c is None:
        return ""
    interval = f"[{c.low:+.2f}, {c.high:+.2f}]"
    return f"{c.difference:+.2f} {interval}, p = {c.p_value:.2g} ({c.only_a}:{c.only_b})"


def markdown(summary: dict, rungs: list[str], settings: list[str]) -> str:
    """The map as Markdown tables, one per setting."""
    lines = []
    for setting in settings:
        frame = SETTINGS[setting][1]
        lines += [
            f"**{setting}** ({frame}-frame DP)",
            "",
            "| task | rung | dp | gromp | gromp-paper | gromp-oracle (bound) | hold | expert "
            "| gromp - dp | gromp-paper - dp | DP residual |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for task in summary:
            for rung in rungs:
                e = summary[task].get(rung, {}).get(setting)
                if e is None:
                    continue
                a = e["arms"]
                name = f"**{task}**" if task == "all" else task
                lines.append(
                    f"| {name} | {rung} | {_cell(a.get('dp'))} | {_cell(a.get('gromp'))} | "
                    f"{_cell(a.get('gromp-paper'))} | {_cell(a.get('gromp-oracle'))} | "
                    f"{_cell(a.get('hold'))} | {_cell(a.get('expert'))} | "
                    f"{_diff(e['paired'].get('gromp'))} | "
                    f"{_diff(e['paired'].get('gromp-paper'))} | {e['dp_residual']:.3f} |"
                )
        lines.append("")
    return "\n".join(lines)


def _tally(summary: dict, rung: str, setting: str, other: str) -> str:
    """``ahead / level / behind``: the tasks whose point estimate of ``other - dp`` is
    positive, zero or negative (R1's "ahead on at least 3 of the 4")."""
    signs = [
        np.sign(c.difference)
        for task, by_rung in summary.items()
        if task != "all"
        for c in [by_rung.get(rung, {}).get(setting, {}).get("paired", {}).get(other)]
        if c is not None
    ]
    return f"{signs.count(1)} / {signs.count(0)} / {signs.count(-1)}"


def headline_markdown(summary: dict, rungs: list[str], settings: list[str]) -> str:
    """The map pooled over tasks, one row per (setting, rung): the front README's table.

    Columns: the DP alone, the default GrOMP, the paper's method and the default on the true
    in-hand pose (``k/n [95 % Wilson]``), then each GrOMP minus the DP on the same seeds
    (Newcombe interval, exact McNemar p, discordant pairs) and the tasks ahead / level / behind.
    """
    lines = [
        "| DP | rung | DP alone | GrOMP (default) | GrOMP (paper's method) "
        "| GrOMP, true in-hand pose | GrOMP - DP | tasks ahead / level / behind "
        "| paper's method - DP | tasks ahead / level / behind |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    pooled = summary.get("all", {})
    for setting in settings:
        frame = SETTINGS[setting][1]
        for rung in rungs:
            e = pooled.get(rung, {}).get(setting)
            if e is None:
                continue
            a, pc = e["arms"], e["paired"]
            lines.append(
                f"| {setting} ({frame} frame) | {rung} | {_cell(a.get('dp'))} | "
                f"{_cell(a.get('gromp'))} | {_cell(a.get('gromp-paper'))} | "
                f"{_cell(a.get('gromp-oracle'))} | {_diff(pc.get('gromp'))} | "
                f"{_tally(summary, rung, setting, 'gromp')} | {_diff(pc.get('gromp-paper'))} | "
                f"{_tally(summary, rung, setting, 'gromp-paper')} |"
            )
    return "\n".join(lines) + "\n"


def plot(summary: dict, rungs: list[str], settings: list[str], out: Path) -> list[Path]:
    """``regime_success.png`` and ``regime_effect.png`` (see the module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = [t for t in summary if t != "all"]
    fig, axes = plt.subplots(1, len(tasks), figsize=(4 * len(tasks), 3.4), squeeze=False)
    x = np.arange(len(rungs))
    styles = {"paper": "-", "ours": "--"}
    for ax, task in zip(axes[0], tasks, strict=True):
        for setting in settings:
            for arm, color in (("dp", "C0"), ("gromp", "C1"), ("gromp-paper", "C2")):
                ps = [
                    summary[task].get(r, {}).get(setting, {}).get("arms", {}).get(arm)
                    for r in rungs
                ]
                if all(p is None for p in ps):
                    continue
                y = np.array([np.nan if p is None else p.rate for p in ps])
                lo = np.array([np.nan if p is None else p.rate - p.low for p in ps])
                hi = np.array([np.nan if p is None else p.high - p.rate for p in ps])
                ax.errorbar(
                    x + (0.04 if setting == "ours" else -0.04),
                    y,
                    yerr=[lo, hi],
                    fmt="o" + styles[setting],
                    color=color,
                    capsize=2,
                    label=f"{arm} ({setting})",
                )
        ax.set_xticks(x, rungs)
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(task)
        ax.set_xlabel("realism rung")
    axes[0][0].set_ylabel("success rate (95 % Wilson)")
    axes[0][-1].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    success_png = out / "regime_success.png"
    fig.savefig(success_png, dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5.5, 4))
    markers = {"paper": "o", "ours": "s"}
    for i, task in enumerate(tasks):
        for rung in rungs:
            for setting in settings:
                e = summary[task].get(rung, {}).get(setting)
                if e is None or "gromp" not in e["paired"]:
                    continue
                c = e["paired"]["gromp"]
                ax.errorbar(
                    e["dp_residual"],
                    c.difference,
                    yerr=[[c.difference - c.low], [c.high - c.difference]],
                    fmt=markers[setting],
                    color=f"C{i}",
                    capsize=2,
                )
                ax.annotate(
                    rung,
                    (e["dp_residual"], c.difference),
                    fontsize=6,
                    xytext=(3, 3),
                    textcoords="offset points",
                )
    for i, task in enumerate(tasks):
        ax.plot([], [], "o", color=f"C{i}", label=task)
    for setting in settings:
        ax.plot([], [], markers[setting], color="grey", label=f"{setting} DP")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("DP's mean off-manifold residual")
    ax.set_ylabel("gromp - dp (paired, 95 % Newcombe)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    effect_png = out / "regime_effect.png"
    fig.savefig(effect_png, dpi=120)
    plt.close(fig)
    return [success_png, effect_png]


def _parse_dirs(items: list[str], rungs: Sequence[str]) -> dict[tuple[str, str], Path]:
    """``--dir RUNG:SETTING=PATH`` values as ``{(rung, setting): path}``.

    Raises:
        ValueError: a malformed item, an unknown rung or setting, a pair given twice, or a
            path that is not a folder.
    """
    out: dict[tuple[str, str], Path] = {}
    for item in items:
        key, sep, path = item.partition("=")
        rung, sep2, setting = key.partition(":")
        if not sep or not sep2 or not path:
            raise ValueError(f"--dir expects RUNG:SETTING=PATH, got {item!r}")
        if rung not in rungs:
            raise ValueError(f"--dir {item!r}: unknown rung {rung!r}; rungs: {list(rungs)}")
        if setting not in SETTINGS:
            raise ValueError(
                f"--dir {item!r}: unknown setting {setting!r}; settings: {list(SETTINGS)}"
            )
        if (rung, setting) in out:
            raise ValueError(f"--dir {rung}:{setting} given twice")
        if not Path(path).is_dir():
            raise ValueError(f"--dir {item!r}: {path!r} is not a sweep folder")
        out[(rung, setting)] = Path(path)
    return out


@reports_provenance
def main(argv: list[str] | None = None) -> int:
    from gromp_envs.core.realism import RUNGS
    from gromp_envs.tasks.registry import task_names

    p = argparse.ArgumentParser(
        prog="python -m benchmarks.regime_map", description=__doc__.split("\n")[0]
    )
    p.add_argument("--rungs", nargs="+", choices=list(RUNGS), default=list(RUNGS))
    p.add_argument("--settings", nargs="+", choices=list(SETTINGS), default=list(SETTINGS))
    p.add_argument("--tasks", nargs="+", choices=list(task_names()), default=list(task_names()))
    p.add_argument("--counts", nargs="+", type=positive_int, default=[20])
    p.add_argument("--trials", type=positive_int, default=20)
    p.add_argument("--workers", type=positive_int, default=None)
    p.add_argument("--out", default="outputs/regime-map")
    p.add_argument("--dir", action="append", default=[], metavar="RUNG:SETTING=PATH")
    p.add_argument("--report-only", action="store_true", help="read the sweeps, run none")
    p.add_argument(
        "--trials-file",
        type=Path,
        default=None,
        help="report from a regime_trials.csv (e.g. benchmarks/results/regime_trials.csv)",
    )
    args = p.parse_args(argv)
    try:
        given = _parse_dirs(args.dir, list(RUNGS))
    except ValueError as err:
        p.error(str(err))
    unused = [f"{r}:{s}" for r, s in given if r not in args.rungs or s not in args.settings]
    if unused:
        p.error(
            f"--dir {', '.join(unused)}: not among --rungs {args.rungs} / --settings "
            f"{args.settings}"
        )
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        p.error(f"--out {str(out)!r} is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    runs: dict[tuple[str, str], list[dict]] = {}
    if args.trials_file is not None:
        try:
            runs = read_trials(args.trials_file)
        except (OSError, ValueError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        runs = {
            k: [r for r in v if r["task"] in args.tasks]
            for k, v in runs.items()
            if k[0] in args.rungs and k[1] in args.settings
        }
    # With --trials-file, a --dir replaces that sweep's tasks in the file (an update of the map
    # by re-run sweeps); without it, every (rung, setting) is read or run.
    updating = args.trials_file is not None
    pairs = (
        [k for k in given if k[0] in args.rungs and k[1] in args.settings]
        if updating
        else [(r, s) for r in args.rungs for s in args.settings]
    )
    for rung, setting in pairs:
        path = given.get((rung, setting), out / f"{rung}-{setting}")
        if (rung, setting) not in given and not args.report_only:
            from benchmarks import sweep

            argv_s = sweep_argv(
                rung, setting, path, args.tasks, args.counts, args.trials, args.workers
            )
            print(f"== {rung} / {setting}: python -m benchmarks.sweep {' '.join(argv_s)}")
            code = sweep.main([*argv_s, "--no-progress"])
            if code:
                return code
        if not (path / "results.csv").exists():
            print(f"-- {rung} / {setting}: no results at {path}, skipped")
            continue
        rows = [r for r in load_rows(path) if r["task"] in args.tasks]
        try:
            check_sweep(rows, rung, setting, path)
        except ValueError as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        if updating:
            rows = merge_tasks(runs.get((rung, setting), []), rows)
        runs[(rung, setting)] = rows
    if not runs:
        print("error: no sweep results to map", file=sys.stderr)
        return 2
    summary, rungs, settings, text = report(runs, args.rungs, args.settings)
    headline = headline_markdown(summary, rungs, settings)
    text += "\n**Pooled over the tasks**\n\n" + headline
    print(text)
    (out / "regime_map.md").write_text(text + "\n")
    if not updating or given:
        write_trials(runs, out / "regime_trials.csv")
        if updating:
            sources: dict[str, Any] = {
                "trials_file": str(args.trials_file),
                "replaced": {f"{r}:{s}": str(path) for (r, s), path in given.items()},
            }
        else:
            sources = {f"{r}:{s}": str(given.get((r, s), out / f"{r}-{s}")) for r, s in runs}
        (out / "regime_map.json").write_text(json.dumps({"sources": sources}, indent=1) + "\n")
    for path in plot(summary, rungs, settings, out):
        print(f"figure: {path}")
    return 0


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.regime_map"))

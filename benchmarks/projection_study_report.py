"""The projection study's analyses, tables and figures.

Part of :mod:`benchmarks.projection_study` (which re-exports every name).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import stats
from .projection_study_config import (
    PUSH_BOUND,
    TASK_IDS,
    StudyConfig,
    format_rate,
    mcnemar_exact,
)
from .projection_study_rollouts import (
    Arm,
    Job,
    RolloutStore,
    block_jobs,
    run_rollout,
    study_manifold,
)

# ================================================================================ analyses


def goal_displacement(manifold: Any, demos: Sequence[dict[str, np.ndarray]]) -> dict[str, list]:
    """Project the demonstrations' own final object poses at every dim.

    Returns ``moved_mean`` / ``moved_max`` (distance the projection moves them) and
    ``push_mean`` / ``push_max`` (increase of their distance to their mean position), per dim
    0..6, in metres.
    """
    F = np.stack([d["T_so"][-1] for d in demos])
    if manifold.frame == "tool":
        raise ValueError("goal_displacement measures object-frame manifolds")
    c = F[:, :3, 3].mean(axis=0)
    before = np.linalg.norm(F[:, :3, 3] - c, axis=1)
    out: dict[str, list] = {"moved_mean": [], "moved_max": [], "push_mean": [], "push_max": []}
    for dim in range(7):
        P = manifold.project(F, dim)
        moved = np.linalg.norm(P[:, :3, 3] - F[:, :3, 3], axis=1)
        push = np.linalg.norm(P[:, :3, 3] - c, axis=1) - before
        out["moved_mean"].append(float(moved.mean()))
        out["moved_max"].append(float(moved.max()))
        out["push_mean"].append(float(push.mean()))
        out["push_max"].append(float(push.max()))
    return out


def run_bandit(
    task: str, variant: str, config: StudyConfig, out: Path, store: RolloutStore, log
) -> dict[str, Any]:
    """The bandit sanity check for one task and variant (rollouts shared with the grid)."""
    from gromp_policies.bandit import ManifoldBandit

    spec = config.bandit
    assert spec is not None
    m = study_manifold(
        task,
        spec.spread,
        variant,
        "object",
        spec.demos,
        os.fspath(out),
        config.seed,
        config.tactile,
        config.realism,
    )
    seed = int(
        np.random.SeedSequence([config.seed, 29, list(TASK_IDS).index(task)]).generate_state(1)[0]
    )
    bandit = ManifoldBandit.from_manifold(
        m,
        rule="paper",
        step_size=spec.step_size,
        epsilon=spec.epsilon,
        trials_per_update=1,
        seed=seed,
    )
    arms, outcomes = [], []
    for trial in range(spec.trials):
        dim = bandit.select()
        job = Job(task, spec.spread, spec.error, Arm(variant, "object", spec.demos, dim), trial)
        got = store.outcome(job)
        if got is None:
            store.add([run_rollout(job, config, out)])
            got = store.outcome(job)
        bandit.record(bool(got))
        arms.append(dim)
        outcomes.append(bool(got))
    return {
        "task": task,
        "variant": variant,
        "prior": (1.0 - m.projection_loss()).tolist(),
        "history": bandit.history.tolist(),
        "arms": arms,
        "successes": outcomes,
        "greedy_start": int(np.argmax(1.0 - m.projection_loss())),
        "greedy_end": bandit.greedy_arm,
    }


def success_table(
    config: StudyConfig, store: RolloutStore
) -> dict[tuple[str, str, str, str, str, int, int], tuple[int, int]]:
    """``{(task, spread, error, variant|"none", frame, demos, dim): (successes, trials)}``
    over the profile's seeds (dim -1 for no projection)."""
    table: dict = {}
    for job in block_jobs(config):
        got = store.outcome(job)
        if got is None:
            continue
        a = job.arm
        key = (job.task, job.spread, job.error.name, a.variant or "none", a.frame, a.demos, a.dim)
        s, n = table.get(key, (0, 0))
        table[key] = (s + int(got), n + 1)
    return table


# ================================================================================ report


def _md_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def displacement_markdown(disp: dict, config: StudyConfig) -> list[str]:
    lines = [
        "### Goal displacement: the demonstrations' own final poses, projected",
        "",
        "Per cell: distance the projection moves the assembled poses (mean, mm) / increase of "
        "their distance to their mean position (max over demonstrations, mm). Criterion: "
        f"increase <= {PUSH_BOUND * 1e3:.2f} mm at every dim >= 1.",
        "",
    ]
    for spread in sorted({k[1] for k in disp}):
        lines.append(f"Spread `{spread}`:")
        lines.append("")
        rows = []
        for (task, sp, variant, n), d in sorted(disp.items()):
            if sp != spread:
                continue
            cells = [
                f"{d['moved_mean'][i] * 1e3:.2f} / {d['push_max'][i] * 1e3:+.2f}"
                for i in range(1, 7)
            ]
            worst = max(d["push_max"][1:])
            ok = "yes" if worst <= PUSH_BOUND else "no"
            rows.append([task, variant, str(n), *cells, f"{worst * 1e3:+.3f} ({ok})"])
        lines += _md_table(
            ["task", "variant", "demos", *[f"dim {i}" for i in range(1, 7)], "worst push (meets)"],
            rows,
        )
        lines.append("")
        for variant in sorted({k[2] for k in disp if k[1] == spread}):
            worst = {
                (k[0], k[3]): max(d["push_max"][1:])
                for k, d in disp.items()
                if k[1] == spread and k[2] == variant
            }
            (task, n), w = max(worst.items(), key=lambda kv: kv[1])
            verdict = "meets" if w <= PUSH_BOUND else "misses"
            lines.append(
                f"- `{variant}` {verdict} the criterion on {len(worst)} task/demo-count cells: "
                f"worst increase {w * 1e3:+.3f} mm ({task}, {n} demos)."
            )
        lines.append("")
    return lines


def coverage_markdown(cov: dict) -> list[str]:
    lines = [
        "### Held-out coverage (TaskManifold.coverage, 5-fold by demonstration)",
        "",
        "Largest distance a held-out demonstration's final pose is moved by the projection (mm) "
        "per dim; the tolerance is the task's clearance. `prior` = the loss prior's dim.",
        "",
    ]
    rows = []
    for (task, spread, variant, n), c in sorted(cov.items()):
        rows.append(
            [task, spread, variant, str(n), str(c["best_dim"])]
            + [f"{x * 1e3:.2f}" for x in c["shift_max"][1:6]]
            + [f"{c['tolerance'] * 1e3:.2f}", ",".join(map(str, c["thin_dims"])) or "-"]
        )
    lines += _md_table(
        [
            "task",
            "spread",
            "variant",
            "demos",
            "prior",
            "dim 1",
            "dim 2",
            "dim 3",
            "dim 4",
            "dim 5",
            "clearance",
            "dims over",
        ],
        rows,
    )
    return lines + [""]


def success_markdown(table: dict, config: StudyConfig) -> list[str]:
    lines: list[str] = []
    for b in config.blocks:
        lines += [
            f"### Success, block `{b.name}` (`{b.condition}`, frame {'/'.join(b.frames)}, "
            f"{config.seeds} trials per cell, same seeds across arms)",
            "",
            "Cells: successes/trials [95% Wilson interval]; `no proj.` is the same expert with the "
            "same errors driving the env directly.",
            "",
        ]
        for task in config.tasks:
            rows = []
            for err in b.errors:
                base = table.get((task, b.condition, err.name, "none", "object", 0, -1))
                for v in b.variants:
                    for f in b.frames:
                        for n in b.demo_counts:
                            cells = []
                            for d in b.dims:
                                got = table.get((task, b.condition, err.name, v, f, n, d))
                                cells.append(format_rate(*got) if got else "n/a")
                            rows.append(
                                [
                                    err.name,
                                    Arm(v, f, n, 0).label,
                                    format_rate(*base) if base else "n/a",
                                    *cells,
                                ]
                            )
            lines.append(f"**{task}**")
            lines.append("")
            lines += _md_table(["error", "arm", "no proj.", *[f"dim {d}" for d in b.dims]], rows)
            lines.append("")
    return lines


def prior_dim_markdown(config: StudyConfig, store: RolloutStore, cov: dict) -> list[str]:
    """Success at the dimension the loss prior picks (``best_dim``), per variant, against no
    projection on the same seeds (difference and exact McNemar p)."""
    lines = [
        "### Success at the prior's dimension (`argmin L_proj`, what the bandit starts from)",
        "",
        "Per cell: successes/trials [95% Wilson] at the prior's dim (in brackets after the "
        "variant), and the paired difference to no projection with its exact McNemar p.",
        "",
    ]
    for b in config.blocks:
        if "object" not in b.frames:
            continue
        rows = []
        for task in config.tasks:
            for err in b.errors:
                base_jobs = [Job(task, b.condition, err, Arm(), t) for t in range(config.seeds)]
                base = [store.outcome(j) for j in base_jobs]
                if any(x is None for x in base):
                    continue
                cells = []
                for v in b.variants:
                    for n in b.demo_counts:
                        c = cov.get((task, b.condition, v, n))
                        if c is None or c["best_dim"] not in b.dims:
                            cells.append("n/a")
                            continue
                        d = c["best_dim"]
                        got = [
                            store.outcome(Job(task, b.condition, err, Arm(v, "object", n, d), t))
                            for t in range(config.seeds)
                        ]
                        if any(x is None for x in got):
                            cells.append("n/a")
                            continue
                        diff = (sum(got) - sum(base)) / len(base)
                        cells.append(
                            f"(dim {d}) {format_rate(sum(got), len(got))}, "
                            f"{diff:+.1f} p={mcnemar_exact(got, base):.2f}"
                        )
                rows.append([task, err.name, format_rate(sum(base), len(base)), *cells])
        if not rows:
            continue
        header = [f"{v}, {n}" for v in b.variants for n in b.demo_counts]
        lines.append(f"Block `{b.name}` (`{b.condition}`):")
        lines.append("")
        lines += _md_table(["task", "error", "no proj.", *header], rows)
        lines.append("")
    return lines


def bandit_markdown(results: list[dict], table: dict, config: StudyConfig) -> list[str]:
    spec = config.bandit
    if not results or spec is None:
        return []
    lines = [
        f"### Bandit sanity ({spec.trials} trials, error {spec.error.name}, prior from "
        f"{spec.demos} demonstrations, gamma {spec.step_size}, epsilon {spec.epsilon}, K = 1)",
        "",
        "`succeeds` = the final greedy dim's rate in the success grid (same error and demos, "
        "if measured there).",
        "",
    ]
    rows = []
    for r in results:
        got = table.get(
            (
                r["task"],
                spec.spread,
                spec.error.name,
                r["variant"],
                "object",
                spec.demos,
                r["greedy_end"],
            )
        )
        rows.append(
            [
                r["task"],
                r["variant"],
                str(r["greedy_start"]),
                str(r["greedy_end"]),
                format_rate(sum(r["successes"]), len(r["successes"])),
                format_rate(*got) if got else "n/a",
                " ".join(str(x) for x in np.bincount(r["arms"], minlength=7)),
            ]
        )
    lines += _md_table(
        [
            "task",
            "variant",
            "prior's arm",
            "greedy after",
            "bandit trials",
            "succeeds",
            "pulls per arm 0..6",
        ],
        rows,
    )
    return lines + [""]


def plot_success(table: dict, config: StudyConfig, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    b = config.blocks[0]
    errs = list(b.errors)
    fig, axes = plt.subplots(
        len(errs),
        len(config.tasks),
        figsize=(4 * len(config.tasks), 3.0 * len(errs)),
        squeeze=False,
    )
    colors = {"paper": "tab:blue", "goal": "tab:green", "phase": "tab:purple"}
    styles = ["o-", "s--", "^:"]
    series = [(v, n) for v in b.variants for n in b.demo_counts]
    for r, err in enumerate(errs):
        for c, task in enumerate(config.tasks):
            ax = axes[r][c]
            base = table.get((task, b.condition, err.name, "none", "object", 0, -1))
            if base:
                ax.axhline(base[0] / base[1], color="k", ls="--", lw=1, label="no projection")
            for j, (v, n) in enumerate(series):
                k = b.demo_counts.index(n)
                pts = [
                    (d, table[(task, b.condition, err.name, v, "object", n, d)])
                    for d in b.dims
                    if (task, b.condition, err.name, v, "object", n, d) in table
                ]
                if not pts:
                    continue
                # spread the series sideways so that equal rates stay visible
                x = np.array([p[0] for p in pts]) + 0.5 * (j - (len(series) - 1) / 2) / len(series)
                rate = np.array([s / m for _, (s, m) in pts])
                ci = np.array([stats.rate_interval(s, m) for _, (s, m) in pts])
                ax.errorbar(
                    x,
                    rate,
                    yerr=[rate - ci[:, 0], ci[:, 1] - rate],
                    fmt=styles[k % 3],
                    color=colors.get(v, "gray"),
                    capsize=1.5,
                    ms=3.5,
                    lw=1,
                    elinewidth=0.6,
                    alpha=0.9,
                    label=f"{v}, {n} demos",
                )
            ax.set(
                title=f"{task}, error {err.name}",
                xlabel="manifold dimension i",
                ylabel="success rate",
                ylim=(-0.05, 1.05),
                xticks=range(7),
            )
            ax.grid(alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8)
    fig.suptitle(
        f"success vs fixed manifold dimension, {config.seeds} trials per point "
        "(95% Wilson intervals); dashed: no projection",
        fontsize=10,
    )
    fig.tight_layout(rect=(0, 0.05, 1, 0.97))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_bandit(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(r["task"] for r in results))
    variants = list(dict.fromkeys(r["variant"] for r in results))
    fig, axes = plt.subplots(
        len(variants), len(tasks), figsize=(4 * len(tasks), 3.0 * len(variants)), squeeze=False
    )
    for r in results:
        ax = axes[variants.index(r["variant"])][tasks.index(r["task"])]
        hist = np.asarray(r["history"])
        for arm in range(hist.shape[1]):
            ax.plot(np.arange(len(hist)), hist[:, arm], label=f"i={arm}")
        ax.set(title=f"{r['task']}, {r['variant']}", xlabel="trial", ylabel="Q(i)")
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_displacement(disp: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = [t for t in TASK_IDS if any(k[0] == t for k in disp)]
    fig, axes = plt.subplots(1, len(tasks), figsize=(4 * len(tasks), 3.2), squeeze=False)
    colors = {"paper": "tab:blue", "goal": "tab:green", "phase": "tab:purple"}
    for (task, spread, variant, n), d in sorted(disp.items()):
        if spread != "default":
            continue
        ax = axes[0][tasks.index(task)]
        ax.plot(
            range(1, 7),
            np.array(d["push_max"][1:]) * 1e3,
            "o-",
            color=colors.get(variant, "gray"),
            alpha=0.4 + 0.6 * (n == max(k[3] for k in disp if k[0] == task and k[2] == variant)),
            label=f"{variant}, {n}",
        )
    for ax, task in zip(axes[0], tasks, strict=True):
        ax.axhline(PUSH_BOUND * 1e3, color="k", ls="--", lw=1)
        ax.set_yscale("symlog", linthresh=0.01)
        ax.set(
            title=task,
            xlabel="manifold dimension i",
            ylabel="final poses pushed from goal, max (mm)",
        )
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

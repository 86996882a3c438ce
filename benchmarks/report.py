"""Figures and tables of a sweep: ``python -m benchmarks.report RESULTS_DIR``.

Reads what :mod:`benchmarks.sweep` wrote (``results.csv`` and ``cells/*.json``) and writes,
next to them:

- ``success_vs_demos.png``: success rate against demonstration count, GrOMP vs DP per task,
  mean over replications with a shaded band of one standard deviation (the paper's left panels);
- ``bandit_q.png``: the bandit's Q(i) of every arm over the trial horizon, averaged over
  replications (the paper's right panels);
- ``projection_loss.png``: the projection-loss priors ``L_proj^i`` per task (paper Fig. 3a);
- ``actions.png``: diffused vs projected actions of one GrOMP rollout (paper Fig. 3c);
- ``off_manifold.png``: the object's off-manifold error over the episode with and without
  projection — the compounding error that GrOMP claims to remove (beyond the paper);
- ``summary.md``: per task, success mean and spread per count and method, and the arm the
  bandit settled on.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

METHOD_STYLE = {"dp": ("Diffusion Policy", "tab:orange"), "gromp": ("GrOMP + DP", "tab:blue")}


def load_rows(out_dir: Path) -> list[dict]:
    path = out_dir / "results.csv"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: run `python -m benchmarks.sweep` first")
    with path.open() as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k in ("replication", "count", "trial", "arm", "success", "steps", "seed"):
            r[k] = int(r[k])
        for k in ("residual_mean", "residual_final"):
            r[k] = float(r[k])
    return rows


def load_cells(out_dir: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((out_dir / "cells").glob("*.json"))]


def success_table(rows: list[dict]) -> dict:
    """``{task: {method: {count: (mean, std over replications, n_trials)}}}``."""
    per_rep: dict = defaultdict(list)
    for r in rows:
        per_rep[(r["task"], r["method"], r["count"], r["replication"])].append(r["success"])
    table: dict = defaultdict(lambda: defaultdict(dict))
    grouped: dict = defaultdict(list)
    for (task, method, count, _rep), succ in per_rep.items():
        grouped[(task, method, count)].append((np.mean(succ), len(succ)))
    for (task, method, count), vals in grouped.items():
        rates = np.array([v[0] for v in vals])
        table[task][method][count] = (
            float(rates.mean()),
            float(rates.std()),
            sum(v[1] for v in vals),
        )
    return table


def settled_arms(cells: list[dict]) -> dict[str, list[int]]:
    """The greedy arm of each replication's bandit after its last finished cell, per task."""
    last: dict = {}
    for c in cells:
        cell = c["cell"]
        key = (cell["task"], cell["replication"])
        if key not in last or cell["index"] > last[key]["cell"]["index"]:
            last[key] = c
    arms: dict[str, list[int]] = defaultdict(list)
    for (task, _rep), c in sorted(last.items()):
        q = np.asarray(c["bandit_history"])[-1]
        arms[task].append(int(np.argmax(q)))
    return arms


def summary_markdown(rows: list[dict], cells: list[dict]) -> str:
    table = success_table(rows)
    arms = settled_arms(cells)
    seconds = defaultdict(list)
    for c in cells:
        seconds[c["cell"]["task"]].append(c["seconds"])
    lines = ["# Sweep summary", ""]
    for task in sorted(table):
        lines += [f"## {task}", ""]
        lines += ["| demos | DP success | GrOMP success | trials per method |", "|---|---|---|---|"]
        counts = sorted(set(table[task].get("dp", {})) | set(table[task].get("gromp", {})))
        for n in counts:
            cols = []
            for m in ("dp", "gromp"):
                if n in table[task].get(m, {}):
                    mean, std, k = table[task][m][n]
                    cols.append(f"{mean:.2f} ± {std:.2f}")
                else:
                    cols.append("–")
            k = table[task].get("gromp", table[task].get("dp"))[n][2]
            lines.append(f"| {n} | {cols[0]} | {cols[1]} | {k} |")
        task_rows = [r for r in rows if r["task"] == task]
        dp = np.mean([r["success"] for r in task_rows if r["method"] == "dp"])
        gr = np.mean([r["success"] for r in task_rows if r["method"] == "gromp"])
        res_dp = np.mean([r["residual_mean"] for r in task_rows if r["method"] == "dp"])
        res_gr = np.mean([r["residual_mean"] for r in task_rows if r["method"] == "gromp"])
        lines += [
            "",
            f"Overall success: DP {dp:.2f}, GrOMP {gr:.2f}. Mean off-manifold residual of the "
            f"object pose: DP {res_dp:.3f}, GrOMP {res_gr:.3f}. Bandit's settled arm per "
            f"replication: {arms.get(task, [])}. Mean time per cell: "
            f"{np.mean(seconds[task]):.0f} s.",
            "",
        ]
    return "\n".join(lines)


def plot_success(rows: list[dict], path: Path) -> None:
    table = success_table(rows)
    tasks = sorted(table)
    fig, axes = plt.subplots(1, len(tasks), figsize=(4 * len(tasks), 3.2), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for method, (label, color) in METHOD_STYLE.items():
            data = table[task].get(method, {})
            if not data:
                continue
            counts = sorted(data)
            mean = np.array([data[n][0] for n in counts])
            std = np.array([data[n][1] for n in counts])
            ax.plot(counts, mean, "o-", color=color, label=label)
            ax.fill_between(
                counts, np.clip(mean - std, 0, 1), np.clip(mean + std, 0, 1), color=color, alpha=0.2
            )
        ax.set(title=task, xlabel="demonstrations", ylabel="success rate", ylim=(-0.05, 1.05))
        ax.grid(alpha=0.3)
    axes[0][0].legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_bandit(cells: list[dict], path: Path) -> None:
    chains: dict = defaultdict(dict)
    for c in cells:
        chains[(c["cell"]["task"], c["cell"]["replication"])][c["cell"]["index"]] = c
    per_task: dict = defaultdict(list)
    for (task, _rep), by_index in chains.items():
        # the history of the last cell of the chain covers the whole horizon so far
        per_task[task].append(np.asarray(by_index[max(by_index)]["bandit_history"]))
    tasks = sorted(per_task)
    fig, axes = plt.subplots(1, len(tasks), figsize=(4 * len(tasks), 3.2), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        length = min(len(h) for h in per_task[task])
        hist = np.stack([h[:length] for h in per_task[task]])  # (reps, updates+1, 7)
        mean, std = hist.mean(0), hist.std(0)
        x = np.arange(length)
        for arm in range(mean.shape[1]):
            ax.plot(x, mean[:, arm], label=f"i={arm}")
            ax.fill_between(x, mean[:, arm] - std[:, arm], mean[:, arm] + std[:, arm], alpha=0.15)
        ax.set(title=task, xlabel="trial", ylabel="Q(i)")
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_priors(cells: list[dict], path: Path) -> None:
    priors: dict = defaultdict(list)
    for c in cells:
        if c.get("prior_losses"):
            priors[c["cell"]["task"]].append(c["prior_losses"])
    fig, ax = plt.subplots(figsize=(5, 3.2))
    for task in sorted(priors):
        loss = np.asarray(priors[task])
        ax.errorbar(np.arange(7), loss.mean(0), yerr=loss.std(0), marker="o", capsize=3, label=task)
    ax.set(xlabel="manifold dimension i", ylabel=r"$L_{proj}^i$", title="projection-loss priors")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _first_trace(cells: list[dict], method: str) -> dict | None:
    for c in sorted(cells, key=lambda c: (c["cell"]["task"], -c["cell"]["count"])):
        if method in c.get("traces", {}):
            return c["traces"][method] | {"task": c["cell"]["task"], "count": c["cell"]["count"]}
    return None


def plot_actions(cells: list[dict], path: Path) -> None:
    trace = _first_trace(cells, "gromp")
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2))
    if trace is not None and trace.get("raw_action"):
        raw = np.asarray(trace["raw_action"])
        proj = np.asarray(trace["projected_action"])
        t = np.arange(len(raw))
        for k, (ax, name) in enumerate(zip(axes, "xyz")):
            ax.plot(t, 1e3 * raw[:, k], color="tab:orange", label="diffused")
            ax.plot(t, 1e3 * proj[:, k], color="tab:blue", label="projected")
            if trace.get("object_position"):
                ax.plot(
                    t,
                    1e3 * np.asarray(trace["object_position"])[:, k],
                    "k:",
                    lw=1,
                    label="object (observed)",
                )
            ax.set(xlabel="step", ylabel=f"tool {name} [mm]")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.suptitle(f"{trace['task']}, {trace['count']} demos, arm {trace.get('dim')}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_off_manifold(cells: list[dict], path: Path) -> None:
    tasks = sorted({c["cell"]["task"] for c in cells})
    fig, axes = plt.subplots(1, len(tasks), figsize=(4 * len(tasks), 3.2), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for method, (label, color) in METHOD_STYLE.items():
            curves = [
                np.asarray(c["traces"][method]["residual"])
                for c in cells
                if c["cell"]["task"] == task and method in c.get("traces", {})
            ]
            curves = [x for x in curves if x.size]
            if not curves:
                continue
            length = max(len(x) for x in curves)
            # episodes end at different times: hold each curve's last value
            padded = np.stack([np.pad(x, (0, length - len(x)), mode="edge") for x in curves])
            mean, std = padded.mean(0), padded.std(0)
            x = np.arange(length)
            ax.plot(x, mean, color=color, label=label)
            ax.fill_between(x, np.maximum(mean - std, 0), mean + std, color=color, alpha=0.2)
        ax.set(title=task, xlabel="step", ylabel="off-manifold residual")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def make_report(out_dir: str | Path) -> dict[str, Path]:
    """Write all figures and ``summary.md``; returns their paths by name."""
    out = Path(out_dir)
    rows, cells = load_rows(out), load_cells(out)
    if not rows:
        raise ValueError(f"{out / 'results.csv'} holds no trials yet")
    paths = {
        "success": out / "success_vs_demos.png",
        "bandit": out / "bandit_q.png",
        "priors": out / "projection_loss.png",
        "actions": out / "actions.png",
        "off_manifold": out / "off_manifold.png",
        "summary": out / "summary.md",
    }
    plot_success(rows, paths["success"])
    plot_bandit(cells, paths["bandit"])
    plot_priors(cells, paths["priors"])
    plot_actions(cells, paths["actions"])
    plot_off_manifold(cells, paths["off_manifold"])
    paths["summary"].write_text(summary_markdown(rows, cells))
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


if __name__ == "__main__":
    sys.exit(main())

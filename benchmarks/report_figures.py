"""The sweep report's figures: success against demonstrations, the bandit's values, the
projection-loss priors, diffused vs projected actions, the off-manifold residual.

Part of :mod:`benchmarks.report` (``make_report`` writes them).
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .report import ARM_STYLE, arm_order, load_json, success_table, task_order  # noqa: E402


def arm_style(arm: str, k: int) -> tuple[str, str]:
    if arm in ARM_STYLE:
        return ARM_STYLE[arm]
    return arm, f"C{k % 10}"


def subtitle(out_dir: Path, rows: list[dict]) -> str:
    config = load_json(out_dir / "config.json").get("config", {})
    judges = ",".join(str(j) for j in sorted({r["judge_version"] for r in rows}))
    gromp_src = next((r["inhand"] for r in rows if r["arm"] == "gromp"), "-")
    return (
        f"profile {config.get('name')}, judge v{judges}, tactile {config.get('tactile')}, "
        f"GrOMP in-hand {gromp_src}, manifold {config.get('manifold')}, demos "
        f"{config.get('demo_style')}; 95% Wilson bands"
    )


def plot_success(
    rows: list[dict], path: Path, subtitle: str = "", config: dict | None = None
) -> None:
    table = success_table(rows)
    tasks = task_order(rows, config)
    arms = arm_order(rows, config)
    sources = {r["arm"]: r["inhand"] for r in rows}
    fig, axes = plt.subplots(1, len(tasks), figsize=(4 * len(tasks), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for k, arm in enumerate(arms):
            label, color = arm_style(arm, k)
            if arm == "gromp":
                label = f"{label} ({sources[arm]})"
            data = table[task].get(arm, {})
            counts = sorted(n for n in data if n != "all")
            if not counts:
                continue
            rate = np.array([data[n].rate for n in counts])
            lo = np.array([data[n].low for n in counts])
            hi = np.array([data[n].high for n in counts])
            dashed = arm in ("hold", "expert", "gromp-oracle")
            ax.plot(counts, rate, "o--" if dashed else "o-", color=color, label=label)
            ax.fill_between(counts, lo, hi, color=color, alpha=0.12)
        ax.set(title=task, xlabel="demonstrations", ylabel="success rate", ylim=(-0.05, 1.05))
        ax.grid(alpha=0.3)
    axes[0][0].legend(loc="best", fontsize=7)
    if subtitle:
        import textwrap

        fig.suptitle(textwrap.fill(subtitle, width=70 * len(tasks)), fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_bandit(cells: list[dict], path: Path, arm: str = "gromp") -> None:
    chains: dict = defaultdict(dict)
    for c in cells:
        if c.get("arms", {}).get(arm, {}).get("bandit_history"):
            chains[(c["cell"]["task"], c["cell"]["replication"])][c["cell"]["index"]] = c
    per_task: dict = defaultdict(list)
    for (task, _rep), by_index in chains.items():
        # the history of the last cell of the chain covers the whole horizon so far
        per_task[task].append(np.asarray(by_index[max(by_index)]["arms"][arm]["bandit_history"]))
    tasks = sorted(per_task)
    fig, axes = plt.subplots(1, max(1, len(tasks)), figsize=(4 * max(1, len(tasks)), 3.2))
    axes = np.atleast_1d(axes)
    for ax, task in zip(axes, tasks):
        length = min(len(h) for h in per_task[task])
        hist = np.stack([h[:length] for h in per_task[task]])  # (reps, updates+1, 7)
        mean, std = hist.mean(0), hist.std(0)
        x = np.arange(length)
        for i in range(mean.shape[1]):
            ax.plot(x, mean[:, i], label=f"i={i}")
            ax.fill_between(x, mean[:, i] - std[:, i], mean[:, i] + std[:, i], alpha=0.15)
        ax.set(title=f"{task} ({arm})", xlabel="trial", ylabel="Q(i)")
        ax.grid(alpha=0.3)
    if tasks:
        axes[-1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_priors(cells: list[dict], path: Path, arm: str = "gromp") -> None:
    priors: dict = defaultdict(list)
    for c in cells:
        p = c.get("arms", {}).get(arm, {}).get("prior_losses")
        if p:
            priors[c["cell"]["task"]].append(p)
    fig, ax = plt.subplots(figsize=(5, 3.2))
    for task in sorted(priors):
        loss = np.asarray(priors[task])
        ax.errorbar(np.arange(7), loss.mean(0), yerr=loss.std(0), marker="o", capsize=3, label=task)
    ax.set(xlabel="manifold dimension i", ylabel=r"$L_{proj}^i$", title="projection-loss priors")
    ax.grid(alpha=0.3)
    if priors:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def gromp_trace(c: dict, arm: str) -> dict | None:
    return (c.get("arms", {}).get(arm) or {}).get("trace")


def plot_actions(cells: list[dict], path: Path, arm: str = "gromp") -> None:
    trace, where = None, None
    for c in sorted(cells, key=lambda c: (c["cell"]["task"], -c["cell"]["count"])):
        if gromp_trace(c, arm):
            trace, where = gromp_trace(c, arm), c["cell"]
            break
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2))
    if trace is not None and trace.get("raw_action"):
        raw = np.asarray(trace["raw_action"])
        proj = np.asarray(trace["projected_action"])
        t = np.arange(len(raw))
        for k, (ax, name) in enumerate(zip(axes, "xyz")):
            ax.plot(t, 1e3 * raw[:, k], color="tab:orange", label="diffused")
            ax.plot(t, 1e3 * proj[:, k], color="tab:blue", label="projected")
            if trace.get("object_position"):
                obj = 1e3 * np.asarray(trace["object_position"])[:, k]
                ax.plot(t, obj, "k:", lw=1, label="object (observed)")
            ax.set(xlabel="step", ylabel=f"tool {name} [mm]")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.suptitle(f"{where['task']}, {where['count']} demos, {arm}, dim {trace.get('dim')}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_off_manifold(cells: list[dict], path: Path) -> None:
    tasks = sorted({c["cell"]["task"] for c in cells})
    arms = list(dict.fromkeys(a for c in cells for a in c.get("arms", {})))
    fig, axes = plt.subplots(1, len(tasks), figsize=(4 * len(tasks), 3.2), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for k, arm in enumerate(arms):
            label, color = arm_style(arm, k)
            curves = []
            for c in cells:
                tr = gromp_trace(c, arm)
                if c["cell"]["task"] != task or not tr or not tr.get("residual_by_dim"):
                    continue
                gromp = gromp_trace(c, "gromp")
                d = tr.get("dim")
                if d is None:
                    d = gromp.get("dim") if gromp else c["arms"][arm].get("best_dim", 0)
                curves.append(np.asarray(tr["residual_by_dim"])[:, int(d)])
            if not curves:
                continue
            length = max(len(x) for x in curves)
            # episodes end at different times: hold each curve's last value
            padded = np.stack([np.pad(x, (0, length - len(x)), mode="edge") for x in curves])
            mean, std = padded.mean(0), padded.std(0)
            x = np.arange(length)
            ax.plot(x, mean, color=color, label=label)
            ax.fill_between(x, np.maximum(mean - std, 0), mean + std, color=color, alpha=0.15)
        ax.set(title=task, xlabel="step", ylabel="off-manifold residual")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

"""The tables and the figure of :mod:`benchmarks.bandit_protocol` (rendering only)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from . import stats
from .provenance import describe


def _options(meta: dict[str, Any]) -> str:
    opts = meta.get("fit_options") or {}
    return "".join(f", {k} {v}" for k, v in sorted(opts.items()))


def markdown(summary: dict[str, Any], meta: dict[str, Any]) -> str:
    """The protocol's tables (Markdown)."""

    def rate(p: dict[str, Any]) -> str:
        return f"{p['successes']}/{p['trials']} [{p['low']:.2f}, {p['high']:.2f}]"

    lines = [
        f"Bandit protocol: task {meta['task']}, setting {meta['setting']}, method "
        f"{meta['method']}{_options(meta)}, bandit rule {meta['rule']}, {meta['trials']} trials x "
        f"{meta['runs']} runs, {meta['demos']} demos, realism {meta.get('realism', 'ideal')}.",
        describe(meta["provenance"]) if "provenance" in meta else "",
        "",
        "| arm | successes [95 % Wilson] |",
        "|---|---|",
    ]
    for arm, p in summary["rates"].items():
        name = "DP alone" if arm == "None" else f"fixed dim {arm}"
        lines.append(f"| {name} | {rate(p)} |")
    b = summary
    lines += [
        "",
        f"Best fixed dim: {b['best_fixed_dim']} ({b['best_fixed_rate']:.2f}).",
        "",
        "| run | bandit success over the horizon | over the last "
        f"{b['tail_trials']} | final greedy dim (its fixed rate) | gap to the best fixed dim |",
        "|---|---|---|---|---|",
    ]
    for r in range(len(b["bandit_success"])):
        lines.append(
            f"| {r} | {b['bandit_success'][r]:.2f} | {b['bandit_tail_success'][r]:.2f} | "
            f"{b['bandit_greedy'][r]} ({b['bandit_greedy_rate'][r]:.2f}) | "
            f"{b['greedy_gap'][r]:+.2f} |"
        )
    worst = max(b["greedy_gap"])
    lines += ["", f"Worst gap of the final greedy dim: {worst:+.2f} (goal <= 0.10)."]
    return "\n".join(lines) + "\n"


def versus_dp_markdown(rows: list[tuple[str, int, stats.PairedComparison]], horizon) -> str:
    """:func:`versus_dp` as a Markdown table."""
    span = "every trial" if horizon is None else f"the first {horizon} trials of each run"
    lines = [
        f"Bandit run minus the DP alone on the same seeds ({span}): successes, paired "
        "difference [95 % Newcombe], exact McNemar p (bandit-only : DP-only)",
        "",
        "| task | run | bandit | DP alone | difference |",
        "|---|---|---|---|---|",
    ]
    for task, r, c in rows:
        n = c.pairs
        diff = c.difference
        name = f"**{task}**" if task == "all" else task
        lines.append(
            f"| {name} | {r} | {c.both + c.only_a}/{n} | {c.both + c.only_b}/{n} | "
            f"{diff:+.2f} [{c.low:+.2f}, {c.high:+.2f}], p = {c.p_value:.2g} "
            f"({c.only_a}:{c.only_b}) |"
        )
    return "\n".join(lines) + "\n"


def plot(runs: list[dict[str, Any]], summary: dict[str, Any], path: Path) -> None:
    """``Q(i)`` over the trials (mean and range over runs) and cumulative success."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    V = np.array([r["values"] for r in runs])  # (runs, n + 1, 7)
    fig, (ax_q, ax_s) = plt.subplots(1, 2, figsize=(10, 3.6))
    x = np.arange(V.shape[1])
    for i in range(V.shape[2]):
        line = ax_q.plot(x, V[:, :, i].mean(0), label=f"Q({i})")[0]
        ax_q.fill_between(
            x, V[:, :, i].min(0), V[:, :, i].max(0), alpha=0.15, color=line.get_color()
        )
    ax_q.set(xlabel="trial", ylabel="Q(i)", title="bandit values (mean, range over runs)")
    ax_q.legend(fontsize=7, ncol=2)
    S = np.array([np.cumsum(r["successes"]) / np.arange(1, len(r["successes"]) + 1) for r in runs])
    ax_s.plot(np.arange(1, S.shape[1] + 1), S.mean(0), color="k", label="bandit (mean)")
    for arm, p in summary["rates"].items():
        name = "DP alone" if arm == "None" else f"dim {arm}"
        ax_s.axhline(p["rate"], lw=0.8, ls="--" if arm == "None" else ":", label=name)
    ax_s.set(xlabel="trial", ylabel="success so far", ylim=(0, 1), title="success over horizon")
    ax_s.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

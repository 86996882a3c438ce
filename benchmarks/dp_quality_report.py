"""The DP quality benchmark's text output: the figures of one run and the README table.

:func:`format_result` writes the lines the command prints for one run; :func:`markdown_table`
(columns in :data:`TABLE_COLUMNS`) lays several ``--json`` results side by side, as
``--table`` prints them.

Part of :mod:`benchmarks.dp_quality` (which re-exports every name).
"""

from __future__ import annotations

from typing import Any

from .stats import paired_comparison


def format_result(r: dict[str, Any]) -> str:
    label = {"none": "none", "ihp": "tactile IHP", "oracle": "ORACLE T_to (upper bound)"}
    lines = [
        f"{r['task']}: {r.get('profile', 'quick')} DP, {r['demos']} demos, "
        f"in-hand input {label[r['inhand']]}, "
        f"T_o={r['n_obs_steps']}, encoder {r['encoder']}, tactile {r['tactile']}, "
        f"{r.get('action_frame', 'tool')}-frame poses, {r.get('sample_noise', 'fixed')} noise"
        f", blend {r.get('blend_steps', 0)}",
    ]
    if "offline_mm" in r:
        lines += [
            f"  offline held-out chunk error ({r['heldout']} demos, {r['offline_pairs']} chunks): "
            f"{r['offline_mm']:.2f} mm, {r['offline_deg']:.2f} deg "
            f"(last pose {r['offline_final_mm']:.2f} mm)",
            f"  repeat-current-pose baseline: {r['repeat_mm']:.2f} mm, {r['repeat_deg']:.2f} deg",
        ]
        if "spread_mm" in r:
            lines.append(
                f"  sample spread: {r['spread_mm']:.2f} mm ({r['spread_xy_mm']:.2f} mm in x-y)"
            )
        if "ihp_mae_y_mm" in r:
            lines.append(
                f"  estimator on held-out demo frames: MAE y {r['ihp_mae_y_mm']:.2f} mm, "
                f"z {r['ihp_mae_z_mm']:.2f} mm, theta {r['ihp_mae_theta_deg']:.2f} deg"
            )
    lines += [
        f"  jitter of executed commands: RMS {r['jitter_mm']:.2f} mm, p95 "
        f"{r['jitter_p95_mm']:.2f} mm, max {r['jitter_max_mm']:.2f} mm (expert "
        f"{r.get('expert_jitter_mm', float('nan')):.2f} mm); mean step {r['step_mm']:.2f} mm",
        f"  closed-loop success: {r['successes']}/{r['trials']} = {r['success']:.2f} "
        f"[95% Wilson {r['wilson_low']:.2f}, {r['wilson_high']:.2f}] on seeds "
        f"{r['seeds'][0]}-{r['seeds'][-1]} ({r['object_lost']} lost, judge version "
        f"{r['judge_version']})",
    ]
    if r.get("train_reused"):
        lines.append(
            f"  training: reused from its checkpoint ({r['train_steps']} steps, deployed step "
            f"{r['selected_step']}, {r['select']}); its time is that of the run that trained it"
        )
    elif r.get("train_seconds") is not None:
        lines.append(
            f"  training: {r['train_seconds']:.0f} s wall, {r['train_cpu_seconds']:.0f} s CPU, "
            f"{r['train_steps']} steps on {r['train_threads']} thread(s), deployed step "
            f"{r['selected_step']} ({r['select']}); load average {r['load_average'][0]:.1f} -> "
            f"{r['load_average'][1]:.1f} on {r['cpus']} CPUs"
        )
    return "\n".join(lines)


def _training(r: dict[str, Any]) -> str:
    steps, batch = r.get("train_steps"), r.get("train_batch_size")
    if steps is None:
        return "-"
    text = f"{steps} x {batch}" if batch is not None else str(steps)
    return text + (f", seed {r['train_seed']}" if r.get("train_seed") is not None else "")


#: Columns of :func:`markdown_table`: header, formatter.
TABLE_COLUMNS = (
    ("task", lambda r: r["task"]),
    (
        "in-hand input",
        lambda r: "oracle T_to (upper bound)" if r["inhand"] == "oracle" else r["inhand"],
    ),
    ("frame", lambda r: r.get("action_frame", "tool")),
    (
        "noise / blend",
        lambda r: f"{r.get('sample_noise', 'fixed')} / {r.get('blend_steps', 0)}",
    ),
    ("held-out chunk error mm / deg", lambda r: f"{r['offline_mm']:.2f} / {r['offline_deg']:.2f}"),
    ("repeat-pose baseline mm / deg", lambda r: f"{r['repeat_mm']:.2f} / {r['repeat_deg']:.2f}"),
    ("sample spread mm", lambda r: f"{r['spread_mm']:.2f}"),
    ("jitter RMS / p95 mm", lambda r: f"{r['jitter_mm']:.2f} / {r['jitter_p95_mm']:.2f}"),
    (
        "success [95% Wilson]",
        lambda r: f"{r['successes']}/{r['trials']} [{r['wilson_low']:.2f}, {r['wilson_high']:.2f}]",
    ),
    ("training steps x batch", _training),
    (
        "train s (CPU)",
        lambda r: (
            "reused"
            if r.get("train_reused")
            else "-"
            if r.get("train_cpu_seconds") is None
            else f"{r['train_cpu_seconds']:.0f}"
        ),
    ),
)


def paired_with(r: dict[str, Any], first: dict[str, Any]) -> str:
    """``r``'s success minus ``first``'s on the same seeds: Newcombe's interval, the exact
    McNemar p and the discordant pairs (``r``-only : ``first``-only); ``other seeds`` when
    the two were not run on the same seeds."""
    if r is first:
        return "(reference)"
    if "per_seed_success" not in r or "per_seed_success" not in first:
        return "-"
    if list(r.get("seeds", [])) != list(first.get("seeds", [])) or not r.get("seeds"):
        return "other seeds"
    c = paired_comparison(r["per_seed_success"], first["per_seed_success"])
    return (
        f"{c.difference:+.2f} [{c.low:+.2f}, {c.high:+.2f}], "
        f"p = {c.p_value:.2g} ({c.only_a}:{c.only_b})"
    )


def markdown_table(results: list[dict[str, Any]]) -> str:
    """The README table of several ``--json`` results; with more than one, the last column
    compares each row's closed-loop success with the first row's on the same seeds
    (:func:`paired_with`)."""
    columns = list(TABLE_COLUMNS)
    if len(results) > 1:
        columns.append(("vs first row (paired)", lambda r: paired_with(r, results[0])))
    head = [name for name, _ in columns]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        rows.append("| " + " | ".join(str(f(r)) for _, f in columns) + " |")
    return "\n".join(rows)

"""Optical-flow presets of the tactile sensor: accuracy against the gel's displacement, and cost.

The flow mode measures the shear as a real GelSlim does, by dense optical flow between the gel's
undeformed frame and the current one (:mod:`gromp_envs.tactile.flow`). Which DIS preset and
frame binning give the cheapest flow that still reads the gel's displacement? For each candidate
``(preset, binning)`` this benchmark drives the scripted experts (clean and kinesthetic) through
``--episodes`` episodes each, and at every step where a gel is loaded renders that gel's grey
frame at the candidate's binning from the simulator's analytic displacement and pressure
(:attr:`TactileSensor.displacement`, :attr:`TactileSensor.pressure`), measures the flow, and
compares the pooled ``13 x 18`` shear with the displacement on the loaded cells (RMS error, mm).
It prints, per candidate, the mean and 95th percentile of that error over the frames, the same
mean over the frames of a press (mean displacement on the loaded cells above
:data:`STRONG_MM`), the mean displacement it is read against, and the process CPU time of the
flow per frame (both gels: twice that).

Usage::

    python -m benchmarks.flow_presets [--task peg] [--episodes 3]

The registered sensor uses ``gelslim`` on 2 x 2-binned frames (the first row).
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import cv2
import numpy as np

from gromp_envs.cli_args import positive_int

from .provenance import reports_provenance
from .runner import predict_actor, run_episode

#: Candidates: (DIS preset, binning of the 104 x 144 gel frame); the first is the registered one.
CANDIDATES: tuple[tuple[str, int], ...] = (
    ("gelslim", 2),
    ("gelslim", 4),
    ("ultrafast", 2),
    ("fast", 2),
    ("gelslim", 1),
    ("lk", 2),
    ("lk", 1),
)
#: Frames whose mean displacement on the loaded cells exceeds this (mm) count as a press.
STRONG_MM = 0.05


def measure(task: str, episodes: int, seed: int = 100) -> list[dict[str, Any]]:
    """Flow error and cost per candidate over the experts' rollouts (see the module docstring)."""
    import gymnasium as gym

    import gromp_envs  # noqa: F401
    from gromp_envs.data import get_task
    from gromp_envs.experts import make_expert
    from gromp_envs.tactile.flow import ShearFlow
    from gromp_envs.tactile.gel import GRID_COLS, GRID_ROWS
    from gromp_envs.tactile.render import GelRenderer

    renderers = [GelRenderer(seed=k) for k in range(2)]  # the sensor's textures (seed 0, 1)
    rest = (np.zeros((GRID_ROWS, GRID_COLS, 2)), np.zeros((GRID_ROWS, GRID_COLS)))
    flows = {
        c: [ShearFlow(r.render_gray(*rest, c[1]), c[0], binning=c[1]) for r in renderers]
        for c in CANDIDATES
    }
    for pair in flows.values():  # compile and warm up before anything is timed
        for f in pair:
            f.shear(f.reference)
    errors: dict[tuple[str, int], list[float]] = {c: [] for c in CANDIDATES}
    seconds = dict.fromkeys(CANDIDATES, 0.0)
    signal: list[float] = []
    env = gym.make(get_task(task).env_id, tactile="direct")
    sensor = env.unwrapped.tactile

    def on_step(*_: Any) -> None:
        disp = sensor.displacement.reshape(2, 2, GRID_ROWS, GRID_COLS)  # finger, (u, v), r, c
        pressure = sensor.pressure
        for k in range(2):
            loaded = pressure[k] > 0
            if not loaded.any():
                continue
            field = np.ascontiguousarray(disp[k].transpose(1, 2, 0))  # (r, c, uv)
            truth = field[loaded]
            signal.append(float(np.abs(truth).mean()))
            for c in CANDIDATES:
                gray = renderers[k].render_gray(field, pressure[k], c[1])
                t0 = time.process_time()
                shear = flows[c][k].shear(gray)
                seconds[c] += time.process_time() - t0
                errors[c].append(float(np.sqrt(np.mean((shear[loaded] - truth) ** 2))))

    try:
        for style in ("clean", "kinesthetic"):
            for ep in range(episodes):
                expert = make_expert(env, style=style)
                act = predict_actor(expert)
                run_episode(
                    env,
                    act,
                    seed + ep,
                    prepare=lambda e=expert, s=seed + ep: e.reset(seed=s),
                    on_step=on_step,
                )
    finally:
        env.close()
    rows = []
    press = np.asarray(signal) > STRONG_MM
    for c in CANDIDATES:
        e = np.asarray(errors[c])
        rows.append(
            {
                "preset": c[0],
                "binning": c[1],
                "frames": int(e.size),
                "rms_mm": float(e.mean()) if e.size else float("nan"),
                "p95_mm": float(np.percentile(e, 95)) if e.size else float("nan"),
                "press_frames": int(press.sum()),
                "press_rms_mm": float(e[press].mean()) if press.any() else float("nan"),
                "signal_mm": float(np.mean(signal)) if signal else float("nan"),
                "ms_per_frame": 1e3 * seconds[c] / max(e.size, 1),
            }
        )
    return rows


def table(task: str, rows: list[dict[str, Any]]) -> str:
    """Markdown table of :func:`measure`'s rows."""
    lines = [
        f"**{task}** (mean |displacement| on the loaded cells: {rows[0]['signal_mm']:.3f} mm, "
        f"{rows[0]['frames']} loaded gel frames, {rows[0]['press_frames']} of them presses above "
        f"{STRONG_MM} mm)",
        "",
        "| preset | binning | flow RMS error mm, mean | p95 | mean on presses | ms per frame | "
        "both gels ms |",
        "|---|---|---|---|---|---|---|",
    ]
    for i, r in enumerate(rows):
        name = r["preset"] + (" (registered)" if i == 0 else "")
        lines.append(
            f"| {name} | {r['binning']} | {r['rms_mm']:.4f} | {r['p95_mm']:.4f} | "
            f"{r['press_rms_mm']:.4f} | {r['ms_per_frame']:.3f} | {2 * r['ms_per_frame']:.3f} |"
        )
    return "\n".join(lines)


@reports_provenance
def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    from gromp_envs.tasks.registry import task_names

    p = argparse.ArgumentParser(prog="python -m benchmarks.flow_presets", description=__doc__)
    p.add_argument("--task", default="peg", choices=task_names())
    p.add_argument("--episodes", type=positive_int, default=3, help="episodes per expert style")
    args = p.parse_args(argv)
    cv2.setNumThreads(1)
    rows = measure(args.task, args.episodes)
    print(table(args.task, rows))
    return rows


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.flow_presets"))

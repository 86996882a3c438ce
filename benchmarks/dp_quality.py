"""Quality of the Diffusion Policy baseline: offline action error, jitter, closed-loop success.

Usage::

    python -m benchmarks.dp_quality --task peg --demos 20 --seeds 20 --inhand ihp [--json PATH]
    python -m benchmarks.dp_quality --task peg --inhand none --policy runs/peg/policy

One re-runnable command: it collects what it lacks (expert demonstrations with gel images, and
for ``--inhand ihp`` an in-hand dataset and the tactile in-hand pose estimator trained on it,
all under ``--out``; reused by later runs, collected and trained anew with ``--recollect``, e.g.
after a physics change), trains the quick preset on the first ``--demos`` demonstrations (or
loads ``--policy DIR``) and prints:

- **offline held-out chunk error**: on ``--heldout`` further demonstrations that training never
  saw, one chunk sampled (fixed noise) at every decision point ``t = 0, 4, 8, ...`` against the
  demonstration's action chunk ``action[t : t + 8]``: mean position error (mm) and rotation
  error (deg) over the 8 poses; the same for the trivial baseline "repeat the current pose"
  (the chunk is the measured tool pose, 8 times);
- **sample spread**: RMS distance of ``--spread-samples`` chunks sampled for the same
  observation from their mean (mm, all axes and x-y);
- **jitter of executed commands** in the rollouts: the midpoint deviation
  ``|| a_t - (a_{t-1} + a_{t+1}) / 2 ||`` of consecutive commanded positions (RMS, 95th
  percentile and maximum, mm; zero for any constant-velocity motion), next to the same figure
  for the expert's commands in the held-out demonstrations;
- **closed-loop success** on ``--seeds`` env seeds (``--seed-base`` onwards), each run to the
  end of the episode (success, object lost, or ``--max-steps``) and judged only by
  ``env.unwrapped.check_success()`` afterwards, with its 95% Wilson interval;
- **training time**: wall time and process CPU time of ``train_policy`` and the machine's load
  average (other processes share the CPU on a busy machine; the CPU time is the robust figure).

``--inhand`` selects the in-hand pose input of the policy: ``none`` (the paper's baseline),
``ihp`` (the tactile estimator, run causally on the demonstrations' gel images for training
and on the live gel images in the rollouts) or ``oracle`` (the simulator's ground truth
``T_to``; an upper bound, labelled as such). The three arms use the same demonstrations and
the same seeds. ``--json PATH`` writes every figure (keys ``success``, ``wilson_low``,
``wilson_high``, ``jitter_mm``, ``train_seconds``, ``offline_mm``, ...);
``python -m benchmarks.dp_quality --table A.json B.json ...`` prints them as the Markdown table
of ``benchmarks/README.md``.

Size: one benchmark script: its measurement, CLI and report stay together so the figures it
prints come from one file.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from gromp_envs.layout import TACTILE_MODES
from gromp_envs.tasks.registry import task_names

from .provenance import reports_provenance
from .stats import rate_interval

#: Task short names (from the task registry).
TASKS = task_names()


def _rung(realism: str) -> str:
    """The name suffix of a realism rung's data (none at ``"ideal"``, as before the ladder)."""
    return "" if realism == "ideal" else f"-{realism}"


def dataset_id(task: str, tactile: str, realism: str = "ideal") -> str:
    """Id of the benchmark's demonstration pool (with gel images, one per tactile mode and
    realism rung)."""
    from gromp_envs.data import get_task

    return f"gromp/{get_task(task).slug}/expert-{tactile}{_rung(realism)}-rgb-v0"


def load_pool(
    task: str,
    size: int,
    seed: int,
    tactile: str,
    data_dir: Path,
    recollect: bool = False,
    realism: str = "ideal",
) -> list[dict]:
    """``size`` expert demonstrations with gel images (collected on first use, or anew with
    ``recollect``)."""
    from gromp_envs import data

    ds = dataset_id(task, tactile, realism)
    expect = data.DatasetIdentity(realism=realism)
    try:
        episodes = data.load_episodes(
            ds, data_dir=data_dir, include_tactile_rgb=True, expect=expect
        )
    except FileNotFoundError:
        episodes = None
    if episodes is None or len(episodes) < size or recollect:
        summary = data.collect_demos(
            task,
            size,
            seed,
            data_dir=data_dir,
            dataset_id=ds,
            tactile_rgb=True,
            resume=episodes is None,
            overwrite=episodes is not None,
            env_kwargs={"tactile": tactile, "realism": realism},
            progress=False,
        )
        print(summary.format())
        episodes = data.load_episodes(
            ds, data_dir=data_dir, include_tactile_rgb=True, expect=expect
        )
    return episodes[:size]


def load_or_train_estimator(
    task: str,
    ihp_dir: Path,
    sessions: int,
    seed: int,
    data_dir: Path,
    retrain: bool = False,
    epochs: int | None = None,
    realism: str = "ideal",
):
    """The tactile in-hand pose estimator in ``ihp_dir``; trained there first if missing (or
    on a freshly collected in-hand dataset with ``retrain``)."""
    from gromp_policies.inhand import InHandPoseEstimator

    if (ihp_dir / "config.json").is_file() and not retrain:
        return InHandPoseEstimator.load(ihp_dir)
    from gromp_envs.data import collect_inhand
    from gromp_policies.inhand import IHPConfig, load_inhand_dataset, train_ihp

    path = data_dir / f"inhand-{task}-{sessions}{_rung(realism)}.npz"
    if not path.exists() or retrain:
        summary = collect_inhand(
            task,
            sessions,
            seed,
            path=path,
            overwrite=True,
            progress=False,
            env_kwargs={"realism": realism},
        )
        print(summary.format())
    t0 = time.perf_counter()
    cfg = IHPConfig(seed=seed) if epochs is None else IHPConfig(seed=seed, epochs=epochs)
    result = train_ihp(load_inhand_dataset(path), cfg, ihp_dir, progress=False)
    m = result.metrics
    print(
        f"in-hand estimator trained in {time.perf_counter() - t0:.0f} s on {path.name}: held-out "
        f"MAE y {m.get('mae_y_mm', float('nan')):.2f} mm, z {m.get('mae_z_mm', float('nan')):.2f}"
        f" mm, theta {m.get('mae_theta_deg', float('nan')):.2f} deg -> {ihp_dir}"
    )
    return result.estimator


# ---------------------------------------------------------------------------- offline
def offline_figures(
    policy, episodes: list[dict], estimator: Any, seed: int, spread_samples: int
) -> dict[str, float]:
    """Held-out chunk error of the policy and of "repeat the current pose", sample spread,
    the expert's jitter and the estimator's error on the held-out frames."""
    import torch

    from gromp_policies.diffusion import (
        chunk_errors,
        command_jitter,
        sample_spread,
        with_inhand_inputs,
    )
    from gromp_policies.diffusion.dataset import action_chunk, observation_indices

    pc = policy.config
    eps = with_inhand_inputs(episodes, pc.inhand_input, estimator)
    keys = ["shear", "proprio"] + (["inhand"] if pc.inhand_dim else [])
    windows: dict[str, list] = {k: [] for k in keys}
    targets, repeat = [], []
    for ep in eps:
        T = len(ep["action"])
        for t in range(0, T, pc.n_action_steps):
            w = observation_indices(t, pc.n_obs_steps)
            for k in keys:
                windows[k].append(np.asarray(ep[k], dtype=np.float32)[w])
            targets.append(action_chunk(np.asarray(ep["action"]), t, pc.horizon))
            repeat.append(np.repeat(np.asarray(ep["proprio"])[t][None], pc.horizon, axis=0))
    obs = {k: torch.from_numpy(np.stack(v)) for k, v in windows.items()}
    target = np.stack(targets)
    gen = torch.Generator().manual_seed(seed)
    samples = [policy.predict_action(obs, gen)["action_pred"].numpy()]
    for _ in range(spread_samples - 1):
        samples.append(policy.predict_action(obs, gen)["action_pred"].numpy())
    pos, rot = chunk_errors(samples[0], target)
    rpos, rrot = chunk_errors(np.stack(repeat), target)
    out = {
        "offline_pairs": int(len(target)),
        "offline_mm": float(pos.mean()),
        "offline_deg": float(rot.mean()),
        "offline_final_mm": float(
            np.linalg.norm(samples[0][:, -1, :3] - target[:, -1, :3], axis=-1).mean() * 1e3
        ),
        "repeat_mm": float(rpos.mean()),
        "repeat_deg": float(rrot.mean()),
    }
    if spread_samples >= 2:
        out["spread_mm"], out["spread_xy_mm"] = sample_spread(np.stack(samples))
    jit = np.concatenate([command_jitter(np.asarray(ep["action"])[:, :3]) for ep in episodes])
    out["expert_jitter_mm"] = float(np.sqrt(np.mean(jit**2))) if jit.size else 0.0
    if pc.inhand_input == "ihp":
        est = np.concatenate([ep["inhand"] for ep in eps])
        gt = np.concatenate([ep["inhand_se2"] for ep in eps])
        err = np.abs(est - gt).mean(axis=0)
        out["ihp_mae_y_mm"] = float(err[0] * 1e3)
        out["ihp_mae_z_mm"] = float(err[1] * 1e3)
        out["ihp_mae_theta_deg"] = float(np.degrees(err[2]))
    return out


# ---------------------------------------------------------------------------- closed loop
def rollout(
    policy, env, seed: int, max_steps: int, deterministic: bool | None = None
) -> dict[str, Any]:
    """One closed-loop trial, judged by ``env.unwrapped.check_success()`` at its end.

    ``deterministic`` is passed to ``policy.predict`` (``None``: the policy's
    ``config.noise.sample_noise``; fresh noise is seeded by the trial seed)."""
    from .runner import run_episode

    commands: list[np.ndarray] = []

    def prepare() -> None:
        policy.reset()
        policy.seed(seed)

    def act(obs: Any, info: dict, first: bool) -> Any:
        action, _ = policy.predict(obs, info=info, deterministic=deterministic)
        commands.append(np.asarray(action, dtype=np.float64)[:3].copy())
        return action

    ep = run_episode(env, act, seed, prepare=prepare, max_steps=max_steps)
    success, steps, lost = ep.success, ep.steps, ep.object_lost
    return {
        "seed": seed,
        "success": success,
        "steps": steps,
        "object_lost": lost,
        "commands": np.asarray(commands).reshape(-1, 3),
    }


def closed_loop(policy, args: argparse.Namespace) -> dict[str, Any]:
    import gymnasium as gym

    import gromp_envs  # noqa: F401
    from gromp_envs.data import get_task
    from gromp_policies.diffusion import command_jitter, step_lengths

    env = gym.make(
        get_task(args.task).env_id,
        tactile=args.tactile,
        obs_tactile_rgb=args.inhand == "ihp",
        max_episode_steps=args.max_steps,
        realism=args.realism,
    )
    policy.check_env(env)
    trials = []
    try:
        for i in range(args.seeds):
            r = rollout(policy, env, args.seed_base + i, args.max_steps)
            trials.append(r)
            if args.verbose:
                print(f"  seed {r['seed']}: success {r['success']}, {r['steps']} steps")
    finally:
        env.close()
    jit = np.concatenate([command_jitter(t["commands"]) for t in trials])
    steps = np.concatenate([step_lengths(t["commands"]) for t in trials])
    wins = sum(t["success"] for t in trials)
    lo, hi = rate_interval(wins, len(trials))
    from gromp_envs.core import base

    return {
        "trials": len(trials),
        "successes": int(wins),
        "success": wins / len(trials),
        "wilson_low": lo,
        "wilson_high": hi,
        "seeds": [t["seed"] for t in trials],
        "per_seed_success": [bool(t["success"]) for t in trials],
        "object_lost": int(sum(t["object_lost"] for t in trials)),
        "mean_steps": float(np.mean([t["steps"] for t in trials])),
        "jitter_mm": float(np.sqrt(np.mean(jit**2))) if jit.size else 0.0,
        "jitter_p95_mm": float(np.percentile(jit, 95)) if jit.size else 0.0,
        "jitter_max_mm": float(jit.max()) if jit.size else 0.0,
        "step_mm": float(steps.mean()) if steps.size else 0.0,
        "judge_version": getattr(base, "JUDGE_VERSION", None),
        "sample_noise": policy.config.noise.sample_noise,
        "noise_correlation": policy.config.noise.noise_correlation,
        "blend_steps": policy.config.blend_steps,
    }


# ---------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    from gromp_envs.core.realism import RUNGS
    from gromp_policies.diffusion.config import (
        ACTION_FRAMES,
        ENCODER_KINDS,
        INHAND_INPUTS,
        SAMPLE_NOISE_MODES,
        SELECT_RULES,
    )
    from gromp_policies.diffusion.config import PROFILES as DP_PROFILES

    p = argparse.ArgumentParser(
        prog="python -m benchmarks.dp_quality", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--task", default="peg", choices=TASKS)
    p.add_argument("--demos", type=int, default=20, help="training demonstrations")
    p.add_argument("--heldout", type=int, default=10, help="held-out demonstrations (offline)")
    p.add_argument("--seeds", type=int, default=20, help="closed-loop trials (env seeds)")
    p.add_argument("--seed-base", type=int, default=500, help="first env seed of the trials")
    p.add_argument("--inhand", choices=INHAND_INPUTS, default="ihp")
    p.add_argument("--policy", default=None, help="evaluate this saved policy (no training)")
    p.add_argument("--ihp-dir", default=None, help="in-hand estimator (default OUT/ihp-TASK)")
    p.add_argument("--ihp-sessions", type=int, default=100, help="in-hand sessions to train on")
    p.add_argument("--ihp-epochs", type=int, default=None, help="estimator epochs (its default)")
    p.add_argument("--tactile", choices=TACTILE_MODES, default="direct")
    p.add_argument("--realism", choices=tuple(RUNGS), default="ideal", help="realism rung")
    p.add_argument("--profile", default="quick", choices=tuple(DP_PROFILES))
    p.add_argument("--steps", type=int, default=None, help="override the preset's steps")
    p.add_argument("--n-obs-steps", type=int, default=None)
    p.add_argument("--encoder", choices=ENCODER_KINDS, default=None)
    p.add_argument(
        "--action-frame",
        choices=ACTION_FRAMES,
        default=None,
        help="poses the policy sees and predicts: tool (paper) or object (needs --inhand)",
    )
    p.add_argument("--select", choices=SELECT_RULES, default=None)
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help="change any config field, e.g. --set data.normalize_rotations=true (JSON values)",
    )
    p.add_argument("--train-seed", type=int, default=0)
    p.add_argument("--collect-seed", type=int, default=0, help="seed of the demonstration pool")
    p.add_argument(
        "--threads", type=int, default=1, help="torch threads for training (1 on a shared machine)"
    )
    p.add_argument("--max-steps", type=int, default=256, help="env steps per trial")
    p.add_argument("--spread-samples", type=int, default=8)
    p.add_argument(
        "--sample-noise",
        choices=SAMPLE_NOISE_MODES,
        default=None,
        help="initial noise of the rollouts' chunks (default: the policy's config)",
    )
    p.add_argument(
        "--noise-correlation",
        type=float,
        default=None,
        help="rho of --sample-noise correlated (default: the policy's config)",
    )
    p.add_argument(
        "--blend-steps",
        type=int,
        default=None,
        help="blend this many executed poses of a new chunk with the last one's (default: config)",
    )
    p.add_argument("--out", default="outputs/dp_quality", help="data, estimator and policies")
    p.add_argument(
        "--recollect",
        action="store_true",
        help="collect the demonstrations (and retrain the default estimator) anew, e.g. after "
        "the physics changed; otherwise what OUT holds is reused",
    )
    p.add_argument("--json", default=None, help="write the figures to this JSON file")
    p.add_argument("--name", default=None, help="run folder under OUT/runs (default from args)")
    p.add_argument("--verbose", action="store_true", help="print every trial")
    return p


def _config(args: argparse.Namespace):
    from gromp_policies.diffusion import DiffusionConfig

    cfg = DiffusionConfig.preset(
        args.profile,
        n_obs_steps=args.n_obs_steps,
        inhand_input=args.inhand,
        encoder=args.encoder,
        action_frame=args.action_frame,
        seed=args.train_seed,
        num_steps=args.steps,
        num_threads=args.threads,
        select=args.select,
        progress=False,
    )
    if args.set:
        from gromp_envs.configuration import parse_assignment

        cfg = cfg.updated(dict(parse_assignment(a) for a in args.set))
    import torch

    if cfg.train.device.startswith("cuda") and not torch.cuda.is_available():
        cfg = cfg.with_train(device="cpu")
    return cfg


def execution_config(
    config, sample_noise: str | None, blend_steps: int | None, rho: float | None = None
):
    """``config`` (a ``PolicyConfig``) with the rollout's sampling noise, its correlation
    ``rho`` and chunk blending changed where given (none of them changes the network)."""
    import dataclasses

    noise = {"sample_noise": sample_noise, "noise_correlation": rho}
    noise = {k: v for k, v in noise.items() if v is not None}
    if noise:
        config = dataclasses.replace(config, noise=dataclasses.replace(config.noise, **noise))
    if blend_steps is not None:
        config = dataclasses.replace(config, blend_steps=blend_steps)
    return config


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Everything the CLI prints, as a dict."""
    import torch

    from gromp_policies.diffusion import DiffusionPolicy, identity_from_dataset, train_policy

    out = Path(args.out)
    data_dir = out / "data"
    data_dir.mkdir(parents=True, exist_ok=True)
    pool = load_pool(
        args.task,
        args.demos + args.heldout,
        args.collect_seed,
        args.tactile,
        data_dir,
        recollect=args.recollect,
        realism=args.realism,
    )
    train_eps, heldout = pool[: args.demos], pool[args.demos :]
    estimator = None
    if args.inhand == "ihp":
        ihp_dir = (
            Path(args.ihp_dir) if args.ihp_dir else out / f"ihp-{args.task}{_rung(args.realism)}"
        )
        estimator = load_or_train_estimator(
            args.task,
            ihp_dir,
            args.ihp_sessions,
            args.collect_seed,
            data_dir,
            retrain=args.recollect and not args.ihp_dir,
            epochs=args.ihp_epochs,
            realism=args.realism,
        )
    result: dict[str, Any] = {
        "task": args.task,
        "inhand": args.inhand,
        "oracle": args.inhand == "oracle",
        "demos": args.demos,
        "heldout": len(heldout),
        "tactile": args.tactile,
        "realism": args.realism,
        "dataset_id": dataset_id(args.task, args.tactile, args.realism),
    }
    load_before = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    if args.policy:
        policy = DiffusionPolicy.load(args.policy, inhand=estimator)
        result.update(policy_dir=args.policy, train_seconds=None, train_cpu_seconds=None)
    else:
        cfg = _config(args)
        identity = identity_from_dataset(result["dataset_id"], data_dir=data_dir)
        frame = "" if cfg.policy.action_frame == "tool" else f"-{cfg.policy.action_frame}"
        name = args.name or f"{args.task}-{args.inhand}{frame}-n{args.demos}-s{args.train_seed}"
        t0, c0 = time.perf_counter(), time.process_time()
        policy = train_policy(
            train_eps, cfg, out / "runs" / name, inhand=estimator, identity=identity
        )
        result["train_seconds"] = time.perf_counter() - t0
        result["train_cpu_seconds"] = time.process_time() - c0
        result["train_threads"] = args.threads
        result["train_steps"] = cfg.train.num_steps
        result["selected_step"] = policy.selected_step
        result["select"] = cfg.train.select
        result["config_changes"] = list(args.set)
        result["policy_dir"] = str(out / "runs" / name / "policy")
    result["load_average"] = [
        load_before,
        os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan"),
    ]
    policy.config = execution_config(
        policy.config, args.sample_noise, args.blend_steps, args.noise_correlation
    )
    pc = policy.config
    result.update(
        n_obs_steps=pc.n_obs_steps,
        encoder=pc.encoder.kind,
        action_frame=pc.action_frame,
        profile=args.profile,
        cpus=os.cpu_count(),
    )
    torch.set_num_threads(1)
    if heldout:
        result.update(offline_figures(policy, heldout, estimator, 0, args.spread_samples))
    t0 = time.perf_counter()
    result.update(closed_loop(policy, args))
    result["eval_seconds"] = time.perf_counter() - t0
    return result


def format_result(r: dict[str, Any]) -> str:
    label = {"none": "none", "ihp": "tactile IHP", "oracle": "ORACLE T_to (upper bound)"}
    lines = [
        f"{r['task']}: quick DP, {r['demos']} demos, in-hand input {label[r['inhand']]}, "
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
    if r.get("train_seconds") is not None:
        lines.append(
            f"  training: {r['train_seconds']:.0f} s wall, {r['train_cpu_seconds']:.0f} s CPU, "
            f"{r['train_steps']} steps on {r['train_threads']} thread(s), deployed step "
            f"{r['selected_step']} ({r['select']}); load average {r['load_average'][0]:.1f} -> "
            f"{r['load_average'][1]:.1f} on {r['cpus']} CPUs"
        )
    return "\n".join(lines)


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
    (
        "train s (CPU)",
        lambda r: "-" if r.get("train_cpu_seconds") is None else f"{r['train_cpu_seconds']:.0f}",
    ),
)


def markdown_table(results: list[dict[str, Any]]) -> str:
    """The README table of several ``--json`` results."""
    head = [name for name, _ in TABLE_COLUMNS]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        rows.append("| " + " | ".join(str(f(r)) for _, f in TABLE_COLUMNS) + " |")
    return "\n".join(rows)


@reports_provenance
def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--table"]:
        if len(argv) < 2:
            raise SystemExit("--table needs JSON files written by --json")
        print(markdown_table([json.loads(Path(p).read_text()) for p in argv[1:]]))
        return 0
    args = build_parser().parse_args(argv)
    if args.demos < 1 or args.seeds < 1 or args.heldout < 0:
        raise SystemExit("--demos and --seeds must be >= 1, --heldout >= 0")
    result = run(args)
    print(format_result(result))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

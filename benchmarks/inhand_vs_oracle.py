"""GrOMP on tactile in-hand pose estimates vs on the simulator's ``T_to``, paired trials.

Usage::

    python -m benchmarks.inhand_vs_oracle --task peg --trials 40 [--ihp-dir DIR] [--dp-dir DIR]

Both arms run the same Diffusion Policy (quick preset, ``--demos`` expert demonstrations with
flow shear; the one ``python -m benchmarks.inhand_eval`` trains and keeps under ``--data-dir``;
or ``--dp-dir``, with ``--tactile`` the shear mode it was trained on)
through ``GrOMPWrapper`` at one manifold dimension (``--dim``, default the prior's best) of a
manifold fitted on the same demonstrations (``--variant``, default ``"goal"``, which holds the
assembled pose: the paper's variant holds the peg short of seated, and then the comparison
measures that miss more than the estimator, see benchmarks/README.md), on the same seeds and
with the same sampling noise: once with the env's ground-truth in-hand pose
(``inhand="oracle"``) and once with the tactile estimator (``inhand=estimator``;
the env observes raw gel images and the wrapper resets the estimator's temporal filter at every
episode). Success is judged only by ``env.unwrapped.check_success()`` after the episode ends
(the task's contact-phase precondition, then the paper's primitive on a scratch copy).

``--truth-offset Y_MM Z_MM THETA_DEG`` adds a third arm on the same seeds: GrOMP on the true
in-plane in-hand pose shifted by that constant, which measures what a known in-hand error costs
(``0 0 0`` isolates dropping ``T_to``'s out-of-plane parts, which the estimate drops too).

Prints both success rates with 95 % Wilson intervals, the paired difference with the
discordant-pair counts and an exact McNemar test, and the estimator's error on the poses it met
in the closed loop (mean absolute and mean signed). Without ``--ihp-dir`` the estimator of
``benchmarks.inhand_eval`` under ``--data-dir`` is used (built by that command path if
missing).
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

from gromp_envs.tasks.registry import task_index, task_names

from .provenance import reports_provenance
from .runner import predict_actor, run_episode
from .stats import paired_comparison, wilson_interval

#: The goal: GrOMP with the estimate within this of GrOMP with the true pose.
GOAL_GAP = 0.1
#: Base of the trial seeds (disjoint from the estimator's training and test seeds).
TRIAL_SEED_BASE = 31_000_000


def trial_seed(task: str, trial: int) -> int:
    """Env seed of paired trial ``trial`` of ``task``."""
    key = task_index(task)
    state = np.random.SeedSequence(TRIAL_SEED_BASE + key, spawn_key=(trial,)).generate_state(1)
    return int(state[0])


class RecordingEstimator:
    """Wraps an estimator ``(obs, info) -> T_to`` and keeps (estimate, truth) pairs.

    Forwards ``reset()`` (the wrapper resets the filter at every episode) and only records a
    pair when the estimator saw a new frame.
    """

    def __init__(self, estimator: Any) -> None:
        self.estimator = estimator
        self.pairs: list[tuple[np.ndarray, np.ndarray]] = []
        self._last: Any = None

    def reset(self) -> None:
        self._last = None
        self.estimator.reset()

    def __call__(self, obs: Any, info: Any) -> np.ndarray:
        from gromp_policies.lie import matrix_to_inhand_se2

        T_to = np.asarray(self.estimator(obs, info))
        if obs is not self._last:
            self.pairs.append((matrix_to_inhand_se2(T_to), np.asarray(info["inhand_se2"])))
            self._last = obs
        return T_to


class ShiftedTruth:
    """The simulator's in-hand pose, in-plane part only, shifted by a fixed ``(y, z, theta)``.

    The arm of ``--truth-offset``: what a known, constant in-hand error costs GrOMP (a zero
    offset isolates dropping ``T_to``'s out-of-plane parts, which the estimate also drops).
    """

    def __init__(self, offset: np.ndarray) -> None:
        self.offset = np.asarray(offset, dtype=np.float64)

    def reset(self) -> None:
        pass

    def __call__(self, obs: Any, info: Any) -> np.ndarray:
        from gromp_policies.lie import inhand_se2_to_matrix

        return inhand_se2_to_matrix(np.asarray(info["inhand_se2"], np.float64) + self.offset)


def run_trial(task: str, policy: Any, manifold: Any, dim: int, inhand: Any, seed: int, args):
    """One GrOMP + DP trial; success from ``env.unwrapped.check_success()`` only."""
    import gymnasium as gym
    import torch

    import gromp_envs  # noqa: F401
    from gromp_policies.wrapper import GrOMPWrapper

    from .config import TASK_ENV_IDS

    env = gym.make(
        TASK_ENV_IDS[task],
        tactile=args.tactile,
        obs_tactile_rgb=True,
        max_episode_steps=args.max_steps,
    )
    env = GrOMPWrapper(env, manifold, dim=dim, inhand=inhand)
    try:

        def prepare() -> None:
            torch.manual_seed(seed)
            policy.reset()
            policy.seed(seed)  # the same sampling noise in both arms

        ep = run_episode(env, predict_actor(policy), seed, prepare=prepare)
        return ep.success, ep.steps
    finally:
        env.close()


@reports_provenance
def main(argv: list[str] | None = None) -> dict[str, Any]:
    from gromp_policies.inhand.config import MODEL_KINDS

    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.inhand_vs_oracle", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--task", default="peg", choices=task_names())
    parser.add_argument("--trials", type=int, default=40)
    parser.add_argument("--demos", type=int, default=20)
    parser.add_argument("--ihp-dir", default=None, help="a trained estimator")
    parser.add_argument("--dp-dir", default=None, help="a trained Diffusion Policy")
    parser.add_argument("--data-dir", default="outputs/inhand")
    parser.add_argument("--model", choices=MODEL_KINDS, default="cnn")
    parser.add_argument("--dim", type=int, default=None, help="manifold dimension")
    parser.add_argument("--variant", default="goal", help="task manifold variant")
    parser.add_argument("--max-steps", type=int, default=256)
    parser.add_argument(
        "--tactile",
        choices=("flow", "direct"),
        default="flow",
        help="shear mode of the trial envs (match the one --dp-dir was trained on)",
    )
    parser.add_argument(
        "--truth-offset",
        type=float,
        nargs=3,
        metavar=("Y_MM", "Z_MM", "THETA_DEG"),
        default=None,
        help="also run GrOMP on the true in-plane in-hand pose shifted by this (a third arm)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, help="also write the results here")
    args = parser.parse_args(argv)
    if args.truth_offset is not None and not np.all(np.isfinite(args.truth_offset)):
        parser.error(f"--truth-offset must be finite, got {args.truth_offset}")

    import torch

    from gromp_policies.inhand import InHandPoseEstimator

    from . import inhand_eval

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    ev = inhand_eval.build_parser().parse_args(
        ["--task", args.task, "--data-dir", args.data_dir, "--model", args.model]
        + ["--demos", str(args.demos), "--seed", str(args.seed), "--no-progress"]
        + ([] if args.dp_dir is None else ["--dp-dir", args.dp_dir])
        + ([] if args.dim is None else ["--dim", str(args.dim)])
        + ["--variant", args.variant]
    )
    ev.epochs = inhand_eval.ROLLOUT_EPOCHS
    policy, manifold, dim = inhand_eval.ensure_policy(args.task, ev)
    ihp_dir = Path(args.ihp_dir or Path(args.data_dir) / args.task / f"ihp-{args.model}")
    if not (ihp_dir / "config.json").is_file():
        ev.out = str(ihp_dir)
        eps = inhand_eval.episode_counts(ev.train_kinds, None, inhand_eval.TRAIN_EPISODES)
        paths = inhand_eval.ensure_frames(args.task, ev.train_kinds, "train", eps, ev)
        inhand_eval.train_estimator(args.task, paths, ev)
    estimator = InHandPoseEstimator.load(ihp_dir)
    recorder = RecordingEstimator(estimator)
    if getattr(policy.config, "inhand_input", "none") == "ihp":
        # a DP that reads the estimate itself reads it in both arms: only GrOMP's source differs
        policy.set_inhand(estimator)
    print(
        f"{args.task}: GrOMP dim {dim} (manifold variant {args.variant}), estimator {ihp_dir} "
        f"({estimator.config.model})"
    )

    arms: dict[str, Any] = {"oracle": "oracle", "ihp": recorder}
    if args.truth_offset is not None:
        y_mm, z_mm, th_deg = args.truth_offset
        arms["shifted"] = ShiftedTruth(np.array([y_mm * 1e-3, z_mm * 1e-3, np.deg2rad(th_deg)]))
    wins: dict[str, list[bool]] = {name: [] for name in arms}
    seeds = []
    for trial in range(args.trials):
        seed = trial_seed(args.task, trial)
        seeds.append(seed)
        for name, inhand in arms.items():
            ok, _ = run_trial(args.task, policy, manifold, dim, inhand, seed, args)
            wins[name].append(ok)
        line = ", ".join(f"{name} {wins[name][-1]}" for name in arms)
        print(f"trial {trial:2d} seed {seed}: {line}")

    n = args.trials
    k_or, k_ihp = sum(wins["oracle"]), sum(wins["ihp"])
    vs_ihp = paired_comparison(wins["oracle"], wins["ihp"])
    b, c = vs_ihp.only_a, vs_ihp.only_b
    gap = (k_ihp - k_or) / n
    est = np.array([p[0] for p in recorder.pairs])
    gt = np.array([p[1] for p in recorder.pairs])
    signed = est - gt
    signed[:, 2] = (signed[:, 2] + np.pi) % (2 * np.pi) - np.pi
    mae = np.abs(signed).mean(axis=0)
    bias = signed.mean(axis=0)
    lo_o, hi_o = wilson_interval(k_or, n)
    lo_i, hi_i = wilson_interval(k_ihp, n)
    result = {
        "task": args.task,
        "trials": n,
        "dim": dim,
        "variant": args.variant,
        "ihp_dir": str(ihp_dir),
        "seeds": seeds,
        "oracle": {"successes": k_or, "rate": k_or / n, "wilson95": [lo_o, hi_o]},
        "ihp": {"successes": k_ihp, "rate": k_ihp / n, "wilson95": [lo_i, hi_i]},
        "gap": gap,
        "discordant": {"oracle_only": b, "ihp_only": c},
        "mcnemar_p": vs_ihp.p_value,
        "closed_loop_mae": {
            "y_mm": float(mae[0] * 1e3),
            "z_mm": float(mae[1] * 1e3),
            "theta_deg": float(np.rad2deg(mae[2])),
            "estimates": len(est),
        },
        "closed_loop_bias": {
            "y_mm": float(bias[0] * 1e3),
            "z_mm": float(bias[1] * 1e3),
            "theta_deg": float(np.rad2deg(bias[2])),
        },
        "seconds": time.perf_counter() - t0,
        "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }
    shifted_line = ""
    if "shifted" in wins:
        k_sh = sum(wins["shifted"])
        lo_s, hi_s = wilson_interval(k_sh, n)
        vs_shift = paired_comparison(wins["oracle"], wins["shifted"])
        b_s, c_s = vs_shift.only_a, vs_shift.only_b
        result["shifted"] = {
            "offset_mm_mm_deg": list(args.truth_offset),
            "successes": k_sh,
            "rate": k_sh / n,
            "wilson95": [lo_s, hi_s],
            "discordant_vs_oracle": {"oracle_only": b_s, "shifted_only": c_s},
            "mcnemar_p_vs_oracle": vs_shift.p_value,
        }
        y_mm, z_mm, th_deg = args.truth_offset
        shifted_line = (
            f"  GrOMP with T_to's in-plane part + ({y_mm:g} mm, {z_mm:g} mm, {th_deg:g} deg): "
            f"{k_sh}/{n} = {k_sh / n:.2f} [{lo_s:.2f}, {hi_s:.2f}]; vs the simulator T_to "
            f"{b_s} : {c_s}, exact McNemar p = {result['shifted']['mcnemar_p_vs_oracle']:.3f}\n"
        )
    met = abs(gap) <= GOAL_GAP
    y_b, z_b, th_b = bias[0] * 1e3, bias[1] * 1e3, np.rad2deg(bias[2])
    print(
        f"\n{args.task}, {n} paired trials at dim {dim} (success = check_success() only):\n"
        f"  GrOMP with the simulator T_to:    {k_or}/{n} = {k_or / n:.2f} "
        f"[{lo_o:.2f}, {hi_o:.2f}]\n"
        f"  GrOMP with the tactile estimate:  {k_ihp}/{n} = {k_ihp / n:.2f} "
        f"[{lo_i:.2f}, {hi_i:.2f}]\n"
        f"  difference {gap:+.3f} (goal |diff| <= {GOAL_GAP}: {'met' if met else 'MISSED'}); "
        f"discordant pairs oracle-only {b}, estimate-only {c}, exact McNemar p = "
        f"{result['mcnemar_p']:.3f}\n"
        f"{shifted_line}"
        f"  estimator error in the closed loop: y {mae[0] * 1e3:.3f} mm, "
        f"z {mae[1] * 1e3:.3f} mm, theta {np.rad2deg(mae[2]):.3f} deg ({len(est)} estimates); "
        f"mean signed error y {y_b:+.3f} mm, z {z_b:+.3f} mm, theta {th_b:+.3f} deg\n"
        f"  ({result['seconds']:.0f} s; 95 % Wilson intervals)"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return result


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.inhand_vs_oracle"))

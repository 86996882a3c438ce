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

The trials run on the experiment kernel (:mod:`benchmarks.study_kernel`, registered as the
study ``inhand-vs-oracle``): each (trial, arm) is a row of ``--out`` (default
``<data-dir>/<task>/vs-oracle``), so an interrupted run resumes and more ``--trials`` add only
the new ones; a folder recorded with other settings, another policy, estimator or simulator is
refused, naming what changed.

Prints both success rates with 95 % Wilson intervals, the paired difference with the
discordant-pair counts and an exact McNemar test, and the estimator's error on the poses it met
in the closed loop (mean absolute and mean signed). Without ``--ihp-dir`` the estimator of
``benchmarks.inhand_eval`` under ``--data-dir`` is used (built by that command path if
missing).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gromp_envs.tasks.registry import task_index, task_names

from .inhand_closed_loop import EstimateRecorder
from .provenance import reports_provenance
from .runner import predict_actor, run_episode
from .stage_base import file_digest, weights_digest
from .stats import paired_comparison, wilson_interval
from .study_kernel import ArmTrial, Study, register_study, run_study

#: The goal: GrOMP with the estimate within this of GrOMP with the true pose.
GOAL_GAP = 0.1
#: Base of the trial seeds (disjoint from the estimator's training and test seeds).
TRIAL_SEED_BASE = 31_000_000


def trial_seed(task: str, trial: int) -> int:
    """Env seed of paired trial ``trial`` of ``task``."""
    key = task_index(task)
    state = np.random.SeedSequence(TRIAL_SEED_BASE + key, spawn_key=(trial,)).generate_state(1)
    return int(state[0])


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


# ------------------------------------------------------------------ the study on the kernel
@dataclass(frozen=True)
class VsOracleConfig:
    """Preset of the registered study ``inhand-vs-oracle`` (the command line's options)."""

    task: str = "peg"
    trials: int = 40
    demos: int = 20
    ihp_dir: str | None = None
    dp_dir: str | None = None
    data_dir: str = "outputs/inhand"
    model: str = "cnn"
    dim: int | None = None
    variant: str = "goal"
    max_steps: int = 256
    tactile: str = "flow"
    truth_offset: tuple[float, float, float] | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if self.task not in task_names():
            raise ValueError(f"unknown task {self.task!r}; choices: {list(task_names())}")
        if self.trials < 1:
            raise ValueError(f"trials must be >= 1, got {self.trials}")
        from gromp_policies.inhand.config import MODEL_KINDS

        if self.model not in MODEL_KINDS:
            raise ValueError(f"unknown model {self.model!r}; choices: {list(MODEL_KINDS)}")
        if self.truth_offset is not None:
            off = tuple(float(v) for v in self.truth_offset)
            if len(off) != 3 or not np.all(np.isfinite(off)):
                raise ValueError(f"truth_offset must be 3 finite numbers, got {self.truth_offset}")
            object.__setattr__(self, "truth_offset", off)

    @property
    def arms(self) -> tuple[str, ...]:
        return ("oracle", "ihp") + (() if self.truth_offset is None else ("shifted",))


_SETUP: dict[str, dict[str, Any]] = {}


def _setup(config: VsOracleConfig) -> dict[str, Any]:
    """The policy, manifold, dim and estimator of ``config`` (built once per process)."""
    key = json.dumps(dataclasses.asdict(config), sort_keys=True)
    if key in _SETUP:
        return _SETUP[key]
    import torch

    from gromp_policies.inhand import InHandPoseEstimator

    from . import inhand_eval

    torch.set_num_threads(1)
    ev = inhand_eval.build_parser().parse_args(
        ["--task", config.task, "--data-dir", config.data_dir, "--model", config.model]
        + ["--demos", str(config.demos), "--seed", str(config.seed), "--no-progress"]
        + ([] if config.dp_dir is None else ["--dp-dir", config.dp_dir])
        + ([] if config.dim is None else ["--dim", str(config.dim)])
        + ["--variant", config.variant]
    )
    ev.epochs = inhand_eval.ROLLOUT_EPOCHS
    policy, manifold, dim = inhand_eval.ensure_policy(config.task, ev)
    ihp_dir = Path(config.ihp_dir or Path(config.data_dir) / config.task / f"ihp-{config.model}")
    if not (ihp_dir / "config.json").is_file():
        ev.out = str(ihp_dir)
        eps = inhand_eval.episode_counts(ev.train_kinds, None, inhand_eval.TRAIN_EPISODES)
        paths = inhand_eval.ensure_frames(config.task, ev.train_kinds, "train", eps, ev)
        inhand_eval.train_estimator(config.task, paths, ev)
    estimator = InHandPoseEstimator.load(ihp_dir)
    if getattr(policy.config, "inhand_input", "none") == "ihp":
        # a DP that reads the estimate itself reads it in both arms: only GrOMP's source differs
        policy.set_inhand(estimator)
    _SETUP[key] = {
        "policy": policy,
        "manifold": manifold,
        "dim": dim,
        "estimator": estimator,
        "ihp_dir": ihp_dir,
    }
    return _SETUP[key]


def _plan(config: VsOracleConfig) -> list[ArmTrial]:
    # trial-major, arms in a fixed order: the order the trials always ran in
    return [ArmTrial(t, arm) for t in range(config.trials) for arm in config.arms]


def _run_unit(unit: ArmTrial, config: VsOracleConfig) -> dict[str, Any]:
    s = _setup(config)
    seed = trial_seed(config.task, unit.trial)
    recorder = None
    if unit.arm == "oracle":
        inhand: Any = "oracle"
    elif unit.arm == "ihp":
        # the study's tables were measured with the wrapper correcting every direction (no
        # std gate): the recorder keeps hiding the estimator's std from it
        inhand = recorder = EstimateRecorder(s["estimator"], expose_std=False)
    else:
        y_mm, z_mm, th_deg = config.truth_offset or (0.0, 0.0, 0.0)
        inhand = ShiftedTruth(np.array([y_mm * 1e-3, z_mm * 1e-3, np.deg2rad(th_deg)]))
    ok, steps = run_trial(config.task, s["policy"], s["manifold"], s["dim"], inhand, seed, config)
    row: dict[str, Any] = {"trial": unit.trial, "arm": unit.arm, "seed": seed, "success": ok}
    row["steps"] = steps
    if recorder is not None:
        e = np.asarray(recorder.rows).reshape(-1, 9)
        row["errors"] = (e[:, :3] - e[:, 3:6]).tolist()  # signed (y, z, theta) per estimate
    return row


def _identity(config: VsOracleConfig) -> dict[str, Any]:
    from gromp_envs.core.base import JUDGE_VERSION

    from .stage_base import physics_digest_for

    s = _setup(config)
    # The folders are where the inputs lie, not what they are: the digests below name the
    # policy, the manifold and the estimator, so a folder given relative or absolute, or moved,
    # is the same study.
    places = ("trials", "data_dir", "dp_dir", "ihp_dir")
    ident = {k: v for k, v in dataclasses.asdict(config).items() if k not in places}
    return {
        **ident,
        "dim": s["dim"],
        "judge_version": JUDGE_VERSION,
        "physics": physics_digest_for(config.task, {"tactile": config.tactile}),
        "policy": weights_digest(s["policy"]),
        "manifold": s["manifold"].digest(),
        "estimator": file_digest(s["ihp_dir"]),
    }


def _result(config: VsOracleConfig, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The paired comparison of the study's rows (the dict ``--json`` writes)."""
    from gromp_policies.inhand.filter import wrap_angle

    s = _setup(config)
    n = config.trials
    wins = {arm: [bool(r["success"]) for r in rows if r["arm"] == arm] for arm in config.arms}
    k_or, k_ihp = sum(wins["oracle"]), sum(wins["ihp"])
    vs_ihp = paired_comparison(wins["oracle"], wins["ihp"])
    signed = np.array([e for r in rows if r["arm"] == "ihp" for e in r["errors"]]).reshape(-1, 3)
    signed[:, 2] = wrap_angle(signed[:, 2])
    mae = np.abs(signed).mean(axis=0) if len(signed) else np.full(3, np.nan)
    bias = signed.mean(axis=0) if len(signed) else np.full(3, np.nan)
    lo_o, hi_o = wilson_interval(k_or, n)
    lo_i, hi_i = wilson_interval(k_ihp, n)
    result: dict[str, Any] = {
        "task": config.task,
        "trials": n,
        "dim": s["dim"],
        "variant": config.variant,
        "ihp_dir": str(s["ihp_dir"]),
        "seeds": [r["seed"] for r in rows if r["arm"] == "oracle"],
        "oracle": {"successes": k_or, "rate": k_or / n, "wilson95": [lo_o, hi_o]},
        "ihp": {"successes": k_ihp, "rate": k_ihp / n, "wilson95": [lo_i, hi_i]},
        "gap": (k_ihp - k_or) / n,
        "discordant": {"oracle_only": vs_ihp.only_a, "ihp_only": vs_ihp.only_b},
        "mcnemar_p": vs_ihp.p_value,
        "closed_loop_mae": {
            "y_mm": float(mae[0] * 1e3),
            "z_mm": float(mae[1] * 1e3),
            "theta_deg": float(np.rad2deg(mae[2])),
            "estimates": len(signed),
        },
        "closed_loop_bias": {
            "y_mm": float(bias[0] * 1e3),
            "z_mm": float(bias[1] * 1e3),
            "theta_deg": float(np.rad2deg(bias[2])),
        },
    }
    if "shifted" in wins:
        k_sh = sum(wins["shifted"])
        lo_s, hi_s = wilson_interval(k_sh, n)
        vs_shift = paired_comparison(wins["oracle"], wins["shifted"])
        result["shifted"] = {
            "offset_mm_mm_deg": list(config.truth_offset or ()),
            "successes": k_sh,
            "rate": k_sh / n,
            "wilson95": [lo_s, hi_s],
            "discordant_vs_oracle": {
                "oracle_only": vs_shift.only_a,
                "shifted_only": vs_shift.only_b,
            },
            "mcnemar_p_vs_oracle": vs_shift.p_value,
        }
    return result


def _report(config: VsOracleConfig, rows: list[dict[str, Any]]) -> str:
    r = _result(config, rows)
    n, dim = r["trials"], r["dim"]
    k_or, k_ihp = r["oracle"]["successes"], r["ihp"]["successes"]
    lo_o, hi_o = r["oracle"]["wilson95"]
    lo_i, hi_i = r["ihp"]["wilson95"]
    b, c = r["discordant"]["oracle_only"], r["discordant"]["ihp_only"]
    gap = r["gap"]
    mae, bias = r["closed_loop_mae"], r["closed_loop_bias"]
    shifted_line = ""
    if "shifted" in r:
        sh = r["shifted"]
        y_mm, z_mm, th_deg = sh["offset_mm_mm_deg"]
        lo_s, hi_s = sh["wilson95"]
        d = sh["discordant_vs_oracle"]
        shifted_line = (
            f"  GrOMP with T_to's in-plane part + ({y_mm:g} mm, {z_mm:g} mm, {th_deg:g} deg): "
            f"{sh['successes']}/{n} = {sh['rate']:.2f} [{lo_s:.2f}, {hi_s:.2f}]; vs the simulator "
            f"T_to {d['oracle_only']} : {d['shifted_only']}, exact McNemar p = "
            f"{sh['mcnemar_p_vs_oracle']:.3f}\n"
        )
    met = abs(gap) <= GOAL_GAP
    return (
        f"{config.task}, {n} paired trials at dim {dim} (success = check_success() only):\n"
        f"  GrOMP with the simulator T_to:    {k_or}/{n} = {k_or / n:.2f} "
        f"[{lo_o:.2f}, {hi_o:.2f}]\n"
        f"  GrOMP with the tactile estimate:  {k_ihp}/{n} = {k_ihp / n:.2f} "
        f"[{lo_i:.2f}, {hi_i:.2f}]\n"
        f"  difference {gap:+.3f} (goal |diff| <= {GOAL_GAP}: {'met' if met else 'MISSED'}); "
        f"discordant pairs oracle-only {b}, estimate-only {c}, exact McNemar p = "
        f"{r['mcnemar_p']:.3f}\n"
        f"{shifted_line}"
        f"  estimator error in the closed loop: y {mae['y_mm']:.3f} mm, "
        f"z {mae['z_mm']:.3f} mm, theta {mae['theta_deg']:.3f} deg ({mae['estimates']} "
        f"estimates); mean signed error y {bias['y_mm']:+.3f} mm, z {bias['z_mm']:+.3f} mm, "
        f"theta {bias['theta_deg']:+.3f} deg"
    )


VS_ORACLE_STUDY = register_study(
    Study(
        name="inhand-vs-oracle",
        description="GrOMP on the tactile estimate vs on the simulator's T_to, paired trials",
        config_cls=VsOracleConfig,
        plan=_plan,
        run_unit=_run_unit,
        report=_report,
        identity=_identity,
    )
)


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
    parser.add_argument(
        "--out",
        default=None,
        help="folder of the trials (resumable; default <data-dir>/<task>/vs-oracle)",
    )
    parser.add_argument("--json", default=None, help="also write the results here")
    args = parser.parse_args(argv)
    if args.truth_offset is not None and not np.all(np.isfinite(args.truth_offset)):
        parser.error(f"--truth-offset must be finite, got {args.truth_offset}")
    config = VsOracleConfig(
        task=args.task,
        trials=args.trials,
        demos=args.demos,
        ihp_dir=args.ihp_dir,
        dp_dir=args.dp_dir,
        data_dir=args.data_dir,
        model=args.model,
        dim=args.dim,
        variant=args.variant,
        max_steps=args.max_steps,
        tactile=args.tactile,
        truth_offset=None if args.truth_offset is None else tuple(args.truth_offset),
        seed=args.seed,
    )
    t0 = time.perf_counter()
    s = _setup(config)
    print(
        f"{args.task}: GrOMP dim {s['dim']} (manifold variant {args.variant}), estimator "
        f"{s['ihp_dir']} ({s['estimator'].config.model})"
    )
    out = Path(args.out or Path(args.data_dir) / args.task / "vs-oracle")
    run = run_study(VS_ORACLE_STUDY, config, out, log=lambda *a: None)
    for trial in range(config.trials):
        line = ", ".join(
            f"{r['arm']} {bool(r['success'])}" for r in run.rows if r["trial"] == trial
        )
        print(f"trial {trial:2d} seed {trial_seed(args.task, trial)}: {line}")
    result = _result(config, run.rows)
    result["seconds"] = time.perf_counter() - t0
    result["load_average"] = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    print(
        f"\n{run.text}\n  ({result['seconds']:.0f} s, {run.ran} trials run, {run.reused} "
        f"reused from {out}; 95 % Wilson intervals)"
    )
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return result


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.inhand_vs_oracle"))

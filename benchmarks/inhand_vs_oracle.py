"""GrOMP on tactile in-hand pose estimates vs on the oracle ``T_to``, same seeds.

Usage::

    python -m benchmarks.inhand_vs_oracle --task peg --demos 20 --trials 20 [--ihp-dir DIR]

Trains a Diffusion Policy (quick preset) on ``--demos`` expert demonstrations, fits the task
manifold on them, and runs ``--trials`` paired trials of GrOMP + DP at one manifold dimension
(``--dim``, default the prior's best): once with the env's ground-truth in-hand pose
(``inhand="oracle"``) and once with the tactile in-hand pose estimator (``inhand=estimator``,
the env observing raw gel images). Without
``--ihp-dir`` an estimator is trained first on a freshly collected in-hand dataset of the task.
Prints both success rates and the estimator's error on the poses it met during the rollouts.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from . import pipeline
from .config import profile
from .sweep import derive_seed


class RecordingEstimator:
    """Wraps an estimator ``(obs, info) -> T_to`` and keeps (estimate, truth) pairs."""

    def __init__(self, estimator) -> None:
        self.estimator = estimator
        self.pairs: list[tuple[np.ndarray, np.ndarray]] = []

    def __call__(self, obs, info) -> np.ndarray:
        from gromp_policies.lie import matrix_to_inhand_se2

        T_to = np.asarray(self.estimator(obs, info))
        self.pairs.append((matrix_to_inhand_se2(T_to), np.asarray(info["inhand_se2"])))
        return T_to


def train_estimator(task: str, sessions: int, epochs: int, seed: int, out: Path):
    """Collect ``sessions`` in-hand handling sessions of ``task`` and train an estimator."""
    from gromp_envs.data import collect_inhand
    from gromp_policies.inhand.config import IHPConfig
    from gromp_policies.inhand.dataset import load_inhand_dataset
    from gromp_policies.inhand.train import train_ihp

    path = out / f"inhand-{task}.npz"
    if not path.exists():
        print(collect_inhand(task, sessions, seed, path=path).format())
    result = train_ihp(load_inhand_dataset(path), IHPConfig(epochs=epochs, seed=seed), out / "ihp")
    print(f"estimator held-out error: {result.metrics}")
    return result.estimator


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="peg", choices=("peg", "nut", "usb", "battery"))
    parser.add_argument("--demos", type=int, default=20)
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--ihp-dir", default=None, help="a trained estimator (else one is trained)")
    parser.add_argument("--ihp-sessions", type=int, default=60)
    parser.add_argument("--ihp-epochs", type=int, default=40)
    parser.add_argument(
        "--dim", type=int, default=None, help="manifold dimension (default: the prior's best)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="outputs/inhand-vs-oracle")
    args = parser.parse_args(argv)

    from gromp_policies.inhand import InHandPoseEstimator
    from gromp_policies.manifold import TaskManifold

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    config = profile(
        "quick",
        tasks=(args.task,),
        demo_counts=(args.demos,),
        demo_pool=args.demos,
        prior_demos=min(10, args.demos),
        seed=args.seed,
    )
    estimator = (
        InHandPoseEstimator.load(args.ihp_dir)
        if args.ihp_dir
        else train_estimator(args.task, args.ihp_sessions, args.ihp_epochs, args.seed, out)
    )
    demos = pipeline.load_demos(args.task, config, str(out / "data"))
    manifold = TaskManifold.fit([ep["T_so"] for ep in demos])
    dim = int(manifold.best_dim) if args.dim is None else args.dim
    policy = pipeline.train_policy(demos, config, seed=derive_seed(config, "train", args.task))
    losses = np.round(manifold.projection_loss(), 3)
    print(f"{args.task}: {len(demos)} demos, manifold dim {dim}, L_proj {losses}")

    recorder = RecordingEstimator(estimator)
    oracle_cfg, ihp_cfg = config, config.replace(inhand="ihp", ihp_dir=str(out))
    wins = {"oracle": [], "ihp": []}
    for trial in range(args.trials):
        seed = derive_seed(config, "trial", args.task, trial)
        for name, cfg, inhand in (("oracle", oracle_cfg, "oracle"), ("ihp", ihp_cfg, recorder)):
            res = pipeline.rollout(args.task, policy, cfg, seed, manifold, dim, inhand=inhand)
            wins[name].append(res.success)
        print(f"trial {trial}: oracle {wins['oracle'][-1]}, ihp {wins['ihp'][-1]}")

    est = np.array([p[0] for p in recorder.pairs])
    gt = np.array([p[1] for p in recorder.pairs])
    err = np.abs(est - gt).mean(axis=0)
    print(
        f"\n{args.task}, {args.trials} paired trials at dim {dim}:\n"
        f"  GrOMP success with the oracle T_to:    {np.mean(wins['oracle']):.2f}\n"
        f"  GrOMP success with the tactile estimate: {np.mean(wins['ihp']):.2f}\n"
        f"  estimator error on rollout poses: y {1e3 * err[0]:.2f} mm, z {1e3 * err[1]:.2f} mm, "
        f"theta {np.degrees(err[2]):.2f} deg ({len(est)} estimates)\n"
        f"  ({time.perf_counter() - t0:.0f} s)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Demo of GrOMP's policy-side core on a synthetic nut-threading motion (no simulator needed).

``python -m benchmarks.manifold_demo`` fits a :class:`~gromp_policies.manifold.TaskManifold` to
a noisy screw motion of an M20 nut (2.5 mm pitch), prints the PGA singular values, the seven
projection losses ``L_proj^0..6`` and the dimension the bandit's prior picks, projects a
perturbed pose, and runs the 7-arm bandit against *simulated* per-dimension success rates with
the paper's settings (gamma = 0.025, epsilon = 0.1, K = 1, 240 attempts).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from gromp_envs.cli_args import positive_int
from gromp_policies.bandit import ManifoldBandit
from gromp_policies.lie import se3_exp, se3_inv, se3_log
from gromp_policies.manifold import TaskManifold

from .provenance import reports_provenance

#: M20 coarse thread pitch (m per turn).
M20_PITCH = 2.5e-3

#: Made-up success probability per manifold dimension for the bandit simulation (not measured):
#: dim 0 freezes the nut, dims 1-2 follow the thread, more dims let errors accumulate.
SIMULATED_SUCCESS = np.array([0.02, 0.55, 0.75, 0.6, 0.5, 0.45, 0.4])


def synthetic_screw_episodes(
    n_episodes: int, length: int, seed: int = 0, pitch: float = M20_PITCH
) -> list[np.ndarray]:
    """Noisy screw motions of ``T_so``: rotation about the thread axis coupled to travel along it.

    Each episode turns the object through about 290 degrees (within the log map's injectivity
    radius around the mean) with 0.5 degree / 0.05 mm Gaussian noise per pose.

    Returns:
        ``n_episodes`` arrays of shape ``(length, 4, 4)``.
    """
    rng = np.random.default_rng(seed)
    screw = np.array([0.0, 0.0, 1.0, 0.0, 0.0, pitch / (2 * np.pi)])  # per radian
    base = se3_exp(np.array([0.0, 0.0, 0.3, 0.45, 0.0, 0.12]))  # thread axis in the world
    eps = []
    for _ in range(n_episodes):
        s = np.linspace(-2.5, 2.5, length) + rng.normal(0.0, 0.1)
        xi = s[:, None] * screw
        xi[:, :3] += rng.normal(0.0, np.deg2rad(0.5), (length, 3))
        xi[:, 3:] += rng.normal(0.0, 5e-5, (length, 3))
        eps.append(base @ se3_exp(xi))
    return eps


def simulate_bandit(bandit: ManifoldBandit, trials: int, seed: int) -> list[int]:
    """Run ``trials`` attempts; each succeeds with ``SIMULATED_SUCCESS[arm]``. Returns the arms."""
    rng = np.random.default_rng(seed)
    arms = []
    for _ in range(trials):
        arm = bandit.select()
        bandit.record(bool(rng.random() < SIMULATED_SUCCESS[arm]))
        arms.append(arm)
    return arms


@reports_provenance
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.manifold_demo", description=__doc__)
    parser.add_argument("--episodes", type=positive_int, default=20)
    parser.add_argument("--length", type=positive_int, default=128)
    parser.add_argument("--trials", type=positive_int, default=240)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    np.set_printoptions(precision=4, suppress=True)

    eps = synthetic_screw_episodes(args.episodes, args.length, seed=args.seed)
    m = TaskManifold.fit(eps)
    print(f"Fitted {m!r} on {args.episodes} synthetic M20 threading episodes")
    print(f"  scale [max|omega| rad, max|v| m]: {m.scale}")
    print(f"  singular values:                  {m.singular_values}")
    print(f"  first PGA axis p1 (normalised):   {m.components[:, 0]}")
    losses = m.projection_loss()
    print("  projection loss L_proj^i:")
    for i, L in enumerate(losses):
        print(f"    i={i}: {L:.4f}" + ("   <- prior's pick" if i == m.best_dim else ""))

    # A pose on the manifold, and a policy's version of it 1 degree tilted and 1 mm off-axis.
    on = m.project(eps[0][40], m.best_dim)
    off = on @ se3_exp(np.array([np.deg2rad(1.0), 0.0, 0.0, 1e-3, 0.0, 0.0]))
    proj = m.project(off, m.best_dim)
    dist = np.linalg.norm(proj[:3, 3] - on[:3, 3]) * 1e3
    tilt = np.rad2deg(np.linalg.norm(se3_log(se3_inv(on) @ proj)[:3]))
    print(
        f"  perturbed pose: residual {float(m.residual(off, m.best_dim)):.4f} -> "
        f"{float(m.residual(proj, m.best_dim)):.2e} after projecting onto dim {m.best_dim}; "
        f"{dist:.3f} mm / {tilt:.3f} deg from the unperturbed pose"
    )

    bandit = ManifoldBandit.from_manifold(
        m, rule="paper", step_size=0.025, epsilon=0.1, seed=args.seed
    )
    print(f"Bandit prior Q0 = 1 - L_proj: {bandit.values}  -> greedy arm {bandit.greedy_arm}")
    print(f"Simulated success rates (made up, not measured): {SIMULATED_SUCCESS}")
    arms = simulate_bandit(bandit, args.trials, seed=args.seed + 1)
    step = max(1, args.trials // 6)
    for k in range(step, args.trials + 1, step):
        print(f"  after {k:4d} attempts: Q = {bandit.history[k]}")
    counts = np.bincount(arms, minlength=7)
    print(
        f"  arm counts over {args.trials} attempts: {counts}; final greedy arm {bandit.greedy_arm}"
    )
    return 0


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.manifold_demo"))

"""Training time of the Diffusion Policy baseline on synthetic demonstrations.

Usage::

    python -m benchmarks.train_time                        # quick profile, 10 demos x 256 steps
    python -m benchmarks.train_time --demos 20 --threads 2
    python -m benchmarks.train_time --profile paper --steps 50 --device cuda
    python -m benchmarks.train_time --clock cpu     # judge process CPU time (shared machine)

Prints the wall time of :func:`gromp_policies.diffusion.train_policy` (normaliser, dataset
construction with 64 pairs x 8 copies per episode, all gradient steps, validation passes) and
judges it against the goal of the quick profile (10 minutes for 10 demonstrations on CPU).
Both the wall time and the process CPU time are printed; ``--clock cpu`` judges the CPU time,
the robust figure while other processes share the machine (the load average is printed too).
Synthetic demonstrations (``gromp_policies.testing.make_synthetic_episodes``) have the env's
shapes and episode length; the cost does not depend on their content.
"""

from __future__ import annotations

import argparse
import os
import sys

from gromp_envs.cli_args import positive_int

from .provenance import reports_provenance

#: Goal for the quick profile on 10 demonstrations (seconds).
QUICK_GOAL_S = 600.0


@reports_provenance
def main(argv: list[str] | None = None) -> int:
    from gromp_policies.diffusion.config import PROFILES as DP_PROFILES

    p = argparse.ArgumentParser(prog="python -m benchmarks.train_time", description=__doc__)
    p.add_argument("--profile", default="quick", choices=tuple(DP_PROFILES))
    p.add_argument("--demos", type=positive_int, default=10, help="synthetic demonstrations")
    p.add_argument("--length", type=positive_int, default=256, help="steps per demonstration")
    p.add_argument("--steps", type=positive_int, default=None, help="override the preset's steps")
    p.add_argument("--threads", type=positive_int, default=1, help="torch CPU threads")
    p.add_argument("--device", default="cpu")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--clock", choices=("wall", "cpu"), default="wall", help="which time the goal judges"
    )
    args = p.parse_args(argv)

    from gromp_policies.diffusion.bench import train_time

    if hasattr(os, "getloadavg"):
        print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    r = train_time(
        args.profile,
        num_demos=args.demos,
        length=args.length,
        threads=args.threads,
        num_steps=args.steps,
        device=args.device,
        seed=args.seed,
    )
    print(
        f"{r['profile']} profile: {r['num_demos']} demos, {r['steps']} steps x batch "
        f"{r['batch_size']} on {args.device} ({r['threads']} thread(s)): {r['seconds']:.1f} s "
        f"wall, {r['cpu_seconds']:.1f} s CPU ({r['s_per_step'] * 1e3:.1f} ms/step wall), best "
        f"validation loss {r['best_val_loss']:.4f}"
    )
    if hasattr(os, "getloadavg"):
        print(f"load average after: {os.getloadavg()[0]:.2f}")
    if args.profile == "quick" and args.demos == 10 and args.steps is None:
        t = r["seconds"] if args.clock == "wall" else r["cpu_seconds"]
        ok = t <= QUICK_GOAL_S
        print(f"goal <= {QUICK_GOAL_S:.0f} s ({args.clock}): {'OK' if ok else 'MISSED'}")
    return 0


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.train_time"))

"""Bit-for-bit behaviour guard: one SHA-256 per task over seeded rollouts.

Usage::

    MUJOCO_GL=egl python -m benchmarks.behaviour_digest [--tasks peg nut usb battery]

For each task it runs, with fixed seeds,

1. the ``clean`` scripted expert with ``tactile="direct"``,
2. the ``kinesthetic`` scripted expert with ``tactile="flow"``,
3. the ``clean`` expert acting through a :class:`~gromp_policies.wrapper.GrOMPWrapper` at a
   fixed manifold dimension (:data:`WRAPPER_DIM`), the manifold fitted to the ``T_so`` of
   episodes 1 and 2,

and hashes every step's observation and info (``T_so``, ``T_st``, ``T_to``, ``shear``,
``proprio``, rounded to 1e-9), the reward, the episode end flags and the per-step
``is_success``, plus ``check_success()`` after each episode. Refactors that must not change
behaviour compare this output before and after. (``env.unwrapped.physics_digest`` is *not*
part of it: that one includes a digest of the simulation source and changes when code moves.)
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time

import numpy as np

from .provenance import reports_provenance

#: Manifold dimension of the wrapper rollout.
WRAPPER_DIM = 2

#: Info keys hashed per step (when present).
INFO_KEYS = ("T_so", "T_st", "T_to")

#: Observation keys hashed per step.
OBS_KEYS = ("proprio", "shear")


def _update(h, x) -> None:
    a = np.round(np.asarray(x, dtype=np.float64), 9) + 0.0  # + 0.0 folds -0.0 into 0.0
    h.update(str(a.shape).encode())
    h.update(np.ascontiguousarray(a).tobytes())


def _hash_step(h, obs, info, reward=None, term=None, trunc=None) -> None:
    for k in OBS_KEYS:
        _update(h, obs[k])
    for k in INFO_KEYS:
        if k in info:
            _update(h, info[k])
    h.update(repr(bool(info.get("is_success", False))).encode())
    if reward is not None:
        _update(h, reward)
        h.update(repr((bool(term), bool(trunc))).encode())


def _episode(env, expert, env_seed: int, expert_seed: int, h) -> tuple[list, bool]:
    from .runner import predict_actor, run_episode

    poses: list = []

    def on_reset(obs, info) -> None:
        expert.reset(seed=expert_seed)
        _hash_step(h, obs, info)
        poses.append(np.asarray(info["T_so"]))

    def on_step(action, obs, reward, term, trunc, info) -> None:
        _hash_step(h, obs, info, reward, term, trunc)
        poses.append(np.asarray(info["T_so"]))

    ep = run_episode(env, predict_actor(expert), env_seed, on_reset=on_reset, on_step=on_step)
    h.update(repr(ep.success).encode())
    return poses, ep.success


def expert_episode_digest(env, expert, env_seed: int, expert_seed: int) -> str:
    """SHA-256 (hex) of one seeded episode of a scripted ``expert`` in ``env``, hashed as
    :func:`task_digest` hashes each of its rollouts (every step's observation, info, reward and
    end flags, then the judge): the one behavioural fingerprint of the benchmarks. A study that
    caches rollouts records it (``benchmarks.projection_study.physics_fingerprint``) so that its
    cache is refused once the simulator behaves otherwise."""
    h = hashlib.sha256()
    _episode(env, expert, env_seed, expert_seed, h)
    return h.hexdigest()


def task_digest(task: str, seed: int = 0) -> tuple[str, list[bool], list[int]]:
    """``(sha256 hex, successes, lengths)`` of the three seeded rollouts of ``task``."""
    import gymnasium as gym

    import gromp_envs  # noqa: F401
    from gromp_envs.data import attempt_seeds, get_task
    from gromp_envs.experts import make_expert
    from gromp_policies.manifold import PAPER, TaskManifold
    from gromp_policies.wrapper import GrOMPWrapper

    env_id = get_task(task).env_id
    h = hashlib.sha256(task.encode())
    successes, lengths, trajs = [], [], []
    for k, (style, tactile) in enumerate((("clean", "direct"), ("kinesthetic", "flow"))):
        env = gym.make(env_id, tactile=tactile)
        try:
            poses, ok = _episode(env, make_expert(env, style=style), *attempt_seeds(seed, k), h)
        finally:
            env.close()
        trajs.append(np.stack(poses))
        successes.append(ok)
        lengths.append(len(poses) - 1)
    # the paper's method, fixed: the guard must not move when GrOMP's defaults do
    manifold = TaskManifold.fit(trajs, tolerance=None, **PAPER)
    h.update(np.round(manifold.components, 9).tobytes())
    env = gym.make(env_id, tactile="direct")
    try:
        expert = make_expert(env, style="clean")
        wrapped = GrOMPWrapper(env, manifold, dim=WRAPPER_DIM)
        poses, ok = _episode(wrapped, expert, *attempt_seeds(seed, 2), h)
    finally:
        env.close()
    successes.append(ok)
    lengths.append(len(poses) - 1)
    return h.hexdigest(), successes, lengths


@reports_provenance
def main(argv: list[str] | None = None) -> int:
    from gromp_envs.data import TASKS

    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.behaviour_digest", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--tasks", nargs="+", choices=list(TASKS), default=list(TASKS))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    for task in args.tasks:
        t0 = time.perf_counter()
        digest, successes, lengths = task_digest(task, args.seed)
        print(f"{task:8s} {digest}  success {successes} lengths {lengths}", flush=True)
        print(f"  ({time.perf_counter() - t0:.1f} s)", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.behaviour_digest"))

"""Simulation throughput of every registered GrOMP env, against raw MuJoCo physics.

For each task and each tactile mode the benchmark interleaves, in chunks, ``env.step`` on the
environment and raw ``mujoco.mj_step(model, data, n_substeps)`` on a copy of the same compiled
model started from the same state (so both see the same CPU load and the same contacts), and a
separate tactile sensor's ``update`` on the raw copy. It reports

* env steps per second (control steps of ``control_dt``),
* ``env.step`` time / raw physics time for the same number of substeps,
* the tactile pipeline's cost per control step,
* the rest of the env's own overhead per step (``core ms`` = env - raw - tactile: action
  validation, observation, info, success precondition),
* the cost of MuJoCo's no-slip post-solver that makes the grasp stick (``noslip %``: raw
  physics time with the scene's ``noslip_iterations`` over the same steps without it, on a
  third copy of the state),

* simulated seconds per wall second (``sim s/s``: steps per second times ``control_dt``),

and checks the goals: direct mode within 1.25x of raw physics; in flow mode the tactile
pipeline <= 0.35 ms per step (both gels) and >= 50 simulated seconds per wall second.

Each (task, mode) is measured ``--repeats`` times and the repeat with the fastest ``env.step``
is reported, as :mod:`timeit` does (slower repeats are other load on the machine; on a shared
or virtual machine the whole CPU's speed drifts by tens of percent); the last column gives the
range of the tactile cost over the repeats.

Usage::

    python -m benchmarks.throughput [--tasks PegInsertion ...] [--modes direct flow] [--steps N]
                                    [--repeats R] [--clock wall|cpu] [--cv-threads N]
                                    [--physics NAME=VALUE ...]

``--clock cpu`` times with the process's CPU time instead of wall time: on a shared machine it
is not inflated by other processes' load (both sides of every ratio use the same clock).
``--cv-threads`` (default 1, as the README recommends: the gel images are too small for OpenCV's
thread pool to pay off) calls ``cv2.setNumThreads`` first; ``0`` keeps OpenCV's default.
``--physics`` times a candidate physics (:mod:`benchmarks.physics_options`), e.g.
``noslip_iterations=5`` or ``timestep=0.002``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import cv2
import mujoco
import numpy as np

import gromp_envs  # noqa: F401  (registers the envs)
from gromp_envs.core.sensing import make_tactile_sensor

from .physics_options import PhysicsOptions, parse_physics
from .provenance import reports_provenance

#: Goal: env.step in direct mode costs at most this multiple of raw physics.
DIRECT_RATIO_GOAL = 1.25
#: Goal: tactile flow pipeline cost per control step, both gels (ms).
FLOW_MS_GOAL = 0.35
#: Goal: simulated seconds per wall second with the flow sensor, on one core.
SIM_RATE_GOAL = 50.0


@dataclass
class Result:
    """Throughput of one (task, tactile mode) pair."""

    env_id: str
    mode: str
    steps: int
    substeps: int
    env_steps_per_s: float
    env_ms_per_step: float
    raw_ms_per_step: float
    ratio_env_to_raw: float
    tactile_ms_per_step: float
    core_overhead_ms_per_step: float
    raw_ms_without_noslip: float = float("nan")
    noslip_cost: float = float("nan")
    control_dt: float = float("nan")
    physics: str = "registered"

    @property
    def sim_seconds_per_s(self) -> float:
        """Simulated seconds per wall (or CPU) second."""
        return self.env_steps_per_s * self.control_dt


def registered_ids() -> list[str]:
    """Env ids of the task registry, sorted."""
    from gromp_envs.tasks.registry import TASKS

    return sorted(t.env_id for t in TASKS.values())


def _short(env_id: str) -> str:
    from gromp_envs.tasks.registry import get_task

    return get_task(env_id).name


def _resolve(tasks: list[str] | None) -> list[str]:
    ids = registered_ids()
    if not tasks:
        return ids
    out = []
    for t in tasks:
        match = [i for i in ids if t in (i, i.split("/")[-1].split("-")[0], _short(i))]
        if not match:
            raise ValueError(f"unknown task {t!r}; registered: {ids}")
        out.extend(match)
    return out


def measure(
    env_id: str,
    mode: str,
    steps: int,
    chunk: int = 10,
    seed: int = 0,
    clock: Callable[[], float] = time.perf_counter,
    physics: PhysicsOptions | None = None,
) -> Result:
    """Interleaved timing of ``env.step``, raw ``mj_step`` and the tactile update (on a
    candidate ``physics``, the registered one by default)."""
    physics = physics or PhysicsOptions()
    env = physics.make(env_id, tactile=mode).unwrapped
    model = env.model
    n_sub = env.n_substeps
    raw = mujoco.MjData(model)
    raw_free = mujoco.MjData(model)  # the same steps without the no-slip post-solver
    noslip = int(model.opt.noslip_iterations)
    sensor = make_tactile_sensor(model, mode=mode, flow_preset=env.flow_preset)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    hold = obs["proprio"].astype(np.float32)
    t_env = t_raw = t_tac = t_free = 0.0
    done = 0
    while done < steps:
        n = min(chunk, steps - done)
        actions = [hold.copy() for _ in range(n)]
        for a in actions:
            a[:3] += rng.normal(0.0, 0.001, 3).astype(np.float32)
        # raw physics from the same state, same target sequence
        mujoco.mj_copyData(raw, model, env.data)
        mujoco.mj_copyData(raw_free, model, env.data)
        sensor.reset(raw)
        for a in actions:
            env.controller.set_target(raw, env._action_to_target(a))
            t0 = clock()
            mujoco.mj_step(model, raw, n_sub)
            t1 = clock()
            sensor.update(raw)
            t2 = clock()
            t_raw += t1 - t0
            t_tac += t2 - t1
        model.opt.noslip_iterations = 0
        try:
            for a in actions:
                env.controller.set_target(raw_free, env._action_to_target(a))
                t0 = clock()
                mujoco.mj_step(model, raw_free, n_sub)
                t_free += clock() - t0
        finally:
            model.opt.noslip_iterations = noslip
        reset_needed = False
        for a in actions:
            t0 = clock()
            obs, _, terminated, truncated, _ = env.step(a)
            t_env += clock() - t0
            if terminated or truncated:
                reset_needed = True
                break
        done += n
        if reset_needed:
            obs, _ = env.reset()
            hold = obs["proprio"].astype(np.float32)
    env.close()
    env_ms = 1e3 * t_env / steps
    raw_ms = 1e3 * t_raw / steps
    return Result(
        env_id=env_id,
        mode=mode,
        steps=steps,
        substeps=n_sub,
        env_steps_per_s=steps / t_env,
        env_ms_per_step=env_ms,
        raw_ms_per_step=raw_ms,
        ratio_env_to_raw=env_ms / raw_ms,
        tactile_ms_per_step=1e3 * t_tac / steps,
        core_overhead_ms_per_step=env_ms - raw_ms - 1e3 * t_tac / steps,
        raw_ms_without_noslip=1e3 * t_free / steps,
        noslip_cost=t_raw / t_free - 1.0 if t_free > 0 else float("nan"),
        control_dt=float(env.control_dt),
        physics=physics.label(),
    )


@reports_provenance
def main(argv: list[str] | None = None) -> list[Result]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", nargs="*", help="env ids or short names (default: all)")
    parser.add_argument("--modes", nargs="*", default=["direct", "flow"], help="tactile modes")
    parser.add_argument("--steps", type=int, default=200, help="control steps per measurement")
    parser.add_argument(
        "--repeats", type=int, default=3, help="measurements per task and mode; the best is shown"
    )
    parser.add_argument("--json", help="also write the results to this JSON file")
    parser.add_argument(
        "--clock", choices=("wall", "cpu"), default="wall", help="wall time or process CPU time"
    )
    parser.add_argument(
        "--cv-threads",
        type=int,
        default=1,
        help="cv2.setNumThreads before measuring (default 1; 0: keep OpenCV's default)",
    )
    parser.add_argument(
        "--physics",
        nargs="+",
        default=(),
        metavar="NAME=VALUE",
        help="time a candidate physics: MuJoCo options (noslip_iterations=5) or env keywords "
        "(timestep=0.002); see benchmarks.physics_options",
    )
    args = parser.parse_args(argv)
    try:
        physics = parse_physics(args.physics)
    except ValueError as e:
        parser.error(str(e))
    if args.steps < 1 or args.repeats < 1:
        parser.error("--steps and --repeats must be >= 1")
    if args.cv_threads < 0:
        parser.error("--cv-threads must be >= 0")
    try:
        env_ids = _resolve(args.tasks)  # before the table's header
        if physics.env or physics.option:
            physics.check(env_ids[0], tactile="direct")
    except ValueError as e:
        parser.error(str(e))
    if args.cv_threads:
        cv2.setNumThreads(args.cv_threads)
    results = []
    header = (
        f"{'env id':34s} {'mode':6s} {'steps/s':>8s} {'env ms':>7s} {'raw ms':>7s} "
        f"{'ratio':>6s} {'tactile ms':>10s} {'core ms':>7s} {'noslip %':>8s} {'sim s/s':>7s}  "
        f"{'goal':44s}  "
        "tactile ms, all repeats"
    )
    print(
        f"clock: {args.clock}, OpenCV threads: {cv2.getNumThreads()}, "
        f"best of {args.repeats} x {args.steps} steps; physics: {physics.label()}"
    )
    print(header)
    print("-" * len(header))
    for env_id in env_ids:
        for mode in args.modes:
            clock = time.process_time if args.clock == "cpu" else time.perf_counter
            runs = [
                measure(env_id, mode, args.steps, clock=clock, physics=physics)
                for _ in range(args.repeats)
            ]
            r = min(runs, key=lambda run: run.env_ms_per_step)
            spread = " ".join(f"{run.tactile_ms_per_step:.3f}" for run in runs)
            results.append(r)
            if mode == "direct":
                ok = r.ratio_env_to_raw <= DIRECT_RATIO_GOAL
                goal = f"ratio <= {DIRECT_RATIO_GOAL}: {'PASS' if ok else 'FAIL'}"
            else:
                ok_t = r.tactile_ms_per_step <= FLOW_MS_GOAL
                ok_s = r.sim_seconds_per_s >= SIM_RATE_GOAL
                goal = (
                    f"tactile <= {FLOW_MS_GOAL} ms: {'PASS' if ok_t else 'FAIL'}, "
                    f"sim >= {SIM_RATE_GOAL:.0f}: {'PASS' if ok_s else 'FAIL'}"
                )
            print(
                f"{r.env_id:34s} {r.mode:6s} {r.env_steps_per_s:8.1f} {r.env_ms_per_step:7.2f} "
                f"{r.raw_ms_per_step:7.2f} {r.ratio_env_to_raw:6.2f} "
                f"{r.tactile_ms_per_step:10.3f} {r.core_overhead_ms_per_step:7.3f} "
                f"{100 * r.noslip_cost:8.0f} {r.sim_seconds_per_s:7.1f}  {goal:44s}  "
                f"{spread}",
                flush=True,
            )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                [{**asdict(r), "sim_seconds_per_s": r.sim_seconds_per_s} for r in results],
                f,
                indent=2,
            )
    return results


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.throughput"))

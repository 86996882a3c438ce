"""Physics audit of every task: does the grasp stick until it slips, does the gel spring back,
do the pads stay off the fixed part, do the demonstrations contain slip?

For each task it measures, in the env as registered (``tactile="direct"`` unless said):

* **slip onset**: the hand holds still at the handoff while a force through the pads' contact
  centroid grows by ``2 mu F_grip / 10`` per second, along the fingers (tool z) and along the
  pads (tool y); the onset is the force at which the part has moved 0.5 mm in the grasp,
  reported over the expected ``2 mu F_grip`` (per pad ``mu F_grip``; gravity's share removed);
* **creep**: in-hand drift while holding still under gravity for one 25.6 s episode (256
  steps), and over 10 s at 60 % of the slip load (along the fingers and along the pads; after
  a 0.5 s ramp), worst of the seeds;
* **gel**: the tactile shear at rest and under 60 % of the slip load against MuJoCo's pad
  tangential load (the gel's traction ``k d`` summed over its cells, over the load), in direct
  and in flow mode; and the *spring-back*: the largest shear after a load-unload cycle that
  went past the slip load (the part slid), minus the shear at rest;
* **pad-fixture contact**: how many of ``--resets`` handoffs and what fraction of the
  demonstration steps have a gel pad touching anything but the held part, and how far the part
  settles from its sampled in-hand pose at the handoff;
* **demonstrations**, per expert style (``clean``, ``kinesthetic``): success rate (95 % Wilson
  interval) and the net in-hand change per demonstration (``T_to`` at the end against the
  start: translation mm, rotation deg; median and range);
* **open-loop tolerance**: ``--replays`` clean demonstrations are replayed open loop with a
  constant offset added to every commanded pose, sideways (world y) or tilted (about world y
  through the tool), on a grid; the table gives the success rate per offset and the smallest
  offset at which fewer than half succeed.

Usage::

    python -m benchmarks.physics_audit [--tasks peg usb ...] [--demos 40] [--resets 50]
                                       [--replays 8] [--quick] [--json FILE]
                                       [--physics NAME=VALUE ...]

``--physics`` audits a candidate physics (:mod:`benchmarks.physics_options`: MuJoCo solver
options such as ``noslip_iterations=5``, env keywords such as ``timestep=0.002``).
``--quick`` is a smoke run (few episodes and seeds). Prints Markdown tables.

Size: one benchmark script: each audit is a short function, kept beside the CLI that prints
them.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import mujoco
import numpy as np

from gromp_envs.cli_args import output_file
from gromp_envs.data.schema import EXPERT_STYLES

from .physics_options import PhysicsOptions, parse_physics
from .provenance import reports_provenance
from .runner import predict_actor, run_episode
from .stats import rate_interval

#: Offsets of the open-loop replay: sideways (m) and tilt (rad).
LATERAL_GRID = (0.0, 0.00025, 0.0005, 0.00075, 0.001, 0.0015, 0.002)
TILT_GRID = tuple(math.radians(a) for a in (0.0, 0.5, 1.0, 1.5, 2.0, 3.0))
#: Slip onset: in-hand travel (m) that counts as slipping, and the ramp time to 2 mu F (s).
ONSET_TRAVEL = 5e-4
RAMP_TIME = 10.0
#: Spring-back: how long the part slides past the slip load (s), whatever the timestep.
SLIDE_TIME = 0.02


def inhand_change(T0: np.ndarray, T1: np.ndarray) -> tuple[float, float]:
    """Translation (m) and rotation angle (rad) between two in-hand poses."""
    dp = float(np.linalg.norm(T1[:3, 3] - T0[:3, 3]))
    c = (np.trace(T0[:3, :3].T @ T1[:3, :3]) - 1.0) / 2.0
    return dp, math.acos(float(np.clip(c, -1.0, 1.0)))


def pad_fixture_force(u: Any) -> float:
    """Total normal force (N) between the gel pads and anything but the held part."""
    m, d = u.model, u.data
    pads = set(u.physics.pad_geoms.tolist())
    obj = u.physics.object_body
    total = 0.0
    buf = np.zeros(6)
    for i in range(d.ncon):
        g0, g1 = int(d.contact.geom[i, 0]), int(d.contact.geom[i, 1])
        for pad, other in ((g0, g1), (g1, g0)):
            if pad in pads and m.geom_bodyid[other] != obj and d.contact.exclude[i] == 0:
                mujoco.mj_contactForce(m, d, i, buf)
                total += float(buf[0])
    return total


def _hold(u: Any) -> np.ndarray:
    T = u.target_pose
    return np.concatenate([T[:3, 3], T[:3, 0], T[:3, 1]]).astype(np.float32)


def _contact_centroid(u: Any) -> np.ndarray:
    """Normal-force-weighted centroid (world) of the pads' contacts with the part."""
    m, d = u.model, u.data
    pads = set(u.physics.pad_geoms.tolist())
    pts, w = [], []
    buf = np.zeros(6)
    for i in range(d.ncon):
        g = (int(d.contact.geom[i, 0]), int(d.contact.geom[i, 1]))
        if g[0] in pads or g[1] in pads:
            mujoco.mj_contactForce(m, d, i, buf)
            pts.append(d.contact.pos[i].copy())
            w.append(max(float(buf[0]), 0.0))
    return np.average(np.asarray(pts), axis=0, weights=np.asarray(w))


class _Load:
    """An external force on the held part through the pads' contact centroid (moving with the
    tool), set each step through ``xfrc_applied``."""

    def __init__(self, u: Any) -> None:
        self.u = u
        self.body = u.physics.object_body
        self.offset = _contact_centroid(u) - u.physics.tool_pose()[:3, 3]

    def set(self, force: np.ndarray) -> None:
        d = self.u.data
        point = self.u.physics.tool_pose()[:3, 3] + self.offset
        d.xfrc_applied[self.body, :3] = force
        d.xfrc_applied[self.body, 3:] = np.cross(point - d.xipos[self.body], force)

    def clear(self) -> None:
        self.u.data.xfrc_applied[self.body] = 0.0


def slip_load(u: Any) -> float:
    """``2 mu F_grip`` (N): the pads' friction limit."""
    pad = int(u.physics.pad_geoms[0])
    return 2.0 * float(u.model.geom_friction[pad, 0]) * float(u.grip_force)


def _onset_target(u: Any, direction: np.ndarray) -> float:
    """Applied force along ``direction`` at which ``|F + m g| = 2 mu F_grip``."""
    mg = float(u.model.body_subtreemass[u.physics.object_body]) * 9.81
    g = np.array([0.0, 0.0, -mg])
    b, c = float(direction @ g), float(g @ g) - slip_load(u) ** 2
    return -b + math.sqrt(b * b - c)


def slip_onset(env: Any, axis: int, seed: int = 0) -> tuple[float, float]:
    """``(onset, expected)`` (N) of a slow force ramp along tool axis ``axis`` (1: y, 2: z)."""
    u = env.unwrapped  # (stepped directly: measurements outlast the TimeLimit)
    obs, info = u.reset(seed=seed)
    hold = _hold(u)
    direction = info["T_st"][:3, axis].copy()
    expected = _onset_target(u, direction)
    rate = slip_load(u) / RAMP_TIME * u.control_dt
    load = _Load(u)
    T0 = info["T_to"]
    onset = float("nan")
    for k in range(int(1.5 * RAMP_TIME / u.control_dt)):
        force = rate * (k + 1)
        load.set(force * direction)
        _, _, term, trunc, info = u.step(hold)
        if inhand_change(T0, info["T_to"])[0] > ONSET_TRAVEL or term or trunc:
            onset = force
            break
    load.clear()
    return onset, expected


def creep(env: Any, seconds: float, fraction: float, axis: int, seed: int) -> float:
    """In-hand drift (m) while holding still for ``seconds`` under ``fraction`` of the slip
    load along tool ``axis`` (after a 0.5 s ramp; ``fraction=0``: gravity only)."""
    u = env.unwrapped  # (stepped directly: an episode's 256 steps and more)
    obs, info = u.reset(seed=seed)
    hold = _hold(u)
    direction = info["T_st"][:3, axis].copy()
    force = fraction * _onset_target(u, direction)
    load = _Load(u)
    ramp = int(round(0.5 / u.control_dt)) if fraction > 0 else 0
    for k in range(ramp):
        load.set(force * (k + 1) / ramp * direction)
        _, _, _, _, info = u.step(hold)
    T0 = info["T_to"]
    for _ in range(int(round(seconds / u.control_dt))):
        if fraction > 0:
            load.set(force * direction)
        _, _, term, trunc, info = u.step(hold)
        if term or trunc:
            return float("inf")
    load.clear()
    return inhand_change(T0, info["T_to"])[0]


def _carried(u: Any, shear: np.ndarray) -> np.ndarray:
    """Tangential force (N) per pad that the gel's traction ``k d`` carries: ``(2, 2)``."""
    from gromp_envs.tactile.gel import CELL_AREA_MM2

    k = u.tactile.params.shear_stiffness_kpa_per_mm
    per = k * CELL_AREA_MM2 * 1e-3 * shear.reshape(4, -1).sum(axis=1)
    return per.reshape(2, 2)


def gel_response(
    env_id: str, mode: str, seed: int = 0, physics: PhysicsOptions | None = None
) -> dict[str, float]:
    """Shear against the pad load at rest and at 60 % of the slip load (along the fingers),
    and the spring-back after a load-unload cycle through gross slip.

    ``*_ratio``: the tangential force the gel's traction carries (``k d`` summed over the cells
    of the shear observation) over the share of MuJoCo's pad load that falls on the gel's active
    area (``visible``: the pressure map's total over the pads' normal force; the rest of the
    contact lies outside the 31.5 x 22.75 mm the camera sees). The cycle: 60 % of the slip load
    (``loaded``), then 1.05 times it for 20 ms so the part slides in the grasp (``slid_mm``), then
    no load for 0.3 s (``after_unload``).
    """
    from gromp_envs.tactile.gel import CELL_AREA_MM2

    env = (physics or PhysicsOptions()).make(env_id, tactile=mode)
    u = env.unwrapped
    obs, info = u.reset(seed=seed)
    hold = _hold(u)
    direction = info["T_st"][:3, 2].copy()
    full = _onset_target(u, direction)
    load = _Load(u)

    def ratio(o: dict) -> tuple[float, float]:
        pad = np.linalg.norm(u.tactile.tangential_load[:, :2])
        seen = float(u.tactile.pressure.astype(np.float64).sum()) * CELL_AREA_MM2 * 1e-3
        visible = min(seen / max(float(u.tactile.normal_force.sum()), 1e-12), 1.0)
        carried = float(np.linalg.norm(_carried(u, o["shear"])))
        return carried / max(visible * pad, 1e-12), visible

    rest_shear = float(np.abs(obs["shear"]).max())
    rest_ratio, _ = ratio(obs)
    for k in range(5):
        load.set(0.6 * full * min(1.0, (k + 1) / 3) * direction)
        obs, *_ = u.step(hold)
    (loaded_ratio, visible), loaded_shear = ratio(obs), float(np.abs(obs["shear"]).max())
    T0 = u.physics.inhand_pose()
    load.set(1.05 * full * direction)  # past the slip load: the part slides for 20 ms
    error = u._simulate(max(1, int(round(SLIDE_TIME / float(u.model.opt.timestep)))))
    slid = inhand_change(T0, u.physics.inhand_pose())[0]
    load.clear()
    after = float("nan")
    if error is None:
        for _ in range(3):
            obs, *_ = u.step(hold)
        after = float(np.abs(obs["shear"]).max())
    env.close()
    return {
        "rest_shear_mm": rest_shear,
        "rest_ratio": rest_ratio,
        "loaded_shear_mm": loaded_shear,
        "loaded_ratio": loaded_ratio,
        "visible_fraction": visible,
        "slid_mm": 1e3 * slid,
        "after_unload_mm": after,
        "spring_back_residual_mm": after - rest_shear,
    }


def reset_audit(env: Any, n: int, seed: int = 0) -> dict[str, float]:
    """Pad-fixture contact and settling over ``n`` handoffs."""
    u = env.unwrapped
    from gromp_policies.lie import inhand_se2_to_matrix

    sample = u._sample_inhand_se2
    sampled: list[np.ndarray] = []

    def record() -> np.ndarray:
        se2 = sample()
        sampled.append(se2)
        return se2

    u._sample_inhand_se2 = record
    touching, worst, dev_p, dev_r = 0, 0.0, 0.0, 0.0
    try:
        for k in range(n):
            _, info = env.reset(seed=seed + k)
            f = pad_fixture_force(u)
            touching += f > 0
            worst = max(worst, f)
            dp, dr = inhand_change(inhand_se2_to_matrix(sampled[-1]), info["T_to"])
            dev_p, dev_r = max(dev_p, dp), max(dev_r, dr)
    finally:
        del u._sample_inhand_se2
    return {
        "resets": n,
        "resets_touching": int(touching),
        "max_force_n": worst,
        "settle_mm": 1e3 * dev_p,
        "settle_deg": math.degrees(dev_r),
    }


@dataclass
class DemoStats:
    """Demonstrations of one expert style."""

    style: str
    episodes: int
    successes: int
    steps: int
    pad_fixture_steps: int
    shift_mm: list[float] = field(default_factory=list)
    turn_deg: list[float] = field(default_factory=list)
    seconds: float = 0.0


def demo_audit(env: Any, style: str, n: int, seed: int = 0) -> DemoStats:
    """Run ``n`` expert demonstrations (the collection's attempt seeds)."""
    from gromp_envs.data import attempt_seeds
    from gromp_envs.experts import make_expert

    u = env.unwrapped
    expert = make_expert(env, style=style)
    out = DemoStats(style, n, 0, 0, 0)
    t0 = time.perf_counter()
    for k in range(n):
        env_seed, expert_seed = attempt_seeds(seed, k)
        start: list = []

        def on_reset(obs: Any, info: dict, s: int = expert_seed, start: list = start) -> None:
            expert.reset(seed=s)
            start.append(info["T_to"])

        def on_step(*step: Any) -> None:
            out.pad_fixture_steps += pad_fixture_force(u) > 0

        ep = run_episode(
            env, predict_actor(expert), env_seed, on_reset=on_reset, on_step=on_step, judge=False
        )
        out.steps += ep.steps
        out.successes += ep.success
        dp, dr = inhand_change(start[0], ep.info["T_to"])
        out.shift_mm.append(1e3 * dp)
        out.turn_deg.append(math.degrees(dr))
    out.seconds = time.perf_counter() - t0
    return out


def _offset_pose9(a: np.ndarray, dy: float, tilt: float) -> np.ndarray:
    from gromp_policies.lie import matrix_to_pose9, pose9_to_matrix, so3_exp

    T = pose9_to_matrix(np.asarray(a, dtype=np.float64))
    T[:3, :3] = so3_exp([0.0, tilt, 0.0]) @ T[:3, :3]
    T[1, 3] += dy
    return matrix_to_pose9(T).astype(np.float32)


def replay_audit(
    env: Any, n: int, laterals=LATERAL_GRID, tilts=TILT_GRID, seed: int = 0
) -> dict[str, list[float]]:
    """Success rate of open-loop replays of ``n`` successful clean demos, per offset."""
    from gromp_envs.data import attempt_seeds
    from gromp_envs.experts import make_expert

    expert = make_expert(env)
    demos = []
    k = 0
    while len(demos) < n and k < 3 * n:
        env_seed, expert_seed = attempt_seeds(seed, k)
        k += 1
        actions: list = []
        ep = run_episode(
            env,
            predict_actor(expert),
            env_seed,
            on_reset=lambda obs, info, s=expert_seed: expert.reset(seed=s),
            on_step=lambda action, *rest, kept=actions: kept.append(action),
            judge=False,
        )
        if ep.success:
            demos.append((env_seed, actions))

    def rate(dy: float, tilt: float) -> float:
        wins = 0
        for env_seed, actions in demos:
            env.reset(seed=env_seed)
            ok = False
            for a in actions:
                _, _, term, trunc, info = env.step(_offset_pose9(a, dy, tilt))
                if term or trunc:
                    ok = bool(info["is_success"])
                    break
            else:
                ok = bool(env.unwrapped.check_success())
            wins += ok
        return wins / max(len(demos), 1)

    return {
        "replayed": len(demos),
        "lateral_m": list(laterals),
        "lateral_success": [rate(dy, 0.0) for dy in laterals],
        "tilt_rad": list(tilts),
        "tilt_success": [rate(0.0, t) for t in tilts],
    }


def first_failing(grid: list[float], success: list[float]) -> float:
    """Smallest grid value with a success rate below one half (``inf`` if none)."""
    return next((g for g, s in zip(grid, success) if s < 0.5), math.inf)


def audit_task(
    task: str,
    demos: int,
    resets: int,
    replays: int,
    seeds: int,
    physics: PhysicsOptions | None = None,
) -> dict[str, Any]:
    """Every measurement of the module docstring for one task (on a candidate ``physics``, the
    registered one by default)."""
    import gromp_envs  # noqa: F401
    from gromp_envs.data import get_task

    info = get_task(task)
    physics = physics or PhysicsOptions()
    env = physics.make(info.env_id, tactile="direct")
    u = env.unwrapped
    out: dict[str, Any] = {"task": info.name, "env_id": info.env_id, "physics": physics.label()}
    out["slip_load_n"] = slip_load(u)
    onset = {}
    for name, axis in (("fingers", 2), ("pads", 1)):
        got, want = slip_onset(env, axis)
        onset[name] = {"onset_n": got, "expected_n": want, "ratio": got / want}
    out["slip_onset"] = onset
    out["creep_gravity_mm"] = 1e3 * max(creep(env, 25.6, 0.0, 2, s) for s in range(seeds))
    out["creep_60pct_mm"] = 1e3 * max(
        creep(env, 10.0, 0.6, axis, s) for s in range(seeds) for axis in (1, 2)
    )
    out["gel"] = {
        mode: gel_response(info.env_id, mode, physics=physics) for mode in ("direct", "flow")
    }
    out["resets"] = reset_audit(env, resets)
    out["demos"] = {style: asdict(demo_audit(env, style, demos)) for style in EXPERT_STYLES}
    out["replay"] = replay_audit(env, replays) if replays > 0 else None
    env.close()
    return out


def _fmt_range(values: list[float]) -> str:
    a = np.asarray(values, dtype=float)
    return f"{np.median(a):.2f} [{a.min():.2f}, {a.max():.2f}]"


def physics_table(results: list[dict[str, Any]]) -> str:
    """Markdown table of the grasp, gel and handoff measurements."""
    head = (
        "| task | slip onset / 2 mu F: along fingers, along pads (2 mu F) | "
        "creep 25.6 s, gravity (mm) | creep 10 s at 60 % (mm) | "
        "gel load / visible pad load at rest, at 60 % (visible share): direct; flow | "
        "shear at 60 % -> slid -> unloaded (mm), direct; flow | "
        "resets with pad-fixture contact | settle from sampled pose (mm / deg) |"
    )
    rows = [head, "|" + "---|" * 8]
    for r in results:
        o, g, rs = r["slip_onset"], r["gel"], r["resets"]
        d, f = g["direct"], g["flow"]
        rows.append(
            f"| {r['task']} | {o['fingers']['ratio']:.2f}, {o['pads']['ratio']:.2f} "
            f"({r['slip_load_n']:.0f} N) | {r['creep_gravity_mm']:.4f} | "
            f"{r['creep_60pct_mm']:.4f} | {d['rest_ratio']:.2f}, {d['loaded_ratio']:.2f} "
            f"({d['visible_fraction']:.2f}); {f['rest_ratio']:.2f}, {f['loaded_ratio']:.2f} | "
            f"{d['loaded_shear_mm']:.2f} -> {d['slid_mm']:.2f} -> {d['after_unload_mm']:.3f} "
            f"(rest {d['rest_shear_mm']:.3f}); {f['loaded_shear_mm']:.2f} -> "
            f"{f['after_unload_mm']:.3f} (rest {f['rest_shear_mm']:.3f}) | "
            f"{rs['resets_touching']}/{rs['resets']} | {rs['settle_mm']:.3f} / "
            f"{rs['settle_deg']:.2f} |"
        )
    return "\n".join(rows)


def demo_table(results: list[dict[str, Any]]) -> str:
    """Markdown table of the demonstrations per expert style."""
    head = (
        "| task | style | success (95 % CI) | net in-hand shift (mm), median [min, max] | "
        "net in-hand turn (deg) | demo steps with pad-fixture contact |"
    )
    rows = [head, "|" + "---|" * 6]
    for r in results:
        for style, s in r["demos"].items():
            lo, hi = rate_interval(s["successes"], s["episodes"])
            rows.append(
                f"| {r['task']} | {style} | {s['successes']}/{s['episodes']} "
                f"({100 * lo:.0f}-{100 * hi:.0f} %) | {_fmt_range(s['shift_mm'])} | "
                f"{_fmt_range(s['turn_deg'])} | {s['pad_fixture_steps']}/{s['steps']} |"
            )
    return "\n".join(rows)


def replay_table(results: list[dict[str, Any]]) -> str:
    """Markdown table of the open-loop replay success per offset."""
    rows = []
    for r in results:
        rp = r["replay"]
        if rp is None:
            continue
        if not rows:
            lat = " ".join(f"{1e3 * v:g}" for v in rp["lateral_m"])
            tilt = " ".join(f"{math.degrees(v):g}" for v in rp["tilt_rad"])
            rows += [
                f"| task | demos | success at lateral {lat} mm | fails from (mm) | "
                f"success at tilt {tilt} deg | fails from (deg) |",
                "|" + "---|" * 6,
            ]
        lat_fail = first_failing(rp["lateral_m"], rp["lateral_success"])
        tilt_fail = first_failing(rp["tilt_rad"], rp["tilt_success"])
        lat_txt = (
            f"{1e3 * lat_fail:g}" if math.isfinite(lat_fail) else f"> {1e3 * rp['lateral_m'][-1]:g}"
        )
        tilt_txt = (
            f"{math.degrees(tilt_fail):g}"
            if math.isfinite(tilt_fail)
            else f"> {math.degrees(rp['tilt_rad'][-1]):g}"
        )
        rows.append(
            f"| {r['task']} | {rp['replayed']} | "
            + " ".join(f"{s:.2f}" for s in rp["lateral_success"])
            + f" | {lat_txt} | "
            + " ".join(f"{s:.2f}" for s in rp["tilt_success"])
            + f" | {tilt_txt} |"
        )
    return "\n".join(rows)


@reports_provenance
def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    from gromp_envs.data import TASKS

    p = argparse.ArgumentParser(
        prog="python -m benchmarks.physics_audit", description=__doc__.split("\n")[0]
    )
    p.add_argument("--tasks", nargs="+", choices=sorted(TASKS), default=list(TASKS))
    p.add_argument("--demos", type=int, default=40, help="demonstrations per expert style")
    p.add_argument("--resets", type=int, default=50, help="handoffs checked for pad contact")
    p.add_argument("--replays", type=int, default=8, help="clean demos replayed open loop")
    p.add_argument("--seeds", type=int, default=3, help="seeds of the creep measurements")
    p.add_argument("--quick", action="store_true", help="smoke run: few episodes and seeds")
    p.add_argument("--json", type=output_file, help="also write the results to this JSON file")
    p.add_argument(
        "--physics",
        nargs="+",
        default=(),
        metavar="NAME=VALUE",
        help="audit a candidate physics: MuJoCo options (noslip_iterations=5) or env keywords "
        "(timestep=0.002); see benchmarks.physics_options",
    )
    args = p.parse_args(argv)
    try:
        physics = parse_physics(args.physics)
    except ValueError as e:
        p.error(str(e))
    if args.quick:
        args.demos, args.resets, args.replays, args.seeds = 2, 3, 1, 1
    if min(args.demos, args.resets, args.seeds) < 1 or args.replays < 0:
        p.error("--demos, --resets and --seeds must be >= 1, --replays >= 0")
    if physics.env or physics.option:
        try:
            physics.check(TASKS[args.tasks[0]].env_id, tactile="direct")
        except ValueError as e:
            p.error(str(e))
    results = []
    t0 = time.perf_counter()
    for task in args.tasks:
        results.append(audit_task(task, args.demos, args.resets, args.replays, args.seeds, physics))
        print(f"# {task} done after {time.perf_counter() - t0:.0f} s", flush=True)
    print(f"\nphysics: {physics.label()}")
    print("\n## Grasp, gel and handoff\n")
    print(physics_table(results))
    print("\n## Demonstrations per expert style\n")
    print(demo_table(results))
    if args.replays > 0:
        print("\n## Open-loop replay of clean demonstrations with a constant offset\n")
        print(replay_table(results))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2, default=float)
    return results


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.physics_audit"))

"""Latency benchmarks of the policy-side pieces, in named sections.

Usage::

    python -m benchmarks.latency                      # every section
    python -m benchmarks.latency --section manifold   # one (repeatable: --section a --section b)
    python -m benchmarks.latency --list               # the registered sections
    python -m benchmarks.latency --quick              # fewer repeats (smoke test)
    python -m benchmarks.latency --strict             # exit 1 if a goal is missed

Every figure is the median over repeats of the per-call wall time, printed with its goal.

Adding a section
----------------
A section is a function ``fn(cfg: LatencyConfig) -> list[Measurement]`` registered with the
:func:`section` decorator. Either define it in this file below the "Sections" marker, or (to keep
heavy imports such as torch out of this module) in its own module listed in
:data:`PLUGIN_MODULES`, e.g. ``benchmarks/latency_diffusion.py``::

    from benchmarks.latency import LatencyConfig, Measurement, section, time_call

    @section("diffusion", "DiffusionPolicy.predict_action on one observation")
    def diffusion(cfg: LatencyConfig) -> list[Measurement]:
        import torch  # heavy imports inside the section function
        ...
        t = time_call(lambda: policy.predict_action(obs), cfg.repeats(20))
        return [Measurement("predict_action (1 obs)", t, goal_s=0.1)]

Plugin modules that do not exist (yet) are skipped; one that exists but fails to import raises.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import statistics
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .provenance import reports_provenance

#: Optional modules that register more sections on import (in this order).
PLUGIN_MODULES: tuple[str, ...] = (
    ".latency_diffusion",  # DiffusionPolicy inference (gromp_policies.diffusion)
)


@dataclass(frozen=True)
class LatencyConfig:
    """Settings shared by all sections."""

    quick: bool = False
    seed: int = 0

    def repeats(self, full: int) -> int:
        """Number of repeats: ``full``, or a few in ``--quick`` mode."""
        return max(3, full // 10) if self.quick else full


@dataclass(frozen=True)
class Timing:
    """Median wall-clock and CPU (process) seconds per call, and the fastest repeat's wall."""

    wall: float
    cpu: float
    wall_min: float


@dataclass(frozen=True)
class Measurement:
    """One benchmark figure: per-call timing and an optional goal (judged on wall time)."""

    name: str
    timing: Timing
    goal_s: float | None = None
    note: str = ""

    @property
    def seconds(self) -> float:
        return self.timing.wall

    @property
    def ok(self) -> bool | None:
        return None if self.goal_s is None else self.seconds <= self.goal_s


@dataclass(frozen=True)
class Section:
    name: str
    description: str
    fn: Callable[[LatencyConfig], list[Measurement]]


#: Registry of sections, filled by :func:`section`.
SECTIONS: dict[str, Section] = {}


def section(name: str, description: str):
    """Decorator registering ``fn(cfg) -> list[Measurement]`` as section ``name``."""

    def register(fn: Callable[[LatencyConfig], list[Measurement]]):
        if name in SECTIONS:
            raise ValueError(f"latency section {name!r} is registered twice")
        SECTIONS[name] = Section(name, description, fn)
        return fn

    return register


def time_call(fn: Callable[[], object], repeats: int, number: int = 1, warmup: int = 1) -> Timing:
    """Median over ``repeats`` of the mean time (s) of ``number`` calls of ``fn``.

    The median wall time is the figure judged against goals. The fastest repeat and the median
    process CPU time are reported next to it because on a shared machine the wall time also
    counts waiting for a core (CPU time includes BLAS helper threads, too).
    """
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(number):
            fn()
        wall.append((time.perf_counter() - t0) / number)
        cpu.append((time.process_time() - c0) / number)
    return Timing(statistics.median(wall), statistics.median(cpu), min(wall))


def _fmt(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:8.1f} us"
    if seconds < 1.0:
        return f"{seconds * 1e3:8.1f} ms"
    return f"{seconds:8.2f} s "


def load_plugins() -> None:
    """Import the existing :data:`PLUGIN_MODULES` so that they register their sections."""
    for mod in PLUGIN_MODULES:
        try:
            spec = importlib.util.find_spec(mod, __package__)
        except ModuleNotFoundError:
            spec = None
        if spec is not None:
            importlib.import_module(mod, __package__)


# =============================================================================================
# Sections (add new ones below, or in a plugin module; see the module docstring)
# =============================================================================================


@section("manifold", "TaskManifold: project one 8-pose chunk; fit 100 episodes x 256 poses")
def manifold_section(cfg: LatencyConfig) -> list[Measurement]:
    from gromp_policies.lie import matrix_to_pose9, object_pose, pose9_to_matrix, tool_pose
    from gromp_policies.manifold import PAPER, ManifoldPreconditionWarning, TaskManifold

    from .manifold_demo import synthetic_screw_episodes

    eps = synthetic_screw_episodes(100, 256, seed=cfg.seed)
    fit_s = time_call(lambda: TaskManifold.fit(eps), cfg.repeats(11))
    m = TaskManifold.fit(eps)
    chunk = eps[3][100:108]
    project_s = time_call(lambda: m.project(chunk, 2), cfg.repeats(201), number=50)

    # The wrapper's whole per-chunk path on pose9 actions (no env): pose9 -> T_st -> T_so ->
    # project -> T_st -> pose9.
    T_to = np.eye(4)
    T_to[:3, 3] = [0.0, 0.003, 0.02]
    actions = matrix_to_pose9(tool_pose(chunk, T_to))

    def pose9_path():
        T_so = object_pose(pose9_to_matrix(actions), T_to)
        return matrix_to_pose9(tool_pose(m.project(T_so, 2), T_to))

    path_s = time_call(pose9_path, cfg.repeats(201), number=50)
    # the paper's method (hard projection, no spin factoring, no held-out check): what the
    # goals were first set on; the default adds the tube, the spin factoring of these screw
    # motions and the coverage check's refits
    with warnings.catch_warnings():  # it warns that these motions spin: timed all the same
        warnings.simplefilter("ignore", ManifoldPreconditionWarning)
        paper = TaskManifold.fit(eps, tolerance=None, **PAPER)
        paper_fit_s = time_call(
            lambda: TaskManifold.fit(eps, tolerance=None, **PAPER), cfg.repeats(11)
        )
    paper_s = time_call(lambda: paper.project(chunk, 2), cfg.repeats(201), number=50)
    return [
        Measurement("project one 8-pose chunk (dim=2)", project_s, goal_s=50e-6),
        Measurement("  the paper's method", paper_s, goal_s=50e-6),
        Measurement("pose9 chunk path, 8 actions (dim=2)", path_s, note="wrapper math, no env"),
        Measurement("fit 100 episodes x 256 poses", fit_s, goal_s=100e-3),
        Measurement("  the paper's method", paper_fit_s, goal_s=100e-3),
    ]


@section(
    "inhand",
    "InHandPoseEstimator, one new frame per call, 1 thread: the default cnn + slip filter "
    "(cell-grid input) and the paper's VAE (26x36 input)",
)
def inhand_section(cfg: LatencyConfig) -> list[Measurement]:
    # Untrained weights: the cost does not depend on them. The filter runs with the slip branch
    # and the shear motion on, as a calibrated estimator does.
    import torch

    from gromp_policies.inhand import IHPConfig, InHandPoseEstimator, TargetNormalizer
    from gromp_policies.inhand.filter import FilterParams
    from gromp_policies.inhand.model import IN_CHANNELS, build_net

    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    out: list[Measurement] = []
    try:
        rng = np.random.default_rng(cfg.seed)
        for name, config in (("cnn", IHPConfig()), ("vae", IHPConfig.paper())):
            torch.manual_seed(cfg.seed)
            reference = np.zeros((IN_CHANNELS, *config.input_hw), np.float32)
            filt = FilterParams(
                prior_mean=(0.0, 0.0, 0.0),
                prior_std=(1e-3, 1e-3, 0.05),
                process_std=(1e-5, 1e-5, 1e-4),
                motion_gain=(1.0, 1.0, 1.0),
                slip_std=(1e-3, 1e-3, 0.05),
                slip_prob=0.01,
                slip_shear_gain=0.3,
            )
            est = InHandPoseEstimator(
                build_net(config),
                TargetNormalizer(np.zeros(3), np.ones(3)),
                reference,
                filter_params=filt,
            )
            imgs = rng.integers(0, 256, size=(2, 2, *config.image_shape), dtype=np.uint8)
            shear = rng.normal(0.0, 0.05, size=(2, 4, 13, 18)).astype(np.float32)
            frames = [{"tactile_rgb": imgs[k], "shear": shear[k]} for k in range(2)]
            count = [0]

            def call(est=est, frames=frames, count=count) -> None:
                count[0] += 1
                est(frames[count[0] % 2], {})  # a new frame every call: the cache never answers

            single = (imgs[0], shear[0] if config.use_shear else None)
            predict_s = time_call(
                lambda est=est, single=single: est.predict(*single),
                cfg.repeats(201),
                number=10,
                warmup=20,
            )
            call_s = time_call(call, cfg.repeats(201), number=10, warmup=20)
            out += [
                Measurement(f"IHP {name} predict (single frame)", predict_s, goal_s=2e-3),
                Measurement(f"IHP {name} estimator(obs, info) -> T_to", call_s, goal_s=2e-3),
            ]
    finally:
        torch.set_num_threads(prev)
    return out


# =============================================================================================
# Command line
# =============================================================================================


@reports_provenance
def main(argv: list[str] | None = None) -> int:
    load_plugins()
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.latency", description=__doc__.split("\n")[0]
    )
    parser.add_argument(
        "--section",
        action="append",
        choices=sorted(SECTIONS),
        help="section to run (repeatable; default: all)",
    )
    parser.add_argument("--list", action="store_true", help="list the sections and exit")
    parser.add_argument("--quick", action="store_true", help="few repeats (smoke test)")
    parser.add_argument("--strict", action="store_true", help="exit 1 if a goal is missed")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.list:
        for s in SECTIONS.values():
            print(f"{s.name:12s} {s.description}")
        return 0
    cfg = LatencyConfig(quick=args.quick, seed=args.seed)
    if hasattr(os, "getloadavg"):
        print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    missed = []
    for name in args.section or list(SECTIONS):
        sec = SECTIONS[name]
        print(f"== {name}: {sec.description}")
        for m in sec.fn(cfg):
            goal = f"goal <= {_fmt(m.goal_s).strip():>9s}" if m.goal_s is not None else " " * 18
            status = {True: "OK", False: "MISSED", None: ""}[m.ok]
            note = f"  ({m.note})" if m.note else ""
            t = m.timing
            spread = f"(min {_fmt(t.wall_min).strip()}, cpu {_fmt(t.cpu).strip()})"
            print(f"  {m.name:38s} median {_fmt(t.wall)} {spread}  {goal}  {status}{note}")
            if m.ok is False:
                missed.append(f"{name}: {m.name}")
    if missed:
        print("goals missed: " + "; ".join(missed))
    return 1 if (missed and args.strict) else 0


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    # Run through the canonical module so that plugins register into the same SECTIONS.
    canonical = importlib.import_module(__spec__.name)
    sys.exit(run_cli(canonical.main, prog="python -m benchmarks.latency"))

"""Throughput of the simulated tactile sensor, per control step (both fingers).

Runs the two-pad test scene (``gromp_envs/assets/tactile_test/two_pads.xml``) through a scripted
load cycle (a push along the gel plane and a twist, below the slip load) and times
:meth:`TactileSensor.update` alone (physics excluded), in
``direct`` and ``flow`` mode, each without and with RGB images, plus the flow-mode stages.

Usage::

    python -m benchmarks.tactile_throughput [--steps 400] [--repeats 5] [--cv-threads 1]
"""

from __future__ import annotations

import argparse
import sys
import time

import cv2
import numpy as np

from gromp_envs.cli_args import positive_int
from gromp_envs.tactile import TactileSensor
from gromp_envs.tactile.scene import PressScene
from gromp_envs.tactile.sensor import FLOW_BINNING, opencv_threads

from .provenance import reports_provenance


def _trajectory(steps: int) -> list[tuple[float, float, float]]:
    """Loads ``(fy, fz, tx)`` (N, N, N m) on the held box: a slow push-and-twist cycle."""
    s = np.linspace(0.0, 1.0, steps)
    return [
        (8.0 * np.sin(2 * np.pi * a), 4.0 * np.sin(4 * np.pi * a), 0.03 * np.sin(2 * np.pi * a))
        for a in s
    ]


def _min_time(fn, repeats: int) -> tuple[float, float]:
    """Best wall-clock and best process-CPU time (s) of ``fn`` over ``repeats`` runs.

    CPU time counts every thread of the process (OpenCV's too) and is robust to other jobs on a
    shared machine; wall-clock time is what a single-process rollout sees.
    """
    wall = cpu = np.inf
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - w0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def time_update(mode: str, render_images: bool, steps: int, repeats: int) -> tuple[float, float]:
    """Best-of-``repeats`` (wall, CPU) time (s) per ``TactileSensor.update`` over ``steps``.

    The scene is simulated live (one ``MjData``, as in an env); only the sensor calls are timed.
    """
    wall = cpu = np.inf
    for _ in range(repeats):
        scene = PressScene()
        scene.step(20)
        sensor = TactileSensor(scene.model, mode=mode, render_images=render_images)
        sensor.reset(scene.data)
        w = c = 0.0
        for fy, fz, tx in _trajectory(steps):
            scene.push(fy, fz, tx)
            scene.step(1)
            w0, c0 = time.perf_counter(), time.process_time()
            sensor.update(scene.data)
            w += time.perf_counter() - w0
            c += time.process_time() - c0
        wall, cpu = min(wall, w), min(cpu, c)
    return wall / steps, cpu / steps


def time_stages(steps: int, repeats: int) -> dict[str, tuple[float, float]]:
    """Per-step (wall, CPU) time (s) of the flow-mode stages, both fingers."""
    scene = PressScene()
    scene.step(20)
    scene.push(8.0, 0.0, 0.02)
    scene.step(2)
    sensor = TactileSensor(scene.model, mode="flow")
    sensor.reset(scene.data)
    sensor.update(scene.data)
    d = scene.data
    field, pressure = sensor._field, sensor._pressure
    direct = TactileSensor(scene.model, mode="direct")
    direct.reset(d)

    def contacts() -> None:  # the compiled update: contacts, pressure, gel displacement
        for _ in range(steps):
            direct.update(d)

    def render_gray() -> None:
        for _ in range(steps):
            for k in range(2):
                sensor._renderers[k].render_gray(field[k], pressure[k], FLOW_BINNING)

    def render_rgb() -> None:
        for _ in range(steps):
            for k in range(2):
                sensor._renderers[k].render(field[k], pressure[k])

    renderers = sensor._renderers
    grays = [renderers[k].render_gray(field[k], pressure[k], FLOW_BINNING) for k in range(2)]

    def flow() -> None:
        for _ in range(steps):
            for k in range(2):
                sensor._flows[k].shear(grays[k])

    stages = {
        "contacts, pressure, gel displacement": contacts,
        "binned grey frames (2)": render_gray,
        "optical flow + pooling (2)": flow,
        "RGB images, if observed (2)": render_rgb,
    }
    out = {}
    for name, fn in stages.items():
        with opencv_threads(sensor.cv_threads):  # as inside TactileSensor.update
            wall, cpu = _min_time(fn, repeats)
        out[name] = (wall / steps, cpu / steps)
    return out


@reports_provenance
def main(argv: list[str] | None = None) -> None:
    """Print the per-step timings."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=positive_int, default=400, help="control steps per repeat")
    parser.add_argument("--repeats", type=positive_int, default=5, help="best of this many repeats")
    parser.add_argument(
        "--cv-threads",
        type=int,
        default=None,
        help="cv2.setNumThreads outside the sensor (default: OpenCV's; the sensor itself "
        "runs with its cv_threads, by default OpenCV's own setting)",
    )
    args = parser.parse_args(argv)
    if args.cv_threads is not None:
        cv2.setNumThreads(args.cv_threads)
    print(
        f"TactileSensor.update per control step (both fingers), best of {args.repeats}, "
        f"OpenCV threads: {cv2.getNumThreads()}"
    )
    print(f"  {'':16s} {'wall ms':>8s} {'CPU ms':>8s}")
    for mode, imgs in (("direct", False), ("direct", True), ("flow", False), ("flow", True)):
        wall, cpu = time_update(mode, imgs, args.steps, args.repeats)
        label = f"{mode}{' + images' if imgs else ''}"
        print(f"  {label:16s} {wall * 1e3:8.3f} {cpu * 1e3:8.3f}")
    print("flow-mode stages per control step:")
    for name, (wall, cpu) in time_stages(max(args.steps // 4, 1), args.repeats).items():
        print(f"  {name:28s} {wall * 1e3:8.3f} {cpu * 1e3:8.3f}")


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.tactile_throughput"))

"""Scripted expert for ``gromp_envs/NutThreading-v1``."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from gromp_envs.experts.base import ObjectPathExpert, Waypoint, so3_exp


def align_axis(R: NDArray[np.float64], axis: NDArray[np.float64]) -> NDArray[np.float64]:
    """Smallest rotation of ``R`` that makes its z column parallel to ``+-axis`` (same sign)."""
    z = R[:, 2]
    target = axis if float(z @ axis) >= 0 else -axis
    v = np.cross(z, target)
    s, c = float(np.linalg.norm(v)), float(np.clip(z @ target, -1.0, 1.0))
    if s < 1e-12:
        return R.copy()
    return so3_exp(v / s * math.atan2(s, c)) @ R


class NutThreadingExpert(ObjectPathExpert):
    """Human-like nut threading: centre the nut over the bolt, set it on, screw it down.

    ``style="clean"``: the nut is brought coaxial with the bolt (tilt removed, a random small
    detour on the way), lowered onto the thread start, then turned clockwise (seen from above)
    in 60-degree steps at a random pace while pressing lightly along the bolt axis: the axial
    command stays a fraction of a millimetre below the nut's *actual* height, so the thread, not
    the plan, sets the descent - like a person letting the nut find the thread. The thread's
    torque spins the nut about its axis in the grasp as it is screwed (about 10 deg per demo).

    ``style="kinesthetic"``: the nut is set down 1.0-1.8 mm off the bolt axis, in the finger
    plane, so it lands on the bolt's end (*touch*), pressed on with about 1.1 times the grasp's
    slip load until it has slid 0.5-1 mm up into the grasp (*press*), dragged across the
    bolt's end towards the axis under a lighter press until it drops onto the thread (*push
    along*), made coaxial again with the shifted grasp (*correct*) and screwed down as in the
    clean style.
    """

    name = "nut-threading-expert"
    version = 1
    #: Axial press while screwing (m below the nut's actual height).
    PRESS = 4e-4
    #: Turn of one screwing waypoint (rad).
    TURN_STEP = math.pi / 3.0

    def plan(self) -> list[Waypoint]:
        plan = self._clean_plan()
        if self.style != "kinesthetic":
            return plan
        # replace the approach ("above", "seat") by touch, press, push along, correct
        i = next(k for k, wp in enumerate(plan) if wp.tag == "above")
        return plan[:i] + self._kinesthetic_approach() + plan[i + 2 :]

    def _kinesthetic_approach(self) -> list[Waypoint]:
        rng = self.rng
        axis, top, R0 = self._axis, self._top, self._R0
        half = 0.5 * self.task.thread.nut_thickness
        side = np.cross(axis, R0[:, 0])  # in the finger plane, across the axis
        side /= max(float(np.linalg.norm(side)), 1e-9)
        off = side * rng.uniform(0.001, 0.0018) * (1.0 if rng.random() < 0.5 else -1.0)
        press = self.press_depth()
        slip = rng.uniform(0.0005, 0.001)

        def on_axis(bottom_above_top: float, lateral=None) -> NDArray[np.float64]:
            T = np.eye(4)
            T[:3, :3] = R0
            T[:3, 3] = top + (bottom_above_top + half) * axis
            if lateral is not None:
                T[:3, 3] += lateral
            return T

        return [
            Waypoint(on_axis(rng.uniform(0.0015, 0.003), off), 0.002, 0.02, tol_lin=3e-4,
                     tol_ang=0.01, max_steps=20, tag="above_off", track_gain=0.3),
            Waypoint(on_axis(-0.0005, off), 0.001, 0.01, tol_lin=3e-4, tol_ang=0.02,
                     max_steps=6, tag="touch", tremor=0.3),
            Waypoint(on_axis(-0.0005 - press, off), 0.001, 0.01, max_steps=15, tag="press",
                     tremor=0.0, until_slip=(slip, math.radians(3.0))),
            Waypoint(on_axis(-0.0005 - 0.15 * press, 0.1 * off), 0.0005, 0.01, tol_lin=1.0,
                     tol_ang=1.0, max_steps=6, tag="push", tremor=0.0),
            Waypoint(on_axis(0.0), 0.001, 0.01, tol_lin=3e-4, tol_ang=0.008, max_steps=10,
                     tag="seat", track_gain=0.3, tremor=0.0),
        ]  # fmt: skip

    def _clean_plan(self) -> list[Waypoint]:
        u = self.task
        rng = self.rng
        T_sb = np.asarray(u.T_sb)
        axis = T_sb[:3, 2]
        g = u.thread
        top = T_sb[:3, 3] + g.bolt_thread_top * axis
        half = 0.5 * g.nut_thickness
        T_so = self.object_pose()
        R0 = align_axis(T_so[:3, :3], axis)
        self._axis, self._top, self._R0 = axis, top, R0

        def on_axis(bottom_above_top: float, R=R0, lateral=None) -> NDArray[np.float64]:
            T = np.eye(4)
            T[:3, :3] = R
            T[:3, 3] = top + (bottom_above_top + half) * axis
            if lateral is not None:
                T[:3, 3] += lateral
            return T

        pace = rng.uniform(0.7, 1.3)
        height_now = float((T_so[:3, 3] - top) @ axis) - half
        lat = rng.normal(0.0, 1.0, 3)
        lat -= (lat @ axis) * axis
        lat *= rng.uniform(0.0, 0.002) / max(np.linalg.norm(lat), 1e-9)
        plan = [
            Waypoint(
                on_axis(max(height_now, 0.004) + rng.uniform(0.001, 0.004), lateral=lat),
                0.003 * pace,
                0.02 * pace,
                tol_lin=0.002,
                tol_ang=0.03,
                max_steps=8,
                tag="detour",
                track_gain=0.2,
            ),
            Waypoint(
                on_axis(rng.uniform(0.0015, 0.003)),
                0.002 * pace,
                0.02 * pace,
                tol_lin=2e-4,
                tol_ang=0.006,
                hold=int(rng.integers(0, 3)),
                max_steps=25,
                tag="above",
                track_gain=0.3,
            ),
            Waypoint(
                on_axis(0.0),
                0.001 * pace,
                0.01,
                tol_lin=3e-4,
                tol_ang=0.008,
                max_steps=10,
                tag="seat",
                track_gain=0.3,
                tremor=0.2,
            ),
        ]
        turn_speed = math.radians(rng.uniform(12.0, 24.0))  # rad per control step
        R = R0
        for _ in range(30):  # 5 turns of budget; success ends the episode long before
            R = so3_exp(-self.TURN_STEP * axis) @ R
            plan.append(
                Waypoint(
                    on_axis(0.0, R=R),
                    0.002,
                    turn_speed,
                    tol_lin=1.0,
                    tol_ang=0.35,
                    max_steps=6,
                    tag="screw",
                    track_gain=0.0,
                    tremor=0.0,
                )
            )
        return plan

    def shape_command(self, wp: Waypoint, T_cmd: NDArray, T_so: NDArray) -> NDArray:
        if wp.tag not in ("screw", "seat"):
            return T_cmd
        out = T_cmd.copy()
        axis = self._axis
        # lateral: stay on the bolt axis; axial: a light press below the actual height
        rel = out[:3, 3] - self._top
        lateral = rel - (rel @ axis) * axis
        actual = float((T_so[:3, 3] - self._top) @ axis)
        target_axial = min(float(rel @ axis), actual - self.PRESS)
        if wp.tag == "seat":
            target_axial = max(target_axial, float(rel @ axis) - self.PRESS)
        out[:3, 3] = self._top + lateral + target_axial * axis
        return out

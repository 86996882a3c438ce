"""Scripted expert for ``gromp_envs/PegInsertion-v1``."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from gromp_envs.experts.base import ObjectPathExpert, Waypoint, so3_exp, so3_log

#: Symmetry of the hexagonal peg about its axis (rad).
HEX_SYMMETRY = math.pi / 3.0


def hex_goal_rotation(R_so: NDArray[np.float64], R_hole: NDArray[np.float64]) -> NDArray:
    """Peg orientation in the hole closest to ``R_so``: axis (object z) down the hole axis,
    flats (object x) on one of the six flat directions of the hole."""
    R_rel = R_hole.T @ R_so
    yaw = math.atan2(R_rel[1, 0], R_rel[0, 0])
    psi = round(yaw / HEX_SYMMETRY) * HEX_SYMMETRY
    return R_hole @ so3_exp([0.0, 0.0, psi]) @ np.diag([1.0, -1.0, -1.0])


class PegInsertionExpert(ObjectPathExpert):
    """Human-like peg insertion: swing over the hole, line up, let it in, push to the bottom.

    ``style="clean"``: plan of the peg's pose (the tool follows through the current grasp): a
    detour waypoint (random lateral offset and height) on the way to a pre-insertion pose a few
    millimetres above the mouth with the peg upright and its flats turned to the nearest hole
    flats, a slow approach to the mouth, then the insertion at a random speed to a random depth;
    the env's release test succeeds once the peg is in.

    ``style="kinesthetic"``: the peg comes down upright but 1.5-3 mm off the axis, in the finger
    plane, so its tip lands on the collar's rim (*touch*); it is pressed onto the rim with about
    1.1 times the grasp's slip load until it has slid 1.2-2.5 mm up into the grasp (*press*);
    the tip is then dragged across the rim towards the axis under a lighter press until it drops
    into the chamfered mouth (*push along*: the rim's friction turns the peg in the grasp), the
    peg is set upright on the axis again with the shifted grasp (*correct*) and inserted as in
    the clean style.
    """

    name = "peg-insertion-expert"
    version = 1

    def plan(self) -> list[Waypoint]:
        if self.style == "kinesthetic":
            return self._kinesthetic_plan()
        return self._clean_plan()

    def _geometry(self):
        u = self.task
        T_so = self.object_pose()
        T_hole = u.physics.site_pose("hole_mouth")
        T_hole[:3, :3] = u.physics.body_pose("collar")[:3, :3]
        up = T_hole[:3, 2]
        half = 0.5 * float(u.peg_length)
        R_goal = hex_goal_rotation(T_so[:3, :3], T_hole[:3, :3])

        def tip_at(height: float, lateral: NDArray | None = None, R=R_goal) -> NDArray:
            """Object pose whose tip is ``height`` above the mouth centre (+ lateral offset)."""
            T = np.eye(4)
            T[:3, :3] = R
            tip = T_hole[:3, 3] + height * up
            if lateral is not None:
                tip = tip + lateral
            T[:3, 3] = tip - R[:, 2] * half
            return T

        tip_now = T_so[:3, 3] + T_so[:3, 2] * half
        height_now = float(np.dot(tip_now - T_hole[:3, 3], up))
        return T_so, T_hole, up, R_goal, tip_at, tip_now, height_now

    def _kinesthetic_plan(self) -> list[Waypoint]:
        u = self.task
        rng = self.rng
        T_so, T_hole, up, R_goal, tip_at, tip_now, height_now = self._geometry()
        speed = rng.uniform(0.6, 1.4)
        # Land the tip off the axis along the finger plane (the peg's y axis, horizontal when
        # upright): the rim pushes it up the grasp and the drag turns it about the pad normal.
        side = R_goal[:, 1] * (1.0 if rng.random() < 0.5 else -1.0)
        off = side * rng.uniform(0.0015, 0.003)
        press = self.press_depth()
        slip = rng.uniform(0.0012, 0.0025)
        pre_h = rng.uniform(0.002, 0.004)
        depth = rng.uniform(0.008, 0.02)
        R_mid = so3_exp(0.5 * so3_log(R_goal @ T_so[:3, :3].T)) @ T_so[:3, :3]
        mid_h = max(height_now, 0.008) + rng.uniform(0.0, 0.008)
        return [
            Waypoint(tip_at(mid_h, 0.5 * off, R_mid), 0.004 * speed, 0.03 * speed,
                     tol_lin=0.003, tol_ang=0.05, max_steps=10, tag="detour"),
            Waypoint(tip_at(pre_h, off), 0.003 * speed, 0.02 * speed, tol_lin=3e-4,
                     tol_ang=0.01, max_steps=20, tag="above", track_gain=0.3),
            # touch: down onto the rim, then press until the peg has slid in the grasp
            Waypoint(tip_at(0.0, off), 0.0015 * speed, 0.01, tol_lin=3e-4, tol_ang=0.02,
                     max_steps=8, tag="touch", tremor=0.3),
            Waypoint(tip_at(-press, off), 0.002, 0.01, max_steps=15, tag="press",
                     tremor=0.0, until_slip=(slip, math.inf)),
            # push along the rim towards the axis under a lighter press, until the tip drops in
            Waypoint(tip_at(-0.5 * press, 0.1 * off), 0.0006 * speed, 0.01, tol_lin=1.0,
                     tol_ang=1.0, max_steps=6, tag="push", tremor=0.0),
            # correct: upright on the axis, just inside the mouth, with the shifted grasp
            Waypoint(tip_at(-0.0015), 0.0008, 0.01, tol_lin=1.5e-4, tol_ang=0.006,
                     hold=int(rng.integers(0, 2)), max_steps=20, tag="correct", track_gain=0.3,
                     tremor=0.0),
            Waypoint(tip_at(-depth), 0.0015 * speed, 0.01, tol_lin=5e-4, tol_ang=0.01,
                     max_steps=30, tag="insert", track_gain=0.15, tremor=0.0),
            Waypoint(tip_at(-float(u.hole_depth)), 0.001, 0.01, tol_lin=5e-4, tol_ang=0.01,
                     max_steps=None, tag="bottom", track_gain=0.1, tremor=0.0),
        ]  # fmt: skip

    def _clean_plan(self) -> list[Waypoint]:
        u = self.task
        rng = self.rng
        T_so = self.object_pose()
        T_hole = u.physics.site_pose("hole_mouth")
        T_hole[:3, :3] = u.physics.body_pose("collar")[:3, :3]
        up = T_hole[:3, 2]
        half = 0.5 * float(u.peg_length)
        R_goal = hex_goal_rotation(T_so[:3, :3], T_hole[:3, :3])

        def tip_at(height: float, lateral: NDArray | None = None, R=R_goal) -> NDArray:
            """Object pose whose tip is ``height`` above the mouth centre (+ lateral offset)."""
            T = np.eye(4)
            T[:3, :3] = R
            tip = T_hole[:3, 3] + height * up
            if lateral is not None:
                tip = tip + lateral
            T[:3, 3] = tip - R[:, 2] * half
            return T

        speed = rng.uniform(0.6, 1.4)  # this demonstrator's pace
        tip_now = T_so[:3, 3] + T_so[:3, 2] * half
        height_now = float(np.dot(tip_now - T_hole[:3, 3], up))
        # Detour: halfway over, sideways by a few mm, never lower than 8 mm above the mouth.
        mid_lat = 0.5 * (tip_now - T_hole[:3, 3])
        mid_lat -= np.dot(mid_lat, up) * up
        side = np.cross(up, mid_lat if np.linalg.norm(mid_lat) > 1e-4 else [1.0, 0.0, 0.0])
        side /= max(np.linalg.norm(side), 1e-9)
        mid_lat = mid_lat + rng.uniform(-0.006, 0.006) * side
        mid_h = max(height_now, 0.008) + rng.uniform(0.0, 0.008)
        R_mid = so3_exp(0.5 * so3_log(R_goal @ T_so[:3, :3].T)) @ T_so[:3, :3]
        pre_h = rng.uniform(0.004, 0.009)
        depth = rng.uniform(0.008, 0.02)
        return [
            Waypoint(
                tip_at(mid_h, mid_lat, R_mid),
                0.004 * speed,
                0.03 * speed,
                tol_lin=0.003,
                tol_ang=0.05,
                max_steps=10,
                tag="detour",
            ),
            Waypoint(
                tip_at(pre_h),
                0.003 * speed,
                0.02 * speed,
                tol_lin=2e-4,
                tol_ang=0.006,
                hold=int(rng.integers(0, 3)),
                max_steps=25,
                tag="pre",
                track_gain=0.3,
            ),
            Waypoint(
                tip_at(0.0005),
                0.0012 * speed,
                0.01,
                tol_lin=1.2e-4,
                tol_ang=0.005,
                hold=int(rng.integers(0, 2)),
                max_steps=20,
                tag="mouth",
                track_gain=0.3,
                tremor=0.2,
            ),
            Waypoint(
                tip_at(-depth),
                0.0015 * speed,
                0.01,
                tol_lin=5e-4,
                tol_ang=0.01,
                max_steps=30,
                tag="insert",
                track_gain=0.15,
                tremor=0.0,
            ),
            Waypoint(
                tip_at(-float(u.hole_depth)),
                0.001,
                0.01,
                tol_lin=5e-4,
                tol_ang=0.01,
                max_steps=None,
                tag="bottom",
                track_gain=0.1,
                tremor=0.0,
            ),
        ]

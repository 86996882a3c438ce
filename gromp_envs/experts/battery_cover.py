"""Scripted expert for ``gromp_envs/BatteryCover-v1``."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from gromp_envs.experts.base import ObjectPathExpert, Waypoint
from gromp_envs.geometry import se3_inv

#: Site of the cover's closed pose on the remote body (see ``assets/battery_cover``).
SEAT_SITE = "battery_seat"


class BatteryCoverExpert(ObjectPathExpert):
    """Human-like battery cover placement: line the cover up behind its slot, set it on the
    rails, slide it shut.

    ``style="clean"``: the cover (planned in its seat frame: x the closing direction, z up) is
    squared up with the remote on a small random detour above and behind the body, lowered onto
    the rail ledges 45.7-46.4 mm behind its closed pose (front edge just behind the block), then
    slid forward at a random pace; the env's straight sliding primitive closes and latches it
    once the cover sits on the rails near its seat, aligned.

    ``style="kinesthetic"``: the cover is set down on the rail ledges as above (*touch*) and
    pressed onto them with about 1.1 times the grasp's slip load until it has slid 1.0-2.0 mm up
    into the grasp (*press*); it is then pushed along the rails into the grooves under a lighter
    press, the rails' friction pitching it in the grasp (*push along*), lifted back to the rail
    height and levelled with the shifted grasp (*correct*) and slid shut.
    """

    name = "battery-cover-expert"
    version = 1

    def plan(self) -> list[Waypoint]:
        if self.style == "kinesthetic":
            return self._kinesthetic_plan()
        return self._clean_plan()

    def _kinesthetic_plan(self) -> list[Waypoint]:
        u = self.task
        rng = self.rng
        T_s_seat = u.physics.site_pose(SEAT_SITE)
        st = u.seat_state()
        T_cover_o = se3_inv(cover_in_object())

        def at(x: float, y: float = 0.0, z: float = 0.0) -> NDArray[np.float64]:
            T = T_s_seat.copy()
            T[:3, 3] = T_s_seat[:3, 3] + T_s_seat[:3, :3] @ np.array([x, y, z])
            return T @ T_cover_o

        pace = rng.uniform(0.7, 1.3)
        back_now = float(st.offset[0])
        x_line = -rng.uniform(0.0457, 0.0464)
        press = self.press_depth()
        slip = rng.uniform(0.001, 0.002)
        x_push = x_line + rng.uniform(0.012, 0.02)
        return [
            Waypoint(at(min(back_now, -0.050) - rng.uniform(0.0, 0.004), rng.uniform(-0.002, 0.002),
                        max(float(st.offset[2]), 0.005) + rng.uniform(0.0, 0.003)),
                     0.004 * pace, 0.02 * pace, tol_lin=0.002, tol_ang=0.04, max_steps=8,
                     tag="detour", track_gain=0.2),
            Waypoint(at(x_line, 0.0, rng.uniform(0.0015, 0.0025)), 0.002 * pace, 0.015 * pace,
                     tol_lin=1.5e-4, tol_ang=0.006, max_steps=25, tag="behind", track_gain=0.3),
            # touch down on the rail ledges, then press until the cover slides up the grasp
            Waypoint(at(x_line, 0.0, 0.0001), 0.0008 * pace, 0.01, tol_lin=1.5e-4,
                     tol_ang=0.006, max_steps=10, tag="touch", track_gain=0.3, tremor=0.2),
            Waypoint(at(x_line, 0.0, -press), 0.002, 0.01, max_steps=15, tag="press",
                     tremor=0.0, until_slip=(slip, math.inf)),
            # push along the rails into the grooves under a lighter press
            Waypoint(at(x_push, 0.0, -0.4 * press), 0.0015 * pace, 0.01, tol_lin=1.0,
                     tol_ang=1.0, max_steps=4, tag="push", tremor=0.0),
            # correct: back at the rail height, level, with the shifted grasp
            Waypoint(at(x_push, 0.0, 0.0001), 0.001, 0.01, tol_lin=1.5e-4, tol_ang=0.006,
                     max_steps=15, tag="correct", track_gain=0.3, tremor=0.0),
            Waypoint(at(0.0, 0.0, 0.0001), 0.003 * pace, 0.01, tol_lin=3e-4, tol_ang=0.01,
                     max_steps=None, tag="slide", track_gain=0.15, tremor=0.0),
        ]  # fmt: skip

    def _clean_plan(self) -> list[Waypoint]:
        u = self.task
        rng = self.rng
        T_s_seat = u.physics.site_pose(SEAT_SITE)
        st = u.seat_state()
        T_cover_o = se3_inv(cover_in_object())

        def at(x: float, y: float = 0.0, z: float = 0.0) -> NDArray[np.float64]:
            """Object pose with the cover at offset (x, y, z) from its closed pose, square."""
            T = T_s_seat.copy()
            T[:3, 3] = T_s_seat[:3, 3] + T_s_seat[:3, :3] @ np.array([x, y, z])
            return T @ T_cover_o

        pace = rng.uniform(0.7, 1.3)
        back_now = float(st.offset[0])
        # The skirts clear the compartment block only from behind: the cover goes down onto the
        # rail ledges with its front edge just behind the block's lead-ins (x <= -45 mm), inside
        # the env's rail line (x > -47 mm), then slides shut.
        x_line = -rng.uniform(0.0457, 0.0464)
        return [
            Waypoint(
                at(
                    min(back_now, -0.050) - rng.uniform(0.0, 0.004),
                    rng.uniform(-0.002, 0.002),
                    max(float(st.offset[2]), 0.005) + rng.uniform(0.0, 0.003),
                ),
                0.004 * pace,
                0.02 * pace,
                tol_lin=0.002,
                tol_ang=0.04,
                max_steps=8,
                tag="detour",
                track_gain=0.2,
            ),
            Waypoint(
                at(x_line, 0.0, rng.uniform(0.0015, 0.0025)),
                0.002 * pace,
                0.015 * pace,
                tol_lin=1.5e-4,
                tol_ang=0.006,
                hold=int(rng.integers(0, 3)),
                max_steps=25,
                tag="behind",
                track_gain=0.3,
            ),
            Waypoint(
                at(x_line, 0.0, 0.0001),
                0.0008 * pace,
                0.01,
                tol_lin=1.5e-4,
                tol_ang=0.006,
                max_steps=20,
                tag="lower",
                track_gain=0.3,
                tremor=0.2,
            ),
            Waypoint(
                at(0.0, 0.0, 0.0001),
                0.003 * pace,
                0.01,
                tol_lin=3e-4,
                tol_ang=0.01,
                max_steps=None,
                tag="slide",
                track_gain=0.15,
                tremor=0.0,
            ),
        ]


def cover_in_object() -> NDArray[np.float64]:
    """Pose ``T_o_cover`` of the cover frame (x closing direction, z up when seated) in the
    object frame: the object frame turned by the task's nominal grasp rotation."""
    from gromp_envs.core.primitives import GRASP_ROT

    T = np.eye(4)
    T[:3, :3] = np.asarray(GRASP_ROT).T
    return T

"""Scripted expert for ``gromp_envs/USBInsertion-v1``."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from gromp_envs.experts.base import ObjectPathExpert, Waypoint
from gromp_envs.geometry import se3_inv

#: Sites of the plug mouth and of the receptacle face (see ``assets/usb_insertion``).
MOUTH_SITE = "usb_plug_mouth"
FACE_SITE = "usb_receptacle_face"


def face_pose_at_depth(T_s_mouth: NDArray[np.float64], depth: float) -> NDArray[np.float64]:
    """Receptacle face pose on the plug axis, ``depth`` behind the mouth (negative: in front),
    upright (face x = -mouth x, face z = mouth z)."""
    T = np.eye(4)
    T[:3, :3] = T_s_mouth[:3, :3] @ np.diag([-1.0, -1.0, 1.0])
    T[:3, 3] = T_s_mouth[:3, 3] - depth * T_s_mouth[:3, 0]
    return T


class USBInsertionExpert(ObjectPathExpert):
    """Human-like USB insertion: bring the receptacle in front of the plug, line it up, push on.

    ``style="clean"``: the receptacle's face is steered (through the current grasp) to a detour
    point in front of the plug, then to a pre-insertion pose 2-4 mm in front of the mouth,
    exactly on the axis and upright, then slowly onto the plug to a random depth; the env's
    straight insertion primitive completes the mating once the plug is engaged.

    ``style="kinesthetic"``: the face comes at the plug 1.1-1.6 mm too high or too low (in the
    finger plane), so it butts against the end of the plug's shell (*touch*); it is pressed on
    along the axis with about 1.1 times the grasp's slip load until the receptacle has slid
    1.2-2 mm back along the grasp (*press*); it is then slid across the shell's end towards the
    axis under a light press, pitching in the grasp, until the shell finds the opening (*push
    along*); finally it is lined up on the axis with the shifted grasp just inside the mouth
    (*correct*) and pushed on as in the clean style.
    """

    name = "usb-insertion-expert"
    version = 1

    def plan(self) -> list[Waypoint]:
        if self.style == "kinesthetic":
            return self._kinesthetic_plan()
        return self._clean_plan()

    def _kinesthetic_plan(self) -> list[Waypoint]:
        u = self.task
        rng = self.rng
        T_so = self.object_pose()
        T_s_mouth = u.physics.site_pose(MOUTH_SITE)
        T_face_o = se3_inv(se3_inv(T_so) @ u.physics.site_pose(FACE_SITE))

        def at(depth: float, lateral: NDArray | None = None) -> NDArray[np.float64]:
            T = face_pose_at_depth(T_s_mouth, depth) @ T_face_o
            if lateral is not None:
                T[:3, 3] += T_s_mouth[:3, 1:3] @ lateral
            return T

        pace = rng.uniform(0.7, 1.3)
        gap_now = float(-(se3_inv(T_s_mouth) @ (T_so @ se3_inv(T_face_o)))[0, 3])
        detour_gap = max(-gap_now, 0.006) + rng.uniform(0.0, 0.006)
        off = np.array([0.0, rng.uniform(0.0011, 0.0016) * (1.0 if rng.random() < 0.5 else -1.0)])
        press = self.press_depth()
        slip = rng.uniform(0.0012, 0.002)
        return [
            Waypoint(at(-detour_gap, 0.5 * off), 0.003 * pace, 0.02 * pace, tol_lin=0.002,
                     tol_ang=0.04, max_steps=8, tag="detour", track_gain=0.2),
            Waypoint(at(-rng.uniform(0.002, 0.003), off), 0.002 * pace, 0.015 * pace,
                     tol_lin=2e-4, tol_ang=0.008, max_steps=20, tag="pre", track_gain=0.3),
            # touch the end of the shell with the face, then press on until the grasp slips
            Waypoint(at(0.0005, off), 0.001 * pace, 0.01, tol_lin=3e-4, tol_ang=0.02,
                     max_steps=6, tag="touch", tremor=0.3),
            Waypoint(at(0.0005 + press, off), 0.002, 0.01, max_steps=15, tag="press",
                     tremor=0.0, until_slip=(slip, math.inf)),
            # push along the shell's end towards the axis under a light press
            Waypoint(at(0.0005 + 0.25 * press, 0.1 * off), 0.0004 * pace, 0.01, tol_lin=1.0,
                     tol_ang=1.0, max_steps=6, tag="push", tremor=0.0),
            # correct: back to the axis, upright, the shell just inside the opening
            Waypoint(at(0.0015), 0.0008, 0.01, tol_lin=1.5e-4, tol_ang=0.006, max_steps=20,
                     tag="correct", track_gain=0.3, tremor=0.0),
            Waypoint(at(0.0115), 0.0015 * pace, 0.01, tol_lin=3e-4, tol_ang=0.01,
                     max_steps=None, tag="insert", track_gain=0.15, tremor=0.0),
        ]  # fmt: skip

    def _clean_plan(self) -> list[Waypoint]:
        u = self.task
        rng = self.rng
        T_so = self.object_pose()
        T_s_mouth = u.physics.site_pose(MOUTH_SITE)
        T_o_face = se3_inv(T_so) @ u.physics.site_pose(FACE_SITE)
        T_face_o = se3_inv(T_o_face)

        def at(depth: float, lateral: NDArray | None = None) -> NDArray[np.float64]:
            T = face_pose_at_depth(T_s_mouth, depth) @ T_face_o
            if lateral is not None:
                T[:3, 3] += T_s_mouth[:3, 1:3] @ lateral
            return T

        pace = rng.uniform(0.7, 1.3)
        gap_now = float(-(se3_inv(T_s_mouth) @ (T_so @ T_o_face))[0, 3])
        detour_gap = max(-gap_now, 0.006) + rng.uniform(0.0, 0.006)
        detour_lat = rng.uniform(-0.003, 0.003, size=2)
        return [
            Waypoint(
                at(-detour_gap, detour_lat),
                0.003 * pace,
                0.02 * pace,
                tol_lin=0.002,
                tol_ang=0.04,
                max_steps=8,
                tag="detour",
                track_gain=0.2,
            ),
            Waypoint(
                at(-rng.uniform(0.0035, 0.005)),
                0.002 * pace,
                0.015 * pace,
                tol_lin=1.0e-4,
                tol_ang=0.005,
                hold=int(rng.integers(0, 3)),
                max_steps=25,
                tag="pre",
                track_gain=0.3,
            ),
            Waypoint(
                at(rng.uniform(0.001, 0.003)),
                0.0008 * pace,
                0.01,
                tol_lin=2e-4,
                tol_ang=0.006,
                max_steps=20,
                tag="enter",
                track_gain=0.25,
                tremor=0.0,
            ),
            Waypoint(
                at(0.0115),
                0.0015 * pace,
                0.01,
                tol_lin=3e-4,
                tol_ang=0.01,
                max_steps=None,
                tag="insert",
                track_gain=0.15,
                tremor=0.0,
            ),
        ]

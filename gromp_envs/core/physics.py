"""Named physics read-outs of the GrOMP scene (the dm_control ``Physics`` habit).

Task code reads poses and contacts through :class:`Physics` instead of indexing ``qpos``.
Names it relies on (provided by ``assets/common/gripper.xml`` and every task MJCF):
the ``tool`` site, ``hand`` body with free joint ``hand_free``, finger joints
``left_finger_joint`` / ``right_finger_joint``, pad geoms ``left_pad`` / ``right_pad`` and the
grasped free body ``object``.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from gromp_envs.geometry import inhand_pose

PAD_GEOMS = ("left_pad", "right_pad")
FINGER_JOINTS = ("left_finger_joint", "right_finger_joint")


@dataclass(frozen=True)
class PadContact:
    """Contact summary between one gel pad and one body.

    Attributes:
        count: Number of active contact points.
        normal_force: Sum of the normal contact forces (N).
    """

    count: int
    normal_force: float


def pose_from_pos_mat(pos: NDArray, mat: NDArray) -> NDArray[np.float64]:
    """4x4 transform from a position ``(3,)`` and a row-major rotation ``(9,)`` or ``(3, 3)``."""
    T = np.empty((4, 4))
    T[:3, :3] = np.reshape(mat, (3, 3))
    T[:3, 3] = pos
    T[3] = (0.0, 0.0, 0.0, 1.0)
    return T


def quat_from_matrix(R: NDArray) -> NDArray[np.float64]:
    """Unit quaternion ``(w, x, y, z)`` of a 3x3 rotation matrix."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return q


class Physics:
    """Named accessors over a compiled GrOMP model and its data.

    Args:
        model: Compiled model.
        data: Its data (the accessors always read the current state of this object).
        object_body: Name of the grasped free body.
    """

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, object_body: str = "object"
    ) -> None:
        self.model = model
        self.data = data
        self.tool_site = int(model.site("tool").id)
        self.hand_body = int(model.body("hand").id)
        hand_joint = model.joint("hand_free")
        self.hand_qpos = int(hand_joint.qposadr[0])
        self.hand_qvel = int(hand_joint.dofadr[0])
        self.object_body = int(model.body(object_body).id)
        obj_jnt = int(model.body_jntadr[self.object_body])
        if obj_jnt < 0 or model.jnt_type[obj_jnt] != mujoco.mjtJoint.mjJNT_FREE:
            raise ValueError(f"body {object_body!r} must have a free joint")
        self.object_qpos = int(model.jnt_qposadr[obj_jnt])
        self.object_qvel = int(model.jnt_dofadr[obj_jnt])
        self.pad_geoms = np.array([model.geom(n).id for n in PAD_GEOMS], dtype=np.int64)
        self.finger_qpos = np.array(
            [model.joint(n).qposadr[0] for n in FINGER_JOINTS], dtype=np.int64
        )
        self.finger_qvel = np.array(
            [model.joint(n).dofadr[0] for n in FINGER_JOINTS], dtype=np.int64
        )
        self._geom_body = model.geom_bodyid.tolist()
        self._pad_list = self.pad_geoms.tolist()

    # ----------------------------------------------------------------------------- poses
    def site_pose(self, site: int | str) -> NDArray[np.float64]:
        """World pose (4x4) of a site given by id or name."""
        sid = site if isinstance(site, int) else int(self.model.site(site).id)
        return pose_from_pos_mat(self.data.site_xpos[sid], self.data.site_xmat[sid])

    def body_pose(self, body: int | str) -> NDArray[np.float64]:
        """World pose (4x4) of a body frame given by id or name."""
        bid = body if isinstance(body, int) else int(self.model.body(body).id)
        return pose_from_pos_mat(self.data.xpos[bid], self.data.xmat[bid])

    def tool_pose(self) -> NDArray[np.float64]:
        """Measured tool pose ``T_st`` (4x4)."""
        return pose_from_pos_mat(
            self.data.site_xpos[self.tool_site], self.data.site_xmat[self.tool_site]
        )

    def object_pose(self) -> NDArray[np.float64]:
        """Object pose ``T_so`` (4x4)."""
        return pose_from_pos_mat(self.data.xpos[self.object_body], self.data.xmat[self.object_body])

    def inhand_pose(self) -> NDArray[np.float64]:
        """In-hand pose ``T_to = T_st^-1 T_so`` (4x4)."""
        return inhand_pose(self.tool_pose(), self.object_pose())

    def tool_velocity(self) -> NDArray[np.float64]:
        """Twist ``[omega, v]`` (world axes) of the tool site."""
        out = np.zeros(6)
        mujoco.mj_objectVelocity(
            self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, self.tool_site, out, 0
        )
        return out

    def object_velocity(self) -> NDArray[np.float64]:
        """Twist ``[omega, v]`` (world axes) of the object's body frame."""
        out = np.zeros(6)
        mujoco.mj_objectVelocity(
            self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, self.object_body, out, 0
        )
        return out

    def finger_opening(self) -> NDArray[np.float64]:
        """Opening of the left and right finger joints (m; 0 = pads touching)."""
        return self.data.qpos[self.finger_qpos].copy()

    # -------------------------------------------------------------------------- placement
    def set_hand_pose(self, T_st: NDArray[np.float64]) -> None:
        """Teleport the hand so that the tool site is at ``T_st`` (zero velocity)."""
        # the tool site is the hand body's origin with identity orientation
        a = self.hand_qpos
        self.data.qpos[a : a + 3] = T_st[:3, 3]
        self.data.qpos[a + 3 : a + 7] = quat_from_matrix(T_st[:3, :3])
        self.data.qvel[self.hand_qvel : self.hand_qvel + 6] = 0.0

    def set_object_pose(self, T_so: NDArray[np.float64]) -> None:
        """Teleport the object's body frame to ``T_so`` (zero velocity)."""
        a = self.object_qpos
        self.data.qpos[a : a + 3] = T_so[:3, 3]
        self.data.qpos[a + 3 : a + 7] = quat_from_matrix(T_so[:3, :3])
        self.data.qvel[self.object_qvel : self.object_qvel + 6] = 0.0

    def set_finger_opening(self, opening: float) -> None:
        """Set both finger joints to ``opening`` metres (zero velocity)."""
        self.data.qpos[self.finger_qpos] = opening
        self.data.qvel[self.finger_qvel] = 0.0

    # --------------------------------------------------------------------------- contacts
    def _contact_normal_forces(self) -> tuple[NDArray, NDArray, NDArray]:
        con = self.data.contact
        n = self.data.ncon
        if n == 0:
            empty = np.zeros(0, dtype=np.int64)
            return empty, empty, np.zeros(0)
        g1 = np.asarray(con.geom1[:n])
        g2 = np.asarray(con.geom2[:n])
        adr = np.asarray(con.efc_address[:n])
        # elliptic cones: the first constraint row of each contact is its normal force
        force = np.where(adr >= 0, self.data.efc_force[np.maximum(adr, 0)], 0.0)
        return g1, g2, force

    def contacts_between_bodies(self, body_a: int, body_b: int) -> PadContact:
        """Contact count and total normal force between two bodies."""
        g1, g2, force = self._contact_normal_forces()
        if len(g1) == 0:
            return PadContact(0, 0.0)
        b1 = self.model.geom_bodyid[g1]
        b2 = self.model.geom_bodyid[g2]
        mask = ((b1 == body_a) & (b2 == body_b)) | ((b1 == body_b) & (b2 == body_a))
        return PadContact(int(mask.sum()), float(force[mask].sum()))

    def finger_contacts(self, body: int | None = None) -> tuple[PadContact, PadContact]:
        """Contacts of the (left, right) gel pads with ``body`` (default: the object)."""
        body = self.object_body if body is None else body
        g1, g2, force = self._contact_normal_forces()
        out = []
        for pad in self.pad_geoms:
            if len(g1) == 0:
                out.append(PadContact(0, 0.0))
                continue
            other = np.where(g1 == pad, g2, np.where(g2 == pad, g1, -1))
            mask = (other >= 0) & (self.model.geom_bodyid[np.maximum(other, 0)] == body)
            out.append(PadContact(int(mask.sum()), float(force[mask].sum())))
        return out[0], out[1]

    def pads_touching_object(self) -> int:
        """Number of gel pads (0, 1 or 2) with at least one contact with the object (fast)."""
        if self.data.ncon == 0:
            return 0
        body = self._geom_body
        obj = self.object_body
        left, right = self._pad_list
        found = set()
        for g1, g2 in self.data.contact.geom.tolist():
            if g1 == left or g1 == right:
                if body[g2] == obj:
                    found.add(g1)
            elif (g2 == left or g2 == right) and body[g1] == obj:
                found.add(g2)
        return len(found)

    def object_distance(self) -> float:
        """Distance (m) from the pinch centre (tool origin) to the object's body frame."""
        d = self.data.xpos[self.object_body] - self.data.site_xpos[self.tool_site]
        return float(np.sqrt(d @ d))

    def pad_object_gaps(self, distmax: float = 0.05) -> NDArray[np.float64]:
        """Distance (m) from each gel pad (left, right) to the nearest object geom it can touch.

        Uses the current geom poses (call after ``mj_kinematics``/``mj_forward``); 0 or negative
        where the pad touches or overlaps the object, ``distmax`` when it is farther than that.
        """
        m = self.model
        obj = [
            g
            for g in range(m.ngeom)
            if m.geom_bodyid[g] == self.object_body
            and any(
                (m.geom_contype[g] & m.geom_conaffinity[p])
                or (m.geom_contype[p] & m.geom_conaffinity[g])
                for p in self._pad_list
            )
        ]
        out = np.full(2, float(distmax))
        for k, pad in enumerate(self._pad_list):
            for g in obj:
                out[k] = min(out[k], mujoco.mj_geomDistance(m, self.data, pad, g, distmax, None))
        return out

    def penetrations(self, depth: float) -> list[tuple[str, str, float]]:
        """Active contacts deeper than ``depth`` (m): ``(geom 1, geom 2, penetration)``."""
        out = []
        m, d = self.model, self.data
        for i in range(d.ncon):
            c = d.contact[i]
            if c.exclude == 0 and -c.dist > depth:
                out.append((m.geom(int(c.geom[0])).name, m.geom(int(c.geom[1])).name, -c.dist))
        return out

    def object_contacts(self, body: int) -> PadContact:
        """Contacts between the object and another body (e.g. the fixed part)."""
        return self.contacts_between_bodies(self.object_body, body)

    def state_is_finite(self) -> bool:
        """Whether ``qpos``, ``qvel`` and ``qacc`` are all finite."""
        d = self.data
        return bool(
            np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all() and np.isfinite(d.qacc).all()
        )

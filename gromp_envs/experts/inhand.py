"""Scripted handler for the tactile in-hand pose dataset.

The paper records GelSlim images while a person moves the grasped object within the grasp -
frequent regrasps, pushes, twists - with AprilTag ground truth. :class:`InhandHandler` does the
same to a GrOMP env, with ``info["inhand_se2"]`` as ground truth. Each session (one env reset,
i.e. a fresh handoff grasp) is a random sequence of

* **regrasp**: between two frames the grip opens, the object is put back between the pads at
  a new in-hand pose drawn from the reset distribution widened by ``regrasp_widen`` (default
  2x in y and z, 6x in theta: the in-hand poses a policy's pushes produce, e.g. a peg turned
  by 30 deg; the person's other hand), and the grip closes again;
* **push**: the object is pressed against the fixed part or the table along a random direction
  (down, tilted sideways), optionally **twisted** about the pad normal while in contact, so the
  contact makes it slide and rotate in the grasp; then the hand backs off;
* **wander**: a small free-space motion of the hand (sideways and up).

It follows the policy API and adds ``keep(obs, info)`` (frames with the object held by both pads
and not lost) and ``done()`` (after ``steps`` control steps), which
:func:`gromp_envs.data.inhand.record_session` uses.

:class:`CommandErrorExpert` wraps a task's scripted expert and makes its commands wrong the way
a controller's are: the in-hand pose it compensates for is off by a per-episode error (what a
wrong in-hand estimate does to GrOMP), the commands jitter, and now and then a shove pushes the
part a few millimetres off its path. Its rollouts run into the fixed part's rims and chamfers
and make the part slip in the grasp: the states an estimator meets in use.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from gromp_envs.experts.base import so3_exp, translate
from gromp_envs.geometry import inhand_se2_to_matrix, matrix_to_inhand_se2, matrix_to_pose9

#: Widening of the reset in-hand range for regrasps, per (y, z, theta). Policy rollouts turn
#: and shift parts in the grasp far beyond the reset spread (a Diffusion Policy turns the peg by
#: up to 30 deg), so the handler covers that range too.
REGRASP_WIDEN = (2.0, 2.0, 6.0)
#: A push stops once the object slid this far in the grasp (m in y/z, rad in theta).
MAX_PUSH_SLIP = (0.0025, math.radians(10.0))


class InhandHandler:
    """Moves the grasped object around in the grasp (see the module docstring).

    Args:
        env: A GrOMP env built with ``obs_tactile_rgb=True``.
        steps: Control steps per session.
        regrasp_widen: Factors on the task's reset in-hand range ``(y, z, theta)`` within which
            regrasps place the object.
    """

    name = "inhand-handler"
    version = 2

    def __init__(
        self,
        env: Any,
        steps: int = 40,
        regrasp_widen: tuple[float, float, float] = REGRASP_WIDEN,
    ) -> None:
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        if len(regrasp_widen) != 3 or min(regrasp_widen) < 0:
            raise ValueError(f"regrasp_widen must be 3 non-negative factors, got {regrasp_widen}")
        self.env = env
        self.steps = int(steps)
        self.regrasp_widen = tuple(float(v) for v in regrasp_widen)
        self.rng = np.random.default_rng()
        self._queue: deque[tuple[str, NDArray[np.float64]]] = deque()
        self._t = 0
        self._home: NDArray[np.float64] | None = None
        self._segment_se2 = np.zeros(3)

    @property
    def task(self):
        return self.env.unwrapped

    def reset(self, seed: int | None = None) -> None:
        """Start a session; its randomness is drawn from ``seed``."""
        self.rng = np.random.default_rng(seed)
        self._queue.clear()
        self._t = 0
        self._home = None

    def done(self) -> bool:
        """Whether the session's steps are used up."""
        return self._t >= self.steps

    def keep(self, obs: Any, info: dict[str, Any]) -> bool:
        """Keep frames where both pads hold the object (labels are meaningless otherwise)."""
        if info.get("object_lost", False):
            return False
        left, right = self.task.physics.finger_contacts()
        return left.count > 0 and right.count > 0

    # ------------------------------------------------------------------ segments
    def _tool(self) -> NDArray[np.float64]:
        return np.asarray(self.task.physics.tool_pose())

    def _touching_fixture(self) -> bool:
        """Whether the object touches a static body (fixed part or table)."""
        u = self.task
        m, d = u.model, u.data
        obj = u.physics.object_body
        for i in range(d.ncon):
            b1 = m.geom_bodyid[d.contact.geom1[i]]
            b2 = m.geom_bodyid[d.contact.geom2[i]]
            if obj in (b1, b2):
                other = b2 if b1 == obj else b1
                if m.body_weldid[other] == 0:  # welded to the world: static
                    return True
        return False

    def _inhand_se2(self) -> NDArray[np.float64]:
        return matrix_to_inhand_se2(self.task.physics.inhand_pose())

    def _slipped_too_far(self) -> bool:
        """Whether the object slid more than :data:`MAX_PUSH_SLIP` since the push began."""
        d = np.abs(self._inhand_se2() - self._segment_se2)
        return bool(max(d[0], d[1]) > MAX_PUSH_SLIP[0] or d[2] > MAX_PUSH_SLIP[1])

    def _plan_segment(self) -> None:
        rng = self.rng
        start = self._tool() if self._home is None else self._home
        kind = rng.choice(["regrasp", "push", "wander"], p=[0.35, 0.4, 0.25])
        self._segment_se2 = self._inhand_se2()
        if kind == "regrasp":
            self._queue.append(("place", start))
            for _ in range(int(rng.integers(1, 3))):
                self._queue.append(("hold", start))
        elif kind == "push":
            d = np.array([*rng.normal(0.0, 0.4, 2), -1.0])
            d /= np.linalg.norm(d)
            step = rng.uniform(0.0008, 0.002)
            T = start
            for _ in range(12):
                T = translate(T, step * d)
                self._queue.append(("approach", T))
            twist = rng.uniform(-1.0, 1.0) * math.radians(8.0) if rng.random() < 0.6 else 0.0
            self._queue.append(("press", np.array([step, twist, rng.uniform(0.0005, 0.002)])))
            self._queue.append(("retract", start))
        else:
            # free space is up: the handoff holds the object just above the fixed part
            T = translate(start, [*rng.uniform(-0.006, 0.006, 2), rng.uniform(0.0, 0.008)])
            T[:3, :3] = so3_exp(rng.normal(0.0, math.radians(3.0), 3)) @ start[:3, :3]
            for _ in range(int(rng.integers(2, 5))):
                self._queue.append(("move", T))

    def _regrasp(self) -> None:
        """Open, put the object back at a new in-hand pose, close (between two frames)."""
        u = self.task
        nominal = np.asarray(u.inhand_nominal, dtype=np.float64)
        spread = np.asarray(self.regrasp_widen) * np.asarray(u.inhand_range, dtype=np.float64)
        se2 = nominal + self.rng.uniform(-spread, spread)
        u.physics.set_object_pose(self._tool() @ inhand_se2_to_matrix(se2))
        u.controller.set_grip(u.data, u.grip_force)
        mujoco.mj_forward(u.model, u.data)

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = False
    ) -> tuple[NDArray[np.float32], Any]:
        """Next tool command (pose9); regrasps act on the gripper directly, like a person."""
        if self._home is None:
            self._home = self._tool()
        self._t += 1
        while True:
            if not self._queue:
                self._plan_segment()
            kind, arg = self._queue[0]
            if kind in ("approach", "press") and self._slipped_too_far():
                # the part slides a lot: a person stops pushing before it leaves the grasp
                while self._queue and self._queue[0][0] in ("approach", "press"):
                    self._queue.popleft()
                continue
            if kind == "approach" and self._touching_fixture():
                # contact reached: drop the rest of the approach, go on to the press
                while self._queue and self._queue[0][0] == "approach":
                    self._queue.popleft()
                continue
            self._queue.popleft()
            break
        if kind == "place":
            self._regrasp()
            target = self.task.target_pose
        elif kind == "press":
            step, twist, depth = arg
            T = translate(self.task.target_pose, [0.0, 0.0, -depth])
            R_tool = T[:3, :3]
            T[:3, :3] = R_tool @ so3_exp([twist, 0.0, 0.0])  # about tool x: the pad normal
            target = T
        else:
            target = arg
        return matrix_to_pose9(target).astype(np.float32), state


def make_inhand_handler(env: Any, **kwargs: Any) -> InhandHandler:
    """The in-hand data handler for any GrOMP env."""
    return InhandHandler(env, **kwargs)


def _pose9_to_matrix(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """pose9 ``[p, r1, r2]`` -> 4x4 (Gram-Schmidt on the two rotation columns).

    Not :func:`gromp_envs.geometry_poses.pose9_to_matrix_single`: the same rotation, but its
    norms (``math.hypot``) differ from these (``np.linalg.norm``) in the last bit on about 40 %
    of poses, and the command-error expert's recorded rollouts (the in-hand estimator's
    training frames) were made with these operations."""
    a = np.asarray(a, dtype=np.float64)
    r1 = a[3:6] / np.linalg.norm(a[3:6])
    r2 = a[6:9] - np.dot(r1, a[6:9]) * r1
    r2 /= np.linalg.norm(r2)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = r1, r2, np.cross(r1, r2), a[:3]
    return T


#: Default half-ranges of the per-episode in-hand belief error (y, z m; theta rad).
BELIEF_ERROR = (0.0015, 0.0015, math.radians(3.0))


class CommandErrorExpert:
    """A scripted expert whose commands carry a controller's errors (see the module docstring).

    Per episode the expert compensates a wrong in-hand pose: its tool command
    ``T_so^cmd T_to^-1`` becomes ``T_so^cmd (E T_to)^-1`` with ``E = SE2(e)``, ``e`` uniform in
    ``+-belief_error`` (tool frame ``y, z, theta``). Every command is also jittered (Gaussian,
    ``jitter`` metres and radians), and with probability ``shove_prob`` per step a shove starts:
    for 2-5 steps the command is offset by up to ``shove`` metres (random direction, biased
    downwards, into the part).

    Args:
        expert: a scripted expert bound to the env (:func:`gromp_envs.experts.make_expert`).
        belief_error: half-ranges of ``e``.
        jitter: ``(metres, radians)`` standard deviation of the per-step command noise.
        shove_prob: probability per step of starting a shove.
        shove: largest shove offset (m).
    """

    name = "command-error-expert"
    version = 1

    def __init__(
        self,
        expert: Any,
        belief_error: tuple[float, float, float] = BELIEF_ERROR,
        jitter: tuple[float, float] = (2e-4, math.radians(0.3)),
        shove_prob: float = 0.05,
        shove: float = 0.003,
    ) -> None:
        if not 0.0 <= shove_prob <= 1.0:
            raise ValueError(f"shove_prob must be in [0, 1], got {shove_prob}")
        if min(belief_error) < 0 or min(jitter) < 0 or shove < 0:
            raise ValueError("belief_error, jitter and shove must be non-negative")
        self.expert = expert
        self.env = expert.env
        self.belief_error = np.asarray(belief_error, dtype=np.float64)
        self.jitter = (float(jitter[0]), float(jitter[1]))
        self.shove_prob = float(shove_prob)
        self.shove = float(shove)
        self.rng = np.random.default_rng()
        self._E_inv = np.eye(4)
        self._shove_left = 0
        self._shove_dp = np.zeros(3)

    def reset(self, seed: int | None = None) -> None:
        """Start an episode: draw its belief error; the inner expert gets a derived seed."""
        ss = np.random.SeedSequence(seed)
        own, inner = ss.spawn(2)
        self.rng = np.random.default_rng(own)
        self.expert.reset(seed=int(inner.generate_state(1)[0]))
        e = self.rng.uniform(-self.belief_error, self.belief_error)
        E = inhand_se2_to_matrix(e)
        self._E_inv = np.linalg.inv(E)
        self.error = e
        self._shove_left = 0

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = False
    ) -> tuple[NDArray[np.float32], Any]:
        """The expert's command with the episode's errors applied (pose9 float32)."""
        action, state = self.expert.predict(
            obs, state=state, episode_start=episode_start, deterministic=deterministic
        )
        T = _pose9_to_matrix(action) @ self._E_inv
        rng = self.rng
        if self._shove_left == 0 and rng.random() < self.shove_prob:
            d = np.array([*rng.normal(0.0, 1.0, 2), -abs(rng.normal(0.0, 1.0))])
            self._shove_dp = rng.uniform(0.3, 1.0) * self.shove * d / np.linalg.norm(d)
            self._shove_left = int(rng.integers(2, 6))
        if self._shove_left > 0:
            T = translate(T, self._shove_dp)
            self._shove_left -= 1
        T = translate(T, rng.normal(0.0, self.jitter[0], 3))
        T[:3, :3] = so3_exp(rng.normal(0.0, self.jitter[1], 3)) @ T[:3, :3]
        return matrix_to_pose9(T).astype(np.float32), state

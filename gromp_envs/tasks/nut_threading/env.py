"""The nut-threading env, :class:`NutThreadingEnv` (``gromp_envs/NutThreading-v1``)."""

from __future__ import annotations

import copy
import math
from typing import Any, ClassVar

import mujoco
import numpy as np
from numpy.typing import NDArray

from gromp_envs.core.base import GrompEnv
from gromp_envs.core.controller import HandController
from gromp_envs.core.physics import Physics
from gromp_envs.core.primitives import TOP_DOWN
from gromp_envs.geometry import rot_xyz
from gromp_envs.tasks.nut_threading.geometry import (
    BOLT_BODY,
    M20,
    ThreadGeometry,
    add_thread_geoms,
)
from gromp_envs.tasks.nut_threading.tracker import (
    ThreadState,
    ThreadTracker,
    lift_test,
    nut_tilt,
    thread_engagement,
)


class NutThreadingEnv(GrompEnv):
    """Screw an M20 nut, held in a slip-prone gel-pad grasp, onto an M20 bolt fixed vertically.

    ## Description

    The simulated nut-threading task of GrOMP (van den Bogert et al.): an M20 hex nut (30 mm
    across flats, 16 mm thick, 55 g) must be threaded onto an M20 x 2.5 bolt standing on its head
    on the table. The threads are contact geometry, not a constraint: both parts carry a helical
    ridge of capsules with the ISO coarse lead of 2.5 mm (see the module docstring), so the nut
    advances only by turning (right-handed: clockwise seen from above tightens), stops on the
    first thread when pushed straight, and jams when it meets the bolt tilted by more than about
    3 degrees. It is held on two flats between GelSlim-like gel pads by friction only: contact
    with the bolt makes it slide and tilt in the finger plane (the paper's failure mode), which
    the tactile shear field observes. The hand is a floating 6-DoF wrist driven by a Cartesian
    impedance controller; to thread the nut the policy turns the tool about its axis.

    In-hand degrees of freedom the task exercises (``info["T_to"]`` is the full SE(3) in-hand
    pose; ``info["inhand_se2"]`` holds the finger-plane part ``(y, z, theta)``): the nut slides
    along the pads (``y``, ``z``) and turns in the finger plane (``theta``) when it meets the
    bolt, and - out of the finger plane, visible only in ``T_to`` - it *spins about its own
    axis* (tool z, through the pads' flats) under the thread's torque while it is screwed (about
    10 deg per clean demonstration). A tactile in-hand estimate therefore needs the spin as well
    as ``(y, z, theta)``.

    ## Action Space

    ``action_mode="absolute"`` (default): ``Box(9,)`` float32, the commanded tool pose ``T_st``
    as pose9 ``[x, y, z, r1(3), r2(3)]`` in the world frame (metres; ``r1, r2`` the first two
    columns of the rotation, Gram-Schmidt orthonormalised). The position is clipped to
    ``x, y in [-0.12, 0.12]``, ``z in [0.0, 0.25]`` m; the rotation is free (several turns are
    needed).

    ``action_mode="delta"``: ``Box(-1, 1, (6,))`` float32, a twist increment ``[omega, v]`` in
    world axes applied to the previous command, scaled by ``delta_rot_scale`` rad (default 0.05)
    and ``delta_pos_scale`` m (default 0.01).

    ## Observation Space

    | key | shape | dtype | content |
    |-----|-------|-------|---------|
    | ``proprio`` | (9,) | float32 | measured tool pose ``T_st`` as pose9 (m, unitless) |
    | ``shear`` | (4, 13, 18) | float32 | gel displacement (mm), channels below |
    | ``tactile_rgb`` | (2, 104, 144, 3) | uint8 | raw gel images (L, R) if ``obs_tactile_rgb`` |

    Shear channels: ``0 = x_L`` (left pad, along its image columns ``u`` = tool -y),
    ``1 = y_L`` (left, along rows ``v`` = tool +z), ``2 = x_R`` (right pad, ``u`` = tool +y),
    ``3 = y_R`` (right, ``v`` = tool +z); 13 rows (v) x 18 columns (u), 1.75 mm pitch.

    ``info`` holds, besides the common keys (``T_st``, ``T_so``, ``T_to``, ``inhand_se2``,
    ``is_success``, ``object_lost``), ``nut_engagement`` (axial overlap of the nut with the
    thread, m), ``nut_turns`` (tightening turns since reset), ``nut_advance`` (descent along the
    bolt since reset, m) and ``nut_tilt`` (angle between nut and bolt axes, rad).

    ## Rewards

    Sparse (default): ``1.0`` on the step the task succeeds, else ``0.0``. With
    ``dense_reward=True`` the reward is the sum of ``reward_align = 1 - tanh(100 r)`` (``r``:
    distance of the nut centre from the bolt axis, m), ``reward_engage`` (engagement /
    ``success_engagement``, clipped to [0, 1]) and ``reward_success = 5`` on success; the
    components are in ``info``.

    ## Starting State

    Handoff: the nut is in the grasp with in-hand pose ``y ~ U(-2, 2) mm``,
    ``z ~ 4 mm + U(-2, 2) mm`` (nut centre beyond the pinch centre along the fingers),
    ``theta ~ U(-3, 3) deg`` about the pad normal. The hand points down with the nut's bottom face
    ``3-10 mm`` above the end of the thread, offset ``U(-3, 3) mm`` in x and y, yaw
    ``U(-30, 30) deg`` (so the thread phase is random) and tilt ``U(-2, 2) deg`` about world x
    and y. The grasp then settles for 0.2 s.

    ## Episode End

    Terminated on success or when the nut leaves the grasp (no pad touches it or it is more than
    4 cm from the pinch centre). Success is judged as in the paper by one judge,
    :meth:`~gromp_envs.core.base.GrompEnv.check_success` (judge version 2), used every step and
    after the policy horizon alike. Precondition (the nut is on the thread): its axial overlap
    with the bolt's threaded shank is at least ``success_engagement`` (default two pitches,
    5 mm: two turns of the nut's internal thread interleave with the bolt's; since the nut only
    advances by turning and a straight push stops on the first thread with less than one pitch
    of overlap, this takes about 1.5-2 tightening turns from first contact), its centre within
    0.5 mm of the bolt axis and its axis within 3 deg of the bolt's. Primitive (the paper's lift
    test): on a scratch copy of the state the gripper is released, the hand retracts, and the
    nut is pulled straight up with ``lift_force`` newtons; it must stay on (rise below one
    pitch). A nut placed on the thread start without turning, or turned less than the
    engagement, is a failure. Truncated at 256 steps by ``TimeLimit`` and on a physics error
    (``info["physics_error"]``).

    ## Realism

    ``realism="ideal"`` (default) is the simulation as documented above; ``"lab"`` and
    ``"field"`` add the real-cell imperfections of :mod:`gromp_envs.core.realism` (calibration
    bias and noise of ``proprio``, command latency, set-point error, series compliance, one
    disturbance pulse on the nut after it first touches the bolt, a per-episode offset
    of the bolt (body ``bolt``) in the table plane, gel-camera noise, illumination drift,
    marker dropout and flow noise), each also a keyword with its unit and lab value
    documented there (e.g. ``realism="lab", latency=2``). The bolt's turn about its
    own vertical axis does not change the thread; its position does.

    ## Arguments

    All :class:`~gromp_envs.core.base.GrompEnv` keywords (``render_mode``, ``action_mode``,
    ``tactile``, ``obs_tactile_rgb``, ``control_dt``, ``timestep``, ``grip_force``, gains,
    ``dense_reward``, ...) plus:

    | keyword | default | meaning |
    |---------|---------|---------|
    | ``thread`` | ``M20`` | :class:`ThreadGeometry` of the pair (pitch, radii, segments) |
    | ``thread_friction`` | 0.3 | sliding friction of the thread flanks |
    | ``lift_force`` | 30.0 | pull of the success lift test (N) |
    | ``success_engagement`` | ``2 * pitch`` | overlap that triggers the lift test (m) |

    Reset spread (see Starting State; scalars are half-widths of uniform noise, pairs
    intervals; narrow them for a "handoff" close to the part as in the paper's demonstrations):

    | keyword | default | meaning |
    |---------|---------|---------|
    | ``start_height_range`` | (0.003, 0.010) | nut bottom above the thread end (m) |
    | ``start_xy_range`` | 0.003 | half-width of the hand's x and y offset (m) |
    | ``start_yaw_range`` | 30 deg | half-width of the yaw about world z (rad) |
    | ``start_tilt_range`` | 2 deg | half-width of the tilt about world x and y (rad) |
    | ``inhand_range`` | (2 mm, 2 mm, 3 deg) | half-widths of the in-hand ``(y, z, theta)`` noise |

    ## Cameras

    ``render_camera=`` (``gym.make`` keyword) takes a camera name, a camera id or ``-1``
    (free camera); ``render_mode="rgb_array"`` frames and ``render_mode="human"`` use it.

    * ``wrist_cam``: default: fixed to the hand, across the finger plane; turns with the hand,
      so the nut between the pads and the bolt below stay in view while it threads.
    * ``task_cam``: fixed, from the front right, above (for some start yaws the turning fingers
      hide the nut for part of the episode).
    * ``side_cam``: fixed, from the front left, at right angles to ``task_cam``.

    ## Version History

    * v1: the revised physics: the grasp sticks until ``2 mu F_grip`` (no-slip post-solver,
      convex-mesh gel pads), the gel shear follows the pad load and springs back, reset
      options are validated. Adds the realism keywords (``realism=``, all off by default, see
      :mod:`gromp_envs.core.realism`). ``gym.make`` of the ``-v0`` id raises Gymnasium's
      ``DeprecatedEnv`` naming ``-v1``: the v0 behaviour is not kept.
    * v0: initial release.
    """

    model_file: ClassVar[str] = "nut_threading/nut_threading.xml"
    fixture_body = BOLT_BODY
    #: The hand-fixed view: the nut turns with the fingers, which hide it from any fixed camera
    #: for some start yaws.
    render_camera = "wrist_cam"
    start_spread_keys: ClassVar[tuple[str, ...]] = (
        "start_height_range",
        "start_xy_range",
        "start_yaw_range",
        "start_tilt_range",
        "inhand_range",
    )
    object_width: ClassVar[float] = 0.030
    workspace_low: ClassVar[tuple[float, float, float]] = (-0.12, -0.12, 0.0)
    workspace_high: ClassVar[tuple[float, float, float]] = (0.12, 0.12, 0.25)
    default_grip_force: ClassVar[float] = 8.0
    inhand_nominal: ClassVar[tuple[float, float, float]] = (0.0, 0.004, 0.0)
    inhand_range: ClassVar[tuple[float, float, float]] = (0.002, 0.002, math.radians(3.0))
    #: Reset ranges: nut bottom above the thread end (m), xy offset (m), yaw, tilt (rad).
    start_height_range: ClassVar[tuple[float, float]] = (0.003, 0.010)
    start_xy_range: ClassVar[float] = 0.003
    start_yaw_range: ClassVar[float] = math.radians(30.0)
    start_tilt_range: ClassVar[float] = math.radians(2.0)
    #: Judge precondition besides the engagement: nut centre at most this far from the bolt axis
    #: (m; a threaded M20 nut sits within about 0.1 mm) and its axis within this of the bolt's
    #: (rad; a nut tilted by 3-4 deg jams on the thread start).
    precondition_radial: ClassVar[float] = 0.0005
    precondition_tilt: ClassVar[float] = math.radians(3.0)
    #: Success primitive: time to open the fingers, then to retract the hand by 3 cm (s).
    primitive_time: ClassVar[float] = 0.3
    lift_time: ClassVar[float] = 0.3

    def __init__(
        self,
        *,
        thread: ThreadGeometry = M20,
        thread_friction: float = 0.3,
        lift_force: float = 30.0,
        success_engagement: float | None = None,
        **kwargs: Any,
    ) -> None:
        if not isinstance(thread, ThreadGeometry):
            raise TypeError(f"thread must be a ThreadGeometry, got {type(thread).__name__}")
        for name, value in (("thread_friction", thread_friction), ("lift_force", lift_force)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        engage = 2.0 * thread.pitch if success_engagement is None else success_engagement
        if not (math.isfinite(engage) and thread.pitch <= engage <= thread.nut_thickness):
            raise ValueError(
                f"success_engagement must lie in [pitch, nut_thickness] = [{thread.pitch}, "
                f"{thread.nut_thickness}] m, got {engage}"
            )
        self.thread = thread
        self.thread_friction = float(thread_friction)
        self.lift_force = float(lift_force)
        self.success_engagement = float(engage)
        super().__init__(**kwargs)

    # ------------------------------------------------------------------ model
    def _build_task(self, spec: mujoco.MjSpec) -> None:
        for cls in ("bolt_thread", "nut_thread"):
            spec.find_default(cls).geom.friction[0] = self.thread_friction
        add_thread_geoms(spec, self.thread)

    def _init_task(self) -> None:
        bolt = self.model.body(BOLT_BODY)
        T_sb = np.eye(4)
        T_sb[:3, :3] = _quat_to_mat(bolt.quat)
        T_sb[:3, 3] = bolt.pos
        self.T_sb = T_sb
        self._tracker = ThreadTracker(T_sb, self.thread)
        self._state = self._tracker.state

    # ------------------------------------------------------------------ reset
    def _sample_tool_pose(self) -> NDArray[np.float64]:
        rng = self.np_random
        yaw = rng.uniform(-self.start_yaw_range, self.start_yaw_range)
        tilt = rng.uniform(-self.start_tilt_range, self.start_tilt_range, size=2)
        xy = rng.uniform(-self.start_xy_range, self.start_xy_range, size=2)
        height = rng.uniform(*self.start_height_range)
        T = np.eye(4)
        T[:3, :3] = rot_xyz([tilt[0], tilt[1], yaw]) @ TOP_DOWN
        top = self.T_sb[:3, 3] + self.thread.bolt_thread_top * self.T_sb[:3, 2]
        above = height + self.thread.nut_thickness / 2.0 + self.inhand_nominal[1]
        T[:3, 3] = top + np.array([xy[0], xy[1], above])
        return T

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Handoff reset (see the class docstring); restarts the thread tracker."""
        obs, info = super().reset(seed=seed, options=options)
        self._state = self._tracker.reset(self.physics.object_pose())
        info.update(self._task_info())
        return obs, info

    # ---------------------------------------------------------------- success
    @property
    def thread_state(self) -> ThreadState:
        """Turns, engagement, advance and tilt of the nut after the last step or reset."""
        return self._state

    def _after_step(self) -> None:
        # the tracker follows the nut's turns from pose to pose, once per step
        self._state = self._tracker.update(self.physics.object_pose())

    def _success_precondition(self) -> bool:
        # The contact phase was reached: the nut is on the thread, which it can only be by
        # turning (a straight push stops on the first thread with less than one pitch of
        # overlap), centred on the bolt axis and coaxial with it. Read from the current pose,
        # so the judge holds on any state, also right after a reset.
        T_so = self.physics.object_pose()
        return bool(
            thread_engagement(self.T_sb, T_so, self.thread) >= self.success_engagement
            and self._radial_offset() < self.precondition_radial
            and nut_tilt(self.T_sb, T_so) < self.precondition_tilt
        )

    def _success_primitive(self, physics: Physics, controller: HandController) -> bool:
        data = physics.data
        dt = self.model.opt.timestep
        controller.set_grip(data, -self.grip_force)  # release
        if self._simulate(round(0.5 * self.primitive_time / dt), data) is not None:
            return False
        retract = controller.target(data)
        retract[:3, 3] -= 0.03 * retract[:3, 2]  # back off along the fingers
        controller.set_target(data, retract)
        if self._simulate(round(0.5 * self.primitive_time / dt), data) is not None:
            return False
        result = lift_test(
            self.model,
            data,
            force=self.lift_force,
            duration=self.lift_time,
            max_rise=self.thread.pitch,
        )
        return result.held

    # ----------------------------------------------------------------- reward
    def _radial_offset(self) -> float:
        p = self.physics.object_pose()[:3, 3] - self.T_sb[:3, 3]
        axis = self.T_sb[:3, 2]
        return float(np.linalg.norm(p - (p @ axis) * axis))

    def _dense_reward_terms(self, success: bool) -> dict[str, float]:
        return {
            "reward_align": 1.0 - math.tanh(100.0 * self._radial_offset()),
            "reward_engage": float(np.clip(self._state.engagement / self.success_engagement, 0, 1)),
            "reward_success": 5.0 * float(success),
        }

    def _task_info(self) -> dict[str, Any]:
        s = self._state
        return {
            "nut_engagement": s.engagement,
            "nut_turns": s.turns,
            "nut_advance": s.advance,
            "nut_tilt": s.tilt,
        }

    # --------------------------------------------------------------- pickling
    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        state["thread_tracker"] = copy.deepcopy(self._tracker)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__(state)
        self._tracker = state["thread_tracker"]
        self._state = self._tracker.state


def _quat_to_mat(quat: NDArray) -> NDArray[np.float64]:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=np.float64))
    return mat.reshape(3, 3)

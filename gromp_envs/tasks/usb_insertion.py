"""USB-A insertion in a slip-prone grasp (``gromp_envs/USBInsertion-v1``).

The geometry lives in ``assets/usb_insertion/`` (``usb_plug.xml``: the male plug clamped on the
table, ``usb_receptacle.xml``: the female end of an extension cable, the free body ``object``).
Besides the environment this module offers the pure mating read-out :func:`usb_mating_state` and
the guarded straight-line primitive :func:`guarded_linear_move` that the success test (and the
battery-cover task) drives the hand with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_envs.core.base import GrompEnv
from gromp_envs.core.controller import HandController
from gromp_envs.core.physics import Physics
from gromp_envs.core.primitives import guarded_linear_move
from gromp_envs.geometry import inhand_se2_to_matrix, rot_xyz, se3_inv

#: Plug shell outer width and height (m), as in ``usb_plug.xml``.
PLUG_SHELL_OUTER = (0.012, 0.0045)
#: Receptacle shell inner width and height (m), as in ``usb_receptacle.xml``.
RECEPTACLE_INNER = (0.0123, 0.0048)
#: Depth at which the receptacle face meets the plug overmould: fully mated (m).
FULL_DEPTH = 0.012


@dataclass(frozen=True)
class MatingState:
    """Pose of the receptacle's opening relative to the plug's mouth.

    Attributes:
        depth: How far the plug is inside the receptacle (m): the receptacle face's position
            behind the mouth along the plug axis (negative while still in front of it).
        lateral: Offset ``(2,)`` of the face centre from the plug axis along mouth y, z (m).
        tilt: Angle between the receptacle's mating direction and the plug axis (rad).
        roll: Rotation of the receptacle about the axis relative to the mated orientation (rad,
            in ``(-pi, pi]``; ``pi`` is upside down).
    """

    depth: float
    lateral: NDArray[np.float64]
    tilt: float
    roll: float


def usb_mating_state(T_s_mouth: ArrayLike, T_s_face: ArrayLike) -> MatingState:
    """Mating read-out from the plug mouth frame and the receptacle face frame.

    Args:
        T_s_mouth: World pose (4x4) of the plug mouth (x out of the plug, z towards its slot).
        T_s_face: World pose (4x4) of the receptacle face (x the mating direction, z towards its
            tongue). Mated: ``x_face = -x_mouth``, ``z_face = z_mouth``.

    Raises:
        ValueError: if either pose is not a 4x4 array.
    """
    Tm = np.asarray(T_s_mouth, dtype=np.float64)
    Tf = np.asarray(T_s_face, dtype=np.float64)
    if Tm.shape != (4, 4) or Tf.shape != (4, 4):
        raise ValueError(f"poses must be 4x4, got {Tm.shape} and {Tf.shape}")
    Rm, Rf = Tm[:3, :3], Tf[:3, :3]
    rel = Rm.T @ (Tf[:3, 3] - Tm[:3, 3])
    axis = Rm.T @ Rf[:, 0]  # face x in mouth coordinates; mated: (-1, 0, 0)
    tilt = math.acos(float(np.clip(-axis[0], -1.0, 1.0)))
    z_face = Rm.T @ Rf[:, 2]
    roll = math.atan2(-float(z_face[1]), float(z_face[2]))
    return MatingState(depth=float(-rel[0]), lateral=rel[1:].copy(), tilt=tilt, roll=roll)


class USBInsertionEnv(GrompEnv):
    """Insert the female end of a USB-A extension cable, held in a gel-pad grasp, onto a plug.

    ## Description

    The simulated USB insertion task of GrOMP: the female end of a USB-A extension cable (the
    receptacle; plastic housing 36 x 16.5 x 9 mm, 7.4 g) is held across its width between two
    GelSlim-like gel pads by friction only and must be pushed onto a male USB-A plug clamped
    horizontally on the table (axis along world x, opening towards +x, contact blade down).
    Real connector dimensions: plug shell 12.00 x 4.50 mm outside, 12 mm long, 0.3 mm sheet;
    receptacle shell 12.30 x 4.80 mm inside (0.15 mm clearance per side), its tongue
    (11.0 x 1.7 mm) fits the plug's 2.0 mm slot above the blade with 0.15-0.2 mm clearance per
    side, so an upside-down receptacle stops on the blade after 1.5 mm. The receptacle mouth has
    a 0.5 mm radius lead-in. Contact with the plug makes the receptacle slide and rotate in the
    grasp, which the tactile shear field observes; the grasp sticks until the load reaches its
    friction limit (``2 mu F_grip`` = 16 N with the default 8 N per pad).

    In-hand degrees of freedom the task exercises (``info["T_to"]`` is the full SE(3) in-hand
    pose, ``info["inhand_se2"]`` its finger-plane part ``(y, z, theta)``): the receptacle slides
    back along the pads (``y``, the connector axis) when pushed onto the plug's end, up or down
    along the fingers (``z``) and pitches about the pad normal (``theta``) when its face is
    dragged across the shell. Rotations out of the finger plane and the pinch direction stay
    fixed.

    ## Action Space

    ``action_mode="absolute"`` (default): ``Box(9,)`` float32, the commanded tool pose ``T_st``
    as pose9 ``[x, y, z, r1(3), r2(3)]`` (world frame, metres); the position is clipped to
    ``x in [-0.05, 0.15]``, ``y in [-0.08, 0.08]``, ``z in [0.02, 0.2]`` m.
    ``action_mode="delta"``: ``Box(-1, 1, (6,))``, a scaled world-frame twist increment
    ``[omega, v]`` applied to the previous command.

    ## Observation Space

    | key | shape | dtype | content |
    |-----|-------|-------|---------|
    | ``proprio`` | (9,) | float32 | measured tool pose ``T_st`` as pose9 |
    | ``shear`` | (4, 13, 18) | float32 | gel displacement (mm): ``x_L, y_L, x_R, y_R`` |
    | ``tactile_rgb`` | (2, 104, 144, 3) | uint8 | raw gel images, if ``obs_tactile_rgb`` |

    Shear channels: left pad ``u`` = tool -y, ``v`` = tool +z; right pad ``u`` = tool +y,
    ``v`` = tool +z; 13 rows (v) x 18 columns (u), 1.75 mm pitch.

    ## Rewards

    Sparse (default): ``1.0`` on success. ``dense_reward=True``: ``reward_reach =
    1 - tanh(100 d)`` (``d``: face centre to the plug mouth, m), ``reward_insert`` (depth /
    12 mm clipped to [0, 1]), ``reward_success = 5`` on success.

    ## Starting State

    Handoff: in-hand pose ``y ~ -6 mm + U(-3, 3) mm`` (along the connector axis: the pads'
    front edges 4-10 mm behind the receptacle's face, clear of the plug's overmould),
    ``z ~ U(-2, 2) mm``, ``theta ~ U(-4, 4) deg`` (pitch of the connector). The hand holds the
    receptacle top-down with its face ``8-20 mm`` in front of the plug mouth (nominal grasp),
    offset ``U(-3, 3) mm`` across and along the vertical, yawed ``U(-8, 8) deg`` and rolled /
    pitched ``U(-3, 3) deg``; the grasp settles for 0.2 s.

    ## Episode End

    Terminated on success or when the receptacle leaves the grasp. Success is judged as in the
    paper by one judge, :meth:`~gromp_envs.core.base.GrompEnv.check_success` (judge version 2),
    used every step and after the policy horizon alike. Precondition (the shell is engaged): the
    plug is at least 7 mm inside the receptacle (``FULL_DEPTH`` 12 mm minus
    ``primitive_stroke`` 5 mm), the face centre within 1 mm of the plug axis and within 4 deg of
    it. Primitive ("a horizontal movement primitive can complete the insertion"): on a scratch
    copy of the state, a straight, force-limited horizontal insertion along the plug axis of at
    most 5 mm + 1 mm overtravel (command lead at most 3 mm, i.e. about 9 N); it succeeds when the
    plug ends at least 11 mm deep (fully mated at 12 mm) with the receptacle upright. A
    receptacle held aligned in front of the plug is a failure, however close. Truncated at 256
    steps by ``TimeLimit`` and on a physics error.

    ## Realism

    ``realism="ideal"`` (default) is the simulation as documented above; ``"lab"`` and
    ``"field"`` add the real-cell imperfections of :mod:`gromp_envs.core.realism` (calibration
    bias and noise of ``proprio``, command latency, set-point error, series compliance, one
    disturbance pulse on the receptacle after it first touches the plug, a per-episode offset
    of the plug (body ``usb_plug``) in the table plane, gel-camera noise, illumination drift,
    marker dropout and flow noise), each also a keyword with its unit and lab value
    documented there (e.g. ``realism="lab", latency=2``). At ``"lab"`` the plug moves
    by 0.3 mm per axis (standard deviation), twice the 0.15 mm clearance.

    ## Arguments

    All :class:`~gromp_envs.core.base.GrompEnv` keywords plus:

    | keyword | default | meaning |
    |---------|---------|---------|
    | ``plug_roll`` | 0.0 | roll of the plug's shell and blade about its axis (rad); ``pi`` |
    |  |  | turns the plug upside down (equivalent to a flipped receptacle) |
    | ``primitive_speed`` | 0.03 | speed of the insertion primitive (m/s) |

    Reset spread (see Starting State; scalars are half-widths of uniform noise, pairs
    intervals; narrow them for a "handoff" close to the part as in the paper's demonstrations):

    | keyword | default | meaning |
    |---------|---------|---------|
    | ``start_gap_range`` | (0.008, 0.02) | face distance in front of the mouth (m) |
    | ``start_lateral_range`` | 0.003 | half-width of the offset across and along the vertical (m) |
    | ``start_yaw_range`` | 8 deg | half-width of the yaw (rad) |
    | ``start_tilt_range`` | 3 deg | half-width of the roll and pitch (rad) |
    | ``inhand_range`` | (3 mm, 2 mm, 4 deg) | half-widths of the in-hand ``(y, z, theta)`` noise |

    ## Cameras

    ``render_camera=`` (``gym.make`` keyword) takes a camera name, a camera id or ``-1``
    (free camera); ``render_mode="rgb_array"`` frames and ``render_mode="human"`` use it.

    * ``task_cam``: default: from behind the plug (-x), above: the plug and the receptacle
      between the pads.
    * ``side_cam``: from the plug's side, lower: the approach and the mating.
    * ``wrist_cam``: fixed to the hand, across the finger plane (every task has it).

    ## Version History

    * v1: the revised physics: the grasp sticks until ``2 mu F_grip`` (no-slip post-solver,
      convex-mesh gel pads), the gel shear follows the pad load and springs back, reset
      options are validated; grasped 6 mm (was 4 mm) behind the housing centre. Adds the
      realism keywords (``realism=``, all off by default, see :mod:`gromp_envs.core.realism`).
      ``gym.make`` of the ``-v0`` id raises Gymnasium's ``DeprecatedEnv`` naming ``-v1``: the
      v0 behaviour is not kept.
    * v0: initial release.
    """

    model_file: ClassVar[str] = "usb_insertion/usb_insertion.xml"
    fixture_body = "usb_plug"
    start_spread_keys: ClassVar[tuple[str, ...]] = (
        "start_gap_range",
        "start_lateral_range",
        "start_yaw_range",
        "start_tilt_range",
        "inhand_range",
    )
    object_width: ClassVar[float] = 0.0165
    workspace_low: ClassVar[tuple[float, float, float]] = (-0.05, -0.08, 0.02)
    workspace_high: ClassVar[tuple[float, float, float]] = (0.15, 0.08, 0.2)
    default_grip_force: ClassVar[float] = 8.0
    inhand_nominal: ClassVar[tuple[float, float, float]] = (-0.006, 0.0, 0.0)
    inhand_range: ClassVar[tuple[float, float, float]] = (0.003, 0.002, math.radians(4.0))
    #: Handoff ranges: face distance in front of the mouth (m), lateral offset (m), yaw and
    #: roll/pitch (rad).
    start_gap_range: ClassVar[tuple[float, float]] = (0.008, 0.02)
    start_lateral_range: ClassVar[float] = 0.003
    start_yaw_range: ClassVar[float] = math.radians(8.0)
    start_tilt_range: ClassVar[float] = math.radians(3.0)
    #: Judge precondition (the shell is engaged on the plug): the plug at least
    #: ``FULL_DEPTH - primitive_stroke`` inside the receptacle, the face centre at most this far
    #: off the axis (m) and tilted at most this much (rad).
    precondition_lateral: ClassVar[float] = 0.001
    precondition_tilt: ClassVar[float] = math.radians(4.0)
    #: Longest straight stroke the insertion primitive may make to complete the mating (m).
    primitive_stroke: ClassVar[float] = 0.005
    #: Success: depth at least this (m), tilt at most this (rad), roll at most this (rad).
    success_depth: ClassVar[float] = 0.011
    success_tilt: ClassVar[float] = math.radians(3.0)
    success_roll: ClassVar[float] = math.radians(10.0)
    #: Stroke beyond full mating and force limit (command lead, m) of the primitive.
    primitive_overtravel: ClassVar[float] = 0.001
    primitive_max_lead: ClassVar[float] = 0.003

    def __init__(
        self, *, plug_roll: float = 0.0, primitive_speed: float = 0.03, **kwargs: Any
    ) -> None:
        if not math.isfinite(plug_roll):
            raise ValueError(f"plug_roll must be finite, got {plug_roll}")
        if not (math.isfinite(primitive_speed) and primitive_speed > 0):
            raise ValueError(f"primitive_speed must be positive, got {primitive_speed}")
        self.plug_roll = float(plug_roll)
        self.primitive_speed = float(primitive_speed)
        super().__init__(**kwargs)

    # ------------------------------------------------------------------ model
    def _build_task(self, spec: mujoco.MjSpec) -> None:
        half = 0.5 * self.plug_roll
        spec.frame("usb_plug_connector").quat = np.array([math.cos(half), math.sin(half), 0, 0])

    def _init_task(self) -> None:
        self._plug_id = int(self.model.body("usb_plug").id)
        self._mouth_site = int(self.model.site("usb_plug_mouth").id)
        self._face_site = int(self.model.site("usb_receptacle_face").id)
        data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, data)
        self._T_s_mouth = Physics(self.model, data).site_pose(self._mouth_site)
        # face site in the object frame, and the object pose when fully mated
        T_o_face = np.eye(4)
        T_o_face[:3, 3] = self.model.site_pos[self._face_site]
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, self.model.site_quat[self._face_site])
        T_o_face[:3, :3] = mat.reshape(3, 3)
        T_s_face = np.eye(4)
        T_s_face[:3, :3] = self._T_s_mouth[:3, :3] @ np.diag([-1.0, -1.0, 1.0])
        T_s_face[:3, 3] = self._T_s_mouth[:3, 3] - FULL_DEPTH * self._T_s_mouth[:3, 0]
        self._T_so_mated = T_s_face @ se3_inv(T_o_face)

    # ------------------------------------------------------------------ reset
    def _sample_tool_pose(self) -> NDArray[np.float64]:
        rng = self.np_random
        x_m = self._T_s_mouth[:3, 0]
        gap = rng.uniform(*self.start_gap_range)
        lateral = rng.uniform(-self.start_lateral_range, self.start_lateral_range, size=2)
        tilt = rng.uniform(-self.start_tilt_range, self.start_tilt_range, size=2)
        yaw = rng.uniform(-self.start_yaw_range, self.start_yaw_range)
        T_so = self._T_so_mated.copy()
        T_so[:3, :3] = rot_xyz([tilt[0], tilt[1], yaw]) @ T_so[:3, :3]
        offset = (FULL_DEPTH + gap) * x_m + self._T_s_mouth[:3, 1:3] @ lateral
        T_so[:3, 3] = T_so[:3, 3] + offset
        return T_so @ se3_inv(inhand_se2_to_matrix(self.inhand_nominal))

    @property
    def plug_mouth_pose(self) -> NDArray[np.float64]:
        """World pose (4x4) of the plug mouth (x out of the plug, z towards its slot)."""
        return self._T_s_mouth.copy()

    @property
    def mated_object_pose(self) -> NDArray[np.float64]:
        """Object pose ``T_so`` (4x4) of the fully mated, upright receptacle."""
        return self._T_so_mated.copy()

    # ---------------------------------------------------------------- success
    def mating_state(self, data: mujoco.MjData | None = None) -> MatingState:
        """Mating read-out (:class:`MatingState`) of ``data`` (default: the env's state)."""
        physics = self.physics if data is None else Physics(self.model, data)
        return usb_mating_state(
            physics.site_pose(self._mouth_site), physics.site_pose(self._face_site)
        )

    def mated(self, data: mujoco.MjData | None = None) -> bool:
        """Whether the receptacle is fully on the plug (depth, tilt and roll in tolerance)."""
        st = self.mating_state(data)
        return bool(
            st.depth >= self.success_depth
            and st.tilt <= self.success_tilt
            and abs(st.roll) <= self.success_roll
        )

    @property
    def engaged_depth(self) -> float:
        """Depth (m) from which the shell counts as engaged: a short stroke completes it."""
        return FULL_DEPTH - self.primitive_stroke

    def _success_precondition(self) -> bool:
        # The contact phase was reached: the plug is well inside the receptacle shell. A
        # receptacle held aligned in front of the plug has not been inserted.
        st = self.mating_state()
        return bool(
            st.depth >= self.engaged_depth
            and float(np.linalg.norm(st.lateral)) < self.precondition_lateral
            and st.tilt < self.precondition_tilt
        )

    def _success_primitive(self, physics: Physics, controller: HandController) -> bool:
        st = self.mating_state(physics.data)
        remaining = float(np.clip(FULL_DEPTH - st.depth, 0.0, self.primitive_stroke))
        stroke = remaining + self.primitive_overtravel
        error = guarded_linear_move(
            physics,
            controller,
            self._simulate,
            -self._T_s_mouth[:3, 0],
            stroke,
            speed=self.primitive_speed,
            max_lead=self.primitive_max_lead,
        )
        return error is None and self.mated(physics.data)

    # ----------------------------------------------------------------- reward
    def _dense_reward_terms(self, success: bool) -> dict[str, float]:
        st = self.mating_state()
        dist = math.hypot(max(-st.depth, 0.0), float(np.linalg.norm(st.lateral)))
        return {
            "reward_reach": 1.0 - math.tanh(100.0 * dist),
            "reward_insert": float(np.clip(st.depth / FULL_DEPTH, 0.0, 1.0)),
            "reward_success": 5.0 * float(success),
        }

    def _task_info(self) -> dict[str, Any]:
        st = self.mating_state()
        return {"insertion_depth": st.depth, "axis_tilt": st.tilt}

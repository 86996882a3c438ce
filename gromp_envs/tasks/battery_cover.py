"""Battery cover placement in a slip-prone grasp (``gromp_envs/BatteryCover-v1``).

The geometry lives in ``assets/battery_cover/`` (``remote_body.xml``: the remote body lying on
the table with its rail grooves, end stop and spring-loaded latch catch; ``battery_cover_part.xml``:
the slide-on cover, the free body ``object``). :func:`cover_seat_state` is the pure read-out of
the cover's pose relative to its closed position.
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
from gromp_envs.core.primitives import GRASP_ROT, guarded_linear_move
from gromp_envs.geometry import inhand_se2_to_matrix, rot_xyz, se3_inv

#: Top plate of the cover: length (closing direction), width, thickness (m).
COVER_PLATE = (0.045, 0.035, 0.002)
#: Clearances of the cover on the remote body (m): skirts/block per side, rail/groove top.
SIDE_CLEARANCE = 0.0002
RAIL_CLEARANCE = 0.0002


@dataclass(frozen=True)
class SeatState:
    """Pose of the cover relative to its closed position (the ``battery_seat`` frame).

    Attributes:
        offset: Position ``(3,)`` of the cover frame in the seat frame (m): x along the closing
            direction (negative: not yet closed), y across, z up.
        tilt: Rotation angle between the cover frame and the seat frame (rad).
    """

    offset: NDArray[np.float64]
    tilt: float


def cover_seat_state(T_s_seat: ArrayLike, T_s_cover: ArrayLike) -> SeatState:
    """Seat read-out from the world poses (4x4) of the seat frame and the cover frame.

    Raises:
        ValueError: if either pose is not a 4x4 array.
    """
    Ts = np.asarray(T_s_seat, dtype=np.float64)
    Tc = np.asarray(T_s_cover, dtype=np.float64)
    if Ts.shape != (4, 4) or Tc.shape != (4, 4):
        raise ValueError(f"poses must be 4x4, got {Ts.shape} and {Tc.shape}")
    R = Ts[:3, :3].T @ Tc[:3, :3]
    cos = float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    return SeatState(offset=Ts[:3, :3].T @ (Tc[:3, 3] - Ts[:3, 3]), tilt=math.acos(cos))


class BatteryCoverEnv(GrompEnv):
    """Slide a remote-control battery cover, held in a gel-pad grasp, onto the remote body.

    ## Description

    The simulated battery-cover task of GrOMP: a slide-on battery cover of a TV remote (top
    plate 45 x 35 x 2 mm with 1.5 mm side skirts reaching 4 mm down, an inward rail 41 x 1.0 x
    0.8 mm along the bottom of each skirt and a latch tab under its back end; 4 g) is held by
    its skirts between two GelSlim-like gel pads and must be mated with the remote body lying on
    the table. The cover closes along world +x like a drawer: its rails ride on the body's rail
    ledges and enter the grooves under the compartment block (0.2 mm clearance to the groove
    top, 0.2 mm per side between skirts and block, behind 0.5 mm radius lead-ins) until the
    plate hits the end stop, where the latch tab has ridden over a spring-loaded catch (about
    2 N) that then springs up behind it. Contact with the body makes the cover slide and rotate
    in the grasp, which the tactile shear field observes; the grasp sticks until the load
    reaches its friction limit (``2 mu F_grip`` = 16 N with the default 8 N per pad). The pads
    hold the skirts by their lower edge (the pads' bottom edges 1 mm above the skirts' bottom),
    so they never touch the remote body, whose rail ledges lie just inside the pads.

    Grasp: the hand holds the cover towards its back end, as a person slides such a cover
    closed: the pinch centre sits 14 mm behind the plate centre, so the 34 mm pads run about
    6 mm past the cover's back end (over the rail ledges, clear of them sideways) and stop
    about 23 mm short of its front, away from the end stop. The end of the skirts therefore
    lies on the pads (about 5-11 mm in from their back ends over the reset range), and the
    edge of the imprint moves with the cover's slide along the skirts: in-hand ``y`` is
    observable from the gel images. With a centred grasp the skirts ran past both ends of the
    pads and a 3 mm slide left the images unchanged.

    In-hand degrees of freedom the task exercises (``info["T_to"]`` is the full SE(3) in-hand
    pose, ``info["inhand_se2"]`` its finger-plane part ``(y, z, theta)``): the cover slides up
    the fingers (``z``) when pressed onto the rails, along the closing direction (``y``) when
    pushed against the block or the stop, and pitches about the pad normal (``theta``) under the
    rails' friction. Rotations out of the finger plane and the pinch direction stay fixed.

    ## Action Space

    ``action_mode="absolute"`` (default): ``Box(9,)`` float32, the commanded tool pose ``T_st``
    as pose9 ``[x, y, z, r1(3), r2(3)]`` (world frame, metres); the position is clipped to
    ``x in [-0.12, 0.08]``, ``y in [-0.08, 0.08]``, ``z in [0.01, 0.2]`` m.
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

    Sparse (default): ``1.0`` on success. ``dense_reward=True``: ``reward_align =
    1 - tanh(200 e)`` (``e``: lateral and vertical offset of the cover from its closed pose,
    m), ``reward_slide`` (``1 - |x offset| / 50 mm`` clipped to [0, 1]), ``reward_success = 5``.

    ## Starting State

    Handoff: in-hand pose ``y ~ 14 mm + U(-3, 3) mm`` (along the closing direction: the hand
    grasps the cover towards its back end, see "Grasp"), ``z ~ 9 mm + U(-1, 1) mm`` (the
    cover's plate centre 9 mm beyond the pinch centre: the pads grip the skirts' outer faces
    with their bottom 4-6 mm), ``theta ~ U(-4, 4) deg``. The hand holds
    the cover top-down (pads on the skirts) ``50-60 mm`` behind its closed position and
    ``3-8 mm`` above it, offset
    ``U(-3, 3) mm`` sideways, yawed ``U(-8, 8) deg`` and tilted ``U(-3, 3) deg``; the grasp
    settles for 0.2 s.

    ## Episode End

    Terminated on success or when the cover leaves the grasp. Success is judged as in the paper
    by one judge, :meth:`~gromp_envs.core.base.GrompEnv.check_success` (judge version 2), used
    every step and after the policy horizon alike. Precondition (the cover was slid onto its
    rails): it is at most ``primitive_stroke`` = 5 mm behind its closed position (its rails deep
    in the grooves), within 1 mm sideways, 0.8 mm vertically and 4 deg. Primitive ("a horizontal
    movement primitive can complete the mating"): on a scratch copy of the state, a straight,
    force-limited horizontal slide along the closing direction of at most 5 mm + 1 mm
    overtravel (command lead at most 3 mm, about 9 N); it succeeds when the cover ends seated
    (within 0.6 mm of the stop, 0.5 mm sideways and vertically, 2 deg) and latched (the tab has
    passed the catch's face and the catch has sprung back up). A cover left on the rail line
    behind its seat is a failure. Truncated at 256 steps by ``TimeLimit`` and on a physics
    error.

    ## Realism

    ``realism="ideal"`` (default) is the simulation as documented above; ``"lab"`` and
    ``"field"`` add the real-cell imperfections of :mod:`gromp_envs.core.realism` (calibration
    bias and noise of ``proprio``, command latency, set-point error, series compliance, one
    disturbance pulse on the cover after it first touches the remote body, a per-episode
    offset of the remote body (body ``battery_body``) in the table plane, gel-camera noise,
    illumination drift, marker dropout and flow noise), each also a keyword with its unit and
    lab value documented there (e.g. ``realism="lab", latency=2``). Its yaw turns the rails,
    so the closing direction turns with it.

    ## Arguments

    All :class:`~gromp_envs.core.base.GrompEnv` keywords plus:

    | keyword | default | meaning |
    |---------|---------|---------|
    | ``primitive_speed`` | 0.06 | speed of the sliding primitive (m/s) |

    Reset spread (see Starting State; scalars are half-widths of uniform noise, pairs
    intervals; narrow them for a "handoff" close to the part as in the paper's demonstrations):

    | keyword | default | meaning |
    |---------|---------|---------|
    | ``start_back_range`` | (0.05, 0.06) | distance behind the closed position (m) |
    | ``start_height_range`` | (0.003, 0.008) | height above the closed position (m) |
    | ``start_lateral_range`` | 0.003 | half-width of the sideways offset (m) |
    | ``start_yaw_range`` | 8 deg | half-width of the yaw (rad) |
    | ``start_tilt_range`` | 3 deg | half-width of the tilt (rad) |
    | ``inhand_range`` | (3 mm, 1 mm, 4 deg) | half-widths of the in-hand ``(y, z, theta)`` noise |

    ## Cameras

    ``render_camera=`` (``gym.make`` keyword) takes a camera name, a camera id or ``-1``
    (free camera); ``render_mode="rgb_array"`` frames and ``render_mode="human"`` use it.

    * ``task_cam``: default: along the closing direction from beyond the remote (+x), above: the
      remote body and the cover between the pads.
    * ``side_cam``: from the front right, above.
    * ``wrist_cam``: fixed to the hand, across the finger plane (every task has it).

    ## Version History

    * v1: the revised physics: the grasp sticks until ``2 mu F_grip`` (no-slip post-solver,
      convex-mesh gel pads), the gel shear follows the pad load and springs back, reset
      options are validated; the pads hold the skirts by their lower edge (in-hand ``z`` 9 mm,
      was -2 mm), off the remote body, and towards the cover's back end (in-hand ``y``
      14 mm, was 0), so the gel sees where the skirts end. Adds the realism keywords
      (``realism=``, all off by default, see :mod:`gromp_envs.core.realism`). ``gym.make``
      of the ``-v0`` id raises Gymnasium's ``DeprecatedEnv`` naming ``-v1``: the v0
      behaviour is not kept.
    * v0: initial release.
    """

    model_file: ClassVar[str] = "battery_cover/battery_cover.xml"
    fixture_body = "battery_body"
    start_spread_keys: ClassVar[tuple[str, ...]] = (
        "start_back_range",
        "start_height_range",
        "start_lateral_range",
        "start_yaw_range",
        "start_tilt_range",
        "inhand_range",
    )
    object_width: ClassVar[float] = 0.035
    workspace_low: ClassVar[tuple[float, float, float]] = (-0.12, -0.08, 0.01)
    workspace_high: ClassVar[tuple[float, float, float]] = (0.08, 0.08, 0.2)
    default_grip_force: ClassVar[float] = 8.0
    inhand_nominal: ClassVar[tuple[float, float, float]] = (0.014, 0.009, 0.0)
    inhand_range: ClassVar[tuple[float, float, float]] = (0.003, 0.001, math.radians(4.0))
    #: Handoff ranges: distance behind / height above the closed pose (m), lateral offset (m),
    #: yaw and tilt (rad).
    start_back_range: ClassVar[tuple[float, float]] = (0.05, 0.06)
    start_height_range: ClassVar[tuple[float, float]] = (0.003, 0.008)
    start_lateral_range: ClassVar[float] = 0.003
    start_yaw_range: ClassVar[float] = math.radians(8.0)
    start_tilt_range: ClassVar[float] = math.radians(3.0)
    #: Judge precondition (the cover is on its rails near its seat): at most
    #: ``primitive_stroke`` behind the closed position (m), and within these sideways and
    #: vertical offsets (m) and tilt (rad).
    primitive_stroke: ClassVar[float] = 0.005
    precondition_lateral: ClassVar[float] = 0.001
    precondition_height: ClassVar[float] = 0.0008
    precondition_tilt: ClassVar[float] = math.radians(4.0)
    #: Seated tolerances: along the stop, sideways, vertical (m), tilt (rad).
    seat_x_tol: ClassVar[float] = 0.0006
    seat_yz_tol: ClassVar[float] = 0.0005
    seat_tilt_tol: ClassVar[float] = math.radians(2.0)
    #: The catch counts as sprung back when less than this far down (m); the tab counts as past
    #: the catch's face when no more than this behind it (m: contact penetration when pulled).
    catch_up_tol: ClassVar[float] = 0.00025
    latch_face_tol: ClassVar[float] = 0.0002
    primitive_overtravel: ClassVar[float] = 0.001
    primitive_max_lead: ClassVar[float] = 0.003

    def __init__(self, *, primitive_speed: float = 0.06, **kwargs: Any) -> None:
        if not (math.isfinite(primitive_speed) and primitive_speed > 0):
            raise ValueError(f"primitive_speed must be positive, got {primitive_speed}")
        self.primitive_speed = float(primitive_speed)
        super().__init__(**kwargs)

    # ------------------------------------------------------------------ model
    def _init_task(self) -> None:
        model = self.model
        self._body_id = int(model.body("battery_body").id)
        self._seat_site = int(model.site("battery_seat").id)
        self._tab_site = int(model.site("battery_latch_tab").id)
        self._catch_face_site = int(model.site("battery_catch_face").id)
        self._catch_qpos = int(model.joint("battery_catch_slide").qposadr[0])
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        self._T_s_seat = Physics(model, data).site_pose(self._seat_site)
        # the cover frame is the object frame turned by GRASP_ROT (see battery_cover_part.xml)
        self._T_o_cover = np.eye(4)
        self._T_o_cover[:3, :3] = GRASP_ROT.T
        self._T_so_seated = self._T_s_seat @ se3_inv(self._T_o_cover)

    # ------------------------------------------------------------------ reset
    def _sample_tool_pose(self) -> NDArray[np.float64]:
        rng = self.np_random
        back = rng.uniform(*self.start_back_range)
        up = rng.uniform(*self.start_height_range)
        side = rng.uniform(-self.start_lateral_range, self.start_lateral_range)
        tilt = rng.uniform(-self.start_tilt_range, self.start_tilt_range, size=2)
        yaw = rng.uniform(-self.start_yaw_range, self.start_yaw_range)
        T_so = self._T_so_seated.copy()
        T_so[:3, :3] = rot_xyz([tilt[0], tilt[1], yaw]) @ T_so[:3, :3]
        T_so[:3, 3] = T_so[:3, 3] + self._T_s_seat[:3, :3] @ np.array([-back, side, up])
        return T_so @ se3_inv(inhand_se2_to_matrix(self.inhand_nominal))

    @property
    def seat_pose(self) -> NDArray[np.float64]:
        """World pose (4x4) of the seat frame (x the closing direction, z up)."""
        return self._T_s_seat.copy()

    @property
    def seated_object_pose(self) -> NDArray[np.float64]:
        """Object pose ``T_so`` (4x4) of the closed cover."""
        return self._T_so_seated.copy()

    # ---------------------------------------------------------------- success
    def seat_state(self, data: mujoco.MjData | None = None) -> SeatState:
        """Cover pose relative to its closed position (:class:`SeatState`)."""
        physics = self.physics if data is None else Physics(self.model, data)
        return cover_seat_state(self._T_s_seat, physics.object_pose() @ self._T_o_cover)

    def latched(self, data: mujoco.MjData | None = None) -> bool:
        """Whether the latch tab is past the catch and the catch has sprung back up."""
        data = self.data if data is None else data
        x_seat = self._T_s_seat[:3, 0]
        tab = float(data.site_xpos[self._tab_site] @ x_seat)
        face = float(data.site_xpos[self._catch_face_site] @ x_seat)
        return bool(
            tab > face - self.latch_face_tol and data.qpos[self._catch_qpos] > -self.catch_up_tol
        )

    def seated(self, data: mujoco.MjData | None = None) -> bool:
        """Whether the cover is closed: against the stop, in the rails and not tilted."""
        st = self.seat_state(data)
        return bool(
            abs(st.offset[0]) <= self.seat_x_tol
            and np.all(np.abs(st.offset[1:]) <= self.seat_yz_tol)
            and st.tilt <= self.seat_tilt_tol
        )

    def _success_precondition(self) -> bool:
        # The contact phase was reached: the cover rides in the grooves within a short stroke of
        # its seat. A cover lowered onto the rail line far behind the seat has not been slid.
        st = self.seat_state()
        return bool(
            -self.primitive_stroke <= st.offset[0] < self.seat_x_tol
            and abs(st.offset[1]) < self.precondition_lateral
            and abs(st.offset[2]) < self.precondition_height
            and st.tilt < self.precondition_tilt
        )

    def _success_primitive(self, physics: Physics, controller: HandController) -> bool:
        st = self.seat_state(physics.data)
        remaining = float(np.clip(-st.offset[0], 0.0, self.primitive_stroke))
        stroke = remaining + self.primitive_overtravel
        error = guarded_linear_move(
            physics,
            controller,
            self._simulate,
            self._T_s_seat[:3, 0],
            stroke,
            speed=self.primitive_speed,
            max_lead=self.primitive_max_lead,
        )
        data = physics.data
        return error is None and self.seated(data) and self.latched(data)

    # ----------------------------------------------------------------- reward
    def _dense_reward_terms(self, success: bool) -> dict[str, float]:
        st = self.seat_state()
        return {
            "reward_align": 1.0 - math.tanh(200.0 * float(np.linalg.norm(st.offset[1:]))),
            "reward_slide": float(np.clip(1.0 - abs(st.offset[0]) / 0.05, 0.0, 1.0)),
            "reward_success": 5.0 * float(success),
        }

    def _task_info(self) -> dict[str, Any]:
        st = self.seat_state()
        return {"cover_offset": st.offset.copy(), "cover_tilt": st.tilt, "latched": self.latched()}

"""Hexagonal peg insertion with 0.25 mm radial clearance (``gromp_envs/PegInsertion-v1``)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import mujoco
import numpy as np
from numpy.typing import NDArray

from gromp_envs.core.base import GrompEnv
from gromp_envs.core.controller import HandController
from gromp_envs.core.mjcf import (
    add_boxes,
    add_convex_meshes,
    hex_prism_boxes,
    hex_tube_boxes,
    hex_tube_chamfer_prisms,
)
from gromp_envs.core.physics import Physics
from gromp_envs.core.primitives import TOP_DOWN
from gromp_envs.geometry import rot_xyz

#: Wall thickness of the collar around the hole (m).
WALL = 0.004
#: Default 45 deg chamfer of the hole's mouth (m): a C0.5 edge break.
DEFAULT_CHAMFER = 0.0005


class PegInsertionEnv(GrompEnv):
    """Insert a hexagonal peg, held in a slip-prone gel-pad grasp, into a tight hexagonal hole.

    ## Description

    The simulated version of the peg-insertion task of GrOMP (van den Bogert et al.): a 25 mm
    (across flats) hexagonal aluminium prism, 50 mm long, must be inserted into a hexagonal hole
    with 0.25 mm radial clearance. The hole is the bore of a narrow hexagonal collar (4 mm walls,
    40 mm tall, 35 mm deep) standing on the table, so there is empty space around its mouth: a peg
    plunged beside the hole hits the table and has to be lifted again. The peg is held between
    two GelSlim-like gel pads by friction only (a constant squeezing force per pad): contact with
    the collar makes it slide and rotate in the finger plane, which the tactile shear field
    observes. The hand is a floating 6-DoF wrist driven by a Cartesian impedance controller
    towards the commanded pose. The grasp sticks until the load reaches its friction limit
    (``2 mu F_grip`` = 10 N along the pads with the default 5 N per pad), then slides.

    In-hand degrees of freedom the task exercises (``info["T_to"]`` is the full SE(3) in-hand
    pose, ``info["inhand_se2"]`` its finger-plane part ``(y, z, theta)``): the peg slides up the
    fingers (``z``) when pressed on the rim, sideways along the pads (``y``) and turns about the
    pad normal (``theta``) when dragged across the rim or pushed sideways in the mouth. The
    out-of-plane rotations (about the peg's axis, which would turn its held flats off the pads)
    and the pinch direction stay fixed to within a fraction of a degree / millimetre.

    ## Action Space

    ``action_mode="absolute"`` (default): ``Box(9,)`` float32, the commanded tool pose ``T_st``
    as pose9 ``[x, y, z, r1(3), r2(3)]`` in the world frame (metres; ``r1, r2`` the first two
    columns of the rotation, Gram-Schmidt orthonormalised). The position is clipped to the
    workspace ``x, y in [-0.12, 0.12]``, ``z in [0.0, 0.25]`` m; the rotation is free.

    ``action_mode="delta"``: ``Box(-1, 1, (6,))`` float32, a twist increment ``[omega, v]`` in
    world axes applied to the previous command, scaled by ``delta_rot_scale`` rad (default 0.05)
    and ``delta_pos_scale`` m (default 0.01).

    ## Observation Space

    | key | shape | dtype | content |
    |-----|-------|-------|---------|
    | ``proprio`` | (9,) | float32 | measured tool pose ``T_st`` as pose9 (m, unitless) |
    | ``shear`` | (4, 13, 18) | float32 | gel displacement (mm), channels below |
    | ``tactile_rgb`` | (2, 104, 144, 3) | uint8 | raw gel images (left, right) [1] |

    [1] only with ``obs_tactile_rgb=True``.

    Shear channels: ``0 = x_L`` (left pad, along its image columns ``u`` = tool -y),
    ``1 = y_L`` (left, along rows ``v`` = tool +z), ``2 = x_R`` (right pad, ``u`` = tool +y),
    ``3 = y_R`` (right, ``v`` = tool +z); 13 rows (v) x 18 columns (u), 1.75 mm pitch.

    ## Rewards

    Sparse (default): ``1.0`` on the step the task succeeds, else ``0.0``. With
    ``dense_reward=True`` the reward is the sum of ``reward_reach = 1 - tanh(20 d)`` (``d``: peg
    tip to hole mouth centre, m), ``reward_insert`` (insertion depth / hole depth, clipped to
    [0, 1]) and ``reward_success = 5`` on success; the components are in ``info``.

    ## Starting State

    Handoff: the peg is in the grasp with in-hand pose ``y ~ U(-3, 3) mm``,
    ``z ~ 12 mm + U(-3, 3) mm`` (peg centre below the pinch centre along the fingers; the peg
    sticks out about 24 mm beyond the pads), ``theta ~ U(-5, 5) deg`` about the pad normal. The
    hand points down with its peg tip ``10-30 mm`` above the mouth, offset ``U(-12, 12) mm`` in
    x and y, yaw ``U(-10, 10) deg`` and tilt ``U(-3, 3) deg`` about world x and y. The grasp then
    settles for 0.2 s.

    ## Episode End

    Terminated on success or when the peg leaves the grasp (no pad touches it or it is more than
    4 cm from the pinch centre). Success is judged as in the paper by one judge,
    :meth:`~gromp_envs.core.base.GrompEnv.check_success` (judge version 2), used every step and
    after the policy horizon alike. Precondition (the contact phase was reached): the peg tip is
    at least ``precondition_depth`` = 2 mm below the mouth, inside the bore, within
    ``precondition_radial`` = 1 mm of the hole axis. Primitive: on a scratch copy of the state
    the gripper is released and the peg must fall to the bottom of the hole (tip within 2 mm of
    the bottom, axis within 3 deg of vertical, within 2 mm of the axis). A peg hovering aligned
    above the mouth is a failure, however close. Truncated at 256 steps by ``TimeLimit`` and on a
    physics error (``info["physics_error"]``).

    ## Realism

    ``realism="ideal"`` (default) is the simulation as documented above; ``"lab"`` and
    ``"field"`` add the real-cell imperfections of :mod:`gromp_envs.core.realism` (calibration
    bias and noise of ``proprio``, command latency, set-point error, series compliance, one
    disturbance pulse on the peg after it first touches the collar, a per-episode offset
    of the collar (body ``collar``) in the table plane, gel-camera noise, illumination drift,
    marker dropout and flow noise), each also a keyword with its unit and lab value
    documented there (e.g. ``realism="lab", latency=2``). At ``"lab"`` the collar
    moves by 0.3 mm per axis (standard deviation), more than the 0.25 mm clearance.

    ## Arguments

    All :class:`~gromp_envs.core.base.GrompEnv` keywords (``render_mode``, ``action_mode``,
    ``tactile``, ``obs_tactile_rgb``, ``control_dt``, ``timestep``, ``grip_force``, gains,
    ``dense_reward``, ...) plus:

    | keyword | default | meaning |
    |---------|---------|---------|
    | ``peg_across_flats`` | 0.025 | peg width across flats (m) |
    | ``clearance`` | 0.00025 | radial clearance of the hole (m) |
    | ``peg_length`` | 0.05 | peg length (m) |
    | ``peg_mass`` | 0.073 | peg mass (kg) |
    | ``hole_depth`` | 0.035 | hole depth (m) |
    | ``collar_height`` | 0.04 | collar height above the table (m) |
    | ``chamfer`` | 0.0005 | 45 deg chamfer of the hole's mouth edge (m); 0: a sharp edge |

    The default chamfer is the edge break a machined part carries unless its drawing says
    otherwise: the general note "break all sharp edges 0.5 x 45 deg" (C0.5, ISO 13715 edge
    notation) of metric machining drawings. It widens the mouth by 0.5 mm per side and leaves
    the 0.25 mm radial clearance of the bore unchanged below it.

    Reset spread (see Starting State; scalars are half-widths of uniform noise, pairs
    intervals; narrow them for a "handoff" close to the part as in the paper's demonstrations):

    | keyword | default | meaning |
    |---------|---------|---------|
    | ``start_height_range`` | (0.01, 0.03) | interval of the peg tip's height above the mouth (m) |
    | ``start_xy_range`` | 0.012 | half-width of the hand's x and y offset (m) |
    | ``start_yaw_range`` | 10 deg | half-width of the yaw about world z (rad) |
    | ``start_tilt_range`` | 3 deg | half-width of the tilt about world x and y (rad) |
    | ``inhand_range`` | (3 mm, 3 mm, 5 deg) | half-widths of the in-hand ``(y, z, theta)`` noise |

    ## Cameras

    ``render_camera=`` (``gym.make`` keyword) takes a camera name, a camera id or ``-1``
    (free camera); ``render_mode="rgb_array"`` frames and ``render_mode="human"`` use it.

    * ``task_cam``: default: in front of the collar (-y), above; the fingers close along x, so
      the peg between the pads and the collar are both in view.
    * ``side_cam``: low, from the front right: the peg tip and the mouth of the hole.
    * ``wrist_cam``: fixed to the hand, across the finger plane (every task has it).

    ## Version History

    * v1: the revised physics: the grasp sticks until ``2 mu F_grip`` (no-slip post-solver,
      convex-mesh gel pads), the gel shear follows the pad load and springs back, reset
      options are validated; the hole has a 0.5 mm ``chamfer``. Adds the realism keywords
      (``realism=``, all off by default, see :mod:`gromp_envs.core.realism`). ``gym.make`` of
      the ``-v0`` id raises Gymnasium's ``DeprecatedEnv`` naming ``-v1``: the v0 behaviour is
      not kept.
    * v0: initial release.
    """

    model_file: ClassVar[str] = "peg_insertion/peg_insertion.xml"
    fixture_body = "collar"
    start_spread_keys: ClassVar[tuple[str, ...]] = (
        "start_height_range",
        "start_xy_range",
        "start_yaw_range",
        "start_tilt_range",
        "inhand_range",
    )
    workspace_low: ClassVar[tuple[float, float, float]] = (-0.12, -0.12, 0.0)
    workspace_high: ClassVar[tuple[float, float, float]] = (0.12, 0.12, 0.25)
    default_grip_force: ClassVar[float] = 5.0
    inhand_nominal: ClassVar[tuple[float, float, float]] = (0.0, 0.012, 0.0)
    inhand_range: ClassVar[tuple[float, float, float]] = (0.003, 0.003, math.radians(5.0))
    #: Reset ranges of the hand: tip height above the mouth (m), xy offset (m), yaw, tilt (rad).
    start_height_range: ClassVar[tuple[float, float]] = (0.01, 0.03)
    start_xy_range: ClassVar[float] = 0.012
    start_yaw_range: ClassVar[float] = math.radians(10.0)
    start_tilt_range: ClassVar[float] = math.radians(3.0)
    #: Judge precondition: peg tip at least this far below the mouth (m) and at most this far
    #: from the hole axis (m), i.e. inside the bore with 0.25 mm clearance.
    precondition_depth: ClassVar[float] = 0.002
    precondition_radial: ClassVar[float] = 0.001
    #: Success tolerances: tip above the bottom (m), axis tilt (rad).
    success_bottom_tol: ClassVar[float] = 0.002
    success_tilt_tol: ClassVar[float] = math.radians(3.0)

    def __init__(
        self,
        *,
        peg_across_flats: float = 0.025,
        clearance: float = 0.00025,
        peg_length: float = 0.05,
        peg_mass: float = 0.073,
        hole_depth: float = 0.035,
        collar_height: float = 0.04,
        chamfer: float = DEFAULT_CHAMFER,
        **kwargs: Any,
    ) -> None:
        sizes = {
            "peg_across_flats": peg_across_flats,
            "peg_length": peg_length,
            "peg_mass": peg_mass,
            "hole_depth": hole_depth,
            "collar_height": collar_height,
        }
        for name, value in sizes.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value}")
        if not (math.isfinite(clearance) and clearance >= 0):
            raise ValueError(f"clearance must be non-negative, got {clearance}")
        if hole_depth >= collar_height:
            raise ValueError("hole_depth must be smaller than collar_height")
        if not (math.isfinite(chamfer) and 0 <= chamfer < min(WALL, hole_depth)):
            raise ValueError(
                f"chamfer must be in [0, {min(WALL, hole_depth)}) m (below the wall thickness "
                f"and the hole depth), got {chamfer}"
            )
        self.peg_across_flats = float(peg_across_flats)
        self.clearance = float(clearance)
        self.peg_length = float(peg_length)
        self.peg_mass = float(peg_mass)
        self.hole_depth = float(hole_depth)
        self.collar_height = float(collar_height)
        self.chamfer = float(chamfer)
        self.wall = WALL
        self._object_width = self.peg_across_flats
        super().__init__(**kwargs)

    # ------------------------------------------------------------------ model
    @property
    def object_width(self) -> float:  # type: ignore[override]
        """Peg width between the pads (m)."""
        return self._object_width

    def _build_task(self, spec: mujoco.MjSpec) -> None:
        hole = self.peg_across_flats + 2.0 * self.clearance
        collar = spec.body("collar")
        hard = spec.find_default("hard")
        straight = self.collar_height - self.chamfer  # the walls below the chamfer
        add_boxes(
            collar,
            hex_tube_boxes(hole, self.wall, straight, center_z=straight / 2),
            "hole_wall",
            default=hard,
            material="fixture",
        )
        if self.chamfer > 0:
            add_convex_meshes(
                spec,
                collar,
                hex_tube_chamfer_prisms(hole, self.wall, self.chamfer, self.collar_height),
                "hole_chamfer",
                default=hard,
                material="fixture",
            )
        bottom_h = self.collar_height - self.hole_depth
        add_boxes(
            collar,
            hex_prism_boxes(hole + 2.0 * self.wall, bottom_h, center_z=bottom_h / 2),
            "hole_bottom",
            default=hard,
            material="fixture",
        )
        spec.site("hole_bottom").pos = np.array([0.0, 0.0, bottom_h])
        spec.site("hole_mouth").pos = np.array([0.0, 0.0, self.collar_height])

        peg = spec.body("object")
        geoms = add_boxes(
            peg,
            hex_prism_boxes(self.peg_across_flats, self.peg_length),
            "peg",
            default=hard,
            material="part",
        )
        # only box 0 carries the two flats facing the pads; the other two (whose flats face
        # +-60 deg) are excluded from pad contacts (contype 4, see gripper.xml)
        for geom in geoms[1:]:
            geom.contype = 4
            geom.conaffinity = 1
        # explicit inertia of a solid hexagonal prism (the three boxes overlap)
        side = self.peg_across_flats / math.sqrt(3.0)
        m = self.peg_mass
        i_axial = m * 5.0 / 12.0 * side**2
        i_trans = m * (5.0 / 24.0 * side**2 + self.peg_length**2 / 12.0)
        peg.explicitinertial = True
        peg.mass = m
        peg.ipos = np.zeros(3)
        peg.inertia = np.array([i_trans, i_trans, i_axial])
        spec.site("peg_tip").pos = np.array([0.0, 0.0, self.peg_length / 2])

    def _init_task(self) -> None:
        self._collar_id = int(self.model.body("collar").id)
        self._bottom_site = int(self.model.site("hole_bottom").id)
        self._mouth_site = int(self.model.site("hole_mouth").id)
        self._tip_site = int(self.model.site("peg_tip").id)

    # ------------------------------------------------------------------ reset
    def _sample_tool_pose(self) -> NDArray[np.float64]:
        rng = self.np_random
        yaw = rng.uniform(-self.start_yaw_range, self.start_yaw_range)
        tilt = rng.uniform(-self.start_tilt_range, self.start_tilt_range, size=2)
        xy = rng.uniform(-self.start_xy_range, self.start_xy_range, size=2)
        height = rng.uniform(*self.start_height_range)
        T = np.eye(4)
        T[:3, :3] = rot_xyz([tilt[0], tilt[1], yaw]) @ TOP_DOWN
        tip_below_tool = self.inhand_nominal[1] + self.peg_length / 2
        mouth = np.array([0.0, 0.0, self.collar_height])
        T[:3, 3] = mouth + np.array([xy[0], xy[1], height + tip_below_tool])
        return T

    # ---------------------------------------------------------------- success
    def peg_tip(self, data: mujoco.MjData | None = None) -> NDArray[np.float64]:
        """World position of the peg tip."""
        data = self.data if data is None else data
        return data.site_xpos[self._tip_site].copy()

    def peg_depth(self, data: mujoco.MjData | None = None) -> float:
        """How far the peg tip is below the hole mouth (m; negative above it)."""
        data = self.data if data is None else data
        return float(data.site_xpos[self._mouth_site][2] - data.site_xpos[self._tip_site][2])

    def peg_tilt(self, data: mujoco.MjData | None = None) -> float:
        """Angle between the peg axis and the hole axis (world -z), rad."""
        data = self.data if data is None else data
        axis_z = data.xmat[self.physics.object_body].reshape(3, 3)[:, 2]
        return float(np.arccos(np.clip(-axis_z[2], -1.0, 1.0)))

    def _radial_offset(self, data: mujoco.MjData) -> float:
        tip = data.site_xpos[self._tip_site]
        mouth = data.site_xpos[self._mouth_site]
        return float(np.hypot(tip[0] - mouth[0], tip[1] - mouth[1]))

    def _success_precondition(self) -> bool:
        # The contact phase was reached: the tip is inside the bore, past the mouth's edge, and
        # near the hole axis. A peg hovering aligned above the mouth would fall in on release;
        # it has not been inserted and is judged a failure.
        return bool(
            self.peg_depth() >= self.precondition_depth
            and self._radial_offset(self.data) < self.precondition_radial
        )

    def _success_primitive(self, physics: Physics, controller: HandController) -> bool:
        data = physics.data
        controller.set_grip(data, -self.grip_force)  # open the fingers
        body = physics.object_body

        def settled(d: mujoco.MjData) -> bool:
            # stop early once the peg rests (at the bottom or stuck)
            return self._peg_at_bottom(d) or float(np.linalg.norm(d.cvel[body])) < 1e-3

        start = data.time
        error = self._simulate_until(
            data,
            lambda d: d.time - start > 0.1 and settled(d),
            int(round(self.primitive_time / self.model.opt.timestep)),
        )
        return error is None and self._peg_at_bottom(data)

    def _peg_at_bottom(self, data: mujoco.MjData) -> bool:
        bottom_z = data.site_xpos[self._bottom_site][2]
        tip_z = data.site_xpos[self._tip_site][2]
        return bool(
            tip_z - bottom_z < self.success_bottom_tol
            and self.peg_tilt(data) < self.success_tilt_tol
            and self._radial_offset(data) < 0.002
        )

    # ----------------------------------------------------------------- reward
    def _dense_reward_terms(self, success: bool) -> dict[str, float]:
        tip = self.data.site_xpos[self._tip_site]
        mouth = self.data.site_xpos[self._mouth_site]
        dist = float(np.linalg.norm(tip - mouth))
        return {
            "reward_reach": 1.0 - math.tanh(20.0 * dist),
            "reward_insert": float(np.clip(self.peg_depth() / self.hole_depth, 0.0, 1.0)),
            "reward_success": 5.0 * float(success),
        }

    def _task_info(self) -> dict[str, Any]:
        return {"peg_depth": self.peg_depth(), "peg_tilt": self.peg_tilt()}

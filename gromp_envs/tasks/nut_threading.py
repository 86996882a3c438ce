"""Nut threading: an M20 x 2.5 hex nut screwed onto an M20 bolt fixed vertically.

The threads are real contact geometry, not a joint: the bolt carries a continuous external thread
ridge and the nut an internal one, each made of capsules whose axes are chords of a right-handed
helix of the ISO coarse lead (2.5 mm). The nut's ridge is interrupted (by default 8 teeth per
turn, one chord in three) to keep the contact count and the cost of a fully engaged nut low; it
still sits between two turns of the bolt ridge all around and over the whole nut height. So the
nut moves along the bolt only by turning (2.5 mm per turn), a straight push stops on the first
thread, a nut tilted by 4 degrees or more jams on the thread start instead of going on (held
stiffly, it still catches at 3 degrees), and a threaded nut resists a straight pull.

Why capsules and not MuJoCo's ``mujoco.sdf.nut`` / ``mujoco.sdf.bolt`` plugins: those SDFs are
written in absolute units with a hard-coded lead of 1/12 m (83 mm), a 1 m hexagon and a 1 m
shank; only ``radius`` is configurable and SDF geoms take no scale (a mesh ``scale`` changes only
the rendered marching-cubes mesh). With ``radius=0.01`` the thread profile (up to 42 mm deep) is
deeper than the bolt is thick and the metre-sized head stays, so an M20-sized nut falls through
or is ejected; even at their own scale they run below 1000 steps/s. Native mesh SDFs (``needsdf``
octrees) of a true M20 profile take seconds to compile and their sampled SDF-SDF contacts let the
nut wobble by several degrees and skip threads. Capsule pairs use exact analytic collisions, so
the thread flanks are hard, deterministic and fast (thousands of steps per second).

Conventions: the bolt frame ``b`` has z along the thread axis (up), origin at the bottom of the
bolt head; the nut (body ``object``) has z along its axis, origin at its centre. A positive
*turn* tightens the nut (clockwise seen from above, i.e. negative rotation about bolt +z).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import mujoco
import numpy as np
from numpy.typing import NDArray

from gromp_envs.core.base import GrompEnv
from gromp_envs.core.controller import HandController
from gromp_envs.core.mjcf import load_spec
from gromp_envs.core.physics import Physics
from gromp_envs.core.primitives import TOP_DOWN
from gromp_envs.geometry import rot_xyz

#: Asset files of the task, relative to ``gromp_envs/assets``.
BOLT_XML = "nut_threading/bolt.xml"
NUT_XML = "nut_threading/nut.xml"
NUT_BOLT_XML = "nut_threading/nut_bolt.xml"

#: Name of the bolt body and of the grasped nut body.
BOLT_BODY = "bolt"
NUT_BODY = "object"


@dataclass(frozen=True)
class ThreadGeometry:
    """Capsule model of an ISO metric coarse thread pair (defaults: M20 x 2.5).

    Each ridge is a chain of capsules whose axes are chords of a helix. The bolt ridge crest is
    the major diameter; the nut ridge crest is the nut's minor diameter; the nut ridge sits half
    a pitch from the bolt ridge, so the axial play is set by the two helix radii.

    Attributes:
        pitch: Lead of the (single-start, right-handed) thread (m).
        ridge_radius: Radius of every ridge capsule (m).
        bolt_ridge_radius: Helix radius of the bolt ridge's centre line (m).
        nut_ridge_radius: Helix radius of the nut ridge's centre line (m).
        bolt_thread_start: Bolt-frame z where the threaded shank starts (top of the head, m).
        bolt_thread_length: Length of the threaded shank (m).
        nut_thickness: Nut height along its axis (m).
        segments_per_turn: Capsules per helix turn (chord sag ``r (1 - cos(pi / n))``).
        nut_ridge_stride: Keep one nut-ridge chord in ``nut_ridge_stride`` (1: continuous ridge;
            3: ``segments_per_turn / 3`` teeth per turn, a third of the contacts).
    """

    pitch: float = 2.5e-3
    ridge_radius: float = 0.55e-3
    bolt_ridge_radius: float = 9.45e-3
    nut_ridge_radius: float = 9.30e-3
    bolt_thread_start: float = 12.5e-3
    bolt_thread_length: float = 30.0e-3
    nut_thickness: float = 16.0e-3
    segments_per_turn: int = 24
    nut_ridge_stride: int = 3

    def __post_init__(self) -> None:
        for name in (
            "pitch",
            "ridge_radius",
            "bolt_ridge_radius",
            "nut_ridge_radius",
            "bolt_thread_length",
            "nut_thickness",
        ):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"ThreadGeometry.{name} must be a positive number, got {value!r}")
        if not isinstance(self.segments_per_turn, int) or self.segments_per_turn < 8:
            raise ValueError(
                f"ThreadGeometry.segments_per_turn must be an int >= 8, got "
                f"{self.segments_per_turn!r}"
            )
        if not isinstance(self.nut_ridge_stride, int) or not (
            1 <= self.nut_ridge_stride <= self.segments_per_turn // 4
        ):
            raise ValueError(
                "ThreadGeometry.nut_ridge_stride must be an int in [1, segments_per_turn // 4] "
                f"(at least four teeth per turn), got {self.nut_ridge_stride!r}"
            )
        if self.ridge_radius >= self.pitch / 4:
            raise ValueError(
                f"ridge_radius {self.ridge_radius} must be below pitch / 4 = {self.pitch / 4} so "
                "the two ridges interleave"
            )
        overlap = (self.bolt_ridge_radius + self.ridge_radius) - (
            self.nut_ridge_radius - self.ridge_radius
        )
        if not overlap > self.ridge_radius:
            raise ValueError(
                f"the nut crest (radius {self.nut_ridge_radius - self.ridge_radius}) must reach "
                f"inside the bolt crest (radius {self.bolt_ridge_radius + self.ridge_radius}) by "
                "more than ridge_radius, or the threads do not engage"
            )

    @property
    def major_diameter(self) -> float:
        """Bolt thread crest diameter (m)."""
        return 2.0 * (self.bolt_ridge_radius + self.ridge_radius)

    @property
    def nut_minor_diameter(self) -> float:
        """Nut thread crest diameter (m)."""
        return 2.0 * (self.nut_ridge_radius - self.ridge_radius)

    @property
    def axial_play(self) -> float:
        """Axial travel of the nut each way from the centred pose before the ridges touch (m)."""
        dr = self.bolt_ridge_radius - self.nut_ridge_radius
        reach = (2.0 * self.ridge_radius) ** 2 - dr**2
        return self.pitch / 2.0 - math.sqrt(max(reach, 0.0))

    @property
    def bolt_thread_top(self) -> float:
        """Bolt-frame z of the end of the thread (m)."""
        return self.bolt_thread_start + self.bolt_thread_length


#: The thread of the task: M20 x 2.5 coarse.
M20 = ThreadGeometry()


def helix_polyline(
    radius: float,
    pitch: float,
    z_start: float,
    z_end: float,
    segments_per_turn: int,
    phase: float = 0.0,
) -> NDArray[np.float64]:
    """Vertices of a chord polyline on the right-handed helix ``z = phase + pitch * theta / 2pi``.

    Vertices are spaced ``2 pi / segments_per_turn`` apart in ``theta`` and all lie on the helix
    with ``z_start <= z <= z_end``.

    Args:
        radius: Helix radius (m).
        pitch: Lead per turn (m).
        z_start: Lowest admissible vertex height (m).
        z_end: Highest admissible vertex height (m).
        segments_per_turn: Chords per turn.
        phase: Height of the helix at ``theta = 0`` (m).

    Returns:
        ``(n, 3)`` vertex positions, ``n >= 2``.

    Raises:
        ValueError: on non-positive sizes or when the range holds fewer than two vertices.
    """
    if not (radius > 0 and pitch > 0 and segments_per_turn >= 3):
        raise ValueError("radius and pitch must be positive and segments_per_turn >= 3")
    dz = pitch / segments_per_turn
    k0 = math.ceil((z_start - phase) / dz - 1e-9)
    k1 = math.floor((z_end - phase) / dz + 1e-9)
    if k1 - k0 < 1:
        raise ValueError(f"helix range [{z_start}, {z_end}] holds fewer than two vertices")
    k = np.arange(k0, k1 + 1, dtype=np.float64)
    theta = k * (2.0 * math.pi / segments_per_turn)
    return np.stack([radius * np.cos(theta), radius * np.sin(theta), phase + k * dz], axis=-1)


def _add_ridge(
    body: mujoco.MjsBody,
    default: mujoco.MjsDefault,
    vertices: NDArray,
    radius: float,
    prefix: str,
    stride: int = 1,
) -> int:
    count = 0
    for i in range(0, len(vertices) - 1, stride):
        geom = body.add_geom(default=default)
        geom.name = f"{prefix}{count}"
        geom.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        geom.fromto = np.concatenate([vertices[i], vertices[i + 1]])
        geom.size = np.array([radius, 0.0, 0.0])
        count += 1
    return count


def add_thread_geoms(
    spec: mujoco.MjSpec,
    geometry: ThreadGeometry = M20,
    bolt_body: str = BOLT_BODY,
    nut_body: str = NUT_BODY,
    prefix: str = "",
) -> tuple[int, int]:
    """Add the helical thread ridges to the bolt and nut bodies of a spec.

    Uses the default classes ``bolt_thread`` and ``nut_thread`` of ``bolt.xml`` / ``nut.xml``
    (with ``prefix`` if they were attached with one). The bolt ridge runs over the threaded
    shank; the nut ridge over the nut's thickness, half a pitch out of phase.

    Returns:
        Number of capsules added to the bolt and to the nut.

    Raises:
        ValueError: if a body or default class is missing from the spec.
    """
    bodies, defaults = {}, {}
    for key, name, cls in (
        ("bolt", bolt_body, "bolt_thread"),
        ("nut", nut_body, "nut_thread"),
    ):
        bodies[key] = spec.body(name)
        defaults[key] = spec.find_default(prefix + cls)
        if bodies[key] is None:
            raise ValueError(f"spec has no body named {name!r}")
        if defaults[key] is None:
            raise ValueError(f"spec has no default class {prefix + cls!r}")
    g, rho = geometry, geometry.ridge_radius
    bolt_v = helix_polyline(
        g.bolt_ridge_radius,
        g.pitch,
        g.bolt_thread_start + rho,
        g.bolt_thread_top - rho,
        g.segments_per_turn,
        phase=g.bolt_thread_start,
    )
    half = g.nut_thickness / 2.0
    nut_v = helix_polyline(
        g.nut_ridge_radius,
        g.pitch,
        -half + rho,
        half - rho,
        g.segments_per_turn,
        phase=g.pitch / 2.0,
    )
    n_bolt = _add_ridge(bodies["bolt"], defaults["bolt"], bolt_v, rho, f"{prefix}bolt_ridge")
    n_nut = _add_ridge(
        bodies["nut"], defaults["nut"], nut_v, rho, f"{prefix}nut_ridge", g.nut_ridge_stride
    )
    return n_bolt, n_nut


def nut_bolt_spec(
    geometry: ThreadGeometry = M20,
    nut_pos: tuple[float, float, float] | None = None,
    nut_quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
) -> mujoco.MjSpec:
    """The thread pair on its own: shared scene, bolt at the origin, free nut above it.

    Loads ``nut_threading/nut_bolt.xml`` and adds the thread ridges.

    Args:
        geometry: Thread model.
        nut_pos: Initial world position of the nut centre (default: on the bolt axis, its bottom
            5 mm above the end of the thread).
        nut_quat: Initial nut orientation (w, x, y, z).

    Returns:
        An uncompiled :class:`mujoco.MjSpec` with bodies ``bolt`` and ``object``.
    """
    spec = load_spec(NUT_BOLT_XML)
    if nut_pos is None:
        nut_pos = (0.0, 0.0, geometry.bolt_thread_top + geometry.nut_thickness / 2.0 + 5e-3)
    nut = spec.body(NUT_BODY)
    nut.pos = np.asarray(nut_pos, dtype=np.float64)
    nut.quat = np.asarray(nut_quat, dtype=np.float64)
    add_thread_geoms(spec, geometry)
    return spec


# ------------------------------------------------------------------------------ engagement


def turn_about_axis(R_prev: NDArray, R_curr: NDArray, axis: NDArray) -> float:
    """Signed rotation (rad) about ``axis`` (unit, world) taking ``R_prev`` to ``R_curr``.

    The relative rotation ``R_curr R_prev^T`` is converted to a rotation vector and projected on
    the axis; valid for increments below pi.
    """
    R_prev = np.asarray(R_prev, dtype=np.float64)
    R_curr = np.asarray(R_curr, dtype=np.float64)
    if R_prev.shape != (3, 3) or R_curr.shape != (3, 3):
        raise ValueError("R_prev and R_curr must be 3x3 rotation matrices")
    dR = R_curr @ R_prev.T
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, dR.ravel())
    rotvec = np.zeros(3)
    mujoco.mju_quat2Vel(rotvec, quat, 1.0)
    return float(rotvec @ np.asarray(axis, dtype=np.float64))


def thread_engagement(T_sb: NDArray, T_so: NDArray, geometry: ThreadGeometry = M20) -> float:
    """Axial overlap (m) of the nut with the bolt's threaded shank, from ``0`` to the nut height.

    Measured along the bolt axis: ``thread top - nut bottom``, clipped to ``[0, nut_thickness]``.
    """
    T_sb = np.asarray(T_sb, dtype=np.float64)
    T_so = np.asarray(T_so, dtype=np.float64)
    if T_sb.shape != (4, 4) or T_so.shape != (4, 4):
        raise ValueError("T_sb and T_so must be 4x4 transforms")
    axis = T_sb[:3, 2]
    top = T_sb[:3, 3] + geometry.bolt_thread_top * axis
    height = float((T_so[:3, 3] - top) @ axis)  # nut centre above the thread end
    overlap = geometry.nut_thickness / 2.0 - height
    return float(np.clip(overlap, 0.0, geometry.nut_thickness))


def nut_tilt(T_sb: NDArray, T_so: NDArray) -> float:
    """Angle (rad) between the nut axis and the bolt axis (0 = coaxial, either direction)."""
    c = float(np.asarray(T_sb)[:3, 2] @ np.asarray(T_so)[:3, 2])
    return float(np.arccos(np.clip(abs(c), 0.0, 1.0)))


@dataclass(frozen=True)
class ThreadState:
    """Progress of the nut on the bolt.

    Attributes:
        turns: Accumulated tightening rotation about the bolt axis since reset (turns; > 0 = on).
        engagement: Axial overlap of the nut with the threaded shank (m).
        advance: Descent of the nut along the bolt axis since reset (m).
        tilt: Angle between nut and bolt axes (rad).
    """

    turns: float
    engagement: float
    advance: float
    tilt: float


class ThreadTracker:
    """Accumulates the nut's turn about the bolt axis and reports its engagement.

    Call :meth:`reset` with the initial nut pose, then :meth:`update` after every control step
    (increments must stay below half a turn).

    Args:
        T_sb: World pose of the bolt frame (4x4).
        geometry: Thread model.
    """

    def __init__(self, T_sb: NDArray, geometry: ThreadGeometry = M20) -> None:
        self.T_sb = np.array(T_sb, dtype=np.float64)
        if self.T_sb.shape != (4, 4):
            raise ValueError("T_sb must be a 4x4 transform")
        self.geometry = geometry
        self._axis = self.T_sb[:3, 2].copy()
        self._R = np.eye(3)
        self._z0 = 0.0
        self._angle = 0.0
        self.state = ThreadState(0.0, 0.0, 0.0, 0.0)

    def reset(self, T_so: NDArray) -> ThreadState:
        """Start tracking from nut pose ``T_so``; returns the initial state."""
        T_so = np.asarray(T_so, dtype=np.float64)
        self._R = T_so[:3, :3].copy()
        self._z0 = float(T_so[:3, 3] @ self._axis)
        self._angle = 0.0
        return self._make_state(T_so)

    def update(self, T_so: NDArray) -> ThreadState:
        """Account for the motion to nut pose ``T_so``; returns the new state."""
        T_so = np.asarray(T_so, dtype=np.float64)
        self._angle += turn_about_axis(self._R, T_so[:3, :3], self._axis)
        self._R = T_so[:3, :3].copy()
        return self._make_state(T_so)

    def _make_state(self, T_so: NDArray) -> ThreadState:
        self.state = ThreadState(
            turns=-self._angle / (2.0 * math.pi),
            engagement=thread_engagement(self.T_sb, T_so, self.geometry),
            advance=self._z0 - float(T_so[:3, 3] @ self._axis),
            tilt=nut_tilt(self.T_sb, T_so),
        )
        return self.state


@dataclass(frozen=True)
class LiftResult:
    """Outcome of :func:`lift_test`.

    Attributes:
        rise: Displacement of the nut along the bolt axis during the pull (m).
        held: Whether the nut rose less than the allowed distance (it is threaded).
    """

    rise: float
    held: bool


def lift_test(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    *,
    force: float = 30.0,
    duration: float = 0.3,
    max_rise: float = 2.5e-3,
    bolt_body: str = BOLT_BODY,
    nut_body: str = NUT_BODY,
    release: Callable[[mujoco.MjModel, mujoco.MjData], None] | None = None,
) -> LiftResult:
    """The paper's success check: pull the nut straight up the bolt axis and see if it comes off.

    Runs on a copy of ``data`` (the caller's state is untouched): ``release`` (e.g. open the
    gripper, deactivate a weld) is applied to the copy, then ``force`` newtons along the bolt
    axis act on the nut for ``duration`` seconds (ramped up over the first 20 %). A threaded nut
    rises by at most its axial play; a nut resting on the thread start lifts off.

    Returns:
        The rise and whether the nut held (``rise < max_rise``).
    """
    if not (force > 0 and duration > 0 and max_rise > 0):
        raise ValueError("force, duration and max_rise must be positive")
    d = copy.copy(data)
    if release is not None:
        release(model, d)
    bid = int(model.body(nut_body).id)
    axis = d.xmat[int(model.body(bolt_body).id)].reshape(3, 3)[:, 2].copy()
    z0 = float(d.xpos[bid] @ axis)
    weight = float(model.body_subtreemass[bid]) * float(np.linalg.norm(model.opt.gravity))
    n = max(1, round(duration / model.opt.timestep))
    ramp = max(1, n // 5)
    rise = 0.0
    for k in range(n):
        d.xfrc_applied[bid, :3] = axis * (weight + force * min(1.0, (k + 1) / ramp))
        mujoco.mj_step(model, d)
        rise = max(rise, float(d.xpos[bid] @ axis) - z0)
        if rise >= max_rise:
            break
    return LiftResult(rise=rise, held=bool(rise < max_rise))


# ------------------------------------------------------------------------------------ env

#: Tool orientation of the nominal top-down grasp: tool z = world -z, tool x = world x.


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

    * v0: initial release.
    * v0, revised (issue 15, same id): the grasp sticks until ``2 mu F_grip`` (no-slip
      post-solver, convex-mesh gel pads), the gel shear follows the pad load and springs
      back, reset options are validated.
    """

    model_file: ClassVar[str] = "nut_threading/nut_threading.xml"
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

    def _check_success(self) -> bool:
        # first hook after the substeps: advance the tracker, then the base's gated primitive
        self._state = self._tracker.update(self.physics.object_pose())
        return super()._check_success()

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

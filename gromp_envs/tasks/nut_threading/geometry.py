"""Thread geometry of the nut-threading task: the capsule model of an ISO metric thread pair and
the MJCF of the bolt and the nut (see :mod:`gromp_envs.tasks.nut_threading`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from gromp_envs.core.mjcf import load_spec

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

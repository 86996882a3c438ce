"""MJCF composition helpers: load task models from ``gromp_envs/assets`` and parameterise them.

Every task model is an MJCF file under ``assets/<task>/`` that includes the shared
``assets/common/scene.xml`` (options, table, lights, materials) and
``assets/common/gripper.xml`` (the floating gel-pad gripper and its impedance actuators) with
``<include>``. Python never holds large XML strings: it loads the file into a
:class:`mujoco.MjSpec`, adds or edits the few parameterised elements (hole walls, peg geometry,
gains, grip force, timestep) and compiles it.

The geometry helpers below are pure functions returning box placements, so a task can build a
convex decomposition of a prism or a tube and a test can check it numerically.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

#: Root folder of the packaged MJCF assets.
ASSETS_DIR: Path = Path(__file__).resolve().parent.parent / "assets"


@dataclass(frozen=True)
class BoxPlacement:
    """A box geom placement in its parent body's frame.

    Attributes:
        pos: Centre ``(3,)`` in metres.
        quat: Orientation ``(4,)`` as a unit quaternion ``(w, x, y, z)``.
        half_size: Half extents ``(3,)`` in metres.
    """

    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    half_size: tuple[float, float, float]


def asset_path(relative: str | Path) -> Path:
    """Absolute path of an asset file given relative to :data:`ASSETS_DIR`.

    Raises:
        FileNotFoundError: if the file does not exist.
    """
    path = ASSETS_DIR / relative
    if not path.is_file():
        raise FileNotFoundError(f"MJCF asset not found: {path}")
    return path


def load_spec(relative: str | Path) -> mujoco.MjSpec:
    """Load an MJCF file under :data:`ASSETS_DIR` into a fresh :class:`mujoco.MjSpec`."""
    return mujoco.MjSpec.from_file(str(asset_path(relative)))


def _quat_z(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(angle / 2.0), 0.0, 0.0, math.sin(angle / 2.0))


def hexagon_side(across_flats: float) -> float:
    """Side length of a regular hexagon with the given across-flats width."""
    if not across_flats > 0:
        raise ValueError(f"across_flats must be positive, got {across_flats}")
    return across_flats / math.sqrt(3.0)


def hex_prism_boxes(
    across_flats: float, height: float, center_z: float = 0.0, flat_angle: float = 0.0
) -> list[BoxPlacement]:
    """Three boxes whose union is exactly a regular hexagonal prism (axis along local z).

    Box ``k`` spans the two opposite flats whose outward normals are at angle
    ``flat_angle + k * 60deg`` (about z, from +x): ``across_flats`` wide along that normal and one
    side length along the flats. The union of the three is the hexagon (each point of the
    hexagon lies within half a side of the centre along at least one flat direction).

    Args:
        across_flats: Distance between opposite flats (m).
        height: Prism length along z (m).
        center_z: Prism centre along z (m).
        flat_angle: Direction of the first flat's normal (rad, about z from +x).
    """
    if not height > 0:
        raise ValueError(f"height must be positive, got {height}")
    side = hexagon_side(across_flats)
    boxes = []
    for k in range(3):
        ang = flat_angle + k * math.pi / 3.0
        boxes.append(
            BoxPlacement(
                pos=(0.0, 0.0, center_z),
                quat=_quat_z(ang),
                half_size=(across_flats / 2.0, side / 2.0, height / 2.0),
            )
        )
    return boxes


def hex_tube_boxes(
    inner_across_flats: float,
    wall: float,
    height: float,
    center_z: float = 0.0,
    flat_angle: float = 0.0,
) -> list[BoxPlacement]:
    """Six wall boxes forming a hexagonal tube (a hexagonal hole), axis along local z.

    Wall ``k`` has its inner face on the flat whose outward normal is at
    ``flat_angle + k * 60deg``, at distance ``inner_across_flats / 2`` from the axis; it is
    ``wall`` thick and long enough to close the outer corner with its neighbours (the overlap
    lies inside the walls, never inside the hole).
    """
    if not wall > 0:
        raise ValueError(f"wall must be positive, got {wall}")
    if not height > 0:
        raise ValueError(f"height must be positive, got {height}")
    r_in = inner_across_flats / 2.0
    outer_side = hexagon_side(inner_across_flats + 2.0 * wall)
    boxes = []
    for k in range(6):
        ang = flat_angle + k * math.pi / 3.0
        r = r_in + wall / 2.0
        boxes.append(
            BoxPlacement(
                pos=(r * math.cos(ang), r * math.sin(ang), center_z),
                quat=_quat_z(ang),
                half_size=(wall / 2.0, outer_side / 2.0, height / 2.0),
            )
        )
    return boxes


def hex_tube_chamfer_prisms(
    inner_across_flats: float,
    wall: float,
    chamfer: float,
    top_z: float,
    flat_angle: float = 0.0,
) -> list[np.ndarray]:
    """The top ``chamfer`` of a hexagonal tube's six walls with a 45 deg chamfer on the mouth.

    Wall ``k`` (as in :func:`hex_tube_boxes`) ends at ``top_z``; its top ``chamfer`` metres are
    a convex prism whose cross-section is the wall's rectangle with the inner top corner cut at
    45 deg: the hole is ``chamfer`` wider (per side) at ``top_z`` and its nominal width from
    ``top_z - chamfer`` down (the wall boxes below end there). The prisms overlap at the outer
    corners like the boxes, and their union with the boxes is exactly the chamfered tube: at each
    inner corner the two bevel planes meet along the hexagonal countersink's edge.

    Returns:
        Six ``(8, 3)`` vertex arrays (convex hulls) in the tube's frame.
    """
    if not wall > 0:
        raise ValueError(f"wall must be positive, got {wall}")
    if not 0 < chamfer < wall:
        raise ValueError(f"chamfer must be in (0, wall = {wall}), got {chamfer}")
    r_in = inner_across_flats / 2.0
    half_len = hexagon_side(inner_across_flats + 2.0 * wall) / 2.0
    # (radial, z) corners of the cross-section: bottom inner, bottom outer, top outer, top inner
    section = [
        (r_in, top_z - chamfer),
        (r_in + wall, top_z - chamfer),
        (r_in + wall, top_z),
        (r_in + chamfer, top_z),
    ]
    prisms = []
    for k in range(6):
        ang = flat_angle + k * math.pi / 3.0
        n = np.array([math.cos(ang), math.sin(ang), 0.0])
        t = np.array([-math.sin(ang), math.cos(ang), 0.0])
        verts = [
            r * n + side * half_len * t + np.array([0.0, 0.0, z])
            for side in (-1.0, 1.0)
            for r, z in section
        ]
        prisms.append(np.array(verts))
    return prisms


def add_convex_meshes(
    spec: mujoco.MjSpec,
    body: mujoco.MjsBody,
    vertices: list[np.ndarray],
    name_prefix: str,
    default: mujoco.MjsDefault | None = None,
    **attrs: object,
) -> list[mujoco.MjsGeom]:
    """Add convex mesh geoms ``{name_prefix}{k}`` (meshes of the same names, one per vertex
    array, in the body frame) to a spec body; ``attrs`` set geom fields."""
    geoms = []
    for k, verts in enumerate(vertices):
        mesh = spec.add_mesh()
        mesh.name = f"{name_prefix}{k}"
        mesh.uservert = np.asarray(verts, dtype=np.float64).ravel().tolist()
        kwargs = {} if default is None else {"default": default}
        geom = body.add_geom(**kwargs)
        geom.name = f"{name_prefix}{k}"
        geom.type = mujoco.mjtGeom.mjGEOM_MESH
        geom.meshname = mesh.name
        for key, value in attrs.items():
            setattr(geom, key, value)
        geoms.append(geom)
    return geoms


def add_boxes(
    body: mujoco.MjsBody,
    boxes: list[BoxPlacement],
    name_prefix: str,
    default: mujoco.MjsDefault | None = None,
    **attrs: object,
) -> list[mujoco.MjsGeom]:
    """Add box geoms ``{name_prefix}{k}`` to a spec body; ``attrs`` set geom fields."""
    geoms = []
    for k, box in enumerate(boxes):
        kwargs = {} if default is None else {"default": default}
        geom = body.add_geom(**kwargs)
        geom.name = f"{name_prefix}{k}"
        geom.type = mujoco.mjtGeom.mjGEOM_BOX
        geom.pos = np.asarray(box.pos)
        geom.quat = np.asarray(box.quat)
        geom.size = np.asarray(box.half_size)
        for key, value in attrs.items():
            setattr(geom, key, value)
        geoms.append(geom)
    return geoms

"""Reading gel-pad contacts from MuJoCo and splatting them into a pressure map.

:func:`read_pad_contacts` collects every active contact of the pad geoms, expressed in each
pad's gel site frame (millimetres; ``u, v`` in the gel plane, ``n`` along the inward normal),
with its normal force, the tangential force it exerts on the pad and its torsional torque, as
:func:`mujoco.mj_contactForce` gives them; :class:`PadContactReader` does
the same for fixed pads every step (the sensor's hot path).

:class:`PressureRaster` turns them into pressure maps on the gel grid. MuJoCo reports a flat
face-on-face contact as the vertices of the overlap polygon, and a curved or edge contact as one
or two points. The contacts of one geom pair are therefore treated as one convex *patch*: its
force is spread uniformly over the pixels whose centres lie in the patch's convex hull
(modulated by a plane fitted through the per-contact forces, so a tilted object presses harder
on one side), a point or segment patch is splatted along its extent, and the result is averaged
over each cell and blurred by a Gaussian of width ``sigma`` (the gel spreading the load). The
raster is 4x finer than the gel grid, with a margin around the active area so contacts just
outside it still load its border cells. The per-contact loops run compiled
(:mod:`gromp_envs.tactile.kernels`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_envs.tactile.gel import CELL_PITCH_MM, GRID_COLS, GRID_ROWS
from gromp_envs.tactile.kernels import (
    gather_pad_contacts,
    raster_patches,
    raster_to_cells,
)

#: Contacts whose normal force is below this (N) are ignored (inactive margin contacts).
MIN_CONTACT_FORCE_N = 1e-9
#: Lower clip of the force-plane modulation, as a fraction of the patch mean.
MIN_PLANE_FRACTION = 0.2


@dataclass(frozen=True)
class PadContacts:
    """Active contacts of one gel pad, in the pad's gel site frame.

    Attributes:
        uv_mm: ``(n, 2)`` contact positions in the gel plane (mm).
        normal_mm: ``(n,)`` contact positions along the pad normal (mm).
        normal_force: ``(n,)`` normal forces (N, positive).
        friction: ``(n,)`` sliding friction coefficients of the contacts.
        geom: ``(n,)`` ids of the other geom of each contact.
        body: ``(n,)`` ids of the body owning that geom.
        tangential_force: ``(n, 2)`` tangential force ``(f_u, f_v)`` the other geom exerts on
            the pad (N), in the gel plane.
        torsion: ``(n,)`` torsional friction torque it exerts about the pad normal (N mm; zero
            unless the contact has ``condim >= 4``).
    """

    uv_mm: NDArray[np.float64]
    normal_mm: NDArray[np.float64]
    normal_force: NDArray[np.float64]
    friction: NDArray[np.float64]
    geom: NDArray[np.int64]
    body: NDArray[np.int64]
    tangential_force: NDArray[np.float64]
    torsion: NDArray[np.float64]

    @property
    def count(self) -> int:
        """Number of contacts."""
        return int(self.normal_force.shape[0])

    @classmethod
    def empty(cls) -> PadContacts:
        """A contact set with no contacts."""
        z = np.zeros(0)
        zi = np.zeros(0, dtype=np.int64)
        return cls(np.zeros((0, 2)), z, z, z, zi, zi, np.zeros((0, 2)), z)


def read_pad_contacts(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    pad_geoms: tuple[int, ...],
    sites: tuple[int, ...],
) -> list[PadContacts]:
    """All active contacts of each pad geom, expressed in the frame of its gel site.

    Requires ``data`` to hold a current constraint solution (after ``mj_step`` or
    ``mj_forward``). To read the same pads every step, build a :class:`PadContactReader` once.

    Args:
        model: The MuJoCo model.
        data: The MuJoCo data.
        pad_geoms: Geom ids of the gel pads.
        sites: Site ids of their gel frames (x = u, y = v, z = inward normal), same order.

    Returns:
        One :class:`PadContacts` per pad; forces below :data:`MIN_CONTACT_FORCE_N` are dropped.
    """
    return PadContactReader(model, pad_geoms, sites)(data)


class PadContactReader:
    """Reads the contacts of fixed pad geoms every step (:func:`read_pad_contacts`, cached).

    The geom-to-pad lookup is built once, and all pads are read with one set of array
    operations over the contact list.

    Args:
        model: The MuJoCo model.
        pad_geoms: Geom ids of the gel pads (distinct).
        sites: Site ids of their gel frames, same order.

    Example:
        >>> from gromp_envs.tactile.scene import PressScene
        >>> scene = PressScene()
        >>> scene.step(20)
        >>> m = scene.model
        >>> reader = PadContactReader(m, (m.geom("left_pad").id, m.geom("right_pad").id),
        ...                           (m.site("left_gel").id, m.site("right_gel").id))
        >>> [round(float(c.normal_force.sum()), 2) for c in reader(scene.data)]
        [10.0, 10.0]
    """

    def __init__(
        self, model: mujoco.MjModel, pad_geoms: tuple[int, ...], sites: tuple[int, ...]
    ) -> None:
        if len(pad_geoms) != len(sites):
            raise ValueError(f"need one site per pad geom, got {len(pad_geoms)} and {len(sites)}")
        pads = [int(g) for g in pad_geoms]
        if len(set(pads)) != len(pads):
            raise ValueError(f"pad geoms must be distinct, got {pads}")
        if not 1 <= len(pads) <= 16:
            raise ValueError(f"need 1 to 16 pads, got {len(pads)}")
        for g in pads:
            if not 0 <= g < model.ngeom:
                raise ValueError(f"geom id {g} out of range (model has {model.ngeom} geoms)")
        self.model = model
        self.pad_geoms = tuple(pads)
        self.sites = tuple(int(s) for s in sites)
        #: Site id of each pad, the pad index of every geom (-1: not a pad), each geom's body.
        self.site_index = np.array(self.sites, dtype=np.int64)
        self.pad_of_geom = np.full(model.ngeom, -1, dtype=np.int64)
        self.pad_of_geom[pads] = np.arange(len(pads))
        self.geom_bodyid = model.geom_bodyid.astype(np.int64)

    def contact_inputs(self, data: mujoco.MjData) -> tuple:
        """The contact list and pad lookups as the compiled kernels take them:
        ``(contacts, efc_force, elliptic, pad_of_geom, site_index, geom_bodyid, min_force)``,
        ``contacts`` being ``(geom, exclude, efc_address, dim, pos, frame, friction)``."""
        con = data.contact
        return (
            (con.geom, con.exclude, con.efc_address, con.dim, con.pos, con.frame, con.friction),
            data.efc_force,
            bool(self.model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC),
            self.pad_of_geom,
            self.site_index,
            self.geom_bodyid,
            MIN_CONTACT_FORCE_N,
        )

    def __call__(self, data: mujoco.MjData) -> list[PadContacts]:
        """One :class:`PadContacts` per pad, as :func:`read_pad_contacts` returns them."""
        npad = len(self.pad_geoms)
        if data.ncon == 0:
            return [PadContacts.empty() for _ in range(npad)]
        start, local, force, frict, other, body, load = gather_pad_contacts(
            *self.contact_inputs(data), data.site_xpos, data.site_xmat
        )
        out = []
        for a, b in zip(start[:-1].tolist(), start[1:].tolist()):
            if a == b:
                out.append(PadContacts.empty())
                continue
            out.append(
                PadContacts(
                    uv_mm=local[a:b, :2],
                    normal_mm=local[a:b, 2],
                    normal_force=force[a:b],
                    friction=frict[a:b],
                    geom=other[a:b],
                    body=body[a:b],
                    tangential_force=load[a:b, :2],
                    torsion=load[a:b, 2],
                )
            )
        return out


class PressureRaster:
    """Rasterises contact patches into per-cell pressure maps (kPa).

    Args:
        sigma_mm: Standard deviation of the Gaussian load spreading of the gel (mm), > 0.
        upsample: Raster pixels per cell along each axis.
        margin_cells: Raster margin around the active area (cells); contacts farther outside
            are not felt.
        rows, cols, pitch_mm: Gel grid.

    Example:
        >>> r = PressureRaster(sigma_mm=1.0)
        >>> canvas = r.new_canvas(1)
        >>> r.add_patch(canvas[0], np.array([[-5.0, -4.0], [5.0, -4.0], [5.0, 4.0], [-5.0, 4.0]]),
        ...             np.full(4, 2.0))
        >>> p = r.to_cells(canvas)[0]  # 8 N over 80 mm^2: ~100 kPa in the middle
        >>> bool(90 < p[6, 9] < 110), round(float(p.sum() * 1.75**2 / 1000), 3)  # total in N
        (True, 8.0)
    """

    def __init__(
        self,
        sigma_mm: float,
        upsample: int = 4,
        margin_cells: int = 2,
        rows: int = GRID_ROWS,
        cols: int = GRID_COLS,
        pitch_mm: float = CELL_PITCH_MM,
    ) -> None:
        if not sigma_mm > 0:
            raise ValueError(f"sigma_mm must be > 0, got {sigma_mm}")
        if upsample < 1 or margin_cells < 0 or rows < 1 or cols < 1 or not pitch_mm > 0:
            raise ValueError("need upsample >= 1, margin_cells >= 0, rows, cols >= 1, pitch > 0")
        self.sigma_mm = float(sigma_mm)
        self.rows, self.cols, self.upsample, self.margin = rows, cols, upsample, margin_cells
        self.px_mm = pitch_mm / upsample
        self.height = (rows + 2 * margin_cells) * upsample
        self.width = (cols + 2 * margin_cells) * upsample
        # Raster coordinates: pixel (r, c) is centred at u0 + (c + 0.5) px, v0 + (r + 0.5) px.
        self._u0 = -(cols / 2 + margin_cells) * pitch_mm
        self._v0 = -(rows / 2 + margin_cells) * pitch_mm
        self._origin = np.array([self._u0, self._v0])
        # The load spreading is applied after cell averaging (both are linear filters).
        self._sigma_cells = self.sigma_mm / pitch_mm
        k = 2 * int(np.ceil(3.0 * self._sigma_cells)) + 1
        self._kernel = cv2.getGaussianKernel(k, self._sigma_cells).ravel()
        #: The raster's geometry and blur kernel as :func:`~.kernels.sensor_update` takes them.
        self.kernel_args = (
            self._u0,
            self._v0,
            self.px_mm,
            MIN_PLANE_FRACTION,
            self.upsample,
            self.margin,
            self._kernel,
        )

    def new_canvas(self, count: int) -> NDArray[np.float32]:
        """``(count, H, W)`` zero raster, one layer per pad."""
        return np.zeros((count, self.height, self.width), dtype=np.float32)

    def to_pixels(self, points_uv: ArrayLike) -> NDArray[np.float64]:
        """Continuous raster coordinates ``(x, y)`` of gel points ``(u, v)`` (mm)."""
        p = np.asarray(points_uv, dtype=np.float64)
        return (p - self._origin) * (1.0 / self.px_mm) - 0.5

    def add_patch(self, canvas: NDArray[np.float32], points_uv: ArrayLike, forces: ArrayLike):
        """Add one convex contact patch to a ``(H, W)`` raster layer, in place.

        Args:
            canvas: One layer of :meth:`new_canvas` (modified in place, float32 kPa).
            points_uv: ``(n, 2)`` contact points of the patch (mm), ``n >= 1``.
            forces: ``(n,)`` their normal forces (N, >= 0).
        """
        pts = np.asarray(points_uv, dtype=np.float64)
        f = np.asarray(forces, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] == 0 or f.shape != pts.shape[:1]:
            raise ValueError(f"need (n, 2) points and (n,) forces, got {pts.shape}, {f.shape}")
        if canvas.shape != (self.height, self.width) or canvas.dtype != np.float32:
            raise ValueError(f"canvas must be float32 {(self.height, self.width)}")
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(pts))) or np.any(f < 0):
            raise ValueError("contact forces must be finite and non-negative, points finite")
        self.add_patch_unchecked(canvas, pts, f)

    def add_patch_unchecked(
        self, canvas: NDArray[np.float32], pts: NDArray[np.float64], f: NDArray[np.float64]
    ) -> None:
        """:meth:`add_patch` without input validation."""
        self.add_patches(canvas, pts, f, np.zeros(pts.shape[0], dtype=np.int64))

    def add_patches(
        self,
        canvas: NDArray[np.float32],
        points_uv: NDArray[np.float64],
        forces: NDArray[np.float64],
        patch: NDArray[np.int64],
    ) -> None:
        """Add several convex patches at once (the sensor's hot path; inputs not validated).

        Args:
            canvas: One ``(H, W)`` float32 layer of :meth:`new_canvas` (modified in place).
            points_uv: ``(n, 2)`` float64 contact points (mm).
            forces: ``(n,)`` float64 normal forces (N, >= 0).
            patch: ``(n,)`` int64 patch id of each contact (e.g. the other geom of the pair):
                contacts sharing an id form one patch.
        """
        raster_patches(
            canvas,
            np.ascontiguousarray(points_uv, dtype=np.float64),
            np.ascontiguousarray(forces, dtype=np.float64),
            np.ascontiguousarray(patch, dtype=np.int64),
            self._u0,
            self._v0,
            self.px_mm,
            MIN_PLANE_FRACTION,
        )

    def to_cells(self, canvas: NDArray[np.float32]) -> NDArray[np.float32]:
        """Blur a ``(k, H, W)`` raster by the gel kernel and average it per cell.

        Returns:
            ``(k, rows, cols)`` float32 pressure (kPa) of the active area.
        """
        k = canvas.shape[0]
        if canvas.shape[1:] != (self.height, self.width):
            raise ValueError(f"canvas must be (k, {self.height}, {self.width}), got {canvas.shape}")
        out = np.empty((k, self.rows, self.cols), dtype=np.float32)
        self.to_cells_into(np.ascontiguousarray(canvas, dtype=np.float32), out)
        return out

    def to_cells_into(self, canvas: NDArray[np.float32], out: NDArray[np.float32]) -> None:
        """:meth:`to_cells` into ``out`` ``(k, rows, cols)`` float32, without input checks."""
        # Average per cell (margin included), then blur by the gel kernel (both linear).
        raster_to_cells(canvas, self.upsample, self.margin, self._kernel, out)

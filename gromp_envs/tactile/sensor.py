"""The simulated GelSlim-4.0-like tactile sensor of both gripper fingers.

Frames and layout (the project contract):

* Each finger pad has a gel site (``left_gel``, ``right_gel``) centred on the active area; its
  x axis is the image column direction ``u`` (18 cells), y the row direction ``v`` (13 cells),
  z the inward pad normal. Left pad: ``u = tool -y``, ``v = tool +z``, ``n = tool -x``; right pad:
  ``u = tool +y``, ``v = tool +z``, ``n = tool +x``.
* Row ``i`` of a map lies at ``v = (i - 6) * 1.75 mm``, column ``j`` at ``u = (j - 8.5) * 1.75 mm``;
  image pixel ``(r, c)`` belongs to cell ``(r // 8, c // 8)``.
* ``shear`` is ``(4, 13, 18)`` float32 = ``[x_L, y_L, x_R, y_R]``: gel surface displacement along
  ``u`` (x) and ``v`` (y) in mm. Positive x means the gel (and the object stuck to it) moved
  towards ``+u`` relative to the pad. An object sliding towards tool ``+y`` therefore reads
  ``x_L < 0, x_R > 0``; one sliding towards tool ``+z`` reads ``y_L > 0, y_R > 0``; a rotation
  about tool ``+x`` gives a clockwise pattern on the left gel and a counter-clockwise one on the
  right gel (curl ``d y/d u - d x/d v`` negative left, positive right).
* ``pressure`` is ``(2, 13, 18)`` float32 normal pressure in kPa (cell averages);
  ``images()`` is ``(2, 104, 144, 3)`` uint8 RGB, left then right.

Physics: every contact of a pad geom loads its gel, whatever body it touches; a loaded cell
sticks to the body pressing it (the ``object`` body in the tasks) and follows that body's
in-plane motion relative to the pad until it reaches its slip limit ``mu p / k``. MuJoCo
describes a flat face contact by the corners of the overlap polygon and a line contact by its
end points (for mesh and other convex pairs through multi-point CCD, on by default in MuJoCo 4;
keep ``multiccd`` enabled). A single contact point is read as a small round patch.
"""

from __future__ import annotations

from typing import Literal

import mujoco
import numpy as np
from numpy.typing import NDArray

from gromp_envs.tactile.contacts import PadContacts, PressureRaster, read_pad_contacts
from gromp_envs.tactile.flow import ShearFlow
from gromp_envs.tactile.gel import (
    CELL_PITCH_MM,
    GRID_COLS,
    GRID_ROWS,
    IMAGE_HEIGHT,
    IMAGE_WIDTH,
    GelParams,
    bristle_update,
    cell_centers_mm,
    rigid_increment,
    slip_limit,
    spread_field,
)
from gromp_envs.tactile.render import GelRenderer

#: Site and pad geom names of the two fingers, in output order (left, right).
DEFAULT_SITES = ("left_gel", "right_gel")
DEFAULT_PADS = ("left_pad", "right_pad")
#: Friction coefficient used when ``GelParams.friction`` is None and a pad has no contacts.
FALLBACK_FRICTION = 1.0

Mode = Literal["flow", "direct"]


def _name_id(model: mujoco.MjModel, objtype: mujoco.mjtObj, name: str, what: str) -> int:
    if not isinstance(name, str):
        raise TypeError(f"{what} name must be a str, got {type(name).__name__}")
    idx = mujoco.mj_name2id(model, objtype, name)
    if idx < 0:
        raise ValueError(f"model has no {what} named {name!r}")
    return int(idx)


class TactileSensor:
    """Shear field, pressure map and raw images of two GelSlim-like gel pads.

    The sensor keeps a per-cell stick-slip state (see :mod:`gromp_envs.tactile.gel`), so call
    :meth:`reset` after every ``mj_resetData``/handoff and :meth:`update` once per control step,
    after the physics substeps.

    Args:
        model: MuJoCo model with the two gel sites and pad geoms.
        mode: ``"flow"`` (default) renders both gel images and measures the shear by DIS optical
            flow from the undeformed frame, as with the real sensor; ``"direct"`` returns the
            analytic displacement field (much faster).
        render_images: Render the RGB images at every :meth:`update` (set it when they are
            observed every step). Otherwise they are rendered lazily when :meth:`images` is
            called, and flow mode composes only the grey frame it needs for the flow.
        params: Gel parameters (:class:`~gromp_envs.tactile.gel.GelParams`).
        sites: Names of the (left, right) gel sites.
        pads: Names of the (left, right) pad geoms.
        texture_seed: Seed of the gel speckle texture (left uses it, right ``seed + 1``).
        flow_preset: DIS optical-flow preset (:data:`~gromp_envs.tactile.flow.DIS_PRESETS`).

    Example:
        >>> import mujoco
        >>> from gromp_envs.tactile.scene import load_test_model
        >>> model = load_test_model()
        >>> data = mujoco.MjData(model)
        >>> mujoco.mj_forward(model, data)
        >>> sensor = TactileSensor(model, mode="direct")
        >>> sensor.reset(data)
        >>> sensor.update(data)
        >>> sensor.shear.shape, sensor.images().shape
        ((4, 13, 18), (2, 104, 144, 3))
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        mode: Mode = "flow",
        render_images: bool = False,
        *,
        params: GelParams | None = None,
        sites: tuple[str, str] = DEFAULT_SITES,
        pads: tuple[str, str] = DEFAULT_PADS,
        texture_seed: int = 0,
        flow_preset: str = "gelslim",
    ) -> None:
        if not isinstance(model, mujoco.MjModel):
            raise TypeError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
        if mode not in ("flow", "direct"):
            raise ValueError(f"mode must be 'flow' or 'direct', got {mode!r}")
        if params is None:
            params = GelParams()
        if not isinstance(params, GelParams):
            raise TypeError(f"params must be a GelParams, got {type(params).__name__}")
        if len(sites) != 2 or len(pads) != 2:
            raise ValueError("sites and pads must each name exactly two (left, right) elements")
        self.model = model
        self.mode: Mode = mode
        self.render_images = bool(render_images)
        self.params = params
        self._site_ids = [_name_id(model, mujoco.mjtObj.mjOBJ_SITE, s, "site") for s in sites]
        self._pad_ids = [_name_id(model, mujoco.mjtObj.mjOBJ_GEOM, g, "geom") for g in pads]
        self._centers = cell_centers_mm()
        self._raster = PressureRaster(params.pressure_sigma_mm)
        self._renderers = [GelRenderer(seed=texture_seed + k) for k in range(2)]
        self._flows = (
            [ShearFlow(r.reference_gray, preset=flow_preset) for r in self._renderers]
            if mode == "flow"
            else None
        )
        self._spread_cells = params.spread_sigma_mm / CELL_PITCH_MM
        self._rest_shear = np.zeros((4, GRID_ROWS, GRID_COLS), dtype=np.float32)
        if self._flows is not None:  # flow of the undeformed frame onto itself (~0)
            for k in range(2):
                rest = self._flows[k].shear(self._renderers[k].reference_gray)
                self._rest_shear[2 * k : 2 * k + 2] = rest.transpose(2, 0, 1)
        shape = (2, GRID_ROWS, GRID_COLS)
        self._state = np.zeros((*shape, 2))  # bristle displacement (mm), (finger, r, c, uv)
        self._field = np.zeros((*shape, 2), dtype=np.float32)  # observed displacement
        self._pressure = np.zeros(shape, dtype=np.float32)
        self._shear = np.zeros((4, GRID_ROWS, GRID_COLS), dtype=np.float32)
        self._normal_force = np.zeros(2)
        self._images = np.empty((2, IMAGE_HEIGHT, IMAGE_WIDTH, 3), dtype=np.uint8)
        self._images_current = False
        self._prev: tuple[NDArray, NDArray, NDArray, NDArray] | None = None

    # ------------------------------------------------------------------ lifecycle
    def reset(self, data: mujoco.MjData) -> None:
        """Start a new episode from the current state of ``data`` (after ``mj_forward``).

        The gel starts undeformed (zero shear); the pressure reflects the current contacts.
        """
        self._check_data(data)
        self._state[:] = 0.0
        self._prev = self._snapshot(data)
        self._measure(data, move=False)

    def update(self, data: mujoco.MjData) -> None:
        """Advance the gel state to the current ``data`` (once per control step).

        Raises:
            RuntimeError: if :meth:`reset` was not called first.
        """
        if self._prev is None:
            raise RuntimeError("TactileSensor.update() called before reset()")
        self._check_data(data)
        self._measure(data, move=True)
        self._prev = self._snapshot(data)

    # ------------------------------------------------------------------ outputs
    @property
    def shear(self) -> NDArray[np.float32]:
        """``(4, 13, 18)`` float32 shear field ``[x_L, y_L, x_R, y_R]`` in mm (per ``mode``)."""
        return self._shear.copy()

    @property
    def displacement(self) -> NDArray[np.float32]:
        """``(4, 13, 18)`` float32 analytic gel displacement, same layout as :attr:`shear`."""
        return np.ascontiguousarray(self._field.transpose(0, 3, 1, 2).reshape(4, *self._shape2))

    @property
    def pressure(self) -> NDArray[np.float32]:
        """``(2, 13, 18)`` float32 normal pressure (kPa) of the (left, right) gel."""
        return self._pressure.copy()

    @property
    def normal_force(self) -> NDArray[np.float64]:
        """``(2,)`` total normal contact force (N) on the (left, right) pad."""
        return self._normal_force.copy()

    def images(self) -> NDArray[np.uint8]:
        """``(2, 104, 144, 3)`` uint8 raw RGB gel images (left, right) of the current state."""
        if self._prev is None:
            raise RuntimeError("TactileSensor.images() called before reset()")
        if not self._images_current:
            self._render()
        return self._images.copy()

    def reference_images(self) -> NDArray[np.uint8]:
        """``(2, 104, 144, 3)`` uint8 undeformed, unloaded frames ``I_0`` (left, right)."""
        return np.stack([r.reference for r in self._renderers])

    # ------------------------------------------------------------------ internals
    _shape2 = (GRID_ROWS, GRID_COLS)

    def _check_data(self, data: mujoco.MjData) -> None:
        if not isinstance(data, mujoco.MjData):
            raise TypeError(f"data must be a mujoco.MjData, got {type(data).__name__}")

    @staticmethod
    def _snapshot(data: mujoco.MjData) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        return (
            data.xpos.copy(),
            data.xmat.copy(),
            data.site_xpos.copy(),
            data.site_xmat.copy(),
        )

    def _planar_motion(self, data: mujoco.MjData, site: int, body: int) -> tuple[float, NDArray]:
        """In-plane motion (rad, mm) of ``body`` relative to the pad ``site`` since last step."""
        assert self._prev is not None
        xpos0, xmat0, spos0, smat0 = self._prev
        Rs0 = smat0[site].reshape(3, 3)
        Rs1 = data.site_xmat[site].reshape(3, 3)
        # Body pose in the pad frame, before and after: R = Rs^T Rb, p = Rs^T (xb - xs).
        R0 = Rs0.T @ xmat0[body].reshape(3, 3)
        R1 = Rs1.T @ data.xmat[body].reshape(3, 3)
        p0 = (xpos0[body] - spos0[site]) @ Rs0
        p1 = (data.xpos[body] - data.site_xpos[site]) @ Rs1
        Rd = R1 @ R0.T
        td = (p1 - Rd @ p0) * 1000.0
        theta = float(np.arctan2(Rd[1, 0] - Rd[0, 1], Rd[0, 0] + Rd[1, 1]))
        return theta, td[:2]

    def _measure(self, data: mujoco.MjData, move: bool) -> None:
        p = self.params
        contacts = read_pad_contacts(self.model, data, self._pad_ids, self._site_ids)
        if contacts[0].count == 0 and contacts[1].count == 0:
            self._no_contact()
            return
        raster = self._raster
        canvas = raster.new_canvas(2)
        bodies: list[NDArray] = []
        for k, c in enumerate(contacts):
            if c.count == 0 or np.all(c.body == c.body[0]):
                ub = c.body[:1]
            else:
                ub = np.unique(c.body)
            bodies.append(ub)
            if ub.size == 1:
                self._add_patches(canvas[k], c)
        pressure = raster.to_cells(canvas)
        mu = np.full(2, FALLBACK_FRICTION)
        theta = np.zeros(2)
        trans = np.zeros((2, 2))
        owners: list[tuple[NDArray, NDArray] | None] = [None, None]
        for k, c in enumerate(contacts):
            self._normal_force[k] = c.normal_force.sum()
            if c.count == 0:
                continue
            mu[k] = (
                p.friction
                if p.friction is not None
                else float(c.friction @ c.normal_force) / float(c.normal_force.sum())
            )
            if bodies[k].size > 1:
                # Several bodies touch this pad: one pressure layer each, cells owned by the
                # body pressing hardest on them.
                layers = raster.new_canvas(bodies[k].size)
                for j, b in enumerate(bodies[k]):
                    sel = c.body == b
                    self._add_patches(layers[j], _subset(c, sel))
                per_body = raster.to_cells(layers)
                pressure[k] = per_body.sum(axis=0)
                owners[k] = (bodies[k], bodies[k][np.argmax(per_body, axis=0)])
            elif move:
                theta[k], trans[k] = self._planar_motion(data, self._site_ids[k], int(bodies[k][0]))
        self._pressure[:] = pressure
        state = self._state
        points = self._centers + state
        increment = rigid_increment(points, theta[:, None, None], trans[:, None, None, :])
        if move:
            for k, own in enumerate(owners):
                if own is None:
                    continue
                for b in own[0]:
                    th, t = self._planar_motion(data, self._site_ids[k], int(b))
                    sel = own[1] == b
                    increment[k][sel] = rigid_increment(points[k][sel], th, t)
        limit = slip_limit(
            pressure,
            mu[:, None, None],
            p.shear_stiffness_kpa_per_mm,
            p.max_displacement_mm,
            p.min_pressure_kpa,
        )
        state[:] = bristle_update(state, increment, limit)
        both = spread_field(np.concatenate([state[0], state[1]], axis=-1), self._spread_cells)
        self._field[0] = both[..., :2]
        self._field[1] = both[..., 2:]
        self._outputs()

    def _no_contact(self) -> None:
        """Nothing touches either pad: the gel is unloaded and relaxed."""
        self._state[:] = 0.0
        self._field[:] = 0.0
        self._pressure[:] = 0.0
        self._normal_force[:] = 0.0
        self._images_current = False
        # In flow mode the frames equal the reference frames: reuse their (cached) flow.
        self._shear[:] = self._rest_shear if self.mode == "flow" else 0.0

    def _outputs(self) -> None:
        """Images (when asked for) and the shear observation from the current field."""
        self._images_current = False
        if self.render_images:
            self._render()
        if self.mode == "flow":
            assert self._flows is not None
            for k in range(2):
                # The flow input is the grey frame, composed directly (same as the RGB image's
                # luma up to rounding), so the shear does not depend on ``render_images``.
                gray = self._renderers[k].render_gray(self._field[k], self._pressure[k])
                s = self._flows[k].shear(gray)
                self._shear[2 * k] = s[..., 0]
                self._shear[2 * k + 1] = s[..., 1]
        else:
            self._shear[:] = self._field.transpose(0, 3, 1, 2).reshape(4, *self._shape2)

    def _add_patches(self, layer: NDArray[np.float32], c: PadContacts) -> None:
        """Rasterise the contacts of ``c`` into ``layer``, one convex patch per geom."""
        if c.count == 0:
            return
        if c.count == 1 or np.all(c.geom == c.geom[0]):
            self._raster.add_patch_unchecked(layer, c.uv_mm, c.normal_force)
            return
        for g in np.unique(c.geom):
            sel = c.geom == g
            self._raster.add_patch_unchecked(layer, c.uv_mm[sel], c.normal_force[sel])

    def _render(self) -> None:
        for k in range(2):
            self._images[k] = self._renderers[k].render(self._field[k], self._pressure[k])
        self._images_current = True


def _subset(c: PadContacts, sel: NDArray[np.bool_]) -> PadContacts:
    return PadContacts(
        c.uv_mm[sel],
        c.normal_mm[sel],
        c.normal_force[sel],
        c.friction[sel],
        c.geom[sel],
        c.body[sel],
    )

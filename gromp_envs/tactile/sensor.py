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

from collections.abc import Iterator
from contextlib import contextmanager
from math import atan2, cos, sin
from typing import Literal

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray

from gromp_envs.tactile.contacts import PadContactReader, PadContacts, PressureRaster
from gromp_envs.tactile.flow import ShearFlow
from gromp_envs.tactile.gel import (
    CELL_PITCH_MM,
    GRID_COLS,
    GRID_ROWS,
    IMAGE_HEIGHT,
    IMAGE_WIDTH,
    GelParams,
    _bristle_update,
    _slip_limit,
    cell_centers_mm,
    rigid_increment,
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
        cv_threads: OpenCV threads used inside :meth:`reset`, :meth:`update` and
            :meth:`images` (OpenCV's global setting is restored afterwards); ``None`` (the
            default) leaves OpenCV's own setting. 1 is fastest for these small images, but
            switching OpenCV's thread pool deadlocks in a process forked after the parent ran
            OpenCV threads (``fork``-started vector-env or pool workers): prefer calling
            ``cv2.setNumThreads(1)`` once at the start of such a program.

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
        cv_threads: int | None = None,
    ) -> None:
        if not isinstance(model, mujoco.MjModel):
            raise TypeError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
        if mode not in ("flow", "direct"):
            raise ValueError(f"mode must be 'flow' or 'direct', got {mode!r}")
        if params is None:
            params = GelParams()
        if not isinstance(params, GelParams):
            raise TypeError(f"params must be a GelParams, got {type(params).__name__}")
        if cv_threads is not None and (
            isinstance(cv_threads, bool) or not isinstance(cv_threads, int) or cv_threads < 1
        ):
            raise ValueError(f"cv_threads must be None or an int >= 1, got {cv_threads!r}")
        if len(sites) != 2 or len(pads) != 2:
            raise ValueError("sites and pads must each name exactly two (left, right) elements")
        self.model = model
        self.mode: Mode = mode
        self.render_images = bool(render_images)
        self.cv_threads = cv_threads
        self.params = params
        self._site_ids = [_name_id(model, mujoco.mjtObj.mjOBJ_SITE, s, "site") for s in sites]
        self._pad_ids = [_name_id(model, mujoco.mjtObj.mjOBJ_GEOM, g, "geom") for g in pads]
        self._centers = cell_centers_mm()
        self._raster = PressureRaster(params.pressure_sigma_mm)
        self._reader = PadContactReader(model, self._pad_ids, self._site_ids)
        self._canvas = self._raster.new_canvas(2)  # reused raster buffer, zeroed every step
        self._renderers = [GelRenderer(seed=texture_seed + k) for k in range(2)]
        self._flows = (
            [ShearFlow(r.reference_gray, preset=flow_preset) for r in self._renderers]
            if mode == "flow"
            else None
        )
        self._spread_cells = params.spread_sigma_mm / CELL_PITCH_MM
        k = 2 * int(np.ceil(2.5 * self._spread_cells)) + 1  # as in spread_field
        self._spread_ksize = (k, k)
        self._both = np.zeros((GRID_ROWS, GRID_COLS, 4), dtype=np.float32)
        self._rest_shear = np.zeros((4, GRID_ROWS, GRID_COLS), dtype=np.float32)
        if self._flows is not None:  # flow of the undeformed frame onto itself (~0)
            for k in range(2):
                with _cv_threads(cv_threads):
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
        with _cv_threads(self.cv_threads):
            self._measure(data, move=False)

    def update(self, data: mujoco.MjData) -> None:
        """Advance the gel state to the current ``data`` (once per control step).

        Raises:
            RuntimeError: if :meth:`reset` was not called first.
        """
        if self._prev is None:
            raise RuntimeError("TactileSensor.update() called before reset()")
        self._check_data(data)
        with _cv_threads(self.cv_threads):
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
            with _cv_threads(self.cv_threads):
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
        theta, trans = self._planar_motions(data, [site], [body])
        return float(theta[0]), trans[0]

    def _planar_motions(
        self, data: mujoco.MjData, sites: list[int], bodies: list[int]
    ) -> tuple[NDArray, NDArray]:
        """:meth:`_planar_motion` of several (site, body) pairs at once: ``(n,)``, ``(n, 2)``."""
        assert self._prev is not None
        xpos0, xmat0, spos0, smat0 = self._prev
        theta = np.empty(len(sites))
        trans = np.empty((len(sites), 2))
        for i, (site, body) in enumerate(zip(sites, bodies)):
            theta[i], trans[i, 0], trans[i, 1] = _planar_motion(
                smat0[site].tolist(),
                data.site_xmat[site].tolist(),
                xmat0[body].tolist(),
                data.xmat[body].tolist(),
                (xpos0[body] - spos0[site]).tolist(),
                (data.xpos[body] - data.site_xpos[site]).tolist(),
            )
        return theta, trans

    def _measure(self, data: mujoco.MjData, move: bool) -> None:
        p = self.params
        contacts = self._reader(data)
        counts = [c.count for c in contacts]
        if counts[0] == 0 and counts[1] == 0:
            self._no_contact()
            return
        raster = self._raster
        canvas = self._canvas
        canvas.fill(0.0)
        bodies: list[NDArray] = []
        for k, c in enumerate(contacts):
            if counts[k] == 0:
                ub = c.body[:1]
            elif counts[k] == 1 or (c.body == c.body[0]).all():
                ub = c.body[:1]
                self._add_patches(canvas[k], c)
            else:
                ub = np.unique(c.body)
            bodies.append(ub)
        pressure = raster.to_cells(canvas)
        mu = np.full(2, FALLBACK_FRICTION)
        theta = np.zeros(2)
        trans = np.zeros((2, 2))
        owners: list[tuple[NDArray, NDArray] | None] = [None, None]
        moving: list[int] = []
        for k, c in enumerate(contacts):
            if counts[k] == 0:
                self._normal_force[k] = 0.0
                continue
            total = float(c.normal_force.sum())
            self._normal_force[k] = total
            mu[k] = (
                p.friction if p.friction is not None else float(c.friction @ c.normal_force) / total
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
                moving.append(k)
        if moving:
            sites = [self._site_ids[k] for k in moving]
            th, tr = self._planar_motions(data, sites, [int(bodies[k][0]) for k in moving])
            theta[moving] = th
            trans[moving] = tr
        self._pressure[:] = pressure
        state = self._state
        points = self._centers + state
        # In-plane rigid motion of each finger's body, ``R(theta) x + t - x`` for all cells at
        # once: row vectors times ``(R - I)^T``.
        rot = []
        for th in theta.tolist():
            c, s = cos(th) - 1.0, sin(th)
            rot.append(((c, s), (-s, c)))
        increment = np.matmul(points.reshape(2, -1, 2), np.array(rot)).reshape(points.shape)
        increment += trans[:, None, None, :]
        if move:
            for k, own in enumerate(owners):
                if own is None:
                    continue
                for b in own[0]:
                    th, t = self._planar_motion(data, self._site_ids[k], int(b))
                    sel = own[1] == b
                    increment[k][sel] = rigid_increment(points[k][sel], th, t)
        limit = _slip_limit(
            pressure.astype(np.float64),
            mu[:, None, None],
            p.shear_stiffness_kpa_per_mm,
            p.max_displacement_mm,
            p.min_pressure_kpa,
        )
        state[:] = _bristle_update(state, increment, limit)
        # Both fingers' (u, v) smoothed as one 4-channel image [u_L, v_L, u_R, v_R].
        both = self._both
        both.reshape(GRID_ROWS, GRID_COLS, 2, 2)[:] = state.transpose(1, 2, 0, 3)
        if self._spread_cells > 0:
            both = cv2.GaussianBlur(
                both, self._spread_ksize, self._spread_cells, borderType=cv2.BORDER_REPLICATE
            )
        self._field[:] = both.reshape(GRID_ROWS, GRID_COLS, 2, 2).transpose(2, 0, 1, 3)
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
        if self.mode == "flow":
            assert self._flows is not None
            for k in range(2):
                # The flow input is the grey frame, composed directly (same as the RGB image's
                # luma up to rounding), so the shear does not depend on ``render_images``.
                renderer = self._renderers[k]
                if self.render_images:
                    self._images[k], gray = renderer.render_pair(self._field[k], self._pressure[k])
                else:
                    gray = renderer.render_gray(self._field[k], self._pressure[k])
                s = self._flows[k].shear(gray)
                self._shear[2 * k] = s[..., 0]
                self._shear[2 * k + 1] = s[..., 1]
            self._images_current = self.render_images
        else:
            if self.render_images:
                self._render()
            self._shear[:] = self._field.transpose(0, 3, 1, 2).reshape(4, *self._shape2)

    def _add_patches(self, layer: NDArray[np.float32], c: PadContacts) -> None:
        """Rasterise the contacts of ``c`` into ``layer``, one convex patch per geom."""
        if c.count == 0:
            return
        if c.count == 1 or (c.geom == c.geom[0]).all():
            self._raster.add_patch_unchecked(layer, c.uv_mm, c.normal_force)
            return
        for g in np.unique(c.geom):
            sel = c.geom == g
            self._raster.add_patch_unchecked(layer, c.uv_mm[sel], c.normal_force[sel])

    def _render(self) -> None:
        for k in range(2):
            self._images[k] = self._renderers[k].render(self._field[k], self._pressure[k])
        self._images_current = True


def _planar_motion(
    s0: list[float],
    s1: list[float],
    b0: list[float],
    b1: list[float],
    e0: list[float],
    e1: list[float],
) -> tuple[float, float, float]:
    """In-plane motion ``(theta, du, dv)`` (rad, mm) of a body relative to a pad frame.

    ``s0, s1`` (pad) and ``b0, b1`` (body) are the row-major world rotations before and after,
    ``e0, e1`` the body origin minus the pad origin (world, m). With ``R = Rs^T Rb`` and
    ``p = Rs^T e`` the body pose in the pad frame, the motion is ``Rd = R1 R0^T``,
    ``td = p1 - Rd p0``, i.e. ``Rd = Rs1^T A Rs0`` and ``td = Rs1^T (e1 - A e0)`` with the world
    rotation increment ``A = Rb1 Rb0^T``. Plain floats: a 3 x 3 product is cheaper this way than
    as numpy calls.
    """
    # A = Rb1 Rb0^T (row-major), written out: comprehensions cost more than the arithmetic.
    p0, p1, p2, p3, p4, p5, p6, p7, p8 = b1
    q0, q1, q2, q3, q4, q5, q6, q7, q8 = b0
    a0 = p0 * q0 + p1 * q1 + p2 * q2
    a1 = p0 * q3 + p1 * q4 + p2 * q5
    a2 = p0 * q6 + p1 * q7 + p2 * q8
    a3 = p3 * q0 + p4 * q1 + p5 * q2
    a4 = p3 * q3 + p4 * q4 + p5 * q5
    a5 = p3 * q6 + p4 * q7 + p5 * q8
    a6 = p6 * q0 + p7 * q1 + p8 * q2
    a7 = p6 * q3 + p7 * q4 + p8 * q5
    a8 = p6 * q6 + p7 * q7 + p8 * q8
    # w = e1 - A e0, then (du, dv) = first two components of Rs1^T w
    x, y, z = e0
    w0 = e1[0] - (a0 * x + a1 * y + a2 * z)
    w1 = e1[1] - (a3 * x + a4 * y + a5 * z)
    w2 = e1[2] - (a6 * x + a7 * y + a8 * z)
    r0, r1, _, r3, r4, _, r6, r7, _ = s1
    du = (r0 * w0 + r3 * w1 + r6 * w2) * 1000.0
    dv = (r1 * w0 + r4 * w1 + r7 * w2) * 1000.0
    # rows 0, 1 of B = Rs1^T A, then the upper 2 x 2 block of Rd = B Rs0
    b00 = r0 * a0 + r3 * a3 + r6 * a6
    b01 = r0 * a1 + r3 * a4 + r6 * a7
    b02 = r0 * a2 + r3 * a5 + r6 * a8
    b10 = r1 * a0 + r4 * a3 + r7 * a6
    b11 = r1 * a1 + r4 * a4 + r7 * a7
    b12 = r1 * a2 + r4 * a5 + r7 * a8
    t0, t1, _, t3, t4, _, t6, t7, _ = s0
    d00 = b00 * t0 + b01 * t3 + b02 * t6
    d01 = b00 * t1 + b01 * t4 + b02 * t7
    d10 = b10 * t0 + b11 * t3 + b12 * t6
    d11 = b10 * t1 + b11 * t4 + b12 * t7
    return atan2(d10 - d01, d00 + d11), du, dv


@contextmanager
def _cv_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``n`` OpenCV threads (``None``: unchanged), then restore them."""
    prev = cv2.getNumThreads() if n is not None else None
    if prev is None or prev == n:
        yield
        return
    cv2.setNumThreads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(prev)


def _subset(c: PadContacts, sel: NDArray[np.bool_]) -> PadContacts:
    return PadContacts(
        c.uv_mm[sel],
        c.normal_mm[sel],
        c.normal_force[sel],
        c.friction[sel],
        c.geom[sel],
        c.body[sel],
    )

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

Physics: every contact of a pad geom loads its gel, whatever body it touches. The cells a body
presses are stuck to it and deform under the tangential force and torque that body exerts on
the pad (MuJoCo's contact forces): ``F / (k A)`` while it sticks, saturating at the slip limit
``mu p / k`` where it slides, back to zero when the load goes (see
:mod:`gromp_envs.tactile.gel`). MuJoCo
describes a flat face contact by the corners of the overlap polygon and a line contact by its
end points (for mesh and other convex pairs through multi-point CCD, on by default in MuJoCo 4;
keep ``multiccd`` enabled). A single contact point is read as a small round patch.

Size: the sensor class and :func:`sensor_update`, the compiled kernel that chains the stages for
one update (its ~150 lines mirror the class's direct-mode path and must change with it).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager, nullcontext
from typing import Literal

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray

from gromp_envs.layout import TACTILE_MODES
from gromp_envs.tactile.compile import njit as _jit
from gromp_envs.tactile.contacts import (
    PadContactReader,
    PressureRaster,
    gather_pad_contacts,
    raster_patches,
    raster_to_cells,
)
from gromp_envs.tactile.flow import ShearFlow
from gromp_envs.tactile.gel import (
    CELL_AREA_MM2,
    CELL_PITCH_MM,
    GEL_SOLVE_ITERATIONS,
    GEL_SOLVE_TOL,
    GRID_COLS,
    GRID_ROWS,
    IMAGE_HEIGHT,
    IMAGE_WIDTH,
    GelParams,
    cell_centers_mm,
    gel_solve,
    spread_cells,
)
from gromp_envs.tactile.render import GelRenderer

#: Site and pad geom names of the two fingers, in output order (left, right).
DEFAULT_SITES = ("left_gel", "right_gel")
DEFAULT_PADS = ("left_pad", "right_pad")
#: Pixel binning of the grey frames the flow mode measures the shear on (DIS's finest scale of
#: the full frame is half resolution: the same flow, without rendering the full frame).
FLOW_BINNING = 2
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

    The gel displacement is a function of the current contact forces (see
    :mod:`gromp_envs.tactile.gel`): call :meth:`reset` at the start of an episode (after
    ``mj_forward``/the handoff) and :meth:`update` once per control step, after the physics
    substeps.

    Args:
        model: MuJoCo model with the two gel sites and pad geoms.
        mode: ``"flow"`` (default) renders both gel images and measures the shear by DIS optical
            flow from the undeformed frame, as with the real sensor (on the camera's 2 x 2-binned
            grey frame, :data:`FLOW_BINNING`: the resolution DIS's finest scale works at);
            ``"direct"`` returns the analytic displacement field (much faster).
        render_images: Render the RGB images at every :meth:`update` (set it when they are
            observed every step). Otherwise they are rendered lazily when :meth:`images` is
            called, and flow mode composes only the binned grey frame it needs for the flow.
        params: Gel parameters (:class:`~gromp_envs.tactile.gel.GelParams`).
        sites: Names of the (left, right) gel sites.
        pads: Names of the (left, right) pad geoms.
        texture_seed: Seed of the gel speckle texture (left uses it, right ``seed + 1``).
        flow_preset: Optical-flow preset (:data:`~gromp_envs.tactile.flow.FLOW_PRESETS`).
        cv_threads: OpenCV threads used inside :meth:`reset`, :meth:`update` and
            :meth:`images` (OpenCV's global setting is restored afterwards); ``None`` (the
            default) leaves OpenCV's own setting. 1 is fastest for these small images, but
            switching OpenCV's thread pool deadlocks in a process forked after the parent ran
            OpenCV threads (``fork``-started vector-env or pool workers): prefer calling
            ``cv2.setNumThreads(1)`` once at the start of such a program.

    The contact-to-shear update runs as one compiled (numba) call; its first use in a fresh
    install compiles the kernels (about 20 s, cached on disk afterwards).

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
        if mode not in TACTILE_MODES:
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
        self._flows = None
        if mode == "flow":  # flow from the undeformed, unloaded (binned) frame
            rest = (np.zeros((GRID_ROWS, GRID_COLS, 2)), np.zeros((GRID_ROWS, GRID_COLS)))
            self._flows = [
                ShearFlow(r.render_gray(*rest, FLOW_BINNING), flow_preset, binning=FLOW_BINNING)
                for r in self._renderers
            ]
            self._flow_frames = [np.empty_like(f.reference) for f in self._flows]
        spread_cells = params.spread_sigma_mm / CELL_PITCH_MM
        if spread_cells > 0:  # the kernel of gel.spread_field
            k = 2 * int(np.ceil(2.5 * spread_cells)) + 1
            self._spread_kernel = cv2.getGaussianKernel(k, spread_cells).ravel()
        else:
            self._spread_kernel = np.ones(1)
        self._rest_shear = np.zeros((4, GRID_ROWS, GRID_COLS), dtype=np.float32)
        if self._flows is not None:  # flow of the undeformed frame onto itself (~0)
            for k in range(2):
                with opencv_threads(cv_threads):
                    rest = self._flows[k].shear(self._flows[k].reference)
                self._rest_shear[2 * k : 2 * k + 2] = rest.transpose(2, 0, 1)
        shape = (2, GRID_ROWS, GRID_COLS)
        self._state = np.zeros((*shape, 2))  # cell displacement (mm), (finger, r, c, uv)
        self._field = np.zeros((*shape, 2), dtype=np.float32)  # observed displacement
        self._pressure = np.zeros(shape, dtype=np.float32)
        self._shear = np.zeros((4, GRID_ROWS, GRID_COLS), dtype=np.float32)
        self._normal_force = np.zeros(2)
        self._load = np.zeros((2, 3))
        self._gel_args = (
            float(params.shear_stiffness_kpa_per_mm),
            float(params.max_displacement_mm),
            float(params.min_pressure_kpa),
            float(CELL_AREA_MM2),
            int(GEL_SOLVE_ITERATIONS),
            float(GEL_SOLVE_TOL),
        )
        self._images = np.empty((2, IMAGE_HEIGHT, IMAGE_WIDTH, 3), dtype=np.uint8)
        self._images_current = False
        self._started = False
        #: Optional ``hook(frame)`` applied in place to every gel frame (uint8) before the
        #: optical flow and to the RGB images: camera noise and illumination drift of the
        #: realism ladder (:mod:`gromp_envs.core.realism`). ``None``: clean frames.
        self.frame_hook = None

    # ------------------------------------------------------------------ lifecycle
    def reset(self, data: mujoco.MjData) -> None:
        """Start a new episode from the current state of ``data`` (after ``mj_forward``).

        The shear, pressure and images reflect the current contacts and their forces.
        """
        self._check_data(data)
        self._started = True
        with opencv_threads(self.cv_threads):
            self._measure(data)

    def update(self, data: mujoco.MjData) -> None:
        """Advance the gel state to the current ``data`` (once per control step).

        Raises:
            RuntimeError: if :meth:`reset` was not called first.
        """
        if not self._started:
            raise RuntimeError("TactileSensor.update() called before reset()")
        self._check_data(data)
        with opencv_threads(self.cv_threads):
            self._measure(data)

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

    @property
    def tangential_load(self) -> NDArray[np.float64]:
        """``(2, 3)`` load on the (left, right) pad from MuJoCo's contact forces: the tangential
        force ``(f_u, f_v)`` (N) in its gel plane and the torque about its normal through the
        gel origin (N mm). The gel's traction ``k d`` over its cells carries the part of this
        load that falls on the active area."""
        return self._load.copy()

    def images(self) -> NDArray[np.uint8]:
        """``(2, 104, 144, 3)`` uint8 raw RGB gel images (left, right) of the current state."""
        if not self._started:
            raise RuntimeError("TactileSensor.images() called before reset()")
        if not self._images_current:
            with opencv_threads(self.cv_threads):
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

    def _measure(self, data: mujoco.MjData) -> None:
        count = sensor_update(
            *self._reader.contact_inputs(data),
            data.site_xpos,
            data.site_xmat,
            np.nan if self.params.friction is None else self.params.friction,
            FALLBACK_FRICTION,
            self._raster.kernel_args,
            self._canvas,
            self._state,
            self._centers,
            self._gel_args,
            self._spread_kernel,
            self._pressure,
            self._field,
            self._shear,
            self._normal_force,
            self._load,
        )
        if count == 0:
            self._no_contact()
        else:
            self._outputs()

    def _no_contact(self) -> None:
        """Nothing touches either pad: the gel is unloaded and relaxed (zeroed by the update)."""
        self._images_current = False
        if self.mode == "flow" and self.frame_hook is not None:  # noisy frames: real flow
            assert self._flows is not None
            for k in range(2):
                gray = self._flow_frames[k]
                gray[...] = self._flows[k].reference
                self.frame_hook(gray)
                self._flows[k].shear_into(gray, self._shear[2 * k], self._shear[2 * k + 1])
            return
        # In flow mode the frames equal the reference frames: reuse their (cached) flow.
        self._shear[:] = self._rest_shear if self.mode == "flow" else 0.0

    def _outputs(self) -> None:
        """Images (when asked for) and the shear observation from the current field."""
        self._images_current = False
        if self.mode == "flow":
            assert self._flows is not None
            for k in range(2):
                # The flow input is the camera's 2 x 2-binned grey frame, composed directly (the
                # resolution DIS works at anyway), so the shear does not depend on the images.
                gray = self._flow_frames[k]
                self._renderers[k].render_gray_into(
                    self._field[k], self._pressure[k], FLOW_BINNING, gray
                )
                if self.frame_hook is not None:
                    self.frame_hook(gray)
                self._flows[k].shear_into(gray, self._shear[2 * k], self._shear[2 * k + 1])
            if self.render_images:
                self._render()
            self._images_current = self.render_images
        elif self.render_images:  # (direct mode: sensor_update wrote the shear)
            self._render()

    def _render(self) -> None:
        for k in range(2):
            self._images[k] = self._renderers[k].render(self._field[k], self._pressure[k])
            if self.frame_hook is not None:
                self.frame_hook(self._images[k])
        self._images_current = True


def opencv_threads(n: int | None) -> AbstractContextManager[None]:
    """Context running its block with ``n`` OpenCV threads (``None``: unchanged, no cost)."""
    if n is None or cv2.getNumThreads() == n:
        return nullcontext()
    return _switched_cv_threads(n)


@contextmanager
def _switched_cv_threads(n: int) -> Iterator[None]:
    prev = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(prev)


# ------------------------------------------------------------------ compiled kernels
@_jit
def _distinct(values):
    """The distinct values of a short int array, ascending (``np.unique`` for a handful)."""
    out = np.empty(values.shape[0], np.int64)
    n = 0
    for v in values:
        t = 0
        while t < n and out[t] < v:
            t += 1
        if t < n and out[t] == v:
            continue
        for q in range(n, t, -1):  # insert at t
            out[q] = out[q - 1]
        out[t] = v
        n += 1
    return out[:n].copy()


@_jit
def sensor_update(
    contacts, efc_force, elliptic, pad_of_geom, site_ids, geom_bodyid, min_force,
    site_xpos, site_xmat, friction_override, fallback_friction,
    raster, canvas, state, centers, gel, spread,
    pressure, field, shear, normal_force, pad_load,
):  # fmt: skip
    """One tactile update of all pads, from the contact list to the shear (direct mode).

    ``contacts`` is ``(geom, exclude, efc_address, dim, pos, frame, friction)`` of
    ``data.contact``; ``raster`` is ``(u0, v0, px_mm, min_fraction, upsample, margin, kernel)``
    of the pressure raster (``canvas`` its scratch layers, one per pad) and ``gel`` is
    ``(stiffness, max_disp, min_p, cell_area, iterations, tolerance)``. The contacts of each pad
    are gathered with their normal and tangential forces (:func:`gather_pad_contacts`) and
    rasterised per geom pair (:func:`raster_patches`, :func:`raster_to_cells`). A pad touched by
    several bodies gets one pressure layer per body, and each cell belongs to the body pressing
    hardest on it. The cells of each (pad, body) region then deform under that body's
    tangential load and torque on the pad (:func:`gel_solve`), scaled by the fraction of its
    normal force that falls on the active area (the part of the contact outside it carries its
    share of the load unseen), with slip limits ``min(mu p / k, max_disp)`` (zero where ``p <=
    min_p``); ``state`` receives the cell displacement, ``field`` and ``shear`` its spread
    (:func:`spread_cells`). The friction of a pad is ``friction_override`` unless NaN, else the
    force-weighted mean of its contacts (``fallback_friction`` without contacts).
    ``pad_load`` ``(npad, 3)`` receives each pad's whole tangential load ``(f_u, f_v)`` (N) and
    torque about its gel origin (N mm). Returns the number of pad contacts; with none, the
    state, pressure, field, shear, forces and loads are zeroed.
    """
    u0, v0, px_mm, min_fraction, upsample, margin, kernel = raster
    stiffness, max_disp, min_p, cell_area, iters, tol = gel
    npad = site_ids.shape[0]
    start, local, force, frict, other, body, load = gather_pad_contacts(
        contacts, efc_force, elliptic, pad_of_geom, site_ids, geom_bodyid, min_force,
        site_xpos, site_xmat,
    )  # fmt: skip
    total = start[npad]
    state.fill(0.0)
    pad_load.fill(0.0)
    if total == 0:
        pressure.fill(0.0)
        field.fill(0.0)
        shear.fill(0.0)
        normal_force.fill(0.0)
        return 0
    uv = np.empty((total, 2))
    for i in range(total):
        uv[i, 0] = local[i, 0]
        uv[i, 1] = local[i, 1]
    canvas.fill(0.0)
    mu = np.full(npad, fallback_friction)
    rows, cols = pressure.shape[1], pressure.shape[2]
    region_of_cell = np.empty(pressure.shape, np.int64)
    # Region k is pad k's single body; extra regions for pads touched by several bodies.
    nmax = npad + total
    region_pad = np.empty(nmax, np.int64)
    region_load = np.zeros((nmax, 3))
    region_fn = np.zeros(nmax)
    region_seen = np.full(nmax, -1.0)  # visible normal force (N), -1: from the pad's pressure
    nregion = npad
    a_cell = cell_area * 1e-3
    for k in range(npad):
        region_pad[k] = k
        region_of_cell[k].fill(k)
        a, b = start[k], start[k + 1]
        fsum = 0.0
        fmu = 0.0
        for i in range(a, b):
            fsum += force[i]
            fmu += force[i] * frict[i]
            pad_load[k, 0] += load[i, 0]
            pad_load[k, 1] += load[i, 1]
            pad_load[k, 2] += local[i, 0] * load[i, 1] - local[i, 1] * load[i, 0] + load[i, 2]
        normal_force[k] = fsum
        if b == a:
            continue
        mu[k] = fmu / fsum if np.isnan(friction_override) else friction_override
        bodies = _distinct(body[a:b])
        if bodies.shape[0] == 1:
            for t in range(3):
                region_load[k, t] = pad_load[k, t]
            region_fn[k] = fsum
            raster_patches(canvas[k], uv[a:b], force[a:b], other[a:b], u0, v0, px_mm,
                           min_fraction)  # fmt: skip
            continue
        # Several bodies on this pad: one layer and one region each.
        nb = bodies.shape[0]
        layers = np.zeros((nb, canvas.shape[1], canvas.shape[2]), np.float32)
        for j in range(nb):
            m = 0
            for i in range(a, b):
                m += body[i] == bodies[j]
            uv_j, f_j, g_j = np.empty((m, 2)), np.empty(m), np.empty(m, np.int64)
            m = 0
            g = nregion + j
            region_pad[g] = k
            for i in range(a, b):
                if body[i] == bodies[j]:
                    uv_j[m, 0], uv_j[m, 1], f_j[m], g_j[m] = uv[i, 0], uv[i, 1], force[i], other[i]
                    m += 1
                    region_fn[g] += force[i]
                    region_load[g, 0] += load[i, 0]
                    region_load[g, 1] += load[i, 1]
                    region_load[g, 2] += local[i, 0] * load[i, 1] - local[i, 1] * load[i, 0]
                    region_load[g, 2] += load[i, 2]
            raster_patches(layers[j], uv_j, f_j, g_j, u0, v0, px_mm, min_fraction)
        per_body = np.empty((nb, rows, cols), np.float32)
        raster_to_cells(layers, upsample, margin, kernel, per_body)
        for j in range(nb):
            region_seen[nregion + j] = 0.0
        for r in range(rows):
            for c in range(cols):
                best = 0
                for j in range(nb):
                    if per_body[j, r, c] > per_body[best, r, c]:
                        best = j
                region_of_cell[k, r, c] = nregion + best
                region_seen[nregion + best] += per_body[best, r, c] * a_cell
        nregion += nb
        for j in range(nb):  # (the cell average and blur are linear: sum the layers)
            for r in range(canvas.shape[1]):
                for c in range(canvas.shape[2]):
                    canvas[k, r, c] += layers[j, r, c]
    raster_to_cells(canvas, upsample, margin, kernel, pressure)
    limit = np.zeros((npad, rows, cols))
    for k in range(npad):
        seen = 0.0
        for r in range(rows):
            for c in range(cols):
                p = pressure[k, r, c]
                seen += p * a_cell
                if p > min_p:
                    limit[k, r, c] = max(min(mu[k] * p / stiffness, max_disp), 0.0)
        if region_seen[k] < 0:
            region_seen[k] = seen
    scaled = np.empty(3)
    for g in range(nregion):
        if not region_fn[g] > 0:
            continue
        frac = min(region_seen[g] / region_fn[g], 1.0)
        for t in range(3):
            scaled[t] = frac * region_load[g, t]
        k = region_pad[g]
        gel_solve(limit[k], centers, region_of_cell[k], g, scaled, stiffness, cell_area, iters,
                  tol, state[k])  # fmt: skip
    spread_cells(state, spread, field, shear)
    return total

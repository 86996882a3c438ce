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
from gromp_envs.tactile.contacts import PadContactReader, PressureRaster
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
)
from gromp_envs.tactile.kernels import sensor_update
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
        flow_preset: DIS optical-flow preset (:data:`~gromp_envs.tactile.flow.DIS_PRESETS`).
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
                self._flows[k].shear_into(gray, self._shear[2 * k], self._shear[2 * k + 1])
            if self.render_images:
                self._render()
            self._images_current = self.render_images
        elif self.render_images:  # (direct mode: sensor_update wrote the shear)
            self._render()

    def _render(self) -> None:
        for k in range(2):
            self._images[k] = self._renderers[k].render(self._field[k], self._pressure[k])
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

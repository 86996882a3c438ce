"""Synthetic in-hand samples rendered with the env's own gel model (no MuJoCo step needed).

For tests and benchmarks before a simulated in-hand dataset exists, and as a controlled
setting: a flat object face (default 8 mm x 14 mm) is pressed between both pads at in-hand pose
``(y, z, theta)`` (object centre at ``(y, z)`` in the finger plane, rotated by ``theta`` about
tool x). The images are made by the same pieces as ``gromp_envs.tactile.TactileSensor``:

1. the face is mapped into each pad's gel frame (env contract: left pad
   ``u = -y_tool, v = +z_tool``; right pad ``u = +y_tool, v = +z_tool``, mirror images); its
   grip force (random per sample) is spread uniformly over it, modulated by a random linear
   force gradient (a slightly tilted object), rasterised 4x finer than the 13 x 18 cell grid,
   blurred by the gel's load spreading (``GelParams.pressure_sigma_mm``) and averaged per cell
   (the same recipe as the sensor's pressure raster);
2. a random residual shear (translation and twist, up to the gel's slip range) is applied to the
   loaded cells and smoothed like the sensor's field — a nuisance unrelated to the pose;
3. :class:`gromp_envs.tactile.render.GelRenderer` renders the raw images (left texture seed
   ``texture_seed``, right ``texture_seed + 1``, as the sensor does), and Gaussian camera noise
   is added.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_envs.tactile.gel import (
    CELL_PITCH_MM,
    GRID_COLS,
    GRID_ROWS,
    GelParams,
    cell_centers_mm,
    spread_field,
)
from gromp_envs.tactile.render import GelRenderer
from gromp_policies.inhand.dataset import InHandDataset

#: Pressure (kPa) above which a cell counts as loaded for the nuisance shear.
LOADED_KPA = 1.0
#: Raster sub-pixels per cell (each axis) of the pressure rasterisation.
RASTER_UPSAMPLE = 4


def face_pressure(
    center_uv: ArrayLike,
    angle: float,
    size_mm: tuple[float, float],
    force_n: float,
    gradient: ArrayLike,
    sigma_mm: float,
) -> NDArray[np.float32]:
    """Cell pressure map ``(13, 18)`` (kPa) of a flat rectangular face pressed onto a gel.

    Args:
        center_uv: face centre in the gel frame (mm).
        angle: rotation of the face's first axis from the gel's u axis (rad).
        size_mm: face size along its two axes (mm).
        force_n: total normal force (N).
        gradient: relative force change per half face size along the face's two axes
            (``(0, 0)`` = uniform load).
        sigma_mm: Gaussian load spreading of the gel (mm).
    """
    up = RASTER_UPSAMPLE
    px = CELL_PITCH_MM / up
    H, W = GRID_ROWS * up, GRID_COLS * up
    u = (np.arange(W) + 0.5) * px - GRID_COLS * CELL_PITCH_MM / 2
    v = (np.arange(H) + 0.5) * px - GRID_ROWS * CELL_PITCH_MM / 2
    uu, vv = np.meshgrid(u - center_uv[0], v - center_uv[1])
    c, s = np.cos(angle), np.sin(angle)
    a = (c * uu + s * vv) / (size_mm[0] / 2)  # face coordinates, -1..1 inside
    b = (-s * uu + c * vv) / (size_mm[1] / 2)
    inside = (np.abs(a) <= 1.0) & (np.abs(b) <= 1.0)
    density = 1.0 + gradient[0] * a + gradient[1] * b
    load = np.where(inside, np.clip(density, 0.05, None), 0.0).astype(np.float32)
    # kPa: N / mm^2 * 1000, uniform over the true face area (the part off the pad is not felt)
    load *= np.float32(1000.0 * force_n / (size_mm[0] * size_mm[1]))
    sig = sigma_mm / px
    k = 2 * int(np.ceil(3.0 * sig)) + 1
    load = cv2.GaussianBlur(load, (k, k), sig, borderType=cv2.BORDER_CONSTANT)
    return load.reshape(GRID_ROWS, up, GRID_COLS, up).mean(axis=(1, 3))


@dataclass(frozen=True)
class SyntheticGelSpec:
    """Parameters of the synthetic in-hand sample generator.

    Args:
        footprint_mm: size of the pressed object face along the object's in-plane axes
            (object y, object z), in mm.
        grip_force_n: range of the normal force per finger (N), sampled per sample.
        force_gradient: maximal relative force difference across the face (tilt), sampled
            per finger.
        shear_mm: maximal residual gel shear (mm) of the nuisance displacement, per axis.
        twist_rad: maximal residual twist (rad) of the nuisance displacement.
        noise_std: Gaussian camera noise (intensity units, 0..255 scale).
        texture_seed: speckle seed of the left gel (right uses ``texture_seed + 1``).
    """

    footprint_mm: tuple[float, float] = (8.0, 14.0)
    grip_force_n: tuple[float, float] = (6.0, 14.0)
    force_gradient: float = 0.3
    shear_mm: float = 0.4
    twist_rad: float = 0.02
    noise_std: float = 1.0
    texture_seed: int = 0


def render_synthetic_gel(
    se2: ArrayLike,
    rng: np.random.Generator,
    spec: SyntheticGelSpec | None = None,
    return_shear: bool = False,
) -> NDArray[np.uint8] | tuple[NDArray[np.uint8], NDArray[np.float32]]:
    """Render gel image pairs for in-hand poses.

    Args:
        se2: ``(N, 3)`` or ``(3,)`` in-hand poses ``(y, z, theta)`` in metres / radians.
        rng: numpy generator for forces, nuisance shear and camera noise.
        spec: generator parameters (defaults: :class:`SyntheticGelSpec`).
        return_shear: also return the displacement fields in the env's ``obs["shear"]``
            layout ``(N, 4, 13, 18)`` (mm; ``x_L, y_L, x_R, y_R``).

    Returns:
        uint8 ``(N, 2, 104, 144, 3)`` (or ``(2, 104, 144, 3)``) images, left finger first
        (and the shear fields with ``return_shear``).
    """
    spec = spec or SyntheticGelSpec()
    se2 = np.asarray(se2, dtype=np.float64)
    single = se2.ndim == 1
    se2 = np.atleast_2d(se2)
    if se2.ndim != 2 or se2.shape[1] != 3 or not np.all(np.isfinite(se2)):
        raise ValueError(f"se2 must be finite (N, 3) or (3,), got shape {se2.shape}")
    gel = GelParams()
    renderers = [GelRenderer(seed=spec.texture_seed + k) for k in range(2)]
    centers = cell_centers_mm()  # (13, 18, 2) cell (u, v) in mm
    spread_cells = gel.spread_sigma_mm / CELL_PITCH_MM
    n = se2.shape[0]
    out = np.empty((n, 2, renderers[0].height, renderers[0].width, 3), dtype=np.uint8)
    shear = np.zeros((n, 4, GRID_ROWS, GRID_COLS), dtype=np.float32)
    for i, (y, z, th) in enumerate(se2):
        force = rng.uniform(*spec.grip_force_n)
        for k, sign in enumerate((-1.0, 1.0)):  # left pad: u = -y, right pad: u = +y
            # Mirror: on the left pad the face's y axis points along -u, its rotation flips.
            angle = -th if sign < 0 else th
            grad = spec.force_gradient * rng.uniform(-1.0, 1.0, size=2)
            pressure = face_pressure(
                (sign * y * 1e3, z * 1e3),
                angle,
                spec.footprint_mm,
                force,
                grad,
                gel.pressure_sigma_mm,
            )
            shift = rng.uniform(-spec.shear_mm, spec.shear_mm, size=2)
            twist = rng.uniform(-spec.twist_rad, spec.twist_rad)
            loaded = pressure > LOADED_KPA
            pivot = centers[loaded].mean(axis=0) if loaded.any() else np.zeros(2)
            rel = centers - pivot
            disp = shift + twist * np.stack([-rel[..., 1], rel[..., 0]], axis=-1)
            disp = np.where(loaded[..., None], disp, 0.0)
            disp = spread_field(disp, spread_cells)
            shear[i, 2 * k] = disp[..., 0]
            shear[i, 2 * k + 1] = disp[..., 1]
            img = renderers[k].render(disp, pressure).astype(np.float32)
            if spec.noise_std > 0:
                img += rng.standard_normal(img.shape, dtype=np.float32) * spec.noise_std
            out[i, k] = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    if return_shear:
        return (out[0], shear[0]) if single else (out, shear)
    return out[0] if single else out


def reference_gel_images(spec: SyntheticGelSpec | None = None) -> NDArray[np.uint8]:
    """The undeformed gel images ``(2, 104, 144, 3)`` of the synthetic sensors."""
    spec = spec or SyntheticGelSpec()
    return np.stack([GelRenderer(seed=spec.texture_seed + k).reference for k in range(2)])


def sample_inhand_se2(
    n: int,
    rng: np.random.Generator,
    y_range: float = 0.005,
    z_range: float = 0.005,
    theta_range: float = float(np.deg2rad(15.0)),
) -> NDArray[np.float64]:
    """Uniform in-hand poses in ``[-y_range, y_range] x [-z_range, z_range] x [-theta_range,
    theta_range]`` (metres, radians), ``(n, 3)``."""
    lim = np.array([y_range, z_range, theta_range])
    return rng.uniform(-lim, lim, size=(n, 3))


def make_synthetic_dataset(
    n: int,
    seed: int = 0,
    spec: SyntheticGelSpec | None = None,
    **ranges: float,
) -> InHandDataset:
    """A seeded synthetic :class:`InHandDataset` of ``n`` samples (see module docstring).

    ``ranges`` (``y_range``, ``z_range``, ``theta_range``) are forwarded to
    :func:`sample_inhand_se2`. The dataset's ``reference`` is the undeformed gel.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    se2 = sample_inhand_se2(n, rng, **ranges)
    images, shear = render_synthetic_gel(se2, rng, spec, return_shear=True)
    return InHandDataset(
        images, se2, np.full(n, "synthetic"), reference_gel_images(spec), shear=shear
    )


def make_synthetic_sequences(
    n_sequences: int,
    length: int,
    seed: int = 0,
    step_std: tuple[float, float, float] = (2e-5, 2e-5, 2e-4),
    slip_prob: float = 0.05,
    slip_std: tuple[float, float, float] = (1.5e-3, 1.5e-3, 0.05),
    spec: SyntheticGelSpec | None = None,
) -> InHandDataset:
    """Synthetic frame sequences: the in-hand pose sticks (tiny random walk) and now and then
    slips (a jump), like a grasp during a rollout.

    Each sequence starts uniformly in ``+-(3 mm, 3 mm, 5 deg)``; ``groups`` number the
    sequences and ``steps`` the frames, so the dataset can calibrate and test a temporal filter.
    """
    if n_sequences < 1 or length < 1:
        raise ValueError(f"need n_sequences, length >= 1, got {n_sequences}, {length}")
    rng = np.random.default_rng(seed)
    lim = np.array([0.003, 0.003, np.deg2rad(5.0)])
    poses = []
    for _ in range(n_sequences):
        x = rng.uniform(-lim, lim)
        seq = [x.copy()]
        for _ in range(length - 1):
            x = x + rng.normal(0.0, step_std)
            if rng.random() < slip_prob:
                x = x + rng.normal(0.0, slip_std)
            x = np.clip(x, -2 * lim, 2 * lim)
            seq.append(x.copy())
        poses.append(np.stack(seq))
    se2 = np.concatenate(poses)
    images, shear = render_synthetic_gel(se2, rng, spec, return_shear=True)
    n = len(se2)
    return InHandDataset(
        images,
        se2,
        np.full(n, "synthetic"),
        reference_gel_images(spec),
        groups=np.repeat(np.arange(n_sequences), length),
        shear=shear,
        steps=np.tile(np.arange(length), n_sequences),
        kinds=np.full(n, "synthetic"),
        valid=np.ones(n, bool),
    )

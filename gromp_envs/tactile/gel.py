"""Gel geometry and the elastic stick-slip shear-displacement model.

The gel of each finger is sampled on a ``13 x 18`` grid of cells (rows along the pad's ``v``
axis, columns along ``u``; see :mod:`gromp_envs.tactile` for the frame convention) with a
pitch of 1.75 mm. All lengths here are millimetres, forces newtons and pressures kilopascals.

The gel is a tangential spring layer of stiffness ``k`` per unit area (``G / h``) between the
rigid pad and the part it holds. Its displacement follows the *current* tangential load, the
way a real gel's does:

1. The cells in contact (normal pressure ``p > 0``) are stuck to the rigid part, so together
   they move rigidly: a small in-plane translation and rotation about the pad normal.
2. Each cell pulls back with the elastic traction ``k d``, up to its friction traction
   ``mu p``; a cell that would need more slides and carries exactly ``mu p`` (its limit is
   ``min(mu p / k, d_max)``). The rigid motion is the one whose tractions add up to the load and
   torque the part exerts on the pad, which MuJoCo's contact solution gives
   (:func:`gel_displacement`): the displacement is ``F / (k A)`` while the part sticks, it
   saturates at ``mu p / k`` while the part slides, and it springs back to zero when the load
   is removed.
3. The observed displacement is that cell field smoothed by a small Gaussian
   (:func:`spread_field`), standing for the elastic coupling of neighbouring gel material.

Everything in this module is a pure numpy/OpenCV function of its arguments; it is the plain
reference of the compiled update in :mod:`gromp_envs.tactile.kernels`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

# The grid and image sizes are defined once, in gromp_envs.layout.
from gromp_envs.layout import (  # noqa: F401 (re-exported)
    CELL_PITCH_MM,
    GRID_COLS,
    GRID_ROWS,
    IMAGE_HEIGHT,
    IMAGE_WIDTH,
    PX_PER_CELL,
)
from gromp_envs.tactile.compile import njit as _jit

#: Millimetres per image pixel.
MM_PER_PX = CELL_PITCH_MM / PX_PER_CELL
#: Active gel area (u extent, v extent) in millimetres.
ACTIVE_AREA_MM = (GRID_COLS * CELL_PITCH_MM, GRID_ROWS * CELL_PITCH_MM)
#: Area of one cell in mm^2.
CELL_AREA_MM2 = CELL_PITCH_MM**2


@dataclass(frozen=True)
class GelParams:
    """Physical parameters of the simulated gel (GelSlim-4.0-like defaults).

    Attributes:
        shear_stiffness_kpa_per_mm: Tangential stiffness of the gel per unit area, ``G / h``
            (shear modulus over gel thickness). The default 50 kPa/mm is a soft silicone of
            ``G ~ 125 kPa`` and thickness 2.5 mm.
        friction: Coulomb friction coefficient of the gel against the object. ``None`` uses
            the sliding friction MuJoCo reports for each pad contact (force-weighted mean).
        max_displacement_mm: Hard cap on tangential displacement (the gel cannot shear much
            further than its thickness).
        pressure_sigma_mm: Standard deviation of the Gaussian kernel with which contact
            patches are spread onto the grid (gel blurring of the pressure; also the patch
            size of a point contact).
        spread_sigma_mm: Standard deviation of the Gaussian smoothing of the displacement
            field (elastic coupling between cells). ``0`` disables it.
        min_pressure_kpa: Pressure below which a cell counts as unloaded.
    """

    shear_stiffness_kpa_per_mm: float = 50.0
    friction: float | None = None
    max_displacement_mm: float = 1.5
    pressure_sigma_mm: float = 1.0
    spread_sigma_mm: float = 0.9
    min_pressure_kpa: float = 1e-3

    def __post_init__(self) -> None:
        positive = {
            "shear_stiffness_kpa_per_mm": self.shear_stiffness_kpa_per_mm,
            "max_displacement_mm": self.max_displacement_mm,
            "pressure_sigma_mm": self.pressure_sigma_mm,
        }
        for name, value in positive.items():
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"GelParams.{name} must be a positive finite number, got {value}")
        if not np.isfinite(self.spread_sigma_mm) or self.spread_sigma_mm < 0:
            raise ValueError(f"GelParams.spread_sigma_mm must be >= 0, got {self.spread_sigma_mm}")
        if not np.isfinite(self.min_pressure_kpa) or self.min_pressure_kpa < 0:
            raise ValueError(
                f"GelParams.min_pressure_kpa must be >= 0, got {self.min_pressure_kpa}"
            )
        if self.friction is not None and (not np.isfinite(self.friction) or self.friction < 0):
            raise ValueError(f"GelParams.friction must be None or >= 0, got {self.friction}")


def cell_centers_mm(
    rows: int = GRID_ROWS, cols: int = GRID_COLS, pitch: float = CELL_PITCH_MM
) -> NDArray[np.float64]:
    """Cell centres in the pad site frame.

    Args:
        rows: Cells along v.
        cols: Cells along u.
        pitch: Cell pitch in mm.

    Returns:
        ``(rows, cols, 2)`` array of ``(u, v)`` in mm, centred on the site origin; row ``i``
        sits at ``v = (i - (rows - 1) / 2) * pitch`` and column ``j`` at
        ``u = (j - (cols - 1) / 2) * pitch``.
    """
    if rows < 1 or cols < 1 or not pitch > 0:
        raise ValueError(f"need rows, cols >= 1 and pitch > 0, got {rows}, {cols}, {pitch}")
    u = (np.arange(cols) - (cols - 1) / 2.0) * pitch
    v = (np.arange(rows) - (rows - 1) / 2.0) * pitch
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu, vv], axis=-1)


#: Newton iterations and relative tolerance of :func:`gel_displacement`.
GEL_SOLVE_ITERATIONS = 40
GEL_SOLVE_TOL = 1e-9


def gel_displacement(
    limit_mm: ArrayLike,
    load_n: ArrayLike,
    torque_nmm: float,
    shear_stiffness_kpa_per_mm: float,
    centers_mm: ArrayLike | None = None,
    cell_area_mm2: float = CELL_AREA_MM2,
) -> NDArray[np.float64]:
    """Tangential displacement of the gel cells under a rigid part's in-plane load (mm).

    The part is rigid and the gel surface in contact with it is stuck to it, so the contact
    cells move together: ``d(x) = t + phi * n x (x - c)`` (a small in-plane translation ``t`` and
    rotation ``phi`` about the pad normal ``n``, ``c`` the centroid of the contact cells). Each
    cell pulls back with the elastic traction ``k d`` up to its friction traction ``mu p = k
    limit``; where ``|d|`` would exceed ``limit`` the cell slides and carries exactly
    ``mu p`` along ``d`` (Cattaneo-Mindlin partial slip on the cell grid). ``(t, phi)`` is the
    rigid motion whose tractions sum to the given load and torque: the minimum of the convex
    elastic-plastic energy ``sum_i A psi_i(d_i) - F . t - M phi``, found by Newton's method with a
    backtracking line search. A load beyond the cells' total friction (gross slip) leaves
    every cell at its limit along the sliding direction.

    The result is a pure function of the current load: it follows the load while the part
    sticks, saturates at the friction limit while it slides, and is zero without load.

    Args:
        limit_mm: ``(rows, cols)`` displacement limit per cell, ``min(mu p / k, d_max)``;
            cells with limit 0 are not in contact and stay undeformed.
        load_n: ``(2,)`` tangential force ``(f_u, f_v)`` (N) the part exerts on these cells.
        torque_nmm: Torque (N mm) the part exerts about the pad normal through the gel origin
            ``(u, v) = (0, 0)``.
        shear_stiffness_kpa_per_mm: Gel shear stiffness per area ``k`` (kPa/mm), > 0.
        centers_mm: ``(rows, cols, 2)`` cell centres (default :func:`cell_centers_mm`).
        cell_area_mm2: Area of one cell (mm^2).

    Returns:
        ``(rows, cols, 2)`` displacement ``(u, v)`` per cell, ``|d| <= limit``.
    """
    lim = np.asarray(limit_mm, dtype=np.float64)
    if lim.ndim != 2 or np.any(lim < 0) or not np.all(np.isfinite(lim)):
        raise ValueError(
            f"limit_mm must be a finite non-negative (rows, cols) array, got {lim.shape}"
        )
    x_all = cell_centers_mm(*lim.shape) if centers_mm is None else np.asarray(centers_mm, float)
    if x_all.shape != (*lim.shape, 2):
        raise ValueError(f"centers_mm must have shape {(*lim.shape, 2)}, got {x_all.shape}")
    F = np.asarray(load_n, dtype=np.float64)
    if F.shape != (2,):
        raise ValueError(f"load_n must have shape (2,), got {F.shape}")
    k = float(shear_stiffness_kpa_per_mm)
    if not k > 0:
        raise ValueError(f"shear stiffness must be > 0, got {k}")
    out = np.zeros((*lim.shape, 2))
    mask = lim > 0
    if not mask.any():
        return out
    x = x_all[mask]
    cap = k * lim[mask]  # friction traction of each cell (kPa)
    a = cell_area_mm2 * 1e-3  # N per kPa of one cell
    c = x.mean(axis=0)
    r = x - c
    jr = np.stack([-r[:, 1], r[:, 0]], axis=1)  # n x r
    M = float(torque_nmm) - (c[0] * F[1] - c[1] * F[0])  # torque about c
    n, inertia = len(x), float((r * r).sum())
    scale_r = np.sqrt(inertia / n) if inertia > 0 else 1.0

    def tractions(t, phi):
        d = t + phi * jr
        mag = np.hypot(d[:, 0], d[:, 1])
        slip = k * mag > cap
        tau = np.where(slip[:, None], cap[:, None] * d / np.maximum(mag, 1e-300)[:, None], k * d)
        energy = np.where(slip, cap * mag - cap * cap / (2 * k), 0.5 * k * mag * mag)
        return d, mag, slip, tau, a * energy.sum() - F @ t - M * phi

    t = F / (k * a * n)  # the elastic solution: exact while no cell slides
    phi = M / (k * a * inertia) if inertia > 0 else 0.0
    bound = 1e3 * (float(lim.max()) + 1.0)  # gross slip: only the directions matter
    d, mag, slip, tau, energy = tractions(t, phi)
    for _ in range(GEL_SOLVE_ITERATIONS):
        g = np.array(
            [
                a * tau[:, 0].sum() - F[0],
                a * tau[:, 1].sum() - F[1],
                a * (r[:, 0] * tau[:, 1] - r[:, 1] * tau[:, 0]).sum() - M,
            ]
        )
        if abs(g[0]) + abs(g[1]) + abs(g[2]) / scale_r <= GEL_SOLVE_TOL * (
            1.0 + abs(F[0]) + abs(F[1]) + abs(M) / scale_r
        ):
            break
        H = np.zeros((3, 3))
        for i in range(n):
            if slip[i]:
                dh = d[i] / max(mag[i], 1e-300)
                K = cap[i] / max(mag[i], 1e-300) * (np.eye(2) - np.outer(dh, dh))
            else:
                K = k * np.eye(2)
            B = np.array([[1.0, 0.0, -r[i, 1]], [0.0, 1.0, r[i, 0]]])
            H += a * B.T @ K @ B
        H += 1e-9 * k * a * n * np.diag([1.0, 1.0, scale_r * scale_r])
        step = -np.linalg.solve(H, g)
        alpha = 1.0
        while True:  # backtracking (Armijo) on the energy
            t_new = np.clip(t + alpha * step[:2], -bound, bound)
            phi_new = float(np.clip(phi + alpha * step[2], -bound / scale_r, bound / scale_r))
            trial = tractions(t_new, phi_new)
            if trial[4] <= energy + 1e-4 * alpha * float(g @ step) or alpha < 1e-6:
                break
            alpha *= 0.5
        if trial[4] >= energy and alpha < 1e-6:
            break
        t, phi = t_new, phi_new
        d, mag, slip, tau, energy = trial
    out[mask] = tau / k
    return out


def spread_field(field: ArrayLike, sigma_cells: float) -> NDArray[np.float32]:
    """Gaussian smoothing of a ``(rows, cols, C)`` or ``(rows, cols)`` field (elastic spread).

    Borders are replicated (the gel continues past the active area). ``sigma_cells = 0``
    returns the field unchanged (as float32). A zero field stays exactly zero.
    """
    f = np.asarray(field, dtype=np.float32)
    if f.ndim not in (2, 3):
        raise ValueError(f"field must be (rows, cols[, C]), got shape {f.shape}")
    if sigma_cells < 0:
        raise ValueError(f"sigma_cells must be >= 0, got {sigma_cells}")
    if sigma_cells == 0:
        return f.copy()
    k = 2 * int(np.ceil(2.5 * sigma_cells)) + 1
    out = cv2.GaussianBlur(f, (k, k), sigma_cells, borderType=cv2.BORDER_REPLICATE)
    return out.reshape(f.shape)


# ------------------------------------------------------------------ compiled kernels
@_jit
def _region_energy(t0, t1, phi, idx, r, cap, k, a, F0, F1, M, tau):
    """Elastic-plastic energy of the rigid cell motion ``(t, phi)`` (see :func:`gel_solve`);
    the cell tractions are written into ``tau``."""
    e = 0.0
    for q in range(idx.shape[0]):
        d0 = t0 - phi * r[q, 1]
        d1 = t1 + phi * r[q, 0]
        mag = math.sqrt(d0 * d0 + d1 * d1)
        c = cap[q]
        if k * mag > c:
            s = c / max(mag, 1e-300)
            tau[q, 0], tau[q, 1] = s * d0, s * d1
            e += c * mag - c * c / (2.0 * k)
        else:
            tau[q, 0], tau[q, 1] = k * d0, k * d1
            e += 0.5 * k * mag * mag
    return a * e - F0 * t0 - F1 * t1 - M * phi


@_jit
def gel_solve(limit, centers, region_of_cell, region, load, k, cell_area, iters, tol, out):
    """Displacement of the contact cells of one region under its load (:func:`~gromp_envs.
    tactile.gel.gel_displacement`, compiled).

    ``limit`` ``(rows, cols)`` is the slip limit of the pad's cells, ``region_of_cell`` says
    which region each cell belongs to; the cells of ``region`` with a positive limit move as one
    rigid patch under ``load = (f_u, f_v, torque about the gel origin)`` (N, N mm) and their
    displacement is written into ``out`` ``(rows, cols, 2)`` (other cells are left alone).
    """
    rows, cols = limit.shape
    n = 0
    for i in range(rows):
        for j in range(cols):
            if region_of_cell[i, j] == region and limit[i, j] > 0:
                n += 1
    if n == 0:
        return
    idx = np.empty((n, 2), np.int64)
    r = np.empty((n, 2))
    cap = np.empty(n)
    cu = cv = 0.0
    q = 0
    lim_max = 0.0
    for i in range(rows):
        for j in range(cols):
            if region_of_cell[i, j] == region and limit[i, j] > 0:
                idx[q, 0], idx[q, 1] = i, j
                cu += centers[i, j, 0]
                cv += centers[i, j, 1]
                cap[q] = k * limit[i, j]
                lim_max = max(lim_max, limit[i, j])
                q += 1
    cu /= n
    cv /= n
    inertia = 0.0
    for q in range(n):
        r[q, 0] = centers[idx[q, 0], idx[q, 1], 0] - cu
        r[q, 1] = centers[idx[q, 0], idx[q, 1], 1] - cv
        inertia += r[q, 0] * r[q, 0] + r[q, 1] * r[q, 1]
    a = cell_area * 1e-3
    F0, F1 = load[0], load[1]
    M = load[2] - (cu * F1 - cv * F0)
    scale_r = math.sqrt(inertia / n) if inertia > 0 else 1.0
    t0, t1 = F0 / (k * a * n), F1 / (k * a * n)
    phi = M / (k * a * inertia) if inertia > 0 else 0.0
    bound = 1e3 * (lim_max + 1.0)
    tau = np.empty((n, 2))
    trial = np.empty((n, 2))
    energy = _region_energy(t0, t1, phi, idx, r, cap, k, a, F0, F1, M, tau)
    H = np.empty((3, 3))
    for _ in range(iters):
        g0, g1, g2 = -F0, -F1, -M
        for q in range(n):
            g0 += a * tau[q, 0]
            g1 += a * tau[q, 1]
            g2 += a * (r[q, 0] * tau[q, 1] - r[q, 1] * tau[q, 0])
        if abs(g0) + abs(g1) + abs(g2) / scale_r <= tol * (
            1.0 + abs(F0) + abs(F1) + abs(M) / scale_r
        ):
            break
        H[:] = 0.0
        for q in range(n):
            d0 = t0 - phi * r[q, 1]
            d1 = t1 + phi * r[q, 0]
            mag = math.sqrt(d0 * d0 + d1 * d1)
            if k * mag > cap[q]:
                s = cap[q] / max(mag, 1e-300)
                h0, h1 = d0 / max(mag, 1e-300), d1 / max(mag, 1e-300)
                k00, k01, k11 = s * (1.0 - h0 * h0), -s * h0 * h1, s * (1.0 - h1 * h1)
            else:
                k00, k01, k11 = k, 0.0, k
            # B = [[1, 0, -r_v], [0, 1, r_u]]; H += a B^T K B
            ru, rv = r[q, 0], r[q, 1]
            b2_0 = -rv * k00 + ru * k01  # (K B)[0, 2]
            b2_1 = -rv * k01 + ru * k11  # (K B)[1, 2]
            H[0, 0] += a * k00
            H[0, 1] += a * k01
            H[1, 1] += a * k11
            H[0, 2] += a * b2_0
            H[1, 2] += a * b2_1
            H[2, 2] += a * (-rv * b2_0 + ru * b2_1)
        reg = 1e-9 * k * a * n
        H[0, 0] += reg
        H[1, 1] += reg
        H[2, 2] += reg * scale_r * scale_r
        H[1, 0], H[2, 0], H[2, 1] = H[0, 1], H[0, 2], H[1, 2]
        # solve H step = -g (3 x 3, Cramer)
        det = (
            H[0, 0] * (H[1, 1] * H[2, 2] - H[1, 2] * H[2, 1])
            - H[0, 1] * (H[1, 0] * H[2, 2] - H[1, 2] * H[2, 0])
            + H[0, 2] * (H[1, 0] * H[2, 1] - H[1, 1] * H[2, 0])
        )
        if not abs(det) > 0:
            break
        b0, b1, b2 = -g0, -g1, -g2
        s0 = (
            b0 * (H[1, 1] * H[2, 2] - H[1, 2] * H[2, 1])
            - H[0, 1] * (b1 * H[2, 2] - H[1, 2] * b2)
            + H[0, 2] * (b1 * H[2, 1] - H[1, 1] * b2)
        ) / det
        s1 = (
            H[0, 0] * (b1 * H[2, 2] - H[1, 2] * b2)
            - b0 * (H[1, 0] * H[2, 2] - H[1, 2] * H[2, 0])
            + H[0, 2] * (H[1, 0] * b2 - b1 * H[2, 0])
        ) / det
        s2 = (
            H[0, 0] * (H[1, 1] * b2 - b1 * H[2, 1])
            - H[0, 1] * (H[1, 0] * b2 - b1 * H[2, 0])
            + b0 * (H[1, 0] * H[2, 1] - H[1, 1] * H[2, 0])
        ) / det
        slope = g0 * s0 + g1 * s1 + g2 * s2
        alpha = 1.0
        while True:  # backtracking (Armijo) on the energy
            n0 = min(max(t0 + alpha * s0, -bound), bound)
            n1 = min(max(t1 + alpha * s1, -bound), bound)
            n2 = min(max(phi + alpha * s2, -bound / scale_r), bound / scale_r)
            e_new = _region_energy(n0, n1, n2, idx, r, cap, k, a, F0, F1, M, trial)
            if e_new <= energy + 1e-4 * alpha * slope or alpha < 1e-6:
                break
            alpha *= 0.5
        if e_new >= energy and alpha < 1e-6:
            break
        t0, t1, phi, energy = n0, n1, n2, e_new
        tau[:] = trial
    for q in range(n):
        out[idx[q, 0], idx[q, 1], 0] = tau[q, 0] / k
        out[idx[q, 0], idx[q, 1], 1] = tau[q, 1] / k


@_jit
def spread_cells(state, spread, field, shear):
    """``field`` ``(2, rows, cols, 2)`` = ``state`` blurred by the separable odd ``spread``
    kernel (borders replicated), and ``shear`` ``(4, rows, cols)`` the same as
    ``[u_L, v_L, u_R, v_R]``."""
    nf, rows, cols = state.shape[0], state.shape[1], state.shape[2]
    rad = spread.shape[0] // 2
    tmp = np.empty((rows, cols, 2))
    for k in range(nf):
        for i in range(rows):
            for j in range(cols):
                ax = ay = 0.0
                for t in range(spread.shape[0]):
                    jj = min(max(j + t - rad, 0), cols - 1)
                    ax += spread[t] * state[k, i, jj, 0]
                    ay += spread[t] * state[k, i, jj, 1]
                tmp[i, j, 0] = ax
                tmp[i, j, 1] = ay
        for i in range(rows):
            for j in range(cols):
                ax = ay = 0.0
                for t in range(spread.shape[0]):
                    ii = min(max(i + t - rad, 0), rows - 1)
                    ax += spread[t] * tmp[ii, j, 0]
                    ay += spread[t] * tmp[ii, j, 1]
                field[k, i, j, 0] = ax
                field[k, i, j, 1] = ay
                shear[2 * k, i, j] = ax
                shear[2 * k + 1, i, j] = ay

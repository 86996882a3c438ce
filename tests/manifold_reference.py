"""Independent references for the task-manifold tests and a synthetic task with a known goal.

SE(3) log / exp from scipy's rotation vectors and the closed-form left Jacobian, the Karcher
mean by its plain fixed-point iteration, the PGA by a full ``numpy.linalg.svd``; none of it uses
``gromp_policies.lie``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from gromp_policies.lie import se3_exp
from gromp_policies.manifold import TaskManifold

GOAL = se3_exp(np.array([0.2, -0.1, 2.0, 0.4, -0.05, 0.08]))


# ----------------------------------------------------------------------------- references


def hard_fit(*args, **kwargs):
    """``TaskManifold.fit`` with the hard projection and no spin axis (the variants' math)."""
    return TaskManifold.fit(*args, **{"projection": "hard", "spin_axis": None, **kwargs})


def hat(xi):
    w, v = xi[:3], xi[3:]
    X = np.zeros((4, 4))
    X[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    X[:3, 3] = v
    return X


def _V(w):
    """Left Jacobian of SO(3), ``V = I + (1 - cos t)/t^2 K + (t - sin t)/t^3 K^2``."""
    t = np.linalg.norm(w)
    K = hat(np.r_[w, 0, 0, 0])[:3, :3]
    if t < 1e-8:
        return np.eye(3) + K / 2 + K @ K / 6
    return np.eye(3) + (1 - np.cos(t)) / t**2 * K + (t - np.sin(t)) / t**3 * K @ K


def ref_log(T):
    """SE(3) log from scipy's rotation vector and a linear solve with ``V``."""
    w = Rotation.from_matrix(T[:3, :3]).as_rotvec()
    return np.r_[w, np.linalg.solve(_V(w), T[:3, 3])]


def ref_exp(xi):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(xi[:3]).as_matrix()
    T[:3, 3] = _V(xi[:3]) @ xi[3:]
    return T


def ref_karcher(Ts, iters=200):
    M = Ts[0].copy()
    for _ in range(iters):
        step = np.mean([ref_log(np.linalg.inv(M) @ T) for T in Ts], axis=0)
        M = M @ ref_exp(step)
        if np.linalg.norm(step) < 1e-13:
            break
    return M


def ref_pga(X):
    """Paper normalisation + full SVD of the (N, 6) twists: (scale6, P, sigma)."""
    s = np.array([np.linalg.norm(X[:, :3], axis=1).max(), np.linalg.norm(X[:, 3:], axis=1).max()])
    s6 = np.repeat(s, 3)
    _, sv, Vt = np.linalg.svd(X / s6, full_matrices=True)
    return s6, Vt.T, sv


def projector(P, i):
    return P[:, :i] @ P[:, :i].T


# ----------------------------------------------------------------------------- synthetic task


def converging_episodes(rng, n_eps=10, T=24):
    """A peg-like task with a known goal: starts scattered around a pre-insertion pose above
    ``GOAL`` (lateral +-12 mm, yaw +-10 deg, tilt +-3 deg, 10-30 mm up), aligned on the way to
    4 mm above the goal, then a straight descent along the goal's z axis. Final poses scatter
    0.1 mm / 0.05 deg around ``GOAL``."""
    eps = []
    for _ in range(n_eps):
        start = np.r_[
            rng.uniform(-0.05, 0.05, 2), rng.uniform(-0.17, 0.17), rng.uniform(-0.012, 0.012, 2)
        ]
        start = np.r_[start, rng.uniform(0.01, 0.03)]
        pre = np.r_[0, 0, 0, 0, 0, 0.004]
        n1 = T // 2
        a = np.linspace(0, 1, n1)[:, None]
        stage1 = (1 - a) * start + a * pre
        b = np.linspace(0, 1, T - n1 + 1)[1:, None]
        stage2 = (1 - b) * pre
        xi = np.vstack([stage1, stage2])
        xi[-1] += rng.normal(size=6) * np.r_[np.full(3, 1e-3), np.full(3, 1e-4)]
        eps.append(GOAL @ se3_exp(xi))
    return eps


def final_push(m, eps, dim):
    """Largest increase (m) of a final pose's distance to the final poses' mean position."""
    F = np.stack([e[-1] for e in eps])
    c = F[:, :3, 3].mean(axis=0)
    P = m.project(F, dim)
    return float(
        (np.linalg.norm(P[:, :3, 3] - c, axis=1) - np.linalg.norm(F[:, :3, 3] - c, axis=1)).max()
    )

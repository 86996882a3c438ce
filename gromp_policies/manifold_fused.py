"""The fused small-batch fast path of :meth:`gromp_policies.manifold.TaskManifold.project`.

The paper's math (log map, projection, exp map) reads top to bottom in
:mod:`gromp_policies.manifold`; this module evaluates the same formulas for short chunks (the
wrapper's case) in a few dozen numpy calls. :class:`~gromp_policies.manifold.TaskManifold`
builds the maps once per fit (:func:`fused_maps`) and calls :func:`fused_project` for batches of
at most :data:`FUSED_MAX_BATCH` poses; larger batches take the generic path. Both paths give the
same poses to rounding (``tests/test_manifold.py`` and ``tests/test_manifold_variants.py``
compare them with the formula).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gromp_policies.lie import (
    NEAR_PI_TOL,
    RIGID_TOL,
    TAYLOR_ANGLE_TOL,
    left_mult_map,
    relative_features_map,
)

_ADD = np.add.reduce

# ---------------------------------------------------------------------------------------------
# Fused small-batch projection
# ---------------------------------------------------------------------------------------------
# ``project`` on a short chunk (the wrapper's case) is bound by numpy's per-call overhead, not by
# arithmetic. The fused kernel below evaluates the same formulas as the generic path (log map,
# projection, exp map, rigidity check) in about 45 numpy calls by writing every intermediate
# quantity as a per-column scalar coefficient times a polynomial of degree <= 2 in linear
# features of the input: one matrix product gives both factors of every needed product of two
# features (monomial), one multiply the monomials, one matrix product every needed combination
# of them. Per-column coefficients (sinc, cot, ...) then scale blocks of rows and the next
# matrix product maps them on (to the projected twist's monomials, then to the output).
# Columns are poses ("structure of arrays", as in lie.py).

#: Largest batch taking the fused path; larger batches stream through the generic kernels.
FUSED_MAX_BATCH = 64
_dot, _vdot, _empty, _where = np.dot, np.vdot, np.empty, np.where
_sin, _tan, _sqrt, _arctan2, _divide, _multiply = (
    np.sin,
    np.tan,
    np.sqrt,
    np.arctan2,
    np.divide,
    np.multiply,
)
_HALF = np.array(0.5)  # 0-d arrays: cheaper than Python floats as ufunc operands
_ONE = np.array(1.0)
_PI_LIMIT = np.pi - NEAR_PI_TOL
#: Inputs whose sum of squared entries reaches this (or is NaN/inf) take the generic path.
_HUGE2 = 1e200
_CROSS = ((1, 2), (2, 0), (0, 1))
_RIGID_TOL2 = RIGID_TOL * RIGID_TOL
#: Added to squared rotation angles so that angles are >= 1e-150 and need no guard against 0.
_ANGLE_FLOOR2 = 1e-300

# Linear features of the log stage (rows of ``Gx @ T.flat + g0``, R' = Rm^T R, p' = Rm^T (p - pm)):
_LU, _LC, _LP, _LR, _LB, _L1 = 0, 3, 4, 7, 16, 20  # u/2 = vee(R'-R'^T)/2, c, p', R, bottom, 1
_N_LIN = 21
# Linear features of the exp stage (rows of the projected twist): omega', v', 1.
_EW, _EV, _E1 = 0, 3, 6


def _monomial_plan(rows: list[dict[tuple[int, int], float]]):
    """Gather indices ``(I, J)`` and the ``(len(rows), n_monomials)`` matrix of ``rows``.

    Each row is a polynomial ``{(i, j): coef}`` in products ``f_i f_j`` of linear features.
    """
    pairs = sorted({(min(k), max(k)) for r in rows for k in r})
    col = {p: c for c, p in enumerate(pairs)}
    L = np.zeros((len(rows), len(pairs)))
    for r, poly in enumerate(rows):
        for (i, j), coef in poly.items():
            L[r, col[(min(i, j), max(i, j))]] += coef
    idx_i = np.array([p[0] for p in pairs])
    idx_j = np.array([p[1] for p in pairs])
    return idx_i, idx_j, L


def _cross_poly(a: int, b: int, k: int, scale: float = 1.0) -> dict[tuple[int, int], float]:
    """Component ``k`` of ``a x b`` for 3-vectors at feature rows ``a..a+2`` and ``b..b+2``."""
    k1, k2 = _CROSS[k]
    return {(a + k1, b + k2): scale, (a + k2, b + k1): -scale}


def _log_rows() -> list[dict[tuple[int, int], float]]:
    one = (_L1, _L1)
    rows: list[dict[tuple[int, int], float]] = []
    r = [_LR, _LR + 3, _LR + 6]  # rows of R (input, not relative)
    for a in range(3):  # R R^T - I, upper triangle
        for b in range(a, 3):
            poly = {(r[a] + k, r[b] + k): 1.0 for k in range(3)}
            if a == b:
                poly[one] = -1.0
            rows.append(poly)
    for k in range(3):  # RIGID_TOL * (r0 x r1 - r2): about 0 for det +1, 2 for det -1
        poly = _cross_poly(r[0], r[1], k, RIGID_TOL)
        poly[(r[2] + k, _L1)] = -RIGID_TOL
        rows.append(poly)
    rows += [{(_LB + k, _L1): 1.0} for k in range(3)]  # bottom row - [0, 0, 0, 1]
    rows.append({(_LB + 3, _L1): 1.0, one: -1.0})
    assert len(rows) == _N_CHECK
    # sin^2 (+ 1e-300: keeps theta > 0, a no-op unless theta < 1e-142)
    rows.append({**{(_LU + k, _LU + k): 1.0 for k in range(3)}, one: _ANGLE_FLOOR2})
    rows.append({(_LC, _L1): 1.0, one: -0.5})  # cos = (tr R' - 1) / 2
    rows.append({(_LU + k, _LP + k): 1.0 for k in range(3)})  # (u/2) . p
    # Blocks scaled by [1, k, beta (u/2).p, a0, k]: 1, u/2, u/2, p, -(u/2) x p / 2.
    rows.append({one: 1.0})
    rows += [{(_LU + k, _L1): 1.0} for k in range(3)] * 2
    rows += [{(_LP + k, _L1): 1.0} for k in range(3)]
    rows += [_cross_poly(_LU, _LP, k, -0.5) for k in range(3)]
    return rows


def _exp_rows() -> list[dict[tuple[int, int], float]]:
    rows: list[dict[tuple[int, int], float]] = []
    rows.append({**{(_EW + k, _EW + k): 1.0 for k in range(3)}, (_E1, _E1): _ANGLE_FLOOR2})
    rows.append({(_EW + k, _EV + k): 1.0 for k in range(3)})  # omega . v
    rows.append({(_E1, _E1): 1.0})  # constant block (coefficient 1)
    # A block: [omega]_x (row-major) and v.
    K = [[None, (2, -1.0), (1, 1.0)], [(2, 1.0), None, (0, -1.0)], [(1, -1.0), (0, 1.0), None]]
    for a in range(3):
        for b in range(3):
            rows.append({} if K[a][b] is None else {(_EW + K[a][b][0], _E1): K[a][b][1]})
    rows += [{(_EV + k, _E1): 1.0} for k in range(3)]
    # B block (coefficient B / 2): 2 (omega omega^T - theta^2 I) and 2 omega x v.
    for a in range(3):
        for b in range(3):
            poly = {(_EW + a, _EW + b): 2.0}
            if a == b:
                for k in range(3):
                    poly[(_EW + k, _EW + k)] = poly.get((_EW + k, _EW + k), 0.0) - 2.0
            rows.append(poly)
    rows += [_cross_poly(_EW, _EV, k, 2.0) for k in range(3)]
    # C block (coefficient C omega . v): omega.
    rows += [{(_EW + k, _E1): 1.0} for k in range(3)]
    return rows


_N_CHECK = 13
_LOG_I, _LOG_J, _LOG_L = _monomial_plan(_log_rows())
_EXP_I, _EXP_J, _EXP_L = _monomial_plan(_exp_rows())
_Z_SIN2, _Z_COS, _Z_UP, _Z_BLOCKS = _N_CHECK, _N_CHECK + 1, _N_CHECK + 2, _N_CHECK + 3
# Coefficient rows scaling the blocks after the constant one (see _log_rows / _exp_rows).
_LOG_EXPAND = np.repeat([0, 1, 2, 0], 3)  # [k, beta (u/2).p, a0, k]
_EXP_EXPAND = np.repeat(np.arange(3), [12, 12, 3])  # [A, B / 2, C omega.v]
_ANGLE_HALF = np.array([[1.0], [0.5]])
_SELECT_TWIST = np.zeros((6, 13))  # blocks [1, k u/2, beta (u.p) u/2, a0 p, -k/2 u x p] -> xi
_SELECT_TWIST[[0, 1, 2], [1, 2, 3]] = 1.0
for _k in range(3):
    _SELECT_TWIST[3 + _k, [4 + _k, 7 + _k, 10 + _k]] = 1.0


def fused_maps(mean: NDArray[np.float64], proj_mats, res_mats):
    """Per-manifold matrices of the fused kernel (see :func:`fused_project`)."""
    G7 = relative_features_map(mean)  # [vee(R' - R'^T), tr R', p'] of R' = M^-1 T
    Gx = np.zeros((_N_LIN, 16))  # the last feature, 1, comes from the offset g0
    g0 = np.zeros(_N_LIN)
    Gx[_LU : _LU + 3] = 0.5 * G7[0:3]
    Gx[_LC] = 0.5 * G7[3]
    Gx[_LP : _LP + 3] = G7[4:7]
    for a in range(3):
        Gx[_LR + 3 * a + np.arange(3), 4 * a + np.arange(3)] = 1.0
    Gx[_LB + np.arange(4), 12 + np.arange(4)] = 1.0
    g0[_L1] = 1.0
    # Both factors of every log-stage monomial in one product: [F_I; F_J] = G_IJ T.flat + g_IJ.
    idx = np.concatenate([_LOG_I, _LOG_J])
    log_map = (Gx[idx], g0[idx][:, None])
    # Twist blocks -> both factors of every exp-stage monomial of [P xi (6), 1] (and, for the
    # residual, the off-manifold coordinates).
    e0 = np.zeros((1, 13))
    e0[0, 0] = 1.0
    idx = np.concatenate([_EXP_I, _EXP_J])
    proj = [np.vstack([P @ _SELECT_TWIST, e0])[idx] for P in proj_mats]
    proj_res = [np.vstack([p, Rm @ _SELECT_TWIST]) for p, Rm in zip(proj, res_mats)]
    # Output blocks [1, A-block (R 9, t 3), B-block (R 9, t 3), C-block (t 3)] -> (M X).flat.
    H = left_mult_map(mean)  # [R9, t, 1] -> flat
    Hb = np.zeros((16, 28))
    Hb[:, 0] = H[:, [0, 4, 8]].sum(axis=1) + H[:, 12]
    Hb[:, 1:10] = H[:, 0:9]
    Hb[:, 10:13] = H[:, 9:12]
    Hb[:, 13:22] = H[:, 0:9]
    Hb[:, 22:25] = H[:, 9:12]
    Hb[:, 25:28] = H[:, 9:12]
    maps = (*log_map, tuple(proj), tuple(proj_res), np.ascontiguousarray(Hb.T))
    for a in (*log_map, *proj, *proj_res, maps[-1]):
        a.flags.writeable = False
    return maps


def fused_project(maps, T: NDArray[np.float64], dim: int, residual: bool, check: bool):
    """``M exp(P log(M^-1 T))`` (and residuals) for ``(n, 4, 4)`` ``T``, ``1 <= n`` small.

    Same formulas as ``se3_exp_soa(proj @ relative_log_soa(...))``. With ``check`` the input
    is validated like :func:`check_rigid` (conservatively). Returns None, computing nothing
    further, when the input fails that check or a relative rotation is within
    :data:`NEAR_PI_TOL` of ``pi``: the caller then takes the generic path (which raises on
    invalid input).
    """
    G, g, proj, proj_res, HbT = maps
    n = T.shape[0]
    X = T.reshape(n, 16)
    # NaN/inf (or entries beyond ~1e100) go to the generic path before any arithmetic that could
    # warn; np.dot, unlike the ufuncs, does not report floating-point errors.
    if check and not _vdot(X, X) < _HUGE2:
        return None
    F = _dot(G, X.T)
    F += g
    m = len(_LOG_I)
    Z = _dot(_LOG_L, F[:m] * F[m:])
    # Sum of squares <= tol^2 implies max |entry| <= tol; NaN fails the comparison.
    if check and not _vdot(Z[:_N_CHECK], Z[:_N_CHECK]) <= _RIGID_TOL2:
        return None  # not rigid / not finite: let check_rigid raise
    theta = _arctan2(_sqrt(Z[_Z_SIN2]), Z[_Z_COS])
    th_list = theta.tolist()
    if max(th_list) > _PI_LIMIT:
        return None
    # Log map: omega = k u/2, v = a0 p + beta ((u/2).p) u/2 - k/2 (u/2) x p with
    # k = theta / sin theta, a0 = (theta/2) cot(theta/2) = 1 - D theta^2 and
    # beta = D k^2 = (1 - a0) / sin^2 (D: Taylor series at small angles).
    cf = _empty((3, n))
    sn = _sin(theta)
    k = _divide(theta, sn, out=cf[0])
    hg = _HALF * theta
    a0 = _divide(hg, _tan(hg), out=cf[2])
    bu = _ONE - a0
    bu *= Z[_Z_UP]
    sn *= sn
    _divide(bu, sn, out=cf[1])
    if min(th_list) < TAYLOR_ANGLE_TOL:
        th2 = theta * theta
        D = 1.0 / 12.0 + th2 / 720.0 + th2 * th2 / 30240.0
        cf[1] = _where(theta < TAYLOR_ANGLE_TOL, D * k * k * Z[_Z_UP], cf[1])
    Z[_Z_BLOCKS + 1 :] *= cf.take(_LOG_EXPAND, 0)  # the first block is the constant 1
    W = _dot((proj_res if residual else proj)[dim], Z[_Z_BLOCKS:])
    # Exp map: R = I + A [w] + B (w w^T - t^2 I), t = A v + B w x v + C (w.v) w.
    m = len(_EXP_I)
    Z = _dot(_EXP_L, W[:m] * W[m : 2 * m])
    th2 = Z[0]
    theta = _sqrt(th2)
    cf = _empty((3, n))
    # [A, q] = [sin t, sin(t/2)] / t with q = sinc(t/2) / 2, so B = 2 q^2 (2 in the B rows).
    _divide(_sin(_ANGLE_HALF * theta), theta, out=cf[0:2])
    A = cf[0]
    cf[1] *= cf[1]
    C = _ONE - A
    C /= th2
    if min(theta.tolist()) < TAYLOR_ANGLE_TOL:
        C = _where(theta < TAYLOR_ANGLE_TOL, 1.0 / 6.0 - th2 / 120.0 + th2 * th2 / 5040.0, C)
    _multiply(C, Z[1], out=cf[2])
    Z[3:] *= cf.take(_EXP_EXPAND, 0)  # Z[2] is the constant block
    out = _dot(Z[2:].T, HbT)
    res = _sqrt(_ADD(W[2 * m :] ** 2, axis=0)) if residual else None
    return out, res

"""The in-hand pose as :class:`~gromp_policies.wrapper.GrOMPWrapper` uses it, with its gate.

An in-hand estimator is a callable ``(obs, info) -> T_to`` (:data:`InHandEstimator`). One that
reports how uncertain it is (``last_std`` of ``(y, z, theta)``) can be gated: a direction whose
standard deviation is above the wrapper's ``std_gate`` (:data:`DEFAULT_STD_GATE` unless the
wrapper is told otherwise) is left uncorrected. :func:`estimator_gate` tells which directions
are gated and :func:`gated_correction` drops them from the correction of a tool pose. An
estimator that records the range it was trained on (``target_range``) can also be gated where
its estimate nears that range's edge (:func:`range_gate_directions`, the wrapper's
``range_gate``), since beyond it the estimate saturates.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_policies.lie import se3_inv, so3_exp, so3_log

#: Signature of an in-hand pose estimator: ``(obs, info) -> T_to`` (4, 4).
InHandEstimator = Callable[[Any, dict[str, Any]], ArrayLike]

#: Default ``std_gate`` of :class:`~gromp_policies.wrapper.GrOMPWrapper`: in-hand standard
#: deviations (m, m, rad of the in-hand ``(y, z, theta)``) above which the projection does not
#: correct along that direction.
DEFAULT_STD_GATE: tuple[float, float, float] = (1e-3, 1e-3, float(np.deg2rad(2.0)))


def estimator_gate(
    inhand: Any, std_gate: tuple[float, float, float] | None
) -> NDArray[np.bool_] | None:
    """The in-hand directions (y, z, theta) whose last reported standard deviation exceeds
    ``std_gate``, or None (none does, no gate, or ``inhand="oracle"`` / an estimator without
    ``last_std``). Call it after the estimator was evaluated on the current observation."""
    std = None if inhand == "oracle" else getattr(inhand, "last_std", None)
    if std_gate is None or std is None:
        return None
    std = np.asarray(std, dtype=np.float64).reshape(-1)[:3]
    if std.shape != (3,) or not np.isfinite(std).all():
        return None
    gate = std > np.asarray(std_gate)
    return gate if gate.any() else None


def range_gate_directions(inhand: Any, range_gate: float | None) -> NDArray[np.bool_] | None:
    """The in-hand directions (y, z, theta) whose last estimate lies in the outer part of the
    estimator's training range, or None (none does, no gate, the oracle, or an estimator that
    records no ``target_range`` or ``last_estimate``).

    A network trained on in-hand poses within ``[low, high]`` cannot report one beyond it: for
    a part that has slid further the estimate stops short of the edge (a saturated regression),
    while its reported standard deviation stays that of a good reading. An estimate further than
    ``range_gate`` times the half-width from the range's centre is therefore ambiguous (a part
    near the edge, or one far past it) and that direction is treated as unresolved. Call it
    after the estimator was evaluated on the current observation.
    """
    if range_gate is None or inhand == "oracle":
        return None
    rng = getattr(inhand, "target_range", None)
    est = getattr(inhand, "last_estimate", None)
    if rng is None or est is None:
        return None
    lo, hi = (np.asarray(r, dtype=np.float64).reshape(-1)[:3] for r in rng)
    est = np.asarray(est, dtype=np.float64).reshape(-1)[:3]
    if est.shape != (3,) or not np.isfinite(est).all():
        return None
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    dev = est - centre
    dev[2] = (dev[2] + np.pi) % (2 * np.pi) - np.pi
    gate = np.abs(dev) > range_gate * half
    return gate if gate.any() else None


def combine_gates(*gates: NDArray[np.bool_] | None) -> NDArray[np.bool_] | None:
    """The union of direction gates (None where no gate is set)."""
    out = None
    for g in gates:
        if g is not None:
            out = g.copy() if out is None else out | g
    return out


def gated_correction(
    T_st: NDArray[np.float64], T_star: NDArray[np.float64], gate: NDArray[np.bool_] | None
) -> NDArray[np.float64]:
    """``T_star`` (..., 4, 4) without the correction along the gated in-hand directions.

    The correction ``C = T_st^-1 T_star`` (tool frame) loses its y / z translation and its
    rotation about tool x where ``gate`` (y, z, theta) is set.
    """
    if gate is None:
        return T_star
    C = se3_inv(T_st) @ T_star
    if gate[0]:
        C[..., 1, 3] = 0.0
    if gate[1]:
        C[..., 2, 3] = 0.0
    if gate[2]:
        w = so3_log(C[..., :3, :3])
        w[..., 0] = 0.0
        C[..., :3, :3] = so3_exp(w)
    return T_st @ C

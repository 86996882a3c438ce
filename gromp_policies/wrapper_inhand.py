"""The in-hand pose as :class:`~gromp_policies.wrapper.GrOMPWrapper` uses it, with its gate.

An in-hand estimator is a callable ``(obs, info) -> T_to`` (:data:`InHandEstimator`). One that
reports how uncertain it is (``last_std`` of ``(y, z, theta)``) can be gated: a direction whose
standard deviation is above the wrapper's ``std_gate`` (:data:`DEFAULT_STD_GATE` unless the
wrapper is told otherwise) is left uncorrected. :func:`estimator_gate` tells which directions
are gated and :func:`gated_correction` drops them from the correction of a tool pose.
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
    ``last_std``). Call it after the estimator was evaluated on the current observation.

    ``last_std`` is ``(3,)`` (or longer: its first three entries are read) or a scalar for all
    three; a NaN or infinite entry is an estimate of unknown quality and is gated.

    Raises:
        ValueError: a ``last_std`` of another size, or negative.
    """
    std = None if inhand == "oracle" else getattr(inhand, "last_std", None)
    if std_gate is None or std is None:
        return None
    std = np.asarray(std, dtype=np.float64).reshape(-1)
    if std.size == 1:
        std = np.repeat(std, 3)
    if std.size < 3:
        raise ValueError(
            f"the in-hand estimator's last_std must be (3,) (y, z, theta) or a scalar, got "
            f"{std.size} value(s)"
        )
    std = std[:3]
    if (std < 0).any():
        raise ValueError(f"the in-hand estimator's last_std is negative: {std.tolist()}")
    gate = ~np.isfinite(std) | (std > np.asarray(std_gate))
    return gate if gate.any() else None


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

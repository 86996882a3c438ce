"""Validation of the env's constructor keywords: each returns the checked value or raises.

The :class:`~gromp_envs.core.base.GrompEnv` keywords accept numbers, flags and reset spreads
from ``gym.make``; these functions refuse the values that would be silently misread (a bool
for a force, the string ``"no"`` for a flag, a reversed interval) with a message that names the
keyword.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

__all__ = ["flag", "pixel_count", "positive_number", "real_number", "spread_value"]


def real_number(name: str, value: Any) -> float:
    """``value`` as a float, checked to be a real number (not a bool or a string)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    return float(value)


def positive_number(name: str, value: Any) -> float:
    """``value`` as a float, checked to be a real number (not a bool), finite and > 0."""
    value = real_number(name, value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return value


def flag(name: str, value: Any) -> bool:
    """``value`` checked to be a bool (Python or NumPy): ``"no"`` or ``0`` are refused."""
    if not isinstance(value, bool | np.bool_):
        raise TypeError(f"{name} must be a bool, got {type(value).__name__} {value!r}")
    return bool(value)


def pixel_count(name: str, value: Any) -> int:
    """``value`` checked to be a positive integer (not a bool)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an int, got {type(value).__name__} {value!r}")
    if value <= 0:
        raise ValueError(f"{name} must be a positive number of pixels, got {value}")
    return int(value)


def spread_value(name: str, value: Any, default: Any) -> float | tuple[float, ...]:
    """``value`` checked against the form of the class default ``default`` of spread ``name``."""
    if isinstance(default, tuple):
        try:
            vals = tuple(float(v) for v in value)
        except TypeError:
            raise ValueError(f"{name} must be a sequence of {len(default)} numbers") from None
        if len(vals) != len(default) or not all(math.isfinite(v) for v in vals):
            raise ValueError(f"{name} must be {len(default)} finite numbers, got {value!r}")
        if len(default) == 2:
            if vals[0] > vals[1]:
                raise ValueError(f"{name} must be an interval (low <= high), got {value!r}")
        elif min(vals) < 0:
            raise ValueError(f"{name} must be non-negative half-widths, got {value!r}")
        return vals
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite half-width >= 0, got {value!r}")
    return float(value)

"""Numbers from users, checked: float64 arrays that are finite before and after conversion.

:func:`finite_float64` converts user input to float64 and refuses NaN/inf *and* values that only
become infinite in the conversion (e.g. ``1e400`` as an int, a float128), naming the argument.
It is on the env's step path, so a float32/float64 array passes without a copy.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["finite_float64"]

# ---------------------------------------------------------------------- checked numbers


def finite_float64(x: ArrayLike, name: str) -> NDArray[np.float64]:
    """``x`` as a float64 array, refusing non-numbers and anything not finite in float64.

    Values that overflow in the conversion itself (Python ints beyond ``1.8e308``, float128
    values, ``1e400`` written as a Python int) are refused too, so no later norm or product
    sees an ``inf`` that was not in the input's intent. Booleans, strings, complex numbers and
    other objects are not numbers here (NumPy would silently turn ``True`` into 1, ``"0.1"``
    into 0.1 and drop an imaginary part). A float32/float64 array is converted without a copy
    when possible (this is on the env's step path).

    Raises:
        ValueError: naming ``name``, if ``x`` is not real numbers or holds NaN/inf after the
            conversion.
    """
    if isinstance(x, np.ndarray) and x.dtype in _FAST_FLOATS:
        a = x.astype(np.float64, copy=False)
    else:
        try:
            raw = np.asarray(x)
        except (TypeError, ValueError) as err:  # ragged nesting
            raise ValueError(f"{name} must be an array of real numbers ({err})") from None
        kind = raw.dtype.kind
        if kind == "O":
            flat = raw.reshape(-1)
            bad = [v for v in flat if isinstance(v, bool | np.bool_) or not isinstance(v, _REALS)]
            if bad:
                raise ValueError(f"{name} must be real numbers, got {type(bad[0]).__name__}")
            try:
                a = np.array(flat.tolist(), dtype=np.float64).reshape(raw.shape)
            except OverflowError as err:
                msg = f"{name} contains a value that overflows float64 ({err})"
                raise ValueError(msg) from None
        elif kind in "iuf":
            with np.errstate(over="ignore", invalid="ignore"):
                a = raw.astype(np.float64)
        else:
            raise ValueError(f"{name} must be real numbers, got dtype {raw.dtype}")
    if not np.isfinite(a).all():
        bad_idx = np.flatnonzero(~np.isfinite(a.reshape(-1)))
        more = f" and {bad_idx.size - 1} more" if bad_idx.size > 1 else ""
        raise ValueError(
            f"{name} contains NaN or inf in float64 (flat index {int(bad_idx[0])}{more}): "
            f"{a.reshape(-1).tolist() if a.size <= 16 else '...'}"
        )
    return a


_FAST_FLOATS = (np.dtype(np.float64), np.dtype(np.float32))
_REALS = (int, float, np.integer, np.floating)

"""Many frame sequences through :class:`~gromp_policies.inhand.filter.SlipFilter` at once.

:func:`run_filters` advances one filter per sequence in lock step through the step that
:meth:`SlipFilter.step` runs on one row (:func:`~gromp_policies.inhand.filter.step_rows`), so
each sequence's track is bit for bit what :func:`run_filter` gives it alone (tested on random
data with every branch of the filter, against a scalar reference). It exists for the grid search
of :func:`~gromp_policies.inhand.calibration.calibrate_filter`, which filters the validation
sequences a few hundred times: a Python step per frame made that 25-35 s of every estimator's
training, a step per time index over all sequences makes it a few seconds.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_policies.inhand.filter import FilterParams, step_rows

__all__ = ["pad_sequences", "run_filters"]


def pad_sequences(
    values: ArrayLike, sequences: Sequence[NDArray[np.int64]]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Rows ``values[idx]`` of each sequence stacked into ``(S, T_max, D)``, each padded with
    its last row, and the ``(S, T_max)`` mask of the real rows."""
    v = np.asarray(values, dtype=np.float64)
    if not sequences:
        raise ValueError("no sequences to pad")
    lengths = [len(idx) for idx in sequences]
    if min(lengths) < 1:
        raise ValueError("every sequence needs at least one frame")
    t_max = max(lengths)
    out = np.empty((len(sequences), t_max, *v.shape[1:]))
    valid = np.zeros((len(sequences), t_max), bool)
    for i, idx in enumerate(sequences):
        out[i, : len(idx)] = v[idx]
        out[i, len(idx) :] = v[idx[-1]]
        valid[i, : len(idx)] = True
    return out, valid


def run_filters(
    params: FilterParams,
    measurements: ArrayLike,
    measurement_std: ArrayLike,
    motion: ArrayLike | None = None,
    lengths: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Filter ``S`` sequences causally, each from its first frame, in lock step.

    Args:
        params: the filter's settings (one set for every sequence).
        measurements: single-frame estimates ``(S, T, D)`` (pad shorter sequences, e.g. with
            :func:`pad_sequences`: a sequence's track depends only on its own rows, so what
            follows its end changes nothing before it).
        measurement_std: their standard deviations ``(S, T, D)``.
        motion: shear-derived motion ``(S, T, D)``; ``motion[:, 0]`` is ignored, ``None``
            means no motion information.
        lengths: frames of each sequence ``(S,)`` (default: all ``T``); a step advances only
            the sequences still running, so a few long ones cost no more than their frames.

    Returns:
        ``(means, stds)``, each ``(S, T, D)``: row ``[i, t]`` is what :func:`run_filter` gives
        at frame ``t`` of sequence ``i`` filtered alone (NaN past the sequence's length).
    """
    z_all = np.asarray(measurements, dtype=np.float64)
    s_all = np.asarray(measurement_std, dtype=np.float64)
    n = params.dims
    if z_all.ndim != 3 or z_all.shape[2] != n or s_all.shape != z_all.shape:
        raise ValueError(
            f"measurements and stds must both be (S, T, {n}), got {z_all.shape}, {s_all.shape}"
        )
    u_all = None if motion is None else np.asarray(motion, dtype=np.float64)
    if u_all is not None and u_all.shape != z_all.shape:
        raise ValueError(f"motion must be {z_all.shape}, got {u_all.shape}")
    n_seq, n_t = z_all.shape[:2]
    if lengths is not None:
        lens = np.asarray(lengths)
        if lens.shape != (n_seq,) or lens.min(initial=1) < 1 or lens.max(initial=1) > n_t:
            raise ValueError(f"lengths must be {n_seq} values in [1, {n_t}], got {lens.tolist()}")
        # Longest first: the sequences still running at step t are the leading rows.
        order = np.argsort(-lens, kind="stable")
        m_sorted, s_sorted = _run(
            params,
            z_all[order],
            s_all[order],
            None if u_all is None else u_all[order],
            np.sort(lens)[::-1],
        )
        means, stds = np.empty_like(m_sorted), np.empty_like(s_sorted)
        means[order], stds[order] = m_sorted, s_sorted
        past = np.arange(n_t)[None, :] >= lens[:, None]
        means[past], stds[past] = np.nan, np.nan
        return means, stds
    return _run(params, z_all, s_all, u_all, np.full(n_seq, n_t))


def _run(
    p: FilterParams,
    z_all: NDArray[np.float64],
    s_all: NDArray[np.float64],
    u_all: NDArray[np.float64] | None,
    lengths_desc: NDArray[np.int64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`run_filters` on rows sorted by decreasing length ``lengths_desc``."""
    means, stds = np.full_like(z_all, np.nan), np.full_like(z_all, np.nan)
    mean = var = None
    for t in range(z_all.shape[1]):
        k = int(np.count_nonzero(lengths_desc > t))  # the leading k rows are still running
        if mean is not None and var is not None:
            mean, var = mean[:k], var[:k]
        u = None if u_all is None or t == 0 else u_all[:k, t]
        mean, var, _ = step_rows(p, mean, var, z_all[:k, t], s_all[:k, t], u)
        means[:k, t], stds[:k, t] = mean, np.sqrt(var)
    return means, stds

"""Many frame sequences through :class:`~gromp_policies.inhand.filter.SlipFilter` at once.

:func:`run_filters` advances one filter per sequence in lock step, as arrays over the
sequences, with the arithmetic of :meth:`SlipFilter.step` operation for operation: the same
IEEE operations in the same order on every element, the scalar ``math`` functions for the slip
branch's mixture weight, so each sequence's track is bit for bit what :func:`run_filter` gives
it alone (tested on random data with every branch of the filter). It exists for the grid search
of :func:`~gromp_policies.inhand.calibration.calibrate_filter`, which filters the validation
sequences a few hundred times: a Python step per frame made that 25-35 s of every estimator's
training, a step per time index over all sequences makes it a few seconds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_policies.inhand.filter import SLIP_MOTION_REF, FilterParams, wrap_angle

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


def _update(
    m: NDArray[np.float64],
    P: NDArray[np.float64],
    z: NDArray[np.float64],
    r: NDArray[np.float64],
    measured: NDArray[np.bool_],
    periods: list[float | None],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The filter's per-coordinate Kalman update over ``(S, D)`` arrays."""
    innov = z - m
    for i, period in enumerate(periods):
        if period is not None:
            innov[:, i] = wrap_angle(innov[:, i], period)
    with np.errstate(divide="ignore", invalid="ignore"):
        total = P + r
        gain = np.where(total > 0, P / total, 1.0)
        kal_mean = m + gain * innov
        kal_var = (1.0 - gain) * P
    finite = np.isfinite(P)
    mean = np.where(measured, np.where(finite, kal_mean, m + innov), m)
    var = np.where(measured, np.where(finite, kal_var, r), P)
    return mean, var


def _log_normal(
    x: NDArray[np.float64], var: NDArray[np.float64], measured: NDArray[np.bool_]
) -> NDArray[np.float64]:
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = x * x / var + np.log(2 * math.pi * var)
    return -0.5 * np.where(measured, terms, 0.0).sum(axis=-1)


def _mixture_weight(pi: float, ll_stick: float, ll_slip: float, any_measured: bool) -> float:
    if not (any_measured and 0.0 < pi):
        return pi
    a = math.log(pi) + ll_slip if pi > 0 else -math.inf
    b = math.log1p(-pi) + ll_stick if pi < 1 else -math.inf
    return 1.0 / (1.0 + math.exp(min(b - a, 700.0)))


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
    n = p.dims
    n_seq, n_t = z_all.shape[:2]
    scale, floor = np.asarray(p.meas_std_scale), np.asarray(p.meas_std_floor)
    if not p.enabled:
        r = (scale * s_all) ** 2 + floor**2
        return z_all.copy(), np.sqrt(r)
    means, stds = np.full_like(z_all, np.nan), np.full_like(z_all, np.nan)
    periods = [p.period(i) for i in range(n)]
    gain_u, q2 = np.asarray(p.motion_gain), np.asarray(p.process_std) ** 2
    motion_std, q_slip = np.asarray(p.motion_std), np.asarray(p.slip_std) ** 2
    slip_on = p.slip_prob > 0 or p.slip_shear_gain > 0
    ref = np.asarray(SLIP_MOTION_REF[:n])
    mean = var = np.empty((n_seq, n))
    for t in range(n_t):
        k = int(np.count_nonzero(lengths_desc > t))  # the leading k rows are still running
        if k < len(mean):
            mean, var = mean[:k], var[:k]
        z, s = z_all[:k, t], s_all[:k, t]
        r = (scale * s) ** 2 + floor**2
        measured = np.asarray(p.measure) & np.isfinite(r)
        r = np.where(measured, r, np.inf)
        if t == 0:
            if p.prior_mean is None:
                mean, var = z.copy(), r.copy()
            else:
                m0 = np.broadcast_to(np.asarray(p.prior_mean, dtype=np.float64), z.shape)
                P0 = np.broadcast_to(np.asarray(p.prior_std, dtype=np.float64) ** 2, z.shape)
                mean, var = _update(m0, P0, z, r, measured, periods)
        else:
            u = np.zeros((k, n)) if u_all is None else u_all[:k, t]
            m = mean + gain_u * u
            P_stick = var + q2 + (motion_std * np.abs(u)) ** 2
            mean, var = _update(m, P_stick, z, r, measured, periods)
            if slip_on:
                u_max = (np.abs(u) / ref).max(axis=1)
                pis = [
                    float(1.0 - (1.0 - p.slip_prob) * math.exp(-p.slip_shear_gain * um))
                    for um in u_max.tolist()
                ]
                P_slip = P_stick + q_slip
                innov = z - m
                for i, period in enumerate(periods):
                    if period is not None:
                        innov[:, i] = wrap_angle(innov[:, i], period)
                ll_stick = _log_normal(innov, P_stick + r, measured).tolist()
                ll_slip = _log_normal(innov, P_slip + r, measured).tolist()
                any_measured = measured.any(axis=1).tolist()
                w = np.array(
                    [
                        _mixture_weight(*args)
                        for args in zip(pis, ll_stick, ll_slip, any_measured, strict=True)
                    ]
                )
                m_slip, v_slip = _update(m, P_slip, z, r, measured, periods)
                wc = w[:, None]
                merged = (1 - wc) * mean + wc * m_slip
                var_merged = (1 - wc) * (var + (mean - merged) ** 2) + wc * (
                    v_slip + (m_slip - merged) ** 2
                )
                slipped = wc > 0
                mean = np.where(slipped, merged, mean)
                var = np.where(slipped, var_merged, var)
        mean = mean.copy()
        mean[:, 2] = wrap_angle(mean[:, 2])
        means[:k, t], stds[:k, t] = mean, np.sqrt(var)
    return means, stds

"""The slip filter's step written per coordinate with Python scalars, as it stood before the
library's step was vectorised over rows (:func:`gromp_policies.inhand.filter.step_rows`).

The library's online filter and its batched form both run the row step; the tests compare them
with this independent scalar version bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from gromp_policies.inhand.filter import FilterParams, slip_probability, wrap_angle


def _innovation(z: NDArray, m: NDArray, periods: list[float | None]) -> NDArray:
    innov = z - m
    for i, period in enumerate(periods):
        if period is not None:
            innov[i] = float(wrap_angle(innov[i], period))
    return innov


def _log_normal(x: NDArray, var: NDArray) -> float:
    return float(-0.5 * np.sum(x * x / var + np.log(2 * math.pi * var)))


def _update(m, P, z, r, measured, periods):
    innov = _innovation(z, m, periods)
    mean, var = m.copy(), P.copy()
    for i in range(len(m)):
        if not measured[i]:
            continue
        if not math.isfinite(P[i]):
            mean[i], var[i] = m[i] + innov[i], r[i]
            continue
        gain = P[i] / (P[i] + r[i]) if P[i] + r[i] > 0 else 1.0
        mean[i] = m[i] + gain * innov[i]
        var[i] = (1.0 - gain) * P[i]
    return mean, var


def reference_run_filter(
    p: FilterParams, measurements: NDArray, stds: NDArray, motion: NDArray | None = None
) -> tuple[NDArray, NDArray]:
    """``(T, D)`` means and stds of one sequence, frame by frame in scalar arithmetic."""
    n = p.dims
    means, out_std = np.empty_like(measurements), np.empty_like(measurements)
    state_mean = state_var = None
    for t in range(len(measurements)):
        z = np.asarray(measurements[t], dtype=np.float64).reshape(n)
        s = np.asarray(stds[t], dtype=np.float64).reshape(n)
        r = (np.asarray(p.meas_std_scale) * s) ** 2 + np.asarray(p.meas_std_floor) ** 2
        if not p.enabled:
            state_mean, state_var = z.copy(), r
            means[t], out_std[t] = z, np.sqrt(r)
            continue
        measured = np.asarray(p.measure) & np.isfinite(r)
        r = np.where(measured, r, np.inf)
        periods = [p.period(i) for i in range(n)]
        if state_mean is None:
            if p.prior_mean is None:
                mean, var = z.copy(), r.copy()
            else:
                m = np.asarray(p.prior_mean, dtype=np.float64)
                P = np.asarray(p.prior_std, dtype=np.float64) ** 2
                mean, var = _update(m, P, z, r, measured, periods)
        else:
            u = np.zeros(n) if motion is None else np.asarray(motion[t], np.float64).reshape(n)
            m = state_mean + np.asarray(p.motion_gain) * u
            P_stick = (
                state_var
                + np.asarray(p.process_std) ** 2
                + (np.asarray(p.motion_std) * np.abs(u)) ** 2
            )
            mean, var = _update(m, P_stick, z, r, measured, periods)
            if p.slip_prob > 0 or p.slip_shear_gain > 0:
                pi = slip_probability(p, u)
                P_slip = P_stick + np.asarray(p.slip_std) ** 2
                if measured.any() and 0.0 < pi:
                    innov = _innovation(z, m, periods)
                    ll_stick = _log_normal(innov[measured], P_stick[measured] + r[measured])
                    ll_slip = _log_normal(innov[measured], P_slip[measured] + r[measured])
                    a = math.log(pi) + ll_slip if pi > 0 else -math.inf
                    b = math.log1p(-pi) + ll_stick if pi < 1 else -math.inf
                    w = 1.0 / (1.0 + math.exp(min(b - a, 700.0)))
                else:
                    w = pi
                if w > 0:
                    m_slip, v_slip = _update(m, P_slip, z, r, measured, periods)
                    merged = (1 - w) * mean + w * m_slip
                    var = (1 - w) * (var + (mean - merged) ** 2) + w * (
                        v_slip + (m_slip - merged) ** 2
                    )
                    mean = merged
        mean[2] = float(wrap_angle(mean[2]))
        state_mean, state_var = mean, var
        means[t], out_std[t] = mean, np.sqrt(var)
    return means, out_std

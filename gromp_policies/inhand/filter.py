"""Temporal filtering of in-hand pose estimates: the grasp changes only through slip.

Between two control steps the object moves in the grasp only by slipping (or by the gel's
elastic shear, which is small), so successive single-frame estimates of ``(y, z, theta)`` are
noisy readings of a slowly changing quantity. :class:`SlipFilter` is a per-coordinate Kalman
filter over the in-hand pose with

* a **prior** at the episode's first frame (the reset distribution of the handoff grasp, e.g.
  ``nominal +- range`` of the task, or nothing: then the first measurement is taken as is);
* a **stick-or-slip motion model** ``x_t = x_{t-1} + g * u_t + w_t``: ``u_t`` is the object's
  in-plane motion relative to the pads that the shear field shows between the two frames
  (:func:`shear_increment`: while the contact sticks, the gel surface follows the object), ``g``
  a calibrated gain, and ``w_t`` is drawn from a two-component mixture: with probability
  ``1 - pi_t`` the contact sticks (small random walk, std ``q``), with probability ``pi_t`` it
  slips (a jump with std ``q_slip``). The gel can only shear a fraction of a millimetre before
  the contact slips, so a slip of millimetres leaves the shear saturated and is seen only in
  the imprint, i.e. in the measurement: the mixture lets the track follow a measurement that
  jumps by many standard deviations while it averages small measurement noise when nothing
  slips. ``pi_t`` grows with the observed shear motion (the onset of a slip shows as a burst
  of shear change), ``pi_t = 1 - (1 - pi_0) exp(-c |u_t / u_ref|)``. Each step the two branches
  are weighted by how well they explain the measurement (jointly over the measured
  coordinates) and merged into one Gaussian (first-order generalised pseudo-Bayes);
* a **measurement** per frame (the network's estimate) with its own standard deviation
  (predicted by the network, scaled by a calibration factor, plus a floor). A coordinate can be
  left unmeasured (``measure=False``: tracked from the prior through the shear alone, e.g. the
  nut's spin, whose single-frame angle is ambiguous), and ``theta_period`` declares the angle
  measurement ambiguous modulo a symmetry period (the innovation is wrapped into
  ``[-period / 2, period / 2)``, so a hex face read 60 deg off pulls the track by 0 deg).

The filtered coordinates are ``(y, z, theta)``, optionally followed by a fourth one, the
*spin* ``phi`` of the part about tool z (the axis along the fingers; for the nut its thread
axis, which the thread's torque turns it about in the grasp, out of the finger plane). Its
shear motion is the common-mode slide of both gels along their ``u`` axes (the two pinched
faces move in opposite tool-y directions, which both pads read as ``+u``), expressed as an angle
with the lever arm :data:`SPIN_LEVER_M` (the gain absorbs the part's true half width).

All functions here are pure numpy (no torch); the filter state is two ``(D,)`` arrays
(``D = 3``, or 4 with the spin).

Size: one filter: the slip model, its parameters, the per-step filter and the shear increments
it reads are tested and tuned together.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_envs import layout
from gromp_envs.tactile.gel import cell_centers_mm

#: Names of the in-hand coordinates, in order (the fourth, the spin, is optional).
SE2_NAMES = ("y", "z", "theta")
COORD_NAMES = ("y", "z", "theta", "spin")
#: Coordinates that are angles (wrapped).
ANGLE_DIMS = (2, 3)
#: Lever arm (m) that turns the gels' common-mode slide into a spin angle (half the width of a
#: 30 mm part between the pads).
SPIN_LEVER_M = 0.015
#: Shear field shape ``(x_L, y_L, x_R, y_R) x rows x cols`` (the env's ``obs["shear"]``).
SHEAR_SHAPE = layout.SHEAR_SHAPE
#: A cell takes part in :func:`shear_increment` when its displacement exceeds this (mm) in
#: either frame (unloaded cells read zero).
MOTION_CELL_THRESHOLD_MM = 0.02
#: Fewest cells a pad needs to contribute a rigid-motion fit.
MIN_MOTION_CELLS = 3
#: Reference shear motion per step ``(m, m, rad, rad)`` of the slip probability (``u_ref``).
SLIP_MOTION_REF = (2e-5, 2e-5, 5e-4, 5e-4)

_CENTERS = cell_centers_mm()  # (rows, cols, 2) u, v in mm


def _vecn(value: ArrayLike, n: int, name: str) -> tuple[float, ...]:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape == (1,):
        arr = np.repeat(arr, n)
    if arr.shape != (n,):
        names = ", ".join(COORD_NAMES[:n])
        raise ValueError(f"{name} must have {n} entries ({names}), got {np.shape(value)}")
    if np.any(np.isnan(arr)):
        raise ValueError(f"{name} contains NaN: {arr.tolist()}")
    return tuple(float(v) for v in arr)


#: Per-coordinate defaults of :class:`FilterParams` (y, z, theta, spin).
_DEFAULTS: dict[str, tuple[float, ...]] = {
    "prior_std": (math.inf,) * 4,
    "process_std": (5e-5, 5e-5, math.radians(0.1), math.radians(0.1)),
    "motion_gain": (0.0,) * 4,
    "motion_std": (0.0,) * 4,
    "slip_std": (0.0,) * 4,
    "meas_std_scale": (1.0,) * 4,
    "meas_std_floor": (0.0,) * 4,
}


def wrap_angle(a: ArrayLike, period: float = 2 * math.pi) -> NDArray[np.float64]:
    """Wrap angles into ``[-period / 2, period / 2)``."""
    a = np.asarray(a, dtype=np.float64)
    return (a + 0.5 * period) % period - 0.5 * period


@dataclass(frozen=True)
class FilterParams:
    """Settings of :class:`SlipFilter` (all per coordinate ``(y, z, theta[, spin])``,
    metres/radians; ``None`` takes the default of every coordinate).

    Attributes:
        dims: 3 for ``(y, z, theta)``, 4 with the spin.
        enabled: ``False`` passes every measurement through unchanged (std = measurement std).
        prior_mean: in-hand pose expected at the episode's first frame; ``None``: no prior (the
            first measurement initialises the track).
        prior_std: standard deviation of that prior (``inf``: uninformative).
        process_std: random-walk standard deviation per step ``q`` while the contact sticks.
        motion_gain: gain ``g`` on the shear-derived motion increment (0 ignores the shear).
        motion_std: extra stick-branch standard deviation per unit of observed motion
            (unitless, multiplies ``|u_t|``).
        slip_std: standard deviation ``q_slip`` of a slip jump (0 disables the slip branch).
        slip_prob: probability ``pi_0`` of a slip at a step without shear motion.
        slip_shear_gain: ``c``, how fast the slip probability rises with the shear motion
            measured in units of :data:`SLIP_MOTION_REF`.
        meas_std_scale: factor on the measurement standard deviation the network predicts.
        meas_std_floor: added in quadrature to the measurement standard deviation.
        measure: coordinates that use the measurement; the others are tracked from the prior
            (which must then be given) through the shear.
        theta_period: symmetry period (rad) of the angle measurement, or ``None`` (``2 pi``).
        spin_period: the same for the spin (a hex nut looks alike every 60 deg).
    """

    enabled: bool = True
    dims: int = 3
    prior_mean: tuple[float, ...] | None = None
    prior_std: tuple[float, ...] | None = None
    process_std: tuple[float, ...] | None = None
    motion_gain: tuple[float, ...] | None = None
    motion_std: tuple[float, ...] | None = None
    slip_std: tuple[float, ...] | None = None
    slip_prob: float = 0.0
    slip_shear_gain: float = 0.0
    meas_std_scale: tuple[float, ...] | None = None
    meas_std_floor: tuple[float, ...] | None = None
    measure: tuple[bool, ...] | None = None
    theta_period: float | None = None
    spin_period: float | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if self.dims not in (3, 4):
            raise ValueError(f"dims must be 3 (y, z, theta) or 4 (with the spin), got {self.dims}")
        n = int(self.dims)
        set_(self, "dims", n)
        if self.prior_mean is not None:
            set_(self, "prior_mean", _vecn(self.prior_mean, n, "prior_mean"))
        for name, default in _DEFAULTS.items():
            value = getattr(self, name)
            set_(self, name, _vecn(default[:n] if value is None else value, n, name))
        for name in (
            "prior_std",
            "process_std",
            "motion_std",
            "slip_std",
            "meas_std_scale",
            "meas_std_floor",
        ):
            if min(getattr(self, name)) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.slip_prob <= 1.0:
            raise ValueError(f"slip_prob must be in [0, 1], got {self.slip_prob}")
        if not self.slip_shear_gain >= 0:
            raise ValueError(f"slip_shear_gain must be >= 0, got {self.slip_shear_gain}")
        set_(self, "slip_prob", float(self.slip_prob))
        set_(self, "slip_shear_gain", float(self.slip_shear_gain))
        raw = (True,) * n if self.measure is None else self.measure
        measure = tuple(bool(v) for v in np.asarray(raw).reshape(-1))
        if len(measure) != n:
            raise ValueError(f"measure must have {n} entries, got {self.measure}")
        set_(self, "measure", measure)
        for name in ("theta_period", "spin_period"):
            period = getattr(self, name)
            if period is not None:
                if not (math.isfinite(period) and period > 0):
                    raise ValueError(f"{name} must be a positive angle, got {period}")
                set_(self, name, float(period))
        names = COORD_NAMES[:n]
        unmeasured = [c for c, m in zip(names, measure, strict=True) if not m]
        if unmeasured and self.prior_mean is None:
            raise ValueError(f"coordinates {unmeasured} are not measured: they need a prior_mean")
        for i, name in enumerate(names):
            if not measure[i] and not math.isfinite(self.prior_std[i]):
                raise ValueError(f"unmeasured coordinate {name!r} needs a finite prior_std")

    def period(self, dim: int) -> float | None:
        """Wrapping period of coordinate ``dim`` (``None``: not an angle)."""
        if dim == 2:
            return 2 * math.pi if self.theta_period is None else self.theta_period
        if dim == 3:
            return 2 * math.pi if self.spin_period is None else self.spin_period
        return None

    @property
    def uses_motion(self) -> bool:
        """Whether the filter reads the shear-derived motion (then it needs ``obs["shear"]``)."""
        return self.enabled and (
            any(g != 0 for g in self.motion_gain)
            or any(k != 0 for k in self.motion_std)
            or self.slip_shear_gain > 0
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable dict (``inf`` written as the string ``"inf"``)."""

        def enc(v: Any) -> Any:
            if isinstance(v, tuple):
                return [enc(x) for x in v]
            if isinstance(v, float) and math.isinf(v):
                return "inf"
            return v

        return {f.name: enc(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FilterParams:
        """Inverse of :meth:`to_dict`; unknown keys raise ``ValueError``."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown FilterParams fields: {unknown}")

        def dec(v: Any) -> Any:
            if isinstance(v, list):
                return tuple(dec(x) for x in v)
            if v == "inf":
                return math.inf
            return v

        return cls(**{k: dec(v) for k, v in d.items()})

    def replace(self, **changes: Any) -> FilterParams:
        """Copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


@dataclass
class SlipFilter:
    """Per-coordinate Kalman filter of the in-hand pose (see the module docstring).

    Call :meth:`reset` at every episode start and :meth:`step` once per frame.

    Example:
        >>> f = SlipFilter(FilterParams(process_std=(1e-4, 1e-4, 1e-3)))
        >>> mean, std = f.step([0.001, 0.0, 0.0], [5e-4, 5e-4, 0.01])
        >>> mean, std = f.step([0.002, 0.0, 0.0], [5e-4, 5e-4, 0.01])
        >>> bool(0.001 < mean[0] < 0.002), bool(std[0] < 5e-4)
        (True, True)
    """

    params: FilterParams = field(default_factory=FilterParams)
    mean: NDArray[np.float64] | None = None
    var: NDArray[np.float64] | None = None
    #: Posterior weight of the slip branch at the last step (0 before any slip evidence).
    slip_weight: float = 0.0

    def reset(self) -> None:
        """Forget the track (new episode)."""
        self.mean = None
        self.var = None
        self.slip_weight = 0.0

    @property
    def std(self) -> NDArray[np.float64] | None:
        """Standard deviation of the current estimate, or ``None`` before the first step."""
        return None if self.var is None else np.sqrt(self.var)

    def step(
        self,
        measurement: ArrayLike,
        measurement_std: ArrayLike,
        motion: ArrayLike | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Advance by one frame.

        Args:
            measurement: single-frame estimate ``(D,)`` ``(y, z, theta[, spin])``.
            measurement_std: its standard deviation ``(D,)`` (before calibration).
            motion: shear-derived motion since the previous frame ``(D,)``
                (:func:`shear_increment`); ignored at the first frame; ``None`` means zero.

        Returns:
            ``(mean, std)`` of the filtered estimate, each ``(D,)``.
        """
        n = self.params.dims
        z = np.asarray(measurement, dtype=np.float64).reshape(1, n)
        s = np.asarray(measurement_std, dtype=np.float64).reshape(1, n)
        first = self.mean is None
        u = None if motion is None or first else np.asarray(motion, np.float64).reshape(1, n)
        mean, var, w = step_rows(
            self.params,
            None if first else self.mean[None],
            None if first else self.var[None],
            z,
            s,
            u,
        )
        self.mean, self.var, self.slip_weight = mean[0], var[0], float(w[0])
        return self.mean.copy(), np.sqrt(self.var)


def slip_probability(params: FilterParams, motion: ArrayLike) -> float:
    """Prior slip probability ``pi_t`` of a step with shear motion ``motion`` ``(D,)``."""
    n = params.dims
    u = np.abs(np.asarray(motion, dtype=np.float64).reshape(n)) / np.asarray(SLIP_MOTION_REF[:n])
    return _slip_probability(params, float(u.max()))


def _slip_probability(params: FilterParams, u_max: float) -> float:
    return float(1.0 - (1.0 - params.slip_prob) * math.exp(-params.slip_shear_gain * u_max))


def _innovation(
    z: NDArray[np.float64], m: NDArray[np.float64], periods: list[float | None]
) -> NDArray[np.float64]:
    innov = z - m
    for i, period in enumerate(periods):
        if period is not None:
            innov[:, i] = wrap_angle(innov[:, i], period)
    return innov


def _update(
    m: NDArray[np.float64],
    P: NDArray[np.float64],
    innov: NDArray[np.float64],
    r: NDArray[np.float64],
    measured: NDArray[np.bool_],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Kalman update per coordinate of ``(K, D)`` rows with the innovation ``innov`` of the
    measurement (``P`` may be ``inf``: the measurement is taken as is; unmeasured coordinates
    keep ``m`` and ``P``); :func:`step_rows` calls it under ``np.errstate``."""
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
    """Per row, the Gaussian log-likelihood over the measured coordinates."""
    terms = x * x / var + np.log(2 * math.pi * var)
    return -0.5 * np.where(measured, terms, 0.0).sum(axis=-1)


def _mixture_weight(pi: float, ll_stick: float, ll_slip: float, any_measured: bool) -> float:
    """Posterior weight of the slip branch (the prior ``pi`` without a measurement)."""
    if not (any_measured and 0.0 < pi):
        return pi
    a = math.log(pi) + ll_slip if pi > 0 else -math.inf
    b = math.log1p(-pi) + ll_stick if pi < 1 else -math.inf
    return 1.0 / (1.0 + math.exp(min(b - a, 700.0)))


# masked-out branches of the update divide inf by inf; their results are never selected
@np.errstate(divide="ignore", invalid="ignore")
def step_rows(
    p: FilterParams,
    mean: NDArray[np.float64] | None,
    var: NDArray[np.float64] | None,
    z: NDArray[np.float64],
    s: NDArray[np.float64],
    motion: NDArray[np.float64] | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """One step of ``K`` independent filters with the settings ``p``: the arithmetic of
    :meth:`SlipFilter.step`, which calls it with one row (and
    :func:`~gromp_policies.inhand.filter_batch.run_filters` with many).

    Args:
        p: filter settings.
        mean, var: the tracks' state ``(K, D)``, or ``None`` at the first frame.
        z, s: measurements and their standard deviations ``(K, D)``.
        motion: shear-derived motion ``(K, D)`` since the previous frame (``None``: zero).

    Returns:
        ``(mean, var, slip_weight)``: the new state ``(K, D)`` and the slip branch's posterior
        weight ``(K,)``. Every element is computed by the same IEEE operations whatever ``K``,
        and the mixture weight with scalar ``math``, so a row's result does not depend on the
        rows beside it.
    """
    k, n = z.shape
    r = (np.asarray(p.meas_std_scale) * s) ** 2 + np.asarray(p.meas_std_floor) ** 2
    no_slip = np.zeros(k)
    if not p.enabled:
        return z.copy(), r, no_slip
    measured = np.asarray(p.measure) & np.isfinite(r)
    r = np.where(measured, r, np.inf)
    periods = [p.period(i) for i in range(n)]
    w = no_slip
    if mean is None or var is None:
        if p.prior_mean is None:
            mean, var = z.copy(), r.copy()
        else:
            m0 = np.broadcast_to(np.asarray(p.prior_mean, dtype=np.float64), z.shape)
            P0 = np.broadcast_to(np.asarray(p.prior_std, dtype=np.float64) ** 2, z.shape)
            mean, var = _update(m0, P0, _innovation(z, m0, periods), r, measured)
    else:
        u = np.zeros((k, n)) if motion is None else motion
        m = mean + np.asarray(p.motion_gain) * u
        P_stick = var + np.asarray(p.process_std) ** 2 + (np.asarray(p.motion_std) * np.abs(u)) ** 2
        innov = _innovation(z, m, periods)  # the stick and the slip branch share it
        mean, var = _update(m, P_stick, innov, r, measured)
        if p.slip_prob > 0 or p.slip_shear_gain > 0:
            u_max = (np.abs(u) / np.asarray(SLIP_MOTION_REF[:n])).max(axis=1)
            pis = [_slip_probability(p, um) for um in u_max.tolist()]
            P_slip = P_stick + np.asarray(p.slip_std) ** 2
            ll_stick = _log_normal(innov, P_stick + r, measured).tolist()
            ll_slip = _log_normal(innov, P_slip + r, measured).tolist()
            m_slip, v_slip = _update(m, P_slip, innov, r, measured)
            rows = zip(pis, ll_stick, ll_slip, measured.any(axis=1).tolist(), strict=True)
            w = np.array([_mixture_weight(*row) for row in rows])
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
    return mean, var, w


def run_filter(
    params: FilterParams,
    measurements: ArrayLike,
    measurement_std: ArrayLike,
    motion: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Filter one episode causally: ``(T, D)`` measurements -> ``(T, D)`` means and stds.

    ``motion[t]`` is the shear-derived motion between frames ``t - 1`` and ``t``
    (``motion[0]`` is ignored); ``None`` means no motion information.
    """
    z = np.asarray(measurements, dtype=np.float64)
    s = np.asarray(measurement_std, dtype=np.float64)
    n = params.dims
    if z.ndim != 2 or z.shape[1] != n or s.shape != z.shape:
        raise ValueError(f"measurements and stds must both be (T, {n}), got {z.shape}, {s.shape}")
    u = None if motion is None else np.asarray(motion, dtype=np.float64)
    if u is not None and u.shape != z.shape:
        raise ValueError(f"motion must be {z.shape}, got {u.shape}")
    f = SlipFilter(params)
    means = np.empty_like(z)
    stds = np.empty_like(z)
    for t in range(len(z)):
        means[t], stds[t] = f.step(z[t], s[t], None if u is None else u[t])
    return means, stds


def _check_shear(shear: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.asarray(shear, dtype=np.float64)
    if a.shape[-3:] != SHEAR_SHAPE:
        raise ValueError(f"{name} must be (..., 4, 13, 18) (the env's obs['shear']), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} holds NaN or infinite values")
    return a


def _pad_rigid_fit(
    d: NDArray[np.float64], mask: NDArray[np.bool_]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Least-squares rigid in-plane motion ``(t_u, t_v, omega)`` of ``(..., 2, rows, cols)``.

    Returns translation ``(..., 2)`` (mm), rotation ``(...)`` (rad, counter-clockwise in the
    pad's ``u, v`` plane) and whether the pad had enough cells.
    """
    w = mask.astype(np.float64)
    n = w.sum(axis=(-2, -1))
    ok = n >= MIN_MOTION_CELLS
    n_safe = np.maximum(n, 1.0)
    cu = (w * _CENTERS[..., 0]).sum(axis=(-2, -1)) / n_safe
    cv = (w * _CENTERS[..., 1]).sum(axis=(-2, -1)) / n_safe
    ru = _CENTERS[..., 0] - cu[..., None, None]
    rv = _CENTERS[..., 1] - cv[..., None, None]
    du, dv = d[..., 0, :, :], d[..., 1, :, :]
    t = np.stack([(w * du).sum(axis=(-2, -1)), (w * dv).sum(axis=(-2, -1))], axis=-1)
    t /= n_safe[..., None]
    num = (w * (ru * dv - rv * du)).sum(axis=(-2, -1))
    den = (w * (ru * ru + rv * rv)).sum(axis=(-2, -1))
    omega = np.where(den > 0, num / np.maximum(den, 1e-12), 0.0)
    t = np.where(ok[..., None], t, 0.0)
    omega = np.where(ok, omega, 0.0)
    return t, omega, ok


def shear_increment(
    shear_prev: ArrayLike, shear: ArrayLike, spin: bool = False
) -> NDArray[np.float64]:
    """In-plane motion of the object relative to the pads between two shear fields.

    While the gel sticks to the object, its surface follows the object's motion relative to the
    pad, so the change of the displacement field over the loaded cells is that rigid motion. Per
    pad a rigid in-plane motion (translation along ``u, v`` and a rotation about the pad normal)
    is fitted by least squares to the change of the field over the cells displaced in either
    frame (more than :data:`MOTION_CELL_THRESHOLD_MM`), then mapped into the tool frame with the
    env's pad convention (left pad ``u = -y``, ``v = +z``, normal ``-x``; right pad ``u = +y``,
    ``v = +z``, normal ``+x``) and averaged over the pads that had cells:

    ``dy = (t_uR - t_uL) / 2``, ``dz = (t_vL + t_vR) / 2``, ``dtheta = (omega_R - omega_L) / 2``.

    With ``spin`` a fourth entry is the spin ``dphi = (t_uL + t_uR) / 2 / SPIN_LEVER_M``
    (the common-mode slide, see the module docstring; when only one pad has cells it is 0).

    Args:
        shear_prev, shear: ``(..., 4, 13, 18)`` displacement fields (mm), channels
            ``x_L, y_L, x_R, y_R`` as in ``obs["shear"]``.
        spin: also return the spin increment.

    Returns:
        ``(..., 3)`` motion ``(dy, dz, dtheta)`` in metres / radians (``(..., 4)`` with spin).
    """
    a = _check_shear(shear_prev, "shear_prev")
    b = _check_shear(shear, "shear")
    a, b = np.broadcast_arrays(a, b)
    delta = b - a
    lead = delta.shape[:-3]
    out = np.zeros((*lead, 3))
    weight = np.zeros(lead)
    common = np.zeros(lead)
    both = np.ones(lead, bool)
    for pad, sign in ((0, -1.0), (1, 1.0)):
        ch = slice(2 * pad, 2 * pad + 2)
        mag = np.maximum(np.hypot(a[..., 2 * pad, :, :], a[..., 2 * pad + 1, :, :]), 0.0)
        mag = np.maximum(mag, np.hypot(b[..., 2 * pad, :, :], b[..., 2 * pad + 1, :, :]))
        t, omega, ok = _pad_rigid_fit(delta[..., ch, :, :], mag > MOTION_CELL_THRESHOLD_MM)
        okf = ok.astype(np.float64)
        out[..., 0] += okf * sign * t[..., 0]
        out[..., 1] += okf * t[..., 1]
        out[..., 2] += okf * sign * omega
        weight += okf
        common += 0.5 * t[..., 0]
        both &= ok
    out /= np.maximum(weight, 1.0)[..., None]
    out[..., :2] *= 1e-3  # mm -> m
    if spin:
        dphi = np.where(both, common * 1e-3 / SPIN_LEVER_M, 0.0)
        out = np.concatenate([out, dphi[..., None]], axis=-1)
    return out


def episode_increments(shear: ArrayLike, spin: bool = False) -> NDArray[np.float64]:
    """:func:`shear_increment` between consecutive frames of ``(T, 4, 13, 18)``; row 0 is 0."""
    s = _check_shear(shear, "shear")
    if s.ndim != 4:
        raise ValueError(f"shear must be (T, 4, 13, 18), got {s.shape}")
    out = np.zeros((len(s), 4 if spin else 3))
    if len(s) > 1:
        out[1:] = shear_increment(s[:-1], s[1:], spin=spin)
    return out

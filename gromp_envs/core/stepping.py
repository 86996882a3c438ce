"""The env's physics stepping: substeps with physics-error detection, and action decoding.

:class:`SimulationMixin` is the part of :class:`~gromp_envs.core.base.GrompEnv` that advances
MuJoCo: :meth:`~SimulationMixin._simulate` runs substeps and reports a physics error (a MuJoCo
warning of :data:`PHYSICS_ERROR_WARNINGS`, a data reset, a non-finite state) instead of letting
it propagate; :meth:`~SimulationMixin._simulate_until` steps a scratch state in chunks (the
success primitives); :meth:`~SimulationMixin._action_to_target` turns a validated action into
the commanded tool pose. It reads the env's ``model``, ``data``, ``action_space``,
``action_mode``, ``_target`` and workspace bounds.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numpy as np
from numpy.typing import NDArray

from gromp_envs.checked import finite_float64
from gromp_envs.core.controller import apply_twist_increment, clip_position
from gromp_envs.geometry import pose9_to_matrix_single

__all__ = ["PHYSICS_ERROR_WARNINGS", "SimulationMixin"]

PHYSICS_ERROR_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_CONTACTFULL,
    mujoco.mjtWarning.mjWARN_CNSTRFULL,
)


class SimulationMixin:
    """Stepping helpers of :class:`~gromp_envs.core.base.GrompEnv` (a mixin of it)."""

    def _warning_counts(self, data: mujoco.MjData) -> list[int]:
        return data.warning.number[self._warn_ids].tolist()

    def _simulate(self, nstep: int, data: mujoco.MjData | None = None) -> str | None:
        """Run ``nstep`` substeps; return a description of a physics error, or ``None``.

        A physics error is a new MuJoCo warning of :data:`PHYSICS_ERROR_WARNINGS` or a
        non-finite state. MuJoCo answers a bad acceleration by resetting the data (which zeroes
        its warning counters and the time), so any change of the counters, and time going
        backwards, count as errors too: every blow-up is reported, not only the first.
        """
        data = self.data if data is None else data
        before = self._warning_counts(data)
        t_before = data.time
        if nstep > 0:
            mujoco.mj_step(self.model, data, nstep)
        after = self._warning_counts(data)
        if after != before or data.time < t_before + 0.5 * nstep * self.model.opt.timestep:
            names = [mujoco.mjtWarning(w).name for w, n in zip(self._warn_ids, after) if n > 0]
            return f"MuJoCo warning(s) {names or ['auto-reset']} at t={data.time:.3f}s"
        # (the sum is non-finite if any element is, or the state is astronomically large)
        if not math.isfinite(float(data.qpos.sum() + data.qvel.sum() + data.qacc.sum())):
            return f"non-finite state at t={data.time:.3f}s"
        return None

    def _simulate_until(
        self,
        data: mujoco.MjData,
        done: Callable[[mujoco.MjData], bool],
        max_steps: int,
        chunk: int = 50,
    ) -> str | None:
        """Step ``data`` in chunks of ``chunk`` substeps until ``done(data)`` or ``max_steps``."""
        steps = 0
        while steps < max_steps:
            n = min(chunk, max_steps - steps)
            error = self._simulate(n, data)
            if error is not None:
                return error
            steps += n
            if done(data):
                break
        return None

    def _action_to_target(self, action: np.ndarray) -> NDArray[np.float64]:
        # float64 without overflow, NaN/inf, booleans, strings or complex numbers (checked)
        a = finite_float64(action, "action")
        expected = self.action_space.shape
        if a.shape != expected:
            raise ValueError(
                f"action must have shape {expected} ({self.action_mode} mode), got {a.shape}"
            )
        if self.action_mode == "absolute":
            T = pose9_to_matrix_single(a)
        else:
            T = apply_twist_increment(
                self._target,
                np.clip(a, -1.0, 1.0),
                self.delta_rot_scale,
                self.delta_pos_scale,
            )
        return clip_position(T, self._ws_low, self._ws_high)

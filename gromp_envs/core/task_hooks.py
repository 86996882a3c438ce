"""The task contract of the GrOMP envs: the hooks a task overrides, with their defaults.

HOOK API STABLE

The envs come in three parts, as dm_control's are: the physics read-outs
(:class:`gromp_envs.core.physics.Physics`, ``self.physics``: tool, object and in-hand poses,
pad contacts), the task (a :class:`~gromp_envs.core.base.GrompEnv` subclass that sets class
attributes and overrides the hooks of :class:`TaskHooks` below: model edits, reset sampling,
``_before_step`` / ``_after_step``, observation, reward and the judge's precondition and
primitive) and the Gymnasium loop (:class:`~gromp_envs.core.base.GrompEnv`: ``reset``,
``step``, the one judge ``check_success``), with its handoff, stepping, views and state in
sibling modules (:mod:`~gromp_envs.core.handoff`, :mod:`~gromp_envs.core.stepping`,
:mod:`~gromp_envs.core.env_views`, :mod:`~gromp_envs.core.env_state`).

Override hooks (all optional unless marked)
-------------------------------------------
``_build_task(spec: mujoco.MjSpec) -> None``
    Edit the loaded spec before compilation (add parameterised geoms, set sizes).
``_init_task() -> None``
    Called once after compilation; cache ids (``self.model``, ``self.data``, ``self.physics``
    exist).
``reset_task() -> None``
    Task randomisation at every reset, after ``mj_resetData`` and before the grasp is placed
    (use ``self.np_random``).
``_sample_tool_pose() -> (4, 4)``  **required**
    Initial commanded/actual tool pose ``T_st`` of the handoff (use ``self.np_random``).
``_sample_inhand_se2() -> (3,)``
    Initial in-hand pose ``(y, z, theta)``; default ``self.inhand_nominal +`` uniform noise in
    ``+-self.inhand_range``.
``_success_precondition() -> bool``
    The task's contact-phase precondition on the current state (peg tip inside the mouth, USB
    shell engaged, cover on its rails near its seat, nut on the thread): cheap, geometric,
    part of the judge; only when it holds is the success primitive run.
``_success_primitive(physics: Physics, controller: HandController) -> bool``  **required**
    The paper's success test (release-and-fall, lift test, straight insertion ...), run on a
    scratch copy of the state by :meth:`check_success`; it may step the physics freely.
``_before_step(target: (4, 4)) -> None``
    Called once per :meth:`step` with the validated commanded tool pose, before the controller
    receives it (after a physics error, not at all); default: nothing.
``_after_step() -> None``
    Called once per :meth:`step` after the substeps and the sensor update, before the judge,
    the reward and the observation: advance task state that follows the physics (the nut's
    thread tracker); default: nothing.
``_check_success() -> bool``
    Per-step success; default :meth:`check_success`, the one judge (task state belongs in
    :meth:`_after_step`, not here).
``_object_lost() -> bool``
    Whether the object left the grasp (terminates); default: no pad touches the object or it is
    farther than ``lost_distance`` from the pinch centre.
``_dense_reward_terms(success: bool) -> dict[str, float]``
    Components ``reward_*`` summed into the reward when ``dense_reward=True``.
``_get_rew(success: bool) -> tuple[float, dict[str, float]]``
    Reward and its logged components; default sparse ``1.0`` on success (or the dense sum).
``_get_obs() -> dict`` / ``_get_info(success: bool) -> dict`` / ``_task_info() -> dict``
    Observation and info builders; ``_task_info`` adds task-specific info keys.
``_after_reset() -> None``
    Called at the end of :meth:`reset`, after the grasp settled and the sensor was reset.

Helpers for hooks
-----------------
``self._simulate(nstep, data=None) -> str | None``
    Step ``data`` (default the env's) ``nstep`` substeps; returns a physics-error message or
    ``None``.
``self._simulate_until(data, done, max_steps, chunk=50) -> str | None``
    Step in chunks until ``done(data)`` is true or ``max_steps`` ran (for success primitives).
``self.check_success()``
    Public: *the* judge: the precondition on the current state, then the success primitive on a
    scratch copy of the state (the env state is untouched).
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from gromp_envs.core.controller import HandController
from gromp_envs.core.mjcf import load_spec
from gromp_envs.core.physics import Physics
from gromp_envs.geometry import matrix_to_inhand_se2

__all__ = ["TaskHooks"]


class TaskHooks:
    """The overridable task hooks of :class:`~gromp_envs.core.base.GrompEnv` with their
    defaults (a mixin of it; see the module docstring for the contract)."""

    def _load_model(self) -> mujoco.MjSpec:
        """Load ``model_file`` into a spec and let the task edit it (``_build_task``)."""
        spec = load_spec(self.model_file)
        self._build_task(spec)
        return spec

    def _build_task(self, spec: mujoco.MjSpec) -> None:
        """Hook: edit the task spec before compilation (default: nothing)."""

    def _init_task(self) -> None:
        """Hook: called once after compilation to cache task ids (default: nothing)."""

    def reset_task(self) -> None:
        """Hook: task randomisation at reset, before the grasp is placed (default: nothing)."""

    def _sample_tool_pose(self) -> NDArray[np.float64]:
        """Hook (required): initial tool pose ``T_st`` (4x4) of the handoff."""
        raise NotImplementedError

    def _sample_inhand_se2(self) -> NDArray[np.float64]:
        """Hook: initial in-hand pose ``(y, z, theta)``; default nominal + uniform noise."""
        rng = np.asarray(self.inhand_range, dtype=np.float64)
        return np.asarray(self.inhand_nominal, dtype=np.float64) + self.np_random.uniform(-rng, rng)

    def _success_precondition(self) -> bool:
        """Hook: the contact-phase precondition of the judge on the current state.

        Every task overrides it: a part that never reached the contact phase (hovering aligned
        above the fixed part, stopped short of it) must be judged a failure whatever the
        primitive would do from there. The default (no precondition) exists only for toy
        subclasses in tests.
        """
        return True

    def _success_primitive(self, physics: Physics, controller: HandController) -> bool:
        """Hook (required): the task's success test, run on a scratch copy of the state."""
        raise NotImplementedError

    def _before_step(self, target: NDArray[np.float64]) -> None:
        """Hook: the step's validated commanded tool pose, before the controller gets it."""

    def _after_step(self) -> None:
        """Hook: after the step's substeps and sensor update, before judge, reward and
        observation (advance task state that follows the physics)."""

    def _check_success(self) -> bool:
        """Hook: per-step success (default: :meth:`check_success`, the one judge)."""
        return self.check_success()

    def _object_lost(self) -> bool:
        """Hook: whether the object left the grasp (terminates the episode)."""
        if self.physics.pads_touching_object() == 0:
            return True
        return self.physics.object_distance() > self.lost_distance

    def _dense_reward_terms(self, success: bool) -> dict[str, float]:
        """Hook: shaped reward components (keys ``reward_*``); default success only."""
        return {"reward_success": float(success)}

    def _get_rew(self, success: bool) -> tuple[float, dict[str, float]]:
        """Hook: reward and its components (sparse 1 on success unless ``dense_reward``)."""
        if not self.dense_reward:
            return float(success), {}
        terms = self._dense_reward_terms(success)
        return float(sum(terms.values())), terms

    def _task_info(self) -> dict[str, Any]:
        """Hook: task-specific ``info`` entries (default: none)."""
        return {}

    def _after_reset(self) -> None:
        """Hook: end of :meth:`reset`, after settling and the sensor reset (default: nothing)."""

    def _fixture_moved(self) -> None:
        """Hook: the fixed part's pose in the model changed (the realism ladder's per-episode
        offset, or its undoing): refresh what the task cached from it. Default: run
        :meth:`_init_task` again (every built-in task caches fixture poses there)."""
        self._init_task()

    def _get_obs(self) -> dict[str, np.ndarray]:
        """Hook: observation dict (proprio = measured tool pose9, shear, optional images)."""
        T_st = self.physics.tool_pose()
        shear = self.tactile.shear
        ep = self._episode
        if ep is not None:  # the robot's own report and the sensor's imperfections
            T_st = ep.report(T_st)
            if ep.realism.corrupts_shear:
                shear = ep.corrupt_shear(shear)
        obs = {
            "proprio": np.concatenate([T_st[:3, 3], T_st[:3, 0], T_st[:3, 1]]).astype(np.float32),
            "shear": np.array(shear, dtype=np.float32, copy=True),
        }
        if self.obs_tactile_rgb:
            obs["tactile_rgb"] = np.asarray(self.tactile.images(), dtype=np.uint8)
        return obs

    def _get_info(self, success: bool) -> dict[str, Any]:
        """Hook: ``info`` with the ground-truth frames, in-hand pose and success flag, and
        ``object_lost`` false (the step sets it; reset and a physics error report false)."""
        T_st = self.physics.tool_pose()
        T_so = self.physics.object_pose()
        # T_st^-1 T_so written out (not geometry.inhand_pose, the read-out's formula): the two
        # differ in the last bit, and every recorded dataset, estimator and table holds this one
        R = T_st[:3, :3]
        T_to = np.eye(4)
        T_to[:3, :3] = R.T @ T_so[:3, :3]
        T_to[:3, 3] = R.T @ (T_so[:3, 3] - T_st[:3, 3])
        info: dict[str, Any] = {
            "T_st": T_st,
            "T_so": T_so,
            "T_to": T_to,
            "inhand_se2": matrix_to_inhand_se2(T_to),
            "is_success": bool(success),
            "object_lost": False,
        }
        info.update(self._task_info())
        return info

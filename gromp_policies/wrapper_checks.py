"""What :class:`~gromp_policies.wrapper.GrOMPWrapper` refuses, and when it warns.

:func:`check_wrapper_args` checks the wrapper's constructor arguments (action space, manifold,
bandit, dimension, in-hand source, frame, reading period and gate) in the wrapper's order, and
refuses a manifold or an estimator whose metadata names another task or env id than the env
(:func:`check_made_for`). A manifold without such metadata cannot be refused that way;
:func:`warn_if_foreign` warns (:class:`ManifoldMismatchWarning`) instead when the first object
pose of the first episode lies far outside its demonstrations.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike

from gromp_policies.bandit import ManifoldBandit
from gromp_policies.manifold import FRAMES, TaskManifold
from gromp_policies.wrapper_inhand import InHandEstimator

#: A first residual this many times the demonstrations' extent (their largest residual, at
#: least 1: the normalised twists' own range) warns when there is no metadata to check.
RESIDUAL_WARN_FACTOR = 3.0


class UnrecordedEpisodeWarning(UserWarning):
    """Issued by :class:`~gromp_policies.wrapper.GrOMPWrapper` with a bandit when an episode is
    reset before the inner env ended it: the bandit learns nothing from it (e.g. a ``TimeLimit``
    stacked *outside* the wrapper; put it inside, or call ``end_episode()`` before the reset)."""


class ManifoldMismatchWarning(UserWarning):
    """Issued by :class:`~gromp_policies.wrapper.GrOMPWrapper` when a manifold without task
    metadata sees a first pose far outside its demonstrations (it may have been fitted for
    another task or env)."""


def env_identity(env: gym.Env) -> tuple[str | None, str | None]:
    """``(task name, env id)`` of a (wrapped) env, each None when unknown."""
    spec = getattr(env.unwrapped, "spec", None) or getattr(env, "spec", None)
    env_id = getattr(spec, "id", None)
    task = None
    if env_id is not None:
        from gromp_envs.tasks.registry import TASKS

        task = next((t.name for t in TASKS.values() if t.env_id == env_id), None)
    return task, env_id


def check_made_for(env: gym.Env, metadata: Any, what: str) -> None:
    """Refuse ``what`` (a manifold or estimator) whose ``metadata`` names another task or env id.

    Raises:
        ValueError: naming both tasks (or env ids).
    """
    if not isinstance(metadata, dict):
        return
    task, env_id = env_identity(env)
    want_task, want_id = metadata.get("task"), metadata.get("env_id")
    if want_task is not None and task is not None and want_task != task:
        raise ValueError(
            f"GrOMPWrapper: the {what} was made for task {want_task!r} "
            f"({want_id or 'env id not recorded'}), but the env is task {task!r} ({env_id})"
        )
    if want_id is not None and env_id is not None and want_id != env_id:
        raise ValueError(
            f"GrOMPWrapper: the {what} was made for env {want_id!r}, but the env is {env_id!r}"
        )


def own_action_space(env: gym.Env) -> spaces.Space:
    """The action space of ``env.unwrapped`` when it is a Box of the outer space's shape (the
    coordinates GrOMP projects in, and the bounds it clips to), else ``env.action_space``."""
    space = env.action_space
    inner = getattr(env.unwrapped, "action_space", space)
    if isinstance(inner, spaces.Box) and inner.shape == getattr(space, "shape", None):
        return inner
    return space


def check_wrapper_args(
    env: gym.Env,
    manifold: TaskManifold,
    bandit: ManifoldBandit | None,
    dim: int | None,
    inhand: str | InHandEstimator,
    frame: str,
    inhand_every: int,
    std_gate: ArrayLike | None,
) -> tuple[bool, int | None, tuple[float, ...] | None]:
    """Check the arguments of :class:`~gromp_policies.wrapper.GrOMPWrapper` (its docstring
    says what is refused); returns ``(delta, dim, std_gate)``: whether the action space is the
    delta one, the checked dimension and the gate as a tuple of floats (or None).
    """
    space = env.action_space
    if not isinstance(space, spaces.Box) or space.shape not in ((9,), (6,)):
        raise TypeError(
            f"GrOMPWrapper needs a Box(9,) pose9 or a Box(6,) delta action space, got {space!r}"
        )
    inner = own_action_space(env)
    unbounded = not (np.isfinite(space.low).any() or np.isfinite(space.high).any())  # ClipAction
    if (
        inner is not space
        and not unbounded
        and not (np.array_equal(inner.low, space.low) and np.array_equal(inner.high, space.high))
    ):
        raise ValueError(
            "GrOMPWrapper projects poses in the env's own action coordinates, but a wrapper "
            "inside it changed the action bounds (e.g. RescaleAction): put that wrapper outside "
            "GrOMPWrapper, around it"
        )
    delta = space.shape == (6,)
    if delta:
        missing = [
            a
            for a in ("target_pose", "delta_rot_scale", "delta_pos_scale")
            if not hasattr(env.unwrapped, a)
        ]
        if missing:
            raise TypeError(
                "GrOMPWrapper around a Box(6,) delta action space needs env.unwrapped."
                f"{', '.join(missing)} (the GrOMP envs' action_mode='delta')"
            )
    if not isinstance(manifold, TaskManifold):
        raise TypeError(f"manifold must be a TaskManifold, got {type(manifold).__name__}")
    if bandit is not None and not isinstance(bandit, ManifoldBandit):
        raise TypeError(f"bandit must be a ManifoldBandit, got {type(bandit).__name__}")
    if bandit is not None and dim is not None:
        raise ValueError("give either bandit or dim, not both")
    if dim is not None:
        dim = TaskManifold.check_dim(dim)
    if not (inhand == "oracle" or callable(inhand)):
        raise TypeError(
            f"inhand must be 'oracle' or a callable (obs, info) -> T_to, got {inhand!r}"
        )
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {list(FRAMES)}, got {frame!r}")
    if manifold.frame != frame:
        raise ValueError(
            f"GrOMPWrapper(frame={frame!r}) needs a manifold fitted in the {frame} frame, "
            f"got one fitted in the {manifold.frame} frame (TaskManifold.fit(..., "
            f"frame={frame!r}) reads the episodes' {FRAMES[frame]!r})"
        )
    if (
        isinstance(inhand_every, bool)
        or not isinstance(inhand_every, int | np.integer)
        or inhand_every < 1
    ):
        raise ValueError(f"inhand_every must be an int >= 1, got {inhand_every!r}")
    if std_gate is not None:
        gate = np.asarray(std_gate, dtype=np.float64)
        if gate.shape != (3,) or not np.isfinite(gate).all() or np.any(gate <= 0):
            raise ValueError(
                f"std_gate must be 3 positive numbers (m, m, rad) or None, got {std_gate!r}"
            )
        std_gate = tuple(float(g) for g in gate)
    check_made_for(env, manifold.metadata, "manifold")
    if inhand != "oracle":
        check_made_for(env, getattr(inhand, "metadata", None), "in-hand estimator")
    return delta, dim, std_gate


def warn_if_foreign(manifold: TaskManifold, dim: int | None, info: dict[str, Any]) -> None:
    """Warn when the first object pose lies far outside the manifold's demonstrations.

    ``dim`` is the wrapper's dimension of the episode (None: the manifold's best one). To be
    called by :meth:`GrOMPWrapper.reset <gromp_policies.wrapper.GrOMPWrapper.reset>` itself:
    the warning's ``stacklevel`` points at the code that reset the wrapper.
    """
    T_so = info.get("T_so")
    if T_so is None:
        return
    m = manifold
    dim = m.best_dim if dim is None else dim
    if dim >= 6:
        return
    # Normalised twists of the demonstrations reach 1 in rotation and in translation.
    demo = max(float(m.twist_residuals(np.ascontiguousarray(m.twists.T), dim).max()), 1.0)
    first = float(m.residual(np.asarray(T_so, dtype=np.float64), dim))
    if first > RESIDUAL_WARN_FACTOR * demo:
        import warnings

        warnings.warn(
            f"GrOMPWrapper: the first object pose has residual {first:.3g} at dim {dim}, "
            f"{first / demo:.1f} times the demonstrations' extent ({demo:.3g}, normalised "
            "twist units); the manifold has no task metadata and may have been fitted for "
            "another task or env",
            ManifoldMismatchWarning,
            stacklevel=3,
        )

"""``GrOMPWrapper``: project every commanded pose's grasped object onto the task manifold.

Implements the paper's eq. (taskspaceconstraint) around any environment that follows the GrOMP
env contract (absolute pose9 actions of ``T_st``, ``info["T_to"]`` / ``info["is_success"]``):

    T_so = T_st^pi @ T_to,   T_st = proj_T(T_so) @ T_to^-1

with the manifold dimension fixed or chosen per episode by a :class:`ManifoldBandit`. With
``frame="tool"`` the tool pose itself is projected instead, ``T_st = proj_T(T_st^pi)``, on a
manifold fitted to the demonstrations' ``T_st`` (the ablation the paper argues against).

Both action modes of the envs are supported: absolute pose9 commands, and ``action_mode="delta"``
twist increments, which are composed into the absolute command before the projection.

The checks of the constructor's arguments and the mismatch warning live in
:mod:`gromp_policies.wrapper_checks`, the in-hand gate in :mod:`gromp_policies.wrapper_inhand`;
their names are re-exported here.

Size: one gymnasium wrapper - its projection (absolute and delta commands, one action or a
chunk), the bandit's episode bookkeeping and the in-hand reads - whose parts share its state.
"""

from __future__ import annotations

import copy
import warnings
import weakref
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_envs.core.controller import apply_twist_increment
from gromp_policies.bandit import ManifoldBandit
from gromp_policies.lie import (
    check_rigid,
    matrix_to_pose9,
    object_pose,
    pose9_to_matrix,
    so3_log,
    tool_pose,
)
from gromp_policies.manifold import TaskManifold
from gromp_policies.wrapper_checks import RESIDUAL_WARN_FACTOR as RESIDUAL_WARN_FACTOR
from gromp_policies.wrapper_checks import ManifoldMismatchWarning as ManifoldMismatchWarning
from gromp_policies.wrapper_checks import UnrecordedEpisodeWarning as UnrecordedEpisodeWarning
from gromp_policies.wrapper_checks import check_made_for as check_made_for
from gromp_policies.wrapper_checks import (
    check_wrapper_args,
    env_identity,
    own_action_space,
    warn_if_foreign,
)
from gromp_policies.wrapper_inhand import DEFAULT_STD_GATE, estimator_gate, gated_correction
from gromp_policies.wrapper_inhand import InHandEstimator as InHandEstimator

#: The name :func:`~gromp_policies.wrapper_checks.env_identity` had here before it moved.
_env_identity = env_identity


class _CopiedPerWrapper:
    """A bandit or estimator as recorded in the spec: every wrapper built from the spec
    (``gym.make(env.spec)``, ``gym.make_vec``) starts from its own deep copy of it."""

    __slots__ = ("obj",)

    def __init__(self, obj: Any) -> None:
        self.obj = obj

    def __repr__(self) -> str:
        return f"<a copy per wrapper of {self.obj!r}>"


def _copy_or_share(obj: Any) -> Any:
    """What the spec records of ``obj``: a deep copy of it now, handed out as a fresh copy per
    re-created wrapper, or ``obj`` itself (shared) if it cannot be copied."""
    if obj is None or isinstance(obj, str):
        return obj
    try:
        return _CopiedPerWrapper(copy.deepcopy(obj))
    except Exception:  # e.g. an estimator holding a lock or an open file
        return obj


def _own(obj: Any) -> Any:
    """A constructor argument, with a spec's recorded copy turned into this wrapper's own."""
    return copy.deepcopy(obj.obj) if isinstance(obj, _CopiedPerWrapper) else obj


#: The wrapper that last took each bandit for an episode: one bandit, one episode at a time.
_BANDIT_HOLDERS: weakref.WeakKeyDictionary[ManifoldBandit, weakref.ref] = (
    weakref.WeakKeyDictionary()
)


class GrOMPWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Grasped Object Manifold Projection around a pose-commanded assembly env.

    On every :meth:`step` the pose9 action ``T_st^pi`` is turned into the object pose it implies,
    ``T_so = T_st^pi T_to``, projected onto the first ``dim`` PGA axes of ``manifold``, and the
    tool pose that realises the projected object pose, ``proj(T_so) T_to^-1``, is sent to the
    inner env as pose9 (cast to the action dtype, clipped to the action bounds). The order is
    fixed: the commanded tool position is first clipped to the env's workspace (the action
    space's position bounds), then projected, then clipped again (a no-op unless the manifold
    leads out of the workspace), so an out-of-workspace command is projected as the env would
    execute it, never rotated by a projection of a pose the env cannot reach. The action's two
    rotation columns are Gram-Schmidt orthonormalised first, so with ``dim=6`` a valid pose9 action
    passes through unchanged up to round-off.

    Delta actions (inner env made with ``action_mode="delta"``, action ``Box(-1, 1, (6,))``):
    the policy's twist increment ``a = [omega, v]`` is composed into the absolute command the
    env would execute, ``T_st^pi = (exp(s_r omega) R_c, p_c + s_p v)`` from the env's previous
    command ``T_c = env.unwrapped.target_pose`` (world axes, the env's ``delta_rot_scale`` s_r
    and ``delta_pos_scale`` s_p), that pose is projected as above, and the inner env gets the
    delta that realises the projected pose ``T_st^*`` from ``T_c``:
    ``omega* = log(R* R_c^T) / s_r``, ``v* = (p* - p_c) / s_p``. A delta action only reaches
    ``[-1, 1]`` per component, so when ``T_st^*`` is farther than one step, the rotation part
    and the translation part are each scaled down (their direction kept) to fit;
    ``info["gromp"]["clipped"]`` tells, and the command then moves towards ``T_st^*`` by the
    largest step allowed (GrOMP's correction is spread over the following steps). The env's
    workspace clip still applies after.

    ``T_to`` comes from ``info["T_to"]`` of the last reset/step (``inhand="oracle"``), or from a
    callable estimator ``inhand(obs, info) -> T_to`` evaluated on the last observation and info.
    An estimator with a ``reset()`` method (a temporal filter, e.g.
    :class:`gromp_policies.inhand.InHandPoseEstimator`) is reset at every :meth:`reset`.

    Frame (``frame``): ``"object"`` (default, the paper) projects the object pose as above.
    ``"tool"`` projects the commanded tool pose directly, ``proj(T_st^pi)``, ignoring ``T_to``
    (no in-hand estimate is read); ``manifold`` must then be fitted on tool poses
    (``TaskManifold.fit(demos, frame="tool")``, which reads the episodes' ``"T_st"``). The
    manifold's recorded :attr:`~TaskManifold.frame` must match. This is the paper's argued-only
    ablation: under slip the tool pose stops telling where the part is.

    Dimension choice:
        * ``dim`` given: that dimension for every episode.
        * ``bandit`` given: ``bandit.select()`` at every :meth:`reset`, and
          ``bandit.record(info["is_success"])`` once when an episode ends (terminated or
          truncated). An episode that is reset before it ended has no outcome and is not
          recorded (an :class:`UnrecordedEpisodeWarning` says so; :meth:`end_episode` records
          one that something outside the wrapper ended); the bandit then keeps the arm it had
          selected (see :meth:`ManifoldBandit.select`).
        * neither: the prior's best arm ``argmin_i L_proj^i`` of ``manifold``, fixed.

    In-hand estimate (beyond the paper; ``inhand_every=1, std_gate=None`` is the paper):
        * ``inhand_every=k`` reads the estimate at the reset and every ``k`` steps after it and
          holds it in between, as a Diffusion Policy holds its observation over an executed
          chunk (``k`` = the executed actions per prediction), so per-step estimate noise does
          not reach the commands.
        * ``std_gate=(y, z, theta)``: an estimator that reports its standard deviation
          (``last_std``, as :class:`gromp_policies.inhand.InHandPoseEstimator` does) and is
          more uncertain than the gate along a direction of the in-hand pose gets no correction
          along it: the correction ``T_st^-1 T_st^*`` loses its tool-frame y (z) translation, or
          its rotation about tool x, so a projection never acts on a direction the sensor cannot
          see (e.g. a part whose edge runs past both ends of the pads: sliding it along that
          edge leaves the gel unchanged).

    Refusals: a manifold whose metadata names another task or env id than ``env`` is refused
    (both named); a manifold without such metadata whose residual at the first reset is more
    than :data:`RESIDUAL_WARN_FACTOR` times its demonstrations' extent (their largest residual,
    at least 1) warns
    (:class:`ManifoldMismatchWarning`). An ``inhand`` estimator with a ``metadata`` dict is
    checked the same way (clear it, ``estimator.metadata = {}``, to reuse an estimator on
    another task deliberately).

    ``info["gromp"]`` of every step is ``dict(dim, raw_action, projected_action, residual)``:
    the dimension used, the policy's action (float64 copy), the action sent, and the residual
    (off-manifold norm in normalised twist space) of the policy's object pose (tool pose with
    ``frame="tool"``). In delta mode it also holds ``raw_pose`` and ``projected_pose`` (pose9 of
    the composed and the projected absolute commands) and ``clipped``. At reset it holds ``dim``
    only.

    Gymnasium: the wrapper records its constructor arguments
    (:class:`gymnasium.utils.RecordConstructorArgs`), so ``env.spec`` can re-create it (as
    ``gymnasium.utils.env_checker.check_env`` does). A re-created wrapper shares the (read-only)
    ``manifold`` and gets its own copies of ``bandit`` and ``inhand`` as they were when this
    one was built (an estimator that cannot be deep-copied is shared); so do the envs of
    ``gym.make_vec(env.spec, ...)``. One bandit runs one episode at a time: a wrapper whose
    bandit is mid-episode in another wrapper refuses to reset.

    Args:
        env: env following the GrOMP contract, with a ``Box(9,)`` pose9 action space, or a
            ``Box(6,)`` delta action space (``action_mode="delta"``; ``env.unwrapped`` then
            needs ``target_pose``, ``delta_rot_scale`` and ``delta_pos_scale``, as the GrOMP
            envs have).
        manifold: the fitted :class:`TaskManifold` of the task.
        bandit: optional :class:`ManifoldBandit` choosing ``dim`` per episode.
        dim: optional fixed dimension 0..6 (exclusive with ``bandit``).
        inhand: ``"oracle"`` or an estimator callable ``(obs, info) -> T_to``.
        frame: ``"object"`` (project ``T_so``) or ``"tool"`` (project ``T_st``).
        inhand_every: steps between readings of the in-hand pose (>= 1; 1: every step).
        std_gate: ``(y, z, theta)`` standard deviations (m, m, rad) above which the estimator's
            direction is not corrected, or None (no gating). Read only from an estimator with
            ``last_std``; the oracle is exact.

    Raises:
        TypeError: if the action space is not ``Box`` of shape ``(9,)`` or ``(6,)`` (delta, with
            the attributes above), ``manifold`` / ``bandit`` have the wrong type, or ``inhand``
            is neither ``"oracle"`` nor callable.
        ValueError: if both ``bandit`` and ``dim`` are given, ``dim`` is out of range, ``frame``
            is unknown or differs from the manifold's, or a wrapper inside changed the action
            bounds (``RescaleAction``: it belongs outside GrOMPWrapper; ``ClipAction`` is fine).

    Example:
        >>> import numpy as np
        >>> from gymnasium.wrappers import TimeLimit
        >>> from gromp_policies.lie import se3_exp
        >>> from gromp_policies.testing import FakeAssemblyEnv
        >>> s = np.linspace(-0.05, 0.05, 40)[:, None]
        >>> line = FakeAssemblyEnv.GOAL @ se3_exp(s * np.array([0, 0, 0, 0, 0, 1.0]))
        >>> env = GrOMPWrapper(TimeLimit(FakeAssemblyEnv(), 8), TaskManifold.fit(line), dim=1)
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> info["gromp"]["dim"]
        1
    """

    def __init__(
        self,
        env: gym.Env,
        manifold: TaskManifold,
        bandit: ManifoldBandit | None = None,
        dim: int | None = None,
        inhand: str | InHandEstimator = "oracle",
        frame: str = "object",
        inhand_every: int = 1,
        std_gate: ArrayLike | None = DEFAULT_STD_GATE,
    ) -> None:
        bandit, inhand = _own(bandit), _own(inhand)
        delta, dim, std_gate = check_wrapper_args(
            env, manifold, bandit, dim, inhand, frame, inhand_every, std_gate
        )
        gym.utils.RecordConstructorArgs.__init__(
            self,
            _disable_deepcopy=True,
            manifold=manifold,
            bandit=_copy_or_share(bandit),
            dim=dim,
            inhand=_copy_or_share(inhand),
            frame=frame,
            inhand_every=int(inhand_every),
            std_gate=std_gate,
        )
        super().__init__(env)
        self.action_mode = "delta" if delta else "absolute"
        self.manifold = manifold
        self.bandit = bandit
        self.fixed_dim = dim
        self.inhand = inhand
        self.frame = frame
        self.inhand_every = int(inhand_every)
        self.std_gate = std_gate
        self._held_T_to: NDArray[np.float64] | None = None
        self._held_gate: NDArray[np.bool_] | None = None
        self._steps = 0
        self._checked_residual = not (
            frame == "object"
            and not {"task", "env_id"} & set(manifold.metadata)
            and manifold.n_poses > 0
        )
        self._dim = dim if dim is not None else (manifold.best_dim if bandit is None else None)
        self._last_obs: Any = None
        self._last_info: dict[str, Any] | None = None
        self._episode_open = False  # an episode is running and its outcome not yet recorded
        bounds = own_action_space(env)  # the env's own: an inner ClipAction unbounds the outer
        self._low = bounds.low.astype(np.float64)
        self._high = bounds.high.astype(np.float64)

    # ------------------------------------------------------------------ properties

    @property
    def dim(self) -> int | None:
        """Manifold dimension used in the current episode (None before the first bandit reset)."""
        return self._dim

    def current_T_to(self) -> NDArray[np.float64]:
        """``T_to`` (4, 4) from the oracle or the estimator, on the last observation and info.

        Raises:
            RuntimeError: before the first :meth:`reset`.
            ValueError: if the oracle info has no valid ``"T_to"`` or the estimator returns an
                invalid transform.
        """
        if self._last_info is None:
            raise RuntimeError("GrOMPWrapper: call reset() before step() / project_chunk()")
        if self.inhand == "oracle":
            if "T_to" not in self._last_info:
                raise ValueError("inhand='oracle' needs info['T_to'] from the env (GrOMP contract)")
            T_to = self._last_info["T_to"]
            name = "info['T_to']"
        else:
            T_to = self.inhand(self._last_obs, self._last_info)
            name = "in-hand estimator output"
        T_to = check_rigid(T_to, name=name)
        if T_to.shape != (4, 4):
            raise ValueError(f"{name} must be a (4, 4) transform, got {T_to.shape}")
        return T_to

    def _read_inhand(self) -> tuple[NDArray[np.float64] | None, NDArray[np.bool_] | None]:
        """The in-hand pose the next action is projected with, and the gated directions.

        The estimator is evaluated at every step (a temporal filter sees every frame); its value
        is used at the reset and every ``inhand_every`` steps and held in between.
        """
        if self.frame == "tool":
            return None, None
        T_to = self.current_T_to()
        if self._held_T_to is None or self._steps % self.inhand_every == 0:
            self._held_T_to = T_to
            self._held_gate = self._estimator_gate()
        return self._held_T_to, self._held_gate

    def _estimator_gate(self) -> NDArray[np.bool_] | None:
        """The in-hand directions (y, z, theta) gated by ``std_gate``
        (:func:`~gromp_policies.wrapper_inhand.estimator_gate`)."""
        return estimator_gate(self.inhand, self.std_gate)

    _gated = staticmethod(gated_correction)

    # ------------------------------------------------------------------ projection

    @staticmethod
    def _validate_actions(actions: ArrayLike, single: bool, width: int = 9) -> NDArray[np.float64]:
        """Float64 copy of action(s): ``(width,)`` if ``single`` else ``(..., width)``."""
        a = np.asarray(actions)
        if not np.issubdtype(a.dtype, np.number) or np.issubdtype(a.dtype, np.complexfloating):
            raise ValueError(f"GrOMPWrapper: actions must be real numbers, got dtype {a.dtype}")
        a = a.astype(np.float64)
        if (a.shape != (width,)) if single else (a.ndim == 0 or a.shape[-1] != width):
            want = f"({width},)" if single else f"(..., {width})"
            raise ValueError(f"GrOMPWrapper: action must have shape {want}, got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError("GrOMPWrapper: action contains NaN or inf")
        return a

    def _project(
        self,
        a: NDArray[np.float64],
        T_to: NDArray[np.float64],
        dim: int,
        residual: bool,
        gate: NDArray[np.bool_] | None = None,
    ) -> tuple[NDArray[Any], NDArray[np.float64] | None]:
        """Project pose9 actions ``(..., 9)``; returns (sent actions, residuals or None).

        ``T_to`` is None for ``frame="tool"`` (the tool pose is projected as it is).
        """
        # Order (documented in the class docstring): the commanded tool position is clipped to
        # the workspace first, then the pose is projected, then the result is clipped again.
        # Projecting an out-of-workspace command first would move it along the manifold's
        # screw motions far from the demonstrations and the env's later position clip would
        # keep the rotation that came with it.
        a = a.copy()
        a[..., :3] = np.clip(a[..., :3], self._low[:3], self._high[:3])
        # Poses are rigid by construction (Gram-Schmidt pose9, validated T_to): skip re-checking.
        T_st = pose9_to_matrix(a)
        if T_to is None:
            proj, res = self.manifold.project_unchecked(T_st, dim, residual)
            sent = matrix_to_pose9(proj)
        else:
            proj, res = self.manifold.project_unchecked(object_pose(T_st, T_to), dim, residual)
            sent = matrix_to_pose9(self._gated(T_st, tool_pose(proj, T_to), gate))
        sent = np.clip(sent, self._low, self._high).astype(self.action_space.dtype)
        return sent, res

    # -- delta action mode

    def _compose(self, T_c: NDArray[np.float64], a: NDArray[np.float64]) -> NDArray[np.float64]:
        """The absolute command the env makes of delta ``a`` from its command ``T_c`` (the env's
        own composition, :func:`gromp_envs.core.controller.apply_twist_increment`)."""
        env = self.env.unwrapped
        return apply_twist_increment(T_c, a, env.delta_rot_scale, env.delta_pos_scale)

    def _delta_to(
        self, T_c: NDArray[np.float64], T_goal: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], bool]:
        """The delta action moving the command ``T_c`` to ``T_goal`` (scaled to fit [-1, 1])."""
        env = self.env.unwrapped
        w = so3_log(T_goal[:3, :3] @ T_c[:3, :3].T) / env.delta_rot_scale
        v = (T_goal[:3, 3] - T_c[:3, 3]) / env.delta_pos_scale
        clipped = False
        for part in (w, v):
            m = float(np.abs(part).max())
            if m > 1.0:
                part /= m
                clipped = True
        return np.concatenate([w, v]), clipped

    def _project_delta(
        self,
        a: NDArray[np.float64],
        T_c: NDArray[np.float64],
        T_to: NDArray[np.float64] | None,
        dim: int,
        residual: bool,
        gate: NDArray[np.bool_] | None = None,
    ) -> tuple[NDArray[Any], Any, NDArray[np.float64], NDArray[np.float64], bool]:
        """One delta action: (sent, residual, composed command, projected command, clipped)."""
        T_cmd = self._compose(T_c, np.clip(a, -1.0, 1.0))
        if T_to is None:
            proj, res = self.manifold.project_unchecked(T_cmd, dim, residual)
            T_star = proj
        else:
            proj, res = self.manifold.project_unchecked(object_pose(T_cmd, T_to), dim, residual)
            T_star = self._gated(T_cmd, tool_pose(proj, T_to), gate)
        delta, clipped = self._delta_to(T_c, T_star)
        return delta.astype(self.action_space.dtype), res, T_cmd, T_star, clipped

    def project_chunk(
        self, actions: ArrayLike, T_to: ArrayLike | None = None, dim: int | None = None
    ) -> NDArray[Any]:
        """Project a predicted action sequence at once.

        Absolute mode: ``(H, 9)`` (or any ``(..., 9)``) pose9 tool poses, projected batched.
        Delta mode: ``(H, 6)`` (or ``(6,)``) twist increments, composed one after the other from
        the env's current command, each projected, and each next one composed from the command
        the previous sent delta realises (what :meth:`step` would do if ``T_to`` stayed put and
        no workspace clip applied).

        Args:
            actions: the action sequence, as above.
            T_to: in-hand pose ``(4, 4)`` (or one per action, ``(..., 4, 4)``); default: the
                current one from the oracle / estimator, with the estimator's ``std_gate`` as
                :meth:`step` applies it (a ``T_to`` given here is used as it is, ungated).
                Ignored with ``frame="tool"``.
            dim: manifold dimension; default: the current episode's.

        Returns:
            The actions :meth:`step` would send, same shape, in the action space's dtype.

        Raises:
            ValueError: on a wrong shape, NaN/inf or an invalid ``T_to``.
            RuntimeError: without ``T_to`` before the first reset, or without ``dim`` before the
                bandit selected one.
        """
        delta = self.action_mode == "delta"
        a = self._validate_actions(actions, single=False, width=6 if delta else 9)
        gate = None
        if self.frame == "tool":
            T_to = None  # the tool pose is projected as it is
        elif T_to is None:
            T_to = self.current_T_to()
            gate = self._estimator_gate()
        else:
            T_to = check_rigid(T_to, name="T_to")
        if dim is None:
            if self._dim is None:
                raise RuntimeError("GrOMPWrapper: no dimension selected yet; call reset() first")
            dim = self._dim
        else:
            dim = TaskManifold.check_dim(dim)
        if not delta:
            return self._project(a, T_to, dim, residual=False, gate=gate)[0]
        if a.ndim > 2:
            raise ValueError(f"GrOMPWrapper: delta actions must be (H, 6) or (6,), got {a.shape}")
        seq = a.reshape(-1, 6)
        T_tos = None if T_to is None else np.broadcast_to(T_to, (len(seq), 4, 4))
        T_c = np.asarray(self.env.unwrapped.target_pose, dtype=np.float64)
        out = np.empty(seq.shape, dtype=self.action_space.dtype)
        for k, a_k in enumerate(seq):
            T_to_k = None if T_tos is None else T_tos[k]
            out[k] = self._project_delta(a_k, T_c, T_to_k, dim, residual=False, gate=gate)[0]
            T_c = self._compose(T_c, out[k].astype(np.float64))
        return out.reshape(a.shape)

    # ------------------------------------------------------------------ gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the inner env (and a stateful in-hand estimator); with a bandit, select this
        episode's dimension."""
        if self.bandit is not None and self._episode_open and self._steps > 0:
            warnings.warn(
                f"GrOMPWrapper: an episode of {self._steps} step(s) was reset before the env "
                "ended it, so the bandit did not learn from it; a TimeLimit belongs inside the "
                "wrapper (gym.make(..., max_episode_steps=N)), or call end_episode() first",
                UnrecordedEpisodeWarning,
                stacklevel=2,
            )
        obs, info = self.env.reset(seed=seed, options=options)
        reset_inhand = getattr(self.inhand, "reset", None)
        if callable(reset_inhand):
            reset_inhand()
        if self.bandit is not None:
            self._hold_bandit()
            # An episode left unfinished has no outcome: it is not recorded (select() then
            # keeps the running arm).
            self._dim = self.bandit.select()
        self._episode_open = True
        self._last_obs, self._last_info = obs, info
        self._held_T_to = self._held_gate = None
        self._steps = 0
        if not self._checked_residual:
            self._checked_residual = True
            warn_if_foreign(self.manifold, self._dim, info)
        info = dict(info)
        info["gromp"] = {"dim": self._dim}
        return obs, info

    def step(self, action: ArrayLike) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Project ``action`` onto the manifold and step the inner env with the result.

        Raises:
            ValueError: on a wrongly shaped / non-finite action, before anything is sent.
            RuntimeError: before the first :meth:`reset`.
        """
        delta = self.action_mode == "delta"
        a = self._validate_actions(action, single=True, width=6 if delta else 9)
        if self._last_info is None:
            raise RuntimeError("GrOMPWrapper: call reset() before step() / project_chunk()")
        T_to, gate = self._read_inhand()
        self._steps += 1
        dim = self._dim
        extra: dict[str, Any] = {}
        if delta:
            T_c = np.asarray(self.env.unwrapped.target_pose, dtype=np.float64)
            sent, residual, T_cmd, T_star, clipped = self._project_delta(
                a, T_c, T_to, dim, residual=True, gate=gate
            )
            extra = {
                "raw_pose": matrix_to_pose9(T_cmd),
                "projected_pose": matrix_to_pose9(T_star),
                "clipped": clipped,
            }
        else:
            sent, residual = self._project(a, T_to, dim, residual=True, gate=gate)
        obs, reward, terminated, truncated, info = self.env.step(sent)
        self._last_obs, self._last_info = obs, info
        info = dict(info)
        info["gromp"] = {
            "dim": dim,
            "raw_action": a,
            "projected_action": sent.copy(),
            "residual": float(residual),
            **extra,
        }
        if (terminated or truncated) and self._episode_open:
            if self.bandit is not None and "is_success" not in info:
                raise ValueError("GrOMPWrapper with a bandit needs info['is_success'] from the env")
            self.end_episode(bool(info.get("is_success", False)))
        return obs, reward, terminated, truncated, info

    def _hold_bandit(self) -> None:
        """Take the bandit for this wrapper's next episode; refuse one that another live
        wrapper is running an episode with (its outcome would be recorded against this one's
        selection, or ``record()`` called twice)."""
        ref = _BANDIT_HOLDERS.get(self.bandit)
        other = ref() if ref is not None else None
        if (
            other is not None
            and other is not self
            and other._episode_open
            and other.bandit is self.bandit
        ):
            raise RuntimeError(
                "this ManifoldBandit is running an episode of another GrOMPWrapper: a "
                "bandit learns from one episode at a time. Give each env its own bandit "
                "(copy.deepcopy(bandit), or build the envs from one wrapper's env.spec, "
                "which copies it), or end the other episode first (end_episode())"
            )
        _BANDIT_HOLDERS[self.bandit] = weakref.ref(self)

    def close(self) -> None:
        """Close the inner env; an open episode ends unrecorded (its bandit is free again)."""
        self._episode_open = False
        super().close()

    def end_episode(self, success: bool | None = None) -> None:
        """End the running episode and give the bandit its outcome: ``success``, or when
        ``None`` the env's judge ``check_success()`` on the current state (an env without one:
        the last step's ``info["is_success"]``). :meth:`step` calls it when the inner env ends
        an episode; call it yourself when something outside the wrapper ends one (an outer
        ``TimeLimit``, your own step budget). A second call is a no-op."""
        if not self._episode_open:
            return
        self._episode_open = False
        if self.bandit is not None:
            if success is None:
                judge = getattr(self.env.unwrapped, "check_success", None)
                last = self._last_info or {}
                success = judge() if callable(judge) else last.get("is_success", False)
            self.bandit.record(bool(success))

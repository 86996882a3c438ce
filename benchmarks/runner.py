"""The one episode loop every study runs: reset with a seed, act until the episode ends, judge.

Every benchmark that rolls a policy out (the sweep's trials, the Diffusion Policy quality study,
the in-hand-estimate study, the projection study, the expert table, the refactor guard) calls
:func:`run_episode` and records what it needs through its hooks, so the details that decide an
outcome are written once:

* the order of seeding: ``prepare()`` (the caller's own seeding: torch, the policy's sampling
  noise) runs *before* ``env.reset(seed=seed)``, ``on_reset(obs, info)`` (a scripted actor's
  ``reset(seed=...)``, a first video frame) right after it;
* the horizon: the env's own time limit, or ``max_steps`` if that comes first;
* the judge: after the policy horizon the task's one success test,
  ``env.unwrapped.check_success()``, on the final state (an episode that ended on success
  keeps it: the step's ``info["is_success"]`` is that same judge on that same state);
  ``judge=False`` keeps the last step's ``info["is_success"]`` instead, the success *at
  termination* (a demonstration must end on success to count).

An actor is any callable ``act(obs, info, first) -> action``; :func:`predict_actor` adapts an
SB3-style ``predict``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Episode", "predict_actor", "run_episode"]

#: ``act(obs, info, first) -> action``.
Actor = Callable[[Any, dict, bool], Any]


@dataclass
class Episode:
    """What one episode produced.

    Attributes:
        seed: the env's reset seed.
        success: the judge's verdict (see the module docstring).
        steps: env steps taken.
        object_lost: whether any step reported ``info["object_lost"]``.
        terminated, truncated: how the loop ended (both false when ``max_steps`` stopped it).
        obs, info: the last observation and ``info``.
    """

    seed: int
    success: bool
    steps: int
    object_lost: bool
    terminated: bool
    truncated: bool
    obs: Any = field(repr=False, default=None)
    info: dict = field(repr=False, default_factory=dict)


def predict_actor(policy: Any, **predict_kwargs: Any) -> Actor:
    """An SB3-style ``policy.predict(obs, **kw) -> (action, state)`` as an actor."""

    def act(obs: Any, info: dict, first: bool) -> Any:
        return policy.predict(obs, **predict_kwargs)[0]

    return act


def run_episode(
    env: Any,
    act: Actor,
    seed: int,
    *,
    prepare: Callable[[], None] | None = None,
    on_reset: Callable[[Any, dict], None] | None = None,
    on_step: Callable[..., None] | None = None,
    max_steps: int | None = None,
    judge: bool = True,
) -> Episode:
    """Run one episode of ``act`` in ``env`` from ``env.reset(seed=seed)``.

    Args:
        env: a Gymnasium env (wrapped or not) of a GrOMP task.
        act: ``act(obs, info, first) -> action`` (``first`` on the episode's first step).
        seed: the reset seed.
        prepare: called before the reset (seed torch, the policy's noise, reset a policy).
        on_reset: ``on_reset(obs, info)`` right after the reset.
        on_step: ``on_step(action, obs, reward, terminated, truncated, info)`` after every
            step.
        max_steps: stop after this many steps even if the env's time limit is further.
        judge: judge by ``env.unwrapped.check_success()`` after the horizon (default), or keep
            the last step's ``info["is_success"]`` (success at termination).

    Returns:
        The :class:`Episode`.
    """
    if prepare is not None:
        prepare()
    obs, info = env.reset(seed=seed)
    if on_reset is not None:
        on_reset(obs, info)
    steps, lost, first = 0, False, True
    terminated = truncated = False
    while not (terminated or truncated) and (max_steps is None or steps < max_steps):
        action = act(obs, info, first)
        first = False
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        lost = lost or bool(info.get("object_lost", False))
        if on_step is not None:
            on_step(action, obs, reward, terminated, truncated, info)
    if judge:
        success = bool(env.unwrapped.check_success())
    else:
        success = bool(info.get("is_success", False))
    return Episode(seed, success, steps, lost, bool(terminated), bool(truncated), obs, info)

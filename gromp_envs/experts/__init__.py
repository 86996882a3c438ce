"""Scripted experts that generate the demonstrations (one per task).

Every expert follows the project's policy API (``predict(obs, state=None, episode_start=None,
deterministic=False) -> (action, state)`` and ``reset(seed=None)``), reads privileged state from
the env it is bound to, and plans the grasped object's path (see
:mod:`gromp_envs.experts.base`). :func:`make_expert` picks the right one for an env.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

from gromp_envs.experts.base import STYLES, ObjectPathExpert, Waypoint
from gromp_envs.tasks.registry import TASKS


class _ExpertTable(Mapping[str, str]):
    """Live ``env id -> "module:Class"`` view of the registry's experts."""

    def _by_id(self) -> dict[str, str]:
        return {t.env_id: t.expert for t in TASKS.values()}

    def __getitem__(self, env_id: str) -> str:
        return self._by_id()[env_id]

    def __iter__(self) -> Iterator[str]:
        return iter(self._by_id())

    def __len__(self) -> int:
        return len(TASKS)

    def __repr__(self) -> str:
        return repr(self._by_id())


#: Env id -> "module:Class" of its expert (derived from :mod:`gromp_envs.tasks.registry`).
EXPERTS: Mapping[str, str] = _ExpertTable()


def make_expert(env: Any, style: str = "clean", **kwargs: Any) -> ObjectPathExpert:
    """The scripted expert for ``env`` (chosen by ``env.spec.id``), bound to it.

    Args:
        env: An env made with ``gym.make`` (possibly wrapped), in absolute action mode.
        style: ``"clean"`` (default: lines the part up without touching the fixed part first)
            or ``"kinesthetic"`` (touches, presses until the grasp slips, pushes along the fixed
            part and corrects, as a person guiding the arm by hand); see
            :mod:`gromp_envs.experts.base`.
        **kwargs: Passed to the expert class.

    Raises:
        ValueError: the env has no spec, no expert is registered for its id, or ``style`` is
            not one of :data:`~gromp_envs.experts.base.STYLES`.
    """
    if style not in STYLES:
        raise ValueError(f"style must be one of {STYLES}, got {style!r}")
    spec = getattr(env, "spec", None) or getattr(getattr(env, "unwrapped", None), "spec", None)
    if spec is None:
        raise ValueError("make_expert needs an env created with gym.make (it has no spec)")
    if spec.id not in EXPERTS:
        raise ValueError(f"no scripted expert for {spec.id!r}; known: {sorted(EXPERTS)}")
    task = next(t for t in TASKS.values() if t.env_id == spec.id)
    return task.expert_class()(env, style=style, **kwargs)


__all__ = ["EXPERTS", "STYLES", "ObjectPathExpert", "Waypoint", "make_expert"]

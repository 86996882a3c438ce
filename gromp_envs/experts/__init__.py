"""Scripted experts that generate the demonstrations (one per task).

Every expert follows the project's policy API (``predict(obs, state=None, episode_start=None,
deterministic=False) -> (action, state)`` and ``reset(seed=None)``), reads privileged state from
the env it is bound to, and plans the grasped object's path (see
:mod:`gromp_envs.experts.base`). :func:`make_expert` picks the right one for an env.
"""

from __future__ import annotations

import importlib
from typing import Any

from gromp_envs.experts.base import STYLES, ObjectPathExpert, Waypoint

#: Env id -> "module:Class" of its expert.
EXPERTS: dict[str, str] = {
    "gromp_envs/PegInsertion-v0": "gromp_envs.experts.peg_insertion:PegInsertionExpert",
    "gromp_envs/NutThreading-v0": "gromp_envs.experts.nut_threading:NutThreadingExpert",
    "gromp_envs/USBInsertion-v0": "gromp_envs.experts.usb_insertion:USBInsertionExpert",
    "gromp_envs/BatteryCover-v0": "gromp_envs.experts.battery_cover:BatteryCoverExpert",
}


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
    module, cls = EXPERTS[spec.id].split(":")
    return getattr(importlib.import_module(module), cls)(env, style=style, **kwargs)


__all__ = ["EXPERTS", "STYLES", "ObjectPathExpert", "Waypoint", "make_expert"]

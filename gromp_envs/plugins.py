"""Tasks, manifold variants and studies from other installed packages (entry points).

A registration made by calling :func:`gromp_envs.register_task` (or
:func:`~gromp_policies.manifold_variants.register_variant`,
:func:`~benchmarks.study_kernel.register_study`) lives in the process that made it: a command
line (``gromp-collect --task``, ``gromp-sweep --tasks``) does not know it, and neither do the
worker processes a sweep spawns. A package that declares an entry point is loaded wherever the
registry is, as Gymnasium loads its ``gymnasium.envs`` plugins::

    # pyproject.toml of your package
    [project.entry-points."gromp_gym.tasks"]
    loose-peg = "mypkg.tasks"                 # a module whose import registers its tasks
    [project.entry-points."gromp_gym.variants"]
    my-variant = "mypkg.manifolds:register"   # or a function called with no arguments

Groups: :data:`TASK_GROUP` (loaded when :mod:`gromp_envs` is imported), :data:`VARIANT_GROUP`
(when :mod:`gromp_policies.manifold_variants` is) and :data:`STUDY_GROUP` (when the study
registry is first read). A plugin that fails to load is reported with a :class:`PluginWarning`
naming it and skipped; the built-in registrations never depend on one.
"""

from __future__ import annotations

import warnings
from importlib.metadata import entry_points

__all__ = ["STUDY_GROUP", "TASK_GROUP", "VARIANT_GROUP", "PluginWarning", "load_plugins"]

#: Entry-point group of packages that register tasks (:func:`gromp_envs.register_task`).
TASK_GROUP = "gromp_gym.tasks"
#: Entry-point group of packages that register manifold variants.
VARIANT_GROUP = "gromp_gym.variants"
#: Entry-point group of packages that register benchmark studies.
STUDY_GROUP = "gromp_gym.studies"

_LOADED: dict[str, list[str]] = {}


class PluginWarning(UserWarning):
    """A plugin entry point failed to load; it was skipped."""


def load_plugins(group: str) -> list[str]:
    """Load every entry point of ``group`` once per process; returns the names loaded.

    An entry point's object is imported (a module registers on import); if it is callable
    (a function, not a class), it is called with no arguments. Later calls return the first
    call's names without loading anything again.

    Args:
        group: the entry-point group (:data:`TASK_GROUP`, :data:`VARIANT_GROUP`,
            :data:`STUDY_GROUP`).

    Warns:
        PluginWarning: for each entry point that raised while loading or registering (the
            message names it, its target and the error); it is skipped.
    """
    if group in _LOADED:
        return list(_LOADED[group])
    loaded: list[str] = []
    _LOADED[group] = loaded
    for ep in sorted(entry_points(group=group), key=lambda e: e.name):
        try:
            obj = ep.load()
            if callable(obj) and not isinstance(obj, type):
                obj()
        except Exception as err:  # a broken plugin must not break the package
            warnings.warn(
                f"{group} plugin {ep.name!r} ({ep.value}) failed to load and was skipped: "
                f"{type(err).__name__}: {err}",
                PluginWarning,
                stacklevel=2,
            )
            continue
        loaded.append(ep.name)
    return list(loaded)

"""The registry of task-manifold variants: a new variant is a class and one registration.

Each variant of :meth:`gromp_policies.manifold.TaskManifold.fit` is one
:class:`ManifoldVariant`: its name, the class that fits and projects it (``"module:Class"``,
imported on first use), where its tangent space is anchored, whether the tube projection
applies to it and which fit options of its own it takes. ``TaskManifold.fit``, ``load``, the
benchmarks' arm table and every ``--variant`` choice read :data:`VARIANTS`; no other code lists
the variants.

Adding a variant: subclass :class:`~gromp_policies.manifold.TaskManifold` (override
``_fit_core`` and, if it projects differently, ``project``), then::

    from gromp_policies.manifold_variants import ManifoldVariant, register_variant

    register_variant(ManifoldVariant("mine", "mypkg.manifolds:MyManifold", options=("k",)))
    TaskManifold.fit(demos, variant="mine", variant_options={"k": 3})
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = [
    "BUILTIN_VARIANTS",
    "VARIANTS",
    "ManifoldVariant",
    "get_variant",
    "register_variant",
    "unregister_variant",
    "variant_names",
]


@dataclass(frozen=True)
class ManifoldVariant:
    """One task-manifold variant.

    Attributes:
        name: the ``variant=`` name (``"goal"``).
        manifold_class: ``"module:Class"`` of its :class:`~gromp_policies.manifold.TaskManifold`
            (sub)class.
        anchor: where the tangent space sits for the core PGA: ``"mean"`` (the Karcher mean of
            every pose, the paper) or ``"goal"`` (the mean of the assembled poses); a class of
            its own may ignore it.
        tube: whether ``projection="tube"`` applies (one set of PGA axes).
        options: names of the fit options of its own (``variant_options`` keys).
        summary: one line for tables and ``--help``.
    """

    name: str
    manifold_class: str
    anchor: str = "goal"
    tube: bool = True
    options: tuple[str, ...] = ()
    summary: str = ""

    def __post_init__(self) -> None:
        if not self.name or not isinstance(self.name, str):
            raise ValueError(f"a variant needs a name, got {self.name!r}")
        if self.anchor not in ("mean", "goal"):
            raise ValueError(f"anchor must be 'mean' or 'goal', got {self.anchor!r}")
        if ":" not in self.manifold_class:
            raise ValueError(f"manifold_class must be 'module:Class', got {self.manifold_class!r}")
        object.__setattr__(self, "options", tuple(self.options))

    def load_class(self) -> type:
        """Import and return the variant's manifold class."""
        module, attr = self.manifold_class.split(":")
        return getattr(importlib.import_module(module), attr)

    def check_options(self, options: Mapping[str, Any]) -> dict[str, Any]:
        """``options`` as a dict, refusing keys this variant does not take (naming them)."""
        unknown = sorted(set(options) - set(self.options))
        if unknown:
            allowed = list(self.options) or "none"
            raise ValueError(
                f"{', '.join(unknown)} applies to another variant, not {self.name!r} (its "
                f"options: {allowed})"
            )
        return dict(options)


#: The built-in variants, the paper's first.
BUILTIN_VARIANTS: tuple[ManifoldVariant, ...] = (
    ManifoldVariant(
        "paper",
        "gromp_policies.manifold:TaskManifold",
        anchor="mean",
        summary="PGA at the Karcher mean of every demonstrated pose (the paper)",
    ),
    ManifoldVariant(
        "goal",
        "gromp_policies.manifold:TaskManifold",
        anchor="goal",
        summary="the same PGA anchored at the demonstrations' assembled pose",
    ),
    ManifoldVariant(
        "phase",
        "gromp_policies.manifold_phase:PhaseManifold",
        anchor="goal",
        tube=False,
        options=("n_phases",),
        summary="goal-anchored PGA per phase of progress, blended between phases",
    ),
)

_REGISTRY: dict[str, ManifoldVariant] = {}


def register_variant(spec: ManifoldVariant) -> ManifoldVariant:
    """Add ``spec``; the same spec again is a no-op, another one under a taken name is refused."""
    if not isinstance(spec, ManifoldVariant):
        raise TypeError(f"spec must be a ManifoldVariant, got {type(spec).__name__}")
    other = _REGISTRY.get(spec.name)
    if other is not None and other != spec:
        raise ValueError(f"a manifold variant named {spec.name!r} is already registered")
    _REGISTRY[spec.name] = spec
    return spec


def unregister_variant(name: str) -> None:
    """Remove a variant added with :func:`register_variant` (the built-in ones stay)."""
    if name in VARIANTS:
        raise ValueError(f"{name!r} is a built-in manifold variant")
    _REGISTRY.pop(name, None)


for _spec in BUILTIN_VARIANTS:
    register_variant(_spec)

#: Names of the built-in variants (:func:`variant_names` lists the registered ones).
VARIANTS: tuple[str, ...] = tuple(s.name for s in BUILTIN_VARIANTS)


def _load_plugin_variants() -> None:
    """Variants of installed packages (entry-point group ``gromp_gym.variants``)."""
    from gromp_envs.plugins import VARIANT_GROUP, load_plugins

    load_plugins(VARIANT_GROUP)


def variant_names() -> tuple[str, ...]:
    """Every registered variant's name, in registration order."""
    return tuple(_REGISTRY)


def get_variant(name: Any) -> ManifoldVariant:
    """The registered variant ``name``.

    Raises:
        ValueError: naming the registered variants, for an unknown name.
    """
    if not isinstance(name, str) or name not in _REGISTRY:
        raise ValueError(f"unknown manifold variant {name!r}; choose from {list(_REGISTRY)}")
    return _REGISTRY[name]


_load_plugin_variants()

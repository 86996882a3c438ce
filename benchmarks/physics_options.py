"""Physics settings to try without editing the package: env keywords and MuJoCo solver options.

``--physics NAME=VALUE ...`` on :mod:`benchmarks.physics_audit` and :mod:`benchmarks.throughput`
measures a candidate physics against the audit's targets and for its speed, e.g.::

    python -m benchmarks.throughput --tasks peg --clock cpu --physics noslip_iterations=5
    python -m benchmarks.physics_audit --tasks peg --physics timestep=0.002

A name of a scalar :class:`mujoco.MjOption` field (``noslip_iterations``, ``noslip_tolerance``,
``iterations``, ``ls_iterations``, ``tolerance``, ``impratio``, ...) is set on the compiled model
after the env is made; ``timestep`` and every other name are keywords of ``gym.make`` (the
env's ``timestep`` keyword also sets its substeps per control step). The registered physics is
what the committed tables were measured on; a candidate changes every rollout, so it becomes a
default only with the tables re-measured on it.
"""

from __future__ import annotations

import ast
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco

#: Scalar fields of :class:`mujoco.MjOption` that a candidate may set on the model
#: (``timestep`` goes through the env, which derives its substeps from it).
MJ_OPTIONS: tuple[str, ...] = (
    "ccd_iterations",
    "ccd_tolerance",
    "impratio",
    "iterations",
    "ls_iterations",
    "ls_tolerance",
    "noslip_iterations",
    "noslip_tolerance",
    "tolerance",
)


@dataclass(frozen=True)
class PhysicsOptions:
    """A candidate physics: ``env`` keywords of ``gym.make`` and MuJoCo ``option`` fields."""

    env: dict[str, Any] = field(default_factory=dict)
    option: dict[str, Any] = field(default_factory=dict)

    def label(self) -> str:
        """``name=value`` of every setting (``registered`` for none)."""
        items = {**self.env, **self.option}
        return " ".join(f"{k}={v}" for k, v in sorted(items.items())) or "registered"

    def make(self, env_id: str, **kwargs: Any) -> Any:
        """``gym.make(env_id, **kwargs)`` with this candidate's settings applied.

        Raises:
            ValueError: an env keyword value the env refuses or an option value MuJoCo does
                not accept (the message names it).
        """
        import gymnasium as gym

        import gromp_envs  # noqa: F401 (registers the ids)

        try:
            env = gym.make(env_id, **kwargs, **self.env)
        except TypeError as e:
            if not self.env:
                raise
            raise ValueError(
                f"physics {self.label()}: {str(e).split(' was raised from ')[0]}"
            ) from None
        opt = env.unwrapped.model.opt
        for name, value in self.option.items():
            kind = type(getattr(opt, name))
            try:
                setattr(opt, name, kind(value))
            except (TypeError, ValueError) as e:
                env.close()
                raise ValueError(f"physics option {name}={value!r}: {e}") from None
        return env

    def check(self, env_id: str, **kwargs: Any) -> None:
        """Build and close one env with these settings, so that a bad value fails before a
        long run starts.

        Raises:
            ValueError: as :meth:`make`.
        """
        self.make(env_id, **kwargs).close()


def parse_physics(assignments: Sequence[str] | None) -> PhysicsOptions:
    """``NAME=VALUE`` strings as a :class:`PhysicsOptions` (values read as Python literals).

    Raises:
        ValueError: an entry without ``=``, an empty name, a value that is not a number,
            string or bool, a name given twice, or a non-scalar MuJoCo option (``gravity``,
            ``cone``, ...) that this tool does not set.
    """
    env: dict[str, Any] = {}
    option: dict[str, Any] = {}
    scalar_fields = set(MJ_OPTIONS)
    other_fields = {n for n in dir(mujoco.MjOption()) if not n.startswith("_")} - scalar_fields
    for text in assignments or ():
        name, sep, raw = str(text).partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"--physics takes NAME=VALUE, got {text!r}")
        try:
            value = ast.literal_eval(raw.strip())
        except (ValueError, SyntaxError):
            value = raw.strip()
        if not isinstance(value, (int, float, str, bool)):
            raise ValueError(f"--physics {name}: a number, string or bool, got {raw!r}")
        if name in env or name in option:
            raise ValueError(f"--physics {name} given twice")
        if name in scalar_fields:
            if isinstance(value, (str, bool)):
                raise ValueError(f"--physics {name}: MuJoCo option needs a number, got {raw!r}")
            option[name] = value
        elif name in other_fields and name != "timestep":
            raise ValueError(
                f"--physics {name}: not one of the scalar MuJoCo options this tool sets "
                f"({', '.join(MJ_OPTIONS)}); edit the task's XML for it"
            )
        else:
            known = _env_keywords()
            if name not in known:
                raise ValueError(
                    f"--physics {name}: neither a scalar MuJoCo option ({', '.join(MJ_OPTIONS)}) "
                    "nor a keyword of the registered envs (each env's docstring lists them)"
                )
            env[name] = value
    return PhysicsOptions(env, option)


def _env_keywords() -> set[str]:
    """The ``gym.make`` keywords of every registered GrOMP env."""
    import importlib

    from gromp_envs.tasks.registry import TASKS

    names: set[str] = set()
    for spec in TASKS.values():
        module, _, cls = spec.entry_point.partition(":")
        names.update(getattr(importlib.import_module(module), cls)._keyword_names())
    return names

"""The task registry: every task is one :class:`TaskSpec`, and everything else derives from it.

Gymnasium registration (``import gromp_envs``), the dataset schema
(:data:`gromp_envs.data.TASKS`, :func:`gromp_envs.data.get_task`), the expert lookup
(:func:`gromp_envs.experts.make_expert`), the benchmarks' task tables and every ``--task`` /
``--tasks`` CLI choice read :data:`TASKS`; no other file lists the tasks. The built-in specs
below sit in this module next to the task modules (``gromp_envs/tasks/<task>.py``) rather than
inside them so that ``import gromp_envs`` and the dataset tools stay light (a task module
imports MuJoCo and the compiled tactile kernels; a spec names it by ``"module:Class"`` only).

Adding a task: write its env module and its expert, then add one ``TaskSpec`` line to
:data:`BUILTIN` (or call :func:`register_task` from your own package); see
``docs/ADDING_A_TASK.md``. Registration order is part of behaviour: some benchmarks derive
per-task seeds from :func:`task_index`, so new tasks go at the end.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

#: Episode limit ``gym.make`` applies unless a spec says otherwise.
DEFAULT_MAX_EPISODE_STEPS = 256


@dataclass(frozen=True)
class TaskSpec:
    """One assembly task.

    Attributes:
        name: short name used on the command line and in results (``"peg"``).
        env_id: Gymnasium id (``"gromp_envs/PegInsertion-v1"``).
        slug: dataset slug (``"peg-insertion"``: ``gromp/peg-insertion/expert-v0``).
        entry_point: ``"module:Class"`` of the env (a :class:`gromp_envs.core.base.GrompEnv`).
        expert: ``"module:Class"`` of its scripted expert (an
            :class:`gromp_envs.experts.base.ObjectPathExpert`).
        clearance: the fit's tightest clearance (m); the tolerance of the manifold coverage
            tables in :mod:`benchmarks.projection_study`.
        judge: one-line description of the success test (precondition, then primitive).
        max_episode_steps: episode limit of ``gym.make``.
        inhand_spin: whether the tactile in-hand estimator of this task also estimates the
            part's spin about the tool z axis (a fourth coordinate): the nut, which the
            thread's torque turns in the grasp by 10-16 deg per demonstration.
    """

    name: str
    env_id: str
    slug: str
    entry_point: str
    expert: str
    clearance: float
    judge: str = ""
    max_episode_steps: int = DEFAULT_MAX_EPISODE_STEPS
    inhand_spin: bool = False

    def inhand_options(self) -> dict[str, Any]:
        """Keywords of ``gromp_policies.inhand.IHPConfig`` this task's estimator needs."""
        return {"spin": True} if self.inhand_spin else {}

    def dataset_id(self, tactile_rgb: bool = False, version: int = 0, rung: str = "ideal") -> str:
        """Default Minari dataset id, e.g. ``gromp/peg-insertion/expert-v0``; a realism rung
        other than ``ideal`` is in it (``expert-lab-v0``), so it never meets the ideal one."""
        kind = "expert-rgb" if tactile_rgb else "expert"
        tail = "" if rung == "ideal" else f"-{rung}"
        return f"gromp/{self.slug}/{kind}{tail}-v{version}"

    def inhand_relpath(self, version: int = 0, rung: str = "ideal") -> str:
        """Default in-hand dataset file, relative to the datasets root (``<slug>-lab-v0.npz``
        at a rung other than ``ideal``)."""
        tail = "" if rung == "ideal" else f"-{rung}"
        return f"gromp/inhand/{self.slug}{tail}-v{version}.npz"

    def env_class(self) -> type:
        """Import and return the env class (imports MuJoCo)."""
        return _load(self.entry_point)

    def expert_class(self) -> type:
        """Import and return the expert class."""
        return _load(self.expert)


def _load(target: str) -> Any:
    import importlib

    module, attr = target.split(":")
    return getattr(importlib.import_module(module), attr)


#: The built-in tasks, in registration order (one line each).
BUILTIN: tuple[TaskSpec, ...] = (
    TaskSpec(
        "peg",
        "gromp_envs/PegInsertion-v1",
        "peg-insertion",
        "gromp_envs.tasks.peg_insertion:PegInsertionEnv",
        "gromp_envs.experts.peg_insertion:PegInsertionExpert",
        clearance=2.5e-4,
        judge="peg tip >= 2 mm in the bore within 1 mm of its axis; then, released, the peg "
        "drops to the bottom",
    ),
    TaskSpec(
        "nut",
        "gromp_envs/NutThreading-v1",
        "nut-threading",
        "gromp_envs.tasks.nut_threading:NutThreadingEnv",
        "gromp_envs.experts.nut_threading:NutThreadingExpert",
        clearance=1.5e-4,
        judge="nut on the thread >= 2 pitches, radial < 0.5 mm, tilt < 3 deg; then, released "
        "and backed off, the thread holds it against a lift force",
        inhand_spin=True,
    ),
    TaskSpec(
        "usb",
        "gromp_envs/USBInsertion-v1",
        "usb-insertion",
        "gromp_envs.tasks.usb_insertion:USBInsertionEnv",
        "gromp_envs.experts.usb_insertion:USBInsertionExpert",
        clearance=1.5e-4,
        judge="plug >= 7 mm inside, lateral < 1 mm, tilt < 4 deg; then a guarded push of <= 5 mm "
        "(+1 mm overtravel) mates it",
    ),
    TaskSpec(
        "battery",
        "gromp_envs/BatteryCover-v1",
        "battery-cover",
        "gromp_envs.tasks.battery_cover:BatteryCoverEnv",
        "gromp_envs.experts.battery_cover:BatteryCoverExpert",
        clearance=2.0e-4,
        judge="cover on the rails within 5 mm of its seat; then a guarded slide of <= 5 mm "
        "(+1 mm overtravel) seats and latches it",
    ),
)

#: Short name -> spec of every registered task, in registration order.
TASKS: dict[str, TaskSpec] = {}


def register_task(spec: TaskSpec) -> TaskSpec:
    """Add ``spec`` to :data:`TASKS` and register its env id with Gymnasium.

    Registering the same spec again is a no-op; a different spec under a name, env id or slug
    already taken raises ``ValueError``.
    """
    from gymnasium.envs.registration import register, registry

    if not isinstance(spec, TaskSpec):
        raise TypeError(f"spec must be a TaskSpec, got {type(spec).__name__}")
    for other in TASKS.values():
        if other == spec:
            return spec
        clash = [f for f in ("name", "env_id", "slug") if getattr(other, f) == getattr(spec, f)]
        if clash:
            raise ValueError(f"task {spec.name!r} reuses the {', '.join(clash)} of {other!r}")
    if spec.env_id not in registry:
        register(
            id=spec.env_id,
            entry_point=spec.entry_point,
            max_episode_steps=spec.max_episode_steps,
        )
    TASKS[spec.name] = spec
    return spec


def unregister_task(name: str) -> None:
    """Remove task ``name`` from :data:`TASKS` and from Gymnasium's registry (for tests)."""
    from gymnasium.envs.registration import registry

    spec = TASKS.pop(name)
    registry.pop(spec.env_id, None)


def get_task(name: str) -> TaskSpec:
    """Look a task up by short name (``peg``), slug (``peg-insertion``) or env id."""
    for task in TASKS.values():
        if name in (task.name, task.slug, task.env_id):
            return task
    raise ValueError(f"unknown task {name!r}; expected one of {sorted(TASKS)}")


def task_index(name: str) -> int:
    """Registration position of task ``name`` (seed derivations use it)."""
    return list(TASKS).index(get_task(name).name)


def task_names() -> tuple[str, ...]:
    """Short names of the registered tasks, in registration order."""
    return tuple(TASKS)


V = TypeVar("V")


class TaskTable(Mapping[str, V], Generic[V]):
    """A read-only, live ``name -> field`` view of :data:`TASKS` (tasks registered later show)."""

    def __init__(self, field: Callable[[TaskSpec], V]) -> None:
        self._field = field

    def __getitem__(self, name: str) -> V:
        return self._field(TASKS[name])

    def __iter__(self) -> Iterator[str]:
        return iter(list(TASKS))

    def __len__(self) -> int:
        return len(TASKS)

    def __repr__(self) -> str:
        return repr(dict(self))


for _spec in BUILTIN:
    register_task(_spec)
del _spec

__all__ = [
    "BUILTIN",
    "DEFAULT_MAX_EPISODE_STEPS",
    "TASKS",
    "TaskSpec",
    "TaskTable",
    "get_task",
    "register_task",
    "task_index",
    "task_names",
    "unregister_task",
]

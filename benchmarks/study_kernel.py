"""The experiment kernel of the studies: a registry, one result store, one identity check.

A study is three functions over a frozen-dataclass configuration (a preset):

- ``plan(config) -> list[Unit]``: the units of work, each with a stable ``key() -> str`` (e.g.
  one seeded episode of one arm on one task);
- ``run_unit(unit, config) -> dict``: run one unit (through :func:`benchmarks.runner.run_episode`
  when it is an episode) and return a JSON-serialisable row;
- ``report(config, rows) -> str``: the tables, from the rows of every unit of the plan.

plus an ``identity(config) -> dict`` of what a row depends on besides its key (seed, horizon,
judge version, the envs' ``physics_digest``, ...). :func:`run_study` runs a registered study
into an output folder: it checks the identity against the folder's ``identity.json``
(:func:`check_identity`: a folder of another identity is refused, naming what changed), runs
only the units missing from its :class:`ResultStore` (``rows.jsonl``, append-only, so a killed
run resumes where it stopped; optionally over worker processes), and writes ``tables.md``.
``python -m benchmarks.study NAME --out DIR [--set FIELD=VALUE ...]`` is the command line.

Adding a study takes three steps (``tests/test_study_kernel.py`` does them):

1. a frozen dataclass of its settings (the preset, with its defaults);
2. ``plan``, ``run_unit`` and ``report`` (and ``identity`` if rows depend on more than their
   keys);
3. ``register_study(Study(name, description, config_cls, plan, run_unit, report, identity))``
   in a module that :data:`STUDY_MODULES` lists (or that the caller imports).

The projection study and the bandit protocol keep their rollouts in a :class:`ResultStore` (as
``RolloutStore``) behind the same identity check; the sweep has its own per-cell store
(``benchmarks.sweep_store``) because its cells are trained policies, not rows, and checks its
``config.json`` and ``data.json`` with the same :func:`check_identity`.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from gromp_envs.atomic_files import atomic_write_json, read_json

__all__ = [
    "STUDIES",
    "STUDY_MODULES",
    "ArmTrial",
    "ResultStore",
    "Study",
    "StudyRun",
    "Unit",
    "check_identity",
    "describe_changes",
    "get_study",
    "register_study",
    "run_study",
    "study_names",
]


class Unit(Protocol):
    """A unit of a study's plan: anything with a stable string key."""

    def key(self) -> str: ...


@dataclass(frozen=True)
class ArmTrial:
    """The common unit: trial ``trial`` (an index into the study's seeds) of arm ``arm``."""

    trial: int
    arm: str

    def key(self) -> str:
        return f"{self.arm}/{self.trial}"

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ArmTrial:
        """The unit of ``dataclasses.asdict(unit)`` (a :class:`Study`'s ``unit_from_dict``)."""
        return cls(int(d["trial"]), str(d["arm"]))


@dataclass(frozen=True)
class Study:
    """A registered study (see the module docstring).

    Attributes:
        name: Registry name (``python -m benchmarks.study NAME``).
        description: One line for ``--list``.
        config_cls: The frozen dataclass of its settings; ``config_cls()`` is the default preset.
        plan: ``config -> units``.
        run_unit: ``(unit, config) -> row`` (a JSON-serialisable dict).
        report: ``(config, rows) -> text``, ``rows`` in plan order.
        identity: ``config -> dict`` of what a row depends on besides its key.
        unit_from_dict: rebuilds a unit in a worker process (``dataclasses.asdict`` of a unit of
            the plan -> the unit); needed only with ``workers > 1``.
        merge: identity entries that are dicts which may grow between runs (per-task
            fingerprints: a folder may gain a task, its recorded tasks must agree), see
            :func:`check_identity`.
    """

    name: str
    description: str
    config_cls: type
    plan: Callable[[Any], Sequence[Unit]]
    run_unit: Callable[[Any, Any], dict[str, Any]]
    report: Callable[[Any, list[dict[str, Any]]], str]
    identity: Callable[[Any], dict[str, Any]] = field(default=lambda config: {})
    unit_from_dict: Callable[[dict[str, Any]], Unit] | None = None
    merge: tuple[str, ...] = ()


#: The registered studies, by name.
STUDIES: dict[str, Study] = {}
#: Modules imported on first use of the registry: each registers its studies.
STUDY_MODULES: tuple[str, ...] = (
    "benchmarks.experts",
    "benchmarks.inhand_vs_oracle",
    "benchmarks.inhand_closed_loop",
)


def register_study(study: Study) -> Study:
    """Add ``study`` to the registry (returns it).

    Raises:
        ValueError: a name already taken by another study, or a ``config_cls`` that is not a
            dataclass.
    """
    if not dataclasses.is_dataclass(study.config_cls):
        raise ValueError(f"study {study.name!r}: config_cls must be a dataclass")
    old = STUDIES.get(study.name)
    if old is not None and old is not study:
        raise ValueError(f"a study named {study.name!r} is already registered")
    STUDIES[study.name] = study
    return study


def _load_registry() -> None:
    from gromp_envs.plugins import STUDY_GROUP, load_plugins

    for module in STUDY_MODULES:
        importlib.import_module(module)
    load_plugins(STUDY_GROUP)  # studies of installed packages (entry points)


def study_names() -> list[str]:
    """Names of the registered studies (the modules of :data:`STUDY_MODULES` imported)."""
    _load_registry()
    return sorted(STUDIES)


def get_study(name: str) -> Study:
    """The registered study ``name``.

    Raises:
        KeyError: an unknown name (the message lists the registered ones).
    """
    _load_registry()
    if name not in STUDIES:
        raise KeyError(f"unknown study {name!r}; registered: {sorted(STUDIES)}")
    return STUDIES[name]


class ResultStore:
    """Append-only JSON-lines file of finished rows, keyed by their ``"key"`` entry.

    A line cut by a kill is skipped when the file is read back, so the unit it belonged to runs
    again; a row added again under the same key replaces the earlier one.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.rows: dict[str, dict[str, Any]] = {}
        if self.path.exists():
            for line in self.path.read_text().splitlines():
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue  # a line cut by a kill
                if isinstance(row, dict) and "key" in row:
                    self.rows[str(row["key"])] = row

    def __contains__(self, key: str) -> bool:
        return key in self.rows

    def add(self, rows: Iterable[dict[str, Any]]) -> None:
        """Append ``rows`` (each with a ``"key"``) and keep them."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a") as f:
            for row in rows:
                if "key" not in row:
                    raise ValueError(f"a result row needs a 'key' entry, got {sorted(row)}")
                self.rows[str(row["key"])] = row
                f.write(json.dumps(row) + "\n")
            f.flush()
            os.fsync(f.fileno())


def describe_changes(old: dict[str, Any], new: dict[str, Any], prefix: str = "") -> str:
    """``"a.b: old -> new; ..."``: every entry in which two (nested) JSON dicts differ."""
    parts = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            sub = describe_changes(a, b, f"{prefix}{k}.")
            if sub:
                parts.append(sub)
        elif a != b:
            parts.append(f"{prefix}{k}: {a!r} -> {b!r}")
    return "; ".join(parts)


def check_identity(
    out: Path,
    ident: dict[str, Any],
    merge: Sequence[str] = (),
    *,
    file: str = "identity.json",
    exact: bool = False,
    ignore: Sequence[str] = (),
    what: str = "other settings",
    merge_what: str = "the simulator changed since its results were recorded",
    hint: str = "use another --out",
) -> dict[str, Any]:
    """Record ``ident`` in ``out/file``, or refuse a folder recorded with another one.

    The one identity check of the benchmarks: the studies' ``identity.json``, the projection
    study's and the bandit protocol's rollout caches, and the sweep's ``config.json`` and
    ``data.json`` all go through it.

    Args:
        out: the results folder.
        ident: what the folder's results depend on (JSON-serialisable).
        merge: entries that are dicts which may grow between runs (e.g. per-task fingerprints
            of a grid that gained a task): a key present in both records must agree, new keys
            are added.
        file: the record's file name in ``out``.
        exact: every other entry must be the same in both records (one only one record has is
            a change too); otherwise only the entries both records have are compared, and
            entries only the folder's record has are kept.
        ignore: keys (at any depth: file paths, say) that are recorded but never compared.
        what, merge_what, hint: the wording of the refusals (``merge_what`` may name the
            merged entry, ``{name}``, and its changed key, ``{key}``).

    Returns:
        The identity as recorded.

    Raises:
        ValueError: ``out`` holds results of another identity (the message names each changed
            entry, old -> new), or its record is corrupt.
    """
    path = Path(out) / file
    old = read_json(path, "identity record", f"remove it or {hint}") if path.exists() else {}
    ident = json.loads(json.dumps(ident))  # the JSON form, as it will be read back
    for name in merge:
        merged = dict(old.get(name, {}))
        for k, v in ident.get(name, {}).items():
            a, b = _without(merged.get(k), ignore), _without(v, ignore)
            if k in merged and a != b:
                changes = describe_changes({k: a}, {k: b})
                said = merge_what.format(name=name, key=k)
                raise ValueError(f"{out}: {said} ({name} {changes}); use a fresh --out")
            merged.setdefault(k, v)  # an entry that agrees stays as the folder recorded it
        ident[name] = merged
    recorded = {k: v for k, v in _without(old, ignore).items() if k not in merge}
    current = {k: v for k, v in _without(ident, ignore).items() if k not in merge}
    if not exact:
        shared = recorded.keys() & current.keys()
        recorded = {k: recorded[k] for k in shared}
        current = {k: current[k] for k in shared}
        ident = {**old, **ident}
    if old and recorded != current:
        changes = describe_changes(recorded, current)
        raise ValueError(f"{out} holds results of {what} ({changes}); {hint}")
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, ident, mode=0o644)  # results are for everyone to read
    return ident


def _without(value: Any, keys: Sequence[str]) -> Any:
    """``value`` with the dict entries named ``keys`` dropped at every depth."""
    if not keys or not isinstance(value, dict):
        return value
    return {k: _without(v, keys) for k, v in value.items() if k not in keys}


@dataclass
class StudyRun:
    """What :func:`run_study` did: the rows in plan order, the report, how many units ran."""

    rows: list[dict[str, Any]]
    text: str
    ran: int
    reused: int


def _run_in_worker(args: tuple[str, Any, dict[str, Any]]) -> dict[str, Any]:
    name, config, unit_dict = args  # the config itself (pickled): run_unit sees what it would
    study = get_study(name)  # in the driver, tuples and nested sections included
    assert study.unit_from_dict is not None
    unit = study.unit_from_dict(unit_dict)
    return {"key": unit.key(), **study.run_unit(unit, config)}


def run_study(
    study: str | Study, config: Any, out: Path, workers: int = 1, log: Callable = print
) -> StudyRun:
    """Run (or resume) ``study`` with ``config`` into ``out``: identity check, the units missing
    from ``out/rows.jsonl``, then ``out/tables.md`` (also returned).

    Raises:
        KeyError: an unknown study name.
        TypeError: a ``config`` of another class than the study's.
        ValueError: ``out`` holds results of another identity (:func:`check_identity`), or
            ``workers > 1`` for a study without ``unit_from_dict``.
    """
    study = get_study(study) if isinstance(study, str) else study
    if not isinstance(config, study.config_cls):
        raise TypeError(
            f"study {study.name!r} takes a {study.config_cls.__name__}, got {type(config).__name__}"
        )
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    check_identity(out, {"study": study.name, **study.identity(config)}, study.merge)
    (out / "config.json").write_text(json.dumps(dataclasses.asdict(config), indent=1) + "\n")
    store = ResultStore(out / "rows.jsonl")
    units = list(study.plan(config))
    keys = [u.key() for u in units]
    if len(set(keys)) != len(keys):
        raise ValueError(f"study {study.name!r}: its plan has repeated unit keys")
    todo = [u for u in units if u.key() not in store]
    log(f"{study.name}: {len(units)} units, {len(units) - len(todo)} done, {len(todo)} to run")
    if todo and workers > 1:
        if study.unit_from_dict is None:
            raise ValueError(f"study {study.name!r} cannot run on workers (no unit_from_dict)")
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        jobs = [(study.name, config, dataclasses.asdict(u)) for u in todo]
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            for row in pool.map(_run_in_worker, jobs):
                store.add([row])
    else:
        for u in todo:
            store.add([{"key": u.key(), **study.run_unit(u, config)}])
    rows = [store.rows[k] for k in keys]
    text = study.report(config, rows)
    (out / "tables.md").write_text(text + "\n")
    return StudyRun(rows=rows, text=text, ran=len(todo), reused=len(units) - len(todo))

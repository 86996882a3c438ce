"""One way to change a typed configuration from the command line: ``--set PATH=VALUE``.

Every preset in the project is a frozen dataclass (``benchmarks.config.SweepConfig``,
``benchmarks.projection_study.StudyConfig``, ``gromp_policies.diffusion.DiffusionConfig``, ...)
that validates itself when it is built. The command lines take their usual flags for the common
fields and ``--set PATH=VALUE`` (repeatable) for any field: ``PATH`` is the field name, dotted
for nested sections (``train.lr``), ``VALUE`` is read as JSON (``4``, ``[10, 20]``, ``"flow"``,
``true``) and kept as a string when it is not JSON. :func:`apply_assignments` builds the changed
configuration with :func:`dataclasses.replace`, so the dataclass's own validation runs.

Example:
    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True)
    ... class Config:
    ...     steps: int = 10
    ...     counts: tuple = (1, 2)
    >>> apply_assignments(Config(), ["steps=20", "counts=[3, 4]"])
    Config(steps=20, counts=(3, 4))
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Iterable, Mapping
from typing import Any, TypeVar

C = TypeVar("C")


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"a.b=VALUE"`` -> ``("a.b", value)`` with ``VALUE`` read as JSON (else kept a string).

    Raises:
        ValueError: ``text`` without ``=`` or without a path.
    """
    path, sep, raw = text.partition("=")
    if not sep or not path:
        raise ValueError(f"--set expects PATH=VALUE, got {text!r}")
    try:
        return path, json.loads(raw)
    except json.JSONDecodeError:
        return path, raw


def _like(value: Any, current: Any) -> Any:
    """JSON lists become tuples where the field holds a tuple (recursively)."""
    if isinstance(value, list) and isinstance(current, tuple):
        return tuple(
            _like(v, current[0] if current else None) if isinstance(v, list) else v for v in value
        )
    return value


def _replace(config: Any, changes: dict[str, Any], where: str) -> Any:
    """One :func:`dataclasses.replace` per section with all its changes (so fields that must
    agree, e.g. counts and the pool they come from, can change together)."""
    if not dataclasses.is_dataclass(config) or isinstance(config, type):
        raise ValueError(f"--set {where.rstrip('.')}: not a configuration section")
    fields = {f.name: f for f in dataclasses.fields(config)}
    new = {}
    for head, change in changes.items():
        if head not in fields:
            raise ValueError(
                f"--set {where}{head}: unknown field {head!r}; fields here: {sorted(fields)}"
            )
        current = getattr(config, head)
        if isinstance(change, _Section):
            new[head] = _replace(current, change, f"{where}{head}.")
        else:
            new[head] = _like(change, current)
            _check_type(fields[head], new[head], f"{where}{head}")
    return dataclasses.replace(config, **new)


#: What a field's annotation asks of a value given with ``--set`` (checked: the simple ones).
_KINDS: dict[str, tuple[str, Any]] = {
    "int": ("an integer", lambda v: isinstance(v, int) and not isinstance(v, bool)),
    "float": ("a number", lambda v: isinstance(v, int | float) and not isinstance(v, bool)),
    "bool": ("true or false", lambda v: isinstance(v, bool)),
    "str": ("a string", lambda v: isinstance(v, str)),
    "tuple": ('a JSON list, e.g. [1, 2] or ["a"]', lambda v: isinstance(v, tuple)),
}


def _check_type(field: dataclasses.Field, value: Any, path: str) -> None:
    """Refuse a value of another kind than the field's annotation (``int``, ``float``,
    ``bool``, ``str``, ``tuple[...]``, each optionally ``| None``); other annotations are left
    to the dataclass's own validation."""
    annotation = field.type if isinstance(field.type, str) else getattr(field.type, "__name__", "")
    parts = [p.strip() for p in str(annotation).split("|")]
    optional = "None" in parts
    parts = [p for p in parts if p != "None"]
    if len(parts) != 1:
        return
    base = parts[0].split("[", 1)[0]
    if base not in _KINDS or (optional and value is None):
        return
    what, ok = _KINDS[base]
    if not ok(value):
        raise ValueError(f"--set {path}: expected {what}, got {value!r}")


class _Section(dict):
    """Changes below one dotted path component."""


def apply_assignments(config: C, assignments: Iterable[str] | Mapping[str, Any]) -> C:
    """``config`` with the fields named by ``assignments`` changed.

    Args:
        config: a dataclass instance (sections may be nested dataclasses).
        assignments: ``"PATH=VALUE"`` strings (as given to ``--set``) or a ``{path: value}``
            mapping; the changes of one section are applied together.

    Raises:
        ValueError: an unknown field (the message lists the valid ones) or whatever the
            dataclass's own validation raises for the new values.
    """
    items = (
        assignments.items()
        if isinstance(assignments, Mapping)
        else [parse_assignment(a) for a in assignments]
    )
    tree = _Section()
    for path, value in items:
        *parents, leaf = path.split(".")
        node = tree
        for name in parents:
            node = node.setdefault(name, _Section())
            if not isinstance(node, _Section):
                raise ValueError(f"--set {path}: {name!r} is set and also has sub-fields")
        node[leaf] = value
    return _replace(config, tree, "") if tree else config


def add_set_argument(parser: argparse.ArgumentParser, example: str) -> None:
    """Add the repeatable ``--set PATH=VALUE`` option to ``parser``."""
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="PATH=VALUE",
        help=f"change any configuration field, e.g. --set {example} (VALUE read as JSON)",
    )


__all__ = ["add_set_argument", "apply_assignments", "parse_assignment"]

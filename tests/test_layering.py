"""The package layers import one way (benchmarks -> gromp_policies -> gromp_envs), and no module
imports another module's private (``_``-prefixed) names. Read from the source with ``ast``."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Layer of each top-level package, lowest first: a module may import its own layer and lower.
LAYERS = {"gromp_envs": 0, "gromp_policies": 1, "benchmarks": 2, "tests": 3}


def _modules() -> list[tuple[str, Path]]:
    out = []
    for pkg in ("gromp_envs", "gromp_policies", "benchmarks"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out.append((".".join(parts), path))
    return out


MODULES = _modules()


def _from_module(name: str, path: Path, node: ast.ImportFrom) -> str:
    """Absolute module of a ``from ... import`` in module ``name``."""
    module = node.module or ""
    if node.level:
        base = name.split(".")
        base = base if path.name == "__init__.py" else base[:-1]
        base = base[: len(base) - (node.level - 1)]
        module = ".".join(base + ([module] if module else []))
    return module


def _imports(name: str, path: Path) -> list[tuple[int, str, list[str]]]:
    """``(line, absolute module, imported names)`` of every import in the module."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.extend((node.lineno, a.name, []) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            out.append((node.lineno, _from_module(name, path, node), [a.name for a in node.names]))
    return out


def test_modules_found():
    names = {n for n, _ in MODULES}
    assert {"gromp_envs.geometry", "gromp_policies.lie", "benchmarks.sweep"} <= names


@pytest.mark.parametrize("name,path", MODULES, ids=[n for n, _ in MODULES])
def test_imports_go_down_the_layers(name, path):
    layer = LAYERS[name.split(".")[0]]
    bad = [
        f"{path.relative_to(ROOT)}:{line} imports {module}"
        for line, module, _ in _imports(name, path)
        if LAYERS.get(module.split(".")[0], -1) > layer
    ]
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


@pytest.mark.parametrize("name,path", MODULES, ids=[n for n, _ in MODULES])
def test_no_private_imports_across_modules(name, path):
    bad = [
        f"{path.relative_to(ROOT)}:{line} imports {n} from {module}"
        for line, module, names in _imports(name, path)
        if module.split(".")[0] in LAYERS and module != name
        for n in names
        if n.startswith("_") and not n.startswith("__")
    ]
    assert not bad, "private names imported from another module:\n" + "\n".join(bad)


def _module_aliases(name: str, path: Path) -> dict[str, str]:
    """Local names bound to one of the project's modules (``from pkg import mod``, ``import a.b
    as m``)."""
    known = {n for n, _ in MODULES}
    out = {}
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update({a.asname: a.name for a in node.names if a.asname and a.name in known})
        elif isinstance(node, ast.ImportFrom):
            module = _from_module(name, path, node)
            for a in node.names:
                if f"{module}.{a.name}" in known:
                    out[a.asname or a.name] = f"{module}.{a.name}"
    return out


@pytest.mark.parametrize("name,path", MODULES, ids=[n for n, _ in MODULES])
def test_no_private_module_attributes_across_modules(name, path):
    aliases = _module_aliases(name, path)
    bad = [
        f"{path.relative_to(ROOT)}:{node.lineno} uses {node.value.id}.{node.attr}"
        for node in ast.walk(ast.parse(path.read_text(), str(path)))
        if isinstance(node, ast.Attribute)
        and isinstance(node.value, ast.Name)
        and node.value.id in aliases
        and node.attr.startswith("_")
        and not node.attr.startswith("__")
    ]
    assert not bad, "private names of another module used:\n" + "\n".join(bad)


def test_policies_lie_reexports_geometry():
    import gromp_envs.geometry as geometry
    import gromp_policies.lie as lie

    assert lie.__all__ == geometry.__all__
    for n in geometry.__all__:
        assert getattr(lie, n) is getattr(geometry, n)

"""No library or benchmark module grows past ~450 lines unless its docstring says why, nor past
600 lines at all.

A module over :data:`LIMIT` lines must carry a ``Size:`` paragraph in its docstring (what keeps
it together); everything else is split by concept (see ``docs/ARCHITECTURE.md``).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Lines ("about 450", with some slack for docstrings) above which a module needs a reason.
LIMIT = 500


def test_long_modules_say_why():
    missing = []
    for pkg in ("gromp_envs", "gromp_policies", "benchmarks"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            text = path.read_text()
            n = text.count("\n")
            if n <= LIMIT:
                continue
            doc = ast.get_docstring(ast.parse(text)) or ""
            if not any(line.startswith("Size: ") for line in doc.splitlines()):
                missing.append(f"{path.relative_to(ROOT)} ({n} lines)")
    assert not missing, (
        f"modules over {LIMIT} lines without a 'Size:' paragraph in their docstring (split "
        "them, or say why they stay one module):\n" + "\n".join(missing)
    )


#: No module grows past this many lines, whatever its docstring says: split it by concept.
HARD_LIMIT = 600


def test_no_module_over_the_hard_limit():
    over = []
    for pkg in ("gromp_envs", "gromp_policies", "benchmarks"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            n = path.read_text().count("\n")
            if n > HARD_LIMIT:
                over.append(f"{path.relative_to(ROOT)} ({n} lines)")
    assert not over, f"modules over {HARD_LIMIT} lines (split them by concept):\n" + "\n".join(over)

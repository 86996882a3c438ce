"""No library or benchmark module grows past ~450 lines unless its docstring says why.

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

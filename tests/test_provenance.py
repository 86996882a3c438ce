"""Every benchmark's output ends with the provenance of its numbers."""

from __future__ import annotations

import ast
from pathlib import Path

from benchmarks import provenance

ROOT = Path(__file__).resolve().parents[1]
#: Mains that print another module's provenance: the demo runs the sweep, whose summary
#: names it; the report prints the provenance the sweep stored in ``timing.json``.
DELEGATES = {"demo.py", "report.py"}


def test_decorated_main_prints_versions_machine_and_revision(capsys):
    @provenance.reports_provenance
    def main(argv=None):
        print("| table |")
        return 3

    assert main([]) == 3
    out = capsys.readouterr().out
    table, _, tail = out.partition("Provenance:")
    assert table.strip() == "| table |"
    prov = provenance.run_provenance()
    for text in (prov["cpu"], f"{prov['cores']} cores", f"numpy {prov['packages']['numpy']}"):
        assert text in tail
    assert prov["revision"] is None or prov["revision"] in tail


def test_every_benchmark_main_reports_provenance():
    """A ``main`` of a ``benchmarks`` module either carries the decorator or writes the
    provenance into its own summary (the sweep's ``timing.json``, the bandit protocol's
    ``summary.json``)."""
    missing = []
    for path in sorted((ROOT / "benchmarks").glob("*.py")):
        text = path.read_text()
        for node in ast.parse(text).body:
            if isinstance(node, ast.FunctionDef) and node.name == "main":
                names = {ast.unparse(d) for d in node.decorator_list}
                recorded = "run_provenance(" in text or path.name in DELEGATES
                if "reports_provenance" not in names and not recorded:
                    missing.append(path.name)
    assert not missing, f"benchmark mains without provenance: {missing}"


def test_provenance_names_the_package_set_and_the_vector_instructions(monkeypatch):
    prov = provenance.run_provenance()
    assert len(prov["environment"]) == 12
    assert prov["environment"] == provenance.environment_digest()  # stable within a process
    assert prov["simd"] in (None, "none", "avx512f", "avx2", "avx", "sse4_2")
    line = provenance.describe(prov)
    assert f"environment {prov['environment']}" in line
    assert "numba" in prov["packages"] and "diffusers" in prov["packages"]

    # another version of any one distribution is another package set
    real = provenance.metadata.distributions

    def bumped():
        for d in real():
            if (d.metadata["Name"] or "").lower() == "numpy":

                class Other:
                    metadata = {"Name": "numpy"}
                    version = d.version + ".post1"

                yield Other()
            else:
                yield d

    monkeypatch.setattr(provenance.metadata, "distributions", bumped)
    assert provenance.environment_digest() != prov["environment"]


def test_lock_pins_every_package_but_torch_and_make_install_uses_it():
    lock = (ROOT / "constraints.txt").read_text().splitlines()
    pins = [line for line in lock if line and not line.startswith("#")]
    assert pins and all("==" in line for line in pins), "constraints.txt pins exact versions"
    names = {line.split("==")[0].lower() for line in pins}
    assert {"numpy", "mujoco", "opencv-python-headless", "numba", "diffusers"} <= names
    assert "torch" not in names and "gromp-gym" not in names
    make = (ROOT / "Makefile").read_text()
    assert "LOCK ?= constraints.txt" in make and "-c $(LOCK)" in make


def _imported_env(env: dict[str, str]) -> tuple[str, str]:
    """``ONEDNN_MAX_CPU_ISA`` and the provenance line after ``import benchmarks`` in a fresh
    interpreter with ``env``."""
    import subprocess
    import sys

    code = (
        "import os, benchmarks; from benchmarks import provenance as p; "
        "print(os.environ['ONEDNN_MAX_CPU_ISA']); print(p.describe(p.run_provenance()))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        env=env | {"PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        check=True,
    ).stdout.splitlines()
    return out[0], out[1]


def test_importing_the_benchmarks_caps_onednn_at_avx2_unless_the_user_chose():
    """The cap that makes a seeded table reproduce on hosts with and without AVX-512 is set by
    importing the package, named in the provenance line, and a value the user set is kept."""
    import os

    base = {k: v for k, v in os.environ.items() if k != provenance.KERNEL_ISA_ENV}
    isa, line = _imported_env(base)
    assert isa == provenance.KERNEL_ISA_DEFAULT == "AVX2"
    assert "oneDNN kernels up to AVX2" in line
    isa, line = _imported_env(base | {provenance.KERNEL_ISA_ENV: "DEFAULT"})
    assert isa == "DEFAULT" and "oneDNN kernels up to DEFAULT" in line

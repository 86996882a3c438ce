"""What a benchmark's numbers were computed with: package versions, machine and revision.

:func:`run_provenance` is written with every summary (the sweep's ``timing.json``, the bandit
protocol's ``summary.json``) and printed by the report, so a table names the code, the
libraries and the machine that produced it; every other benchmark's ``main`` is decorated
with :func:`reports_provenance`, which prints the same line after its output.
"""

from __future__ import annotations

import functools
import os
import platform
import subprocess
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any, TypeVar

R = TypeVar("R")

#: Packages whose versions decide the numbers (named in every provenance line; the
#: environment digest covers every other installed distribution).
PACKAGES = (
    "mujoco",
    "torch",
    "numpy",
    "gymnasium",
    "scipy",
    "opencv-python-headless",
    "numba",
    "diffusers",
)


#: The environment variable that caps the vector instructions oneDNN (PyTorch's CPU convolution
#: kernels) dispatches to, and the cap the benchmarks set unless the user has set one. On a host
#: with avx512f, oneDNN's AVX-512 convolutions give other last bits than its AVX2 ones, a trained
#: Diffusion Policy carries them into its rollouts, and the same seeds print another table; with
#: the cap an avx512f host prints the tables an avx2 host prints (``make demo``: byte for byte).
KERNEL_ISA_ENV = "ONEDNN_MAX_CPU_ISA"
KERNEL_ISA_DEFAULT = "AVX2"


def pin_kernel_isa() -> str:
    """Cap oneDNN's instruction set at :data:`KERNEL_ISA_DEFAULT` unless ``ONEDNN_MAX_CPU_ISA``
    is already set (``ONEDNN_MAX_CPU_ISA=DEFAULT`` keeps the host's widest), and return the value
    in force. oneDNN reads the variable at its first kernel, so this runs when the ``benchmarks``
    package is imported, before any training; worker processes inherit it."""
    return os.environ.setdefault(KERNEL_ISA_ENV, KERNEL_ISA_DEFAULT)


def environment_digest() -> str:
    """12 hex digits of every installed distribution's ``name==version``, sorted (the project's
    own excluded): two runs with one digest ran on the same package set. The same code on two
    package sets can print other per-trial outcomes (a library that changes a floating-point
    result in its last bit changes a trained network); ``constraints.txt`` pins the set the
    committed tables were measured with."""
    import hashlib

    names = sorted(
        {
            f"{(d.metadata['Name'] or '').lower()}=={d.version}"
            for d in metadata.distributions()
            if (d.metadata["Name"] or "").lower() not in ("", "gromp-gym")
        }
    )
    return hashlib.sha256("\n".join(names).encode()).hexdigest()[:12]


def cpu_simd() -> str | None:
    """The widest vector instruction set the CPU reports (``avx512f``, ``avx2``, ``avx``,
    ``sse4_2``; ``/proc/cpuinfo`` on Linux, else ``None``): the kernels BLAS, oneDNN and numba
    pick, and so the last bits of their results, depend on it."""
    flags = _cpuinfo_field("flags")
    if flags is None:
        return None
    present = set(flags.split())
    return next((n for n in ("avx512f", "avx2", "avx", "sse4_2") if n in present), "none")


@functools.lru_cache(maxsize=1)
def _cpuinfo() -> tuple[str, ...]:
    """The lines of ``/proc/cpuinfo`` (empty where it cannot be read), read once a process."""
    try:
        return tuple(Path("/proc/cpuinfo").read_text().splitlines())
    except OSError:
        return ()


def _cpuinfo_field(key: str) -> str | None:
    """The value of the first ``/proc/cpuinfo`` line starting with ``key`` (``None``: none)."""
    for line in _cpuinfo():
        if line.lower().startswith(key):
            return line.split(":", 1)[1].strip()
    return None


def _version(name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else the platform's processor)."""
    return _cpuinfo_field("model name") or platform.processor() or platform.machine()


def git_revision(root: str | os.PathLike | None = None) -> tuple[str | None, bool | None]:
    """``(short revision, whether the tree was clean)`` of the checkout, ``(None, None)`` outside
    one."""
    cwd = Path(root) if root is not None else Path(__file__).resolve().parents[1]
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=cwd, capture_output=True, text=True
        )
        if rev.returncode != 0:
            return None, None
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=cwd,
            capture_output=True,
            text=True,
        )
        return rev.stdout.strip(), status.returncode == 0 and not status.stdout.strip()
    except OSError:
        return None, None


def run_provenance(threads: int | None = None) -> dict[str, Any]:
    """Versions, machine, threads and revision of this run (JSON-serialisable)."""
    rev, clean = git_revision()
    return {
        "packages": {p: _version(p) for p in PACKAGES},
        "environment": environment_digest(),
        "python": platform.python_version(),
        "cpu": cpu_model(),
        "simd": cpu_simd(),
        "kernel_isa": os.environ.get(KERNEL_ISA_ENV),
        "cores": os.cpu_count(),
        "threads": threads,
        "revision": rev,
        "clean_tree": clean,
    }


def describe(prov: dict[str, Any]) -> str:
    """One Markdown line of :func:`run_provenance`."""
    pk = ", ".join(f"{k} {v}" for k, v in prov.get("packages", {}).items() if v)
    tree = {True: "clean tree", False: "uncommitted changes", None: "tree state unknown"}
    return (
        f"- code {prov.get('revision') or 'unknown revision'} "
        f"({tree[prov.get('clean_tree')]}); {pk}"
        + (f" (environment {prov['environment']})" if prov.get("environment") else "")
        + f"; Python {prov.get('python')}; {prov.get('cpu')}"
        + (f" ({prov['simd']})" if prov.get("simd") else "")
        + f", {prov.get('cores')} cores"
        + (f", oneDNN kernels up to {prov['kernel_isa']}" if prov.get("kernel_isa") else "")
        + (f", {prov['threads']} thread(s) per worker" if prov.get("threads") else "")
    )


def current_threads() -> int | None:
    """Torch's intra-op thread count when torch is loaded (the figure that decides CPU
    timings and the bits of a trained network), else ``None``."""
    import sys

    torch = sys.modules.get("torch")
    return int(torch.get_num_threads()) if torch is not None else None


def reports_provenance(main: Callable[..., R]) -> Callable[..., R]:
    """Decorate a benchmark's ``main`` so that its output ends with the provenance line
    (:func:`describe`) of the run: a table printed by any ``python -m benchmarks.X`` names the
    code, libraries and machine that produced it."""

    @functools.wraps(main)
    def wrapped(*args: Any, **kwargs: Any) -> R:
        result = main(*args, **kwargs)
        print("\nProvenance:\n" + describe(run_provenance(threads=current_threads())), flush=True)
        return result

    return wrapped

"""Every code block of README.md, run (or checked) as a user would, so the README cannot drift.

Each block is a test, named by its first line number in README.md:

* ``python`` blocks run as written, each in a fresh interpreter, with the working directory
  in a temporary folder outside the repository and ``MUJOCO_GL`` unset (rendering must be
  headless by default). Each block must therefore be self-contained.
* ``bash`` blocks marked ``<!-- readme-test: setup -->`` run first, once, in that folder: the
  README's own set-up commands. To keep the suite fast, ``--episodes N`` is replaced by
  ``--episodes 3`` (a small dataset; the README's code works on any number of demos).
  Datasets go to ``$MINARI_DATASETS_PATH`` of that folder, never the user's ``~/.minari``.
* Other ``bash`` blocks are long-running commands, so they are checked, not run: a console
  command must exist and accept ``--help``, and every ``--flag`` the README uses must appear in
  its help; a ``pip install`` names only extras declared in ``setup.cfg``; a ``make`` target
  exists in the Makefile (these two only in a source tree); a ``python -m`` module can be
  found. Blocks marked ``<!-- readme-test: clone -->`` are checked only in a source tree.
* Blocks marked ``<!-- readme-test: needs lerobot -->`` run where ``lerobot`` is importable
  (``make test-lerobot``) and skip elsewhere.

Console commands are taken from ``PATH`` when the package is installed with its entry points
(a wheel or ``pip install -e``); in a bare source tree they fall back to the entry points
declared in ``setup.cfg``, run as ``python -c``.
"""

from __future__ import annotations

import configparser
import importlib.util
import os
import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

import gromp_envs

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
SETUP_CFG = ROOT / "setup.cfg"
IN_SOURCE_TREE = SETUP_CFG.is_file() and (ROOT / "gromp_envs").is_dir()
SETUP_EPISODES = 3
TIMEOUT = 600


@dataclass(frozen=True)
class Block:
    line: int  # 1-based line of the opening fence
    lang: str
    code: str
    marks: frozenset[str]

    @property
    def id(self) -> str:
        return f"L{self.line}-{self.lang}" + "".join(f"-{m.replace(' ', '-')}" for m in self.marks)


def parse_blocks(text: str) -> list[Block]:
    """Fenced code blocks with the ``<!-- readme-test: ... -->`` marks of the lines above."""
    blocks: list[Block] = []
    lines = text.splitlines()
    i = 0
    marks: set[str] = set()
    while i < len(lines):
        line = lines[i]
        m = re.match(r"<!--\s*readme-test:\s*(.+?)\s*-->", line.strip())
        if m:
            marks.add(m.group(1))
        elif line.startswith("```") and line.strip() != "```":
            lang = line[3:].strip()
            j = i + 1
            while not lines[j].startswith("```"):
                j += 1
            blocks.append(Block(i + 1, lang, "\n".join(lines[i + 1 : j]) + "\n", frozenset(marks)))
            marks = set()
            i = j
        elif line.strip():
            marks = set()
        i += 1
    return blocks


BLOCKS = parse_blocks(README.read_text()) if README.is_file() else []


def _commands(code: str) -> list[str]:
    """Command lines of a bash block (comments and blank lines dropped)."""
    out = []
    for line in code.splitlines():
        line = line.split(" #")[0].strip()
        if line and not line.startswith("#"):
            out.append(line)
    return out


def _entry_points() -> dict[str, str]:
    if not SETUP_CFG.is_file():
        return {}
    cfg = configparser.ConfigParser()
    cfg.read(SETUP_CFG)
    out = {}
    for line in cfg["options.entry_points"]["console_scripts"].strip().splitlines():
        name, target = (p.strip() for p in line.split("=", 1))
        out[name] = target
    return out


def _program(name: str) -> list[str]:
    """How to run console command ``name`` here (``PATH`` first, then setup.cfg's entry point)."""
    exe = shutil.which(name, path=os.pathsep.join([str(Path(sys.executable).parent), _path()]))
    if exe:
        return [exe]
    target = _entry_points().get(name)
    if target is None:
        pytest.fail(f"README uses the command {name!r}, which is neither on PATH nor declared")
    module, func = target.split(":")
    if module.startswith("gromp_benchmarks") and (ROOT / "benchmarks").is_dir():
        module = "benchmarks" + module[len("gromp_benchmarks") :]
    code = f"import sys; from {module} import {func}; sys.exit({func}())"
    return [sys.executable, "-c", code]


def _path() -> str:
    return os.environ.get("PATH", "")


def _child_env(workdir: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    # the code under test: wherever this process imports gromp_envs from
    env["PYTHONPATH"] = str(Path(gromp_envs.__file__).resolve().parents[1])
    env["MINARI_DATASETS_PATH"] = str(workdir / "minari")
    env["OMP_NUM_THREADS"] = "1"
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), _path()])
    return env


def _run(argv: list[str], workdir: Path, what: str) -> subprocess.CompletedProcess:
    out = subprocess.run(
        argv,
        cwd=workdir,
        env=_child_env(workdir),
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
    if out.returncode != 0:
        pytest.fail(
            f"{what} failed (exit {out.returncode}):\n--- stdout\n{out.stdout[-4000:]}\n"
            f"--- stderr\n{out.stderr[-6000:]}"
        )
    return out


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    """A folder outside the repository where the README's set-up commands have run."""
    work = tmp_path_factory.mktemp("readme")
    assert ROOT not in work.parents
    for block in BLOCKS:
        if "setup" not in block.marks:
            continue
        for cmd in _commands(block.code):
            cmd = re.sub(r"--episodes\s+\d+", f"--episodes {SETUP_EPISODES}", cmd)
            argv = shlex.split(cmd)
            _run(_program(argv[0]) + argv[1:], work, f"set-up `{cmd}`")
    return work


def test_readme_has_blocks():
    if not README.is_file():
        pytest.skip("README.md is not next to the tests")
    langs = [b.lang for b in BLOCKS]
    assert langs.count("python") >= 4 and "bash" in langs
    assert all(b.lang in ("python", "bash") for b in BLOCKS), langs


@pytest.mark.parametrize("block", [b for b in BLOCKS if b.lang == "python"], ids=lambda b: b.id)
def test_python_block_runs(block: Block, workdir: Path):
    if "needs lerobot" in block.marks and importlib.util.find_spec("lerobot") is None:
        pytest.skip(
            "lerobot is not installed here (it pins its own torch): `make test-lerobot` runs "
            "this block in its own environment"
        )
    script = workdir / f"readme_{block.line}.py"
    script.write_text(block.code)
    _run([sys.executable, str(script)], workdir, f"README.md block at line {block.line}")


def _check_command(cmd: str, workdir: Path) -> None:
    argv = shlex.split(cmd)
    if argv[0] in ("pip", "make") and not IN_SOURCE_TREE:
        return  # checked against setup.cfg / the Makefile in a source tree
    if argv[0] == "pip":
        assert argv[1] == "install", cmd
        cfg = configparser.ConfigParser()
        cfg.read(SETUP_CFG)
        declared = set(cfg["options.extras_require"])
        for spec in argv[2:]:
            name, _, extras = spec.partition("[")
            assert name == "gromp-gym", cmd
            for extra in filter(None, extras.rstrip("]").split(",")):
                assert extra in declared, f"README installs undeclared extra [{extra}]: {cmd}"
        return
    if argv[0] == "make":
        targets = re.findall(r"^([\w-]+):", (ROOT / "Makefile").read_text(), flags=re.M)
        assert argv[1] in targets, f"no make target {argv[1]!r} for `{cmd}`"
        return
    if argv[0] == "python" and argv[1] == "-m":
        assert importlib.util.find_spec(argv[2]) is not None, f"no module for `{cmd}`"
        return
    if argv[0] in ("gromp-train-dp", "gromp-train-ihp"):
        pytest.importorskip("torch", reason=f"{argv[0]} needs the [policies] extra")
    if argv[0] in ("gromp-sweep", "gromp-report"):
        pytest.importorskip("matplotlib", reason=f"{argv[0]} needs the [bench] extra")
    out = _run(_program(argv[0]) + ["--help"], workdir, f"`{argv[0]} --help`")
    for flag in (a.split("=")[0] for a in argv[1:] if a.startswith("--")):
        assert flag in out.stdout, f"`{cmd}`: {argv[0]} --help does not list {flag}"


@pytest.mark.parametrize(
    "block",
    [b for b in BLOCKS if b.lang == "bash" and "setup" not in b.marks],
    ids=lambda b: b.id,
)
def test_bash_block_commands_exist(block: Block, workdir: Path):
    if "clone" in block.marks and not (ROOT / "benchmarks").is_dir():
        pytest.skip("a clone-only block (benchmarks/ is not installed)")
    for cmd in _commands(block.code):
        _check_command(cmd, workdir)

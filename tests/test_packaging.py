"""What a user installs: the wheel's contents, the extras, versions, and a torch-free core."""

from __future__ import annotations

import configparser
import importlib
import os
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

import gromp_envs
import gromp_policies

ROOT = Path(__file__).resolve().parents[1]
IN_REPO = (ROOT / "setup.cfg").is_file()
needs_repo = pytest.mark.skipif(not IN_REPO, reason="needs the source tree (setup.cfg)")

#: What the core install may depend on (the envs, experts, data collection, GrOMPWrapper).
CORE = {"gymnasium", "mujoco", "numpy", "scipy", "opencv-python-headless", "numba", "minari"}
CORE_EXTRA = {"tqdm"}  # progress bars of the collection CLI
COMMANDS = {"gromp-collect", "gromp-train-dp", "gromp-train-ihp", "gromp-sweep", "gromp-report"}
HEAVY = {"torch", "diffusers", "safetensors", "stable-baselines3", "matplotlib", "ray", "lerobot"}


def _req_name(req: str) -> str:
    for sep in "<>=!~[;":
        req = req.split(sep)[0]
    return req.strip().lower()


def _setup_cfg() -> configparser.ConfigParser:
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    return cfg


def _lines(value: str) -> list[str]:
    return [v.strip() for v in value.strip().splitlines() if v.strip() and not v.startswith("#")]


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(Path(gromp_envs.__file__).resolve().parents[1]), env.get("PYTHONPATH", "")]
    )
    return env


def test_versions_agree():
    assert gromp_envs.__version__ == gromp_policies.__version__
    parts = gromp_envs.__version__.split(".")
    assert len(parts) == 3 and all(p.isdigit() for p in parts)


@needs_repo
def test_core_requirements_are_light_and_extras_complete():
    cfg = _setup_cfg()
    core = {_req_name(r) for r in _lines(cfg["options"]["install_requires"])}
    assert core == CORE | CORE_EXTRA, core
    extras = {
        k: {_req_name(r) for r in _lines(v)} for k, v in cfg["options.extras_require"].items()
    }
    assert {"torch", "diffusers", "safetensors"} <= extras["policies"]
    assert {"matplotlib", "tqdm", "ray", "moviepy"} <= extras["bench"]
    assert "stable-baselines3" in extras["rl"]
    assert "lerobot" in extras["lerobot"]
    assert not core & HEAVY
    # [all] must not pull lerobot (its torch pin would replace the project's torch)
    (all_req,) = _lines(cfg["options.extras_require"]["all"])
    assert "lerobot" not in all_req and all(e in all_req for e in ("policies", "bench", "rl"))


@needs_repo
def test_license_and_typing_markers():
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License")
    assert _setup_cfg()["metadata"]["license"].strip() == "MIT"
    for pkg in (gromp_envs, gromp_policies):
        assert (Path(pkg.__file__).parent / "py.typed").is_file()
    assert (ROOT / "CHANGELOG.md").read_text().startswith("# Changelog")


@needs_repo
def test_console_entry_points_resolve():
    cfg = _setup_cfg()
    scripts = dict(
        line.split("=", 1) for line in _lines(cfg["options.entry_points"]["console_scripts"])
    )
    names = {k.strip() for k in scripts}
    assert names == {
        "gromp-collect",
        "gromp-train-dp",
        "gromp-train-ihp",
        "gromp-sweep",
        "gromp-report",
    }
    mapping = {"gromp_benchmarks": "benchmarks"} if (ROOT / "benchmarks").is_dir() else {}
    for target in scripts.values():
        module, func = target.strip().split(":")
        top, _, rest = module.partition(".")
        module = ".".join([mapping.get(top, top)] + ([rest] if rest else []))
        if module.startswith(("gromp_policies.diffusion", "gromp_policies.inhand")):
            pytest.importorskip("torch")
        assert callable(getattr(importlib.import_module(module), func)), target


def test_core_imports_and_runs_without_torch(tmp_path):
    """Envs, experts, data collection and GrOMPWrapper with torch (and friends) unimportable."""
    script = textwrap.dedent(
        """
        import importlib.abc, sys

        BLOCKED = ("torch", "diffusers", "safetensors", "stable_baselines3", "matplotlib", "ray")

        class Block(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path, target=None):
                if name.split(".")[0] in BLOCKED:
                    raise ImportError(f"{name} is blocked in this test")
                return None

        sys.meta_path.insert(0, Block())

        import gymnasium as gym
        import numpy as np
        import gromp_envs
        from gromp_envs.data import object_pose_trajectories  # noqa: F401
        from gromp_envs.data.collect import collect_demos  # noqa: F401
        from gromp_envs.experts import make_expert
        from gromp_policies.bandit import ManifoldBandit
        from gromp_policies.lie import se3_exp
        from gromp_policies.manifold import TaskManifold
        from gromp_policies.wrapper import GrOMPWrapper

        for name in ("PegInsertion", "NutThreading", "USBInsertion", "BatteryCover"):
            env = gym.make(f"gromp_envs/{name}-v1", tactile="direct")
            obs, info = env.reset(seed=0)
            obs, *_ = env.step(make_expert(env).predict(obs)[0])
            env.close()
        env = gym.make("gromp_envs/PegInsertion-v1", tactile="flow")
        obs, info = env.reset(seed=0)
        s = np.linspace(-0.03, 0.03, 25)[:, None]
        m = TaskManifold.fit(info["T_so"] @ se3_exp(s * np.array([0, 0, 0, 0, 0, 1.0])))
        env = GrOMPWrapper(env, m, bandit=ManifoldBandit.from_manifold(m, seed=0))
        obs, info = env.reset(seed=0)
        obs, reward, terminated, truncated, info = env.step(obs["proprio"])
        assert "gromp" in info
        heavy = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
        assert not heavy, heavy
        print("torch-free core OK")
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", script],
        cwd=tmp_path,
        env=_child_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert "torch-free core OK" in out.stdout


@needs_repo
@pytest.mark.skipif(
    importlib.util.find_spec("setuptools") is None, reason="building the wheel needs setuptools"
)
def test_wheel_contents(tmp_path):
    """The wheel: our two packages (plus the prefixed benchmarks), LICENSE, py.typed, scripts."""
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation"]
        + ["-q", "-w", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert build.returncode == 0, build.stderr[-3000:]
    (wheel,) = tmp_path.glob("gromp_gym-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    dist_info = f"gromp_gym-{gromp_envs.__version__}.dist-info"
    assert tops <= {"gromp_envs", "gromp_policies", "gromp_benchmarks", dist_info}, tops
    assert "benchmarks" not in tops and "tests" not in tops
    assert f"{dist_info}/licenses/LICENSE" in names
    assert {"gromp_envs/py.typed", "gromp_policies/py.typed"} <= set(names)
    assert sum(n.endswith(".xml") for n in names if n.startswith("gromp_envs/assets/")) >= 14
    entry = zipfile.ZipFile(wheel).read(f"{dist_info}/entry_points.txt").decode()
    for cmd in (
        "gromp-collect",
        "gromp-train-dp",
        "gromp-train-ihp",
        "gromp-sweep",
        "gromp-report",
    ):
        assert f"{cmd} = " in entry

"""Tasks and manifold variants of another installed package reach every process through entry
points: a fresh interpreter (as a command line or a spawned sweep worker is) sees them."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

PLUGIN = textwrap.dedent(
    """
    def register_tasks():
        from gromp_envs import register_task
        from tests.toy_task import SPEC

        register_task(SPEC)


    def register_variants():
        from gromp_policies.manifold_variants import ManifoldVariant, register_variant

        register_variant(
            ManifoldVariant(
                "goal-plugin",
                "gromp_policies.manifold:TaskManifold",
                anchor="goal",
                summary="the goal variant, registered by a plugin",
            )
        )


    def broken():
        raise RuntimeError("this plugin is broken")
    """
)


def _install_plugin(root: Path, groups: dict[str, dict[str, str]]) -> None:
    """A minimal installed distribution on ``root``: a module and its entry points."""
    (root / "toy_gromp_plugin.py").write_text(PLUGIN)
    info = root / "toy_gromp_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-gromp-plugin\nVersion: 0.1\n")
    lines = []
    for group, eps in groups.items():
        lines.append(f"[{group}]")
        lines += [f"{name} = {target}" for name, target in eps.items()]
    (info / "entry_points.txt").write_text("\n".join(lines) + "\n")


def _run(root: Path, code: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), str(REPO)])}
    return subprocess.run(
        [sys.executable, "-W", "always", "-c", code],
        capture_output=True,
        text=True,
        env=env,
        cwd=REPO,
        timeout=180,
    )


def test_entry_point_tasks_and_variants_reach_a_fresh_process(tmp_path):
    _install_plugin(
        tmp_path,
        {
            "gromp_gym.tasks": {"loose": "toy_gromp_plugin:register_tasks"},
            "gromp_gym.variants": {"goal-plugin": "toy_gromp_plugin:register_variants"},
        },
    )
    code = textwrap.dedent(
        """
        import gymnasium as gym
        import gromp_envs
        from gromp_envs.data.collect_cli import build_parser
        from gromp_policies.manifold_variants import variant_names

        print("tasks", list(gromp_envs.TASKS))
        choices = next(a.choices for a in build_parser()._actions if a.dest == "task")
        print("cli", "loose-peg" in choices)
        env = gym.make("gromp_tests/LoosePeg-v0", tactile="direct")
        env.reset(seed=0)
        print("env", env.unwrapped.clearance)
        print("variants", "goal-plugin" in variant_names())
        """
    )
    out = _run(tmp_path, code)
    assert out.returncode == 0, out.stderr
    assert "tasks ['peg', 'nut', 'usb', 'battery', 'loose-peg']" in out.stdout
    assert "cli True" in out.stdout and "env 0.001" in out.stdout
    assert "variants True" in out.stdout


def test_a_broken_plugin_is_named_and_skipped(tmp_path):
    _install_plugin(tmp_path, {"gromp_gym.tasks": {"bad": "toy_gromp_plugin:broken"}})
    out = _run(tmp_path, "import gromp_envs; print(list(gromp_envs.TASKS))")
    assert out.returncode == 0, out.stderr
    assert "['peg', 'nut', 'usb', 'battery']" in out.stdout
    assert "PluginWarning" in out.stderr
    assert "gromp_gym.tasks plugin 'bad' (toy_gromp_plugin:broken)" in out.stderr
    assert "this plugin is broken" in out.stderr

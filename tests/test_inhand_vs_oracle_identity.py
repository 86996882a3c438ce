"""The inhand-vs-oracle study names its inputs by content, not by the folders they lie in."""

from __future__ import annotations

import dataclasses

import pytest

torch = pytest.importorskip("torch")

from benchmarks import inhand_vs_oracle as vs  # noqa: E402
from gromp_policies.manifold import TaskManifold  # noqa: E402
from gromp_policies.testing import make_synthetic_episodes  # noqa: E402

# a 3-demo synthetic manifold is thin: its fit warns, which is not what is tested here
pytestmark = pytest.mark.filterwarnings("ignore:task manifold")


@pytest.fixture
def fake_setup(monkeypatch, tmp_path):
    (tmp_path / "ihp").mkdir()
    (tmp_path / "ihp" / "config.json").write_text("{}")
    eps = make_synthetic_episodes(3, length=16)
    made = {"manifold": TaskManifold.fit(eps)}

    def setup(config):
        torch.manual_seed(0)
        return {
            "policy": torch.nn.Linear(2, 2),
            "manifold": made["manifold"],
            "dim": 1,
            "ihp_dir": tmp_path / "ihp",
        }

    monkeypatch.setattr(vs, "_setup", setup)
    return made, eps


def test_identity_is_the_same_for_a_relative_or_absolute_folder(fake_setup, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rel = vs.VsOracleConfig(task="battery", trials=3, data_dir="data", ihp_dir="ihp")
    absolute = dataclasses.replace(
        rel, data_dir=str(tmp_path / "data"), ihp_dir=str(tmp_path / "ihp")
    )
    a, b = vs._identity(rel), vs._identity(absolute)
    assert a == b
    assert not {"data_dir", "dp_dir", "ihp_dir", "trials"} & set(a)
    assert {"policy", "manifold", "estimator", "physics", "dim"} <= set(a)


def test_identity_changes_with_the_manifold_it_projects_on(fake_setup):
    made, eps = fake_setup
    config = vs.VsOracleConfig(task="battery", trials=3)
    before = vs._identity(config)
    made["manifold"] = TaskManifold.fit(eps[:2])
    after = vs._identity(config)
    assert before["manifold"] != after["manifold"]
    assert {k for k in before if before[k] != after[k]} == {"manifold"}

"""``--set PATH=VALUE``: one way to change any typed configuration from the command line."""

import doctest

import pytest

import gromp_envs.configuration
from benchmarks import projection_study, sweep
from benchmarks.config import profile
from gromp_envs.configuration import apply_assignments, parse_assignment
from gromp_policies.diffusion import DiffusionConfig


def test_doctests():
    assert doctest.testmod(gromp_envs.configuration).failed == 0


def test_parse_assignment():
    assert parse_assignment("a.b=4") == ("a.b", 4)
    assert parse_assignment("tactile=flow") == ("tactile", "flow")
    assert parse_assignment("counts=[1, 2]") == ("counts", [1, 2])
    with pytest.raises(SystemExit):
        parse_assignment("novalue")


def test_sweep_config_fields_tuples_and_validation():
    cfg = profile("tiny", tasks=("peg",))
    sets = ["bandit_epsilon=0.2", "demo_counts=[2, 4]", "demo_pool=4", "tactile=direct"]
    new = apply_assignments(cfg, sets)  # counts and pool change together
    assert new.bandit_epsilon == 0.2 and new.demo_counts == (2, 4) and new.tactile == "direct"
    assert apply_assignments(cfg, {"seed": 3}).seed == 3
    with pytest.raises(ValueError, match="unknown field 'nope'"):
        apply_assignments(cfg, ["nope=1"])
    with pytest.raises(ValueError, match="tactile"):  # the dataclass's own validation runs
        apply_assignments(cfg, ["tactile=sideways"])


def test_nested_sections_match_diffusion_configs_own_update():
    cfg = DiffusionConfig.preset("tiny")
    changes = {"train.num_steps": 7, "data.val_ratio": 0.0}
    assert apply_assignments(cfg, changes) == cfg.updated(changes)
    with pytest.raises(ValueError, match="not a configuration section"):
        apply_assignments(cfg, ["train.num_steps.x=1"])


def test_clis_refuse_a_bad_set_in_one_line(capsys, tmp_path):
    out = str(tmp_path / "o")
    assert sweep.main(["--profile", "tiny", "--set", "nope=1", "--out", out]) == 2
    assert "unknown field 'nope'" in capsys.readouterr().err
    assert projection_study.main(["--profile", "quick", "--set", "nope=1", "--out", out]) == 2
    assert "unknown field 'nope'" in capsys.readouterr().err

"""``--set PATH=VALUE``: one way to change any typed configuration from the command line."""

import doctest
import re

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
    with pytest.raises(ValueError, match="PATH=VALUE"):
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


@pytest.mark.parametrize(
    ("assignment", "message"),
    [
        ("bandit_epsilon=abc", "--set bandit_epsilon: expected a number, got 'abc'"),
        ("trials_per_count=two", "--set trials_per_count: expected an integer, got 'two'"),
        ("trials_per_count=2.5", "--set trials_per_count: expected an integer, got 2.5"),
        ("seed=true", "--set seed: expected an integer, got True"),
        ("tasks=peg", "--set tasks: expected a JSON list"),
        ("tactile=3", "--set tactile: expected a string, got 3"),
    ],
)
def test_a_value_of_the_wrong_kind_is_refused_by_its_field(assignment, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[")):
        apply_assignments(profile("tiny"), [assignment])


def test_values_of_the_right_kind_pass_the_type_check():
    cfg = apply_assignments(
        profile("tiny"),
        ["bandit_epsilon=0", "ihp_dir=null", "dp_train_steps=null", 'tasks=["peg"]'],
    )
    assert cfg.bandit_epsilon == 0 and cfg.ihp_dir is None and cfg.tasks == ("peg",)
    dp = apply_assignments(
        DiffusionConfig.preset("tiny"), ["train.lr=1", "train.betas=[0.9, 0.99]"]
    )
    assert dp.train.lr == 1 and dp.train.betas == (0.9, 0.99)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--seed", "-1"], "seed must be a non-negative int, got -1"),
        (["--dp-steps", "0"], "dp_train_steps must be >= 1"),
        (["--arms", "gromp", "--ihp-dir", "/nonexistent-estimator"], "--ihp-dir /nonexistent-"),
        (["--set", "bandit_epsilon=2"], r"bandit settings: epsilon must be in \[0, 1\], got 2"),
        (["--set", "bandit_trials_per_update=0"], "bandit_trials_per_update must be >= 1"),
        (["--workers", "0"], "--workers must be >= 1, got 0"),
        (
            ["--inhand", "oracle", "--dp-inhand", "none", "--dp-frame", "tool", "--ihp-dir", "x"],
            r"ihp_dir \(x\) would not be used: no arm runs the in-hand estimator",
        ),
    ],
)
def test_the_sweep_refuses_bad_settings_before_it_writes_anything(capsys, tmp_path, args, message):
    out = tmp_path / "o"
    argv = ["--profile", "tiny", "--tasks", "peg", "--arms", "hold", "--out", str(out)]
    assert sweep.main([*argv, "--no-progress", "--no-report", *args]) == 2
    assert re.search(message, capsys.readouterr().err)
    assert not out.exists()  # so the corrected command runs in the same --out


def test_the_sweep_refuses_an_out_or_data_dir_that_is_a_file(capsys, tmp_path):
    f = tmp_path / "f.txt"
    f.write_text("x")
    base = ["--profile", "tiny", "--tasks", "peg", "--arms", "hold", "--no-progress"]
    assert sweep.main([*base, "--out", str(f)]) == 2
    assert f"--out {f} exists and is not a folder" in capsys.readouterr().err
    assert sweep.main([*base, "--out", str(tmp_path / "o"), "--data-dir", str(f)]) == 2
    assert f"--data-dir {f} exists and is not a folder" in capsys.readouterr().err

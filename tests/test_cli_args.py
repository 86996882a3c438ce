"""Benchmark commands refuse bad arguments when they are parsed, before any work, and
never destroy what a mistyped output path points at."""

from __future__ import annotations

import argparse
import subprocess
import sys

import pytest

from gromp_envs.cli_args import nonnegative_int, output_file, positive_int


def test_argument_types_name_the_problem(tmp_path):
    assert positive_int("3") == 3
    assert nonnegative_int("0") == 0
    for bad, fn, match in (
        ("0", positive_int, ">= 1"),
        ("-4", positive_int, ">= 1"),
        ("-1", nonnegative_int, ">= 0"),
        ("2.5", positive_int, "whole number"),
        ("many", nonnegative_int, "whole number"),
    ):
        with pytest.raises(argparse.ArgumentTypeError, match=match):
            fn(bad)
    assert output_file(str(tmp_path / "r.json")) == str(tmp_path / "r.json")
    with pytest.raises(argparse.ArgumentTypeError, match="does not exist"):
        output_file(str(tmp_path / "missing" / "r.json"))
    with pytest.raises(argparse.ArgumentTypeError, match="is a folder"):
        output_file(str(tmp_path))


@pytest.mark.parametrize(
    ("module", "argv", "match"),
    [
        ("benchmarks.experts", ["--episodes", "0"], "--episodes: must be >= 1"),
        ("benchmarks.manifold_demo", ["--trials", "0"], "--trials: must be >= 1"),
        ("benchmarks.train_time", ["--threads", "0"], "--threads: must be >= 1"),
        ("benchmarks.dp_quality", ["--heldout", "-1"], "--heldout: must be >= 0"),
        ("benchmarks.bandit_protocol", ["--task", "peg", "--workers", "-4"], ">= 1"),
        ("benchmarks.bandit_protocol", ["--versus-dp", "x", "--horizon", "0"], ">= 1"),
        ("benchmarks.regime_map", ["--dir", "bogus:ours=."], "unknown rung 'bogus'"),
        ("benchmarks.regime_map", ["--dir", "lab:ours=/no/such/sweep"], "not a sweep folder"),
        ("benchmarks.inhand_eval", ["--on", "synthetic", "--latency-iters", "0"], ">= 1"),
        ("benchmarks.inhand_eval", ["--json", "/no/such/dir/r.json"], "does not exist"),
    ],
)
def test_bad_counts_and_paths_fail_at_parse_time(module, argv, match, capsys, tmp_path):
    import importlib

    main = importlib.import_module(module).main
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert match in capsys.readouterr().err


def test_regime_map_refuses_a_dir_outside_the_rungs_asked(tmp_path, capsys):
    from benchmarks import regime_map

    with pytest.raises(SystemExit):
        regime_map.main(["--rungs", "ideal", "--dir", f"lab:ours={tmp_path}", "--report-only"])
    assert "not among --rungs" in capsys.readouterr().err
    assert not (tmp_path / "outputs").exists()


def test_inhand_eval_out_never_deletes_a_foreign_folder(tmp_path):
    from benchmarks import inhand_eval

    work = tmp_path / "results"
    work.mkdir()
    (work / "table.md").write_text("keep")
    with pytest.raises(FileExistsError, match="in-hand estimator checkpoint"):
        inhand_eval.main(["--on", "synthetic", "--out", str(work), "--no-progress"])
    assert (work / "table.md").read_text() == "keep"


def test_physics_values_are_checked_before_the_audit(capsys):
    from benchmarks import physics_audit

    with pytest.raises(SystemExit) as exc:
        physics_audit.main(["--tasks", "peg", "--quick", "--physics", "timestep=abc"])
    assert exc.value.code == 2
    assert "timestep must be a real number" in capsys.readouterr().err


def test_module_entry_points_print_one_line_errors():
    """``python -m benchmarks.X`` turns a user error into one line and status 2."""
    out = subprocess.run(
        [sys.executable, "-m", "benchmarks.bandit_protocol", "--task", "peg", "--dp", "/no/dp"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    assert (
        out.stderr.strip()
        .splitlines()[-1]
        .startswith("python -m benchmarks.bandit_protocol: error: --dp /no/dp")
    )

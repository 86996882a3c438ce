"""The benchmark sweep end to end on a miniature profile: arms, pairing, local pool, resume,
refusals (changed configuration, wrong data), a killed driver, the report, Ray."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks import pipeline, sweep
from benchmarks.config import BASE_ARMS, SweepConfig, manifold_variants, profile, resolve_arm
from gromp_envs.data import DatasetMismatchError, judge_version
from gromp_policies.bandit import ManifoldBandit
from tests.sweep_support import REPO
from tests.sweep_support import cli as _cli
from tests.sweep_support import rows as _rows
from tests.sweep_support import tiny as _tiny


def test_plan_and_seeds_pair_up():
    cfg = _tiny(replications=2)
    cells = sweep.plan_cells(cfg)
    assert [c.key for c in cells] == ["peg_r0_n002", "peg_r0_n003", "peg_r1_n002", "peg_r1_n003"]
    # each replication sees the whole pool in its own (stable) random order
    big = cfg.replace(demo_pool=100, demo_counts=(10, 100), prior_demos=10)
    orders = [sweep.demo_order(big, "peg", rep) for rep in range(2)]
    assert all(sorted(o) == list(range(100)) for o in orders)
    assert list(orders[0]) != list(orders[1])
    assert list(sweep.demo_order(big, "peg", 0)) == list(orders[0])
    assert sweep.trial_seed(cfg, cells[0], 0) == sweep.trial_seed(cfg, cells[0], 0)
    assert sweep.trial_seed(cfg, cells[0], 0) != sweep.trial_seed(cfg, cells[1], 0)


def test_derived_seeds_hash_every_key_in_full():
    cfg = _tiny()
    keys = [
        ("bandit", "peg", 0, arm)
        for arm in ("gromp", "gromp-oracle", "gromp-phase", "gromp-tool", "gromp-paper")
    ]
    keys += [("trial", "battery", 0, 20, 3), ("trial", "batt", 0, 20, 3), ("train", "peg", 0, 20)]
    keys += [("x", 1), ("x", "1"), ("x1",), (1, "x")]
    seeds = [sweep.derive_seed(cfg, *k) for k in keys]
    assert len(set(seeds)) == len(seeds)
    assert sweep.derive_seed(cfg, "bandit", "peg", 0, "gromp") == seeds[0]  # stable
    assert sweep.derive_seed(cfg.replace(seed=1), *keys[0]) != seeds[0]
    with pytest.raises(ValueError, match="non-negative ints or strings"):
        sweep.derive_seed(cfg, -1)


def test_pool_ids_name_everything_that_decides_the_data():
    cfg = _tiny()
    base = pipeline.demo_dataset_id("peg", cfg)
    fp = pipeline.physics_digest_for("peg", {"tactile": "direct"})
    assert base == f"gromp/peg-insertion/sweep-clean-direct-s0-n3-j{judge_version()}-p{fp[:8]}-v0"
    others = [
        cfg.replace(demo_pool=20, demo_counts=(10, 20), prior_demos=2),  # a larger pool
        cfg.replace(seed=1),
        cfg.replace(tactile="flow"),
        cfg.replace(demo_style="kinesthetic"),
        cfg.replace(dp_inhand="ihp"),  # gel images recorded
    ]
    ids = {pipeline.demo_dataset_id("peg", c) for c in others}
    assert len(ids) == len(others) and base not in ids
    assert pipeline.demo_dataset_id("usb", cfg).startswith("gromp/usb-insertion/")
    ident = pipeline.demo_identity("peg", cfg)
    assert (ident.task, ident.seed, ident.n_episodes, ident.tactile) == ("peg", 0, 3, "direct")
    assert (ident.tactile_rgb, ident.style) == (False, "clean")
    assert ident.judge_version == judge_version() >= 2 and ident.physics_digest == fp
    # the digest follows the env's configuration, not its id
    assert pipeline.physics_digest_for("peg", {"tactile": "flow"}) != fp


def test_arm_table_and_validation():
    cfg = _tiny()
    assert cfg.arms == BASE_ARMS
    specs = {a: resolve_arm(a, cfg) for a in BASE_ARMS}
    assert specs["gromp"].gromp and specs["gromp"].inhand == specs["gromp"].source == "ihp"
    assert specs["gromp-oracle"].inhand == "oracle" and specs["gromp-oracle"].upper_bound
    assert not specs["dp"].gromp and specs["dp"].source == "none"
    assert specs["hold"].controller == "hold" and not specs["hold"].needs_policy
    assert specs["expert"].upper_bound and specs["expert"].source == "oracle"
    assert cfg.needs_estimator and not cfg.replace(arms=("dp", "gromp-oracle")).needs_estimator
    assert resolve_arm("gromp", cfg.replace(inhand="oracle")).source == "oracle"
    with pytest.raises(ValueError, match="unknown arm"):
        cfg.replace(arms=("dp", "bogus"))
    with pytest.raises(ValueError, match="distinct"):
        cfg.replace(arms=("dp", "dp"))
    tool = resolve_arm("gromp-tool", cfg)
    assert tool.frame == "tool" and tool.variant == cfg.manifold == "goal" and tool.inhand == "ihp"
    for variant in manifold_variants():
        spec = resolve_arm(f"gromp-{variant}", cfg)
        assert spec.gromp and spec.variant == variant and spec.frame == "object"
    # gromp is the package's default GrOMP, gromp-paper the paper's method exactly
    assert not specs["gromp"].paper and specs["gromp-paper"].paper
    assert specs["gromp-paper"].variant == "paper" and specs["gromp-paper"].source == "ihp"
    assert pipeline.wrapper_options(specs["gromp-paper"], cfg) == {
        "inhand_every": 1,
        "std_gate": None,
    }
    assert pipeline.wrapper_options(specs["gromp"], cfg)["inhand_every"] == 4
    assert cfg.bandit_rule == ManifoldBandit.DEFAULT_RULE != "paper"
    with pytest.raises(ValueError, match="unknown bandit rule 'greedy'"):
        cfg.replace(bandit_rule="greedy")
    assert resolve_arm("gromp", cfg.replace(manifold="goal")).variant == "goal"
    with pytest.raises(ValueError, match="not a manifold variant"):
        cfg.replace(arms=("gromp-bogus",))
    with pytest.raises(ValueError, match="unknown manifold variant"):
        cfg.replace(manifold="bogus")
    with pytest.raises(ValueError, match="unknown task"):
        SweepConfig(tasks=("screwdriver",))
    with pytest.raises(ValueError, match="strictly increasing"):
        SweepConfig(demo_counts=(20, 10))
    with pytest.raises(ValueError, match="demo_pool"):
        SweepConfig(demo_counts=(10, 200))
    with pytest.raises(ValueError, match="demo_style"):
        SweepConfig(demo_style="sloppy")
    with pytest.raises(ValueError, match="unknown profile"):
        profile("huge")
    # the reported profiles measure with optical flow and the paper's in-hand estimator
    for name in ("paper", "quick"):
        assert profile(name).tactile == "flow" and profile(name).inhand == "ihp"


def test_dp_executes_the_sweeps_actions_per_prediction():
    cfg = profile("tiny", tasks=("peg",))
    assert pipeline.diffusion_config(cfg, 0).policy.n_action_steps == cfg.actions_per_prediction
    two = cfg.replace(actions_per_prediction=2)
    assert pipeline.diffusion_config(two, 0).policy.n_action_steps == 2


def test_job_graph_chains_only_the_bandit_arms():
    cfg = _tiny()
    graph = sweep.plan_jobs(cfg)
    deps = {k: set(v[1]) for k, v in graph.items()}
    assert deps["train/peg_r0_n003"] == {"demos/peg"}
    assert deps["eval/peg_r0_n003/gromp"] == {
        "demos/peg",
        "train/peg_r0_n003",
        "ihp/peg",
        "eval/peg_r0_n002/gromp",
    }
    assert "eval/peg_r0_n002/gromp-oracle" in deps["eval/peg_r0_n003/gromp-oracle"]
    assert "ihp/peg" not in deps["eval/peg_r0_n003/gromp-oracle"]
    assert deps["eval/peg_r0_n003/dp"] == {"demos/peg", "train/peg_r0_n003"}
    assert deps["eval/peg_r0_n003/hold"] == {"demos/peg"}
    assert deps["eval/peg_r0_n003/expert"] == {"demos/peg"}
    # the estimator's frame files are jobs of their own, recorded in parallel before training
    parts = {f"frames/peg/{p}" for p in ("sessions", *pipeline.IHP_ROLLOUT_KINDS)}
    assert deps["ihp/peg"] == parts and all(deps[p] == set() for p in parts)
    assert deps_of(cfg.replace(ihp_rollouts=0), "ihp/peg") == {"frames/peg/sessions"}
    assert deps_of(cfg.replace(ihp_dir="given"), "ihp/peg") == set()
    # without arms on the estimator there is no estimator job
    graph = sweep.plan_jobs(cfg.replace(arms=("dp", "gromp-oracle")))
    assert not any(k.startswith(("ihp/", "frames/")) for k in graph)


def deps_of(cfg, key):
    return set(sweep.plan_jobs(cfg)[key][1])


def test_every_arm_runs_on_the_same_seeds(local_run):
    out, results = local_run
    cfg = _tiny()
    rows = _rows(results)
    assert set(rows[0]) == set(sweep.RESULT_COLUMNS)
    assert len(rows) == len(cfg.demo_counts) * cfg.trials_per_count * len(cfg.arms)
    by_trial: dict = {}
    for r in rows:
        by_trial.setdefault((r["replication"], r["count"], r["trial"]), {})[r["arm"]] = r
    for arms in by_trial.values():
        assert set(arms) == set(cfg.arms)
        assert len({r["seed"] for r in arms.values()}) == 1
        for arm, r in arms.items():
            spec = resolve_arm(arm, cfg)
            assert (0 <= int(r["dim"]) <= 6) if spec.gromp else int(r["dim"]) == -1
            assert int(r["steps"]) <= cfg.max_episode_steps
            assert r["inhand"] == spec.source and r["profile"] == "tiny"
            assert r["tactile"] == "direct" and r["demo_style"] == "clean"
            assert int(r["judge_version"]) >= 1
    # each GrOMP arm has its own bandit, carried over from cell to cell
    first = json.loads((out / "cells" / "peg_r0_n002.json").read_text())["arms"]
    second = json.loads((out / "cells" / "peg_r0_n003.json").read_text())["arms"]
    for arm in ("gromp", "gromp-oracle"):
        assert first[arm]["prior_losses"] is not None and second[arm]["prior_losses"] is None
        assert len(second[arm]["bandit_history"]) == len(first[arm]["bandit_history"]) + 1
    assert first["dp"]["bandit_state"] is None
    data = json.loads((out / "data.json").read_text())["peg"]
    assert data["demos"]["dataset_id"] == pipeline.demo_dataset_id("peg", cfg)
    assert len(data["demos"]["digest"]) == 64 and len(data["estimator"]["digest"]) == 64


def test_ablation_arms_run_on_their_manifolds(tmp_path, local_run, data_dir):
    arms = ("gromp-tool", *(f"gromp-{v}" for v in manifold_variants()))
    cfg = _tiny(arms=arms, inhand="oracle", demo_counts=(3,), prior_demos=2)
    results = sweep.run_sweep(cfg, tmp_path, data_dir=data_dir, workers=1, progress=False)
    rows = _rows(results)
    assert [r["arm"] for r in rows] == list(arms)
    assert len({r["seed"] for r in rows}) == 1
    assert {(r["arm"], r["manifold"], r["frame"]) for r in rows} >= {
        ("gromp-tool", "goal", "tool"),
        ("gromp-goal", "goal", "object"),
        ("gromp-paper", "paper", "object"),
    }
    by_arm = {r["arm"]: r for r in rows}
    assert (by_arm["gromp-paper"]["projection"], by_arm["gromp-paper"]["bandit_rule"]) == (
        "hard",
        "paper",
    )
    assert by_arm["gromp-goal"]["projection"] == "tube"
    assert by_arm["gromp-phase"]["projection"] == "hard"  # the tube applies to one-chart PGAs
    assert by_arm["gromp-goal"]["bandit_rule"] == ManifoldBandit.DEFAULT_RULE
    cell = json.loads((tmp_path / "cells" / "peg_r0_n003.json").read_text())["arms"]
    # each arm's bandit prior comes from its own manifold
    assert cell["gromp-tool"]["prior_losses"] != cell["gromp-paper"]["prior_losses"]


def test_dp_reading_the_estimator_shares_it_with_gromp(tmp_path, data_dir):
    from gromp_policies.diffusion import PolicyConfig

    cfg = _tiny(
        dp_inhand="ihp", dp_frame="object", arms=("dp", "gromp"), demo_counts=(3,), prior_demos=2
    )
    graph = sweep.plan_jobs(cfg)
    assert "ihp/peg" in graph["train/peg_r0_n003"][1]
    assert "ihp/peg" in graph["eval/peg_r0_n003/dp"][1]
    assert f"-rgb-s0-n3-j{judge_version()}-p" in pipeline.demo_dataset_id("peg", cfg)
    if not hasattr(PolicyConfig(), "inhand_input"):
        with pytest.raises(ValueError, match="needs PolicyConfig.inhand_input"):
            sweep.run_sweep(cfg, tmp_path, data_dir=data_dir, workers=1, progress=False)
        return
    rows = _rows(sweep.run_sweep(cfg, tmp_path, data_dir=data_dir, workers=1, progress=False))
    assert [(r["arm"], r["inhand"], r["dp_inhand"], r["dp_frame"]) for r in rows] == [
        ("dp", "ihp", "ihp", "object"),
        ("gromp", "ihp", "ihp", "object"),
    ]


def test_quick_profile_runs_the_improved_dp_and_paper_dp_on_request():
    quick = profile("quick")
    assert (quick.dp_inhand, quick.dp_frame) == ("ihp", "object")
    cfg = pipeline.diffusion_config(quick, seed=0)
    assert (cfg.policy.inhand_input, cfg.policy.action_frame) == ("ihp", "object")
    paper_dp = profile("quick", dp_inhand="none")  # the object frame needs the in-hand input
    assert (paper_dp.dp_inhand, paper_dp.dp_frame) == ("none", "tool")
    assert pipeline.diffusion_config(paper_dp, seed=0).policy.action_frame == "tool"
    with pytest.raises(ValueError, match="dp_frame='object' needs dp_inhand='ihp'"):
        quick.replace(dp_inhand="none")
    with pytest.raises(ValueError, match="dp_frame must be"):
        quick.replace(dp_frame="world")


def test_rerun_resumes_without_recomputing(local_run, data_dir):
    out, results = local_run
    before = _rows(results)
    timing = (out / "timing.json").read_bytes()
    ran = []
    sweep.run_sweep(_tiny(), out, data_dir=data_dir, workers=1, on_cell=ran.append, progress=False)
    assert ran == []
    assert _rows(out / "results.csv") == before
    # a rerun that computed nothing keeps the record (and provenance) of the run that did
    assert (out / "timing.json").read_bytes() == timing
    # a lost cell is recomputed alone, with the same numbers
    (out / "cells" / "peg_r0_n003.json").unlink()
    sweep.run_sweep(_tiny(), out, data_dir=data_dir, workers=1, on_cell=ran.append, progress=False)
    assert [r["cell"]["count"] for r in ran] == [3]
    assert _rows(out / "results.csv") == before


def test_interrupted_sweep_resumes_to_the_same_results(tmp_path, local_run, data_dir):
    _, results = local_run

    def stop(cell):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(_tiny(), tmp_path, data_dir=data_dir, workers=1, on_cell=stop)
    assert len(list((tmp_path / "cells").glob("*.json"))) == 1
    # unfinished arms and the trained policy of the second cell are on disk
    assert list((tmp_path / "jobs").glob("*/*.json")) or list((tmp_path / "policies").iterdir())
    sweep.run_sweep(_tiny(), tmp_path, data_dir=data_dir, workers=1, progress=False)
    assert _rows(tmp_path / "results.csv") == _rows(results)
    assert not list((tmp_path / "policies").glob("*/sweep-policy.json"))


def test_crash_before_a_cell_is_assembled_loses_nothing(tmp_path, local_run, data_dir, monkeypatch):
    _, results = local_run
    real = sweep.assemble_cell
    calls = []

    def crash_on_second(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise OSError("disk full")
        return real(*args, **kwargs)

    monkeypatch.setattr(sweep, "assemble_cell", crash_on_second)
    with pytest.raises(OSError, match="disk full"):
        sweep.run_sweep(_tiny(), tmp_path, data_dir=data_dir, workers=1, progress=False)
    monkeypatch.setattr(sweep, "assemble_cell", real)
    assert len(list((tmp_path / "jobs" / "peg_r0_n003").glob("*.json"))) == len(BASE_ARMS)
    ran = []
    sweep.run_sweep(_tiny(), tmp_path, data_dir=data_dir, workers=1, on_cell=ran.append)
    assert [r["cell"]["count"] for r in ran] == [3]  # assembled from the saved arms, not rerun
    assert _rows(tmp_path / "results.csv") == _rows(results)


def test_changed_config_is_refused_in_one_line(local_run, data_dir):
    out, _ = local_run
    with pytest.raises(sweep.SweepError, match="another configuration.*seed"):
        sweep.run_sweep(_tiny(seed=5), out, data_dir=data_dir)
    proc = _cli(
        "--profile", "tiny", "--tasks", "peg", "--seed", "5", "--out", str(out),
        "--data-dir", str(data_dir), "--workers", "1", "--no-progress",
    )  # fmt: skip
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and "another configuration" in lines[0]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"tasks": ("usb",)}, "task: expected 'usb', found 'peg'"),
        ({"seed": 1}, "seed: expected 1, found 0"),
        ({"tactile": "flow"}, "tactile: expected 'flow', found 'direct'"),
    ],
)
def test_wrong_dataset_in_data_dir_is_refused(local_run, data_dir, tmp_path, change, message):
    # a copy of the peg/seed-0/direct pool placed where another sweep looks for its pool
    root = tmp_path / "data"
    cfg = _tiny()
    src = Path(data_dir) / pipeline.demo_dataset_id("peg", cfg)
    other = cfg.replace(**change)
    task = other.tasks[0]
    shutil.copytree(src, root / pipeline.demo_dataset_id(task, other))
    with pytest.raises(DatasetMismatchError, match=message):
        pipeline.ensure_demos(task, other, root)
    if "seed" in change:
        proc = _cli(
            "--profile", "tiny", "--tasks", "peg", "--seed", "1", "--out", str(tmp_path / "o"),
            "--data-dir", str(root), "--workers", "1", "--no-progress", "--arms", "hold",
        )  # fmt: skip
        assert proc.returncode == 2 and "Traceback" not in proc.stderr
        assert message in proc.stderr and "Expected [" in proc.stderr


def test_inhand_dataset_of_other_physics_is_refused(local_run, data_dir, tmp_path):
    cfg = _tiny()
    src = pipeline.inhand_path("peg", cfg, data_dir)
    assert pipeline.ensure_inhand("peg", cfg, data_dir) == src
    root = tmp_path / "data"
    dst = pipeline.inhand_path("peg", cfg, root)
    dst.parent.mkdir(parents=True)
    shutil.copy(src, dst)
    with pytest.raises(DatasetMismatchError, match="physics_digest: expected"):
        pipeline.ensure_inhand("peg", cfg, root)  # no identity record: not the sweep's
    record = json.loads(Path(str(src) + ".identity.json").read_text())
    record["physics_digest"] = "0" * 16
    Path(str(dst) + ".identity.json").write_text(json.dumps(record))
    with pytest.raises(DatasetMismatchError, match="found '0000000000000000'"):
        pipeline.ensure_inhand("peg", cfg, root)


def test_changed_data_is_refused_on_resume(local_run, data_dir, tmp_path):
    out, _ = local_run
    shutil.copytree(out, tmp_path / "o")
    record = json.loads((tmp_path / "o" / "data.json").read_text())
    record["peg"]["demos"]["digest"] = "0" * 64
    (tmp_path / "o" / "data.json").write_text(json.dumps(record))
    (tmp_path / "o" / "cells" / "peg_r0_n003.json").unlink()
    with pytest.raises(sweep.SweepError, match="demos of task 'peg' differ"):
        sweep.run_sweep(_tiny(), tmp_path / "o", data_dir=data_dir, workers=1, progress=False)


def test_a_second_sweep_on_the_same_folder_is_refused_while_the_first_runs(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    holder = subprocess.Popen(  # another process holding the folder's lock, as a sweep does
        [
            sys.executable,
            "-c",
            "import sys, time\n"
            "from pathlib import Path\n"
            "from benchmarks.sweep import output_lock\n"
            "with output_lock(Path(sys.argv[1])):\n"
            "    print('held', flush=True)\n"
            "    time.sleep(60)\n",
            str(out),
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(sweep.SweepError, match=r"another sweep is writing .*pid \d+"):
            sweep.run_sweep(_tiny(), out, data_dir=tmp_path / "d", workers=1, progress=False)
        assert not (out / "config.json").exists()  # refused before writing anything
    finally:
        holder.kill()
        holder.wait()
    with sweep.output_lock(out):  # the dead holder's lock is gone
        pass


def test_concurrent_sweeps_collect_a_pool_once(tmp_path):
    # Without the collection lock the second collector finds the first one's partial store or
    # dataset and fails; with it, it waits and reads the same pool.
    script = (
        "import sys\n"
        "from benchmarks import pipeline\n"
        "from benchmarks.config import profile\n"
        "pool = pipeline.ensure_demos('peg', profile('tiny', tasks=('peg',)), sys.argv[1])\n"
        "print(pool.digest)\n"
    )
    env = {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", script, str(tmp_path)],
            cwd=REPO,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err[-2000:] for _, err in outs]
    digests = {out.strip() for out, _ in outs}
    assert len(digests) == 1 and len(digests.pop()) == 64


@pytest.mark.parametrize(
    ("edit", "problem"),
    [
        (lambda c: {**c, "rows": []}, "'rows' must be a non-empty list"),
        (lambda c: {k: v for k, v in c.items() if k != "rows"}, r"misses \['rows'\]"),
        (lambda c: [], "not a JSON object"),
        (
            lambda c: {**c, "rows": [{**c["rows"][0], "success": "maybe"}, *c["rows"][1:]]},
            "row 0: success 'maybe'",
        ),
        (lambda c: {**c, "rows": c["rows"][1:]}, "trials per arm"),
    ],
)
def test_an_edited_cell_file_is_refused_by_name(local_run, data_dir, tmp_path, edit, problem):
    """A resume, the results file and the report never take a cell whose rows are missing,
    cut short or of the wrong kind: the file is named (not dropped, not a traceback)."""
    out, _ = local_run
    shutil.copytree(out, tmp_path / "o")
    cell = sorted((tmp_path / "o" / "cells").glob("*.json"))[0]
    cell.write_text(json.dumps(edit(json.loads(cell.read_text()))))
    with pytest.raises(sweep.SweepError, match=rf"{cell}: invalid sweep cell \({problem}"):
        sweep.run_sweep(_tiny(), tmp_path / "o", data_dir=data_dir, workers=1, progress=False)
    if problem != "trials per arm":  # the report checks each file's shape (no configuration)
        from benchmarks import report

        with pytest.raises(sweep.SweepError, match=str(cell)):
            report.load_cells(tmp_path / "o")


def test_the_report_names_what_is_missing_or_cut(local_run, tmp_path, capsys):
    from benchmarks import report

    out, results = local_run
    only = tmp_path / "only"
    only.mkdir()
    shutil.copy(results, only / "results.csv")
    assert report.main([str(only)]) == 2
    assert "holds no finished cells" in capsys.readouterr().err
    assert not list(only.glob("*.png"))  # refused before any figure is drawn
    cut = tmp_path / "cut"
    shutil.copytree(out, cut)
    text = (cut / "results.csv").read_text()
    (cut / "results.csv").write_text(text[: len(text) // 2])
    assert report.main([str(cut)]) == 2
    assert re.search(r"results.csv, line \d+: a row cut short", capsys.readouterr().err)
    assert report.main([str(cut / "results.csv")]) == 2
    assert "is a file: give the sweep's output folder" in capsys.readouterr().err
    part = tmp_path / "part"  # a sweep stopped after its first cell
    shutil.copytree(out, part)
    cells = sorted((part / "cells").glob("*.json"))
    assert len(cells) > 1
    for extra in cells[1:]:
        extra.unlink()
    lines = (part / "results.csv").read_text().splitlines()
    head = lines[0].split(",")
    kept = json.loads(cells[0].read_text())["rows"][0]
    key = [head.index(k) for k in ("task", "replication", "count")]
    rows = [
        ln
        for ln in lines[1:]
        if [ln.split(",")[i] for i in key]
        == [str(kept[k]) for k in ("task", "replication", "count")]
    ]
    assert rows
    (part / "results.csv").write_text("\n".join([lines[0], *rows]) + "\n")
    assert report.main([str(part)]) == 0
    summary = (part / "summary.md").read_text()
    assert f"**incomplete**: 1 of {len(cells)} cells finished" in summary
    full = tmp_path / "full"
    shutil.copytree(out, full)
    assert report.main([str(full)]) == 0
    assert "**incomplete**" not in (full / "summary.md").read_text()

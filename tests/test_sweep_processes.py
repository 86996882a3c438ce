"""benchmarks.sweep: processes - a killed driver leaves no workers, Ray backends match the local
pool, realism rungs, determinism from nothing, GPU requests."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from benchmarks import pipeline, report, sweep
from benchmarks.config import BASE_ARMS, profile
from gromp_envs.data import DatasetMismatchError
from tests.sweep_support import REPO
from tests.sweep_support import cli as _cli
from tests.sweep_support import rows as _rows
from tests.sweep_support import tiny as _tiny


def _descendants(pid: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(entry))
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.add(c)
            todo.append(c)
    return out


def _comm(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/comm").read_text()
    except OSError:
        return ""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _kill_driver_when_busy(args: list[str], is_worker, n_workers: int) -> set[int]:
    """Start a sweep driver, SIGKILL it once ``n_workers`` of its descendants are workers,
    and return every descendant it had then."""
    env = {**os.environ, "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}
    driver = subprocess.Popen(
        [sys.executable, "-m", "benchmarks.sweep", *args],
        cwd=REPO,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 180
        workers: set[int] = set()
        while time.monotonic() < deadline and len(workers) < n_workers:
            time.sleep(0.5)
            workers = {p for p in _descendants(driver.pid) if is_worker(p)}
        assert len(workers) >= n_workers, "the workers did not start"
        time.sleep(3.0)  # busy: the data check, then a long DP training
        return _descendants(driver.pid)
    finally:
        driver.send_signal(signal.SIGKILL)
        driver.wait()


def _wait_gone(pids: set[int], seconds: float) -> list[int]:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.2)
    return sorted(p for p in pids if _alive(p))


def _long_sweep_args(tmp_path, data_dir, *extra: str) -> list[str]:
    return [
        "--profile", "tiny", "--tasks", "peg", "--out", str(tmp_path / "o"),
        "--data-dir", str(data_dir), "--dp-steps", "100000", "--arms", "dp", "--counts", "2", "3",
        "--no-progress", "--no-report", *extra,
    ]  # fmt: skip


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_killed_driver_leaves_no_workers(local_run, data_dir, tmp_path):
    # two trainings run at once on the pool's two workers when the driver is killed
    everyone = _kill_driver_when_busy(
        _long_sweep_args(tmp_path, data_dir, "--workers", "2"),
        lambda p: "python" in _comm(p) and "resource_tracker" not in _cmdline(p),
        n_workers=2,
    )
    t0 = time.monotonic()
    survivors = _wait_gone(everyone, 10)
    for p in survivors:  # do not leave them running if the test fails
        os.kill(p, signal.SIGKILL)
    assert survivors == []
    assert time.monotonic() - t0 < 5


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_killed_ray_local_driver_leaves_no_workers(local_run, data_dir, tmp_path):
    pytest.importorskip("ray")
    everyone = _kill_driver_when_busy(
        _long_sweep_args(tmp_path, data_dir, "--workers", "2", "--ray-address", "local"),
        lambda p: "ray::run_job" in _cmdline(p),
        n_workers=2,
    )
    workers = {p for p in everyone if "ray::run_job" in _cmdline(p)}
    assert len(workers) >= 2
    survivors = _wait_gone(workers, 10)
    # Ray's own node agents notice the dead raylet later (about two minutes here)
    rest = _wait_gone(everyone - workers, 240)
    for p in survivors + rest:
        os.kill(p, signal.SIGKILL)
    assert survivors == [] and rest == []


def test_report_writes_figures_and_table(local_run):
    out, _ = local_run
    paths = report.make_report(out)
    for name, path in paths.items():
        assert path.exists() and path.stat().st_size > 0, name
    text = paths["summary"].read_text()
    assert "## peg" in text and "| 2 |" in text and "| 3 |" in text and "| all |" in text
    assert "judge version" in text and "tactile mode `direct`" in text
    assert "`gromp` ihp" in text and "`gromp-oracle` oracle" in text
    assert "GrOMP - DP (paired, p)" in text and "p = " in text
    # every cell of the table carries k/n and a Wilson interval
    row = next(line for line in text.splitlines() if line.startswith("| all |"))
    assert row.count("/2 = ") == len(BASE_ARMS)
    # the quotable tables are the summary's, and its compact trials file gives them back
    tables = paths["tables"].read_text()
    assert (
        tables.strip().splitlines()[2:]
        == text[text.index("| demos |") :].splitlines()[: len(tables.strip().splitlines()) - 2]
    )
    rows = report.read_trials(paths["trials"])
    assert len(rows) == len(report.load_rows(out))
    assert report.tables_markdown(rows, list(BASE_ARMS)) == tables
    (out / "bad.csv").write_text("task,arm\npeg,dp\n")
    with pytest.raises(ValueError, match="not a trials file"):
        report.read_trials(out / "bad.csv")


def test_ray_backend_matches_local_pool(tmp_path, local_run, data_dir):
    ray = pytest.importorskip("ray")
    _, local_results = local_run
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        results = sweep.run_sweep(
            _tiny(), tmp_path, data_dir=data_dir, ray_address="local", progress=False
        )
    finally:
        ray.shutdown()
    # same seeds, same jobs: Ray reproduces the local pool's trials (floats to round-off)
    ray_rows, pool_rows = _rows(results), _rows(local_results)
    assert len(ray_rows) == len(pool_rows)
    for a, b in zip(ray_rows, pool_rows):
        for key in sweep.RESULT_COLUMNS:
            if key.startswith("residual"):
                assert float(a[key]) == pytest.approx(float(b[key]), rel=1e-6, abs=1e-9)
            else:
                assert a[key] == b[key], key


def test_a_sweep_at_a_realism_rung(tmp_path, data_dir):
    """``realism`` reaches every env of a sweep: its pool is another dataset (the rung is in its
    identity), its rows name the rung, and the privileged expert still does the task."""
    from benchmarks import pipeline

    lab = _tiny(realism="lab", arms=("dp", "hold", "expert"), max_predictions=16)
    assert pipeline.demo_dataset_id("peg", lab) != pipeline.demo_dataset_id("peg", _tiny())
    assert pipeline.demo_identity("peg", lab).realism == "lab"
    results = sweep.run_sweep(lab, tmp_path, data_dir=data_dir, workers=1, progress=False)
    rows = _rows(results)
    assert rows and {r["realism"] for r in rows} == {"lab"}
    expert = [int(r["success"]) for r in rows if r["arm"] == "expert"]
    assert sum(expert) == len(expert)
    assert not any(int(r["success"]) for r in rows if r["arm"] == "hold")
    with pytest.raises(ValueError, match="unknown realism rung 'lab2'"):
        _tiny(realism="lab2")


def test_estimator_trains_on_expert_rollouts_of_its_own_seeds(local_run, data_dir, tmp_path):
    """The sweep's estimator sees the expert, kinesthetic and command-error rollouts (one of
    each in the tiny profile) on seeds apart from the trials', identity-checked like the
    handling sessions; ``ihp_rollouts=0`` trains on the sessions alone."""
    from gromp_envs.data import load_inhand

    cfg = _tiny()
    paths = pipeline.ensure_inhand_rollouts("peg", cfg, data_dir)
    assert [f"-{k}-s" in p.name for p, k in zip(paths, pipeline.IHP_ROLLOUT_KINDS)] == [True] * 3
    trial_seeds = {sweep.trial_seed(cfg, c, t) for c in sweep.plan_cells(cfg) for t in range(3)}
    for path, kind in zip(paths, pipeline.IHP_ROLLOUT_KINDS, strict=True):
        _img, _se2, meta = load_inhand(path)
        assert meta["base_seed"] == pipeline.inhand_rollouts_seed(cfg, "peg", kind)
        assert len(meta["session_seeds"]) == cfg.ihp_rollouts
        assert not set(meta["session_seeds"]) & trial_seeds
    estimator = pipeline.ensure_estimator("peg", cfg, data_dir)  # the tiny sweep's, cached
    manifest = json.loads((Path(estimator.path) / "sweep-estimator.json").read_text())
    assert manifest["rollouts"] == [str(p) for p in paths]
    assert pipeline.ensure_inhand_rollouts("peg", cfg.replace(ihp_rollouts=0), data_dir) == []
    assert pipeline.ihp_config("nut", cfg).spin and not pipeline.ihp_config("peg", cfg).spin
    record = Path(str(paths[0]) + ".identity.json")
    saved = record.read_text()
    try:
        record.write_text(json.dumps({**json.loads(saved), "physics_digest": "0" * 16}))
        with pytest.raises(DatasetMismatchError, match="found '0000000000000000'"):
            pipeline.ensure_inhand_rollouts("peg", cfg, data_dir)
    finally:
        record.write_text(saved)


def test_two_runs_from_nothing_give_the_same_trials(tmp_path, local_run, data_dir):
    """Determinism end to end: a second tiny sweep in an empty data directory collects the
    demonstrations and the in-hand frames again, trains the estimator and the policies again,
    with another worker count, and gives every trial of every arm as the first run did, with
    the same estimator and demonstration digests."""
    from gromp_envs.data import load_inhand

    _, first = local_run
    second = sweep.run_sweep(_tiny(), tmp_path / "o", data_dir=tmp_path / "d", workers=1,
                             progress=False)  # fmt: skip
    assert _rows(second) == _rows(first)
    a = json.loads((Path(first).parent / "data.json").read_text())["peg"]
    b = json.loads((tmp_path / "o" / "data.json").read_text())["peg"]
    assert a["estimator"]["digest"] == b["estimator"]["digest"]
    # the frame files, recorded as parallel jobs in the first run and one after another here,
    # hold the same frames and metadata but for the collection time they record
    assert a["estimator"]["dataset_digest"] == b["estimator"]["dataset_digest"]
    second_files = sorted((tmp_path / "d" / "gromp" / "inhand").glob("*.npz"))
    assert len(second_files) == 4
    for path in second_files:
        x, y = (load_inhand(p) for p in (path, Path(data_dir) / "gromp" / "inhand" / path.name))
        assert np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1]), path.name
        timeless = [
            json.dumps({k: v for k, v in m[2].items() if k != "collection_seconds"},
                       sort_keys=True, default=lambda v: np.asarray(v).tolist())
            for m in (x, y)
        ]  # fmt: skip
        assert timeless[0] == timeless[1], path.name
    assert a["demos"]["digest"] == b["demos"]["digest"]


@pytest.mark.slow
def test_tiny_sweep_on_a_separately_started_ray_head(tmp_path, local_run, data_dir):
    """``ray start --head`` in its own process, then the sweep with ``--ray-address auto``:
    the same trials as the local pool, and on a CPU-only cluster no job asks for a GPU."""
    pytest.importorskip("ray")
    ray_cli = Path(sys.executable).with_name("ray")
    if not ray_cli.exists():
        pytest.skip("no `ray` command next to this interpreter")
    import tempfile

    # a session folder of its own, with a short path (Unix socket paths stop at 107 bytes)
    tmp_ray = Path(tempfile.mkdtemp(prefix="gr-ray-", dir="/tmp"))
    env = {**os.environ, "RAY_TMPDIR": str(tmp_ray), "RAY_USAGE_STATS_ENABLED": "0"}
    start = [str(ray_cli), "start", "--head", "--num-cpus=2", "--include-dashboard=false"]
    started = subprocess.run(
        [*start, f"--temp-dir={tmp_ray}"], env=env, capture_output=True, text=True, timeout=180
    )
    assert started.returncode == 0, started.stderr[-2000:]
    try:
        os.environ["RAY_TMPDIR"] = str(tmp_ray)  # what `--ray-address auto` reads
        proc = _cli(
            "--profile", "tiny", "--tasks", "peg", "--out", str(tmp_path / "o"),
            "--data-dir", str(data_dir), "--ray-address", "auto", "--no-progress",
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr[-2000:]
        ray_rows, pool_rows = _rows(tmp_path / "o" / "results.csv"), _rows(local_run[1])
        assert [(r["arm"], r["seed"], r["success"], r["steps"]) for r in ray_rows] == [
            (r["arm"], r["seed"], r["success"], r["steps"]) for r in pool_rows
        ]
    finally:
        os.environ.pop("RAY_TMPDIR", None)
        subprocess.run([str(ray_cli), "stop", "--force"], env=env, capture_output=True, timeout=120)
        shutil.rmtree(tmp_ray, ignore_errors=True)


def test_training_jobs_ask_ray_for_a_gpu_only_on_a_gpu_cluster_and_preset():
    backend = object.__new__(sweep.RayBackend)
    cell = sweep.plan_cells(_tiny())[0]
    train = sweep.Job("train", "peg", cell)
    evaluate = sweep.Job("eval", "peg", cell, "dp")
    paper, quick = profile("paper"), profile("quick")
    backend.gpus = 1
    assert backend.resources(train, paper) == {"num_cpus": 1.0, "num_gpus": 1.0}
    assert backend.resources(evaluate, paper) == {"num_cpus": 1.0}
    assert backend.resources(train, quick) == {"num_cpus": 1.0}  # a CPU preset
    backend.gpus = 0
    assert backend.resources(train, paper) == {"num_cpus": 1.0}


def test_wide_sessions_spread_the_part_further_along_the_pads(data_dir):
    """``ihp_wide_sessions`` adds handling sessions whose regrasps place the part beyond the
    default sessions' range along the pads, and widens the estimator's training range in y
    only; at 0 (every profile's default) nothing changes: no frame part, no config field."""
    from benchmarks import stage_inhand
    from benchmarks.inhand_eval_rollouts import in_range, operating_range
    from gromp_envs.data import load_inhand

    cfg = _tiny(ihp_sessions=6)
    assert "ihp_wide_sessions" not in cfg.to_dict()
    assert "sessions-wide" not in stage_inhand.frame_parts(cfg)
    assert stage_inhand.estimator_range_widen(cfg) is None
    wide = cfg.replace(ihp_wide_sessions=6)
    assert wide.to_dict()["ihp_wide_sessions"] == 6
    assert stage_inhand.frame_parts(wide)[:2] == ("sessions", "sessions-wide")
    assert stage_inhand.estimator_range_widen(wide) == stage_inhand.WIDE_REGRASP_WIDEN
    with pytest.raises(ValueError, match="ihp_wide_sessions must be >= 0, got -1"):
        cfg.replace(ihp_wide_sessions=-1)
    with pytest.raises(ValueError, match="no wide sessions to record"):
        stage_inhand.ensure_inhand_wide("peg", cfg, data_dir)

    centre, half = operating_range("peg")
    _, half_wide = operating_range("peg", stage_inhand.WIDE_REGRASP_WIDEN)
    np.testing.assert_allclose(half_wide, half * [2.0, 1.0, 1.0])
    default_path = stage_inhand.ensure_frame_part("peg", cfg, data_dir, "sessions")
    wide_path = stage_inhand.ensure_frame_part("peg", wide, data_dir, "sessions-wide")
    assert "-wide4x2x6-" in wide_path.name and wide_path != default_path
    _, se2_default, _ = load_inhand(default_path)
    _, se2_wide, meta = load_inhand(wide_path)
    assert len(meta["session_seeds"]) == 6
    y_default = np.abs(se2_default[:, 0] - centre[0]).max()
    y_wide = np.abs(se2_wide[:, 0] - centre[0]).max()
    assert y_wide > half[0] and y_wide > y_default + 1e-3  # held frames beyond the old range
    outside = se2_wide[~in_range("peg", se2_wide)]
    assert len(outside) and in_range("peg", outside, stage_inhand.WIDE_REGRASP_WIDEN).any()


def test_a_sweep_with_wide_sessions_trains_its_estimator_on_them(tmp_path, data_dir):
    """The wide sessions are a frame job of the sweep's own; its estimator trains on them
    (listed after the handling sessions) and is cached apart from the default estimator."""
    from benchmarks import stage_inhand

    cfg = _tiny(ihp_wide_sessions=1, arms=("dp", "gromp"))
    results = sweep.run_sweep(cfg, tmp_path, data_dir=data_dir, workers=1, progress=False)
    assert {r["arm"] for r in _rows(results)} == {"dp", "gromp"}
    estimator = pipeline.ensure_estimator("peg", cfg, data_dir)
    manifest = json.loads((Path(estimator.path) / "sweep-estimator.json").read_text())
    assert manifest["rollouts"][0] == str(stage_inhand.ensure_inhand_wide("peg", cfg, data_dir))
    assert estimator.path != pipeline.ensure_estimator("peg", _tiny(), data_dir).path

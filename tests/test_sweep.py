"""The benchmark sweep end to end on a miniature profile: local pool, Ray, resume, report."""

from __future__ import annotations

import csv
import json

import pytest

from benchmarks import report, sweep
from benchmarks.config import SweepConfig, profile


def _tiny() -> SweepConfig:
    # two replications -> two chains, so the local pool really runs two workers
    return profile("tiny", tasks=("peg",), replications=2)


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("demos")


@pytest.fixture(scope="module")
def local_run(tmp_path_factory, data_dir):
    out = tmp_path_factory.mktemp("sweep-local")
    results = sweep.run_sweep(_tiny(), out, data_dir=data_dir, workers=2)
    return out, results


def test_plan_and_seeds_pair_up():
    cfg = _tiny()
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


def test_config_validation():
    with pytest.raises(ValueError, match="unknown task"):
        SweepConfig(tasks=("screwdriver",))
    with pytest.raises(ValueError, match="strictly increasing"):
        SweepConfig(demo_counts=(20, 10))
    with pytest.raises(ValueError, match="demo_pool"):
        SweepConfig(demo_counts=(10, 200))
    with pytest.raises(ValueError, match="unknown profile"):
        profile("huge")


def test_local_pool_writes_every_trial(local_run):
    out, results = local_run
    cfg = _tiny()
    rows = _rows(results)
    expected = len(cfg.tasks) * cfg.replications * len(cfg.demo_counts) * cfg.trials_per_count * 2
    assert len(rows) == expected
    assert set(rows[0]) == set(sweep.RESULT_COLUMNS)
    by_seed: dict = {}
    for r in rows:
        by_seed.setdefault((r["replication"], r["count"], r["trial"]), {})[r["method"]] = r
    for pair in by_seed.values():
        assert set(pair) == {"dp", "gromp"}
        assert pair["dp"]["seed"] == pair["gromp"]["seed"]
        assert 0 <= int(pair["gromp"]["arm"]) <= 6
        assert int(pair["dp"]["steps"]) <= cfg.max_episode_steps
    # the bandit carries over from cell to cell within a replication
    first = json.loads((out / "cells" / "peg_r0_n002.json").read_text())
    second = json.loads((out / "cells" / "peg_r0_n003.json").read_text())
    assert first["prior_losses"] is not None and second["prior_losses"] is None
    assert len(second["bandit_history"]) == len(first["bandit_history"]) + cfg.trials_per_count


def test_rerun_resumes_without_recomputing(local_run, data_dir):
    out, results = local_run
    before = _rows(results)
    ran = []
    sweep.run_sweep(_tiny(), out, data_dir=data_dir, workers=1, on_cell=ran.append)
    assert ran == []
    assert _rows(out / "results.csv") == before
    # a killed sweep: drop one finished cell, the rerun computes only that one
    (out / "cells" / "peg_r1_n003.json").unlink()
    sweep.run_sweep(_tiny(), out, data_dir=data_dir, workers=1, on_cell=ran.append)
    assert [r["cell"]["count"] for r in ran] == [3]
    assert _rows(out / "results.csv") == before


def test_other_config_in_same_dir_is_refused(local_run, data_dir):
    out, _ = local_run
    with pytest.raises(ValueError, match="another configuration"):
        sweep.run_sweep(_tiny().replace(seed=5), out, data_dir=data_dir)


def test_report_writes_figures_and_table(local_run):
    out, _ = local_run
    paths = report.make_report(out)
    for name, path in paths.items():
        assert path.exists() and path.stat().st_size > 0, name
    text = paths["summary"].read_text()
    assert "## peg" in text and "| 2 |" in text and "| 3 |" in text


def test_ray_backend_matches_local_pool(tmp_path, local_run, data_dir):
    ray = pytest.importorskip("ray")
    _, local_results = local_run
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
        results = sweep.run_sweep(_tiny(), tmp_path, data_dir=data_dir, ray_address="local")
    finally:
        ray.shutdown()
    # same seeds, same cells: Ray reproduces the local pool's trials (floats to round-off)
    ray_rows, pool_rows = _rows(results), _rows(local_results)
    assert len(ray_rows) == len(pool_rows)
    for a, b in zip(ray_rows, pool_rows):
        for key in sweep.RESULT_COLUMNS:
            if key.startswith("residual"):
                assert float(a[key]) == pytest.approx(float(b[key]), rel=1e-6, abs=1e-9)
            else:
                assert a[key] == b[key], key

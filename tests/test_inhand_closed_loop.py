"""benchmarks.inhand_closed_loop: the estimate's closed-loop statistics and a tiny run."""

import json

import numpy as np
import pytest

from benchmarks import inhand_closed_loop as icl
from benchmarks.study_kernel import get_study, run_study


def _row(est, truth, std, success=True):
    return {"success": success, "estimates": [list(est) + list(truth) + list(std)]}


def test_estimate_summary_wraps_angles_and_counts_against_the_reported_std():
    mm, deg = 1e-3, np.deg2rad(1.0)
    rows = [
        # errors: y +1 mm, z -3 mm, theta -0.5 deg across the +-pi seam
        _row(
            [1 * mm, 0.0, np.pi - 0.25 * deg],
            [0.0, 3 * mm, -np.pi + 0.25 * deg],
            [1 * mm, 1 * mm, 0.5 * deg],
        ),
        # errors 0 / +1 mm / +2 deg, reported std 0.1 mm / 0.1 mm / 3 deg
        _row([0.0, 1 * mm, 2 * deg], [0.0, 0.0, 0.0], [0.1 * mm, 0.1 * mm, 3 * deg]),
    ]
    e = icl.estimate_summary(rows)
    assert e["estimates"] == 2
    np.testing.assert_allclose(e["mae"], [0.5, 2.0, 1.25], atol=1e-9)
    # within 2 std: y both (1 <= 2, 0 <= 0.2), z neither (3 > 2, 1 > 0.2), theta both
    # (0.5 <= 1 across the seam, 2 <= 6)
    np.testing.assert_allclose(e["within_2std"], [1.0, 0.0, 1.0])
    # the default gate (1 mm, 1 mm, 2 deg): 1 mm is not above 1 mm; 3 deg is above 2 deg
    np.testing.assert_allclose(e["gated"], [0.0, 0.0, 0.5])
    empty = icl.estimate_summary([{"success": False}])
    assert empty["estimates"] == 0 and np.isnan(empty["mae"]).all()


def test_travel_is_the_largest_distance_from_the_reset_pose():
    truth = np.array([[0.0, 0.0, np.pi - 0.01], [2e-3, -1e-3, -np.pi + 0.01], [1e-3, 0.0, np.pi]])
    np.testing.assert_allclose(icl._travel(truth), [2.0, 1.0, np.rad2deg(0.02)], atol=1e-9)
    assert icl._travel(np.zeros((0, 3))).tolist() == [0.0, 0.0, 0.0]


@pytest.mark.parametrize(
    "change, match",
    [
        ({"task": "gear"}, "unknown task 'gear'"),
        ({"setting": "lab"}, "unknown setting 'lab'"),
        ({"arms": ("dp", "hold")}, "arms must be distinct names"),
        ({"arms": ("dp", "dp")}, "arms must be distinct names"),
        ({"dim": 7}, "dim must be in 0..6"),
        ({"trials": 0}, "trials must be >= 1"),
    ],
)
def test_bad_settings_are_refused_by_name(change, match):
    with pytest.raises(ValueError, match=match):
        icl.ClosedLoopConfig(**change)


def test_a_policy_is_required():
    with pytest.raises(ValueError, match="needs a trained Diffusion Policy"):
        icl._setup(icl.ClosedLoopConfig(task="peg", dp=None))


def test_tiny_study_end_to_end(tmp_path, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    from benchmarks.protocol_setup import protocol_config, protocol_setup

    data = str(tmp_path / "data")
    sweep = protocol_config("peg", "ours", 3, 2, 0, "tiny")
    protocol_setup(sweep, "peg", "default", {}, None, data, tmp_path / "dp", log=lambda *a: None)
    config = icl.ClosedLoopConfig(
        task="peg", dp=str(tmp_path / "dp"), data_dir=data, demos=3, trials=2, profile="tiny"
    )
    assert "inhand-closed-loop" in get_study("inhand-closed-loop").name
    run = run_study("inhand-closed-loop", config, tmp_path / "out", log=lambda *a: None)
    assert run.ran == 6 and [r["arm"] for r in run.rows] == ["dp", "gromp", "gromp-oracle"] * 2
    seeds = {r["trial"]: r["seed"] for r in run.rows}
    assert all(r["seed"] == seeds[r["trial"]] for r in run.rows)  # same seeds in every arm
    for r in run.rows:
        assert len(r["travel"]) == 3 and min(r["travel"]) >= 0
        if r["arm"] != "gromp":
            assert "estimates" not in r
            continue
        e = np.array(r["estimates"])
        assert e.shape[1] == 9 and 1 <= len(e) <= r["steps"] + 1
        # the truth the estimator was scored against is the trial's own in-hand pose: it never
        # moved further from the reset pose than the trial's travel
        moved = np.abs(e[:, 3:6] - e[0, 3:6]).max(axis=0) * [1e3, 1e3, np.rad2deg(1.0)]
        assert (moved <= np.array(r["travel"]) + 1e-9).all()
        assert np.isfinite(e[:, 6:9]).all() and (e[:, 6:9] > 0).all()  # the reported std
    assert "GrOMP at dim" in run.text and "| gromp-oracle |" in run.text
    # resumes, and refuses a folder of other settings, naming what changed
    again = run_study("inhand-closed-loop", config, tmp_path / "out", log=lambda *a: None)
    assert again.ran == 0 and again.text == run.text
    ident = json.loads((tmp_path / "out" / "identity.json").read_text())
    assert ident["study"] == "inhand-closed-loop" and ident["estimator"]
    other = icl.ClosedLoopConfig(**{**config.__dict__, "dim": (ident["dim"] + 1) % 7})
    with pytest.raises(ValueError, match="dim"):
        run_study("inhand-closed-loop", other, tmp_path / "out", log=lambda *a: None)


def test_recorder_keeps_estimate_truth_and_std_and_can_hide_the_std():
    from gromp_policies.lie import inhand_se2_to_matrix

    class Fake:
        last_std = np.array([1e-3, 2e-3, 0.1])
        resets = 0

        def reset(self):
            self.resets += 1

        def __call__(self, obs, info):
            return inhand_se2_to_matrix(np.array([0.01, 0.02, 0.3]))

    fake = Fake()
    rec = icl.EstimateRecorder(fake)
    info = {"inhand_se2": np.array([0.011, 0.02, 0.25])}
    obs = {"frame": 1}
    rec(obs, info)
    rec(obs, info)  # the same frame twice: recorded once
    rec({"frame": 2}, info)
    assert len(rec.rows) == 2
    np.testing.assert_allclose(rec.rows[0], [0.01, 0.02, 0.3, 0.011, 0.02, 0.25, 1e-3, 2e-3, 0.1])
    assert rec.last_std is fake.last_std
    rec.reset()
    assert fake.resets == 1
    hidden = icl.EstimateRecorder(fake, expose_std=False)
    hidden(obs, info)
    assert hidden.last_std is None  # the wrapper's std gate cannot see it ...
    np.testing.assert_allclose(hidden.rows[0][6:], [1e-3, 2e-3, 0.1])  # ... the record still has it


def test_travel_error_correlation_is_spearmans_per_coordinate():
    from scipy.stats import spearmanr

    rng = np.random.default_rng(0)
    rows = []
    for _ in range(8):
        travel = rng.uniform(0, 5, 3)
        err = rng.normal(size=(4, 3)) * 1e-3
        truth = rng.normal(size=(4, 3)) * 1e-3
        std = np.full((4, 3), 1e-3)
        rows.append({"travel": travel.tolist(), "estimates": np.c_[truth + err, truth, std]})
    rho = icl.travel_error_correlation(rows)
    t = np.array([r["travel"] for r in rows])
    mae = np.array([np.abs(r["estimates"][:, :3] - r["estimates"][:, 3:6]).mean(0) for r in rows])
    for k in range(3):
        assert rho[k] == pytest.approx(spearmanr(t[:, k], mae[:, k]).statistic)
    assert np.isnan(icl.travel_error_correlation(rows[:2])).all()


def test_estimate_by_offset_shows_an_estimate_that_saturates():
    """Binned by the true offset along the pads (units of the default training range), an
    estimate that follows the truth inside the range and stops at its edge reads short of the
    truth only in the bins beyond it; offsets on both sides fold together."""
    from benchmarks.inhand_eval_rollouts import operating_range

    centre, half = operating_range("nut")
    h = half[0]
    true_y = centre[0] + np.array([0.2, -0.2, 0.7, -0.7, 1.2, -1.2, 2.5]) * h
    est_y = centre[0] + np.clip(true_y - centre[0], -h, h)  # saturates at the range's edge
    rows = [
        {"estimates": [[ey, 0.0, 0.0, ty, 0.0, 0.0, 1e-4, 1e-4, 1e-3]]}
        for ey, ty in zip(est_y, true_y, strict=True)
    ]
    bins = {b["bin"]: b for b in icl.estimate_by_offset(rows, "nut")}
    assert list(bins) == ["0-0.5x", "0.5-1x", "1-1.5x", ">= 2x"]  # the empty 1.5-2x bin is left out
    assert bins["0-0.5x"]["estimates"] == 2 and bins[">= 2x"]["estimates"] == 1
    for name in ("0-0.5x", "0.5-1x"):
        assert bins[name]["mae"] == pytest.approx(0.0, abs=1e-9)
        assert bins[name]["estimate"] == pytest.approx(bins[name]["true"])
    assert bins["1-1.5x"]["true"] == pytest.approx(1.2 * h * 1e3)
    assert bins["1-1.5x"]["estimate"] == pytest.approx(h * 1e3)
    assert bins[">= 2x"]["mae"] == pytest.approx(1.5 * h * 1e3)

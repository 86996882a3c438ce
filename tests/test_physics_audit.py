"""The physics audit's measurements on the real tasks: sticking grasp, slip onset, elastic gel,
pads off the fixture (``benchmarks.physics_audit``)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import gromp_envs  # noqa: F401
from benchmarks import physics_audit as pa
from gromp_envs.tasks.registry import TASKS as BUILTIN_TASKS

TASK_IDS = {name: task.env_id for name, task in BUILTIN_TASKS.items()}


@pytest.fixture(scope="module", params=sorted(TASK_IDS))
def env(request):
    e = gym.make(TASK_IDS[request.param], tactile="direct")
    yield e
    e.close()


def test_first_failing_and_inhand_change():
    assert pa.first_failing([0.0, 1.0, 2.0], [1.0, 0.5, 0.2]) == 2.0
    assert pa.first_failing([0.0, 1.0], [1.0, 0.9]) == math.inf
    T0, T1 = np.eye(4), np.eye(4)
    T1[:3, 3] = [0.003, 0.004, 0.0]
    c, s = math.cos(0.1), math.sin(0.1)
    T1[:3, :3] = [[1, 0, 0], [0, c, -s], [0, s, c]]
    dp, dr = pa.inhand_change(T0, T1)
    assert dp == pytest.approx(0.005) and dr == pytest.approx(0.1)


def test_slip_onset_is_two_mu_f_grip(env):
    """Both pads together hold up to 2 mu F_grip, along the fingers and along the pads."""
    for axis in (1, 2):
        onset, expected = pa.slip_onset(env, axis)
        assert onset == pytest.approx(expected, rel=0.1)
        assert expected == pytest.approx(pa.slip_load(env.unwrapped), rel=0.1)


def test_grasp_sticks_below_the_slip_load(env):
    """No creep: <= 0.02 mm over a 25.6 s episode under gravity, <= 0.05 mm in 10 s at 60 % of
    the slip load."""
    assert pa.creep(env, 25.6, 0.0, 2, seed=0) <= 2e-5
    for axis in (1, 2):
        assert pa.creep(env, 10.0, 0.6, axis, seed=1) <= 5e-5


def test_handoffs_keep_the_pads_off_the_fixture(env):
    r = pa.reset_audit(env, 10, seed=100)
    assert r["resets_touching"] == 0
    assert r["settle_mm"] < 0.5 and r["settle_deg"] < 1.0


@pytest.mark.parametrize("task", ["peg", "battery"])
def test_gel_carries_the_load_and_springs_back(task):
    r = pa.gel_response(TASK_IDS[task], "direct")
    # the gel's traction carries the load MuJoCo's contacts put on its active area
    assert r["loaded_ratio"] == pytest.approx(1.0, rel=0.2)
    assert r["rest_ratio"] == pytest.approx(1.0, rel=0.2)
    # loaded, slid, unloaded: back to the rest shear
    assert r["slid_mm"] > 0.05 and r["loaded_shear_mm"] > 5 * r["rest_shear_mm"]
    assert abs(r["after_unload_mm"] - r["rest_shear_mm"]) < 0.05


def test_throughput_measures_env_raw_tactile_and_noslip():
    from benchmarks.throughput import measure

    r = measure("gromp_envs/PegInsertion-v1", "direct", steps=6, chunk=3)
    for value in (r.env_ms_per_step, r.raw_ms_per_step, r.raw_ms_without_noslip):
        assert math.isfinite(value) and value > 0
    assert r.tactile_ms_per_step >= 0 and math.isfinite(r.noslip_cost)


def test_physics_options_split_mujoco_options_from_env_keywords_and_apply_them():
    from benchmarks.physics_options import parse_physics

    p = parse_physics(["noslip_iterations=5", "timestep=0.002", "impratio=50.0"])
    assert p.option == {"noslip_iterations": 5, "impratio": 50.0}
    assert p.env == {"timestep": 0.002}
    assert p.label() == "impratio=50.0 noslip_iterations=5 timestep=0.002"
    assert parse_physics([]).label() == "registered"
    env = p.make("gromp_envs/PegInsertion-v1", tactile="direct")
    u = env.unwrapped
    assert u.model.opt.noslip_iterations == 5 and u.model.opt.impratio == 50.0
    assert u.model.opt.timestep == 0.002 and u.n_substeps == 50  # control_dt 0.1 s
    env.close()
    registered = parse_physics(None).make("gromp_envs/PegInsertion-v1", tactile="direct")
    assert registered.unwrapped.model.opt.noslip_iterations == 10  # the scene's
    registered.close()


@pytest.mark.parametrize(
    "bad, message",
    [
        (["foo=1"], "--physics foo: neither a scalar MuJoCo option"),
        (["noslip_iterations"], "NAME=VALUE"),
        (["=3"], "NAME=VALUE"),
        (["gravity=0"], "not one of the scalar MuJoCo options"),
        (["iterations=many"], "needs a number"),
        (["iterations=5", "iterations=6"], "given twice"),
    ],
)
def test_physics_options_refuse_bad_input_by_name(bad, message):
    from benchmarks.physics_options import parse_physics

    with pytest.raises(ValueError, match=message):
        parse_physics(bad)


def test_throughput_and_audit_run_a_candidate_physics(capsys):
    from benchmarks.physics_options import parse_physics
    from benchmarks.throughput import main, measure

    fast = parse_physics(["noslip_iterations=3"])
    r = measure("gromp_envs/PegInsertion-v1", "direct", steps=4, chunk=2, physics=fast)
    assert r.physics == "noslip_iterations=3" and r.sim_seconds_per_s > 0
    assert r.sim_seconds_per_s == pytest.approx(r.env_steps_per_s * 0.1)
    main(["--tasks", "peg", "--modes", "direct", "--steps", "2", "--repeats", "1"])
    assert "physics: registered" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["--tasks", "peg", "--physics", "gravity=0"])
    slip = pa.audit_task("peg", 1, 1, 0, 1, physics=fast)
    assert slip["physics"] == "noslip_iterations=3"


def test_flow_presets_read_the_gel_displacement_coarser_binning_reads_it_worse():
    from benchmarks.flow_presets import CANDIDATES, measure, table

    rows = measure("peg", 1)
    assert [(r["preset"], r["binning"]) for r in rows] == list(CANDIDATES)
    registered, coarse = rows[0], rows[CANDIDATES.index(("gelslim", 4))]
    assert registered["frames"] > 50 and registered["press_frames"] > 0
    # the registered flow reads the loaded cells to a fraction of their displacement on presses
    assert registered["press_rms_mm"] < 0.05
    assert coarse["rms_mm"] > 1.5 * registered["rms_mm"]  # 4 x 4 binning: coarser, worse
    assert coarse["ms_per_frame"] < registered["ms_per_frame"]
    assert rows[CANDIDATES.index(("lk", 2))]["rms_mm"] < registered["rms_mm"]  # see flow_lk
    assert "(registered)" in table("peg", rows)

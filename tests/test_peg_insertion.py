"""Physics tests of ``gromp_envs/PegInsertion-v1``: clearance, insertion, jamming, slip, success."""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import gromp_envs  # noqa: F401
from gromp_envs.tasks.peg_insertion import TOP_DOWN, PegInsertionEnv
from gromp_policies.lie import matrix_to_pose9

NOMINAL_SE2 = (0.0, 0.012, 0.0)


@pytest.fixture(scope="module")
def env():
    e = PegInsertionEnv(tactile="direct")
    yield e
    e.close()


def _start_pose(env: PegInsertionEnv, xy=(0.0, 0.0), height=0.005, se2=NOMINAL_SE2, roll=0.0):
    """Top-down tool pose with the (nominal in-hand) peg tip ``height`` above the mouth."""
    T = np.eye(4)
    c, s = math.cos(roll), math.sin(roll)
    T[:3, :3] = np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) @ TOP_DOWN
    tip_below_tool = se2[1] + env.peg_length / 2
    T[:3, 3] = [xy[0], xy[1], env.collar_height + height + tip_below_tool]
    return T


def _descend(env, T0, travel, speed=0.002, extra=8, stop_on_term=True):
    """Drive the held peg straight down by ``travel`` metres; return the last step's output."""
    n = int(round(travel / speed))
    out = None
    for k in range(n + extra):
        T = T0.copy()
        T[2, 3] -= speed * min(k + 1, n)
        out = env.step(matrix_to_pose9(T).astype(np.float32))
        if stop_on_term and (out[2] or out[3]):
            break
    return T, out


def _pose_error(info, T_cmd):
    pos = float(np.linalg.norm(info["T_st"][:3, 3] - T_cmd[:3, 3]))
    R = info["T_st"][:3, :3].T @ T_cmd[:3, :3]
    ang = math.acos(float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
    return pos, ang


def test_clearance_in_compiled_model(env):
    m = env.model
    walls = [m.geom(f"hole_wall{k}") for k in range(6)]
    pegs = [m.geom(f"peg{k}") for k in range(3)]
    inner = [float(np.hypot(*g.pos[:2])) - float(g.size[0]) for g in walls]
    peg_half = [float(g.size[0]) for g in pegs]
    np.testing.assert_allclose(inner, 0.0255 / 2, atol=1e-9)
    np.testing.assert_allclose(peg_half, 0.025 / 2, atol=1e-9)
    assert min(inner) - max(peg_half) == pytest.approx(0.25e-3, abs=1e-9)
    # hole and peg flats are at multiples of 60 deg: aligned when the peg is not yawed
    for g in walls:
        ang = math.degrees(math.atan2(g.pos[1], g.pos[0])) % 60.0
        assert min(ang, 60.0 - ang) < 1e-6
    # the collar is narrow: empty space around the mouth, nothing else at mouth height
    outer = max(float(np.hypot(*g.pos[:2])) + float(g.size[0]) for g in walls)
    assert outer < 0.02


def test_aligned_peg_inserts_and_succeeds(env):
    T0 = _start_pose(env)
    obs, info = env.reset(seed=0, options={"T_st": T0, "inhand_se2": NOMINAL_SE2})
    assert not info["is_success"]
    _, (obs, reward, terminated, truncated, info) = _descend(env, T0, 0.008)
    assert terminated and info["is_success"] and reward == 1.0
    # the peg can be pushed deep while held (a real insertion, not a release artefact)
    T, (obs, reward, terminated, truncated, info) = _descend(env, T0, 0.025, stop_on_term=False)
    assert info["peg_depth"] > 0.018
    assert info["peg_tilt"] < math.radians(1.0)
    assert env.check_success()


@pytest.mark.parametrize("theta_deg", [3.0, -3.0])
def test_tilted_peg_jams(env, theta_deg):
    se2 = (0.0, 0.012, math.radians(theta_deg))
    T0 = _start_pose(env, se2=se2)
    env.reset(seed=0, options={"T_st": T0, "inhand_se2": se2})
    _, (obs, reward, terminated, truncated, info) = _descend(env, T0, 0.02)
    assert not info["is_success"] and reward == 0.0
    assert info["peg_depth"] < 0.004
    assert not env.check_success()


@pytest.mark.parametrize("offset", [(0.001, 0.0), (0.0, -0.001)])
def test_offset_peg_jams_on_rim(env, offset):
    T0 = _start_pose(env, xy=offset)
    env.reset(seed=0, options={"T_st": T0, "inhand_se2": NOMINAL_SE2})
    _, (obs, reward, terminated, truncated, info) = _descend(env, T0, 0.02)
    assert not info["is_success"]
    assert info["peg_depth"] < 0.004
    assert not env.check_success()


def test_rim_push_makes_peg_slip_while_hand_tracks(env):
    """A few newtons on the rim move the peg in the grasp; the hand stays on its command."""
    T0 = _start_pose(env, xy=(0.002, 0.0), height=0.002)
    _, info0 = env.reset(seed=0, options={"T_st": T0, "inhand_se2": NOMINAL_SE2})
    T, (obs, _, terminated, _, info) = _descend(env, T0, 0.008, speed=0.001, extra=5)
    assert not terminated
    d = info["inhand_se2"] - info0["inhand_se2"]
    assert abs(d[1]) > 1e-3 or abs(d[2]) > math.radians(2.0)
    pos_err, ang_err = _pose_error(info, T)
    assert pos_err < 4e-3 and ang_err < math.radians(1.0)
    # the contact load is a few newtons (K * error), not tens
    assert env.gains.stiffness_trans * pos_err < 12.0


def test_lateral_push_rotates_peg_in_grasp(env):
    T0 = _start_pose(env)
    env.reset(seed=0, options={"T_st": T0, "inhand_se2": NOMINAL_SE2})
    T, _ = _descend(env, T0, 0.009, stop_on_term=False, extra=2)
    info0 = env._get_info(False)
    # move the hand sideways along tool y (world -y): the hole holds the tip back
    for k in range(10):
        Tk = T.copy()
        Tk[1, 3] -= 0.0006 * (k + 1)
        obs, _, _, _, info = env.step(matrix_to_pose9(Tk).astype(np.float32))
    dtheta = info["inhand_se2"][2] - info0["inhand_se2"][2]
    assert abs(dtheta) > math.radians(2.0)
    pos_err, _ = _pose_error(info, Tk)
    assert pos_err < 2.5e-3


def test_grasp_holds_in_free_space_for_10s(env):
    T0 = _start_pose(env, height=0.08)
    obs, info0 = env.reset(seed=0, options={"T_st": T0, "inhand_se2": (0.002, 0.014, 0.05)})
    action = matrix_to_pose9(T0).astype(np.float32)
    for _ in range(100):
        obs, _, terminated, _, info = env.step(action)
        assert not terminated
    d = info["inhand_se2"] - info0["inhand_se2"]
    assert np.hypot(d[0], d[1]) < 2e-4
    assert abs(d[2]) < math.radians(0.5)


def test_peg_plunged_beside_hole_hits_table(env):
    T0 = _start_pose(env, xy=(0.045, 0.0))
    env.reset(seed=0, options={"T_st": T0, "inhand_se2": NOMINAL_SE2})
    _, (obs, reward, terminated, truncated, info) = _descend(env, T0, 0.05)
    assert not info["is_success"]
    tip = env.peg_tip()
    assert tip[2] < 0.01  # fell past the mouth height down to the table: empty space around
    assert not env.check_success()


def test_check_success_leaves_state_untouched(env):
    env.reset(seed=1)
    qpos, qvel, t = env.data.qpos.copy(), env.data.qvel.copy(), env.data.time
    ctrl = env.data.ctrl.copy()
    assert env.check_success() is False
    np.testing.assert_array_equal(env.data.qpos, qpos)
    np.testing.assert_array_equal(env.data.qvel, qvel)
    np.testing.assert_array_equal(env.data.ctrl, ctrl)
    assert env.data.time == t


def test_releasing_terminates_as_object_lost(env):
    obs, _ = env.reset(seed=2)
    env.controller.set_grip(env.data, -env.grip_force)
    obs, reward, terminated, truncated, info = env.step(obs["proprio"])
    assert terminated and info["object_lost"] and not info["is_success"]


def test_dense_reward_components():
    e = PegInsertionEnv(dense_reward=True, tactile="direct")
    obs, _ = e.reset(seed=0)
    obs, reward, _, _, info = e.step(obs["proprio"])
    keys = {k for k in info if k.startswith("reward_")}
    assert keys == {"reward_reach", "reward_insert", "reward_success"}
    assert reward == pytest.approx(sum(info[k] for k in keys))
    assert 0.0 < info["reward_reach"] < 1.0
    e.close()


def test_reset_distribution_within_documented_ranges(env):
    depths, se2s = [], []
    for seed in range(8):
        _, info = env.reset(seed=seed)
        depths.append(info["peg_depth"])
        se2s.append(info["inhand_se2"])
    se2s = np.array(se2s)
    nominal = np.array(env.inhand_nominal)
    rng = np.array(env.inhand_range)
    assert np.all(np.abs(se2s - nominal) <= rng + np.array([5e-4, 5e-4, 0.01]))
    assert np.std(se2s, axis=0).min() > 0  # randomised
    heights = -np.array(depths)  # tip height above the mouth
    assert np.all(heights > 0.005) and np.all(heights < 0.035)


def test_registered_env_uses_time_limit():
    e = gym.make("gromp_envs/PegInsertion-v1", tactile="direct")
    assert e.spec.max_episode_steps == 256
    assert isinstance(e.unwrapped, PegInsertionEnv)
    e.close()


def test_size_keyword_validation():
    with pytest.raises(ValueError, match="clearance"):
        PegInsertionEnv(clearance=-1e-4)
    with pytest.raises(ValueError, match="hole_depth"):
        PegInsertionEnv(hole_depth=0.05, collar_height=0.04)


def _mouth_surface(env, radial: float) -> float:
    """Height (m) of the collar's top surface at ``radial`` from the axis (along +x, across a
    flat), probed by a ray with the hand and peg moved away."""
    d = env.data
    p = env.physics
    d.qpos[p.hand_qpos : p.hand_qpos + 3] = (0.5, 0.5, 0.5)
    d.qpos[p.object_qpos : p.object_qpos + 3] = (-0.5, 0.5, 0.5)
    mujoco.mj_forward(env.model, d)
    gid = np.zeros(1, np.int32)
    start = np.array([radial, 0.0, 0.1])
    return 0.1 - mujoco.mj_ray(env.model, d, start, np.array([0.0, 0.0, -1.0]), None, 1, -1, gid)


def test_chamfer_bevels_the_mouth_and_keeps_the_clearance():
    sharp = PegInsertionEnv(tactile="direct", chamfer=0.0)
    broken = PegInsertionEnv(tactile="direct")  # the default C0.5 edge break
    assert broken.chamfer == pytest.approx(0.0005)
    r_in = (0.025 + 2 * 0.00025) / 2
    for env in (sharp, broken):
        env.reset(seed=0)
        c = env.chamfer
        for dr in (0.0001, 0.00025, 0.0004):  # on the 45 deg bevel: z = H - c + dr
            expected = env.collar_height - max(c - dr, 0.0)
            assert _mouth_surface(env, r_in + dr) == pytest.approx(expected, abs=2e-6)
        assert _mouth_surface(env, r_in + 0.002) == pytest.approx(env.collar_height, abs=2e-6)
        assert _mouth_surface(env, r_in - 0.0001) < 0.006  # the bore, down to its bottom
    # below the chamfer the walls are the 0.25 mm clearance bore
    walls = [broken.model.geom(f"hole_wall{k}") for k in range(6)]
    inner = [float(np.hypot(*g.pos[:2])) - float(g.size[0]) for g in walls]
    np.testing.assert_allclose(inner, r_in, atol=1e-9)
    top = max(float(g.pos[2] + g.size[2]) for g in walls)
    assert top == pytest.approx(broken.collar_height - 0.0005)
    with pytest.raises(ValueError, match="chamfer"):
        PegInsertionEnv(chamfer=0.005)  # wider than the 4 mm wall
    with pytest.raises(ValueError, match="chamfer"):
        PegInsertionEnv(chamfer=-0.0001)
    sharp.close()
    broken.close()


@pytest.mark.parametrize("offset", [(0.0006, 0.0), (0.0, -0.0006)])
def test_chamfer_guides_a_small_offset_into_the_bore(offset):
    """A straight descent 0.6 mm off the axis: the edge break leads the peg in, a sharp edge
    stops it on the rim."""
    depths = {}
    for chamfer in (0.0, 0.0005):
        env = PegInsertionEnv(tactile="direct", chamfer=chamfer)
        T0 = _start_pose(env, xy=offset)
        env.reset(seed=0, options={"T_st": T0, "inhand_se2": NOMINAL_SE2})
        _, (obs, reward, terminated, truncated, info) = _descend(env, T0, 0.02)
        depths[chamfer] = (info["peg_depth"], info["is_success"])
        env.close()
    assert depths[0.0][0] < 0.001 and not depths[0.0][1]
    assert depths[0.0005][1] and depths[0.0005][0] > 0.002

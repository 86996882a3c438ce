"""The one success judge (``env.unwrapped.check_success()``, judge version 2) on all tasks.

States that never reached the contact phase must be judged failures even where the task's
success primitive alone (release-and-fall, lift test) would pass from them: a part hovering
aligned above the fixed part, stopped short of it, placed without turning; a policy that holds
its reset pose. The full scripted expert must pass.
"""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import gromp_envs  # noqa: F401
from gromp_envs.core.base import JUDGE_VERSION
from gromp_envs.core.physics import Physics
from gromp_envs.experts import make_expert
from gromp_envs.tasks.battery_cover import BatteryCoverEnv
from gromp_envs.tasks.nut_threading import NutThreadingEnv
from gromp_envs.tasks.peg_insertion import TOP_DOWN, PegInsertionEnv
from gromp_envs.tasks.usb_insertion import FULL_DEPTH, USBInsertionEnv
from gromp_policies.lie import inhand_se2_to_matrix, matrix_to_pose9, rot_xyz, se3_inv

MM = 1e-3
ENV_IDS = (
    "gromp_envs/PegInsertion-v1",
    "gromp_envs/NutThreading-v1",
    "gromp_envs/USBInsertion-v1",
    "gromp_envs/BatteryCover-v1",
)


def _primitive_alone(env) -> bool:
    """The task's success primitive without the precondition (the lenient judge version 1)."""
    mujoco.mj_copyData(env._scratch, env.model, env.data)
    return bool(env._success_primitive(Physics(env.model, env._scratch), env.controller))


def _hold(env, T: np.ndarray, steps: int):
    out = None
    for _ in range(steps):
        out = env.step(matrix_to_pose9(T).astype(np.float32))
        if out[2] or out[3]:
            break
    return out


def test_judge_version_is_recorded():
    assert JUDGE_VERSION == 2


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_holding_the_reset_pose_never_succeeds(env_id):
    env = gym.make(env_id, tactile="direct")
    try:
        for seed in range(4):
            _, info = env.reset(seed=seed)
            T0 = info["T_st"].copy()
            for _ in range(20):
                _, _, terminated, truncated, info = env.step(matrix_to_pose9(T0).astype(np.float32))
                assert not info["is_success"]
                if terminated or truncated:
                    break
            assert not env.unwrapped.check_success()
    finally:
        env.close()


# ------------------------------------------------------------------------------------- peg
@pytest.fixture(scope="module")
def peg():
    e = PegInsertionEnv(tactile="direct")
    yield e
    e.close()


def _peg_pose(env: PegInsertionEnv, tip_height: float) -> np.ndarray:
    se2 = env.inhand_nominal
    T = np.eye(4)
    T[:3, :3] = TOP_DOWN
    T[:3, 3] = [0.0, 0.0, env.collar_height + tip_height + se2[1] + env.peg_length / 2]
    return T


@pytest.mark.parametrize("height_mm", [4.0, 9.0, 20.0])
def test_peg_hovering_aligned_above_the_mouth_fails(peg, height_mm):
    T = _peg_pose(peg, height_mm * MM)
    peg.reset(seed=0, options={"T_st": T, "inhand_se2": peg.inhand_nominal})
    _, _, _, _, info = _hold(peg, T, 5)
    assert peg.peg_depth() < 0
    assert not info["is_success"] and not peg.check_success()
    if height_mm < 10:
        assert _primitive_alone(peg)  # released from here it would fall in: judge v1 passed it


def test_peg_stopped_at_the_mouth_fails_and_inserted_succeeds(peg):
    T = _peg_pose(peg, 1.0 * MM)
    peg.reset(seed=0, options={"T_st": T, "inhand_se2": peg.inhand_nominal})
    for depth_mm in (0.5, 0.0, -0.8):  # down to 0.8 mm inside the mouth, short of the gate
        T = _peg_pose(peg, depth_mm * MM)
        _, _, _, _, info = _hold(peg, T, 3)
    assert 0 < peg.peg_depth() < peg.precondition_depth
    assert not info["is_success"] and not peg.check_success()
    for depth_mm in (-1.5, -2.5, -3.5):
        _, _, terminated, _, info = _hold(peg, _peg_pose(peg, depth_mm * MM), 3)
        if terminated:
            break
    assert info["is_success"] and peg.check_success()


# ------------------------------------------------------------------------------------- usb
@pytest.fixture(scope="module")
def usb():
    e = USBInsertionEnv(tactile="direct")
    yield e
    e.close()


def _usb_pose(env: USBInsertionEnv, gap: float) -> np.ndarray:
    T_so = env.mated_object_pose
    T_so[:3, 3] += (FULL_DEPTH + gap) * env.plug_mouth_pose[:3, 0]
    return T_so @ se3_inv(inhand_se2_to_matrix(env.inhand_nominal))


@pytest.mark.parametrize("gap_mm", [2.0, 5.0, 18.0])
def test_usb_aligned_in_front_of_the_plug_fails(usb, gap_mm):
    T = _usb_pose(usb, gap_mm * MM)
    usb.reset(seed=0, options={"T_st": T, "inhand_se2": usb.inhand_nominal})
    _, _, _, _, info = _hold(usb, T, 5)
    assert usb.mating_state().depth < 0
    assert not info["is_success"] and not usb.check_success()


def test_usb_barely_on_the_plug_fails(usb):
    T = _usb_pose(usb, 3.0 * MM)
    usb.reset(seed=0, options={"T_st": T, "inhand_se2": usb.inhand_nominal})
    for gap_mm in (1.0, -1.0, -3.0):
        _, _, _, _, info = _hold(usb, _usb_pose(usb, gap_mm * MM), 2)
    assert 1 * MM < usb.mating_state().depth < usb.engaged_depth
    assert not info["is_success"] and not usb.check_success()


# --------------------------------------------------------------------------------- battery
@pytest.fixture(scope="module")
def battery():
    e = BatteryCoverEnv(tactile="direct")
    yield e
    e.close()


def _cover_pose(env: BatteryCoverEnv, x: float, z: float) -> np.ndarray:
    T_so = env.seated_object_pose
    T_so[:3, 3] += env.seat_pose[:3, :3] @ np.array([x, 0.0, z])
    return T_so @ se3_inv(inhand_se2_to_matrix(env.inhand_nominal))


@pytest.mark.parametrize("back_mm", [46.0, 52.0, 58.0])
def test_battery_cover_left_on_the_rail_line_fails(battery, back_mm):
    start = _cover_pose(battery, -back_mm * MM, 4.0 * MM)
    battery.reset(seed=0, options={"T_st": start, "inhand_se2": battery.inhand_nominal})
    for z in (1.0, -0.5):  # lowered onto the rail ledges behind the seat, not slid
        _, _, _, _, info = _hold(battery, _cover_pose(battery, -back_mm * MM, z * MM), 3)
    st = battery.seat_state()
    assert st.offset[0] < -40 * MM and abs(st.offset[2]) < 1 * MM
    assert not info["is_success"] and not battery.check_success()


# ------------------------------------------------------------------------------------- nut
@pytest.fixture(scope="module")
def nut():
    e = NutThreadingEnv(tactile="direct")
    yield e
    e.close()


def _nut_start(env: NutThreadingEnv) -> np.ndarray:
    se2 = np.array([0.0, 0.004, 0.0])
    T = np.eye(4)
    T[:3, :3] = TOP_DOWN
    T[2, 3] = env.thread.bolt_thread_top + env.thread.nut_thickness / 2 + 0.003 + se2[1]
    env.reset(seed=0, options={"T_st": T, "inhand_se2": se2})
    return T


def test_nut_placed_on_the_thread_without_turning_fails(nut):
    T = _nut_start(nut)
    for _ in range(4):
        T[2, 3] -= 0.002
        _, _, _, _, info = _hold(nut, T, 1)
    assert 0 < info["nut_engagement"] < nut.thread.pitch
    assert not info["is_success"] and not nut.check_success()


def test_nut_turned_once_is_not_yet_threaded(nut):
    T = _nut_start(nut)
    T[2, 3] -= 0.004
    _hold(nut, T, 1)
    info = None
    pitch = nut.thread.pitch
    for _ in range(60):  # screw on, 20 deg per step, until about one turn past the thread start
        T[:3, :3] = rot_xyz([0.0, 0.0, -math.radians(20.0)]) @ T[:3, :3]
        T[2, 3] -= pitch * 20.0 / 360.0
        _, _, _, _, info = nut.step(matrix_to_pose9(T).astype(np.float32))
        if info["nut_engagement"] >= 1.3 * pitch:
            break
    assert info["nut_engagement"] < nut.success_engagement
    assert not info["is_success"] and not nut.check_success()
    assert _primitive_alone(nut)  # the lift test alone already holds: judge v1 passed it


# ---------------------------------------------------------------------------------- expert
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_full_expert_passes_the_judge(env_id):
    env = gym.make(env_id, tactile="direct")
    expert = make_expert(env)
    wins = 0
    seeds = range(100, 110)
    try:
        for seed in seeds:
            obs, info = env.reset(seed=seed)
            expert.reset(seed=seed)
            terminated = truncated = False
            while not (terminated or truncated):
                action, _ = expert.predict(obs)
                obs, _, terminated, truncated, info = env.step(action)
            wins += bool(info["is_success"]) and env.unwrapped.check_success()
    finally:
        env.close()
    assert wins >= 0.95 * len(seeds)

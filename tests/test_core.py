"""Tests of the shared simulation core: MJCF helpers, controller, physics accessors, adapter."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from gromp_envs.core.controller import (
    ImpedanceGains,
    apply_twist_increment,
    clip_position,
    so3_exp,
)
from gromp_envs.core.mjcf import (
    asset_path,
    hex_prism_boxes,
    hex_tube_boxes,
    hexagon_side,
    load_spec,
)
from gromp_envs.core.sensing import (
    SHEAR_SHAPE,
    make_tactile_sensor,
)
from gromp_envs.tasks.peg_insertion import TOP_DOWN, PegInsertionEnv


def _box_contains(box, pts: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    w, x, y, z = box.quat
    ang = 2.0 * math.atan2(z, w)  # boxes are rotated about z only
    c, s = math.cos(ang), math.sin(ang)
    local = (pts[:, :2] - np.asarray(box.pos[:2])) @ np.array([[c, -s], [s, c]])
    hs = np.asarray(box.half_size[:2])
    return np.all(np.abs(local) <= hs + tol, axis=1)


def _in_hexagon(pts: np.ndarray, across_flats: float) -> np.ndarray:
    inside = np.ones(len(pts), dtype=bool)
    for k in range(6):
        n = np.array([math.cos(k * math.pi / 3), math.sin(k * math.pi / 3)])
        inside &= pts[:, :2] @ n <= across_flats / 2
    return inside


# ----------------------------------------------------------------------------- mjcf helpers
def test_hex_prism_boxes_union_is_hexagon():
    af = 0.025
    boxes = hex_prism_boxes(af, 0.05)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.02, 0.02, size=(20000, 3))
    union = np.zeros(len(pts), dtype=bool)
    for b in boxes:
        union |= _box_contains(b, pts)
    np.testing.assert_array_equal(union, _in_hexagon(pts, af))


def test_hex_tube_walls_leave_hexagonal_hole():
    inner, wall = 0.0255, 0.004
    boxes = hex_tube_boxes(inner, wall, 0.04)
    rng = np.random.default_rng(1)
    pts = rng.uniform(-0.025, 0.025, size=(20000, 3))
    solid = np.zeros(len(pts), dtype=bool)
    for b in boxes:
        solid |= _box_contains(b, pts)
    hole = _in_hexagon(pts, inner)
    ring = _in_hexagon(pts, inner + 2 * wall) & ~hole
    assert not np.any(solid & hole)  # nothing protrudes into the hole
    assert np.all(solid[ring])  # the walls close the tube


def test_hexagon_side_and_validation():
    assert hexagon_side(math.sqrt(3.0)) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="across_flats"):
        hexagon_side(0.0)
    with pytest.raises(ValueError, match="wall"):
        hex_tube_boxes(0.02, -1.0, 0.01)


def test_asset_loading():
    assert asset_path("common/gripper.xml").is_file()
    with pytest.raises(FileNotFoundError):
        asset_path("common/missing.xml")
    spec = load_spec("peg_insertion/peg_insertion.xml")
    assert spec.body("hand") is not None and spec.body("object") is not None


# ------------------------------------------------------------------------------ controller
def test_gains_validation():
    with pytest.raises(ValueError, match="stiffness_trans"):
        ImpedanceGains(stiffness_trans=-1.0)
    with pytest.raises(ValueError, match="damping_rot"):
        ImpedanceGains(damping_rot=float("nan"))


def test_so3_exp_properties():
    rng = np.random.default_rng(0)
    for w in rng.normal(size=(20, 3)):
        R = so3_exp(w)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R @ w, w, atol=1e-12)  # the axis is fixed
        th = np.linalg.norm(w) % (2 * np.pi)
        assert np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)) == pytest.approx(
            min(th, 2 * np.pi - th), abs=1e-9
        )


def test_twist_increment_and_clip():
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.0, 0.2]
    out = apply_twist_increment(T, [0, 0, 1, 0.5, 0, -1], rot_scale=0.1, pos_scale=0.01)
    np.testing.assert_allclose(out[:3, 3], [0.105, 0.0, 0.19])
    np.testing.assert_allclose(out[:3, :3], so3_exp([0, 0, 0.1]))
    clipped = clip_position(out, [-0.1, -0.1, 0.0], [0.1, 0.1, 0.15])
    np.testing.assert_allclose(clipped[:3, 3], [0.1, 0.0, 0.15])
    np.testing.assert_array_equal(clipped[:3, :3], out[:3, :3])


@pytest.fixture(scope="module")
def env():
    e = PegInsertionEnv(tactile="direct")
    yield e
    e.close()


def _free_hand_pose(z: float = 0.2) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = TOP_DOWN
    T[:3, 3] = [0.05, 0.05, z]
    return T


def test_model_contract_names_and_frames(env):
    m = env.model
    for name in ("left_pad", "right_pad"):
        # a convex mesh box: MuJoCo's dedicated box-box test loses the face contact of a
        # slightly tilted part (one corner point); the general convex path keeps the patch
        assert m.geom(name).type == mujoco.mjtGeom.mjGEOM_MESH
    assert m.body("object").id > 0
    assert m.opt.timestep <= 0.002
    env.reset(seed=0)
    T_st = env.physics.tool_pose()
    R = T_st[:3, :3]
    left = env.physics.site_pose("left_gel")
    right = env.physics.site_pose("right_gel")
    # left pad on tool +x, right on -x; u, v, n axes as in the contract
    assert (R.T @ (left[:3, 3] - T_st[:3, 3]))[0] > 0 > (R.T @ (right[:3, 3] - T_st[:3, 3]))[0]
    np.testing.assert_allclose(R.T @ left[:3, :3], [[0, 0, -1], [-1, 0, 0], [0, 1, 0]], atol=1e-9)
    np.testing.assert_allclose(R.T @ right[:3, :3], [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=1e-9)


def test_impedance_tracks_target_and_has_stiffness(env):
    """The controller is a Cartesian spring: static deflection = F / K at the tool."""
    env.reset(seed=0, options={"T_st": _free_hand_pose(), "inhand_se2": [0, 0.012, 0]})
    d, m = env.data, env.model
    # move the target 2 cm sideways: the hand follows within 0.3 s
    T = _free_hand_pose()
    T[0, 3] += 0.02
    env.controller.set_target(d, T)
    mujoco.mj_step(m, d, 300)
    np.testing.assert_allclose(env.physics.tool_pose()[:3, 3], T[:3, 3], atol=3e-4)
    # apply a constant 6 N push along world y at the hand's CoM: deflection ~ F/K
    hand = env.physics.hand_body
    d.xfrc_applied[hand, :3] = [0.0, 6.0, 0.0]
    mujoco.mj_step(m, d, 600)
    defl = env.physics.tool_pose()[1, 3] - T[1, 3]
    assert defl == pytest.approx(6.0 / env.gains.stiffness_trans, rel=0.1)
    d.xfrc_applied[hand] = 0.0


def test_gravity_compensated_hand_holds_pose(env):
    env.reset(seed=0, options={"T_st": _free_hand_pose(), "inhand_se2": [0, 0.012, 0]})
    mujoco.mj_step(env.model, env.data, 1000)
    err = env.physics.tool_pose()[:3, 3] - _free_hand_pose()[:3, 3]
    # only the peg's weight (0.72 N) loads the spring: 0.24 mm at 3000 N/m
    assert np.linalg.norm(err) < 4e-4


def test_grip_force_and_finger_contacts(env):
    env.reset(seed=0)
    left, right = env.physics.finger_contacts()
    assert left.count > 0 and right.count > 0
    assert left.normal_force == pytest.approx(env.grip_force, rel=0.1)
    assert right.normal_force == pytest.approx(env.grip_force, rel=0.1)
    opening = env.physics.finger_opening()
    assert opening[0] == pytest.approx(opening[1], abs=1e-5)
    assert opening[0] == pytest.approx(env.object_width / 2, abs=1e-3)
    assert env.controller.grip_command(env.data) == pytest.approx(env.grip_force)


def test_controller_target_roundtrip(env):
    T = _free_hand_pose()
    T[:3, :3] = so3_exp([0.1, -0.2, 0.3]) @ T[:3, :3]
    env.controller.set_target(env.data, T)
    np.testing.assert_allclose(env.controller.target(env.data), T, atol=1e-12)


def test_inhand_pose_accessor_matches_info(env):
    """``T_to``: the read-out is the geometry function bit for bit; the info entry (written out,
    as every recorded dataset holds it) and the independent ``T_st^-1 T_so`` agree to
    round-off."""
    from gromp_envs.geometry import inhand_pose

    _, info = env.reset(seed=4)
    np.testing.assert_allclose(env.physics.inhand_pose(), info["T_to"], atol=1e-12)
    np.testing.assert_array_equal(
        inhand_pose(env.physics.tool_pose(), env.physics.object_pose()), env.physics.inhand_pose()
    )
    np.testing.assert_allclose(np.linalg.inv(info["T_st"]) @ info["T_so"], info["T_to"], atol=1e-12)
    np.testing.assert_allclose(env.physics.object_pose(), info["T_so"], atol=1e-12)
    assert env.physics.state_is_finite()


def test_constructor_validation():
    with pytest.raises(ValueError, match="timestep"):
        PegInsertionEnv(timestep=0.005)
    with pytest.raises(ValueError, match="multiple"):
        PegInsertionEnv(control_dt=0.0015)
    with pytest.raises(ValueError, match="action_mode"):
        PegInsertionEnv(action_mode="velocity")
    with pytest.raises(ValueError, match="render_mode"):
        PegInsertionEnv(render_mode="depth_array")
    with pytest.raises(ValueError, match="tactile"):
        PegInsertionEnv(tactile="magic")
    with pytest.raises(ValueError, match="grip_force"):
        PegInsertionEnv(grip_force=0.0)
    with pytest.raises(TypeError, match="ImpedanceGains"):
        PegInsertionEnv(gains={"stiffness_trans": 1.0})


def test_gain_keywords_reach_the_model():
    e = PegInsertionEnv(stiffness_trans=1500.0, damping_rot=1.0, tactile="direct")
    act = e.model.actuator("imp_x")
    assert act.gainprm[0] == 1500.0 and act.biasprm[1] == -1500.0
    assert e.model.actuator("imp_rz").biasprm[2] == -1.0
    e.close()


def test_reset_option_validation(env):
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"bogus": 1})
    with pytest.raises(TypeError, match=r"reset options must be a dict .* got int"):
        env.reset(options=5)
    # a refused reset changes nothing: the env's generator is where it was
    env.reset(seed=3)
    before = env.np_random.bit_generator.state
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(seed=4, options={"bogus": 1})
    assert env.np_random.bit_generator.state == before
    with pytest.raises(ValueError, match="inhand_se2"):
        env.reset(options={"inhand_se2": [0.0, 0.0]})
    good = _free_hand_pose()
    env.reset(seed=0, options={"T_st": good, "inhand_se2": [0.002, 0.012, 0.05]})
    sheared = good.copy()
    sheared[:3, :3] = sheared[:3, :3] @ np.diag([1.0, 1.3, 1.0])  # not a rotation
    mirrored = good.copy()
    mirrored[:3, 0] *= -1.0  # det -1
    bottom = good.copy()
    bottom[3, 0] = 0.1
    for bad in (sheared, mirrored, bottom):
        with pytest.raises(ValueError, match="rigid transform"):
            env.reset(options={"T_st": bad})
    far = good.copy()
    far[:3, 3] = [0.5, 0.0, 0.2]
    with pytest.raises(ValueError, match="outside the workspace"):
        env.reset(options={"T_st": far})
    # the peg 0.5 m off the pads (it was thrown 1.5 m): refused, not simulated
    for se2 in ([0.5, 0.0, 0.0], [0.0, 0.06, 0.0], [0.03, 0.012, 0.0]):
        with pytest.raises(ValueError, match="off the pads"):
            env.reset(options={"T_st": good, "inhand_se2": se2})
    # the hand pushed into the collar: the peg would start 5 mm inside the fixed part
    inside = _free_hand_pose(z=0.04 + 0.037 - 0.005)
    inside[:3, 3] = [0.015, 0.0, inside[2, 3]]
    with pytest.raises(ValueError, match="interpenetrates"):
        env.reset(options={"T_st": inside, "inhand_se2": [0.0, 0.012, 0.0]})
    env.reset(seed=0)  # sampled handoffs pass the checks


def test_every_physics_blowup_truncates(env):
    """MuJoCo resets a blown-up state and zeroes its warning counters: the second and later
    blow-ups (in the same episode or the next) are still reported."""
    for episode in range(2):
        obs, _ = env.reset(seed=episode)
        hold = obs["proprio"]
        for k in range(3):
            if k != 1:
                env.data.qvel[:] = 1e12  # blow up (again)
            _, _, terminated, truncated, info = env.step(hold)
            assert truncated and not terminated
            assert "MuJoCo" in info["physics_error"]
        _, info = env.reset(seed=5)
        _, _, _, truncated, info = env.step(info["T_st"][:3, 3].tolist() + [1, 0, 0, 0, -1, 0])
        assert not truncated and "physics_error" not in info
    # also on the raw simulate helper: a reset inside mj_step (time jumps back) is an error
    env.reset(seed=0)
    env.data.qvel[:] = 1e12
    assert env._simulate(5) is not None
    env.data.qvel[:] = 1e12
    assert env._simulate(5) is not None


# -------------------------------------------------------------------------------- sensing
def test_make_tactile_sensor_validates_mode(env):
    with pytest.raises(ValueError, match="tactile mode"):
        make_tactile_sensor(env.model, mode="optical")
    sensor = make_tactile_sensor(env.model, mode="direct")
    sensor.reset(env.data)
    assert sensor.shear.shape == SHEAR_SHAPE

"""Physics tests of ``gromp_envs/USBInsertion-v1``: dimensions, insertion primitive, slip."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from gromp_envs.core.mjcf import load_spec
from gromp_envs.core.primitives import guarded_linear_move
from gromp_envs.tasks.usb_insertion import (
    FULL_DEPTH,
    PLUG_SHELL_OUTER,
    RECEPTACLE_INNER,
    USBInsertionEnv,
    usb_mating_state,
)
from gromp_policies.lie import inhand_se2_to_matrix, matrix_to_pose9, rot_xyz, se3_inv

MM = 1e-3


@pytest.fixture(scope="module")
def env():
    e = USBInsertionEnv(tactile="direct")
    yield e
    e.close()


def _tool_pose(env, gap, lateral=(0.0, 0.0), rot=(0.0, 0.0, 0.0)):
    """Tool pose holding the (nominal in-hand) receptacle ``gap`` in front of full mating."""
    T_so = env.mated_object_pose
    T_so[:3, :3] = rot_xyz(rot) @ T_so[:3, :3]
    mouth = env.plug_mouth_pose
    T_so[:3, 3] += (FULL_DEPTH + gap) * mouth[:3, 0] + mouth[:3, 1:3] @ np.asarray(lateral)
    return T_so @ se3_inv(inhand_se2_to_matrix(env.inhand_nominal))


def _approach(env, gap_end, lateral=(0.0, 0.0), rot=(0.0, 0.0, 0.0), gap_start=0.006, n=5):
    """Handoff 6 mm in front of the mouth, then move straight along the axis to ``gap_end``."""
    options = {"T_st": _tool_pose(env, gap_start, lateral, rot), "inhand_se2": env.inhand_nominal}
    env.reset(seed=0, options=options)
    info = None
    for k in range(n):
        gap = gap_start + (gap_end - gap_start) * (k + 1) / n
        _, _, terminated, _, info = env.step(
            matrix_to_pose9(_tool_pose(env, gap, lateral, rot)).astype(np.float32)
        )
        if terminated:
            break
    return info


def _connector_boxes(env, names):
    """Centre and half size of named boxes in the receptacle's connector frame."""
    m = env.model
    R_bc = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    return {n: (R_bc.T @ m.geom(n).pos, m.geom(n).size.copy()) for n in names}


def test_fragments_compile_standalone():
    plug = load_spec("usb_insertion/usb_plug.xml").compile()
    assert plug.body("usb_plug").weldid == 0 and plug.njnt == 0  # static, on the world
    rec = load_spec("usb_insertion/usb_receptacle.xml").compile()
    assert rec.njnt == 1 and rec.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert rec.body(rec.jnt_bodyid[0]).name == "object"


def test_real_dimensions_and_clearances_in_compiled_model(env):
    m = env.model
    mouth = m.site("usb_plug_mouth").pos  # plug geoms relative to the mouth
    top, side = m.geom("usb_plug_shell_top"), m.geom("usb_plug_shell_left")
    plug_w = 2 * (side.pos[1] - mouth[1] + side.size[1])
    plug_h = 2 * (top.pos[2] - mouth[2] + top.size[2])
    assert plug_w == pytest.approx(PLUG_SHELL_OUTER[0], abs=1e-9)
    assert plug_h == pytest.approx(PLUG_SHELL_OUTER[1], abs=1e-9)
    assert 2 * top.size[0] == pytest.approx(12 * MM) and 2 * top.size[2] == pytest.approx(0.3 * MM)
    rec = _connector_boxes(env, ["usb_rec_shell_top", "usb_rec_shell_left", "usb_rec_tongue"])
    (pt, st), (pl, sl), (pg, sg) = rec.values()
    rec_w = 2 * (abs(pl[1]) - sl[1])
    rec_h = 2 * (abs(pt[2]) - st[2])
    assert (rec_w, rec_h) == pytest.approx(RECEPTACLE_INNER, abs=1e-9)
    # tenths of a millimetre of clearance per side, as the real connector
    assert (rec_w - plug_w) / 2 == pytest.approx(0.15 * MM, abs=1e-9)
    assert (rec_h - plug_h) / 2 == pytest.approx(0.15 * MM, abs=1e-9)
    # tongue (+z side) in the slot above the blade, with clearance; mirrored it hits the blade
    blade = m.geom("usb_plug_blade")
    blade_z = (blade.pos[2] - mouth[2] - blade.size[2], blade.pos[2] - mouth[2] + blade.size[2])
    slot = (blade_z[1], top.pos[2] - mouth[2] - top.size[2])
    tongue = (pg[2] - sg[2], pg[2] + sg[2])
    assert slot[0] < tongue[0] and tongue[1] < slot[1]
    assert tongue[0] - slot[0] == pytest.approx(0.15 * MM, abs=1e-9)
    assert slot[1] - tongue[1] == pytest.approx(0.15 * MM, abs=1e-9)
    assert blade_z[0] < -tongue[1] and -tongue[0] < blade_z[1]  # mirrored tongue hits the blade
    assert env.model.body_mass[env.physics.object_body] == pytest.approx(7.4e-3, rel=0.05)
    assert env.model.opt.timestep <= 0.002


def test_aligned_insertion_succeeds_and_check_leaves_state(env):
    # aligned 5 mm in front of the mouth: never inserted, so the one judge says no
    info = _approach(env, gap_end=5.0 * MM)
    assert not info["is_success"] and not env.check_success()
    # 5 mm on the plug: engaged, but more than a short stroke from mated
    info = _approach(env, gap_end=-5.0 * MM, n=11)
    assert not info["is_success"] and not env.check_success()
    assert env.mating_state().depth == pytest.approx(5.0 * MM, abs=1.0 * MM)
    # pushed on past the engagement depth: the step itself reports success and terminates
    info = _approach(env, gap_end=-9.0 * MM, n=15)
    assert info["is_success"]
    assert env.engaged_depth <= env.mating_state().depth < FULL_DEPTH
    qpos = env.data.qpos.copy()
    assert env.check_success()
    np.testing.assert_array_equal(env.data.qpos, qpos)  # the primitive ran on a scratch copy
    assert env.mating_state(env._scratch).depth == pytest.approx(FULL_DEPTH, abs=0.2 * MM)


@pytest.mark.parametrize(
    "lateral, rot",
    [
        ((2.0 * MM, 0.0), (0.0, 0.0, 0.0)),  # beyond clearance + lead-in, across
        ((0.0, 1.5 * MM), (0.0, 0.0, 0.0)),  # vertical
        ((0.0, 0.0), (0.0, 0.0, math.radians(5.0))),  # yawed
        ((0.0, 0.0), (0.0, math.radians(5.0), 0.0)),  # pitched
        ((0.0, 0.0), (math.radians(6.0), 0.0, 0.0)),  # rolled about the axis
    ],
)
def test_misaligned_insertion_fails(env, lateral, rot):
    # pushed as far as an aligned receptacle would go on: it jams at the mouth
    info = _approach(env, gap_end=-9.0 * MM, lateral=lateral, rot=rot, n=15)
    assert not info["is_success"]
    assert not env.check_success()
    assert env.mating_state().depth < 2 * MM


def test_flipped_receptacle_stops_on_the_blade():
    env = USBInsertionEnv(tactile="direct", plug_roll=math.pi)
    try:
        info = _approach(env, gap_end=-9.0 * MM, n=15)
        assert not info["is_success"] and not env.check_success()
        # the tongue lands on the contact blade 1.5 mm in
        assert env.mating_state().depth == pytest.approx(1.5 * MM, abs=0.3 * MM)
    finally:
        env.close()


def test_contact_with_the_plug_makes_the_receptacle_slip(env):
    # receptacle 2.5 mm too high: its face lands on the plug's overmould and is pushed back
    info = _approach(env, gap_end=0.5 * MM, lateral=(0.0, 2.5 * MM))
    se2_before = info["inhand_se2"].copy()
    for gap in np.arange(-2.0, -12.0, -2.0) * MM:  # the command runs ahead: slip above ~16 N
        _, _, _, _, info = env.step(
            matrix_to_pose9(_tool_pose(env, gap, (0.0, 2.5 * MM))).astype(np.float32)
        )
    slip = info["inhand_se2"] - se2_before
    # slid along the connector axis (tool y) and turned about the pinch axis in the grasp
    assert abs(slip[0]) > 1.0 * MM and abs(slip[2]) > math.radians(1.0)
    assert info["insertion_depth"] < 0.5 * MM
    assert not info["is_success"]


def test_dense_reward_components():
    env = USBInsertionEnv(tactile="direct", dense_reward=True)
    try:
        obs, _ = env.reset(seed=3)
        _, reward, _, _, info = env.step(obs["proprio"])
        terms = {k: v for k, v in info.items() if k.startswith("reward_")}
        assert set(terms) == {"reward_reach", "reward_insert", "reward_success"}
        assert reward == pytest.approx(sum(terms.values()))
        assert 0.0 < terms["reward_reach"] < 1.0 and terms["reward_insert"] == 0.0
    finally:
        env.close()


def test_usb_mating_state_pure():
    T_m = np.eye(4)
    T_f = np.eye(4)
    T_f[:3, :3] = np.diag([-1.0, -1.0, 1.0])
    T_f[:3, 3] = [-0.01, 0.001, -0.002]
    st = usb_mating_state(T_m, T_f)
    assert st.depth == pytest.approx(0.01)
    np.testing.assert_allclose(st.lateral, [0.001, -0.002])
    assert st.tilt == pytest.approx(0.0, abs=1e-9) and st.roll == pytest.approx(0.0, abs=1e-9)
    T_f[:3, :3] = T_f[:3, :3] @ np.diag([1.0, -1.0, -1.0])  # upside down about the axis
    assert abs(usb_mating_state(T_m, T_f).roll) == pytest.approx(math.pi)
    with pytest.raises(ValueError, match="4x4"):
        usb_mating_state(np.eye(3), T_f)


def test_bad_arguments(env):
    with pytest.raises(ValueError, match="plug_roll"):
        USBInsertionEnv(plug_roll=float("nan"))
    with pytest.raises(ValueError, match="primitive_speed"):
        USBInsertionEnv(primitive_speed=0.0)
    with pytest.raises(ValueError, match="direction"):
        guarded_linear_move(env.physics, env.controller, env._simulate, np.zeros(3), 0.01)
    with pytest.raises(ValueError, match="distance"):
        guarded_linear_move(env.physics, env.controller, env._simulate, np.ones(3), -0.01)

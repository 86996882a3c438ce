"""Physics tests of ``gromp_envs/BatteryCover-v1``: dimensions, sliding primitive, latch, slip."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from gromp_envs.core.mjcf import load_spec
from gromp_envs.tasks.battery_cover import (
    COVER_PLATE,
    RAIL_CLEARANCE,
    SIDE_CLEARANCE,
    BatteryCoverEnv,
    cover_seat_state,
)
from gromp_policies.lie import inhand_se2_to_matrix, matrix_to_pose9, rot_xyz, se3_inv

MM = 1e-3
#: (x, z) waypoints of the cover relative to its closed pose: lower it onto the rail ledges
#: behind the remote body, then slide it onto the rails by a few millimetres.
ENGAGE_PATH = ((-52.0, 1.0), (-52.0, -0.5), (-47.0, -0.5), (-44.0, -0.5), (-40.0, -0.5))
#: ... and on to the closed pose, 5 mm per step.
CLOSE_PATH = (
    *ENGAGE_PATH,
    *((x, -0.5) for x in (-35.0, -30.0, -25.0, -20.0, -15.0, -10.0)),
    *((x, -0.5) for x in (-5.0, -2.0, 0.5, 0.5)),
)


#: ... and on along the rails to 3 mm behind the closed pose.
NEAR_PATH = (*ENGAGE_PATH, *((x, -0.5) for x in (-35.0, -30.0, -25.0, -20.0, -15.0, -10.0, -3.0)))


@pytest.fixture(scope="module")
def env():
    e = BatteryCoverEnv(tactile="direct")
    yield e
    e.close()


def _tool_pose(env, x, y=0.0, z=0.0, rot=(0.0, 0.0, 0.0)):
    """Tool pose holding the (nominal in-hand) cover at offset ``(x, y, z)`` from closed."""
    T_so = env.seated_object_pose
    T_so[:3, :3] = rot_xyz(rot) @ T_so[:3, :3]
    T_so[:3, 3] += env.seat_pose[:3, :3] @ np.array([x, y, z])
    return T_so @ se3_inv(inhand_se2_to_matrix(env.inhand_nominal))


def _engage(env, y=0.0, z=0.0, rot=(0.0, 0.0, 0.0), path=ENGAGE_PATH, stop_on_term=True):
    start = _tool_pose(env, -52.0 * MM, y, z + 4.0 * MM, rot)
    env.reset(seed=0, options={"T_st": start, "inhand_se2": env.inhand_nominal})
    info = None
    for x, zz in path:
        T = _tool_pose(env, x * MM, y, z + zz * MM, rot)
        _, _, terminated, _, info = env.step(matrix_to_pose9(T).astype(np.float32))
        if terminated and stop_on_term:
            break
    return info


def _box(env, name):
    """Centre and half size of a cover box in the cover frame (x closing, y across, z up)."""
    g = env.model.geom(name)
    R_bc = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    return R_bc.T @ g.pos, g.size.copy()


def _fixed(env, name):
    """Centre and half size of a remote-body box relative to the seat frame."""
    g = env.model.geom(name)
    return g.pos - env.model.site("battery_seat").pos, g.size.copy()


def test_fragments_compile_standalone():
    body = load_spec("battery_cover/remote_body.xml").compile()
    assert body.body("battery_body").weldid == 0  # static, on the world
    assert body.njnt == 1 and body.jnt_type[0] == mujoco.mjtJoint.mjJNT_SLIDE  # the catch
    cover = load_spec("battery_cover/battery_cover_part.xml").compile()
    assert cover.njnt == 1 and cover.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert cover.body(cover.jnt_bodyid[0]).name == "object"


def test_dimensions_and_clearances_in_compiled_model(env):
    _, plate = _box(env, "battery_plate")
    assert tuple(2 * plate) == pytest.approx(COVER_PLATE, abs=1e-9)
    rail_c, rail = _box(env, "battery_rail_left")
    skirt_c, skirt = _box(env, "battery_skirt_left")
    block_c, block = _fixed(env, "battery_block_edge_left")
    groove_c, groove = _fixed(env, "battery_groove_core")
    ledge_c, ledge = _fixed(env, "battery_ledge")
    # skirts straddle the compartment block, rails run in the groove under it
    assert (skirt_c[1] - skirt[1]) - (block_c[1] + block[1]) == pytest.approx(SIDE_CLEARANCE)
    assert (rail_c[1] - rail[1]) - (groove_c[1] + groove[1]) == pytest.approx(SIDE_CLEARANCE)
    groove_top = block_c[2] - block[2]
    assert groove_top - (rail_c[2] + rail[2]) == pytest.approx(RAIL_CLEARANCE)
    assert 2 * rail[2] == pytest.approx(0.8 * MM)
    assert (rail_c[2] - rail[2]) == pytest.approx(ledge_c[2] + ledge[2])  # rails rest on ledges
    # the closed cover's outer face is flush with the end stop
    front_c, front = _fixed(env, "battery_front")
    assert front_c[2] + front[2] == pytest.approx(plate[2])
    assert env.model.body_mass[env.physics.object_body] == pytest.approx(4.0e-3, rel=0.05)
    assert env.model.opt.timestep <= 0.002


def test_cover_on_the_rails_slides_home_and_latches(env):
    # resting on the ledges 50 mm behind, not yet on the rails: not mated, the judge says no
    info = _engage(env, path=ENGAGE_PATH[:2] + ((-50.0, -0.5),))
    assert not info["is_success"] and info["cover_offset"][0] < -44 * MM
    assert not env.check_success()
    # on the rails but 10 mm short of the seat: more than a short stroke away
    info = _engage(env, path=NEAR_PATH[:-2])
    assert not info["is_success"] and not env.check_success()
    # within the primitive's stroke the step itself reports success and terminates
    info = _engage(env, path=NEAR_PATH)
    assert info["is_success"]
    assert -env.primitive_stroke <= info["cover_offset"][0] < -1.0 * MM
    qpos = env.data.qpos.copy()
    assert env.check_success()
    np.testing.assert_array_equal(env.data.qpos, qpos)  # the test ran on a scratch copy
    scratch = env._scratch
    assert env.seated(scratch) and env.latched(scratch)
    assert env.seat_state(scratch).offset[0] == pytest.approx(0.0, abs=0.3 * MM)


def test_latch_holds_the_closed_cover(env):
    info = _engage(env, path=CLOSE_PATH, stop_on_term=False)
    assert env.seated() and env.latched()
    se2 = info["inhand_se2"].copy()
    # pull back by 3 mm of command: the hand stays behind, pulling with about 8 N, and the
    # catch's face holds the cover (no slip in the grasp either)
    for _ in range(3):
        T = _tool_pose(env, -3.0 * MM, z=-0.5 * MM)
        _, _, _, _, info = env.step(matrix_to_pose9(T).astype(np.float32))
    lag = (info["T_st"][:3, 3] - T[:3, 3]) @ env.seat_pose[:3, 0]
    assert lag > 2.0 * MM
    assert abs(info["inhand_se2"][0] - se2[0]) < 0.5 * MM
    assert env.seat_state().offset[0] > -0.5 * MM
    assert env.latched()


@pytest.mark.parametrize(
    "y, z, rot",
    [
        (0.0, 4.0 * MM, (0.0, 0.0, 0.0)),  # on top of the compartment block: off the rails
        (0.0, 1.5 * MM, (0.0, 0.0, 0.0)),  # rails above the grooves
        (4.0 * MM, 0.0, (0.0, 0.0, 0.0)),  # a skirt lands on the block: off the rails
        (0.0, 0.0, (0.0, 0.0, math.radians(4.0))),  # yawed: the rails jam
    ],
)
def test_cover_off_the_rails_fails(env, y, z, rot):
    # driven the whole way to the seat: an aligned cover would have succeeded on the way
    info = _engage(env, y=y, z=z, rot=rot, path=CLOSE_PATH)
    assert not info["is_success"]
    assert not env.check_success()
    assert not env.latched()


def test_contact_with_the_body_makes_the_cover_slip(env):
    # seated cover pushed further against the end stop: it slides in the grasp
    info = _engage(env, path=CLOSE_PATH, stop_on_term=False)
    se2_before = info["inhand_se2"].copy()
    for x in (3.0, 6.0, 9.0, 12.0):
        _, _, _, _, info = env.step(
            matrix_to_pose9(_tool_pose(env, x * MM, z=-0.5 * MM)).astype(np.float32)
        )
    assert abs(info["inhand_se2"][0] - se2_before[0]) > 1.0 * MM
    assert info["cover_offset"][0] < 0.5 * MM


def test_dense_reward_components():
    env = BatteryCoverEnv(tactile="direct", dense_reward=True)
    try:
        obs, _ = env.reset(seed=3)
        _, reward, _, _, info = env.step(obs["proprio"])
        terms = {k: v for k, v in info.items() if k.startswith("reward_")}
        assert set(terms) == {"reward_align", "reward_slide", "reward_success"}
        assert reward == pytest.approx(sum(terms.values()))
        assert 0.0 < terms["reward_align"] <= 1.0 and terms["reward_success"] == 0.0
    finally:
        env.close()


def test_cover_seat_state_pure():
    T_seat = np.eye(4)
    T_cover = np.eye(4)
    T_cover[:3, :3] = rot_xyz([0.0, 0.0, 0.1])
    T_cover[:3, 3] = [-0.01, 0.002, 0.0]
    st = cover_seat_state(T_seat, T_cover)
    np.testing.assert_allclose(st.offset, [-0.01, 0.002, 0.0])
    assert st.tilt == pytest.approx(0.1)
    with pytest.raises(ValueError, match="4x4"):
        cover_seat_state(T_seat, np.eye(3))


def test_bad_arguments():
    with pytest.raises(ValueError, match="primitive_speed"):
        BatteryCoverEnv(primitive_speed=-1.0)


def _imprint_edge_mm(pressure_row_mean, pitch_mm):
    """Position (mm, from the first column's centre) where a pad's column-mean pressure crosses
    half its plateau (the imprint's one edge; the two pads are mirrored), interpolated between
    cells."""
    p = np.asarray(pressure_row_mean, dtype=np.float64)
    half = 0.5 * np.median(p[p > 0.5 * p.max()])
    idx = np.flatnonzero((p[:-1] - half) * (p[1:] - half) < 0)
    assert idx.size == 1, f"expected one edge, got {idx} in {np.round(p, 1)}"
    i = int(idx[0])
    return pitch_mm * (i + (p[i] - half) / (p[i] - p[i + 1]))


def test_pads_see_the_covers_back_end_so_its_slide_is_observable():
    """The hand grasps the cover towards its back end (in-hand ``y`` 14 mm), so the end of the
    skirts lies on the pads: sliding the cover along the skirts (``y``) moves the edge of the
    imprint by the same distance, over the whole reset range, and the gel images change."""
    from gromp_envs.tactile.gel import CELL_PITCH_MM

    env = BatteryCoverEnv(tactile="direct", obs_tactile_rgb=True)
    try:
        nominal = np.asarray(env.inhand_nominal, dtype=np.float64)
        T_st = env.reset(seed=3)[1]["T_st"]

        def gel(dy=0.0):
            se2 = nominal + np.array([dy, 0.0, 0.0])
            obs, info = env.reset(seed=3, options={"T_st": T_st, "inhand_se2": se2})
            np.testing.assert_allclose(info["inhand_se2"][:2], se2[:2], atol=2e-4)
            pressure = env.tactile.pressure.mean(axis=1)  # (2 pads, columns)
            edges = [_imprint_edge_mm(pressure[k], CELL_PITCH_MM) for k in range(2)]
            return obs["tactile_rgb"].astype(np.float32), np.array(edges)

        ref_rgb, ref_edges = gel()
        for dy in (-3 * MM, 3 * MM):  # the ends of the reset range of y
            rgb, edges = gel(dy=dy)
            assert np.abs(rgb - ref_rgb).mean() > 0.5  # grey levels
            # the edge moves by the slide on both pads (within a quarter of a cell)
            np.testing.assert_allclose(np.abs(edges - ref_edges), 3.0, atol=0.45)
    finally:
        env.close()

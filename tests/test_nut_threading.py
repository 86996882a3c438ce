"""Tests of the nut threading task: thread geometry, thread physics, engagement tracking."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import mujoco
import numpy as np
import pytest

from gromp_envs.tasks import nut_threading as nt

PITCH = nt.M20.pitch


# --------------------------------------------------------------------------- test rig
@dataclass
class Rig:
    """The nut welded (stiff but compliant) to a hand-like driver: x/y/z slides + yaw hinge."""

    model: mujoco.MjModel
    data: mujoco.MjData
    weld: int
    nut: int
    tracker: nt.ThreadTracker

    def T_so(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[self.nut].reshape(3, 3)
        T[:3, 3] = self.data.xpos[self.nut]
        return T

    def release(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        data.eq_active[self.weld] = 0


def make_rig(
    tilt_deg: float = 0.0,
    yaw0_deg: float = 0.0,
    offset_xy=(0.0, 0.0),
    geometry: nt.ThreadGeometry = nt.M20,
) -> Rig:
    """Nut 2 mm above the thread end, held by a driver; ``tilt_deg`` tilts it about world x."""
    g = geometry
    z0 = g.bolt_thread_top + g.nut_thickness / 2.0 + 2e-3
    pos = (offset_xy[0], offset_xy[1], z0)
    quat = np.zeros(4)
    mujoco.mju_euler2Quat(quat, np.radians([tilt_deg, 0.0, yaw0_deg]), "xyz")
    spec = nt.nut_bolt_spec(geometry=g, nut_pos=pos, nut_quat=tuple(quat))
    driver = spec.worldbody.add_body(name="driver", pos=pos)
    slide, hinge = mujoco.mjtJoint.mjJNT_SLIDE, mujoco.mjtJoint.mjJNT_HINGE
    for name, axis, kind in (
        ("drive_x", (1, 0, 0), slide),
        ("drive_y", (0, 1, 0), slide),
        ("drive_z", (0, 0, 1), slide),
        ("drive_yaw", (0, 0, 1), hinge),
    ):
        driver.add_joint(
            name=name,
            type=kind,
            axis=axis,
            damping=0.5 if kind == slide else 2e-3,
            armature=0.05 if kind == slide else 1e-4,
        )
    driver.add_geom(
        type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.004, 0, 0], mass=0.2, contype=0, conaffinity=0
    )
    grip = driver.add_body(name="grip", quat=quat)
    grip.add_geom(
        type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.002, 0, 0], mass=0.05, contype=0, conaffinity=0
    )
    weld = spec.add_equality(
        name="hold",
        type=mujoco.mjtEq.mjEQ_WELD,
        objtype=mujoco.mjtObj.mjOBJ_BODY,
        name1="grip",
        name2=nt.NUT_BODY,
    )
    # anchor 0, relpose from qpos0; torquescale 5 makes it a nearly rigid hand in rotation
    # (a weld's data has 11 or 12 entries, depending on the MuJoCo version)
    weld.data = np.r_[np.zeros(10), 5.0, np.zeros(len(weld.data) - 11)]
    weld.solref = [0.004, 1.0]
    for name in ("drive_x", "drive_y"):
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=2e4, kv=100.0)
    act = spec.add_actuator(name="drive_yaw", target="drive_yaw", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_position(kp=2.0, kv=0.05)
    act = spec.add_actuator(name="drive_z", target="drive_z", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_motor()
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    nut = int(model.body(nt.NUT_BODY).id)
    T_sb = np.eye(4)
    T_sb[:3, :3] = data.xmat[model.body(nt.BOLT_BODY).id].reshape(3, 3)
    T_sb[:3, 3] = data.xpos[model.body(nt.BOLT_BODY).id]
    rig = Rig(model, data, int(model.equality("hold").id), nut, nt.ThreadTracker(T_sb))
    rig.tracker.reset(rig.T_so())
    return rig


def drive(rig: Rig, seconds: float, turns_per_s: float, push: float, start_delay=0.2) -> list:
    """Turn the driver at ``turns_per_s`` (tightening) while pushing down with ``push`` newtons.

    Returns a list of ThreadState samples, one per 10 ms.
    """
    m, d = rig.model, rig.data
    dt = m.opt.timestep
    supported = (m.body_subtreemass[m.body("driver").id] + m.body_mass[rig.nut]) * 9.81
    samples = []
    yaw0 = float(d.ctrl[2])
    for k in range(round(seconds / dt)):
        t = k * dt
        d.ctrl[2] = yaw0 - 2 * math.pi * turns_per_s * max(0.0, t - start_delay)
        d.ctrl[3] = supported - push
        mujoco.mj_step(m, d)
        if k % 10 == 9:
            samples.append(rig.tracker.update(rig.T_so()))
    return samples


# ------------------------------------------------------------------------------ geometry
def test_compiled_m20_dimensions():
    spec = nt.nut_bolt_spec()
    model = spec.compile()
    ridge = [i for i in range(model.ngeom) if model.geom(i).name.startswith("bolt_ridge")]
    nut_ridge = [i for i in range(model.ngeom) if model.geom(i).name.startswith("nut_ridge")]
    seg = nt.M20.segments_per_turn
    assert len(ridge) == pytest.approx(seg * 30e-3 / PITCH, abs=seg / 2)
    assert len(nut_ridge) == pytest.approx(seg / nt.M20.nut_ridge_stride * 15e-3 / PITCH, abs=3)
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    # crest radius of the bolt ridge: capsule axis ends + capsule radius (world, bolt at origin)
    r = model.geom_size[ridge, 0]
    half = model.geom_size[ridge, 1]
    ends = []
    for sign in (-1, 1):
        ends.append(d.geom_xpos[ridge] + sign * half[:, None] * d.geom_xmat[ridge][:, [2, 5, 8]])
    ends = np.concatenate(ends)
    major = 2 * (np.hypot(ends[:, 0], ends[:, 1]).max() + r.max())
    assert major == pytest.approx(20e-3, abs=0.1e-3)
    # the nut's crest (its minor diameter) clears the bolt core and overlaps the bolt crest
    core = model.geom("bolt_core").size[0]
    assert 2 * core < nt.M20.nut_minor_diameter < major - 2e-3
    # hexagon: three boxes 30 mm across flats, 16 mm thick
    hexes = [model.geom(f"nut_hex{k}") for k in range(3)]
    for g in hexes:
        assert 2 * g.size[0] == pytest.approx(30e-3)
        assert 2 * g.size[2] == pytest.approx(16e-3)
    # lead of the bolt ridge: rise per 360 degrees of its vertices
    z = np.sort(d.geom_xpos[ridge, 2])
    assert (z[seg:] - z[:-seg]).mean() == pytest.approx(2.5e-3, rel=1e-6)


def test_helix_polyline_is_on_the_helix():
    v = nt.helix_polyline(0.01, 0.002, 0.0, 0.01, 16, phase=0.0005)
    theta = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
    assert np.allclose(np.hypot(v[:, 0], v[:, 1]), 0.01)
    assert np.allclose(v[:, 2], 0.0005 + 0.002 * theta / (2 * np.pi))
    assert v[:, 2].min() >= 0.0 and v[:, 2].max() <= 0.01
    assert np.all(np.diff(theta) > 0)  # right-handed: z grows with counter-clockwise theta


@pytest.mark.parametrize(
    "kwargs",
    [
        {"pitch": 0.0},
        {"ridge_radius": -1.0},
        {"segments_per_turn": 4},
        {"nut_ridge_stride": 0},
        {"nut_ridge_stride": 7},
        {"ridge_radius": 0.7e-3},
        {"nut_ridge_radius": 10.5e-3},
    ],
)
def test_thread_geometry_rejects_bad_values(kwargs):
    with pytest.raises(ValueError):
        nt.ThreadGeometry(**kwargs)


def test_m20_axial_play_is_small_but_positive():
    assert 0.05e-3 < nt.M20.axial_play < 0.3e-3


# ---------------------------------------------------------------------------- tracking
def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_turn_about_axis_sign_and_size():
    z = np.array([0, 0, 1.0])
    assert nt.turn_about_axis(np.eye(3), _rot_z(0.3), z) == pytest.approx(0.3)
    assert nt.turn_about_axis(_rot_z(1.0), _rot_z(0.7), z) == pytest.approx(-0.3)
    with pytest.raises(ValueError):
        nt.turn_about_axis(np.eye(4), np.eye(3), z)


def test_tracker_accumulates_several_turns_of_a_screw_motion():
    tracker = nt.ThreadTracker(np.eye(4))
    top = nt.M20.bolt_thread_top
    T = np.eye(4)
    T[2, 3] = top + 0.008  # nut bottom at the thread end
    assert tracker.reset(T).engagement == pytest.approx(0.0)
    for k in range(1, 91):  # 2.5 tightening turns in 10 degree steps along the helix
        a = -math.radians(10 * k)
        T = np.eye(4)
        T[:3, :3] = _rot_z(a)
        T[2, 3] = top + 0.008 + PITCH * a / (2 * math.pi)
        state = tracker.update(T)
    assert state.turns == pytest.approx(2.5)
    assert state.advance == pytest.approx(2.5 * PITCH)
    assert state.engagement == pytest.approx(2.5 * PITCH)
    assert state.tilt == pytest.approx(0.0, abs=1e-9)


def test_thread_engagement_is_clipped():
    T = np.eye(4)
    T[2, 3] = 1.0
    assert nt.thread_engagement(np.eye(4), T) == 0.0
    T[2, 3] = 0.0
    assert nt.thread_engagement(np.eye(4), T) == pytest.approx(nt.M20.nut_thickness)
    with pytest.raises(ValueError):
        nt.thread_engagement(np.eye(3), T)


# ------------------------------------------------------------------------------ physics
@pytest.fixture(scope="module")
def screwed() -> tuple[Rig, list]:
    rig = make_rig(yaw0_deg=17.0)
    samples = drive(rig, seconds=2.7, turns_per_s=1.0, push=3.0)
    return rig, samples


def test_screw_motion_threads_the_nut(screwed):
    rig, samples = screwed
    final = samples[-1]
    assert final.turns > 2.0
    assert final.engagement > PITCH * 1.5 + 2e-3  # more than 1.5 turns below the rest height
    assert final.tilt < math.radians(1.0)


def test_advance_per_turn_is_the_pitch(screwed):
    _, samples = screwed
    turns = np.array([s.turns for s in samples])
    advance = np.array([s.advance for s in samples])
    sel = turns > 0.5  # once the thread has caught
    slope = np.polyfit(turns[sel], advance[sel], 1)[0]
    assert slope == pytest.approx(PITCH, rel=0.05)


def test_threaded_nut_resists_a_lift(screwed):
    rig, _ = screwed
    result = nt.lift_test(rig.model, rig.data, force=30.0, release=rig.release)
    assert result.held, result
    assert result.rise < 1e-3  # twice the axial play plus contact and tilt compliance


def test_push_without_turn_stops_at_the_thread_start():
    rig = make_rig(yaw0_deg=17.0)
    light = drive(rig, seconds=0.5, turns_per_s=0.0, push=1.0)[-1]
    hard = drive(rig, seconds=0.7, turns_per_s=0.0, push=30.0)[-1]
    assert abs(hard.turns) < 0.01
    assert hard.engagement < PITCH  # sits on the first turn of the thread
    assert hard.advance - light.advance < PITCH / 4  # a 30x harder push does not get it further
    # not threaded: a straight pull takes it off
    assert not nt.lift_test(rig.model, rig.data, force=30.0, release=rig.release).held


@pytest.mark.parametrize("tilt_deg", [6.0, 12.0])
def test_tilted_nut_does_not_go_on(tilt_deg):
    rig = make_rig(tilt_deg=tilt_deg, yaw0_deg=17.0)
    samples = drive(rig, seconds=2.2, turns_per_s=1.0, push=3.0)
    final = samples[-1]
    assert final.turns > 1.5  # the driver did turn it
    assert final.engagement < PITCH  # ... but the thread never caught
    assert not nt.lift_test(rig.model, rig.data, force=30.0, release=rig.release).held


def test_continuous_nut_ridge_threads_the_same():
    import dataclasses

    rig = make_rig(yaw0_deg=17.0, geometry=dataclasses.replace(nt.M20, nut_ridge_stride=1))
    samples = drive(rig, seconds=2.2, turns_per_s=1.0, push=3.0)
    turns = np.array([s.turns for s in samples])
    advance = np.array([s.advance for s in samples])
    sel = turns > 0.5
    assert turns[-1] > 1.5
    assert np.polyfit(turns[sel], advance[sel], 1)[0] == pytest.approx(PITCH, rel=0.05)


@pytest.mark.slow
def test_raw_physics_rate_while_threading():
    """Bare nut/bolt physics stays above 1000 mj_step/s, even with the nut fully engaged."""
    rig = make_rig(yaw0_deg=17.0)
    rates = []
    for seconds in (1.5, 5.0):  # about 1 turn engaged, then the whole nut (16 mm) engaged
        drive(rig, seconds=seconds, turns_per_s=1.0, push=3.0)
        t0 = time.process_time()  # CPU time of this process: robust to other load
        n = 1000
        drive(rig, seconds=n * rig.model.opt.timestep, turns_per_s=1.0, push=3.0, start_delay=0)
        rates.append(n / (time.process_time() - t0))
    assert rig.tracker.state.engagement > 14e-3
    assert min(rates) > 1000, rates


# ----------------------------------------------------------------------------------- env
TOP_DOWN = np.diag([1.0, -1.0, -1.0])


def _pose9(T: np.ndarray) -> np.ndarray:
    return np.concatenate([T[:3, 3], T[:3, 0], T[:3, 1]]).astype(np.float32)


@pytest.fixture(scope="module")
def env():
    from gromp_envs.tasks.nut_threading import NutThreadingEnv

    e = NutThreadingEnv(tactile="direct")
    yield e
    e.close()


def _start_above_bolt(env, height=0.003, inhand=(0.0, 0.004, 0.0)):
    """Reset with the nut coaxial with the bolt, its bottom ``height`` above the thread end."""
    T = np.eye(4)
    T[:3, :3] = TOP_DOWN
    T[2, 3] = env.thread.bolt_thread_top + env.thread.nut_thickness / 2 + height + inhand[1]
    return env.reset(seed=0, options={"T_st": T, "inhand_se2": np.array(inhand)})


def _screw(env, target: np.ndarray, n: int, deg_per_step: float = 20.0):
    for _ in range(n):
        target[:3, :3] = _rot_z(-math.radians(deg_per_step)) @ target[:3, :3]
        target[2, 3] -= PITCH * deg_per_step / 360.0
        out = env.step(_pose9(target))
        if out[2] or out[3]:
            return out
    return out


def test_env_is_registered_and_passes_check_env():
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    import gromp_envs  # noqa: F401

    e = gym.make("gromp_envs/NutThreading-v1", tactile="direct")
    assert e.spec.max_episode_steps == 256
    check_env(e.unwrapped, skip_render_check=True)
    e.close()


def test_contact_makes_the_nut_slip_in_the_grasp(env):
    obs, info = _start_above_bolt(env)
    se2_0 = info["inhand_se2"].copy()
    target = info["T_st"].copy()
    for _ in range(4):  # press 12 mm down, no turning: the nut stops on the thread start
        target[2, 3] -= 0.003
        obs, _, term, trunc, info = env.step(_pose9(target))
    assert not (term or trunc)
    # the nut slid towards the palm (tool -z) and its contact shows in the shear field
    assert se2_0[1] - info["inhand_se2"][1] > 2e-3
    assert info["nut_engagement"] < PITCH
    assert np.abs(obs["shear"]).max() > 0.05
    assert not info["is_success"]
    assert not env.check_success()  # not threaded: the lift test pulls it off


def test_scripted_screw_motion_succeeds(env):
    obs, info = _start_above_bolt(env, inhand=(0.001, 0.004, math.radians(2.0)))
    target = info["T_st"].copy()
    # turn the tool so that the nut axis is vertical (oracle in-hand pose), then screw
    R_so = info["T_so"][:3, :3]
    yaw = math.atan2(R_so[1, 0], R_so[0, 0])
    target[:3, :3] = _rot_z(yaw) @ TOP_DOWN @ info["T_to"][:3, :3].T
    target[2, 3] -= 0.004
    env.step(_pose9(target))
    obs, reward, term, trunc, info = _screw(env, target, 60)
    assert info["is_success"] and term and not trunc
    assert reward == 1.0
    assert info["nut_turns"] > 1.0
    assert info["nut_engagement"] >= env.success_engagement
    state = env.thread_state
    assert env.check_success()  # on a scratch copy: the state is untouched
    assert env.thread_state == state


def test_pickled_env_keeps_the_thread_tracker(env):
    import pickle

    _, info = _start_above_bolt(env)
    _screw(env, info["T_st"].copy(), 6)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.thread_state == env.thread_state
    a = _pose9(env.target_pose)
    _, _, _, _, i1 = env.step(a)
    _, _, _, _, i2 = clone.step(a)
    assert i1["nut_turns"] == pytest.approx(i2["nut_turns"], abs=1e-9)
    clone.close()


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"thread_friction": -0.1}, ValueError),
        ({"lift_force": 0.0}, ValueError),
        ({"success_engagement": 0.1}, ValueError),
        ({"thread": "M20"}, TypeError),
        ({"timestep": 0.004}, ValueError),
    ],
)
def test_env_rejects_bad_arguments(kwargs, error):
    from gromp_envs.tasks.nut_threading import NutThreadingEnv

    with pytest.raises(error):
        NutThreadingEnv(**kwargs)

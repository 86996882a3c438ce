"""The realism ladder (:mod:`gromp_envs.core.realism`): keywords, rungs and their physics."""

from __future__ import annotations

import hashlib
import math
import pickle

import gymnasium as gym
import numpy as np
import pytest

import gromp_envs  # noqa: F401  (registers the envs)
from gromp_envs.core.realism import (
    FIELD,
    IDEAL,
    LAB,
    REALISM_KEYS,
    RUNGS,
    Realism,
    resolve_realism,
)
from gromp_envs.experts import make_expert
from gromp_envs.geometry import pose9_to_matrix_single
from gromp_envs.tasks.registry import TASKS

PEG = "gromp_envs/PegInsertion-v1"

#: Fingerprints of a 40-step kinesthetic expert rollout (seed 3) recorded on main *before* the
#: ladder existed (82c6de7): ``realism="ideal"`` must reproduce the simulation bit for bit.
#: The battery cover's entries are of 97a5861, where its grasp moved towards the cover's back
#: end (in-hand y 14 mm) on purpose; its other physics is that of 82c6de7.
GOLDEN = {
    ("peg", "direct"): "f65df91f89e0948d",
    ("nut", "direct"): "2eb94d0d68c5365d",
    ("usb", "direct"): "0b51af244147358b",
    ("battery", "direct"): "fe661149716c8583",
    ("peg", "flow"): "76fa9ba9dfb13c01",
}


def rollout_fingerprint(task: str, tactile: str, steps: int = 40, seed: int = 3, **kw) -> str:
    env = gym.make(TASKS[task].env_id, tactile=tactile, **kw)
    obs, info = env.reset(seed=seed)
    expert = make_expert(env, style="kinesthetic")
    expert.reset(seed=seed)
    h = hashlib.sha256()

    def add(obs, info):
        for a in (obs["proprio"], obs["shear"], info["T_so"], info["T_st"]):
            h.update(np.round(np.asarray(a, np.float64), 9).tobytes())

    add(obs, info)
    for _ in range(steps):
        action, _ = expert.predict(obs)
        obs, _r, term, trunc, info = env.step(action)
        add(obs, info)
        if term or trunc:
            break
    env.close()
    return h.hexdigest()[:16]


#: The same rollouts at ``realism="lab"``, recorded at ebf8dbe (the revision the regime map in
#: benchmarks/README.md ran): a change of the lab rung's behaviour must be deliberate (the
#: battery cover's entry: 97a5861, its grasp towards the back end).
GOLDEN_LAB = {
    ("peg", "direct"): "52873cf730820720",
    ("nut", "direct"): "8bfc74a9c3d103e4",
    ("usb", "direct"): "877be346cbc298f2",
    ("battery", "direct"): "2495afc412cfee3d",
    ("peg", "flow"): "153a6ab814dd8f70",
}


@pytest.mark.parametrize(("task", "tactile"), sorted(GOLDEN_LAB))
def test_the_lab_rung_is_the_one_the_tables_measured(task, tactile):
    assert rollout_fingerprint(task, tactile, realism="lab") == GOLDEN_LAB[(task, tactile)]


@pytest.mark.parametrize(("task", "tactile"), sorted(GOLDEN))
def test_ideal_reproduces_the_simulation_before_the_ladder(task, tactile):
    assert rollout_fingerprint(task, tactile) == GOLDEN[(task, tactile)]
    if tactile == "direct":  # naming the rung, or zeroing every keyword, is the same
        zeros = {k: 0 if k == "latency" else 0.0 for k in ("latency", "push_force")}
        assert (
            rollout_fingerprint(task, tactile, realism="ideal", **zeros) == GOLDEN[(task, tactile)]
        )


def test_rungs_and_overrides():
    assert list(RUNGS) == ["ideal", "lab", "field"]
    assert IDEAL.ideal and not LAB.ideal and not FIELD.ideal
    assert resolve_realism("lab") == ("lab", LAB)
    name, r = resolve_realism("lab", {"latency": 3})
    assert name == "lab+" and r.latency == 3 and r.fixture_pos == LAB.fixture_pos
    assert resolve_realism("lab", {"latency": LAB.latency}) == ("lab", LAB)
    assert resolve_realism(Realism(latency=2))[0] == "custom"
    assert resolve_realism(Realism())[0] == "ideal"
    env = gym.make(PEG, realism="lab", latency=2, tactile="direct")
    assert env.unwrapped.realism_name == "lab+" and env.unwrapped.realism.latency == 2
    # the harsher rung is harsher in every imperfection
    for key in REALISM_KEYS:
        if key not in ("push_duration", "push_delay"):
            assert getattr(FIELD, key) >= getattr(LAB, key) > getattr(IDEAL, key), key


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"realism": "lab2"}, ValueError, r"unknown realism rung 'lab2'.*'ideal', 'lab', 'field'"),
        ({"realism": 3}, TypeError, "realism must be a rung name"),
        ({"latency": 1.5}, TypeError, "latency must be an int"),
        ({"latency": -1}, ValueError, "latency must be 0..20"),
        ({"fixture_pos": -1e-4}, ValueError, "fixture_pos must be a finite number >= 0"),
        ({"proprio_bias_pos": float("nan")}, ValueError, "proprio_bias_pos must be a finite"),
        ({"push_force": True}, TypeError, "push_force must be a real number"),
        ({"tactile_dropout": 1.0}, ValueError, "tactile_dropout must be a probability < 1"),
        ({"push_duration": 0.0}, ValueError, "push_duration must be > 0"),
        ({"fixture_wobble": 1.0}, TypeError, "unexpected keyword argument"),
        ({"tactile_noise": 0.1}, TypeError, r"did you mean \[.*'tactile_shear_noise'\]"),
        ({"latncy": 1}, TypeError, r"\['latncy'\]; did you mean \['latency'\]\? its keywords"),
        ({"foo": 1}, TypeError, r"\['foo'\]; its keywords are \[.*'grip_force'.*'latency'"),
    ],
)
def test_bad_realism_keywords_are_refused(kwargs, error, match):
    with pytest.raises(error, match=match):
        gym.make(PEG, tactile="direct", **kwargs)


def _lab_episode(seed: int, steps: int = 25, **kw) -> list[np.ndarray]:
    env = gym.make(PEG, realism="lab", tactile="flow", **kw)
    obs, _ = env.reset(seed=seed)
    expert = make_expert(env, style="kinesthetic")
    expert.reset(seed=seed)
    out = [obs["proprio"], obs["shear"]]
    for _ in range(steps):
        action, _ = expert.predict(obs)
        obs, *_ = env.step(action)
        out += [obs["proprio"], obs["shear"]]
    env.close()
    return out


def test_a_rung_is_deterministic_under_seeds():
    a, b = _lab_episode(5), _lab_episode(5)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    c = _lab_episode(6)
    assert not np.array_equal(a[0], c[0])
    # a seedless reset after a seeded one repeats too, as Gymnasium's np_random does
    runs = []
    for _ in range(2):
        env = gym.make(PEG, realism="lab", tactile="direct")
        env.reset(seed=9)
        obs, _ = env.reset()
        runs.append(obs["proprio"])
    np.testing.assert_array_equal(*runs)


def test_calibration_bias_is_the_robots_frame():
    """Reported and commanded poses share the robot's frame: an arm commanding its own report
    stays where it is, although the report is off the true pose by the calibration."""
    env = gym.make(PEG, tactile="direct", proprio_bias_pos=1e-3, proprio_bias_rot=0.003)
    obs, info = env.reset(seed=2)
    offset = np.linalg.norm(obs["proprio"][:3] - info["T_st"][:3, 3])
    assert 2e-4 < offset < 6e-3
    hold = obs["proprio"].copy()
    ideal = gym.make(PEG, tactile="direct")
    ideal_obs, _ = ideal.reset(seed=2)  # the same handoff, no bias
    for _ in range(10):
        obs, _r, _t, _tr, info = env.step(hold)
        _o, _r, _t, _tr, ideal_info = ideal.step(ideal_obs["proprio"])
    # the hand moves exactly as the unbiased one does (sag under the part's weight alone)
    assert np.linalg.norm(info["T_st"][:3, 3] - ideal_info["T_st"][:3, 3]) < 2e-5
    # the robot's frame is the world's moved by the bias: the report is the true pose in it
    np.testing.assert_allclose(
        pose9_to_matrix_single(obs["proprio"]), env.unwrapped.robot_pose(info["T_st"]), atol=1e-6
    )
    # commanding the true (world) pose instead moves the hand by the calibration error
    env.reset(seed=2)
    _, info = env.reset(seed=2)
    true = np.concatenate([info["T_st"][:3, 3], info["T_st"][:3, 0], info["T_st"][:3, 1]])
    for _ in range(10):
        _o, _r, _t, _tr, moved = env.step(true.astype(np.float32))
    assert np.linalg.norm(moved["T_st"][:3, 3] - info["T_st"][:3, 3]) > 2e-4


def test_latency_delays_commands_by_whole_steps():
    env = gym.make(PEG, tactile="direct", latency=2)
    obs, info = env.reset(seed=0)
    u = env.unwrapped
    start = u.controller.target(u.data).copy()
    cmd = info["T_st"].copy()
    cmd[:3, 3] += [0.0, 0.0, 0.01]
    a = np.concatenate([cmd[:3, 3], cmd[:3, 0], cmd[:3, 1]]).astype(np.float32)
    targets = []
    for _ in range(3):
        env.step(a)
        targets.append(u.controller.target(u.data)[:3, 3].copy())
    np.testing.assert_allclose(targets[0], start[:3, 3], atol=1e-9)
    np.testing.assert_allclose(targets[1], start[:3, 3], atol=1e-9)
    np.testing.assert_allclose(targets[2], cmd[:3, 3], atol=1e-6)


def test_fixture_offset_moves_the_part_and_the_expert_follows():
    env = gym.make(PEG, tactile="direct", fixture_pos=1e-3, fixture_rot=0.01)
    u = env.unwrapped
    nominal = u.model.body_pos[u._fixture_id].copy()
    digest = u.physics_digest
    shifts = []
    for seed in range(3):
        env.reset(seed=seed)
        shifts.append(u.model.body_pos[u._fixture_id] - nominal)
        assert shifts[-1][2] == 0.0  # in the table plane
    assert all(np.linalg.norm(s[:2]) > 1e-6 for s in shifts)
    assert not np.allclose(shifts[0], shifts[1])
    assert u.physics_digest == digest  # the nominal model is what the digest describes
    env.close()
    fresh = gym.make(PEG, tactile="direct", fixture_pos=1e-3, fixture_rot=0.01)
    assert fresh.unwrapped.physics_digest == digest
    # the privileged expert reads the moved fixture and still inserts the peg (0.25 mm fit)
    env = gym.make(PEG, tactile="direct", fixture_pos=1.5e-3)
    obs, info = env.reset(seed=4)
    expert = make_expert(env)
    expert.reset(seed=4)
    for _ in range(120):
        action, _ = expert.predict(obs)
        obs, _r, term, trunc, info = env.step(action)
        if term or trunc:
            break
    assert info["is_success"]


def test_push_pulse_comes_after_the_first_contact():
    env = gym.make(PEG, tactile="direct", push_force=4.0, push_delay=0.3, push_duration=0.2)
    obs, _ = env.reset(seed=1)
    u = env.unwrapped
    ep = u.realism_episode
    assert ep.push_steps == 2 and ep.push_delay_steps <= 3
    np.testing.assert_allclose(np.linalg.norm(ep.push_wrench[:3]), 4.0)
    assert ep.push_wrench[2] == 0.0  # horizontal
    expert = make_expert(env, style="kinesthetic")
    expert.reset(seed=1)
    pushed = []
    for _ in range(60):
        pushed.append(ep.push_now())
        action, _ = expert.predict(obs)
        obs, _r, term, trunc, _ = env.step(action)
        assert not u.data.xfrc_applied.any()  # only during the pulse's steps
        if term or trunc:
            break
    assert ep.contact_step is not None
    steps = np.flatnonzero(pushed)
    assert len(steps) == 2 and steps[0] == ep.contact_step + ep.push_delay_steps


def test_tactile_imperfections():
    clean = gym.make(PEG, tactile="flow")
    noisy = gym.make(PEG, tactile="flow", tactile_image_noise=4.0)
    o1, _ = clean.reset(seed=0)
    o2, _ = noisy.reset(seed=0)
    # camera noise reaches the optical flow (not a post-hoc perturbation of the field)
    assert np.abs(o2["shear"] - o1["shear"]).mean() > 1e-3
    drop = gym.make(PEG, tactile="direct", tactile_dropout=0.3)
    lost = []
    obs, _ = drop.reset(seed=0)
    for _ in range(15):
        obs, *_ = drop.step(obs["proprio"])
        s = obs["shear"]
        lost.append(np.mean((s[0] == 0) & (s[1] == 0)))
    assert 0.2 < np.mean(lost) < 0.45  # both components of a lost marker, about 30 %
    rgb = gym.make(PEG, tactile="direct", obs_tactile_rgb=True, tactile_image_noise=3.0)
    ref = gym.make(PEG, tactile="direct", obs_tactile_rgb=True)
    a, _ = rgb.reset(seed=0)
    b, _ = ref.reset(seed=0)
    d = a["tactile_rgb"].astype(float) - b["tactile_rgb"].astype(float)
    assert 2.0 < d.std() < 4.0


def test_compliance_lowers_the_effective_stiffness():
    env = gym.make(PEG, tactile="direct", compliance=2e-4)
    k = env.unwrapped.gains.stiffness_trans
    assert math.isclose(k, 1.0 / (1.0 / 3000.0 + 2e-4))
    assert LAB.effective_stiffness(3000.0) < 3000.0 == IDEAL.effective_stiffness(3000.0)


def test_pickled_env_at_a_rung_continues_identically():
    env = gym.make(PEG, realism="lab", tactile="direct").unwrapped
    obs, _ = env.reset(seed=3)
    for _ in range(3):
        obs, *_ = env.step(obs["proprio"])
    copy = pickle.loads(pickle.dumps(env))
    a = env.step(obs["proprio"])[0]
    b = copy.step(obs["proprio"])[0]
    np.testing.assert_array_equal(a["proprio"], b["proprio"])
    np.testing.assert_array_equal(a["shear"], b["shear"])
    np.testing.assert_array_equal(
        env.model.body_pos[env._fixture_id], copy.model.body_pos[copy._fixture_id]
    )


def test_the_digest_and_the_datasets_name_the_rung(tmp_path):
    from gromp_envs.data import DatasetIdentity, collect_demos, load_episodes, open_dataset
    from gromp_envs.data.schema import DatasetMismatchError

    digests = {
        r: gym.make(PEG, realism=r, tactile="direct").unwrapped.physics_digest for r in RUNGS
    }
    assert len(set(digests.values())) == 3
    collect_demos(
        "peg",
        1,
        0,
        data_dir=tmp_path,
        env_kwargs={"tactile": "direct", "realism": "lab"},
        progress=False,
    )
    lab_id = TASKS["peg"].dataset_id(rung="lab")  # the default id carries the rung
    assert lab_id == "gromp/peg-insertion/expert-lab-v0"
    assert not (tmp_path / TASKS["peg"].dataset_id()).exists()  # never the ideal one's
    handle = open_dataset(lab_id, data_dir=tmp_path)
    assert handle.gromp["realism"] == "lab"
    episodes = load_episodes(lab_id, data_dir=tmp_path)
    assert len(episodes) == 1  # the biased report passes the plausibility check
    with pytest.raises(DatasetMismatchError, match="realism: expected 'ideal', found 'lab'"):
        open_dataset(lab_id, data_dir=tmp_path, expect=DatasetIdentity(realism="ideal"))


def test_the_documented_table_is_the_rungs():
    import gromp_envs.core.realism as realism

    scale = {"mm": 1e3, "deg": 180 / math.pi, "mm/N": 1e3}
    rows = [
        line.split("|")[1:-1] for line in realism.__doc__.splitlines() if line.startswith("| ``")
    ]
    assert [r[0].strip().strip("`") for r in rows] == list(REALISM_KEYS)
    for key, unit, lab, field in rows:
        f = scale.get(unit.strip(), 1.0)
        name = key.strip().strip("`")
        assert math.isclose(float(lab) / f, getattr(LAB, name), rel_tol=1e-9), name
        assert math.isclose(float(field) / f, getattr(FIELD, name), rel_tol=1e-9), name

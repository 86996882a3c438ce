"""Tests for gromp_envs.data: collection, atomic writing, resume, loading and validation.

A small contract-following fake env (kinematic tool, slipping object, tactile arrays derived
from the in-hand pose) keeps these tests fast; the experts' tests run the real tasks.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import gymnasium as gym
import h5py
import minari
import numpy as np
import pytest

from gromp_envs.data import (
    DatasetError,
    attempt_seeds,
    collect_demos,
    collect_inhand,
    load_episodes,
    load_inhand,
    object_pose_trajectories,
    open_dataset,
    record_episode,
    save_inhand,
)
from gromp_envs.data.collect import main as collect_main
from gromp_envs.data.schema import PARTIAL_DIRNAME
from gromp_policies.lie import inhand_se2_to_matrix, matrix_to_pose9, pose9_to_matrix, se3_inv

FAKE_ID = "gromp_test/FakeAssembly-v0"
DS_ID = "gromp_test/fake/expert-v0"


class FakeAssemblyEnv(gym.Env):
    """Kinematic stand-in that follows the env contract (spaces, info keys, seeding)."""

    metadata = {"render_modes": []}

    def __init__(self, obs_tactile_rgb: bool = False, jam_prob: float = 0.3) -> None:
        spaces = {
            "proprio": gym.spaces.Box(-np.inf, np.inf, (9,), np.float32),
            "shear": gym.spaces.Box(-10.0, 10.0, (4, 13, 18), np.float32),
        }
        if obs_tactile_rgb:
            spaces["tactile_rgb"] = gym.spaces.Box(0, 255, (2, 104, 144, 3), np.uint8)
        self.observation_space = gym.spaces.Dict(spaces)
        self.action_space = gym.spaces.Box(-np.inf, np.inf, (9,), np.float32)
        self.obs_tactile_rgb = obs_tactile_rgb
        self.jam_prob = jam_prob
        self.goal = np.eye(4)
        self.goal[:3, 3] = [0.4, 0.0, 0.1]

    def goal_pose(self) -> np.ndarray:
        return self.goal.copy()

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.T_st = np.eye(4)
        self.T_st[:3, 3] = self.goal[:3, 3] + self.np_random.uniform(-0.05, 0.05, 3)
        self.se2 = self.np_random.uniform([-0.004, -0.004, -0.1], [0.004, 0.004, 0.1])
        self.jammed = bool(self.np_random.random() < self.jam_prob)
        return self._obs(), self._info()

    def _T_to(self) -> np.ndarray:
        return inhand_se2_to_matrix(self.se2)

    def _success(self) -> bool:
        T_so = self.T_st @ self._T_to()
        return (not self.jammed) and np.linalg.norm(T_so[:3, 3] - self.goal[:3, 3]) < 1e-3

    def _obs(self):
        shear = np.broadcast_to(self.se2[[0, 1, 0, 1], None, None] * 1e3, (4, 13, 18)).astype(
            np.float32
        )
        obs = {
            "proprio": matrix_to_pose9(self.T_st).astype(np.float32),
            "shear": shear + self.np_random.normal(0, 0.01, (4, 13, 18)).astype(np.float32),
        }
        if self.obs_tactile_rgb:
            level = np.clip(128 + 1e4 * self.se2[:2], 0, 255).astype(np.uint8)
            img = np.zeros((2, 104, 144, 3), np.uint8)
            img[0, ..., 0], img[1, ..., 1] = level[0], level[1]
            obs["tactile_rgb"] = img
        return obs

    def _info(self):
        T_to = self._T_to()
        return {
            "T_st": self.T_st.copy(),
            "T_so": self.T_st @ T_to,
            "T_to": T_to,
            "inhand_se2": self.se2.copy(),
            "is_success": self._success(),
        }

    def step(self, action):
        T_cmd = pose9_to_matrix(np.asarray(action, np.float64))
        self.T_st[:3, :3] = T_cmd[:3, :3]
        self.T_st[:3, 3] += 0.6 * (T_cmd[:3, 3] - self.T_st[:3, 3])
        self.se2 = self.se2 + self.np_random.normal(0, [2e-4, 2e-4, 2e-3])  # slip
        success = self._success()
        return self._obs(), float(success), success, False, self._info()


class FakeExpert:
    """Drives the object (not the tool) to the goal using privileged T_to, like the experts."""

    name = "fake-expert"
    version = 3

    def __init__(self, env) -> None:
        self.env = env
        self.rng = np.random.default_rng()

    def reset(self, seed=None) -> None:
        self.rng = np.random.default_rng(seed)
        self.gain = self.rng.uniform(0.5, 1.0)

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        u = self.env.unwrapped
        T_st = pose9_to_matrix(obs["proprio"])
        T_so = T_st @ u._T_to()
        T_target = T_so.copy()
        T_target[:3, 3] += self.gain * (u.goal_pose()[:3, 3] - T_so[:3, 3])
        return matrix_to_pose9(T_target @ se3_inv(u._T_to())).astype(np.float32), state


class FakeHandler:
    """In-hand handler for the fake env: wiggles the tool for a fixed number of steps."""

    name = "fake-handler"
    version = 1

    def __init__(self, env, steps: int = 5) -> None:
        self.env, self.steps, self.t = env, steps, 0

    def reset(self, seed=None) -> None:
        self.rng, self.t = np.random.default_rng(seed), 0

    def done(self) -> bool:
        return self.t >= self.steps

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        self.t += 1
        a = np.asarray(obs["proprio"], np.float32).copy()
        a[:3] += self.rng.normal(0, 1e-3, 3).astype(np.float32)
        return a, state


class InterruptingExpert(FakeExpert):
    """Raises KeyboardInterrupt at the ``at``-th predict call, as a Ctrl-C would."""

    calls = 0
    at = 10**9

    def predict(self, obs, state=None, episode_start=None, deterministic=False):
        InterruptingExpert.calls += 1
        if InterruptingExpert.calls == InterruptingExpert.at:
            raise KeyboardInterrupt
        return super().predict(obs, state, episode_start, deterministic)


if FAKE_ID not in gym.registry:
    gym.register(FAKE_ID, entry_point=FakeAssemblyEnv, max_episode_steps=40)


def _collect(root: Path, n: int = 3, seed: int = 0, **kw):
    kw.setdefault("expert_factory", FakeExpert)
    kw.setdefault("env_kwargs", {"jam_prob": 0.0})
    return collect_demos(FAKE_ID, n, seed, data_dir=root, dataset_id=DS_ID, progress=False, **kw)


def _assert_same_episodes(a: list[dict], b: list[dict]) -> None:
    assert len(a) == len(b)
    for ea, eb in zip(a, b):
        assert ea.keys() == eb.keys()
        for k in ea:
            np.testing.assert_array_equal(ea[k], eb[k], err_msg=k)


@pytest.fixture(scope="module")
def rgb_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("rgb")
    summary = _collect(root, 3, seed=5, tactile_rgb=True, env_kwargs={"jam_prob": 0.4})
    return root, summary


def test_round_trip_matches_env(rgb_dataset):
    root, summary = rgb_dataset
    meta = open_dataset(DS_ID, data_dir=root).gromp
    assert summary.episodes == 3 and summary.attempts == 3 + summary.failed_attempts
    assert meta["attempts"] == summary.attempts
    eps = load_episodes(DS_ID, data_dir=root, include_tactile_rgb=True)
    assert len(eps) == 3
    env = gym.make(FAKE_ID, obs_tactile_rgb=True, jam_prob=0.4)
    expert = FakeExpert(env)
    kept = [a for a in range(meta["attempts"]) if a not in meta["failed_attempts"]]
    for ep, attempt, seed in zip(eps, kept, meta["episode_seeds"]):
        env_seed, expert_seed = attempt_seeds(5, attempt)
        assert env_seed == seed
        raw, ok = record_episode(env, expert, env_seed, expert_seed, tactile_rgb=True)
        assert ok
        T = raw["action"].shape[0]
        assert ep["proprio"].shape == (T, 9) and ep["proprio"].dtype == np.float32
        assert ep["shear"].shape == (T, 4, 13, 18) and ep["shear"].dtype == np.float32
        assert ep["T_so"].shape == (T, 4, 4) and ep["T_so"].dtype == np.float64
        assert ep["tactile_rgb"].shape == (T, 2, 104, 144, 3)
        np.testing.assert_array_equal(ep["action"], raw["action"])
        np.testing.assert_array_equal(ep["proprio"], raw["obs/proprio"][:-1])
        np.testing.assert_array_equal(ep["shear"], raw["obs/shear"][:-1])
        np.testing.assert_array_equal(ep["tactile_rgb"], raw["obs/tactile_rgb"][:-1])
        for k in ("T_so", "T_st", "T_to", "inhand_se2"):
            np.testing.assert_array_equal(ep[k], raw[f"info/{k}"][:-1])
    trajs = object_pose_trajectories(DS_ID, data_dir=root)
    assert [t.shape[0] for t in trajs] == [e["T_so"].shape[0] + 1 for e in eps]
    np.testing.assert_array_equal(trajs[0][:-1], eps[0]["T_so"])
    short = object_pose_trajectories(eps, max_episodes=2)
    assert len(short) == 2 and short[1].shape == eps[1]["T_so"].shape


def test_dataset_loads_with_minari_and_keeps_metadata(rgb_dataset):
    root, _ = rgb_dataset
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        assert DS_ID in minari.list_local_datasets()
        ds = minari.load_dataset(DS_ID)
        assert ds.total_episodes == 3
        ep = next(ds.iterate_episodes())
        assert ep.observations["shear"].shape[1:] == (4, 13, 18)
        assert ep.infos["T_to"].shape[1:] == (4, 4)
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH")
        else:
            os.environ["MINARI_DATASETS_PATH"] = old
    g = open_dataset(root / DS_ID).gromp
    assert g["env_id"] == FAKE_ID and g["env_version"] == 0
    assert g["expert_name"] == "fake-expert" and g["expert_version"] == 3
    assert g["base_seed"] == 5 and len(g["episode_seeds"]) == 3 and g["schema_version"] == 1


def test_same_seed_same_dataset_other_seed_differs(tmp_path):
    _collect(tmp_path / "a", 3, seed=1)
    _collect(tmp_path / "b", 3, seed=1)
    _collect(tmp_path / "c", 3, seed=2)
    a = load_episodes(DS_ID, data_dir=tmp_path / "a")
    _assert_same_episodes(a, load_episodes(DS_ID, data_dir=tmp_path / "b"))
    c = load_episodes(DS_ID, data_dir=tmp_path / "c")
    assert not np.array_equal(a[0]["T_so"][0], c[0]["T_so"][0])


def test_only_successes_kept_and_failures_counted(tmp_path):
    summary = _collect(tmp_path, 4, seed=3, env_kwargs={"jam_prob": 0.5})
    assert summary.failed_attempts > 0
    h = open_dataset(DS_ID, data_dir=tmp_path)
    assert len(h.gromp["failed_attempts"]) == summary.failed_attempts
    from gromp_envs.data.reader import read_raw_episodes

    for raw in read_raw_episodes(h, range(4)):
        assert raw["info/is_success"][-1]
    with pytest.raises(RuntimeError, match="successes"):
        collect_demos(
            FAKE_ID,
            3,
            0,
            data_dir=tmp_path / "x",
            dataset_id=DS_ID,
            progress=False,
            expert_factory=FakeExpert,
            env_kwargs={"jam_prob": 1.0},
            max_attempts=4,
        )


def test_interrupted_collection_is_not_loadable_and_resumes(tmp_path):
    ref = tmp_path / "ref"
    _collect(ref, 3, seed=7)
    ref_eps = load_episodes(DS_ID, data_dir=ref)
    root = tmp_path / "run"
    # Ctrl-C in the middle of the second attempt.
    InterruptingExpert.calls = 0
    InterruptingExpert.at = len(ref_eps[0]["action"]) + len(ref_eps[1]["action"]) // 2 + 1
    with pytest.raises(KeyboardInterrupt):
        _collect(root, 3, seed=7, expert_factory=InterruptingExpert)
    assert not (root / DS_ID).exists()
    with pytest.raises(FileNotFoundError, match="unfinished"):
        load_episodes(DS_ID, data_dir=root)
    assert (root / PARTIAL_DIRNAME).is_dir()
    with pytest.raises(FileExistsError, match="resume"):
        _collect(root, 3, seed=7)
    with pytest.raises(ValueError, match="base_seed"):
        _collect(root, 3, seed=8, resume=True)
    _collect(root, 3, seed=7, resume=True)
    _assert_same_episodes(load_episodes(DS_ID, data_dir=ref), load_episodes(DS_ID, data_dir=root))
    assert not (root / PARTIAL_DIRNAME).exists()


def test_existing_dataset_refused_or_overwritten(tmp_path):
    _collect(tmp_path, 2, seed=0)
    with pytest.raises(FileExistsError, match="overwrite"):
        _collect(tmp_path, 2, seed=0)
    _collect(tmp_path, 3, seed=1, overwrite=True)
    assert len(load_episodes(DS_ID, data_dir=tmp_path)) == 3


@pytest.mark.parametrize(
    ("n", "seed", "message"),
    [
        (2, -1, "seed must be a non-negative int, got -1"),
        (1.5, 0, "n_episodes must be an int >= 1, got 1.5"),
        (True, 0, "n_episodes must be an int >= 1, got True"),
    ],
)
def test_bad_counts_and_seeds_are_refused_before_anything_is_written(tmp_path, n, seed, message):
    with pytest.raises(ValueError, match=message):
        _collect(tmp_path, n, seed=seed)
    assert not any(tmp_path.rglob("*"))  # so the corrected call needs no overwrite or resume
    _collect(tmp_path, 2, seed=0)
    with pytest.raises(ValueError, match="max_episodes must be an int >= 0 or None, got 1.5"):
        load_episodes(DS_ID, max_episodes=1.5, data_dir=tmp_path)


def test_cli_refuses_existing_dataset(tmp_path, capsys):
    (tmp_path / "gromp" / "peg-insertion" / "expert-v0" / "data").mkdir(parents=True)
    rc = collect_main(
        ["--task", "peg", "--episodes", "1", "--data-dir", str(tmp_path), "--no-progress"]
    )
    assert rc == 2
    assert "already exists" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        collect_main(["--task", "peg", "--resume", "--overwrite"])


def test_order_and_max_episodes(tmp_path):
    _collect(tmp_path, 4, seed=0)
    eps = load_episodes(DS_ID, data_dir=tmp_path)
    perm = np.random.default_rng(11).permutation(4)
    sub = load_episodes(DS_ID, max_episodes=2, order=11, data_dir=tmp_path)
    _assert_same_episodes(sub, [eps[i] for i in perm[:2]])
    _assert_same_episodes(load_episodes(DS_ID, order=[3, 0], data_dir=tmp_path), [eps[3], eps[0]])
    with pytest.raises(ValueError, match="max_episodes"):
        load_episodes(DS_ID, max_episodes=5, data_dir=tmp_path)
    with pytest.raises(ValueError, match="repeated"):
        load_episodes(DS_ID, order=[1, 1], data_dir=tmp_path)
    with pytest.raises(DatasetError, match="expected"):
        load_episodes(DS_ID, data_dir=tmp_path, env_id="gromp_envs/PegInsertion-v1")


def _edit_meta(root: Path, fn) -> None:
    p = root / DS_ID / "data" / "metadata.json"
    meta = json.loads(p.read_text())
    fn(meta)
    p.write_text(json.dumps(meta))


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda m: m["gromp"].update(schema_version=99), "schema version mismatch"),
        (lambda m: m["gromp"].update(env_id="gromp_test/FakeAssembly-v4"), "version mismatch"),
        (lambda m: m["gromp"]["obs_shapes"].update(shear=[4, 13, 19]), "'shear'"),
        (lambda m: m.pop("gromp"), "not a GrOMP"),
        (lambda m: m.update(total_episodes=5), "truncated"),
    ],
)
def test_metadata_mismatch_raises(tmp_path, edit, match):
    _collect(tmp_path, 2, seed=0)
    _edit_meta(tmp_path, edit)
    with pytest.raises(DatasetError, match=match):
        load_episodes(DS_ID, data_dir=tmp_path)


def test_bad_array_shape_and_corrupt_file_raise(tmp_path):
    _collect(tmp_path, 2, seed=0)
    h5 = tmp_path / DS_ID / "data" / "main_data.hdf5"
    backup = h5.read_bytes()
    with h5py.File(h5, "a") as f:
        obs = f["episode_1/observations"]
        bad = obs["proprio"][()][:, :8]
        del obs["proprio"]
        obs["proprio"] = bad
    with pytest.raises(DatasetError, match="'obs/proprio' has shape"):
        load_episodes(DS_ID, data_dir=tmp_path)
    h5.write_bytes(backup[: len(backup) // 3])
    with pytest.raises(DatasetError, match="corrupt or truncated"):
        load_episodes(DS_ID, data_dir=tmp_path)
    for offset in (1000, 4000):  # zeroed blocks: damaged headers or symbol tables
        holed = bytearray(backup)
        holed[offset : offset + 3000] = bytes(3000)
        h5.write_bytes(bytes(holed))
        with pytest.raises(DatasetError, match="corrupt"):
            load_episodes(DS_ID, data_dir=tmp_path)
    h5.write_bytes(b"not an hdf5 file")
    with pytest.raises(DatasetError, match="corrupt"):
        object_pose_trajectories(DS_ID, data_dir=tmp_path)
    (tmp_path / DS_ID / "data" / "metadata.json").write_text("{ broken")
    with pytest.raises(DatasetError, match="metadata.json is corrupt"):
        open_dataset(DS_ID, data_dir=tmp_path)
    with pytest.raises(FileNotFoundError):
        load_episodes("gromp_test/none/expert-v0", data_dir=tmp_path)


def test_inhand_round_trip_resume_and_validation(tmp_path):
    out = tmp_path / "inhand.npz"
    s = collect_inhand(
        FAKE_ID, 2, 4, path=out, data_dir=tmp_path, progress=False, handler_factory=FakeHandler
    )
    assert s.sessions == 2 and s.frames == 12  # reset frame + 5 steps, twice
    images, se2, meta = load_inhand(out)
    assert images.shape == (12, 2, 104, 144, 3) and images.dtype == np.uint8
    assert se2.shape == (12, 3) and meta["task"].shape == (12,)
    assert list(np.unique(meta["session"])) == [0, 1]
    np.testing.assert_allclose(meta["T_to"], inhand_se2_to_matrix(se2), atol=1e-12)
    env = gym.make(FAKE_ID, obs_tactile_rgb=True)
    from gromp_envs.data.inhand import record_session

    first = record_session(env, FakeHandler(env), *attempt_seeds(4, 0))
    np.testing.assert_array_equal(images[:6], first["tactile_rgb"])
    np.testing.assert_array_equal(se2[:6], first["inhand_se2"])
    with pytest.raises(FileExistsError):
        collect_inhand(
            FAKE_ID, 2, 4, path=out, data_dir=tmp_path, progress=False, handler_factory=FakeHandler
        )
    # wrong shapes, schema version, corrupt file
    with pytest.raises(DatasetError, match="tactile_rgb has shape"):
        save_inhand(tmp_path / "x.npz", images[:, :1], se2, "peg", {"env_ids": [FAKE_ID]})
    z = dict(np.load(out))
    m = json.loads(str(z["meta_json"]))
    m["schema_version"] = 0
    z["meta_json"] = np.array(json.dumps(m))
    np.savez(tmp_path / "old.npz", **z)
    with pytest.raises(DatasetError, match="schema version"):
        load_inhand(tmp_path / "old.npz")
    (tmp_path / "trunc.npz").write_bytes(out.read_bytes()[:1000])
    with pytest.raises(DatasetError, match="corrupt or truncated"):
        load_inhand(tmp_path / "trunc.npz")
    with pytest.raises(FileNotFoundError, match="--kind inhand"):
        load_inhand("peg", data_dir=tmp_path)


def test_attempt_seeds_are_stable_and_validated():
    assert attempt_seeds(0, 0) == attempt_seeds(0, 0)
    assert attempt_seeds(0, 0) != attempt_seeds(0, 1) != attempt_seeds(1, 0)
    with pytest.raises(ValueError):
        attempt_seeds(-1, 0)


def test_cli_collects_real_demos_and_inhand(tmp_path, capsys):
    args = ["--task", "peg", "--episodes", "1", "--data-dir", str(tmp_path), "--no-progress"]
    assert collect_main([*args, "--tactile", "direct"]) == 0
    assert "1 demos from 1 attempts" in capsys.readouterr().out
    assert len(load_episodes("gromp/peg-insertion/expert-v0", data_dir=tmp_path)) == 1
    ident = open_dataset("gromp/peg-insertion/expert-v0", data_dir=tmp_path).identity
    assert (ident.task, ident.tactile, ident.style, ident.seed) == ("peg", "direct", "clean", 0)
    assert ident.env_kwargs == {"tactile": "direct"} and ident.expert.endswith("-v1")
    env = gym.make("gromp_envs/PegInsertion-v1", tactile="direct")
    assert ident.physics_digest == env.unwrapped.physics_digest
    assert collect_main(args) == 2  # refuses to overwrite
    assert collect_main([*args, "--kind", "inhand"]) == 0
    images, se2, meta = load_inhand("peg", data_dir=tmp_path)
    assert images.shape[0] == se2.shape[0] == meta["task"].shape[0] > 0
    assert set(meta["task"]) == {"peg"} and meta["env_ids"] == ["gromp_envs/PegInsertion-v1"]


def test_cli_collects_at_a_realism_rung_under_its_own_id(tmp_path, capsys):
    from gromp_envs.core.realism import RUNGS

    rung = next(r for r in RUNGS if r != "ideal")
    args = ["--task", "peg", "--episodes", "1", "--data-dir", str(tmp_path), "--no-progress"]
    assert collect_main([*args, "--tactile", "direct", "--realism", rung]) == 0
    ds = f"gromp/peg-insertion/expert-{rung}-v0"
    ident = open_dataset(ds, data_dir=tmp_path).identity
    assert ident.realism == rung and ident.env_kwargs == {"tactile": "direct", "realism": rung}
    assert not (tmp_path / "gromp" / "peg-insertion" / "expert-v0").exists()
    ideal = gym.make("gromp_envs/PegInsertion-v1", tactile="direct").unwrapped.physics_digest
    assert ident.physics_digest != ideal  # the rung's settings are in the digest
    with pytest.raises(SystemExit):
        collect_main([*args, "--realism", "sky"])
    assert "invalid choice: 'sky'" in capsys.readouterr().err
    # the library's default ids carry the rung too (the command adds nothing of its own)
    s = collect_demos(
        "peg",
        1,
        1,
        data_dir=tmp_path / "api",
        progress=False,
        env_kwargs={"tactile": "direct", "realism": rung},
    )
    assert s.dataset_id == ds


def test_real_env_collection_is_deterministic_with_tactile_images(tmp_path):
    for name in ("a", "b"):
        collect_demos("usb", 1, seed=3, data_dir=tmp_path / name, tactile_rgb=True, progress=False)
    ds = "gromp/usb-insertion/expert-rgb-v0"
    a = load_episodes(ds, data_dir=tmp_path / "a", include_tactile_rgb=True)
    _assert_same_episodes(a, load_episodes(ds, data_dir=tmp_path / "b", include_tactile_rgb=True))
    assert a[0]["tactile_rgb"].shape[1:] == (2, 104, 144, 3)
    assert a[0]["tactile_rgb"].std() > 0  # real gel images, not a constant stand-in


# ----------------------------------------------------------------------- dataset identity


def test_identity_recorded_and_checked_on_read(tmp_path):
    from gromp_envs.data import DatasetIdentity, DatasetMismatchError, judge_version

    _collect(tmp_path, 2, seed=4)
    h = open_dataset(DS_ID, data_dir=tmp_path)
    ident = h.identity
    assert (ident.task, ident.env_id, ident.seed, ident.n_episodes) == (FAKE_ID, FAKE_ID, 4, 2)
    assert ident.style == "clean" and ident.tactile_rgb is False
    assert ident.judge_version == judge_version() >= 2
    assert ident.expert == "fake-expert-v3" and ident.env_kwargs == {"jam_prob": 0.0}
    assert ident.physics_digest is None  # the fake env has none; real envs: see test_sweep
    # a matching expectation (fields left None are "any") passes
    open_dataset(DS_ID, data_dir=tmp_path, expect=DatasetIdentity(seed=4, n_episodes=2))
    for want, field in (
        (DatasetIdentity(seed=5), "seed: expected 5, found 4"),
        (DatasetIdentity(n_episodes=3), "n_episodes: expected 3, found 2"),
        (DatasetIdentity(task="peg"), "task: expected 'peg'"),
        (DatasetIdentity(tactile_rgb=True), "tactile_rgb: expected True, found False"),
        (DatasetIdentity(style="kinesthetic"), "style: expected 'kinesthetic', found 'clean'"),
        (DatasetIdentity(physics_digest="0" * 16), "physics_digest: expected '0000"),
    ):
        with pytest.raises(DatasetMismatchError, match=field) as err:
            load_episodes(DS_ID, data_dir=tmp_path, expect=want)
        # the message names both identities in full
        assert "Expected [" in str(err.value) and "found [task=" in str(err.value)
    # a dataset from before identities were recorded is refused, not trusted
    _edit_meta(tmp_path, lambda m: m["gromp"].pop("expert_style"))
    with pytest.raises(DatasetMismatchError, match="style: expected 'clean', found None"):
        object_pose_trajectories(DS_ID, data_dir=tmp_path, expect=DatasetIdentity(style="clean"))


def test_episode_digests_identify_the_data(tmp_path):
    from gromp_envs.data.reader import read_raw_episodes

    _collect(tmp_path / "a", 2, seed=6)
    _collect(tmp_path / "b", 3, seed=6)
    a = open_dataset(DS_ID, data_dir=tmp_path / "a")
    b = open_dataset(DS_ID, data_dir=tmp_path / "b")
    assert len(a.episode_digests) == 2 and len(set(b.episode_digests)) == 3
    # same seed: the smaller pool is the prefix of the larger, bit for bit
    assert a.pool_digest() == b.pool_digest(2) != b.pool_digest()
    read_raw_episodes(b, range(3), verify=True)  # stored arrays hash to the recorded digests
    h5 = tmp_path / "b" / DS_ID / "data" / "main_data.hdf5"
    with h5py.File(h5, "a") as f:
        f["episode_1/actions"][0, 0] += 1e-3
    with pytest.raises(DatasetError, match="episode_1: .action. differs from the digest"):
        read_raw_episodes(b, range(3), verify=True)


def test_collection_lock_serialises_processes_and_dies_with_its_holder(tmp_path):
    import subprocess
    import sys
    import time

    from gromp_envs.data.writer import collection_lock

    script = (
        "import sys, time\n"
        "from pathlib import Path\n"
        "from gromp_envs.data.writer import collection_lock\n"
        "print('ready', flush=True)\n"
        "with collection_lock(Path(sys.argv[1]), 'gromp/x/y-v0'):\n"
        "    print(time.time(), flush=True)\n"
        "    if sys.argv[2] == 'die':\n"
        "        import os, signal; os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    with collection_lock(tmp_path, "gromp/x/y-v0"):
        with collection_lock(tmp_path, "gromp/x/y-v0"):  # re-entrant in the holder
            pass
        child = subprocess.Popen(
            [sys.executable, "-c", script, str(tmp_path), "ok"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        assert child.stdout.readline().strip() == "ready"
        time.sleep(1.0)  # the child is blocked on the lock meanwhile
        released = time.time()
    out, err = child.communicate(timeout=60)
    assert float(out.split()[0]) >= released  # the child got the lock only after release
    assert "waiting for another collection of gromp/x/y-v0" in err
    # a holder killed while holding it leaves no stale lock
    subprocess.run([sys.executable, "-c", script, str(tmp_path), "die"], env=env, timeout=60)
    start = time.time()
    with collection_lock(tmp_path, "gromp/x/y-v0"):
        assert time.time() - start < 1.0


def test_unknown_expert_style_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown expert style"):
        _collect(tmp_path, 1, style="sloppy")


def test_policy_identity_carries_the_datasets_collection_facts(rgb_dataset):
    pytest.importorskip("torch")
    from gromp_policies.diffusion.train import identity_from_dataset

    root, _ = rgb_dataset
    g = open_dataset(root / DS_ID).gromp
    ident = identity_from_dataset(root / DS_ID)
    assert ident.env_id == FAKE_ID
    assert ident.extra["base_seed"] == 5
    assert ident.extra["expert_style"] == g["expert_style"]
    assert ident.extra.get("physics_digest") == g.get("physics_digest")

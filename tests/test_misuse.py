"""Misuse that must neither lose results nor pass garbage on.

Every test here failed on the code before the fix it covers: an interrupted save destroyed the
file it replaced, a hand-edited state loaded, an overflowing rotation became all zeros, a bad
argument gave a traceback. ``python -m benchmarks.misuse`` runs the same cases and prints them
as a table.
"""

from __future__ import annotations

import json
import os

import gymnasium as gym
import numpy as np
import pytest

import gromp_envs  # noqa: F401
from gromp_envs.atomic_files import (
    atomic_dir,
    atomic_open,
    atomic_savez,
    atomic_write_json,
    refuse_finished_output,
)
from gromp_envs.checked import finite_float64
from gromp_envs.cli_errors import UsageError, run_cli
from gromp_envs.geometry import pose9_to_matrix_single
from gromp_policies.bandit import ManifoldBandit
from gromp_policies.lie import pose9_to_matrix, se3_exp, so3_exp

Q0 = [0.0, 0.8, 0.6, 0.5, 0.3, 0.2, 0.0]


# ------------------------------------------------- atomic files, checked numbers, CLI errors


def test_safeio_still_exports_every_piece_from_its_new_home():
    from gromp_envs import atomic_files, checked, cli_errors, safeio

    for mod in (atomic_files, checked, cli_errors):
        for name in mod.__all__:
            assert getattr(safeio, name) is getattr(mod, name), name
    assert set(safeio.__all__) == {
        n for m in (atomic_files, checked, cli_errors) for n in m.__all__
    }


def test_atomic_open_keeps_the_old_file_when_the_write_fails(tmp_path):
    path = tmp_path / "result.json"
    path.write_text('{"old": 1}')
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_open(path, "w") as f:
            f.write('{"new": ')
            raise RuntimeError("boom")
    assert path.read_text() == '{"old": 1}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json"]  # no temp file left
    with atomic_open(path, "w") as f:
        f.write('{"new": 2}')
    assert json.loads(path.read_text()) == {"new": 2}
    assert oct(path.stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def test_atomic_dir_replaces_a_folder_whole_or_not_at_all(tmp_path):
    out = tmp_path / "policy"
    with atomic_dir(out) as d:
        (d / "a.txt").write_text("1")
    assert sorted(p.name for p in out.iterdir()) == ["a.txt"]
    with pytest.raises(RuntimeError):
        with atomic_dir(out) as d:
            (d / "b.txt").write_text("2")
            raise RuntimeError("killed half-way")
    assert sorted(p.name for p in out.iterdir()) == ["a.txt"]
    with atomic_dir(out) as d:
        (d / "b.txt").write_text("2")
    assert sorted(p.name for p in out.iterdir()) == ["b.txt"]  # no stale file of the old one
    assert sorted(p.name for p in tmp_path.iterdir()) == ["policy"]
    assert oct(out.stat().st_mode & 0o777) == oct(0o777 & ~_umask())


def test_atomic_dir_with_a_format_replaces_only_an_earlier_checkpoint(tmp_path):
    from gromp_envs.atomic_files import check_replaceable_dir

    files = ("config.json", "w.bin")
    results = tmp_path / "results"  # a folder of someone's work, not a checkpoint
    results.mkdir()
    (results / "table.csv").write_text("keep me")
    a_file = tmp_path / "notes.txt"
    a_file.write_text("keep me too")
    for target, match in ((results, "table.csv"), (a_file, "is a file")):
        with pytest.raises(FileExistsError, match=match):
            with atomic_dir(target, "fmt", files, "demo checkpoint") as d:
                (d / "w.bin").write_bytes(b"new")
    assert (results / "table.csv").read_text() == "keep me"
    assert a_file.read_text() == "keep me too"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt", "results"]  # no temp
    # an earlier checkpoint of this format, an empty folder, a config-less checkpoint: replaced
    ckpt = tmp_path / "ckpt"
    ckpt.mkdir()
    check_replaceable_dir(ckpt, "fmt", files)
    (ckpt / "config.json").write_text(json.dumps({"format": "fmt"}))
    (ckpt / "extra.log").write_text("old")
    with atomic_dir(ckpt, "fmt", files) as d:
        (d / "w.bin").write_bytes(b"new")
    assert sorted(p.name for p in ckpt.iterdir()) == ["w.bin"]
    check_replaceable_dir(ckpt, "fmt", files)  # only checkpoint names: a lost config is fine
    (ckpt / "config.json").write_text("[1, 2")  # a damaged config: still a checkpoint
    check_replaceable_dir(ckpt, "fmt", files)
    (ckpt / "config.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(FileExistsError, match="format 'fmt'"):
        check_replaceable_dir(ckpt, "fmt", files)  # another tool's config of the same name
    (ckpt / "x").write_text("")
    with pytest.raises(FileExistsError, match="format 'fmt'"):
        check_replaceable_dir(ckpt, "fmt", files)


def test_atomic_write_json_refuses_nan_on_request_before_writing(tmp_path):
    path = tmp_path / "cell.json"
    atomic_write_json(path, {"a": 1})
    with pytest.raises(ValueError):
        atomic_write_json(path, {"a": float("nan")}, allow_nan=False)
    assert json.loads(path.read_text()) == {"a": 1}


@pytest.mark.parametrize("uncompressed", [False, True, ("images", "absent")])
def test_atomic_savez_round_trips_with_the_chosen_members_stored(tmp_path, uncompressed):
    import zipfile

    rng = np.random.default_rng(0)
    arrays = {
        "images": rng.integers(0, 255, (6, 8, 8, 3), dtype=np.uint8),
        "pose": np.zeros((6, 3)),
        "meta_json": np.array('{"a": 1}'),
    }
    path = tmp_path / "frames.npz"
    atomic_savez(path, arrays, uncompressed=uncompressed)
    with np.load(path, allow_pickle=False) as z:
        assert sorted(z.files) == sorted(arrays)
        for k, v in arrays.items():
            np.testing.assert_array_equal(z[k], v)
            assert z[k].dtype == v.dtype
    with zipfile.ZipFile(path) as zf:
        stored = {i.filename for i in zf.infolist() if i.compress_type == zipfile.ZIP_STORED}
    want = {"False": set(), "True": set(arrays)}.get(str(uncompressed), {"images"})
    assert stored == {f"{k}.npy" for k in want}
    # same arrays, same bytes (fixed member time stamps)
    again = tmp_path / "again.npz"
    atomic_savez(again, arrays, uncompressed=uncompressed)
    assert again.read_bytes() == path.read_bytes()


def test_atomic_savez_refuses_object_arrays_and_keeps_the_old_file(tmp_path):
    path = tmp_path / "frames.npz"
    atomic_savez(path, {"a": np.arange(3)})
    with pytest.raises(ValueError, match="pickle"):
        atomic_savez(path, {"a": np.array([{"x": 1}], dtype=object)})
    with np.load(path) as z:
        np.testing.assert_array_equal(z["a"], np.arange(3))


def test_refuse_finished_output(tmp_path):
    out = tmp_path / "run"
    assert refuse_finished_output(out, ["policy/model.pt"], overwrite=False) is False
    (out / "policy").mkdir(parents=True)
    (out / "policy" / "model.pt").write_bytes(b"x")
    with pytest.raises(UsageError, match=r"already holds a finished result \(policy/model.pt\)"):
        refuse_finished_output(out, ["policy/model.pt"], overwrite=False)
    assert refuse_finished_output(out, ["policy/model.pt"], overwrite=True) is True
    (tmp_path / "file").write_text("")
    with pytest.raises(UsageError, match="not a folder"):
        refuse_finished_output(tmp_path / "file", ["x"], overwrite=True)


@pytest.mark.parametrize(
    "value",
    [[1.0, np.inf], [np.nan], [10**400], np.array([1e4000], dtype=np.longdouble), ["1e400"]],
)
def test_finite_float64_refuses_what_overflows(value):
    with pytest.raises(ValueError, match="action"):
        finite_float64(value, "action")


def test_finite_float64_refuses_non_numbers():
    for bad in ([True, False], ["a"], [1j], None):
        with pytest.raises(ValueError, match="x"):
            finite_float64(bad, "x")
    np.testing.assert_array_equal(finite_float64([1, 2.5], "x"), [1.0, 2.5])


def test_run_cli_one_line_errors_and_status(capsys):
    def bad(argv):
        raise ValueError("--dataset-id 'x': must end in -v<N>\n(see the docs)")

    assert run_cli(bad, [], prog="gromp-x") == 2
    err = capsys.readouterr().err
    assert err == "gromp-x: error: --dataset-id 'x': must end in -v<N> (see the docs)\n"

    def missing(argv):
        open("/nonexistent/misuse/file.json")

    assert run_cli(missing, [], prog="p") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "/nonexistent/misuse/file.json" in err

    def bug(argv):
        raise KeyError("a bug keeps its traceback")

    with pytest.raises(KeyError):
        run_cli(bug, [], prog="p")
    assert run_cli(lambda argv: 3, []) == 3
    assert run_cli(lambda argv: {"summary": 1}, []) == 0


def test_run_cli_traceback_on_request(monkeypatch):
    monkeypatch.setenv("GROMP_TRACEBACK", "1")
    with pytest.raises(UsageError):
        run_cli(lambda argv: (_ for _ in ()).throw(UsageError("x")), [])


# ---------------------------------------------------------------------- bandit


def _bandit_mid_run() -> ManifoldBandit:
    b = ManifoldBandit(Q0, epsilon=0.3, trials_per_update=2, seed=3)
    rng = np.random.default_rng(0)
    for _ in range(7):
        b.select()
        b.record(bool(rng.random() < 0.5))
    b.select()
    return b


def test_bandit_save_interrupted_keeps_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "bandit.json"
    b = _bandit_mid_run()
    b.save(path)
    before = path.read_bytes()

    original = ManifoldBandit.state_dict

    def broken_state(self):
        state = original(self)
        state["rng"] = object()  # the serialisation fails part-way through
        return state

    monkeypatch.setattr(ManifoldBandit, "state_dict", broken_state)
    with pytest.raises(TypeError):
        b.save(path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert ManifoldBandit.load(path).values.tolist() == b.values.tolist()
    assert [p.name for p in tmp_path.iterdir()] == ["bandit.json"]


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        ({"arm": True}, "arm must be an integer"),
        ({"arm": 7}, "arm must be an integer"),
        ({"successes": 0.5}, "successes must be an integer"),
        ({"failures": True}, "failures must be an integer"),
        ({"successes": 5}, "outcomes recorded"),
        ({"pending": "yes"}, "pending must be true or false"),
        ({"step_size": "0.025"}, "step_size must be a number"),
        ({"trials_per_update": True}, "trials_per_update must be an integer"),
        ({"q": [0.9] * 7}, "q differs from the result of the updates"),
        ({"updates": [[True, 1.0]]}, r"updates\[0\] arm"),
        ({"unexpected": 1}, "unknown entries"),
    ],
)
def test_bandit_loader_refuses_edited_states(tmp_path, edit, match):
    b = _bandit_mid_run()
    state = json.loads(json.dumps(b.state_dict()))
    path = tmp_path / "b.json"
    path.write_text(json.dumps({**state, **edit}))
    with pytest.raises(ValueError, match=match) as err:
        ManifoldBandit.load(path)
    assert str(path) in str(err.value)


def test_bandit_loader_refuses_fractional_rewards_and_nan(tmp_path):
    b = _bandit_mid_run()
    state = json.loads(json.dumps(b.state_dict()))
    state["updates"][0][1] = 0.3  # K = 2: a success rate is 0, 0.5 or 1
    with pytest.raises(ValueError, match=r"updates\[0\] reward"):
        ManifoldBandit.from_state_dict(state)
    path = tmp_path / "nan.json"
    b.save(path)
    path.write_text(path.read_text().replace('"epsilon": 0.3', '"epsilon": NaN'))
    with pytest.raises(ValueError, match="NaN"):
        ManifoldBandit.load(path)


def test_bandit_strict_loader_still_round_trips_exactly(tmp_path):
    b = _bandit_mid_run()
    b.save(tmp_path / "b.json")
    c = ManifoldBandit.load(tmp_path / "b.json")
    b.record(True)
    c.record(True)
    picks_b = [b.select() for _ in range(1)]
    picks_c = [c.select() for _ in range(1)]
    assert picks_b == picks_c
    np.testing.assert_array_equal(b.history, c.history)


# ---------------------------------------------------------------------- overflow


@pytest.mark.parametrize("scale", [1.5e154, 1e200, 1e300, 1.7e308])
def test_pose9_columns_of_huge_norm_give_their_rotation(scale):
    rng = np.random.default_rng(1)
    pose = rng.normal(size=9)
    pose[3:] /= np.abs(pose[3:]).max()
    big = pose.copy()
    big[3:] *= scale
    ref = pose9_to_matrix(pose)
    np.testing.assert_allclose(pose9_to_matrix(big), ref, atol=1e-15)
    np.testing.assert_allclose(pose9_to_matrix_single(big), ref, atol=1e-15)
    np.testing.assert_allclose(pose9_to_matrix(big[None].repeat(3, 0)), ref[None].repeat(3, 0))


def test_pose9_degenerate_columns_are_still_refused():
    for bad in (
        [0, 0, 0, 1e-12, 0, 0, 0, 1, 0],  # zero r1
        [0, 0, 0, 1, 0, 0, 1, 1e-10, 0],  # parallel
        [0, 0, 0, 1e154, 0, 0, 1e154, 1e140, 0],  # parallel, large
    ):
        for f in (pose9_to_matrix, pose9_to_matrix_single):
            with pytest.raises(ValueError, match="norm|parallel"):
                f(np.array(bad, dtype=np.float64))


def test_rotation_vectors_that_overflow_are_refused():
    with pytest.raises(ValueError, match="overflows"):
        so3_exp([1e154, 1e154, 1e154])
    with pytest.raises(ValueError, match="overflows"):
        se3_exp([1e200, 0, 0, 0, 0, 0])
    assert np.isfinite(se3_exp([0.1, 0, 0, 1e300, 0, 0])).all()


@pytest.fixture(scope="module")
def peg_env():
    env = gym.make("gromp_envs/PegInsertion-v1")
    yield env
    env.close()


def test_env_step_with_huge_rotation_columns_commands_their_rotation(peg_env):
    obs, _ = peg_env.reset(seed=0)
    env = peg_env.unwrapped
    a = np.asarray(obs["proprio"], dtype=np.float64)
    big = a.copy()
    big[3:] *= 1e160  # squares overflow float64
    peg_env.step(big)
    R = np.asarray(env.target_pose)[:3, :3]
    np.testing.assert_allclose(R, pose9_to_matrix(a)[:3, :3], atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


@pytest.mark.parametrize(
    ("convert", "match"),
    [
        (lambda a: [*a[:3], 10**400, *a[4:]], "overflows float64"),  # a Python int
        (lambda a: np.asarray(a, np.longdouble) * np.longdouble(1e4000), "NaN or inf"),
        (lambda a: np.asarray(a) + 1e-3j, "real numbers, got dtype complex"),
        (lambda a: np.ones(9, bool), "real numbers, got dtype bool"),
        (lambda a: [str(v) for v in a], "real numbers, got dtype <U"),
        (lambda a: np.array([str(v) for v in a], dtype=object), "real numbers, got str"),
    ],
)
def test_env_step_refuses_actions_that_are_not_finite_real_float64(peg_env, convert, match):
    obs, _ = peg_env.reset(seed=1)
    env = peg_env.unwrapped
    target, t = env.target_pose.copy(), env.data.time
    a = [float(v) for v in obs["proprio"]]
    with pytest.raises(ValueError, match=match):
        peg_env.step(convert(a))
    assert np.array_equal(env.target_pose, target) and env.data.time == t


# ---------------------------------------------------------------------- dataset plausibility


def _episode(T: int = 6) -> dict[str, np.ndarray]:
    """A plausible episode in the stored layout (T actions, T + 1 observations)."""
    from gromp_policies.lie import inhand_se2_to_matrix, matrix_to_pose9

    s = np.linspace(0.0, 1.0, T + 1)[:, None]
    T_st = se3_exp(s * np.array([0.0, 0.1, 0.0, 0.01, 0.0, -0.02])) @ np.array(
        [[1, 0, 0, 0.0], [0, -1, 0, 0.0], [0, 0, -1, 0.1], [0, 0, 0, 1]]
    )
    se2 = np.tile([0.001, 0.02, 0.01], (T + 1, 1))
    T_to = inhand_se2_to_matrix(se2)
    proprio = matrix_to_pose9(T_st).astype(np.float32)
    return {
        "action": proprio[1:].copy(),
        "reward": np.zeros(T),
        "terminated": np.zeros(T, bool),
        "truncated": np.zeros(T, bool),
        "obs/proprio": proprio,
        "obs/shear": np.zeros((T + 1, 4, 13, 18), np.float32),
        "info/T_st": T_st,
        "info/T_so": T_st @ T_to,
        "info/T_to": T_to,
        "info/inhand_se2": se2,
        "info/is_success": np.zeros(T + 1, bool),
    }


WS = (np.array([-0.12, -0.12, 0.0]), np.array([0.12, 0.12, 0.25]))


def test_plausible_episode_passes_and_workspace_is_read_from_the_env_class():
    from gromp_envs.data.plausibility import check_plausible, workspace_of

    check_plausible(_episode(), source="ep", workspace=WS)
    low, high = workspace_of("gromp_envs/USBInsertion-v1")
    np.testing.assert_allclose(low, [-0.05, -0.08, 0.02])
    np.testing.assert_allclose(high, [0.15, 0.08, 0.2])
    assert workspace_of("NoSuchEnv-v0") is None


def _flip(a: np.ndarray, step: int, byte: int, mask: int) -> np.ndarray:
    a = a.copy()
    a[step].reshape(-1).view(np.uint8)[byte] ^= mask
    return a


@pytest.mark.parametrize(
    ("key", "edit", "match"),
    [
        # a flipped exponent bit: proprio x of about 2.5e35 m
        ("obs/proprio", lambda a: _flip(a, 3, 3, 0x7A), r"'obs/proprio' step 3: position"),
        # a flipped mantissa bit: still plausible alone, but no longer the stored T_st
        ("obs/proprio", lambda a: _flip(a, 2, 10, 0x01), r"'obs/proprio' step 2: differs"),
        ("action", lambda a: _flip(a, 1, 3, 0x40), r"'action' step 1: position"),
        ("action", lambda a: a * np.float32(2.0), r"'action' step 0:"),
        ("obs/shear", lambda a: _flip(a, 4, 3, 0x7F), r"'obs/shear' step 4"),
        ("info/T_st", lambda a: a + np.eye(4) * 1e-3, r"'info/T_st' step 0: not a rigid"),
        ("info/T_so", lambda a: a @ np.diag([1, 1, -1, 1.0]), r"'info/T_so' step 0: rotation"),
        ("info/T_to", lambda a: a + np.pad(np.full((3, 1), 0.2), ((0, 1), (3, 0))), "in-hand"),
        ("info/inhand_se2", lambda a: a * 1e3, r"'info/inhand_se2' step 0: in-hand offset"),
        ("info/T_so", lambda a: np.where(np.isclose(a, 1.0), np.nan, a), "non-finite"),
    ],
)
def test_implausible_values_are_refused_naming_episode_field_and_step(key, edit, match):
    from gromp_envs.data.plausibility import check_plausible
    from gromp_envs.data.schema import DatasetError

    ep = _episode()
    ep[key] = edit(ep[key])
    with pytest.raises(DatasetError, match=match) as err:
        check_plausible(ep, source="gromp/peg-insertion/expert-v0 episode_7", workspace=WS)
    assert "episode_7" in str(err.value) and "\n" not in str(err.value)


# ---------------------------------------------------------------------- datasets on disk

PEG_ID = "gromp/peg-insertion/expert-v0"


@pytest.fixture(scope="module")
def peg_dataset(tmp_path_factory):
    """Two real peg demonstrations (collected once per module)."""
    from gromp_envs.data import collect_demos

    root = tmp_path_factory.mktemp("data")
    collect_demos("peg", 2, seed=5, data_dir=root, progress=False)
    return root


@pytest.fixture
def peg_copy(peg_dataset, tmp_path):
    import shutil

    shutil.copytree(peg_dataset, tmp_path / "data")
    return tmp_path / "data"


def _h5(root):
    return root / PEG_ID / "data" / "main_data.hdf5"


def _flip_stored(root, key: str, step: int, byte: int, mask: int) -> None:
    import h5py

    with h5py.File(_h5(root), "a") as f:
        a = f[key][()]
        a[step].reshape(-1).view(np.uint8)[byte] ^= mask
        f[key][...] = a


def test_flipped_bytes_in_a_dataset_are_refused_naming_episode_and_array(peg_copy):
    from gromp_envs.data import DatasetError, load_episodes, pose_trajectories

    _flip_stored(peg_copy, "episode_1/observations/proprio", 4, 3, 0x7A)  # x ~ 1e35 m
    with pytest.raises(DatasetError, match=r"episode_1: 'obs/proprio' differs from the digest"):
        load_episodes(PEG_ID, data_dir=peg_copy)
    # without the digests (--no-verify), the plausibility check still refuses it
    with pytest.raises(DatasetError, match=r"episode_1: 'obs/proprio' step 4: position") as e:
        load_episodes(PEG_ID, data_dir=peg_copy, verify=False)
    assert "outside the workspace" in str(e.value)
    # the manifold's reader verifies the arrays it reads
    _flip_stored(peg_copy, "episode_0/infos/T_so", 2, 0, 0x01)  # last mantissa bit
    with pytest.raises(DatasetError, match=r"episode_0: 'info/T_so' differs from the digest"):
        pose_trajectories(PEG_ID, data_dir=peg_copy)


def test_a_plausible_but_altered_action_is_caught_by_its_digest(peg_copy):
    import h5py

    from gromp_envs.data import DatasetError, load_episodes

    with h5py.File(_h5(peg_copy), "a") as f:
        f["episode_0/actions"][5, 2] += 0.002  # 2 mm higher: physically plausible
    with pytest.raises(DatasetError, match=r"episode_0: 'action' differs from the digest"):
        load_episodes(PEG_ID, data_dir=peg_copy)
    eps = load_episodes(PEG_ID, data_dir=peg_copy, verify=False)  # the documented opt-out
    assert len(eps) == 2


def test_dataset_metadata_digest_lists_must_match_the_episodes(peg_copy):
    from gromp_envs.data import DatasetError, open_dataset

    meta = peg_copy / PEG_ID / "data" / "metadata.json"
    m = json.loads(meta.read_text())
    m["gromp"]["array_digests"] = m["gromp"]["array_digests"][:1]
    meta.write_text(json.dumps(m))
    with pytest.raises(DatasetError, match="array_digests.*one entry per episode"):
        open_dataset(PEG_ID, data_dir=peg_copy)


@pytest.mark.parametrize(
    ("dataset_id", "match"),
    [
        ("noversion", "has no '-v<N>' version suffix"),
        ("/tmp/gromp-misuse-abs/x-v0", "is a path"),
        ("../outside-v0", "'..' component"),
        ("gromp/bad id-v0", "must look like"),
    ],
)
def test_collect_refuses_a_bad_dataset_id_before_any_work(
    tmp_path, capsys, monkeypatch, dataset_id, match
):
    import gymnasium

    from gromp_envs.data.collect import main as collect_main

    def no_env(*a, **k):
        raise AssertionError("an env was built before the arguments were checked")

    monkeypatch.setattr(gymnasium, "make", no_env)
    rc = collect_main(
        [
            "--task",
            "peg",
            "--episodes",
            "2",
            "--data-dir",
            str(tmp_path),
            "--dataset-id",
            dataset_id,
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "--dataset-id" in err and match in err
    assert list(tmp_path.iterdir()) == []
    assert not os.path.exists("/tmp/gromp-misuse-abs")


def test_collect_library_call_checks_the_id_too(tmp_path):
    from gromp_envs.data import collect_demos

    with pytest.raises(ValueError, match="version suffix"):
        collect_demos("peg", 1, dataset_id="noversion", data_dir=tmp_path, progress=False)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- sweep


def _sweep_out(tmp_path):
    from benchmarks.config import profile
    from benchmarks.sweep import check_or_write_config

    cfg = profile("tiny", tasks=("peg",))
    check_or_write_config(tmp_path, cfg)
    return cfg


SWEEP_ARGS = ["--profile", "tiny", "--tasks", "peg", "--no-progress", "--no-report"]


def test_sweep_refuses_a_changed_configuration_in_one_line(tmp_path, capsys):
    from benchmarks.sweep import main as sweep_main

    _sweep_out(tmp_path)
    before = (tmp_path / "config.json").read_bytes()
    assert sweep_main([*SWEEP_ARGS, "--out", str(tmp_path), "--seed", "7"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "another configuration" in err and "seed" in err
    assert (tmp_path / "config.json").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.json"]


def test_sweep_names_a_corrupt_cell_file(tmp_path, capsys):
    from benchmarks.report import load_cells
    from benchmarks.sweep import main as sweep_main
    from benchmarks.sweep import plan_cells, write_results_csv

    cfg = _sweep_out(tmp_path)
    cell = tmp_path / "cells" / f"{plan_cells(cfg)[0].key}.json"
    cell.parent.mkdir()
    cell.write_text('{"rows": [1, 2')
    assert sweep_main([*SWEEP_ARGS, "--out", str(tmp_path), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(cell) in err and "corrupt sweep cell" in err
    for reader in (load_cells, write_results_csv):
        with pytest.raises(ValueError, match=f"{cell}: corrupt sweep cell"):
            reader(tmp_path)
    assert cell.read_text() == '{"rows": [1, 2'


def test_npz_loaders_name_a_bare_npy_array_file(tmp_path):
    from gromp_envs.data.inhand import load_inhand
    from gromp_policies.manifold import TaskManifold

    path = tmp_path / "arr.npy"
    np.save(path, np.zeros(3))
    with pytest.raises(ValueError, match="not a readable task-manifold .npz file"):
        TaskManifold.load(path)
    with pytest.raises(ValueError, match="not an npz archive"):
        load_inhand(path)


def test_removing_a_published_collections_store_is_not_cut_by_ctrl_c(tmp_path):
    import signal

    from gromp_envs.data.writer import _interrupt_held_off

    before = signal.getsignal(signal.SIGINT)
    with _interrupt_held_off():
        os.kill(os.getpid(), signal.SIGINT)  # ignored: no KeyboardInterrupt here
        (tmp_path / "done").write_text("1")
    assert (tmp_path / "done").exists()
    assert signal.getsignal(signal.SIGINT) is before


def test_a_read_only_datasets_root_is_read_without_a_lock(tmp_path, monkeypatch):
    import errno

    from gromp_envs.data import writer

    real_open = os.open

    def read_only(path, *a, **k):
        if ".gromp-locks" in str(path):
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return real_open(path, *a, **k)

    monkeypatch.setattr(writer.os, "open", read_only)
    with writer.collection_lock(tmp_path, "gromp/x/expert-v0", announce=False) as p:
        assert p.name.endswith(".lock")  # no lock taken, the block runs


def test_run_cli_reports_a_read_only_file_system_or_full_disk_in_one_line(capsys):
    import errno

    def full(argv):
        raise OSError(errno.ENOSPC, "No space left on device", "/data/x")

    assert run_cli(full, [], prog="tool") == 2
    assert (
        capsys.readouterr().err.strip()
        == "tool: error: [Errno 28] No space left on device: '/data/x'"
    )

    def bug(argv):
        raise OSError(errno.EIO, "Input/output error")

    with pytest.raises(OSError):
        run_cli(bug, [], prog="tool")

"""Misuse cases on stored state and raw inputs: bandit files, overflowing poses, datasets.

Saved bandit files interrupted or edited by hand, pose commands and rotation vectors far out
of floating-point range, demonstration datasets with altered bytes or values, and bad
``--dataset-id`` arguments of the collect command. The cases register themselves, in this
order, when the module is imported.

Part of :mod:`benchmarks.misuse` (which re-exports every name).
"""

from __future__ import annotations

import contextlib
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from .misuse_checks import (
    NotHandled,
    case,
    expect_cli_refusal,
    expect_refusal,
    snapshot,
    state_changes,
)

# ---------------------------------------------------------------------- bandit


def _bandit(seed: int = 3):
    from gromp_policies.bandit import ManifoldBandit

    b = ManifoldBandit([0.0, 0.8, 0.6, 0.5, 0.3, 0.2, 0.0], trials_per_update=2, seed=seed)
    rng = np.random.default_rng(0)
    for _ in range(7):
        b.select()
        b.record(bool(rng.random() < 0.5))
    b.select()
    return b


@case("bandit-save-interrupted", "bandit save interrupted (serialisation fails) over an old file")
def _bandit_save_interrupted(tmp: Path) -> str:
    from gromp_policies.bandit import ManifoldBandit

    path = tmp / "bandit.json"
    b = _bandit()
    b.save(path)
    before = snapshot([path])
    original = ManifoldBandit.state_dict
    try:
        ManifoldBandit.state_dict = lambda self: {**original(self), "zz": object()}  # type: ignore[method-assign]
        with contextlib.suppress(TypeError):
            b.save(path)
    finally:
        ManifoldBandit.state_dict = original  # type: ignore[method-assign]
    if state_changes(before, snapshot([path])):
        raise NotHandled("the old bandit file was destroyed")
    ManifoldBandit.load(path)
    left = sorted(p.name for p in tmp.iterdir())
    if left != ["bandit.json"]:
        raise NotHandled(f"left behind {left}")
    return "old file intact and loadable, no temporary file left"


def _edited_bandit(tmp: Path, edit: dict[str, Any]) -> Path:
    state = json.loads(json.dumps(_bandit().state_dict()))
    state.update(edit)
    path = tmp / "bandit.json"
    path.write_text(json.dumps(state))
    return path


@case("bandit-arm-true", "bandit file edited: `arm: true`")
def _bandit_arm_true(tmp: Path) -> str:
    from gromp_policies.bandit import ManifoldBandit

    path = _edited_bandit(tmp, {"arm": True})
    return expect_refusal(lambda: ManifoldBandit.load(path), names=[str(path), "arm"])


@case("bandit-fractional-count", "bandit file edited: `successes: 0.5`")
def _bandit_fractional(tmp: Path) -> str:
    from gromp_policies.bandit import ManifoldBandit

    path = _edited_bandit(tmp, {"successes": 0.5})
    return expect_refusal(lambda: ManifoldBandit.load(path), names=[str(path), "successes"])


@case("bandit-edited-values", "bandit file edited: values `q` replaced")
def _bandit_values(tmp: Path) -> str:
    from gromp_policies.bandit import ManifoldBandit

    path = _edited_bandit(tmp, {"q": [0.9] * 7})
    return expect_refusal(lambda: ManifoldBandit.load(path), names=[str(path), "q"])


# ---------------------------------------------------------------------- overflow


def angle_deg(R1: np.ndarray, R2: np.ndarray) -> float:
    """Angle between two rotations (deg), accurate near zero (from ``so3_log``)."""
    from gromp_policies.lie import so3_log

    return float(np.degrees(np.linalg.norm(so3_log(R1.T @ R2))))


@case("pose9-overflow-lie", "`pose9_to_matrix` with rotation columns of norm 1e160")
def _pose9_overflow_lie(tmp: Path) -> str:
    from gromp_policies.lie import pose9_to_matrix

    pose = np.array([0.01, 0.0, 0.1, 0.6, 0.8, 0.0, -0.8, 0.6, 0.0])
    big = pose.copy()
    big[3:] *= 1e160
    T, ref = pose9_to_matrix(big), pose9_to_matrix(pose)
    err = float(np.abs(T - ref).max())
    if not err < 1e-12:
        raise NotHandled(f"rotation off by {err:.3g} (det {np.linalg.det(T[:3, :3]):.3g})")
    return f"same rotation as the unit columns (max error {err:.1e})"


@case("env-step-overflow", "env step with pose9 rotation columns of norm 1e160")
def _env_overflow(tmp: Path) -> str:
    import gymnasium as gym

    import gromp_envs  # noqa: F401

    env = gym.make("gromp_envs/PegInsertion-v1")
    try:
        rotations = []
        for scale in (1.0, 1e160):
            obs, _ = env.reset(seed=0)
            a = np.asarray(obs["proprio"], dtype=np.float64)
            a[3:] *= scale
            env.step(a)
            rotations.append(np.asarray(env.unwrapped.target_pose)[:3, :3].copy())
    finally:
        env.close()
    ref, R = rotations
    deg = angle_deg(R, ref)
    det = float(np.linalg.det(R))
    if not (abs(det - 1.0) < 1e-9 and deg < 1e-9):
        raise NotHandled(f"commanded rotation det {det:.3g}, {deg:.3g} deg from the intended one")
    return f"same commanded rotation as with unit columns ({deg:.1e} deg)"


@case("so3-exp-overflow", "`so3_exp` of a rotation vector of norm 1.7e154")
def _so3_overflow(tmp: Path) -> str:
    from gromp_policies.lie import so3_exp

    return expect_refusal(lambda: so3_exp([1e154, 1e154, 1e154]), names=["rotation vector"])


# ---------------------------------------------------------------------- datasets

PEG_ID = "gromp/peg-insertion/expert-v0"
_SHARED: dict[str, Any] = {}


def _shared_dir() -> Path:
    """A scratch folder that lives as long as the process (shared inputs of several cases)."""
    if "dir" not in _SHARED:
        _SHARED["tmp"] = tempfile.TemporaryDirectory(prefix="misuse-shared-")
        _SHARED["dir"] = Path(_SHARED["tmp"].name)
    return _SHARED["dir"]


def _peg_dataset() -> Path:
    """Datasets root holding two real peg demonstrations (collected once)."""
    if "peg" not in _SHARED:
        from gromp_envs.data import collect_demos

        root = _shared_dir() / "data"
        collect_demos("peg", 2, seed=5, data_dir=root, progress=False)
        _SHARED["peg"] = root
    return _SHARED["peg"]


def _peg_copy(tmp: Path) -> Path:
    import shutil

    shutil.copytree(_peg_dataset(), tmp / "data")
    return tmp / "data"


def _flip_stored(root: Path, key: str, step: int, byte: int, mask: int) -> None:
    import h5py

    with h5py.File(root / PEG_ID / "data" / "main_data.hdf5", "a") as f:
        a = f[key][()]
        a[step].reshape(-1).view(np.uint8)[byte] ^= mask
        f[key][...] = a


@case("dataset-flipped-bytes", "dataset: the exponent byte of a stored `proprio` value flipped")
def _dataset_flipped(tmp: Path) -> str:
    from gromp_envs.data import load_episodes

    root = _peg_copy(tmp)
    _flip_stored(root, "episode_1/observations/proprio", 4, 3, 0x7A)
    return expect_refusal(
        lambda: load_episodes(PEG_ID, data_dir=root), names=["episode_1", "obs/proprio"]
    )


@case(
    "dataset-flipped-bytes-no-verify",
    "dataset: the same flipped byte, read with `verify=False` (`--no-verify`)",
)
def _dataset_flipped_no_verify(tmp: Path) -> str:
    from gromp_envs.data import load_episodes

    root = _peg_copy(tmp)
    _flip_stored(root, "episode_1/observations/proprio", 4, 3, 0x7A)
    return expect_refusal(
        lambda: load_episodes(PEG_ID, data_dir=root, verify=False),
        names=["episode_1", "obs/proprio", "step 4", "workspace"],
    )


@case("dataset-altered-action", "dataset: a stored action moved 2 mm (plausible value)")
def _dataset_altered_action(tmp: Path) -> str:
    import h5py

    from gromp_envs.data import load_episodes

    root = _peg_copy(tmp)
    with h5py.File(root / PEG_ID / "data" / "main_data.hdf5", "a") as f:
        f["episode_0/actions"][5, 2] += 0.002
    return expect_refusal(
        lambda: load_episodes(PEG_ID, data_dir=root), names=["episode_0", "'action'"]
    )


@case("dataset-pose-bit", "dataset: last mantissa bit of a stored `T_so` (read by the manifold)")
def _dataset_pose_bit(tmp: Path) -> str:
    from gromp_envs.data import pose_trajectories

    root = _peg_copy(tmp)
    _flip_stored(root, "episode_0/infos/T_so", 2, 0, 0x01)
    return expect_refusal(
        lambda: pose_trajectories(PEG_ID, data_dir=root), names=["episode_0", "info/T_so"]
    )


def _collect_cli(tmp: Path, dataset_id: str) -> str:
    from gromp_envs.data.collect import main as collect_main

    root = tmp / "root"
    root.mkdir()
    t0 = time.perf_counter()
    argv = ["--task", "peg", "--episodes", "2", "--data-dir", str(root)]
    out = expect_cli_refusal(
        lambda a: collect_main(a),
        [*argv, "--dataset-id", dataset_id],
        prog="collect",
        names=["--dataset-id"],
        unchanged=[tmp],
    )
    dt = time.perf_counter() - t0
    if any(root.iterdir()) or dt > 2.0:
        raise NotHandled(f"work started before the refusal ({dt:.1f} s, {list(root.iterdir())})")
    return f"{out} (after {dt * 1e3:.0f} ms, nothing written)"


@case("collect-id-noversion", "`python -m gromp_envs.data.collect --dataset-id noversion`")
def _collect_noversion(tmp: Path) -> str:
    return _collect_cli(tmp, "noversion")


@case("collect-id-absolute", "`python -m gromp_envs.data.collect --dataset-id /abs/path-v0`")
def _collect_absolute(tmp: Path) -> str:
    target = tmp / "outside" / "x-v0"
    out = _collect_cli(tmp, str(target))
    if target.exists():
        raise NotHandled(f"wrote outside the data root: {target}")
    return out

"""Misuse table: nothing lost, nothing silently wrong.

    python -m benchmarks.misuse [--only NAME ...] [--list] [--json PATH]

Every case does one misuse in a scratch folder (rerunning a trainer over finished work,
interrupting a save, flipping bytes in a dataset, editing a saved model, sending an overflowing
or out-of-workspace command, passing a bad argument) and checks what happened: the misuse must
be refused with a clear one-line message that names the file or argument, and every file that
existed before must be bit-identical after; or, where the input is legitimate but extreme, the
result must be the right one. The table printed is ``| case | outcome |`` (Markdown); the exit
status is 1 if any case was not handled.

Each case is also a test in ``tests/test_misuse.py`` (with finer assertions); this script is
the quotable summary. It runs in a minute or two on one core (tiny datasets and models).

Size: a table of ~40 small misuse cases, each a short function.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .provenance import reports_provenance

#: Longest message quoted in the table (the full message is in ``--json``).
QUOTE_CHARS = 150


class NotHandled(Exception):
    """The misuse went through: data lost, garbage accepted or an unclear error."""


@dataclass(frozen=True)
class Case:
    """One misuse: ``run(scratch_dir)`` returns the outcome text or raises :class:`NotHandled`."""

    name: str
    misuse: str
    run: Callable[[Path], str]


@dataclass
class Result:
    name: str
    misuse: str
    handled: bool
    outcome: str
    seconds: float


CASES: list[Case] = []


def case(name: str, misuse: str) -> Callable[[Callable[[Path], str]], Callable[[Path], str]]:
    """Register a case (decorator)."""

    def deco(fn: Callable[[Path], str]) -> Callable[[Path], str]:
        CASES.append(Case(name, misuse, fn))
        return fn

    return deco


# ---------------------------------------------------------------------- checking helpers


def snapshot(paths: Iterable[Path]) -> dict[str, str]:
    """SHA-256 of every file under ``paths`` (files or folders), by path."""
    out: dict[str, str] = {}
    for p in paths:
        p = Path(p)
        files = [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file())
        for f in files:
            out[str(f)] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def _changes(before: dict[str, str], after: dict[str, str]) -> list[str]:
    changed = [k for k in before if after.get(k) != before[k]]
    added = [k for k in after if k not in before]
    return [f"{k} changed" if k in after else f"{k} removed" for k in changed] + [
        f"{k} added" for k in added
    ]


def _quote(msg: str) -> str:
    msg = " ".join(msg.split())
    return msg if len(msg) <= QUOTE_CHARS else msg[: QUOTE_CHARS - 3] + "..."


def _check_message(msg: str, names: Sequence[str]) -> None:
    if "\n" in msg.strip():
        raise NotHandled(f"multi-line message: {_quote(msg)}")
    missing = [n for n in names if n not in msg]
    if missing:
        raise NotHandled(f"message does not name {missing}: {_quote(msg)}")


def expect_refusal(
    fn: Callable[[], Any],
    *,
    names: Sequence[str] = (),
    unchanged: Iterable[Path] = (),
    errors: tuple[type[BaseException], ...] = (ValueError, OSError),
) -> str:
    """Call ``fn``; it must raise one of ``errors`` with a one-line message naming ``names``,
    and leave the files under ``unchanged`` as they were. Returns ``"refused: <message>"``."""
    unchanged = list(unchanged)
    before = snapshot(unchanged)
    try:
        fn()
    except errors as err:
        msg = str(err)
    else:
        raise NotHandled("accepted without an error")
    changes = _changes(before, snapshot(unchanged))
    if changes:
        raise NotHandled(f"refused ({_quote(msg)}) but {', '.join(changes)}")
    _check_message(msg, names)
    return f"refused: {_quote(msg)}"


def expect_cli_refusal(
    main: Callable[[list[str] | None], Any],
    argv: list[str],
    *,
    prog: str,
    names: Sequence[str] = (),
    unchanged: Iterable[Path] = (),
) -> str:
    """Run a command in-process as its console entry point would (:func:`run_cli`): it must
    exit with status 2 and one line on stderr naming ``names``, nothing under ``unchanged``
    touched, no traceback. Returns ``"exit 2: <line>"``."""
    from gromp_envs.cli_errors import run_cli

    unchanged = list(unchanged)
    before = snapshot(unchanged)
    err, out = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            status = run_cli(main, argv, prog=prog)
    except SystemExit as e:  # argparse: usage line + error line
        status = e.code
    except BaseException as e:  # a traceback: not handled
        raise NotHandled(f"traceback: {type(e).__name__}: {_quote(str(e))}") from None
    text = err.getvalue().strip()
    lines = [ln for ln in text.splitlines() if not ln.startswith("usage:") and ln.strip()]
    if status != 2:
        raise NotHandled(f"exit status {status!r}: {_quote(text)}")
    changes = _changes(before, snapshot(unchanged))
    if changes:
        raise NotHandled(f"exit 2 ({_quote(text)}) but {', '.join(changes)}")
    if len(lines) != 1:
        raise NotHandled(f"{len(lines)} error lines: {_quote(text)}")
    _check_message(lines[0], names)
    return f"exit 2: {_quote(lines[0])}"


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
    if _changes(before, snapshot([path])):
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


def _angle_deg(R1: np.ndarray, R2: np.ndarray) -> float:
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
    deg = _angle_deg(R, ref)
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


# ---------------------------------------------------------------------- trainers


def _finished_policy(tmp: Path) -> Path:
    """A folder holding a trained DP policy (tiny, untrained weights suffice)."""
    from gromp_policies.diffusion.config import DiffusionConfig
    from gromp_policies.diffusion.train import POLICY_DIR, train_policy
    from gromp_policies.testing import make_synthetic_episodes

    out = tmp / "run"
    config = DiffusionConfig.preset("tiny", num_steps=2)
    train_policy(make_synthetic_episodes(2, length=20, seed=0), config, out, progress=False)
    if not (out / POLICY_DIR / "config.json").is_file():
        raise NotHandled("the tiny training wrote no policy")
    return out


@case("dp-train-over-finished", "`gromp-train-dp --out DIR` where DIR holds a trained policy")
def _dp_over_finished(tmp: Path) -> str:
    from gromp_policies.diffusion.train import main as train_main

    out = _finished_policy(tmp)
    argv = ["--dataset", str(tmp / "missing.npz"), "--out", str(out), "--profile", "tiny"]
    return expect_cli_refusal(
        train_main, argv, prog="gromp-train-dp", names=["--overwrite", str(out)], unchanged=[out]
    )


@case(
    "dp-save-interrupted", "DP policy save interrupted (weights fail to serialise) over an old one"
)
def _dp_save_interrupted(tmp: Path) -> str:
    import gromp_policies.diffusion.policy as policy_mod
    from gromp_policies.diffusion.policy import DiffusionPolicy
    from gromp_policies.diffusion.train import POLICY_DIR

    folder = _finished_policy(tmp) / POLICY_DIR
    policy = DiffusionPolicy.load(folder)
    before = snapshot([folder])
    original = policy_mod.save_file

    def failing(*a: Any, **k: Any) -> None:
        raise OSError("disk full (simulated)")

    policy_mod.save_file = failing
    try:
        with contextlib.suppress(OSError):
            policy.save(folder)
    finally:
        policy_mod.save_file = original
    if _changes(before, snapshot([folder])):
        raise NotHandled("the old policy was changed")
    DiffusionPolicy.load(folder)
    left = sorted(p.name for p in folder.parent.iterdir() if p.name.startswith("."))
    if left:
        raise NotHandled(f"left behind {left}")
    return "old policy intact and loadable, no temporary folder left"


# ---------------------------------------------------------------------- manifold and wrapper


def _line_manifold(**kw: Any):
    from gromp_policies.lie import se3_exp
    from gromp_policies.manifold import TaskManifold

    s = np.linspace(0.0, 1.0, 30)[:, None]
    eps = [
        se3_exp(np.c_[0.02 * s, 0 * s, 0 * s, 0 * s, 0.01 * i + 0 * s, 0.1 - 0.05 * s])
        for i in range(3)
    ]
    return TaskManifold.fit(eps, tolerance=None, **kw)


@case("manifold-far-mean", "manifold file edited: mean 10 km from the origin")
def _manifold_far(tmp: Path) -> str:
    from gromp_policies.manifold import TaskManifold

    path = tmp / "m.npz"
    _line_manifold().save(path)
    data = dict(np.load(path))
    data["mean"] = data["mean"].copy()
    data["mean"][:3, 3] = [1e4, 0.0, 0.0]
    with open(path, "wb") as f:
        np.savez(f, **data)
    return expect_refusal(lambda: TaskManifold.load(path), names=["m.npz", "origin"])


@case("manifold-metadata", "manifold saved with its fit metadata, loaded back")
def _manifold_metadata(tmp: Path) -> str:
    from gromp_policies.manifold import TaskManifold

    path = tmp / "m.npz"
    meta = {"task": "peg", "env_id": "gromp_envs/PegInsertion-v1", "dataset_id": "d/e-v0"}
    _line_manifold(metadata=meta).save(path)
    got = TaskManifold.load(path).metadata
    if any(got.get(k) != v for k, v in meta.items()) or "n_poses" not in got:
        raise NotHandled(f"metadata lost: {got}")
    return (
        f"kept: task, env_id, dataset_id, n_episodes {got['n_episodes']}, n_poses {got['n_poses']}"
    )


@case("manifold-one-pose", "`TaskManifold.fit` on a single one-pose trajectory")
def _manifold_one_pose(tmp: Path) -> str:
    from gromp_policies.manifold import TaskManifold

    return expect_refusal(lambda: TaskManifold.fit(np.eye(4)[None]), names=["6 poses", "got 1"])


@case("wrapper-foreign-manifold", "a peg manifold (metadata task peg) wrapping USBInsertion")
def _wrapper_foreign(tmp: Path) -> str:
    import gymnasium as gym

    import gromp_envs  # noqa: F401
    from gromp_policies.wrapper import GrOMPWrapper

    meta = {"task": "peg", "env_id": "gromp_envs/PegInsertion-v1"}
    m = _line_manifold(metadata=meta)
    env = gym.make("gromp_envs/USBInsertion-v1", tactile="direct")
    try:
        return expect_refusal(lambda: GrOMPWrapper(env, m, dim=1), names=["'peg'", "'usb'"])
    finally:
        env.close()


@case("wrapper-out-of-workspace", "GrOMPWrapper given a command 0.5 m outside the workspace")
def _wrapper_outside(tmp: Path) -> str:
    import gymnasium as gym

    import gromp_envs  # noqa: F401
    from gromp_policies.lie import matrix_to_pose9, object_pose, pose9_to_matrix, se3_exp, tool_pose
    from gromp_policies.manifold import TaskManifold
    from gromp_policies.wrapper import GrOMPWrapper

    env = gym.make("gromp_envs/PegInsertion-v1", tactile="direct")
    _, info = env.reset(seed=0)
    # demonstrations that tilt about y while they move along x: the manifold couples the two
    s = np.linspace(-1.0, 1.0, 21)
    demo = np.stack([info["T_so"] @ se3_exp([0, 0.1 * t, 0, 0.01 * t, 0, 0]) for t in s])
    m = TaskManifold.fit([demo], "paper", tolerance=None)
    wrapped = GrOMPWrapper(env, m, dim=1)
    _, info = wrapped.reset(seed=0)
    T_to = info["T_to"]
    a = matrix_to_pose9(info["T_st"])
    a[:3] += [0.5, 0.0, 0.0]
    _, _, _, _, info = wrapped.step(a)
    sent = pose9_to_matrix(info["gromp"]["projected_action"])
    low, high = wrapped.action_space.low[:3], wrapped.action_space.high[:3]
    clipped = pose9_to_matrix(a)
    clipped[:3, 3] = np.clip(clipped[:3, 3], low, high)
    want = tool_pose(m.project(object_pose(clipped, T_to), 1), T_to)
    raw_first = tool_pose(m.project(object_pose(pose9_to_matrix(a), T_to), 1), T_to)
    env.close()
    off = _angle_deg(sent[:3, :3], want[:3, :3])
    if off > 0.01:
        raise NotHandled(f"sent pose is not the projection of the clipped command ({off:.2f} deg)")
    avoided = _angle_deg(raw_first[:3, :3], want[:3, :3])
    return (
        "clipped to the workspace, then projected (the env executes the projection of what it "
        f"can reach; projecting first would have turned the hand {avoided:.0f} deg more)"
    )


# ---------------------------------------------------------------------- sweep

_SWEEP_ARGS = ["--profile", "tiny", "--tasks", "peg", "--no-progress", "--no-report"]


def _sweep_out(out: Path):
    from .config import profile
    from .sweep import check_or_write_config

    cfg = profile("tiny", tasks=("peg",))
    check_or_write_config(out, cfg)
    return cfg


@case(
    "sweep-changed-config", "`python -m benchmarks.sweep` rerun into `--out` with another `--seed`"
)
def _sweep_changed(tmp: Path) -> str:
    from .sweep import main as sweep_main

    _sweep_out(tmp)
    return expect_cli_refusal(
        sweep_main,
        [*_SWEEP_ARGS, "--out", str(tmp), "--seed", "7"],
        prog="sweep",
        names=["another configuration", "seed"],
        unchanged=[tmp],
    )


@case("sweep-corrupt-cell", "`python -m benchmarks.sweep` resumed over a corrupt cell JSON")
def _sweep_corrupt_cell(tmp: Path) -> str:
    from .sweep import main as sweep_main
    from .sweep import plan_cells

    cfg = _sweep_out(tmp)
    cell = tmp / "cells" / f"{plan_cells(cfg)[0].key}.json"
    cell.parent.mkdir()
    cell.write_text('{"rows": [1, 2')
    return expect_cli_refusal(
        sweep_main,
        [*_SWEEP_ARGS, "--out", str(tmp), "--workers", "1"],
        prog="sweep",
        names=[str(cell)],
        unchanged=[cell, tmp / "config.json"],
    )


# ---------------------------------------------------------------------- driver


def run_cases(names: Sequence[str] | None = None) -> list[Result]:
    """Run the cases (all, or those named) each in a fresh scratch folder."""
    selected = [c for c in CASES if names is None or c.name in names]
    if names is not None:
        unknown = sorted(set(names) - {c.name for c in CASES})
        if unknown:
            raise ValueError(f"unknown case(s) {unknown}; --list shows them")
    results = []
    for c in selected:
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory(prefix=f"misuse-{c.name}-") as d:
            try:
                outcome, ok = c.run(Path(d)), True
            except NotHandled as e:
                outcome, ok = f"NOT HANDLED: {e}", False
            outcome = outcome.replace(os.path.realpath(d), "<tmp>").replace(d, "<tmp>")
        results.append(Result(c.name, c.misuse, ok, outcome, time.perf_counter() - t0))
    return results


def format_table(results: Sequence[Result]) -> str:
    """The Markdown ``| case | outcome |`` table."""
    rows = ["| case | outcome |", "|---|---|"]
    for r in results:
        cell = r.outcome.replace("|", "\\|")
        rows.append(f"| {r.misuse.replace('|', chr(92) + '|')} | {cell} |")
    n_ok = sum(r.handled for r in results)
    rows.append("")
    rows.append(f"{n_ok}/{len(results)} cases handled")
    return "\n".join(rows)


@reports_provenance
def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.misuse", description=__doc__.split("\n")[0]
    )
    p.add_argument("--only", nargs="+", metavar="NAME", help="run only these cases")
    p.add_argument("--list", action="store_true", help="list the cases and exit")
    p.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    args = p.parse_args(argv)
    if args.list:
        for c in CASES:
            print(f"{c.name:32s} {c.misuse}")
        return 0
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    results = run_cases(args.only)
    print(format_table(results))
    if args.json:
        from gromp_envs.atomic_files import atomic_write_json

        atomic_write_json(Path(args.json), [asdict(r) for r in results])
    return 0 if all(r.handled for r in results) else 1


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.misuse"))

"""The DP quality benchmark's inputs: the expert demonstration pool and the in-hand estimator.

Both live under the benchmark's ``--out`` folder: the pool is collected (with gel images, one
dataset per tactile mode and realism rung) the first time it is short, and the tactile in-hand
pose estimator is trained on a collected in-hand dataset the first time it is missing; later
runs reuse them unless told to collect or train anew.

Part of :mod:`benchmarks.dp_quality` (which re-exports every name).
"""

from __future__ import annotations

import time
from pathlib import Path


def rung_suffix(realism: str) -> str:
    """The name suffix of a realism rung's data (none at ``"ideal"``, as before the ladder)."""
    return "" if realism == "ideal" else f"-{realism}"


def dataset_id(task: str, tactile: str, realism: str = "ideal") -> str:
    """Id of the benchmark's demonstration pool (with gel images, one per tactile mode and
    realism rung)."""
    from gromp_envs.data import get_task

    return f"gromp/{get_task(task).slug}/expert-{tactile}{rung_suffix(realism)}-rgb-v0"


def load_pool(
    task: str,
    size: int,
    seed: int,
    tactile: str,
    data_dir: Path,
    recollect: bool = False,
    realism: str = "ideal",
) -> list[dict]:
    """``size`` expert demonstrations with gel images (collected on first use, or anew with
    ``recollect``)."""
    from gromp_envs import data

    ds = dataset_id(task, tactile, realism)
    expect = data.DatasetIdentity(realism=realism)
    try:
        episodes = data.load_episodes(
            ds, data_dir=data_dir, include_tactile_rgb=True, expect=expect
        )
    except FileNotFoundError:
        episodes = None
    if episodes is None or len(episodes) < size or recollect:
        summary = data.collect_demos(
            task,
            size,
            seed,
            data_dir=data_dir,
            dataset_id=ds,
            tactile_rgb=True,
            resume=episodes is None,
            overwrite=episodes is not None,
            env_kwargs={"tactile": tactile, "realism": realism},
            progress=False,
        )
        print(summary.format())
        episodes = data.load_episodes(
            ds, data_dir=data_dir, include_tactile_rgb=True, expect=expect
        )
    return episodes[:size]


def load_or_train_estimator(
    task: str,
    ihp_dir: Path,
    sessions: int,
    seed: int,
    data_dir: Path,
    retrain: bool = False,
    epochs: int | None = None,
    realism: str = "ideal",
):
    """The tactile in-hand pose estimator in ``ihp_dir``; trained there first if missing (or
    on a freshly collected in-hand dataset with ``retrain``)."""
    from gromp_policies.inhand import InHandPoseEstimator

    if (ihp_dir / "config.json").is_file() and not retrain:
        return InHandPoseEstimator.load(ihp_dir)
    from gromp_envs.data import collect_inhand
    from gromp_policies.inhand import IHPConfig, load_inhand_dataset, train_ihp

    path = data_dir / f"inhand-{task}-{sessions}{rung_suffix(realism)}.npz"
    if not path.exists() or retrain:
        summary = collect_inhand(
            task,
            sessions,
            seed,
            path=path,
            overwrite=True,
            progress=False,
            env_kwargs={"realism": realism},
        )
        print(summary.format())
    t0 = time.perf_counter()
    cfg = IHPConfig(seed=seed) if epochs is None else IHPConfig(seed=seed, epochs=epochs)
    result = train_ihp(load_inhand_dataset(path), cfg, ihp_dir, progress=False)
    m = result.metrics
    print(
        f"in-hand estimator trained in {time.perf_counter() - t0:.0f} s on {path.name}: held-out "
        f"MAE y {m.get('mae_y_mm', float('nan')):.2f} mm, z {m.get('mae_z_mm', float('nan')):.2f}"
        f" mm, theta {m.get('mae_theta_deg', float('nan')):.2f} deg -> {ihp_dir}"
    )
    return result.estimator

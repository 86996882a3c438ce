"""The sweep's output folder: the configuration and data records a resume is checked against,
one JSON file per finished cell and ``results.csv`` assembled from them.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from gromp_envs.atomic_files import atomic_write_bytes, atomic_write_json, read_json

from .config import (
    SweepConfig,
    resolve_arm,
)
from .study_kernel import check_identity
from .sweep_jobs import (
    CELL_HINT,
    RESULT_COLUMNS,
    RESULT_FILE_MODE,
    RESULTS_FORMAT_VERSION,
    Cell,
    SweepError,
)

# ------------------------------------------------------------------------------ results


def write_result_json(path: Path, obj: Any) -> None:
    atomic_write_json(path, obj, mode=RESULT_FILE_MODE)


def _run_record(config: SweepConfig) -> dict[str, Any]:
    from gromp_envs.data import judge_version

    record = {
        "format_version": RESULTS_FORMAT_VERSION,
        "judge_version": judge_version(),
        "config": config.to_dict(),
    }
    return json.loads(json.dumps(record))  # JSON turns tuples into lists: compare serialised


def check_or_write_config(out_dir: Path, config: SweepConfig) -> None:
    """Write ``out_dir/config.json`` or, when it exists, refuse a different configuration (the
    kernel's one identity check, :func:`benchmarks.study_kernel.check_identity`, with every
    entry compared)."""
    record = _run_record(config)
    _check(out_dir, record, file="config.json", exact=True, what="another configuration")


def check_data_record(out_dir: Path, task: str, name: str, record: dict) -> None:
    """Record the data a task's results rest on in ``out_dir/data.json``; refuse a resume on
    other data (their paths aside: a data folder may move)."""
    _check(
        out_dir,
        {task: {name: record}},
        file="data.json",
        merge=(task,),
        ignore=("path", "dataset"),
        merge_what="the {key} of task {name!r} differ from those its results were computed on",
    )


def _check(out_dir: Path, ident: dict, **kw: Any) -> None:
    try:
        check_identity(out_dir, ident, hint="use another --out or remove it", **kw)
    except ValueError as err:
        raise SweepError(str(err)) from None


def _scoring_dim(trials_by_arm: dict[str, dict], arm: str, trial: int, best_dim: int) -> int:
    """Dimension at which an arm's residual is reported: a GrOMP arm's own; for the others
    the ``gromp`` arm's on the same seed when it ran, else the manifold's best prior."""
    own = trials_by_arm[arm]["trials"][trial]["dim"]
    if own >= 0:
        return own
    gromp = trials_by_arm.get("gromp")
    if gromp is not None:
        return gromp["trials"][trial]["dim"]
    return best_dim


def assemble_cell(cell: Cell, config: SweepConfig, arms: dict[str, dict]) -> dict[str, Any]:
    """The cell's file: every arm's trial rows (with provenance) and per-arm state."""
    from gromp_envs.data import judge_version

    rows = []
    judge = judge_version()
    for arm in config.arms:
        spec = resolve_arm(arm, config)
        result = arms[arm]
        for t in result["trials"]:
            d = _scoring_dim(arms, arm, t["trial"], result["best_dim"])
            rows.append(
                {
                    "task": cell.task,
                    "replication": cell.replication,
                    "count": cell.count,
                    "trial": t["trial"],
                    "seed": t["seed"],
                    "arm": arm,
                    "success": t["success"],
                    "steps": t["steps"],
                    "dim": t["dim"],
                    "inhand": spec.source
                    if spec.gromp or not spec.needs_policy
                    else config.dp_inhand,
                    "upper_bound": int(spec.upper_bound),
                    "residual_mean": float(t["residual_mean"][d]),
                    "residual_final": float(t["residual_final"][d]),
                    "manifold": spec.variant if spec.gromp else "",
                    "projection": result.get("projection", "") if spec.gromp else "",
                    "bandit_rule": ("paper" if spec.paper else config.bandit_rule)
                    if spec.gromp
                    else "",
                    "frame": spec.frame if spec.gromp else "",
                    "profile": config.name,
                    "tactile": config.tactile,
                    "judge_version": judge,
                    "demo_style": config.demo_style,
                    "dp_profile": config.dp_profile if spec.needs_policy else "",
                    "dp_inhand": config.dp_inhand if spec.needs_policy else "",
                    "dp_frame": config.dp_frame if spec.needs_policy else "",
                    "realism": config.realism,
                }
            )
    return {
        "cell": cell.__dict__,
        "rows": rows,
        "arms": {
            arm: {k: v for k, v in result.items() if k != "trials"} for arm, result in arms.items()
        },
        "seconds": float(sum(r["seconds"] for r in arms.values())),
    }


def read_cell(path: Path, config: SweepConfig | None = None) -> dict[str, Any]:
    """A finished cell's file, checked: its entries, every row's columns, success flags and
    arm, and with ``config`` one row per trial of every configured arm.

    Raises:
        SweepError: naming the file and what is wrong with it (a corrupt file too).
    """
    try:
        cell = read_json(path, "sweep cell", CELL_HINT)
    except ValueError as err:
        raise SweepError(str(err)) from None
    problem = _cell_problem(cell, config)
    if problem:
        raise SweepError(f"{path}: invalid sweep cell ({problem}); {CELL_HINT}")
    return cell


def _cell_problem(cell: Any, config: SweepConfig | None) -> str | None:
    if not isinstance(cell, dict):
        return "not a JSON object"
    missing = [k for k in ("cell", "rows", "arms") if k not in cell]
    if missing:
        return f"misses {missing}"
    rows, arms = cell["rows"], cell["arms"]
    if not isinstance(rows, list) or not isinstance(arms, dict) or not rows:
        return "'rows' must be a non-empty list and 'arms' an object"
    for k, row in enumerate(rows):
        if not isinstance(row, dict) or not set(RESULT_COLUMNS) <= set(row):
            return f"row {k} misses columns"
        if row["success"] not in (True, False) or row["arm"] not in arms:
            return f"row {k}: success {row['success']!r} or arm {row['arm']!r} is not valid"
    if config is not None:
        expected = {arm: config.trials_per_count for arm in config.arms}
        counts = {arm: sum(r["arm"] == arm for r in rows) for arm in {r["arm"] for r in rows}}
        if counts != expected or not set(config.arms) <= set(arms):
            return f"trials per arm {counts}, expected {expected}"
    return None


def write_results_csv(out_dir: Path, config: SweepConfig | None = None) -> Path:
    """Merge every finished cell's rows into ``results.csv`` (rewritten atomically)."""
    rows: list[dict] = []
    for cell_file in sorted((out_dir / "cells").glob("*.json")):
        rows.extend(read_cell(cell_file, config)["rows"])
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=RESULT_COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    path = out_dir / "results.csv"
    atomic_write_bytes(path, text.getvalue().encode(), mode=RESULT_FILE_MODE)
    return path

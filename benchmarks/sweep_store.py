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
    """Write ``out_dir/config.json`` or, when it exists, refuse a different configuration."""
    path = out_dir / "config.json"
    record = _run_record(config)
    if path.exists():
        try:
            old = read_json(path, "sweep configuration", "remove it or use another --out")
        except ValueError as err:
            raise SweepError(str(err)) from None
        if old != record:
            diff = _dict_diff(old, record)
            raise SweepError(
                f"{out_dir} holds results of another configuration ({diff}); use another --out "
                "or remove it"
            )
    else:
        write_result_json(path, record)


def _dict_diff(old: dict, new: dict, prefix: str = "") -> str:
    parts = []
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k), new.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            sub = _dict_diff(a, b, f"{prefix}{k}.")
            if sub:
                parts.append(sub)
        elif a != b:
            parts.append(f"{prefix}{k}: {a!r} there, {b!r} now")
    return "; ".join(parts)


def check_data_record(out_dir: Path, task: str, name: str, record: dict) -> None:
    """Record the data a task's results rest on; refuse a resume on other data."""
    path = out_dir / "data.json"
    data = read_json(path, "data record", "remove it or use another --out") if path.exists() else {}
    comparable = {k: v for k, v in record.items() if k not in ("path", "dataset")}
    old = data.get(task, {}).get(name)
    if old is not None:
        old_cmp = {k: v for k, v in old.items() if k not in ("path", "dataset")}
        if old_cmp != json.loads(json.dumps(comparable)):
            raise SweepError(
                f"the {name} of task {task!r} differ from those this sweep's results were "
                f"computed on ({_dict_diff(old_cmp, comparable)}); use another --out"
            )
        return
    data.setdefault(task, {})[name] = record
    write_result_json(path, data)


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


def write_results_csv(out_dir: Path) -> Path:
    """Merge every finished cell's rows into ``results.csv`` (rewritten atomically)."""
    rows: list[dict] = []
    for cell_file in sorted((out_dir / "cells").glob("*.json")):
        rows.extend(read_json(cell_file, "sweep cell", CELL_HINT)["rows"])
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=RESULT_COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    path = out_dir / "results.csv"
    atomic_write_bytes(path, text.getvalue().encode(), mode=RESULT_FILE_MODE)
    return path

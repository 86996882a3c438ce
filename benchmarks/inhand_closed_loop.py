"""The in-hand estimate in the closed loop: how wrong it is where GrOMP uses it, whether its
reported uncertainty says so, and how far the part really moves in the grasp, arm by arm.

Usage::

    python -m benchmarks.study inhand-closed-loop --out DIR --set task=nut --set setting=paper \\
        --set realism=lab --set dp=outputs/SWEEP/policies/nut_r0_n020 \\
        --set data_dir=outputs/SWEEP/data --set dim=2 --set trials=20 [--workers 2]

One trained Diffusion Policy (``dp``: a saved policy, e.g. a cell the sweep kept with
``--keep-policies``; ``data_dir``: the sweep's data folder, whose demonstrations and estimator
it was trained with) runs on ``trials`` seeds of the study's own (none a seed of the sweep or
the bandit protocol) in each of ``arms``, with the sweep's trial function
(:func:`benchmarks.pipeline.run_trial`) at one fixed manifold dimension ``dim`` (default: the
prior's best):

* ``dp``: the policy alone;
* ``gromp``: the package's default GrOMP on the sweep's tactile estimator;
* ``gromp-oracle``: the same GrOMP on the simulator's in-hand pose.

Every trial records the true in-hand pose ``(y, z, theta)`` of every step, so the report gives
the part's *travel in the grasp* (the largest distance of the true in-hand pose from its value
at the reset, per coordinate) in each arm and in successes and failures; the
estimate arm also records every estimate GrOMP received with the standard deviation the
estimator reported for it, so the report gives the closed-loop error (mean absolute and the
95th percentile), the reported standard deviation, the share of estimates within two reported
standard deviations (about 95 % for a calibrated estimator) and the share of steps on which the
wrapper's ``std_gate`` left a direction uncorrected. Rows are stored by the experiment kernel
(:mod:`benchmarks.study_kernel`: resumable; a folder of another policy, estimator, rung or
simulator is refused).
"""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from gromp_envs.tasks.registry import task_names

from .inhand_eval_rollouts import operating_range
from .stats import paired_comparison, proportion
from .study_kernel import ArmTrial, Study, register_study

#: Arms of the study (see the module docstring).
ARMS: tuple[str, ...] = ("dp", "gromp", "gromp-oracle")
_COORDS = ("y (mm)", "z (mm)", "theta (deg)")
_UNITS = np.array([1e3, 1e3, float(np.rad2deg(1.0))])


@dataclass(frozen=True)
class ClosedLoopConfig:
    """Preset of the study ``inhand-closed-loop`` (see the module docstring).

    Attributes:
        task: short task name.
        setting: ``"paper"`` or ``"ours"`` (:data:`benchmarks.protocol_setup.SETTINGS`).
        realism: the rung (``"ideal"``, ``"lab"``, ``"field"``).
        dp: a saved Diffusion Policy of that setting and rung (required).
        data_dir: the data folder of the sweep that trained it.
        demos: demonstrations of the policy's cell (the manifold is fitted on as many).
        dim: manifold dimension of the GrOMP arms; None: the prior's best.
        trials: seeds per arm.
        arms: a subset of :data:`ARMS`.
        seed: the sweep seed whose seed stream the trials draw from.
        profile: the sweep profile of the policy.
        ihp_wide_sessions: the estimator's wide handling sessions
            (:attr:`benchmarks.config.SweepConfig.ihp_wide_sessions`; 0: the sweep's default
            estimator).
    """

    task: str = "peg"
    setting: str = "ours"
    realism: str = "ideal"
    dp: str | None = None
    data_dir: str = "outputs/data"
    demos: int = 20
    dim: int | None = None
    trials: int = 20
    arms: tuple[str, ...] = ARMS
    seed: int = 0
    profile: str = "quick"
    ihp_wide_sessions: int = 0

    def __post_init__(self) -> None:
        from .protocol_setup import SETTINGS

        if self.task not in task_names():
            raise ValueError(f"unknown task {self.task!r}; choices: {list(task_names())}")
        if self.setting not in SETTINGS:
            raise ValueError(f"unknown setting {self.setting!r}; choices: {sorted(SETTINGS)}")
        if self.trials < 1:
            raise ValueError(f"trials must be >= 1, got {self.trials}")
        arms = tuple(self.arms)
        unknown = [a for a in arms if a not in ARMS]
        if unknown or not arms or len(set(arms)) != len(arms):
            raise ValueError(f"arms must be distinct names from {list(ARMS)}, got {list(arms)}")
        object.__setattr__(self, "arms", arms)
        if self.dim is not None and not 0 <= int(self.dim) <= 6:
            raise ValueError(f"dim must be in 0..6 or None, got {self.dim}")
        if self.dp:  # a wrong path fails at once, named as this study's setting
            from .inhand_eval import resolve_policy_dir

            resolve_policy_dir(self.dp, option="--set dp=")


class EstimateRecorder:
    """An in-hand estimator that keeps, for every new frame it reads, its estimate, the
    simulator's in-hand pose and the standard deviation it reported (``last_std``, or NaN):
    ``rows``, each ``(9,)`` ``(estimate y, z, theta, truth y, z, theta, std y, z, theta)``.

    Forwards ``reset()`` (the wrapper resets the filter at every episode) and, unless
    ``expose_std=False``, ``last_std`` (so the wrapper's ``std_gate`` acts as on the estimator
    itself; ``False`` hides it, and the wrapper then corrects every direction); a frame read
    twice in a row is recorded once.
    """

    def __init__(self, estimator: Any, expose_std: bool = True) -> None:
        self.estimator = estimator
        self.expose_std = expose_std
        self.rows: list[np.ndarray] = []
        self._last: Any = None

    @property
    def last_std(self) -> Any:
        return getattr(self.estimator, "last_std", None) if self.expose_std else None

    def reset(self) -> None:
        self._last = None
        self.estimator.reset()

    def __call__(self, obs: Any, info: Any) -> np.ndarray:
        from gromp_policies.lie import matrix_to_inhand_se2

        T_to = np.asarray(self.estimator(obs, info))
        if obs is not self._last:
            std = getattr(self.estimator, "last_std", None)
            std = np.full(3, np.nan) if std is None else np.asarray(std, float).reshape(-1)[:3]
            est = matrix_to_inhand_se2(T_to)
            truth = np.asarray(info["inhand_se2"], dtype=np.float64)
            self.rows.append(np.concatenate([est, truth, std]))
            self._last = obs
        return T_to


_SETUP: dict[str, dict[str, Any]] = {}


def _setup(config: ClosedLoopConfig) -> dict[str, Any]:
    """The sweep configuration, policy, manifold, dim and estimator (built once per process)."""
    key = json.dumps(dataclasses.asdict(config), sort_keys=True)
    if key in _SETUP:
        return _SETUP[key]
    if not config.dp:
        raise ValueError(
            "inhand-closed-loop needs a trained Diffusion Policy: --set dp=DIR (e.g. a cell "
            "kept by `python -m benchmarks.sweep ... --keep-policies`)"
        )
    import torch

    from .protocol_setup import protocol_config, protocol_setup

    torch.set_num_threads(1)
    sweep = protocol_config(
        config.task,
        config.setting,
        config.demos,
        config.trials,
        config.seed,
        config.profile,
        config.realism,
        config.ihp_wide_sessions,
    )
    setup = protocol_setup(sweep, config.task, "default", {}, config.dp, config.data_dir)
    dim = setup.prior.best_dim if config.dim is None else int(config.dim)
    _SETUP[key] = {"sweep": sweep, "setup": setup, "dim": dim}
    return _SETUP[key]


def trial_seed(config: ClosedLoopConfig, trial: int) -> int:
    """Env seed of trial ``trial`` (a stream of the study's own under the sweep seed)."""
    from .sweep_jobs import derive_seed

    return derive_seed(_setup(config)["sweep"], "inhand-closed-loop", config.task, trial)


def trial_seeds(config: ClosedLoopConfig) -> list[int]:
    """The study's env seeds, one per trial."""
    return [trial_seed(config, t) for t in range(config.trials)]


def _plan(config: ClosedLoopConfig) -> list[ArmTrial]:
    return [ArmTrial(t, arm) for t in range(config.trials) for arm in config.arms]


def _run_unit(unit: ArmTrial, config: ClosedLoopConfig) -> dict[str, Any]:
    from . import pipeline
    from .config import resolve_arm

    s = _setup(config)
    setup, sweep = s["setup"], s["sweep"]
    seed = trial_seed(config, unit.trial)
    recorder = EstimateRecorder(setup.estimator) if unit.arm == "gromp" else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = pipeline.run_trial(
            config.task,
            resolve_arm(unit.arm, sweep),
            sweep,
            seed,
            policy=setup.policy,
            manifold=setup.manifold,
            dim=None if unit.arm == "dp" else s["dim"],
            estimator=recorder if recorder is not None else setup.estimator,
        )
    row: dict[str, Any] = {
        "trial": unit.trial,
        "arm": unit.arm,
        "seed": seed,
        "success": bool(out.success),
        "steps": int(out.steps),
        "travel": _travel(np.asarray(out.inhand_se2).reshape(-1, 3)).tolist(),
    }
    if recorder is not None:
        row["estimates"] = np.asarray(recorder.rows).reshape(-1, 9).tolist()
    return row


def _se2_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a - b`` of in-hand poses ``(..., 3)`` ``(y, z, theta)``, the angle wrapped."""
    from gromp_policies.inhand.filter import wrap_angle

    d = np.asarray(a, dtype=np.float64) - b
    d[..., 2] = wrap_angle(d[..., 2])
    return d


def _estimates(rows: list[dict[str, Any]]) -> np.ndarray:
    """Every :class:`EstimateRecorder` row ``(N, 9)`` of a list of trial rows."""
    return np.array([x for r in rows for x in r.get("estimates", [])], dtype=np.float64).reshape(
        -1, 9
    )


def _estimate_errors(rows: np.ndarray) -> np.ndarray:
    """Signed errors ``(N, 3)`` of :class:`EstimateRecorder` rows ``(N, 9)``."""
    return _se2_difference(rows[:, :3], rows[:, 3:6])


def _travel(truth: np.ndarray) -> np.ndarray:
    """Largest distance of the true in-hand pose from its value at the reset, ``(3,)``
    (y mm, z mm, theta deg; angles wrapped)."""
    if len(truth) == 0:
        return np.zeros(3)
    return np.abs(_se2_difference(truth, truth[0])).max(axis=0) * _UNITS


def _identity(config: ClosedLoopConfig) -> dict[str, Any]:
    from gromp_envs.core.base import JUDGE_VERSION

    from .stage_base import physics_digest_for, realism_kwargs, weights_digest

    s = _setup(config)
    sweep, setup = s["sweep"], s["setup"]
    ident = {
        k: v
        for k, v in dataclasses.asdict(config).items()
        if k not in ("trials", "arms", "dp", "data_dir")
        and not (k == "ihp_wide_sessions" and not v)  # folders of before the field resume
    }
    return {
        **ident,
        "dim": s["dim"],
        "judge_version": JUDGE_VERSION,
        "physics": physics_digest_for(
            config.task, {"tactile": sweep.tactile, **realism_kwargs(sweep)}
        ),
        "policy": weights_digest(setup.policy),
        "manifold": setup.manifold.digest(),
        "estimator": setup.estimator_digest,
    }


def estimate_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Closed-loop error statistics of the estimate arm's rows (all, or one subset).

    Returns:
        ``estimates`` (count), and per coordinate (y mm, z mm, theta deg): ``mae``, ``p95``
        (95th percentile of the absolute error), ``std`` (mean reported standard deviation),
        ``within_2std`` (share of estimates whose error is within two reported standard
        deviations) and ``gated`` (share above the wrapper's default ``std_gate``).
    """
    from gromp_policies.wrapper_inhand import DEFAULT_STD_GATE

    e = _estimates(rows)
    err = _estimate_errors(e)
    std = e[:, 6:9]
    nan = np.full(3, np.nan)
    if not len(e):
        return {"estimates": 0, **{k: nan for k in ("mae", "p95", "std", "within_2std", "gated")}}
    with np.errstate(invalid="ignore"):
        return {
            "estimates": len(e),
            "mae": np.abs(err).mean(axis=0) * _UNITS,
            "p95": np.percentile(np.abs(err), 95, axis=0) * _UNITS,
            "std": np.nanmean(std, axis=0) * _UNITS if np.isfinite(std).any() else nan,
            "within_2std": (np.abs(err) <= 2 * std).mean(axis=0),
            "gated": (std > np.asarray(DEFAULT_STD_GATE)).mean(axis=0),
        }


def _triple(v: Any, fmt: str = "{:.2f}") -> str:
    return " / ".join("-" if not np.isfinite(x) else fmt.format(float(x)) for x in v)


def _report(config: ClosedLoopConfig, rows: list[dict[str, Any]]) -> str:
    s = _setup(config)
    by_arm = {a: [r for r in rows if r["arm"] == a] for a in config.arms}
    n = config.trials
    head = (
        f"{config.task}, setting {config.setting}, rung {config.realism}, {n} trials per arm "
        f"on the same seeds, GrOMP at dim {s['dim']}; travel in the grasp = the largest "
        "distance of the true in-hand pose from its value at the reset"
    )
    lines = [
        head,
        "",
        "| arm | success [95 % Wilson] | minus dp (paired) | median travel y / z (mm) / theta "
        "(deg) | largest travel y / z / theta |",
        "|---|---|---|---|---|",
    ]
    dp = [bool(r["success"]) for r in by_arm.get("dp", [])]
    for arm, rs in by_arm.items():
        wins = [bool(r["success"]) for r in rs]
        vs = paired_comparison(wins, dp).format() if dp and arm != "dp" else ""
        travel = np.array([r["travel"] for r in rs]).reshape(-1, 3)
        lines.append(
            f"| {arm} | {proportion(sum(wins), len(wins)).format()} | {vs} | "
            f"{_triple(np.median(travel, axis=0))} | {_triple(travel.max(axis=0))} |"
        )
    if "gromp" in by_arm:
        lines += [
            "",
            f"The estimate GrOMP received ({_COORDS[0]} / {_COORDS[1]} / {_COORDS[2]}), over "
            "its trials, its successes and its failures:",
            "",
            "| trials | median travel | estimates | mean abs error | 95th pct abs error | "
            "mean reported std | within 2 reported std | gated by std_gate |",
            "|---|---|---|---|---|---|---|---|",
        ]
        rs = by_arm["gromp"]
        groups = {
            "all": rs,
            "successes": [r for r in rs if r["success"]],
            "failures": [r for r in rs if not r["success"]],
        }
        for name, group in groups.items():
            e = estimate_summary(group)
            travel = np.array([r["travel"] for r in group], dtype=np.float64).reshape(-1, 3)
            med = np.median(travel, axis=0) if len(travel) else np.full(3, np.nan)
            lines.append(
                f"| {name} ({len(group)}) | {_triple(med)} | {e['estimates']} | "
                f"{_triple(e['mae'])} | {_triple(e['p95'])} | {_triple(e['std'])} | "
                f"{_triple(e['within_2std'], '{:.0%}')} | {_triple(e['gated'], '{:.0%}')} |"
            )
        rho = travel_error_correlation(rs)
        lines += [
            "",
            "Per trial, the estimate's mean absolute error against the part's travel in the grasp "
            f"(Spearman rank correlation, y / z / theta): {_triple(rho)}.",
            "",
            "The estimate of y (along the pads) against the true y, by the true offset from the "
            "task's nominal in-hand pose in units of the default handling sessions' range "
            f"(+-{operating_range(config.task)[1][0] * 1e3:.1f} mm; an estimator trained "
            "inside it cannot read beyond it):",
            "",
            "| true offset | estimates | mean true offset (mm) | mean estimated offset (mm) | "
            "mean abs error (mm) |",
            "|---|---|---|---|---|",
        ]
        for row in estimate_by_offset(rs, config.task):
            lines.append(
                f"| {row['bin']} | {row['estimates']} | {row['true']:+.2f} | "
                f"{row['estimate']:+.2f} | {row['mae']:.2f} |"
            )
    return "\n".join(lines)


#: Bins of :func:`estimate_by_offset`: the true |y offset| as a multiple of the default range.
OFFSET_BINS = (0.0, 0.5, 1.0, 1.5, 2.0, math.inf)


def estimate_by_offset(rows: list[dict[str, Any]], task: str) -> list[dict[str, Any]]:
    """The estimate of y against the truth, binned by the true offset from the task's nominal
    in-hand pose as a multiple of the default training range
    (:func:`benchmarks.inhand_eval_rollouts.operating_range`); empty bins are left out.

    Returns:
        One dict per bin: ``bin`` (e.g. ``"1-1.5x"``), ``estimates``, ``true`` and
        ``estimate`` (mean signed offsets, mm: an estimate that saturates stays short of the
        truth) and ``mae`` (mm).
    """
    e = _estimates(rows)
    centre, half = operating_range(task)
    true = (e[:, 3] - centre[0]) * 1e3
    est = (e[:, 0] - centre[0]) * 1e3
    ratio = np.abs(true) / (half[0] * 1e3)
    out = []
    for lo, hi in zip(OFFSET_BINS[:-1], OFFSET_BINS[1:], strict=True):
        m = (ratio >= lo) & (ratio < hi)
        if not m.any():
            continue
        sign = np.where(true[m] < 0, -1.0, 1.0)  # fold both sides: offsets away from nominal
        label = f"{lo:g}-{hi:g}x" if math.isfinite(hi) else f">= {lo:g}x"
        out.append(
            {
                "bin": label,
                "estimates": int(m.sum()),
                "true": float((sign * true[m]).mean()),
                "estimate": float((sign * est[m]).mean()),
                "mae": float(np.abs(est[m] - true[m]).mean()),
            }
        )
    return out


def travel_error_correlation(rows: list[dict[str, Any]]) -> np.ndarray:
    """Spearman rank correlation, per coordinate, between a trial's travel in the grasp and the
    mean absolute error of the estimates it received (NaN with fewer than 3 trials or a
    constant column)."""
    from scipy.stats import spearmanr

    travel, error = [], []
    for r in rows:
        e = np.asarray(r.get("estimates", []), dtype=np.float64).reshape(-1, 9)
        if len(e):
            travel.append(r["travel"])
            error.append(np.abs(_estimate_errors(e)).mean(axis=0))
    out = np.full(3, np.nan)
    if len(travel) < 3:
        return out
    t, e = np.asarray(travel), np.asarray(error)
    for k in range(3):
        if np.ptp(t[:, k]) > 0 and np.ptp(e[:, k]) > 0:
            out[k] = float(spearmanr(t[:, k], e[:, k]).statistic)
    return out


CLOSED_LOOP_STUDY = register_study(
    Study(
        name="inhand-closed-loop",
        description="the in-hand estimate where GrOMP uses it, and the part's travel in the grasp",
        config_cls=ClosedLoopConfig,
        plan=_plan,
        run_unit=_run_unit,
        report=_report,
        identity=_identity,
        unit_from_dict=ArmTrial.from_dict,
    )
)

"""Typed configuration of the paper's experiment (GrOMP vs Diffusion Policy as demos grow).

Three presets:

- ``paper``: the protocol of the paper's "Experiments and Results" — demonstration counts
  10, 20, 40, 60, 80, 100; 10 trials per count and arm; 4 replications, each adding the
  demonstrations in a new random order; bandit prior from the first 10 demonstrations; K = 1,
  gamma = 0.025, epsilon = 0.1; at most 64 action predictions per trial; GrOMP on the trained
  tactile in-hand pose estimator; optical-flow tactile sensing. Sized for a GPU cluster (the
  paper-size diffusion network).
- ``quick``: the same protocol shrunk for a laptop CPU (counts 10 and 20, one replication,
  the CPU-sized network, a smaller in-hand dataset); still flow tactile and the estimator.
- ``tiny``: a miniature sweep for tests (seconds per cell, direct tactile, no statistical
  meaning).

Every cell runs the same *arms* on the same seeds (see :data:`BASE_ARMS` and
:func:`resolve_arm`): the Diffusion Policy alone (``dp``), GrOMP + DP with the configured
in-hand source (``gromp``), two controls (``hold``: the hand keeps its reset pose, which no
correct judge passes; ``expert``: the scripted expert, the ceiling) and GrOMP on the
simulator's true in-hand pose (``gromp-oracle``, an upper bound, always labelled so).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from gromp_envs.data.schema import EXPERT_STYLES
from gromp_envs.layout import TACTILE_MODES
from gromp_envs.tasks.registry import TaskTable, task_names

#: Short task names used on the command line, mapped to registered env ids (a live view of
#: :data:`gromp_envs.tasks.registry.TASKS`).
TASK_ENV_IDS: TaskTable[str] = TaskTable(lambda t: t.env_id)

#: Arms every cell runs unless ``arms`` says otherwise, in table order.
BASE_ARMS: tuple[str, ...] = ("dp", "gromp", "gromp-paper", "gromp-oracle", "hold", "expert")


@dataclass(frozen=True)
class ArmSpec:
    """How one arm acts in a trial.

    Attributes:
        name: the arm's name (``dp``, ``gromp``, ``gromp-tool``, ...), the ``arm`` column.
        label: human-readable name for tables and figures.
        controller: ``"policy"`` (the cell's trained Diffusion Policy), ``"hold"`` (command
            the reset pose every step) or ``"expert"`` (the scripted expert).
        gromp: whether actions go through ``GrOMPWrapper`` (with a per-arm bandit).
        inhand: in-hand pose source of a GrOMP arm: ``"ihp"`` (tactile estimator) or
            ``"oracle"`` (simulator ``T_to``); ``None`` otherwise.
        frame: ``"object"`` (the paper) or ``"tool"`` (project ``T_st``; ablation).
        variant: manifold variant (a name in ``TaskManifold.VARIANTS``) of a GrOMP arm.
        upper_bound: uses privileged simulator state; reported as a bound, not a result.
        paper: the paper's GrOMP exactly (``TaskManifold.fit(..., **PAPER)``: its PGA, hard
            projection, no spin handling; the paper's bandit rule; the estimate read at every
            step, no uncertainty gate); otherwise the package's default GrOMP (tube projection,
            spin factored out, ``SweepConfig.bandit_rule``, the estimate held over each
            executed chunk, the uncertainty gate).
    """

    name: str
    label: str
    controller: str
    gromp: bool = False
    inhand: str | None = None
    frame: str = "object"
    variant: str | None = None
    upper_bound: bool = False
    paper: bool = False

    @property
    def needs_policy(self) -> bool:
        return self.controller == "policy"

    @property
    def needs_estimator(self) -> bool:
        return self.inhand == "ihp"

    @property
    def source(self) -> str:
        """The ``inhand`` column: the in-hand pose the arm's actions use."""
        if self.controller == "expert":
            return "oracle"  # the scripted expert plans with the true in-hand pose
        return self.inhand if self.inhand is not None else "none"


def manifold_variants() -> tuple[str, ...]:
    """``TaskManifold.VARIANTS``: the manifold variants a GrOMP arm can project on."""
    from gromp_policies.manifold import TaskManifold

    return tuple(TaskManifold.VARIANTS)


def bandit_rules() -> tuple[str, ...]:
    """``ManifoldBandit.RULES``: the bandit rules a GrOMP arm can use."""
    from gromp_policies.bandit import ManifoldBandit

    return tuple(ManifoldBandit.RULES)


def default_bandit_rule() -> str:
    """``ManifoldBandit.DEFAULT_RULE``."""
    from gromp_policies.bandit import ManifoldBandit

    return str(ManifoldBandit.DEFAULT_RULE)


def _check_bandit_settings(config: SweepConfig) -> None:
    """Refuse bandit settings the paper's rule would refuse (every sweep runs it: gromp-paper),
    before anything is collected or trained."""
    from gromp_policies.bandit import ManifoldBandit

    if config.bandit_trials_per_update < 1:
        raise ValueError(
            f"bandit_trials_per_update must be >= 1, got {config.bandit_trials_per_update}"
        )
    try:
        ManifoldBandit(
            [0.0] * 7,
            step_size=config.bandit_step_size,
            epsilon=config.bandit_epsilon,
            trials_per_update=config.bandit_trials_per_update,
        )
    except (TypeError, ValueError) as err:
        raise ValueError(f"bandit settings: {err}") from None


def resolve_arm(name: str, config: SweepConfig) -> ArmSpec:
    """The :class:`ArmSpec` of arm ``name`` under ``config``.

    Known arms: ``dp``, ``gromp`` (the package's default GrOMP: in-hand source
    ``config.inhand``, manifold variant ``config.manifold``), ``gromp-paper`` (the paper's GrOMP
    exactly, see :class:`ArmSpec`), ``gromp-oracle`` (the default GrOMP on the true in-hand
    pose), ``hold``, ``expert``, ``gromp-tool`` (tool-frame ablation) and ``gromp-<variant>``
    (the default GrOMP on another variant) for every other name in ``TaskManifold.VARIANTS``.

    Raises:
        ValueError: an unknown arm.
    """
    inhand = config.inhand
    if name == "dp":
        return ArmSpec("dp", "Diffusion Policy", "policy")
    if name == "gromp":
        return ArmSpec(
            "gromp", f"GrOMP + DP ({inhand})", "policy", True, inhand, variant=config.manifold
        )
    if name == "gromp-oracle":
        return ArmSpec(
            "gromp-oracle",
            "GrOMP + DP, oracle in-hand pose (upper bound)",
            "policy",
            True,
            "oracle",
            variant=config.manifold,
            upper_bound=True,
        )
    if name == "gromp-paper":
        return ArmSpec(
            "gromp-paper",
            f"GrOMP + DP, the paper's method ({inhand})",
            "policy",
            True,
            inhand,
            variant="paper",
            paper=True,
        )
    if name == "hold":
        return ArmSpec("hold", "hold reset pose (control)", "hold")
    if name == "expert":
        return ArmSpec("expert", "scripted expert (ceiling)", "expert", upper_bound=True)
    if name == "gromp-tool":
        return ArmSpec(
            "gromp-tool",
            f"GrOMP + DP, tool frame ({inhand})",
            "policy",
            True,
            inhand,
            frame="tool",
            variant=config.manifold,
        )
    if name.startswith("gromp-"):
        variant = name[len("gromp-") :]
        variants = manifold_variants()
        if variant not in variants:
            raise ValueError(
                f"unknown arm {name!r}: {variant!r} is not a manifold variant "
                f"(TaskManifold.VARIANTS = {list(variants)})"
            )
        label = f"GrOMP + DP, {variant} manifold ({inhand})"
        return ArmSpec(name, label, "policy", True, inhand, variant=variant)
    raise ValueError(
        f"unknown arm {name!r}; choose from {list(BASE_ARMS)}, 'gromp-tool' or "
        "'gromp-<variant>' (a TaskManifold variant)"
    )


@dataclass(frozen=True)
class SweepConfig:
    """One benchmark sweep.

    Args:
        name: profile the configuration came from (``paper``, ``quick``, ``tiny``,
            ``custom``); recorded with every result.
        tasks: short task names (keys of :data:`TASK_ENV_IDS`).
        demo_counts: demonstration counts at which a policy is trained and evaluated, in order.
        trials_per_count: trials per count *and* arm (all arms run on the same seeds).
        replications: independent repetitions, each with its own random demonstration order.
        prior_demos: demonstrations used for the bandit prior ``Q0 = 1 - L_proj``.
        max_predictions: action predictions per trial (each executes ``actions_per_prediction``).
        actions_per_prediction: executed actions per predicted chunk (the paper's 4 of 8).
        bandit_step_size: gamma of the bandit's value update.
        bandit_epsilon: exploration probability of the epsilon-greedy selection.
        bandit_trials_per_update: K, trials between value updates.
        dp_profile: diffusion policy preset (``"quick"``, ``"paper"`` or ``"tiny"``).
        dp_train_steps: overrides the preset's number of gradient steps when set.
        demo_pool: demonstrations collected per task (the largest count must fit).
        demo_style: expert style of the demonstrations (``"clean"`` or ``"kinesthetic"``).
        seed: master seed; every trial, order and training seed derives from it.
        tactile: tactile mode of the demonstration and evaluation envs (``"flow"`` or
            ``"direct"``).
        inhand: in-hand pose source of the ``gromp`` arm: ``"ihp"`` (the tactile estimator,
            the paper) or ``"oracle"`` (the simulator's ``T_to``).
        ihp_dir: a trained in-hand pose estimator to use instead of training one per task.
        ihp_sessions: handling sessions of the in-hand dataset the sweep collects per task.
        ihp_epochs: training epochs of the sweep's estimator.
        ihp_rollouts: rollouts per expert kind (``expert``, ``kinesthetic``, ``expert-noisy``
            of :mod:`gromp_policies.inhand.rollouts`) recorded on seeds of their own and added
            to the estimator's training frames, as ``benchmarks.inhand_eval`` trains it: the
            handling sessions alone never show the part pressed into a chamfer or thread,
            where the policies take it. ``0`` trains on the sessions only.
        ihp_wide_sessions: extra handling sessions whose regrasps spread the part twice as
            far along the pads (:data:`benchmarks.stage_inhand.WIDE_REGRASP_WIDEN`), with the
            estimator's training range widened to match. A drifting policy slides the part
            beyond the default sessions' range (the nut 8 mm, the battery cover 9 mm and more
            at the ``lab`` rung), where the estimate saturates; ``0`` (the default of every
            profile) adds none. Measured at ``lab`` in the paper's setting it helps those two
            on the headline seeds and costs the peg and USB, 39 against 41 of 80 pooled
            (``benchmarks/README.md``, "An estimate that saturates"): an option, not the
            default.
        arms: the arms every cell runs (see :func:`resolve_arm`).
        manifold: manifold variant of the default GrOMP arms (``gromp``, ``gromp-oracle``,
            ``gromp-tool``; default ``"goal"``, the goal-anchored PGA; ``gromp-paper`` always
            runs the paper's).
        bandit_rule: rule of the default GrOMP arms' bandit (a name in
            ``ManifoldBandit.RULES``; default ``ManifoldBandit.DEFAULT_RULE``); ``gromp-paper``
            always runs ``"paper"``.
        dp_inhand: in-hand pose input of the Diffusion Policy itself (``PolicyConfig.
            inhand_input``): ``"none"`` (the paper's DP) or ``"ihp"`` (the tactile estimate as
            a third observation part; demonstrations then carry gel images). The same policy
            serves every policy arm.
        dp_frame: frame of the poses the Diffusion Policy sees and predicts
            (``PolicyConfig.action_frame``): ``"tool"`` (the paper's DP) or ``"object"`` (the
            held object's pose through the in-hand estimate; needs ``dp_inhand="ihp"``).
            The ``quick`` profile runs the improved DP (``dp_inhand="ihp"``,
            ``dp_frame="object"``): on PegInsertion at 20 demos (``benchmarks.dp_quality``,
            seeds 500-539) it reaches 28/40 against 22/40 without the in-hand input in the
            tool frame, same preset and seeds (``benchmarks/README.md``, "Diffusion Policy
            quality"); ``--dp-inhand none --dp-frame tool`` runs the paper's DP.
        realism: the realism rung of every env of the sweep (demonstrations, in-hand data,
            evaluation): a name in :data:`gromp_envs.core.realism.RUNGS` (default
            ``"ideal"``: every imperfection off).
    """

    name: str = "custom"
    tasks: tuple[str, ...] = task_names()
    demo_counts: tuple[int, ...] = (10, 20, 40, 60, 80, 100)
    trials_per_count: int = 10
    replications: int = 4
    prior_demos: int = 10
    max_predictions: int = 64
    actions_per_prediction: int = 4
    bandit_step_size: float = 0.025
    bandit_epsilon: float = 0.1
    bandit_trials_per_update: int = 1
    dp_profile: str = "paper"
    dp_train_steps: int | None = None
    demo_pool: int = 100
    demo_style: str = "clean"
    seed: int = 0
    tactile: str = "flow"
    inhand: str = "ihp"
    ihp_dir: str | None = None
    ihp_sessions: int = 60
    ihp_epochs: int = 40
    ihp_rollouts: int = 40
    ihp_wide_sessions: int = 0
    arms: tuple[str, ...] = BASE_ARMS
    manifold: str = "goal"
    bandit_rule: str = ""
    dp_inhand: str = "none"
    dp_frame: str = "tool"
    realism: str = "ideal"

    def __post_init__(self) -> None:
        object.__setattr__(self, "tasks", tuple(self.tasks))
        object.__setattr__(self, "demo_counts", tuple(int(n) for n in self.demo_counts))
        object.__setattr__(self, "arms", tuple(self.arms))
        unknown = [t for t in self.tasks if t not in TASK_ENV_IDS]
        if unknown:
            raise ValueError(f"unknown task(s) {unknown}; choose from {sorted(TASK_ENV_IDS)}")
        if not self.tasks or len(set(self.tasks)) != len(self.tasks):
            raise ValueError(f"tasks must be distinct and non-empty, got {self.tasks}")
        if not self.demo_counts or list(self.demo_counts) != sorted(set(self.demo_counts)):
            raise ValueError(f"demo_counts must be strictly increasing, got {self.demo_counts}")
        if self.demo_counts[0] < 1 or self.demo_counts[-1] > self.demo_pool:
            raise ValueError(
                f"demo_counts {self.demo_counts} must lie in 1..demo_pool ({self.demo_pool})"
            )
        if not 1 <= self.prior_demos <= self.demo_counts[0]:
            raise ValueError(
                f"prior_demos ({self.prior_demos}) must be in 1..first demo count "
                f"({self.demo_counts[0]})"
            )
        for name in (
            "trials_per_count",
            "replications",
            "max_predictions",
            "ihp_sessions",
            "ihp_epochs",
        ):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative int, got {self.seed!r}")
        if self.dp_train_steps is not None and self.dp_train_steps < 1:
            raise ValueError(f"dp_train_steps must be >= 1 (or None), got {self.dp_train_steps}")
        _check_bandit_settings(self)
        if self.ihp_rollouts < 0:
            raise ValueError(f"ihp_rollouts must be >= 0, got {self.ihp_rollouts}")
        if self.ihp_wide_sessions < 0:
            raise ValueError(f"ihp_wide_sessions must be >= 0, got {self.ihp_wide_sessions}")
        if self.inhand not in ("oracle", "ihp"):
            raise ValueError(f"inhand must be 'oracle' or 'ihp', got {self.inhand!r}")
        if self.dp_inhand not in ("none", "ihp"):
            raise ValueError(
                f"dp_inhand must be 'none' or 'ihp', got {self.dp_inhand!r} (a DP on the oracle "
                "in-hand pose would make every policy arm privileged)"
            )
        if self.dp_frame not in ("tool", "object"):
            raise ValueError(f"dp_frame must be 'tool' or 'object', got {self.dp_frame!r}")
        if self.dp_frame == "object" and self.dp_inhand != "ihp":
            raise ValueError(
                "dp_frame='object' needs dp_inhand='ihp' (the object pose is the tool pose "
                "times the in-hand estimate)"
            )
        from gromp_envs.core.realism import RUNGS

        if self.realism not in RUNGS:
            raise ValueError(f"unknown realism rung {self.realism!r}; choose from {list(RUNGS)}")
        if self.tactile not in TACTILE_MODES:
            raise ValueError(f"tactile must be 'flow' or 'direct', got {self.tactile!r}")
        if self.demo_style not in EXPERT_STYLES:
            raise ValueError(
                f"demo_style must be one of {list(EXPERT_STYLES)}, got {self.demo_style!r}"
            )
        if not self.arms or len(set(self.arms)) != len(self.arms):
            raise ValueError(f"arms must be distinct and non-empty, got {self.arms}")
        if not self.bandit_rule:
            object.__setattr__(self, "bandit_rule", default_bandit_rule())
        if self.bandit_rule not in bandit_rules():
            raise ValueError(
                f"unknown bandit rule {self.bandit_rule!r}; choose from {list(bandit_rules())}"
            )
        if self.manifold not in manifold_variants():
            raise ValueError(
                f"unknown manifold variant {self.manifold!r}; choose from "
                f"{list(manifold_variants())}"
            )
        self.arm_specs()  # every arm must resolve
        if self.ihp_dir and not self.needs_estimator:
            raise ValueError(
                f"ihp_dir ({self.ihp_dir}) would not be used: no arm runs the in-hand estimator "
                f"(inhand={self.inhand!r}, dp_inhand={self.dp_inhand!r}, arms {list(self.arms)})"
            )

    def arm_specs(self) -> tuple[ArmSpec, ...]:
        """The :class:`ArmSpec` of every arm, in ``arms`` order."""
        return tuple(resolve_arm(a, self) for a in self.arms)

    @property
    def needs_estimator(self) -> bool:
        """Whether some arm runs on the tactile in-hand pose estimator (in the GrOMP wrapper,
        or inside a Diffusion Policy with ``dp_inhand="ihp"``)."""
        if self.dp_inhand == "ihp" and self.needs_policy:
            return True
        return any(a.needs_estimator for a in self.arm_specs())

    @property
    def needs_policy(self) -> bool:
        """Whether some arm runs the cell's Diffusion Policy."""
        return any(a.needs_policy for a in self.arm_specs())

    @property
    def max_episode_steps(self) -> int:
        """Env steps per trial: predictions times executed actions per prediction."""
        return self.max_predictions * self.actions_per_prediction

    def replace(self, **changes) -> SweepConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """The fields as a dict; ``ihp_wide_sessions`` only when set, so that the records of
        sweeps from before the field existed (``config.json``) still match their config."""
        d = dataclasses.asdict(self)
        if not d["ihp_wide_sessions"]:
            del d["ihp_wide_sessions"]
        return d


PROFILES: dict[str, SweepConfig] = {
    "paper": SweepConfig(name="paper"),
    "quick": SweepConfig(
        name="quick",
        demo_counts=(10, 20),
        trials_per_count=10,
        replications=1,
        dp_profile="quick",
        demo_pool=20,
        ihp_sessions=100,
        ihp_epochs=20,
        ihp_rollouts=30,
        dp_inhand="ihp",
        dp_frame="object",
    ),
    "tiny": SweepConfig(
        name="tiny",
        demo_counts=(2, 3),
        trials_per_count=1,
        replications=1,
        prior_demos=2,
        max_predictions=4,
        dp_profile="quick",
        dp_train_steps=4,
        demo_pool=3,
        tactile="direct",
        ihp_sessions=2,
        ihp_epochs=1,
        ihp_rollouts=1,
    ),
}


def profile(name: str, **overrides) -> SweepConfig:
    """The named preset with ``overrides`` applied (``None`` values are ignored)."""
    if name not in PROFILES:
        raise ValueError(f"unknown profile {name!r}; choose from {sorted(PROFILES)}")
    changes = {k: v for k, v in overrides.items() if v is not None}
    if changes.get("dp_inhand") == "none" and "dp_frame" not in changes:
        changes["dp_frame"] = "tool"  # the object frame needs the in-hand input
    return PROFILES[name].replace(**changes) if changes else PROFILES[name]

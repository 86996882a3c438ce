"""Which arm-selection rule the GrOMP bandit uses: a simulation without environments.

``python -m benchmarks.bandit_rules [--runs N] [--seed S]`` runs every candidate rule of
:class:`~gromp_policies.bandit.ManifoldBandit` (the paper's epsilon-greedy constant-step rule
with its settings, Thompson sampling and UCB1 at a few prior strengths) on simulated
Bernoulli tasks: a *scenario* is a true success probability ``p`` per arm (manifold dimension
0..6, arm 6 = no projection) paired with a prior ``Q_0 = 1 - L_proj`` of the paper's shape
(``L_proj^i = ratio_i + i / 6`` with the unexplained-variance ratio falling from 1 to 0, so
``Q_0(0) = Q_0(6) = 0``). Each run is ``K = 1`` attempts for 60 trials (the paper's protocol);
its first 20 trials are the quick sweep's chain. For each rule, scenario and horizon it prints
the mean success over the horizon (next to the best fixed arm's ``p``) and the final gap
``max(p) - p[greedy arm at the end]``, then the worst case over the scenarios and the means over
the random ones, and picks the default rule: the smallest worst-case final gap at horizon 60
among the rules whose mean success at horizon 20 is within :data:`NEAR` of the best.

The runs of one rule are simulated together as arrays; the Thompson and UCB choices are the
bandit module's own :func:`~gromp_policies.bandit.thompson_arms` /
:func:`~gromp_policies.bandit.ucb_arms` on :func:`~gromp_policies.bandit.beta_prior`, and a
single run reproduces :class:`ManifoldBandit` draw for draw (checked in the tests). No
environment is stepped: the numbers say how fast each rule learns from outcomes, not what the
outcomes of a real policy are.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gromp_policies.bandit import (
    DEFAULT_PRIOR_STRENGTH,
    DEFAULT_RULE,
    DEFAULT_UCB_SCALE,
    N_ARMS,
    beta_prior,
    thompson_arms,
    ucb_arms,
)

from .provenance import reports_provenance

#: Horizons (trials per run): the quick sweep's chain and the paper's protocol.
HORIZONS = (20, 60)
#: The paper's settings of its rule (gamma, epsilon).
PAPER_STEP_SIZE, PAPER_EPSILON = 0.025, 0.1
#: "Near-best" mean success at horizon 20 (absolute) for the choice of the default rule.
NEAR = 0.02


def paper_prior(ratio: Sequence[float]) -> NDArray[np.float64]:
    """``Q_0 = 1 - L_proj`` with ``L_proj^i = ratio_i + i / 6`` (the paper's loss)."""
    return 1.0 - np.asarray(ratio, dtype=np.float64) - np.arange(N_ARMS) / (N_ARMS - 1)


#: Prior shapes: "A" prefers dim 1 (about [0, .62, .55, .42, .30, .16, 0]), "B" dim 2.
PRIORS = {
    "A": paper_prior([1.0, 0.21, 0.12, 0.08, 0.03, 0.01, 0.0]),
    "B": paper_prior([1.0, 0.38, 0.07, 0.02, 0.01, 0.005, 0.0]),
}
#: Named scenarios: true success probability per arm.
SCENARIOS = {
    "a: policy works, low dims hurt": [0, 0.3, 0.5, 0.7, 0.8, 0.85, 0.85],
    "b: policy drifts, projection helps": [0, 0.9, 0.95, 0.85, 0.6, 0.4, 0.3],
    "c: battery-like, dims 1-2 fail": [0, 0, 0, 0.5, 0.5, 0.5, 0.5],
    "d: all non-zero arms equal": [0, 0.6, 0.6, 0.6, 0.6, 0.6, 0.6],
    "e: only off works": [0, 0, 0, 0, 0, 0, 0.8],
}
#: Name of the random scenarios (a new ``p_i ~ U(0, 1)``, ``p_0 = 0`` per run).
RANDOM = "f: random p ~ U(0,1), p0 = 0"


@dataclass(frozen=True)
class Candidate:
    """A rule with its parameters, e.g. ``Candidate("thompson", prior_strength=2.0)``."""

    rule: str
    prior_strength: float | None = None
    ucb_scale: float | None = None

    @property
    def label(self) -> str:
        if self.rule == "paper":
            return "paper (gamma .025, eps .1)"
        if self.rule == "thompson":
            return f"thompson n0={self.prior_strength:g}"
        return f"ucb n0={self.prior_strength:g} c={self.ucb_scale:g}"


#: Rules compared by :func:`main`.
CANDIDATES = (
    Candidate("paper"),
    *(Candidate("thompson", prior_strength=n0) for n0 in (1.0, 2.0, 4.0)),
    *(Candidate("ucb", n0, c) for n0 in (1.0, 2.0, 4.0) for c in (0.3, 0.5)),
)
#: The candidate that the bandit module's defaults describe.
DEFAULT = Candidate(
    DEFAULT_RULE,
    None if DEFAULT_RULE == "paper" else DEFAULT_PRIOR_STRENGTH,
    DEFAULT_UCB_SCALE if DEFAULT_RULE == "ucb" else None,
)


def simulate(
    candidate: Candidate,
    p: NDArray[np.float64],
    q0: NDArray[np.float64],
    horizons: Sequence[int],
    bandit_rng: np.random.Generator,
    outcome_rng: np.random.Generator,
) -> dict[int, tuple[NDArray[np.float64], NDArray[np.int64]]]:
    """Simulate ``len(p)`` independent bandit runs of ``max(horizons)`` trials (``K = 1``).

    Args:
        candidate: the rule and its parameters.
        p: ``(n, 7)`` true success probability of each arm, per run.
        q0: ``(n, 7)`` prior values, per run.
        horizons: trial counts at which to read out the runs.
        bandit_rng: the bandits' draws (exploration, Thompson samples).
        outcome_rng: the simulated task outcomes.

    Returns:
        Per horizon ``h``: the success fraction of each run over its first ``h`` trials and the
        greedy arm of each run after them, both ``(n,)``.
    """
    n = len(p)
    rows = np.arange(n)
    q = np.array(q0, dtype=np.float64)
    if candidate.rule != "paper":
        a, b = beta_prior(q, candidate.prior_strength)
    wins = np.zeros(n)
    out = {}
    for t in range(1, max(horizons) + 1):
        if candidate.rule == "paper":
            explore = bandit_rng.random(n) < PAPER_EPSILON
            arm = np.where(explore, bandit_rng.integers(N_ARMS, size=n), q.argmax(axis=1))
        elif candidate.rule == "thompson":
            arm = thompson_arms(a, b, bandit_rng)
        else:
            arm = ucb_arms(a, b, candidate.ucb_scale)
        win = outcome_rng.random(n) < p[rows, arm]
        wins += win
        if candidate.rule == "paper":
            q[rows, arm] += PAPER_STEP_SIZE * (win - q[rows, arm])
        else:
            a[rows, arm] += win
            b[rows, arm] += ~win
        if t in horizons:
            values = q if candidate.rule == "paper" else a / (a + b)
            out[t] = (wins / t, values.argmax(axis=1))
    return out


@dataclass
class Result:
    """Mean success and final gap of one candidate on one scenario row at one horizon."""

    success: float
    gap: float
    best: float
    greedy: NDArray[np.int64]


def run_all(
    runs: int, seed: int, candidates: Sequence[Candidate] = CANDIDATES
) -> tuple[list[str], dict[Candidate, dict[tuple[str, int], Result]]]:
    """Every candidate on every scenario row (named scenarios and random, times both priors).

    Each row has ``runs`` runs; all candidates see the same random scenarios and seeds.

    Returns:
        The row names and, per candidate, a :class:`Result` per ``(row, horizon)``.
    """
    rng = np.random.default_rng(seed)
    names, ps, q0s = [], [], []
    for prior, q0 in PRIORS.items():
        for name, p in SCENARIOS.items():
            names.append(f"{name} (prior {prior})")
            ps.append(np.tile(np.asarray(p, dtype=np.float64), (runs, 1)))
            q0s.append(np.tile(q0, (runs, 1)))
    for prior, q0 in PRIORS.items():
        names.append(f"{RANDOM} (prior {prior})")
        p = rng.uniform(size=(runs, N_ARMS))
        p[:, 0] = 0.0
        ps.append(p)
        q0s.append(np.tile(q0, (runs, 1)))
    p, q0 = np.concatenate(ps), np.concatenate(q0s)
    bandit_seed, outcome_seed = rng.integers(2**63, size=2)
    results = {}
    for cand in candidates:
        sim = simulate(
            cand,
            p,
            q0,
            HORIZONS,
            np.random.default_rng(bandit_seed),
            np.random.default_rng(outcome_seed),
        )
        res = {}
        for h, (success, greedy) in sim.items():
            gap = p.max(axis=1) - p[np.arange(len(p)), greedy]
            for k, name in enumerate(names):
                s = slice(k * runs, (k + 1) * runs)
                best = float(p[s].max(axis=1).mean())
                res[name, h] = Result(
                    float(success[s].mean()), float(gap[s].mean()), best, greedy[s]
                )
        results[cand] = res
    return names, results


def summary(names: list[str], res: dict[tuple[str, int], Result]) -> dict[str, float]:
    """Worst-case final gap and mean success over all rows; means over the random rows."""
    rnd = [n for n in names if n.startswith(RANDOM)]
    out = {}
    for h in HORIZONS:
        out[f"worst gap {h}"] = max(res[n, h].gap for n in names)
        out[f"mean success {h}"] = float(np.mean([res[n, h].success for n in names]))
        out[f"random success {h}"] = float(np.mean([res[n, h].success for n in rnd]))
        out[f"random gap {h}"] = float(np.mean([res[n, h].gap for n in rnd]))
    return out


def choose(summaries: dict[Candidate, dict[str, float]]) -> Candidate:
    """Smallest worst-case gap at 60 among the near-best (:data:`NEAR`) mean success at 20."""
    best20 = max(s["mean success 20"] for s in summaries.values())
    near = [c for c, s in summaries.items() if s["mean success 20"] >= best20 - NEAR]
    return min(near, key=lambda c: summaries[c]["worst gap 60"])


def markdown(names: list[str], results: dict[Candidate, dict[tuple[str, int], Result]]) -> str:
    """The per-scenario tables (success / final gap per rule) and the summary table."""
    cands = list(results)
    lines = []
    for h in HORIZONS:
        lines += [
            f"### Horizon {h}: mean success over the horizon / final gap",
            "",
            "| scenario | best p | " + " | ".join(c.label for c in cands) + " |",
            "|---|---|" + "---|" * len(cands),
        ]
        for n in names:
            cells = [f"{results[c][n, h].success:.2f} / {results[c][n, h].gap:.2f}" for c in cands]
            lines.append(
                f"| {n} | {results[cands[0]][n, h].best:.2f} | " + " | ".join(cells) + " |"
            )
        lines.append("")
    summaries = {c: summary(names, r) for c, r in results.items()}
    chosen = choose(summaries)
    cols = [f"{w} {h}" for w in ("worst gap", "mean success") for h in HORIZONS]
    cols += [f"random {w} 60" for w in ("success", "gap")]
    lines += [
        "### Summary (worst case and means over all rows; random rows: mean)",
        "",
        "| rule | " + " | ".join(cols) + " | |",
        "|---|" + "---|" * (len(cols) + 1),
    ]
    for c in cands:
        mark = "**chosen**" if c == chosen else ""
        vals = " | ".join(f"{summaries[c][k]:.3f}" for k in cols)
        lines.append(f"| {c.label} | {vals} | {mark} |")
    return "\n".join(lines)


@reports_provenance
def main(argv: list[str] | None = None) -> int:
    """Print the tables and the chosen rule; exit status 0."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bandit_rules", description=__doc__)
    parser.add_argument("--runs", type=int, default=4000, help="runs per scenario row")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error("--runs must be >= 1")
    names, results = run_all(args.runs, args.seed)
    print(markdown(names, results))
    chosen = choose({c: summary(names, r) for c, r in results.items()})
    print(f"\nchosen: {chosen.label}; gromp_policies.bandit default: {DEFAULT.label}")
    if chosen != DEFAULT:
        print("note: the bandit module's DEFAULT_RULE / defaults differ from this choice")
    print(f"reproduce: python -m benchmarks.bandit_rules --runs {args.runs} --seed {args.seed}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

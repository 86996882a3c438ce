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
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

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
    rows = np.arange(len(p))
    return run_rule(
        candidate,
        q0,
        horizons,
        bandit_rng,
        lambda arm, t: outcome_rng.random(len(p)) < p[rows, arm],
    )


def run_rule(
    candidate: Candidate,
    q0: NDArray[np.float64],
    horizons: Sequence[int],
    bandit_rng: np.random.Generator,
    outcome: Callable[[NDArray[np.int64], int], NDArray[np.bool_]],
) -> dict[int, tuple[NDArray[np.float64], NDArray[np.int64]]]:
    """:func:`simulate` with the outcomes of the chosen arms given by ``outcome(arm, t)``
    (``(n,)`` arms at trial ``t`` -> ``(n,)`` booleans), e.g. read from a measured table."""
    n = len(q0)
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
        win = np.asarray(outcome(arm, t - 1), dtype=bool)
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


def _grid(
    title: str,
    heads: tuple[str, str],
    rows: list[str],
    h: int,
    results: dict[Candidate, dict[tuple[str, int], Result]],
) -> list[str]:
    """One horizon's table: a row per scenario or measured table, ``success / gap`` per rule."""
    cands = list(results)
    lines = [
        f"### {title}",
        "",
        f"| {heads[0]} | {heads[1]} | " + " | ".join(c.label for c in cands) + " |",
        "|---|---|" + "---|" * len(cands),
    ]
    for n in rows:
        cells = [f"{results[c][n, h].success:.2f} / {results[c][n, h].gap:.2f}" for c in cands]
        lines.append(f"| {n} | {results[cands[0]][n, h].best:.2f} | " + " | ".join(cells) + " |")
    return lines


def markdown(names: list[str], results: dict[Candidate, dict[tuple[str, int], Result]]) -> str:
    """The per-scenario tables (success / final gap per rule) and the summary table."""
    cands = list(results)
    lines = []
    for h in HORIZONS:
        title = f"Horizon {h}: mean success over the horizon / final gap"
        lines += _grid(title, ("scenario", "best p"), names, h, results) + [""]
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


def load_table(path: str | Path) -> tuple[str, NDArray[np.bool_], NDArray[np.float64]]:
    """A measured outcome table of :mod:`benchmarks.bandit_protocol`: its label, the outcomes
    ``(7, trials)`` of the fixed dims 0..6 on the protocol's seeds and the bandit's prior
    ``Q_0``, from the protocol's ``summary.json`` (a folder or the file).

    Raises:
        ValueError: a file without the table or the prior (written before they were recorded).
    """
    path = Path(path)
    file = path / "summary.json" if path.is_dir() else path
    data = json.loads(file.read_text())
    if "table" not in data or "q0" not in data:
        raise ValueError(f"{file}: no outcome table and prior; rerun benchmarks.bandit_protocol")
    table = np.array([data["table"][str(d)] for d in range(N_ARMS)], dtype=bool)
    label = f"{data['task']} ({data['setting']}, {data['method']}, {data.get('realism', 'ideal')})"
    return label, table, np.asarray(data["q0"], dtype=np.float64)


def replay_tables(
    tables: Sequence[tuple[str, NDArray[np.bool_], NDArray[np.float64]]],
    runs: int,
    seed: int,
    candidates: Sequence[Candidate] = CANDIDATES,
) -> tuple[list[str], dict[Candidate, dict[tuple[str, int], Result]]]:
    """Every candidate replayed on measured tables (the protocol's replay, many times).

    Run ``r`` visits a table's trials in its own random order; at its ``t``-th trial the arm
    the rule picks gets that dim's measured outcome on the seed of that trial. Horizon ``h`` is
    then the first ``h`` trials of the order (20 of 60 seeds: the sweep's chain on other
    seeds). The gap is the best fixed dim's measured rate minus the final greedy arm's.
    All candidates see the same orders and bandit seeds.
    """
    rng = np.random.default_rng(seed)
    names = [t[0] for t in tables]
    orders = []
    for _, table, _ in tables:
        orders.append(np.argsort(rng.random((runs, table.shape[1])), axis=1))
    bandit_seed = rng.integers(2**63)
    results: dict[Candidate, dict[tuple[str, int], Result]] = {c: {} for c in candidates}
    for (name, table, q0), order in zip(tables, orders, strict=True):
        horizons = tuple(h for h in HORIZONS if h <= table.shape[1]) or (table.shape[1],)
        rates = table.mean(axis=1)
        rows = np.arange(runs)
        for cand in candidates:

            def outcome(arm, t, table=table, order=order, rows=rows):
                return table[arm, order[rows, t]]

            sim = run_rule(
                cand, np.tile(q0, (runs, 1)), horizons, np.random.default_rng(bandit_seed), outcome
            )
            for h, (success, greedy) in sim.items():
                gap = rates.max() - rates[greedy]
                results[cand][name, h] = Result(
                    float(success.mean()), float(gap.mean()), float(rates.max()), greedy
                )
    return names, results


def table_markdown(
    names: list[str], results: dict[Candidate, dict[tuple[str, int], Result]]
) -> str:
    """Per measured table and rule: mean success over the horizon / mean final gap."""
    cands = list(results)
    horizons = sorted({h for r in results.values() for (_, h) in r})
    lines = []
    for h in horizons:
        rows = [n for n in names if (n, h) in results[cands[0]]]
        title = f"Measured tables, horizon {h}: mean success over the horizon / final gap"
        lines += _grid(title, ("table", "best fixed dim"), rows, h, results)
        means = [np.mean([results[c][n, h].success for n in rows]) for c in cands]
        worst = [max(results[c][n, h].gap for n in rows) for c in cands]
        lines.append(
            "| **mean success / worst gap** | | "
            + " | ".join(f"{m:.3f} / {w:.2f}" for m, w in zip(means, worst, strict=True))
            + " |"
        )
        lines.append("")
    return "\n".join(lines)


@reports_provenance
def main(argv: list[str] | None = None) -> int:
    """Print the tables and the chosen rule; exit status 0."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bandit_rules", description=__doc__)
    parser.add_argument("--runs", type=int, default=4000, help="runs per scenario row")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--tables",
        nargs="+",
        default=None,
        metavar="DIR",
        help="replay every rule on these benchmarks.bandit_protocol outputs instead",
    )
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error("--runs must be >= 1")
    if args.tables:
        names, results = replay_tables([load_table(t) for t in args.tables], args.runs, args.seed)
        print(table_markdown(names, results))
        print(
            f"reproduce: python -m benchmarks.bandit_rules --runs {args.runs} --seed {args.seed} "
            "--tables " + " ".join(args.tables)
        )
        return 0
    names, results = run_all(args.runs, args.seed)
    print(markdown(names, results))
    chosen = choose({c: summary(names, r) for c, r in results.items()})
    print(f"\nchosen: {chosen.label}; gromp_policies.bandit default: {DEFAULT.label}")
    if chosen != DEFAULT:
        print("note: the bandit module's DEFAULT_RULE / defaults differ from this choice")
    print(f"reproduce: python -m benchmarks.bandit_rules --runs {args.runs} --seed {args.seed}")
    return 0


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.bandit_rules"))

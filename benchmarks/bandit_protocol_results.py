"""The bandit protocol's committed outcome tables, and the README blocks replayed from them.

``python -m benchmarks.bandit_protocol_results collect NAME DIR ...``: take the outcome tables of
finished protocol runs (:mod:`benchmarks.bandit_protocol` output folders, one per task) into
``benchmarks/results/bandit_protocol.json`` under the block name ``NAME``, after checking that
replaying the bandit on each table gives the runs its ``summary.json`` recorded.

``python -m benchmarks.bandit_protocol_results markdown NAME``: print the block
``benchmarks/README.md`` quotes between ``<!-- bandit-protocol:NAME:begin -->`` and ``:end``.
``tests/test_bandit_protocol.py`` fails when a quoted block is not what the committed tables
give with the code of the day: a stale table (another bandit, another prior, another replay) is
caught without running a trial, as the sweep's blocks are (``make check-docs``).

A record holds what a replay needs and nothing the replay computes: the run's task, setting,
method, rung, demonstrations, trials, runs, master seed and profile (they rebuild the sweep
configuration, whose bandit parameters and replay seed the protocol used), the bandit's prior
``Q_0 = 1 - L_proj`` and the outcome of every (arm, seed) as a ``0``/``1`` string per arm
(``"None"``: the policy alone, ``"0"`` .. ``"6"``: fixed dimensions), plus the code revision
that measured it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .bandit_protocol import DIMS, replay_bandit, summarise, versus_dp
from .provenance import reports_provenance

#: The committed outcome tables (block name -> records, one per task).
RESULTS = Path(__file__).resolve().parent / "results" / "bandit_protocol.json"
#: What a record keeps of a protocol run's summary, with the defaults of summaries written
#: before the field existed.
_META = {
    "task": None,
    "setting": None,
    "method": None,
    "fit_options": {},
    "realism": "ideal",
    "trials": None,
    "runs": None,
    "demos": None,
}


def record_from_dir(path: str | Path) -> dict[str, Any]:
    """A protocol output folder as a committed record (see the module docstring).

    Raises:
        ValueError: a summary without its outcome table, or one whose bandit runs the replay
            of its table does not give (the folder was written by other code).
    """
    path = Path(path)
    summary = json.loads((path / "summary.json").read_text())
    identity = json.loads((path / "identity.json").read_text())
    if "table" not in summary or "q0" not in summary:
        raise ValueError(f"{path}: summary.json has no outcome table or prior; rerun it")
    record = {k: summary[k] if d is None else summary.get(k, d) for k, d in _META.items()}
    record.update(
        seed=int(identity["seed"]),
        profile=identity["profile"],
        revision=summary["provenance"]["revision"],
        q0=[float(x) for x in summary["q0"]],
        table={k: "".join("1" if x else "0" for x in v) for k, v in summary["table"].items()},
    )
    runs = replay(record)
    stored = [(r["order"], r["arms"], r["greedy"]) for r in summary["runs_detail"]]
    if [(r["order"], r["arms"], r["greedy"]) for r in runs] != stored:
        raise ValueError(
            f"{path}: replaying the bandit on its table does not give the runs summary.json "
            "recorded (another bandit rule, prior or replay seed); rerun the protocol"
        )
    return record


def table_of(record: dict[str, Any]) -> dict[Any, list[bool]]:
    """The record's outcome table, keyed as :func:`benchmarks.bandit_protocol.summarise` wants."""
    t = {k: [c == "1" for c in v] for k, v in record["table"].items()}
    return {None: t["None"], **{d: t[str(d)] for d in DIMS}}


def replay(record: dict[str, Any]) -> list[dict[str, Any]]:
    """The record's bandit runs, replayed as :mod:`benchmarks.bandit_protocol` replays them."""
    from .protocol_setup import protocol_config
    from .sweep_jobs import bandit_from_prior, derive_seed

    config = protocol_config(
        record["task"],
        record["setting"],
        record["demos"],
        record["trials"],
        record["seed"],
        record["profile"],
        record["realism"],
    )
    q0 = np.asarray(record["q0"], dtype=np.float64)
    paper = record["method"] == "paper"
    table = table_of(record)
    return replay_bandit(
        np.array([table[d] for d in DIMS]),
        lambda s: bandit_from_prior(q0, config, paper, s),
        record["runs"],
        derive_seed(config, "protocol-bandit", record["task"], record["method"]),
    )


def summary_of(record: dict[str, Any]) -> dict[str, Any]:
    """What ``summary.json`` holds of the record's run: rates, replays, the outcome table."""
    runs = replay(record)
    table = table_of(record)
    return {
        "task": record["task"],
        **summarise(table, runs),
        "table": {str(d): v for d, v in table.items()},
        "runs_detail": runs,
    }


def _dims_row(summary: dict[str, Any], trials: int) -> str:
    r = summary["rates"]
    dp = r["None"]
    fixed = " / ".join(str(r[str(d)]["successes"]) for d in DIMS)
    runs = ", ".join(f"{x:.2f}" for x in summary["bandit_success"])
    greedy = ", ".join(str(g) for g in summary["bandit_greedy"])
    rates = ", ".join(f"{x:.2f}" for x in summary["bandit_greedy_rate"])
    return (
        f"| {summary['task']} | {dp['successes']}/{trials} [{dp['low']:.2f}, {dp['high']:.2f}] | "
        f"{fixed} | {summary['best_fixed_rate']:.2f} (dim {summary['best_fixed_dim']}) | {runs} | "
        f"{greedy} ({rates}) | {max(summary['greedy_gap']):.2f} |"
    )


def markdown(records: list[dict[str, Any]], horizon: int = 20) -> str:
    """The block of one set of runs (one setting, one task a record): every arm's successes
    and the bandit's end against the best fixed dim, then each replayed run against the DP
    alone on the same seeds over the first ``horizon`` trials and over all of them."""
    if not records:
        raise ValueError("no records")
    summaries = [summary_of(r) for r in records]
    trials = {r["trials"] for r in records}
    if len(trials) != 1:
        raise ValueError(f"the records have different trial counts {sorted(trials)}")
    n = trials.pop()
    lines = [
        f"| task | DP alone | fixed dims 0 / 1 / 2 / 3 / 4 / 5 / 6 (of {n}) | best fixed | "
        f"bandit success over {n}, {records[0]['runs']} runs | final greedy dim (its rate) | "
        "worst gap |",
        "|---|---|---|---|---|---|---|",
        *(_dims_row(s, n) for s in summaries),
        "",
        "Each replayed run minus the DP alone on the same seeds: paired difference [95 % "
        "Newcombe], exact McNemar p (bandit-only : DP-only), runs 0, 1, ... ("
        + (f"first {horizon} trials of each run, then " if horizon < n else "")
        + f"all {n})",
        "",
    ]
    spans = ([horizon] if horizon < n else []) + [None]
    head = [f"first {h} trials" if h else f"all {n} trials" for h in spans]
    lines += [
        "| task | " + " | ".join(head) + " |",
        "|---|" + "---|" * len(spans),
    ]
    by_span = [versus_dp(summaries, h) for h in spans]
    keys = list(dict.fromkeys(task for task, _, _ in by_span[0]))
    for task in keys:
        cells = ["; ".join(c.format() for t, _, c in rows if t == task) for rows in by_span]
        name = f"**{task}** (pooled)" if task == "all" else task
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def load(path: Path = RESULTS) -> dict[str, list[dict[str, Any]]]:
    """The committed blocks (``{}`` when the file does not exist yet)."""
    return json.loads(path.read_text()) if path.exists() else {}


@reports_provenance
def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.bandit_protocol_results", description=__doc__.split("\n\n")[0]
    )
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser("collect", help="take finished protocol folders into the results file")
    c.add_argument("name")
    c.add_argument("dirs", nargs="+", type=Path)
    m = sub.add_parser("markdown", help="print a block the README quotes")
    m.add_argument("name")
    for q in (c, m):
        q.add_argument("--file", type=Path, default=RESULTS)
    args = p.parse_args(argv)
    blocks = load(args.file)
    if args.command == "collect":
        blocks[args.name] = [record_from_dir(d) for d in args.dirs]
        args.file.parent.mkdir(parents=True, exist_ok=True)
        args.file.write_text(json.dumps(blocks, indent=1, sort_keys=True) + "\n")
        print(f"{args.file}: block {args.name!r}, {len(args.dirs)} run(s)", file=sys.stderr)
    elif args.name not in blocks:
        raise ValueError(f"no block {args.name!r} in {args.file}; it has {sorted(blocks)}")
    records = blocks[args.name]
    print(markdown(records), end="")
    measured = ", ".join(f"{r['task']} {r['revision']}" for r in records)
    print(f"\nReplayed on the outcome tables measured at: {measured}")
    return 0


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.bandit_protocol_results"))

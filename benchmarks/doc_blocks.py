"""The generated tables the READMEs quote, checked and rewritten from the committed results.

Usage::

    python -m benchmarks.doc_blocks            # list the blocks; exit 1 naming any stale one
    python -m benchmarks.doc_blocks --write    # rewrite the stale blocks in place (make docs)

A generated table sits between ``<!-- NAME:begin -->`` and ``<!-- NAME:end -->`` in a document;
:data:`BLOCKS` says, for every name, which document holds it and which function of which
benchmark gives its text from the per-trial files committed under ``benchmarks/results/``:

- ``headline`` (README.md): the regime map pooled over the tasks
  (:func:`benchmarks.regime_map.headline_markdown`);
- ``regime-map`` and ``results`` (benchmarks/README.md): the map's tables, every rung and its
  ideal rung (:func:`benchmarks.regime_map.report`); ``horizon-60`` the same tables of the
  paper's setting over 60 trials per task (``regime_trials_t60.csv``);
- ``demo`` and ``quick-sweep`` (benchmarks/README.md): ``make demo``'s table and the default
  four-task quick sweep's (:func:`benchmarks.report.tables_markdown`);
- ``bandit-protocol:NAME`` (benchmarks/README.md): one per committed block of
  ``benchmarks/results/bandit_protocol.json``
  (:func:`benchmarks.bandit_protocol_results.markdown`).

After a re-run (a new ``regime_trials.csv``, ``demo_trials.csv``, ``quick_trials.csv`` or
protocol block) ``--write`` replaces the stale blocks and nothing else; the prose around them
is the author's to update. ``make check-docs`` (the ``docs`` tests) fails on any block this
module would rewrite.
"""

from __future__ import annotations

import argparse
import difflib
import re
import sys
from collections.abc import Callable
from pathlib import Path

from .provenance import reports_provenance

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
README = REPO / "README.md"
BENCH_README = REPO / "benchmarks" / "README.md"


def _regime_report(
    rungs: tuple[str, ...] | None = None, trials: str = "regime_trials.csv"
) -> tuple:
    from gromp_envs.core.realism import RUNGS

    from . import regime_map

    runs = regime_map.read_trials(RESULTS / trials)
    rungs = tuple(RUNGS) if rungs is None else rungs
    runs = {k: v for k, v in runs.items() if k[0] in rungs}
    return regime_map.report(runs, list(rungs), list(regime_map.SETTINGS))


def _headline() -> str:
    from . import regime_map

    summary, rungs, settings, _ = _regime_report()
    return regime_map.headline_markdown(summary, rungs, settings)


def _sweep_tables(trials: str) -> Callable[[], str]:
    def render() -> str:
        from . import report

        return report.tables_markdown(report.read_trials(RESULTS / trials))

    return render


def _protocol(name: str) -> Callable[[], str]:
    def render() -> str:
        from . import bandit_protocol_results

        return bandit_protocol_results.markdown(bandit_protocol_results.load()[name])

    return render


def blocks() -> dict[str, tuple[Path, Callable[[], str]]]:
    """Every generated block: ``name -> (document, render)``, ``render()`` giving its text."""
    from . import bandit_protocol_results

    out: dict[str, tuple[Path, Callable[[], str]]] = {
        "headline": (README, _headline),
        "regime-map": (BENCH_README, lambda: _regime_report()[3]),
        "results": (BENCH_README, lambda: _regime_report(("ideal",))[3]),
        "horizon-60": (
            BENCH_README,
            lambda: _regime_report(("ideal", "lab"), "regime_trials_t60.csv")[3],
        ),
        "demo": (BENCH_README, _sweep_tables("demo_trials.csv")),
        "quick-sweep": (BENCH_README, _sweep_tables("quick_trials.csv")),
    }
    for name in bandit_protocol_results.load():
        out[f"bandit-protocol:{name}"] = (BENCH_README, _protocol(name))
    return out


def _pattern(name: str) -> re.Pattern[str]:
    n = re.escape(name)
    return re.compile(rf"(<!-- {n}:begin -->\n)(.*?)(<!-- {n}:end -->)", re.S)


def quoted(text: str, name: str) -> str:
    """The text of block ``name`` in a document's ``text``.

    Raises:
        ValueError: the document has no such block, or has it more than once.
    """
    found = _pattern(name).findall(text)
    if len(found) != 1:
        raise ValueError(f"expected one '<!-- {name}:begin -->' block, found {len(found)}")
    return found[0][1]


def replace(text: str, name: str, body: str) -> str:
    """``text`` with block ``name`` holding ``body`` (and nothing else changed)."""
    quoted(text, name)
    return _pattern(name).sub(lambda m: m.group(1) + body.strip() + "\n" + m.group(3), text)


def stale(
    registry: dict[str, tuple[Path, Callable[[], str]]] | None = None,
) -> dict[str, tuple[Path, str, str]]:
    """The blocks of ``registry`` (default :func:`blocks`) whose quoted text is not what their
    render gives: ``name -> (document, quoted, rendered)``."""
    out = {}
    for name, (doc, render) in (blocks() if registry is None else registry).items():
        have, want = quoted(doc.read_text(), name), render()
        if have.strip() != want.strip():
            out[name] = (doc, have, want)
    return out


@reports_provenance
def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.doc_blocks", description=__doc__.split("\n")[0]
    )
    p.add_argument("--write", action="store_true", help="rewrite the stale blocks in place")
    args = p.parse_args(argv)
    try:
        registry = blocks()
        found = stale(registry)
    except (OSError, ValueError, KeyError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for name, (doc, _) in registry.items():
        state = "stale" if name in found else "current"
        print(f"{state:8s} {doc.relative_to(REPO)}  {name}")
    if not found:
        return 0
    if not args.write:
        for name, (doc, have, want) in found.items():
            diff = difflib.unified_diff(
                have.strip().splitlines(),
                want.strip().splitlines(),
                "quoted",
                "generated",
                lineterm="",
                n=0,
            )
            print(f"\n--- {name} ({doc.relative_to(REPO)})\n" + "\n".join(list(diff)[:40]))
        print("\nrun with --write to rewrite them", file=sys.stderr)
        return 1
    for name, (doc, _, want) in found.items():
        doc.write_text(replace(doc.read_text(), name, want))
        print(f"rewrote {doc.relative_to(REPO)}  {name}")
    return 0


if __name__ == "__main__":
    from gromp_envs.cli_errors import run_cli

    sys.exit(run_cli(main, prog="python -m benchmarks.doc_blocks"))

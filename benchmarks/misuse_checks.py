"""The misuse table's machinery: the case registry and the checks every case relies on.

A case is a function of a scratch folder registered with :func:`case`; it returns what happened
or raises :class:`NotHandled`. :func:`expect_refusal` (a Python call) and
:func:`expect_cli_refusal` (a command run as its console entry point) hold the shared test of a
refusal: one line naming the file or argument at fault, and no file touched.

Part of :mod:`benchmarks.misuse` (which re-exports every name).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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


def state_changes(before: dict[str, str], after: dict[str, str]) -> list[str]:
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
    changes = state_changes(before, snapshot(unchanged))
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
    changes = state_changes(before, snapshot(unchanged))
    if changes:
        raise NotHandled(f"exit 2 ({_quote(text)}) but {', '.join(changes)}")
    if len(lines) != 1:
        raise NotHandled(f"{len(lines)} error lines: {_quote(text)}")
    _check_message(lines[0], names)
    return f"exit 2: {_quote(lines[0])}"

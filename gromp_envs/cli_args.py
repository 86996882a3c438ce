"""Argument types for the project's commands, checked when the command line is parsed.

A count of ``0`` or a ``--json`` path in a folder that does not exist should fail before a
command trains or rolls anything out, with argparse's usual one-line error and status 2::

    p.add_argument("--episodes", type=positive_int, default=20)
    p.add_argument("--replays", type=nonnegative_int, default=0)
    p.add_argument("--json", type=output_file, default=None)
"""

from __future__ import annotations

import argparse
import os

__all__ = ["nonnegative_int", "output_file", "positive_int"]


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def positive_int(text: str) -> int:
    """An integer ``>= 1`` (a count of episodes, samples, epochs, threads, workers).

    Raises:
        argparse.ArgumentTypeError: ``text`` is not a whole number or is below 1.
    """
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def nonnegative_int(text: str) -> int:
    """An integer ``>= 0`` (a count that may be zero, such as replays or held-out seeds).

    Raises:
        argparse.ArgumentTypeError: ``text`` is not a whole number or is negative.
    """
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def output_file(text: str) -> str:
    """A file path to write at the end of a command: its folder must exist and it must not
    be a folder, so that a typo fails before the work instead of after it.

    Raises:
        argparse.ArgumentTypeError: the path is empty, a folder, or in a missing folder.
    """
    if not text:
        raise argparse.ArgumentTypeError("empty path")
    if os.path.isdir(text):
        raise argparse.ArgumentTypeError(f"{text!r} is a folder, not a file")
    parent = os.path.dirname(text) or "."
    if not os.path.isdir(parent):
        raise argparse.ArgumentTypeError(f"folder {parent!r} of {text!r} does not exist")
    return text

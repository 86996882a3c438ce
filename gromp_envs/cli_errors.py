"""One-line command errors: a command's user errors as ``<prog>: error: <message>``, status 2.

:class:`UsageError` and :func:`run_cli`: a command's user errors (bad argument, missing or
corrupt file, finished output, refused resume) are printed as one line and exit with status 2,
as :mod:`argparse` does for a bad flag; set ``GROMP_TRACEBACK=1`` to get the traceback instead.
"""

from __future__ import annotations

import errno
import os
import sys
from collections.abc import Callable
from typing import Any

__all__ = [
    "ENVIRONMENT_ERRNOS",
    "TRACEBACK_ENV",
    "USER_ERRORS",
    "UsageError",
    "one_line",
    "run_cli",
]

#: Environment variable that makes :func:`run_cli` re-raise user errors (full traceback).
TRACEBACK_ENV = "GROMP_TRACEBACK"


class UsageError(ValueError):
    """A user error: a bad argument, an output that must not be overwritten, a refused resume.

    :func:`run_cli` prints it as one line and exits with status 2. It is a :class:`ValueError`,
    so library callers that catch ``ValueError`` keep working.
    """


# ---------------------------------------------------------------------- command errors

#: Exceptions :func:`run_cli` reports as user errors (one line, exit status 2).
USER_ERRORS: tuple[type[BaseException], ...] = (
    ValueError,  # UsageError, DatasetError and every validation error of the project
    FileNotFoundError,
    FileExistsError,
    IsADirectoryError,
    NotADirectoryError,
    PermissionError,
)


#: ``OSError`` numbers that are the user's environment, not a bug (read-only file system, disk
#: or quota full): reported as user errors too.
ENVIRONMENT_ERRNOS: frozenset[int] = frozenset(
    {errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.EACCES, errno.EPERM}
)


def one_line(message: object) -> str:
    """``message`` as one line (inner line breaks and runs of spaces collapsed)."""
    return " ".join(str(message).split())


def run_cli(
    main: Callable[[list[str] | None], Any],
    argv: list[str] | None = None,
    *,
    prog: str | None = None,
    interrupted: str | None = None,
) -> int:
    """Run a command's ``main(argv)`` and turn user errors into one line and exit status 2.

    Use as ``sys.exit(run_cli(main))`` in ``if __name__ == "__main__":`` and in console entry
    points. ``main`` returns an exit status (an ``int``) or anything else (status 0).

    * a user error (:data:`USER_ERRORS`: ``ValueError`` and its subclasses such as
      :class:`UsageError`, missing/existing files, permissions, and an ``OSError`` of
      :data:`ENVIRONMENT_ERRNOS` such as a read-only file system or a full disk) prints
      ``<prog>: error: <message>`` (one line) to stderr and returns 2;
    * ``KeyboardInterrupt`` prints ``<prog>: interrupted`` and returns 130;
    * ``SystemExit`` (e.g. from :mod:`argparse`) passes through;
    * any other exception is a bug and propagates with its traceback.

    With the environment variable ``GROMP_TRACEBACK=1`` user errors propagate too.

    Args:
        main: the command's ``main``.
        argv: arguments (default: ``sys.argv[1:]``, as ``main(None)`` reads them).
        prog: name used in messages (default: the script name).
        interrupted: what to add to the ``interrupted`` line (e.g. how to resume).
    """
    prog = prog or os.path.basename(sys.argv[0] or "gromp")
    debug = os.environ.get(TRACEBACK_ENV, "") not in ("", "0")
    try:
        status = main(argv)
    except KeyboardInterrupt:
        hint = f": {interrupted}" if interrupted else ""
        print(f"\n{prog}: interrupted{hint}", file=sys.stderr, flush=True)
        return 130
    except (*USER_ERRORS, OSError) as err:
        if debug or (
            isinstance(err, OSError)
            and not isinstance(err, USER_ERRORS)
            and err.errno not in ENVIRONMENT_ERRNOS
        ):
            raise
        msg = one_line(err)
        if isinstance(err, OSError) and err.filename is not None and str(err.filename) not in msg:
            msg = f"{err.filename}: {msg}"
        print(f"{prog}: error: {msg}", file=sys.stderr, flush=True)
        return 2
    return status if isinstance(status, int) and not isinstance(status, bool) else 0

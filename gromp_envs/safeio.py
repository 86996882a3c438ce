"""Compatibility home of the project's small I/O and CLI pieces, now split by concern.

* :mod:`gromp_envs.atomic_files`: atomic writes (files, ``.npz``, folders), :func:`read_json`,
  :func:`read_npz` / :func:`open_npz`, :func:`refuse_finished_output`;
* :mod:`gromp_envs.checked`: :func:`finite_float64`;
* :mod:`gromp_envs.cli_errors`: :class:`UsageError`, :func:`run_cli`, :func:`one_line`.

Every name stays importable from here; new code imports from the module that holds it.
"""

from __future__ import annotations

from gromp_envs.atomic_files import (
    atomic_dir,
    atomic_open,
    atomic_savez,
    atomic_write_bytes,
    atomic_write_json,
    check_replaceable_dir,
    open_npz,
    read_json,
    read_npz,
    refuse_finished_output,
)
from gromp_envs.checked import finite_float64
from gromp_envs.cli_errors import (
    ENVIRONMENT_ERRNOS,
    TRACEBACK_ENV,
    USER_ERRORS,
    UsageError,
    one_line,
    run_cli,
)

__all__ = [
    "ENVIRONMENT_ERRNOS",
    "TRACEBACK_ENV",
    "USER_ERRORS",
    "UsageError",
    "atomic_dir",
    "atomic_open",
    "atomic_savez",
    "atomic_write_bytes",
    "atomic_write_json",
    "check_replaceable_dir",
    "finite_float64",
    "one_line",
    "open_npz",
    "read_json",
    "read_npz",
    "refuse_finished_output",
    "run_cli",
]

"""Writing results that last: atomic file and folder writes, checked reads, finished outputs.

* :func:`atomic_write_bytes`, :func:`atomic_write_json`, :func:`atomic_savez` and the general
  :func:`atomic_open` write to a temporary file in the destination folder, ``fsync`` it and
  move it into place with :func:`os.replace`. A crash or a ``kill -9`` at any moment leaves
  either the old file or the new one, never half a file, and an interrupted save never destroys
  the file it was replacing. :func:`atomic_dir` does the same for a folder of files (a saved
  model).
* :func:`read_json` names the file (and what it is) when it is corrupt.
* :func:`refuse_finished_output` stops a command from writing into an output folder that
  already holds a finished result unless the user asked for ``--overwrite``.

Nothing here imports torch, MuJoCo or Minari.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import zipfile
import zlib
from collections.abc import Collection, Iterable, Iterator, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

from gromp_envs.cli_errors import UsageError

__all__ = [
    "atomic_dir",
    "atomic_open",
    "atomic_savez",
    "atomic_write_bytes",
    "atomic_write_json",
    "check_replaceable_dir",
    "open_npz",
    "read_json",
    "read_npz",
    "refuse_finished_output",
]

# ---------------------------------------------------------------------- atomic writes


def _current_umask() -> int:
    """The process umask, read without changing it where Linux allows (``/proc``)."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    umask = os.umask(0o022)  # import time: before any thread of ours creates files
    os.umask(umask)
    return umask


_UMASK = _current_umask()
#: Permission bits of atomically written files: what :func:`open` would create.
_DEFAULT_PERMISSIONS = 0o666 & ~_UMASK


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (best effort; not all file systems allow it)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_open(
    path: str | os.PathLike[str],
    mode: str = "wb",
    *,
    encoding: str | None = None,
    permissions: int | None = None,
) -> Iterator[IO[Any]]:
    """Open a temporary file next to ``path``; on a clean exit move it to ``path`` atomically.

    If the block raises (or the process dies), ``path`` is left as it was and the temporary
    file is removed (a killed process can leave a hidden ``.<name>.*.tmp`` behind, never a
    truncated ``path``)::

        with atomic_open(out / "model.pt") as f:
            torch.save(state, f)

    Args:
        path: destination file; its folder is created if needed.
        mode: ``"wb"`` (default) or ``"w"`` (text, UTF-8 unless ``encoding`` says otherwise).
        encoding: text encoding for ``mode="w"``.
        permissions: permission bits of the new file (default: what :func:`open` would
            create under the process umask).

    Yields:
        The open temporary file.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_open supports mode 'wb' or 'w', got {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        if mode == "w":
            f: IO[Any] = os.fdopen(fd, "w", encoding=encoding or "utf-8")
        else:
            f = os.fdopen(fd, "wb")
        with f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _DEFAULT_PERMISSIONS if permissions is None else permissions)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes, mode: int | None = None) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``.

    ``mode`` sets the file's permission bits (default: what :func:`open` would create).
    """
    with atomic_open(path, "wb", permissions=mode) as f:
        f.write(data)


def atomic_write_json(
    path: str | os.PathLike[str],
    obj: Any,
    mode: int | None = None,
    *,
    indent: int | None = 1,
    allow_nan: bool = True,
) -> None:
    """Atomically write ``obj`` as JSON (keys sorted; ``mode`` as in :func:`atomic_write_bytes`).

    ``allow_nan=False`` refuses NaN/inf (strict JSON) with a ``ValueError`` before anything is
    written.
    """
    data = json.dumps(obj, indent=indent, sort_keys=True, allow_nan=allow_nan)
    atomic_write_bytes(path, data.encode(), mode)


def atomic_savez(
    path: str | os.PathLike[str],
    arrays: Mapping[str, np.ndarray],
    *,
    uncompressed: bool | Collection[str] = False,
) -> None:
    """Atomically write ``arrays`` as an ``.npz`` that :func:`numpy.load` reads.

    Args:
        path: destination file.
        arrays: name -> array (no object arrays: nothing is pickled).
        uncompressed: arrays to store without compression: ``False`` deflates every array
            (what :func:`numpy.savez_compressed` writes), ``True`` none, or the names of those
            to store as they are (names not in ``arrays`` are ignored). Deflate costs about a
            second per 37 MB of speckled gel images and saves under a fifth of their size, so
            the in-hand frame files store the images raw and deflate the rest; files that are
            read back once and deleted (a collection's per-episode parts) store everything.

    The members carry a fixed time stamp, so the same arrays give the same bytes.
    """
    if uncompressed is False:
        raw: set[str] = set()
    elif uncompressed is True:
        raw = set(arrays)
    else:
        raw = set(uncompressed)
    with atomic_open(path, "wb") as f, zipfile.ZipFile(f, "w", allowZip64=True) as zf:
        for name, value in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_STORED if name in raw else zipfile.ZIP_DEFLATED
            with zf.open(info, "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)


def check_replaceable_dir(
    path: str | os.PathLike[str],
    format_name: str,
    files: Collection[str] = (),
    what: str = "checkpoint",
) -> None:
    """Refuse a destination that replacing whole (:func:`atomic_dir`) would destroy by mistake.

    ``path`` may be absent, an empty folder, or an earlier ``what``: a folder whose
    ``config.json`` names ``format_name`` as its ``"format"``, or whose entries are all among
    ``files`` and whose ``config.json`` is missing, unreadable or not a JSON object (a damaged
    checkpoint). Anything else - a file, a results folder, a home directory, a ``config.json``
    object of another format - is refused before any work is done or anything is deleted.

    Args:
        path: the folder a save would replace.
        format_name: the ``"format"`` value of the checkpoint's ``config.json``.
        files: the names a checkpoint of this kind holds.
        what: how to call the checkpoint in the message.

    Raises:
        FileExistsError: ``path`` is a file, or a non-empty folder that is not a ``what``;
            the message names the path, what it holds and what to do.
    """
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        return
    if not path.is_dir():
        raise FileExistsError(
            f"{str(path)!r} is a file, not a {what} folder; saving a {what} there would delete "
            "it - choose a new or empty folder"
        )
    entries = sorted(e.name for e in path.iterdir())
    if not entries:
        return
    try:
        meta = json.loads((path / "config.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):  # absent or corrupt: judged by the names alone
        meta = None
    if isinstance(meta, dict) and meta.get("format") == format_name:
        return
    if not isinstance(meta, dict) and set(entries) <= set(files):
        return  # a damaged checkpoint: its config unreadable or not an object
    shown = ", ".join(entries[:3]) + (f", ... ({len(entries)} entries)" if len(entries) > 3 else "")
    raise FileExistsError(
        f"{str(path)!r} holds {shown} and is not a {what} (no config.json with format "
        f"{format_name!r}); saving a {what} there would replace all of it - choose a new or "
        "empty folder"
    )


@contextlib.contextmanager
def atomic_dir(
    path: str | os.PathLike[str],
    format_name: str | None = None,
    files: Collection[str] = (),
    what: str = "checkpoint",
) -> Iterator[Path]:
    """Build a folder under a temporary name next to ``path``; on a clean exit put it in place.

    Yields the temporary folder to write into. On success an existing ``path`` is moved
    aside, the new folder renamed to ``path`` and the old one deleted; if the block raises,
    the temporary folder is deleted and ``path`` is left as it was. Readers therefore see the
    old complete folder or the new complete folder, never a mix (between the two renames, a
    matter of microseconds, ``path`` is briefly absent; a crash exactly then leaves the old
    folder as ``.<name>.old-*`` next to it)::

        with atomic_dir(out / "policy") as d:
            torch.save(weights, d / "model.pt")
            (d / "config.json").write_text(...)

    Args:
        path: the destination folder; its parent is created if needed.
        format_name: when given, ``path`` is first checked with :func:`check_replaceable_dir`
            (with ``files`` and ``what``), so that only an earlier checkpoint of this format is
            ever replaced; without it any existing ``path`` is replaced.
        files: the names a checkpoint of this kind holds (see :func:`check_replaceable_dir`).
        what: how to call the checkpoint in a refusal.

    Yields:
        The temporary folder (empty).

    Raises:
        FileExistsError: from :func:`check_replaceable_dir`, before anything is written.
    """
    import shutil

    path = Path(path)
    if format_name is not None:
        check_replaceable_dir(path, format_name, files, what)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"))
    try:
        yield tmp
        os.chmod(tmp, 0o777 & ~_UMASK)
        if path.exists():
            old = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.old-"))
            os.replace(path, old / path.name)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _fsync_dir(path.parent)


def read_json(path: str | os.PathLike[str], what: str = "JSON file", hint: str = "") -> Any:
    """Read a JSON file, naming it in the error if it is unreadable or corrupt.

    Args:
        path: the file.
        what: what the file is, for the message (``"sweep cell"``).
        hint: what to do about it, appended to the message (``"remove it to recompute"``).

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        ValueError: ``<path>: corrupt <what> (<parser message>)[; <hint>]`` for a file that is
            not valid UTF-8 JSON (truncated, edited, overwritten with other bytes).
    """
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        tail = f"; {hint}" if hint else ""
        raise ValueError(f"{path}: corrupt {what} ({err}){tail}") from None


@contextlib.contextmanager
def open_npz(path: str | os.PathLike[str], what: str = "npz file", hint: str = "") -> Iterator[Any]:
    """``np.load(path)`` of an ``.npz`` archive (read lazily), naming the file in a
    ``ValueError`` when it cannot be opened or an array in it cannot be read.

    Raises:
        FileNotFoundError: if ``path`` does not exist.
        ValueError: ``<path>: corrupt or truncated <what> (<error>)[; <hint>]`` for a file that
            is not a readable npz archive (cut, overwritten, another format, pickled objects).
    """
    tail = f"; {hint}" if hint else ""

    def refuse(err: BaseException) -> ValueError:
        return ValueError(
            f"{path}: corrupt or truncated {what} ({type(err).__name__}: {err}){tail}"
        )

    try:
        z = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as err:
        raise refuse(err) from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise ValueError(f"{path}: not an npz archive ({what}){tail}")
    try:
        yield z
    except (zipfile.BadZipFile, EOFError, zlib.error) as err:
        raise refuse(err) from None
    finally:
        z.close()


def read_npz(
    path: str | os.PathLike[str], what: str = "npz file", hint: str = ""
) -> dict[str, Any]:
    """Every array of an ``.npz`` archive (see :func:`open_npz` for the errors)."""
    with open_npz(path, what, hint) as z:
        return {k: z[k] for k in z.files}


# ---------------------------------------------------------------------- finished outputs


def refuse_finished_output(
    out: str | os.PathLike[str],
    markers: Iterable[str],
    *,
    overwrite: bool,
    option: str = "--overwrite",
    what: str = "output folder",
) -> bool:
    """Refuse to write into ``out`` if it already holds a finished result.

    A folder is *finished* when any of ``markers`` (paths relative to ``out``: the files a
    finished run writes last) exists in it.

    Args:
        out: the output folder (need not exist).
        markers: relative paths whose presence marks a finished result.
        overwrite: the user asked to replace a finished result.
        option: the flag to name in the message.
        what: how to call the folder in the message.

    Returns:
        Whether ``out`` holds a finished result (only ever ``True`` with ``overwrite``).

    Raises:
        UsageError: ``out`` is finished and ``overwrite`` is false (the message names the
            folder, the marker found and ``option``), or ``out`` exists and is not a folder.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{what} {str(out)!r} exists and is not a folder")
    found = [m for m in markers if (out / m).exists()]
    if found and not overwrite:
        raise UsageError(
            f"{what} {str(out)!r} already holds a finished result ({found[0]}); pass {option} "
            "to replace it or choose another folder"
        )
    return bool(found)

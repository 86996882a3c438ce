"""The task-manifold file: :meth:`TaskManifold.save` and :meth:`TaskManifold.load`.

:class:`ManifoldFileMethods` holds the persistence methods of
:class:`~gromp_policies.manifold.TaskManifold`, which inherits them. A manifold is stored as an
uncompressed ``.npz`` of plain arrays and strings, read back without pickle: the ``kind``
:data:`FILE_KIND`, the layout version :data:`FORMAT_VERSION`, the variant and the frame, the
fitted arrays, the projection mode with its tubes and the spin frame, the arrays of the
variant's own (a subclass adds them in ``_arrays``) and the metadata as JSON. ``load`` reads
every version in :data:`READABLE_VERSIONS`, returns an instance of the variant's class, and
refuses a file that is corrupt, foreign or implausible (a mean beyond :data:`MAX_REACH` of the
origin, a scale above :data:`MAX_SCALE`).
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from gromp_policies.manifold_inputs import variant_class
from gromp_policies.manifold_tube import Tube
from gromp_policies.manifold_variants import variant_names

if TYPE_CHECKING:
    from gromp_policies.manifold import TaskManifold

#: Version of the ``.npz`` layout written by :meth:`TaskManifold.save` (1: paper variant only;
#: 2: variants and frames; 3: projection mode, tube and spin axis).
FORMAT_VERSION = 3
#: Layout versions :meth:`TaskManifold.load` reads.
READABLE_VERSIONS = (1, 2, 3)
#: A loaded manifold whose mean lies farther than this from the world origin (metres) is refused.
MAX_REACH = 10.0
#: A loaded manifold with a twist scale above this (metres or radians) is refused.
MAX_SCALE = 10.0
#: Value of the ``kind`` entry identifying a task-manifold file.
FILE_KIND = "gromp.TaskManifold"

_ARRAY_KEYS = ("mean", "components", "singular_values", "scale", "twists")
_TUBE_KEYS = ("centres", "lower", "upper", "goal")


def _tube_options(raw: NDArray[Any] | None) -> tuple[int, float, float]:
    """``(bins, margin, quantile)`` of a tube file entry; a file written before the entry
    existed was fitted with the defaults of then (8 bins, margin 0.25, the full range)."""
    if raw is None:
        return (8, 0.25, 0.0)
    v = np.asarray(raw, dtype=np.float64).reshape(-1)
    if (
        v.shape != (3,)
        or not np.isfinite(v).all()
        or v[0] < 1
        or not float(v[0]).is_integer()
        or v[1] < 0
        or not 0 <= v[2] < 0.5
    ):
        raise ValueError(f"tube_options must be (bins >= 1, margin >= 0, 0 <= q < 0.5), got {v}")
    return (int(v[0]), float(v[1]), float(v[2]))


class ManifoldFileMethods:
    """The persistence methods of :class:`~gromp_policies.manifold.TaskManifold` (see the module
    docstring); not used on its own."""

    def _arrays(self) -> dict[str, NDArray[Any]]:
        """Array entries of the ``.npz`` file (besides kind, version, variant and frame)."""
        out = {k: getattr(self, k) for k in _ARRAY_KEYS} | {"episode_ends": self.episode_ends}
        out["projection"] = np.array(self.projection)
        out["spin_axis"] = np.zeros(0) if self.spin_axis is None else self.spin_frame
        if self.tube is not None:
            for i, t in enumerate(self.tube):
                for k in _TUBE_KEYS:
                    out[f"tube{i}_{k}"] = getattr(t, k)
            out["tube_options"] = np.array(self._tube_options, dtype=np.float64)
        from gromp_policies.manifold_fit import ManifoldFitMethods

        own = getattr(self, "_fit_options", None)
        if own and type(self)._options is ManifoldFitMethods._options:
            # a registered variant's own fit options, for a refit of the loaded manifold (the
            # built-in variants have none, or read them back from their arrays)
            out["variant_options"] = np.array(json.dumps(own, sort_keys=True))
        return out

    def digest(self) -> str:
        """16 hex digits of what :meth:`save` writes (variant, frame, metadata and every array),
        independent of where a file lies: two manifolds with one digest project alike. A result
        records it to name the manifold it projected on.

        Example:
            >>> from gromp_policies.manifold import TaskManifold
            >>> from gromp_policies.testing import make_synthetic_episodes
            >>> eps = make_synthetic_episodes(3, length=16)
            >>> TaskManifold.fit(eps).digest() == TaskManifold.fit(eps).digest()
            True
            >>> TaskManifold.fit(eps).digest() == TaskManifold.fit(eps[:2]).digest()
            False
        """
        h = hashlib.sha256(f"{self.variant}\0{self.frame}\0".encode())
        h.update(json.dumps(self.metadata, sort_keys=True, default=str).encode())
        for name, a in sorted(self._arrays().items()):
            a = np.ascontiguousarray(a)
            h.update(f"\0{name}:{a.dtype.str}:{a.shape}\0".encode())
            h.update(a.tobytes())
        return h.hexdigest()[:16]

    @staticmethod
    def _projection_kwargs(data: dict[str, NDArray[Any]]) -> dict[str, Any]:
        """``projection``, ``tube`` and ``spin_axis`` from file arrays (a version-1/2 file:
        hard projection, no spin axis)."""
        projection = str(data["projection"]) if "projection" in data else "hard"
        tube = None
        if projection == "tube":
            names = [f"tube{i}_{k}" for i in range(6) for k in _TUBE_KEYS]
            missing = [n for n in names if n not in data]
            if missing:
                raise KeyError(missing)
            tube = [
                Tube(**{k: data[f"tube{i}_{k}"] for k in _TUBE_KEYS}, n_lead=i) for i in range(6)
            ]
        axis = data.get("spin_axis")
        return {
            "projection": projection,
            "tube": tube,
            "spin_axis": None if axis is None or axis.size == 0 else axis,
        }

    @classmethod
    def _from_arrays(cls, data: dict[str, NDArray[Any]], variant: str, frame: str):
        missing = [k for k in _ARRAY_KEYS if k not in data]
        if missing:
            raise KeyError(missing)
        m = cls(
            **{k: data[k] for k in _ARRAY_KEYS},
            variant=variant,
            frame=frame,
            episode_ends=data.get("episode_ends"),
            **cls._projection_kwargs(data),
        )
        if m.tube is not None:
            m._tube_options = _tube_options(data.get("tube_options"))
        if "variant_options" in data:
            m._fit_options = json.loads(str(data["variant_options"]))
        return m

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the manifold to ``path`` as an uncompressed ``.npz`` (exact path, no suffix added).

        Layout (``format_version`` 3): ``kind`` (str ``"gromp.TaskManifold"``),
        ``format_version`` (int), ``variant`` and ``frame`` (str), ``mean`` (4, 4),
        ``components`` (6, 6), ``singular_values`` (6,), ``scale`` (2,), ``twists`` (N, 6),
        ``episode_ends`` (E,) int64, plus the variant's own arrays (``"phase"``:
        ``phase_components`` (K, 6, 6), ``phase_singular_values`` (K, 6), ``phase_centres``
        (K,), ``phase_edges`` (K - 1,), ``goal_radius`` ()), ``projection`` (str) and
        ``spin_axis``, with the tube projection ``tube{i}_*`` and ``tube_options``, and a
        registered variant's own fit options as JSON (``variant_options``). Version-1 and -2
        files (the paper variant and a hard projection; version 1: object frame, one
        trajectory) are still read.

        The file is written under a temporary name and renamed into place
        (:func:`gromp_envs.atomic_files.atomic_open`): an interrupted save leaves the previous file
        (or none), never a truncated one.
        """
        from gromp_envs.atomic_files import atomic_open

        with atomic_open(path, "wb") as f:
            np.savez(
                f,
                kind=np.array(FILE_KIND),
                format_version=np.array(FORMAT_VERSION),
                variant=np.array(self.variant),
                frame=np.array(self.frame),
                metadata=np.array(json.dumps(self.metadata, sort_keys=True)),
                **self._arrays(),
            )

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> TaskManifold:
        """Read a manifold written by :meth:`save` (any variant; the right class is returned).

        Raises:
            ValueError: if the file is not a readable ``.npz`` (corrupt/truncated), is not a
                task-manifold file, has an unsupported ``format_version``, misses an entry or
                holds inconsistent arrays.
            FileNotFoundError: if ``path`` does not exist.
        """
        try:
            # the file is opened here so that it is closed when numpy refuses it (np.load on a
            # path leaves the file open on a corrupt zip)
            with open(path, "rb") as fh:
                z = np.load(fh, allow_pickle=False)
                if not isinstance(z, np.lib.npyio.NpzFile):  # a bare .npy array
                    raise ValueError("an array file, not an .npz archive")
                with z:
                    data = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise
        except (zipfile.BadZipFile, OSError, EOFError, ValueError, KeyError) as e:
            raise ValueError(f"{path}: not a readable task-manifold .npz file ({e})") from e
        kind = data.get("kind")
        if kind is None or kind.shape != () or str(kind) != FILE_KIND:
            raise ValueError(f"{path}: not a task-manifold file (kind={kind!r})")
        version = data.get("format_version")
        if version is None or version.shape != () or int(version) not in READABLE_VERSIONS:
            raise ValueError(
                f"{path}: unsupported task-manifold format_version {version!r} "
                f"(this code reads versions {list(READABLE_VERSIONS)})"
            )
        variant, frame = "paper", "object"
        if int(version) >= 2:
            for name in ("variant", "frame"):
                if name not in data or data[name].shape != ():
                    raise ValueError(f"{path}: task-manifold file misses entries [{name!r}]")
            variant, frame = str(data["variant"]), str(data["frame"])
            if variant not in variant_names():
                raise ValueError(f"{path}: unknown manifold variant {variant!r}")
        klass = variant_class(variant)
        try:
            m = klass._from_arrays(data, variant, frame)
        except KeyError as e:
            raise ValueError(f"{path}: task-manifold file misses entries {e.args[0]}") from e
        except ValueError as e:
            raise ValueError(f"{path}: invalid task-manifold data: {e}") from e
        # Magnitudes: a manifold of a table-top task lies within metres of the origin and its
        # twists (scaled log coordinates) are bounded; anything else is a corrupt or foreign file.
        reach = float(np.linalg.norm(m.mean[:3, 3]))
        if reach > MAX_REACH:
            raise ValueError(
                f"{path}: implausible task manifold: its mean lies {reach:.3g} m from the world "
                f"origin (more than {MAX_REACH} m)"
            )
        if float(np.max(m.scale)) > MAX_SCALE:
            raise ValueError(
                f"{path}: implausible task manifold: scale {m.scale.tolist()} (more than "
                f"{MAX_SCALE} m or rad)"
            )
        if "metadata" in data:
            try:
                meta = json.loads(str(data["metadata"]))
            except json.JSONDecodeError as e:
                raise ValueError(f"{path}: task-manifold metadata is not JSON ({e})") from e
            if not isinstance(meta, dict):
                raise ValueError(f"{path}: task-manifold metadata must be a JSON object")
            m.metadata = meta
        return m

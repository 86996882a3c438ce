"""What an env rollout depends on, and how an env pickles.

:class:`EnvState` is the part of :class:`~gromp_envs.core.base.GrompEnv` that identifies and
copies its state: ``physics_digest`` (the fingerprint that datasets, cached rollouts and
results record) with :func:`source_digest` over the simulation's source files, and pickling by
constructor arguments plus the whole MuJoCo ``MjData`` (state and derived quantities), so a
copy continues bit-identically and renders the same frame.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import pickle
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

__all__ = ["JUDGE_VERSION", "EnvState", "source_digest"]

#: Version of the success judge (:meth:`~gromp_envs.core.base.GrompEnv.check_success`),
#: recorded with every result.
#: 1: the success primitive alone (it passed parts hovering aligned above the fixed part);
#: 2: the task's contact-phase precondition, then the primitive with a stroke of a few mm.
JUDGE_VERSION = 2


@functools.cache
def source_digest(task_module: str) -> str:
    """SHA-256 of the source files of ``gromp_envs.core``, ``gromp_envs.tactile``,
    ``gromp_envs.geometry``, ``gromp_envs.layout``, the assets and the module ``task_module``
    (what the simulated physics is made of; a task package contributes all its modules)."""
    import importlib

    root = Path(__file__).resolve().parents[1]
    files = sorted(
        [*(root / "core").glob("*.py"), *(root / "tactile").glob("*.py")]
        + [root / "geometry.py", root / "geometry_poses.py", root / "layout.py"]
        + sorted((root / "assets").rglob("*.xml"))
    )
    module = importlib.import_module(task_module)
    if getattr(module, "__file__", None):
        path = Path(module.__file__).resolve()
        if path.name == "__init__.py" or path.parent.parent == root / "tasks":
            files.extend(sorted(path.parent.glob("*.py")))  # a task package: all its modules
        else:
            files.append(path)
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


class EnvState:
    """Fingerprint and pickling of :class:`~gromp_envs.core.base.GrompEnv` (a mixin of it)."""

    @property
    def physics_digest(self) -> str:
        """Fingerprint (16 hex digits) of everything a rollout of this env depends on.

        A SHA-256 over the compiled MuJoCo model (geometry, masses, contact and solver
        parameters, as serialised by ``mj_saveModel``), the configuration in effect other than
        rendering (tactile mode, control period, grip force, gains, reset spread, task sizes,
        ...), the gel parameters, the judge version and the source code of the simulation packages
        (``gromp_envs.core``, ``gromp_envs.tactile``, the assets, the task module). Datasets, cached
        rollouts and benchmark results record it, so that data simulated by other physics (an
        upgraded package, another chamfer) is refused instead of silently mixed: the env id
        alone (``-v0``) does not change with every revision of the simulation.
        """
        if self._physics_digest is None:
            h = hashlib.sha256()
            buf = np.zeros(mujoco.mj_sizeModel(self.model), dtype=np.uint8)
            moved = self._fixture_id >= 0 and self._fixture_offset_active()
            if moved:  # the nominal model, not this episode's fixture offset
                saved = self._set_fixture(*self._fixture_nominal)
            mujoco.mj_saveModel(self.model, None, buf)
            if moved:
                self._set_fixture(*saved)
            h.update(buf.tobytes())
            h.update(repr((self._effective_config(), JUDGE_VERSION)).encode())
            h.update(source_digest(type(self).__module__).encode())
            self._physics_digest = h.hexdigest()[:16]
        return self._physics_digest

    def _effective_config(self) -> dict[str, Any]:
        """The env's configuration as it is in effect (defaults resolved), rendering aside."""
        simple = (int, float, str, bool, tuple, type(None))
        config = {
            k: v
            for k, v in sorted(vars(self).items())
            if not k.startswith(("_", "render_"))
            and k != "spec"
            and (isinstance(v, simple) or dataclasses.is_dataclass(v))
        }
        config.update({k: getattr(self, k) for k in self.start_spread_keys})
        config["tactile_params"] = getattr(self.tactile, "params", None)
        return config

    def __getstate__(self) -> dict[str, Any]:
        hook = getattr(self.tactile, "frame_hook", None)
        if hook is not None:  # re-attached to the restored episode on load
            self.tactile.frame_hook = None
        try:
            sensor = pickle.dumps(self.tactile)
        except Exception:  # sensors holding unpicklable resources are re-referenced on load
            sensor = None
        finally:
            if hook is not None:
                self.tactile.frame_hook = hook
        fixture = None
        if self._fixture_id >= 0:
            fixture = (
                self.model.body_pos[self._fixture_id].copy(),
                self.model.body_quat[self._fixture_id].copy(),
            )
        return {
            "init_args": self._init_args,
            # the whole MjData, derived quantities included (body and geom poses, contacts),
            # so that a copy renders and reads out what the original does before its next step
            "data": self.data,
            "target": self._target,
            "np_random": self._np_random,
            "np_random_seed": getattr(self, "_np_random_seed", None),
            "last_success": self._last_success,
            "physics_error": self._physics_error,
            "sensor": sensor,
            "realism_episode": self._episode,
            "realism_rng": self._realism_rng,
            "fixture": fixture,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        args, kwargs = state["init_args"]
        self._init_args = (args, kwargs)
        self.__init__(*args, **kwargs)
        if state.get("fixture") is not None:
            self._set_fixture(*state["fixture"])
            if self._fixture_offset_active():
                self._fixture_moved()
        if "data" in state:
            mujoco.mj_copyData(self.data, self.model, state["data"])
        else:  # pickled before the whole MjData was kept: the integration state
            mujoco.mj_setState(
                self.model, self.data, state["physics_state"], mujoco.mjtState.mjSTATE_INTEGRATION
            )
            mujoco.mj_forward(self.model, self.data)
        self._physics_error = state.get("physics_error")
        self._target = state["target"]
        self._np_random = state["np_random"]
        if state["np_random_seed"] is not None:
            self._np_random_seed = state["np_random_seed"]
        self._last_success = state["last_success"]
        self._episode = state.get("realism_episode")
        self._realism_rng = state.get("realism_rng")
        if state["sensor"] is not None:
            self.tactile = pickle.loads(state["sensor"])
        if self._episode is not None and self.realism.corrupts_frames:
            self.tactile.frame_hook = self._episode.corrupt_frame
        if state["sensor"] is None:
            self.tactile.reset(self.data)

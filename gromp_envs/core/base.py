"""Base class of the GrOMP assembly environments (a floating gel-pad gripper holding an object).

HOOK API STABLE

:class:`GrompEnv` owns everything the four tasks share: MJCF loading and compilation, the
Cartesian impedance controller and force-closing gripper, the handoff reset, action validation,
observations, ``info``, the tactile sensor, physics-error handling, rendering and pickling.
A task is a small subclass that sets a few class attributes and overrides a few hooks, in the
style of Gymnasium's ``MujocoEnv`` and robosuite.

Class attributes a task sets
----------------------------
``model_file`` (str)
    Task MJCF relative to ``gromp_envs/assets`` (it ``<include>``-s ``../common/scene.xml`` and
    ``../common/gripper.xml`` and defines the fixed part, the free body ``object`` and a camera).
``object_width`` (float, m)
    Width of the object between the pads (along tool x); the fingers start at half of it.
``workspace_low`` / ``workspace_high`` (3-tuples, m)
    Box the commanded tool position is clipped to (also the ``proprio``-position action bounds).
``default_grip_force`` (float, N), ``render_camera`` (str), ``lost_distance`` (float, m),
``settle_time`` (float, s).

Override hooks (all optional unless marked)
-------------------------------------------
``_build_task(spec: mujoco.MjSpec) -> None``
    Edit the loaded spec before compilation (add parameterised geoms, set sizes).
``_init_task() -> None``
    Called once after compilation; cache ids (``self.model``, ``self.data``, ``self.physics``
    exist).
``reset_task() -> None``
    Task randomisation at every reset, after ``mj_resetData`` and before the grasp is placed
    (use ``self.np_random``).
``_sample_tool_pose() -> (4, 4)``  **required**
    Initial commanded/actual tool pose ``T_st`` of the handoff (use ``self.np_random``).
``_sample_inhand_se2() -> (3,)``
    Initial in-hand pose ``(y, z, theta)``; default ``self.inhand_nominal +`` uniform noise in
    ``+-self.inhand_range``.
``_success_precondition() -> bool``
    The task's contact-phase precondition on the current state (peg tip inside the mouth, USB
    shell engaged, cover on its rails near its seat, nut on the thread): cheap, geometric,
    part of the judge; only when it holds is the success primitive run.
``_success_primitive(physics: Physics, controller: HandController) -> bool``  **required**
    The paper's success test (release-and-fall, lift test, straight insertion ...), run on a
    scratch copy of the state by :meth:`check_success`; it may step the physics freely.
``_before_step(target: (4, 4)) -> None``
    Called once per :meth:`step` with the validated commanded tool pose, before the controller
    receives it (after a physics error, not at all); default: nothing.
``_after_step() -> None``
    Called once per :meth:`step` after the substeps and the sensor update, before the judge,
    the reward and the observation: advance task state that follows the physics (the nut's
    thread tracker); default: nothing.
``_check_success() -> bool``
    Per-step success; default :meth:`check_success`, the one judge (task state belongs in
    :meth:`_after_step`, not here).
``_object_lost() -> bool``
    Whether the object left the grasp (terminates); default: no pad touches the object or it is
    farther than ``lost_distance`` from the pinch centre.
``_dense_reward_terms(success: bool) -> dict[str, float]``
    Components ``reward_*`` summed into the reward when ``dense_reward=True``.
``_get_rew(success: bool) -> tuple[float, dict[str, float]]``
    Reward and its logged components; default sparse ``1.0`` on success (or the dense sum).
``_get_obs() -> dict`` / ``_get_info(success: bool) -> dict`` / ``_task_info() -> dict``
    Observation and info builders; ``_task_info`` adds task-specific info keys.
``_after_reset() -> None``
    Called at the end of :meth:`reset`, after the grasp settled and the sensor was reset.

Helpers for hooks
-----------------
``self._simulate(nstep, data=None) -> str | None``
    Step ``data`` (default the env's) ``nstep`` substeps; returns a physics-error message or
    ``None``.
``self._simulate_until(data, done, max_steps, chunk=50) -> str | None``
    Step in chunks until ``done(data)`` is true or ``max_steps`` ran (for success primitives).
``self.check_success()``
    Public: *the* judge: the precondition on the current state, then the success primitive on a
    scratch copy of the state (the env state is untouched).

Pickling: an env pickles by its constructor arguments plus the full MuJoCo integration state,
the commanded pose and the RNG, so a copy continues bit-identically; a tactile sensor that cannot
be pickled (e.g. one holding an OpenCV flow object) is rebuilt and reset on the restored state.

Frames: at a zero in-hand offset the object's body frame coincides with the tool frame, so
``T_to = inhand_se2_to_matrix((y, z, theta))`` at the handoff; a task defines its ``object``
body frame accordingly (x = normal of the held faces, z = along the fingers). ``reset`` accepts
``options={"T_st": (4, 4), "inhand_se2": (3,)}`` to fix the handoff (scripted tests, experts).

Collisions: the gel pads have ``contype=2, conaffinity=1`` so they touch every default geom;
convex pieces of an object that can never reach the pads may use ``contype=4, conaffinity=1`` to
skip redundant pad contacts (the peg does this for two of its three boxes). An object made of
many coplanar pieces under the pads instead gives the pads one hull geom of its held faces with
``contype=0, conaffinity=2`` (pads only, massless) and its pieces ``contype=4`` (the USB
receptacle and the battery cover): one contact patch per pad, far fewer constraint rows.
``object_width`` may also be a property when it follows a constructor keyword.

Named read-outs go through ``self.physics`` (:class:`gromp_envs.core.physics.Physics`):
``tool_pose()``, ``object_pose()``, ``inhand_pose()``, ``finger_contacts()``, ...

Size: one class, the base env: the Gymnasium API, the hook contract, the judge and the reset
spread that every task relies on.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import numbers
import os
import pickle
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from numpy.typing import NDArray

from gromp_envs.checked import finite_float64
from gromp_envs.core.controller import (
    HandController,
    ImpedanceGains,
    apply_gains,
    apply_twist_increment,
    clip_position,
    set_grip_range,
)
from gromp_envs.core.mjcf import load_spec
from gromp_envs.core.physics import Physics, quat_from_matrix
from gromp_envs.core.realism import (
    REALISM_KEYS,
    Realism,
    RealismEpisode,
    episode_generator,
    realism_generator,
    resolve_realism,
)
from gromp_envs.core.rendering import OffscreenRenderer
from gromp_envs.core.sensing import IMAGE_SHAPE, SHEAR_SHAPE, make_tactile_sensor
from gromp_envs.geometry import inhand_se2_to_matrix, matrix_to_inhand_se2, pose9_to_matrix_single

#: MuJoCo warnings that mean the physics state is no longer trustworthy.
PHYSICS_ERROR_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_CONTACTFULL,
    mujoco.mjtWarning.mjWARN_CNSTRFULL,
)
#: Accepted ``action_mode`` values.
ACTION_MODES = ("absolute", "delta")
#: Largest physics timestep accepted (s).
MAX_TIMESTEP = 0.002
#: Reset-option checks: tolerance of a rigid ``T_st`` (orthonormality, bottom row), the deepest
#: initial interpenetration accepted (m) and the widest gap between a pad and the object (m).
RIGID_TOL = 1e-6
MAX_INITIAL_PENETRATION = 0.001
MAX_PAD_GAP = 0.0005
#: Version of the success judge (:meth:`GrompEnv.check_success`), recorded with every result.
#: 1: the success primitive alone (it passed parts hovering aligned above the fixed part);
#: 2: the task's contact-phase precondition, then the primitive with a stroke of a few mm.
JUDGE_VERSION = 2


def _real(name: str, value: Any) -> float:
    """``value`` as a float, checked to be a real number (not a bool or a string)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    return float(value)


def _positive(name: str, value: Any) -> float:
    """``value`` as a float, checked to be a real number (not a bool), finite and > 0."""
    value = _real(name, value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value}")
    return value


def _flag(name: str, value: Any) -> bool:
    """``value`` checked to be a bool (Python or NumPy): ``"no"`` or ``0`` are refused."""
    if not isinstance(value, bool | np.bool_):
        raise TypeError(f"{name} must be a bool, got {type(value).__name__} {value!r}")
    return bool(value)


def _size(name: str, value: Any) -> int:
    """``value`` checked to be a positive integer (not a bool)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an int, got {type(value).__name__} {value!r}")
    if value <= 0:
        raise ValueError(f"{name} must be a positive number of pixels, got {value}")
    return int(value)


def _display_available() -> bool:
    """Whether a window can plausibly be opened (a display on Linux; always elsewhere)."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


@functools.cache
def _source_digest(task_module: str) -> str:
    """SHA-256 of the source files of ``gromp_envs.core``, ``gromp_envs.tactile``,
    ``gromp_envs.geometry``, ``gromp_envs.layout``, the assets and the module ``task_module``
    (what the simulated physics is made of; a task package contributes all its modules)."""
    import importlib

    root = Path(__file__).resolve().parents[1]
    files = sorted(
        [*(root / "core").glob("*.py"), *(root / "tactile").glob("*.py")]
        + [root / "geometry.py", root / "layout.py"]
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


def _spread_value(name: str, value: Any, default: Any) -> float | tuple[float, ...]:
    """``value`` checked against the form of the class default ``default`` of spread ``name``."""
    if isinstance(default, tuple):
        try:
            vals = tuple(float(v) for v in value)
        except TypeError:
            raise ValueError(f"{name} must be a sequence of {len(default)} numbers") from None
        if len(vals) != len(default) or not all(math.isfinite(v) for v in vals):
            raise ValueError(f"{name} must be {len(default)} finite numbers, got {value!r}")
        if len(default) == 2:
            if vals[0] > vals[1]:
                raise ValueError(f"{name} must be an interval (low <= high), got {value!r}")
        elif min(vals) < 0:
            raise ValueError(f"{name} must be non-negative half-widths, got {value!r}")
        return vals
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a finite half-width >= 0, got {value!r}")
    return float(value)


class GrompEnv(gym.Env[dict[str, np.ndarray], np.ndarray]):
    """Shared machinery of the GrOMP tasks; see the module docstring for the hook API.

    Args:
        render_mode: ``None``, ``"rgb_array"`` (:meth:`render` returns frames; headless: the
            GL backend is ``MUJOCO_GL`` if set, else egl, then osmesa, see
            :mod:`gromp_envs.core.rendering`) or ``"human"`` (MuJoCo's passive viewer window,
            updated at every reset and step; needs a display, else ``RuntimeError``).
        action_mode: ``"absolute"``: action = commanded tool pose ``T_st`` as pose9 ``(9,)``;
            ``"delta"``: action = twist increment ``[omega, v]`` in ``[-1, 1]^6`` scaled by
            ``delta_rot_scale`` (rad) and ``delta_pos_scale`` (m) and applied, in world axes, to
            the previous command.
        tactile: Tactile pipeline of the sensor: ``"flow"`` (optical flow on rendered gel
            images, as the paper) or ``"direct"`` (displacement field straight from the gel model).
        obs_tactile_rgb: Add the raw gel images ``"tactile_rgb"`` to the observation.
        control_dt: Control period (s); each step runs ``control_dt / timestep`` substeps.
        timestep: Physics timestep (s), at most 2 ms.
        grip_force: Squeezing force per pad (N); ``None`` uses the task default.
        gains: Impedance gains; individual ``stiffness_*`` / ``damping_*`` keywords override them.
        stiffness_trans: Translational stiffness (N/m).
        stiffness_rot: Rotational stiffness (N m/rad).
        damping_trans: Translational damping (N s/m).
        damping_rot: Rotational damping (N m s/rad).
        dense_reward: Use the task's shaped reward (``reward_*`` components in ``info``).
        delta_rot_scale: Rotation (rad) of a unit ``omega`` delta action.
        delta_pos_scale: Translation (m) of a unit ``v`` delta action.
        render_width: Width of rendered frames (px, positive int).
        render_height: Height of rendered frames (px, positive int).
        render_camera: Camera of :meth:`render`: a camera name of the model (each task's
            docstring lists its cameras; every task also has the gripper's ``"wrist_cam"``),
            a camera id, or ``-1`` for MuJoCo's free camera; ``None`` uses the task default
            (the class attribute ``render_camera``).
        realism: The realism rung: ``"ideal"`` (default: every imperfection off, the
            simulation as it is), ``"lab"`` or ``"field"`` (:data:`gromp_envs.core.realism.RUNGS`),
            or a :class:`~gromp_envs.core.realism.Realism`. The imperfection keywords
            (``proprio_bias_pos``, ``latency``, ``fixture_pos``, ``tactile_dropout``, ... all of
            :data:`~gromp_envs.core.realism.REALISM_KEYS`, units and typical values in
            :mod:`gromp_envs.core.realism`) override the rung's values one by one.
        **start_spread: Reset spread of the task, one keyword per name in
            ``start_spread_keys`` (e.g. ``start_xy_range=0.004``, ``start_yaw_range=0.05``,
            ``inhand_range=(0.001, 0.001, 0.02)``); each overrides the class attribute of the
            same name for this env. Scalars are half-widths (>= 0), pairs ``(low, high)``
            intervals, ``inhand_range`` three half-widths ``(y, z, theta)``. The task docstring
            lists its keys and defaults.
    """

    #: ``autoreset_mode``: Gymnasium 1.x's default, which ``gym.make_vec`` (sync and async) uses
    #: unless ``vector_kwargs={"autoreset_mode": ...}`` asks for another.
    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["rgb_array", "human"],
        "render_fps": 10,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    # ---- task class attributes -------------------------------------------------------------
    model_file: ClassVar[str] = ""
    object_width: ClassVar[float] = 0.02
    workspace_low: ClassVar[tuple[float, float, float]] = (-0.15, -0.15, 0.0)
    workspace_high: ClassVar[tuple[float, float, float]] = (0.15, 0.15, 0.3)
    default_grip_force: ClassVar[float] = 10.0
    #: Default camera of :meth:`render`; the ``render_camera`` keyword sets it per instance.
    render_camera: str | int = "task_cam"
    lost_distance: ClassVar[float] = 0.04
    settle_time: ClassVar[float] = 0.2
    #: Nominal in-hand pose (y, z, theta) and the half-width of its uniform reset noise.
    inhand_nominal: ClassVar[tuple[float, float, float]] = (0.0, 0.0, 0.0)
    inhand_range: ClassVar[tuple[float, float, float]] = (0.0, 0.0, 0.0)
    #: Class attributes that set the reset spread; each is also a constructor keyword.
    start_spread_keys: ClassVar[tuple[str, ...]] = ("inhand_range",)
    #: Duration of the success primitive's simulation (s).
    primitive_time: ClassVar[float] = 0.5
    #: Body of the fixed part (static, a child of the world): the realism ladder offsets it
    #: (``fixture_pos``, ``fixture_rot``) and times the disturbance pulse from the first contact
    #: with it. ``None``: the task has none (those keywords are refused).
    fixture_body: ClassVar[str | None] = None

    def __new__(cls, *args: Any, **kwargs: Any) -> GrompEnv:
        obj = super().__new__(cls)
        # remembered for pickling: the env is rebuilt from its constructor arguments
        obj._init_args = (args, dict(kwargs))
        return obj

    def __init__(
        self,
        *,
        render_mode: str | None = None,
        action_mode: str = "absolute",
        tactile: str = "flow",
        obs_tactile_rgb: bool = False,
        control_dt: float = 0.1,
        timestep: float = 0.001,
        grip_force: float | None = None,
        gains: ImpedanceGains | None = None,
        stiffness_trans: float | None = None,
        stiffness_rot: float | None = None,
        damping_trans: float | None = None,
        damping_rot: float | None = None,
        dense_reward: bool = False,
        delta_rot_scale: float = 0.05,
        delta_pos_scale: float = 0.01,
        render_width: int = 320,
        render_height: int = 240,
        render_camera: str | int | None = None,
        realism: str | Realism = "ideal",
        **start_spread: Any,
    ) -> None:
        if not self.model_file:
            raise TypeError(f"{type(self).__name__} must set the class attribute model_file")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        if render_mode == "human" and not _display_available():
            raise RuntimeError(
                "render_mode='human' opens MuJoCo's viewer window and needs a display (DISPLAY "
                "or WAYLAND_DISPLAY is unset); use render_mode='rgb_array' to get frames "
                "headless, or run under a display (e.g. xvfb-run)"
            )
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        self.render_mode = render_mode
        self.action_mode = action_mode
        self.tactile_mode = tactile
        self.obs_tactile_rgb = _flag("obs_tactile_rgb", obs_tactile_rgb)
        self.dense_reward = _flag("dense_reward", dense_reward)
        timestep = _positive("timestep", timestep)
        if timestep > MAX_TIMESTEP:
            raise ValueError(f"timestep must be <= {MAX_TIMESTEP} s, got {timestep}")
        control_dt = _positive("control_dt", control_dt)
        # An instance lists the render modes it can do here: "human" only with a display (so
        # tools that try every listed mode, like Gymnasium's check_env, work headless).
        modes = [m for m in self.metadata["render_modes"] if m != "human" or _display_available()]
        self.metadata = {
            **self.metadata,
            "render_modes": modes,
            "render_fps": max(1, round(1.0 / control_dt)),
        }
        n_sub = control_dt / timestep
        if abs(n_sub - round(n_sub)) > 1e-6 or round(n_sub) < 1:
            raise ValueError(
                f"control_dt ({control_dt}) must be a positive multiple of timestep ({timestep})"
            )
        self.n_substeps = int(round(n_sub))
        self.control_dt = control_dt
        self.grip_force = _positive(
            "grip_force", self.default_grip_force if grip_force is None else grip_force
        )
        base_gains = ImpedanceGains() if gains is None else gains
        if not isinstance(base_gains, ImpedanceGains):
            raise TypeError(f"gains must be an ImpedanceGains, got {type(gains).__name__}")
        overrides = {
            k: _real(k, v)
            for k, v in (
                ("stiffness_trans", stiffness_trans),
                ("stiffness_rot", stiffness_rot),
                ("damping_trans", damping_trans),
                ("damping_rot", damping_rot),
            )
            if v is not None
        }
        self.gains = dataclasses.replace(base_gains, **overrides) if overrides else base_gains
        self.delta_rot_scale = _positive("delta_rot_scale", delta_rot_scale)
        self.delta_pos_scale = _positive("delta_pos_scale", delta_pos_scale)
        self.render_width = _size("render_width", render_width)
        self.render_height = _size("render_height", render_height)
        self._ws_low = np.asarray(self.workspace_low, dtype=np.float64)
        self._ws_high = np.asarray(self.workspace_high, dtype=np.float64)
        overrides = {k: start_spread.pop(k) for k in list(start_spread) if k in REALISM_KEYS}
        self.realism_name, self.realism = resolve_realism(realism, overrides)
        if self.realism.compliance > 0:
            self.gains = dataclasses.replace(
                self.gains,
                stiffness_trans=self.realism.effective_stiffness(self.gains.stiffness_trans),
            )
        self._set_start_spread(start_spread)

        # ---- model ----
        spec = self._load_model()
        spec.option.timestep = timestep
        apply_gains(spec, self.gains)
        set_grip_range(spec, max(60.0, 2.0 * self.grip_force))
        vis = spec.visual.global_
        vis.offwidth = max(int(vis.offwidth), self.render_width)
        vis.offheight = max(int(vis.offheight), self.render_height)
        self.model: mujoco.MjModel = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.physics = Physics(self.model, self.data)
        self.controller = HandController(self.model)
        self.tactile = make_tactile_sensor(
            self.model, mode=tactile, render_images=self.obs_tactile_rgb
        )
        self._scratch = mujoco.MjData(self.model)
        self.render_camera = self._check_camera(
            type(self).render_camera if render_camera is None else render_camera
        )
        self._physics_digest: str | None = None
        self._renderer: OffscreenRenderer | None = None
        self._viewer: Any = None
        self._target = np.eye(4)
        self._last_success = False
        self._warn_ids = [int(w) for w in PHYSICS_ERROR_WARNINGS]
        self._physics_error: str | None = None
        self._episode: RealismEpisode | None = None
        self._realism_rng: np.random.Generator | None = None
        self._init_task()
        self._fixture_id = -1
        if self.fixture_body is not None:
            self._fixture_id = int(self.model.body(self.fixture_body).id)
            self._fixture_nominal = (
                self.model.body_pos[self._fixture_id].copy(),
                self.model.body_quat[self._fixture_id].copy(),
            )
        if (self.realism.moves_fixture or self.realism.pushes) and self._fixture_id < 0:
            raise ValueError(
                f"{type(self).__name__} names no fixture_body, so fixture_pos / fixture_rot / "
                "push_* cannot be used with it"
            )

        # ---- spaces ----
        if self.action_mode == "absolute":
            low = np.concatenate([self._ws_low, -np.ones(6)]).astype(np.float32)
            high = np.concatenate([self._ws_high, np.ones(6)]).astype(np.float32)
            self.action_space = spaces.Box(low=low, high=high, dtype=np.float32)
        else:
            self.action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
        obs_spaces: dict[str, spaces.Space] = {
            "proprio": spaces.Box(-np.inf, np.inf, shape=(9,), dtype=np.float32),
            "shear": spaces.Box(-np.inf, np.inf, shape=SHEAR_SHAPE, dtype=np.float32),
        }
        if self.obs_tactile_rgb:
            obs_spaces["tactile_rgb"] = spaces.Box(0, 255, shape=IMAGE_SHAPE, dtype=np.uint8)
        self.observation_space = spaces.Dict(obs_spaces)

    # ======================================================================== hooks
    def _load_model(self) -> mujoco.MjSpec:
        """Load ``model_file`` into a spec and let the task edit it (``_build_task``)."""
        spec = load_spec(self.model_file)
        self._build_task(spec)
        return spec

    def _build_task(self, spec: mujoco.MjSpec) -> None:
        """Hook: edit the task spec before compilation (default: nothing)."""

    def _init_task(self) -> None:
        """Hook: called once after compilation to cache task ids (default: nothing)."""

    def reset_task(self) -> None:
        """Hook: task randomisation at reset, before the grasp is placed (default: nothing)."""

    def _sample_tool_pose(self) -> NDArray[np.float64]:
        """Hook (required): initial tool pose ``T_st`` (4x4) of the handoff."""
        raise NotImplementedError

    def _sample_inhand_se2(self) -> NDArray[np.float64]:
        """Hook: initial in-hand pose ``(y, z, theta)``; default nominal + uniform noise."""
        rng = np.asarray(self.inhand_range, dtype=np.float64)
        return np.asarray(self.inhand_nominal, dtype=np.float64) + self.np_random.uniform(-rng, rng)

    def _success_precondition(self) -> bool:
        """Hook: the contact-phase precondition of the judge on the current state.

        Every task overrides it: a part that never reached the contact phase (hovering aligned
        above the fixed part, stopped short of it) must be judged a failure whatever the
        primitive would do from there. The default (no precondition) exists only for toy
        subclasses in tests.
        """
        return True

    def _success_primitive(self, physics: Physics, controller: HandController) -> bool:
        """Hook (required): the task's success test, run on a scratch copy of the state."""
        raise NotImplementedError

    def _before_step(self, target: NDArray[np.float64]) -> None:
        """Hook: the step's validated commanded tool pose, before the controller gets it."""

    def _after_step(self) -> None:
        """Hook: after the step's substeps and sensor update, before judge, reward and
        observation (advance task state that follows the physics)."""

    def _check_success(self) -> bool:
        """Hook: per-step success (default: :meth:`check_success`, the one judge)."""
        return self.check_success()

    def _object_lost(self) -> bool:
        """Hook: whether the object left the grasp (terminates the episode)."""
        if self.physics.pads_touching_object() == 0:
            return True
        return self.physics.object_distance() > self.lost_distance

    def _dense_reward_terms(self, success: bool) -> dict[str, float]:
        """Hook: shaped reward components (keys ``reward_*``); default success only."""
        return {"reward_success": float(success)}

    def _get_rew(self, success: bool) -> tuple[float, dict[str, float]]:
        """Hook: reward and its components (sparse 1 on success unless ``dense_reward``)."""
        if not self.dense_reward:
            return float(success), {}
        terms = self._dense_reward_terms(success)
        return float(sum(terms.values())), terms

    def _task_info(self) -> dict[str, Any]:
        """Hook: task-specific ``info`` entries (default: none)."""
        return {}

    def _after_reset(self) -> None:
        """Hook: end of :meth:`reset`, after settling and the sensor reset (default: nothing)."""

    def _fixture_moved(self) -> None:
        """Hook: the fixed part's pose in the model changed (the realism ladder's per-episode
        offset, or its undoing): refresh what the task cached from it. Default: run
        :meth:`_init_task` again (every built-in task caches fixture poses there)."""
        self._init_task()

    def _get_obs(self) -> dict[str, np.ndarray]:
        """Hook: observation dict (proprio = measured tool pose9, shear, optional images)."""
        T_st = self.physics.tool_pose()
        shear = self.tactile.shear
        ep = self._episode
        if ep is not None:  # the robot's own report and the sensor's imperfections
            T_st = ep.report(T_st)
            if ep.realism.corrupts_shear:
                shear = ep.corrupt_shear(shear)
        obs = {
            "proprio": np.concatenate([T_st[:3, 3], T_st[:3, 0], T_st[:3, 1]]).astype(np.float32),
            "shear": np.array(shear, dtype=np.float32, copy=True),
        }
        if self.obs_tactile_rgb:
            obs["tactile_rgb"] = np.asarray(self.tactile.images(), dtype=np.uint8)
        return obs

    def _get_info(self, success: bool) -> dict[str, Any]:
        """Hook: ``info`` with the ground-truth frames, in-hand pose and success flag."""
        T_st = self.physics.tool_pose()
        T_so = self.physics.object_pose()
        R = T_st[:3, :3]
        T_to = np.eye(4)
        T_to[:3, :3] = R.T @ T_so[:3, :3]
        T_to[:3, 3] = R.T @ (T_so[:3, 3] - T_st[:3, 3])
        info: dict[str, Any] = {
            "T_st": T_st,
            "T_so": T_so,
            "T_to": T_to,
            "inhand_se2": matrix_to_inhand_se2(T_to),
            "is_success": bool(success),
        }
        info.update(self._task_info())
        return info

    # ==================================================================== public API
    @property
    def dt(self) -> float:
        """Control period in seconds."""
        return self.control_dt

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
            h.update(_source_digest(type(self).__module__).encode())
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

    @property
    def target_pose(self) -> NDArray[np.float64]:
        """The commanded tool pose ``T_st`` (4x4) of the last step or reset (in the robot's
        frame: the world's at ``realism="ideal"``)."""
        return self._target.copy()

    def robot_pose(self, T_world: NDArray[np.float64]) -> NDArray[np.float64]:
        """A world pose in the robot's frame, the frame of ``obs["proprio"]`` and of absolute
        actions: ``T_world`` itself unless a calibration bias (``proprio_bias_*``) is set.
        Privileged (the privileged experts command through it)."""
        return T_world if self._episode is None else self._episode.to_robot(T_world)

    @property
    def realism_episode(self) -> RealismEpisode | None:
        """This episode's realism draws (bias, fixture offset, pulse), ``None`` at ideal."""
        return self._episode

    def check_success(self) -> bool:
        """The task's success judge (:data:`JUDGE_VERSION`) on the current state.

        First the task's contact-phase precondition (:meth:`_success_precondition`, e.g. the peg
        tip inside the mouth); only if it holds, the paper's success primitive (release-and-fall,
        lift test, a short straight insertion or slide) runs on a scratch copy of the state.
        Every caller uses this one test: the step loop (``info["is_success"]``), benchmarks
        after the policy horizon, and the GrOMP bandit's reward. The environment's own state is
        not modified, so callers can still inspect or render the final state.
        """
        if not self._success_precondition():
            return False
        mujoco.mj_copyData(self._scratch, self.model, self.data)
        self._scratch.xfrc_applied[:] = 0.0  # the judge runs without a disturbance pulse
        physics = Physics(self.model, self._scratch)
        return bool(self._success_primitive(physics, self.controller))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Handoff reset: object in the grasp with a random in-hand offset, hand near the part.

        Args:
            seed: Seed of ``self.np_random``.
            options: Optional overrides: ``"T_st"`` (4x4 initial tool pose) and
                ``"inhand_se2"`` ((3,) initial in-hand pose ``(y, z, theta)``).

        Raises:
            ValueError: on an unknown option or a handoff that cannot be simulated: ``T_st`` not
                a rigid transform (orthonormal rotation with det +1, bottom row ``0 0 0 1``,
                within :data:`RIGID_TOL`) or outside the workspace box; an ``inhand_se2`` that
                puts the object off a pad (more than :data:`MAX_PAD_GAP` from it); or a
                handoff in which parts interpenetrate by more than
                :data:`MAX_INITIAL_PENETRATION` (e.g. the object inside the fixed part).
        """
        super().reset(seed=seed)
        options = {} if options is None else dict(options)
        unknown = set(options) - {"T_st", "inhand_se2"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; use 'T_st', 'inhand_se2'")
        mujoco.mj_resetData(self.model, self.data)
        self._physics_error = None
        ep = None
        if not self.realism.ideal:
            if seed is not None or self._realism_rng is None:
                self._realism_rng = realism_generator(seed)
            ep = RealismEpisode(self.realism, episode_generator(self._realism_rng), self.dt)
            if self._fixture_id >= 0 and self._fixture_offset_active():  # sample around nominal
                self._set_fixture(*self._fixture_nominal)
                self._fixture_moved()
        self._episode = None
        self.reset_task()
        T_st = self._sample_tool_pose() if "T_st" not in options else options["T_st"]
        T_st = self._checked_tool_pose(T_st)
        se2 = self._sample_inhand_se2() if "inhand_se2" not in options else options["inhand_se2"]
        se2 = np.asarray(se2, dtype=np.float64)
        if se2.shape != (3,) or not np.isfinite(se2).all():
            raise ValueError(f"inhand_se2 must be a finite (3,) array, got shape {se2.shape}")
        if ep is not None and self.realism.moves_fixture:  # the part the policy is not told of
            self._offset_fixture(*ep.fixture_offset)
        self._place_grasp(T_st, inhand_se2_to_matrix(se2))
        self._check_handoff(se2)
        error = self._simulate(int(round(self.settle_time / self.model.opt.timestep)))
        if error is not None:
            raise RuntimeError(f"physics error while settling the handoff grasp: {error}")
        if ep is not None:
            self._episode = ep
            self._target = ep.to_robot(self._target)
            ep.start(self._target)
            ep.draw_observation_noise(SHEAR_SHAPE)
            if self.realism.corrupts_frames:
                self.tactile.frame_hook = ep.corrupt_frame
        self.tactile.reset(self.data)
        self._last_success = False
        self._after_reset()
        if self.render_mode == "human":
            self._render_human()
        return self._get_obs(), self._get_info(False)

    def step(
        self, action: np.ndarray
    ) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """Command a tool pose (or twist increment), simulate ``control_dt``, observe.

        Raises:
            ValueError: on a wrongly shaped or non-finite action (the state is left untouched).
        """
        target = self._action_to_target(action)
        self._target = target
        if self._physics_error is not None:  # the state is not trustworthy until a reset
            info = self._get_info(False)
            info["physics_error"] = f"{self._physics_error} (earlier; call reset())"
            return self._get_obs(), 0.0, False, True, info
        self._before_step(target)
        ep = self._episode
        if ep is None:
            self.controller.set_target(self.data, target)
            error = self._simulate(self.n_substeps)
        else:  # latency, calibration and execution error, the disturbance pulse
            self.controller.set_target(self.data, ep.execute(target))
            push = ep.push_now()
            if push:
                self.data.xfrc_applied[self.physics.object_body] = ep.push_wrench
            error = self._simulate(self.n_substeps)
            if push:
                self.data.xfrc_applied[self.physics.object_body] = 0.0
            ep.step_index += 1
            if self.realism.pushes:
                ep.note_contact(self.physics.object_contacts(self._fixture_id).count > 0)
            ep.draw_observation_noise(SHEAR_SHAPE)
        if error is not None:
            self._physics_error = error
            info = self._get_info(False)
            info["physics_error"] = error
            return self._get_obs(), 0.0, False, True, info
        self.tactile.update(self.data)
        self._after_step()
        success = self._check_success()
        self._last_success = success
        lost = (not success) and self._object_lost()
        reward, terms = self._get_rew(success)
        info = self._get_info(success)
        info["object_lost"] = bool(lost)
        info.update(terms)
        if self.render_mode == "human":
            self._render_human()
        return self._get_obs(), reward, bool(success or lost), False, info

    @property
    def camera_names(self) -> tuple[str, ...]:
        """Names of the model's cameras (valid ``render_camera`` values besides ids and -1)."""
        names = (self.model.camera(i).name for i in range(self.model.ncam))
        return tuple(n for n in names if n)

    def _check_camera(self, camera: Any) -> str | int:
        """Validate a ``render_camera`` value (name, id or -1) and return it unchanged."""
        if isinstance(camera, str):
            if camera not in self.camera_names:
                raise ValueError(
                    f"render_camera {camera!r} is not a camera of {type(self).__name__}; "
                    f"its cameras are {list(self.camera_names)} (or an id, or -1 for free)"
                )
            return camera
        if isinstance(camera, bool | np.bool_) or not isinstance(camera, numbers.Integral):
            raise TypeError(
                f"render_camera must be a camera name or id, got {type(camera).__name__} {camera!r}"
            )
        if not -1 <= camera < self.model.ncam:
            raise ValueError(
                f"render_camera id must be in [-1, {self.model.ncam - 1}], got {camera}"
            )
        return int(camera)

    def _camera_id(self) -> int:
        camera = self._check_camera(self.render_camera)
        if isinstance(camera, str):
            return int(mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera))
        return camera

    def render(self) -> NDArray[np.uint8] | None:
        """Render the current state from ``render_camera``.

        Returns:
            ``render_mode="rgb_array"``: a new uint8 frame ``(render_height, render_width, 3)``.
            ``render_mode="human"``: ``None``, after updating the viewer window.
            ``render_mode=None``: ``None`` (with a warning).

        Raises:
            RuntimeError: if no OpenGL backend can be loaded (the message names the backends
                tried), or the viewer window cannot be opened.
        """
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        if self.render_mode == "human":
            self._render_human()
            return None
        if self._renderer is None:
            self._renderer = OffscreenRenderer(self.model, self.render_width, self.render_height)
        return self._renderer.render(self.data, self._camera_id())

    def _render_human(self) -> None:
        """Open (first call) and refresh MuJoCo's passive viewer on the env's state."""
        if self._viewer is not None and not self._viewer.is_running():
            self._viewer = None  # the user closed the window: open a new one
        if self._viewer is None:
            try:
                import mujoco.viewer

                self._viewer = mujoco.viewer.launch_passive(
                    self.model, self.data, show_left_ui=False, show_right_ui=False
                )
            except Exception as exc:
                raise RuntimeError(
                    f"render_mode='human' could not open MuJoCo's viewer: {type(exc).__name__}: "
                    f"{exc}; use render_mode='rgb_array' for headless frames"
                ) from exc
            cam = self._camera_id()
            if cam >= 0:
                self._viewer.cam.type = int(mujoco.mjtCamera.mjCAMERA_FIXED)
                self._viewer.cam.fixedcamid = cam
        self._viewer.sync()

    def close(self) -> None:
        """Release the renderer, the viewer window and the sensor's resources."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        close = getattr(self.tactile, "close", None)
        if callable(close):
            close()

    # ================================================================= internals
    def _set_start_spread(self, spread: dict[str, Any]) -> None:
        """Validate the reset-spread keywords and set them as instance attributes."""
        unknown = sorted(set(spread) - set(self.start_spread_keys))
        if unknown:
            raise TypeError(
                f"{type(self).__name__} got unexpected keyword argument(s) {unknown}; its "
                f"reset-spread keywords are {list(self.start_spread_keys)}"
            )
        for name, value in spread.items():
            setattr(self, name, _spread_value(name, value, getattr(type(self), name)))

    def _fixture_offset_active(self) -> bool:
        """Whether the fixed part is away from its nominal pose in the model."""
        pos, quat = self._fixture_nominal
        fid = self._fixture_id
        return not (
            np.array_equal(self.model.body_pos[fid], pos)
            and np.array_equal(self.model.body_quat[fid], quat)
        )

    def _set_fixture(
        self, pos: NDArray[np.float64], quat: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Put the fixed part's body at ``pos, quat`` in the model; returns the old values."""
        fid = self._fixture_id
        old = (self.model.body_pos[fid].copy(), self.model.body_quat[fid].copy())
        self.model.body_pos[fid] = pos
        self.model.body_quat[fid] = quat
        return old

    def _offset_fixture(self, dp: NDArray[np.float64], yaw: float) -> None:
        """Move the fixed part by ``dp`` (m, world) and turn it by ``yaw`` (rad) about the
        vertical through its origin, from its nominal pose; the task refreshes its caches."""
        pos, quat = self._fixture_nominal
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, quat)
        c, s = math.cos(yaw), math.sin(yaw)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self._set_fixture(pos + dp, quat_from_matrix(Rz @ R.reshape(3, 3)))
        mujoco.mj_kinematics(self.model, self.data)
        self._fixture_moved()

    def _place_grasp(self, T_st: NDArray[np.float64], T_to: NDArray[np.float64]) -> None:
        self._target = T_st.copy()
        self.controller.set_target(self.data, T_st)
        self.physics.set_hand_pose(T_st)
        self.physics.set_object_pose(T_st @ T_to)
        self.physics.set_finger_opening(0.5 * self.object_width)
        self.controller.set_grip(self.data, self.grip_force)
        mujoco.mj_forward(self.model, self.data)

    def _checked_tool_pose(self, T_st: Any) -> NDArray[np.float64]:
        """``T_st`` as a float array, or a ValueError if it is not a rigid pose in the workspace."""
        T = np.asarray(T_st, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise ValueError(f"T_st must be a finite 4x4 transform, got shape {T.shape}")
        R = T[:3, :3]
        ortho = float(np.abs(R.T @ R - np.eye(3)).max())
        if (
            ortho > RIGID_TOL
            or np.linalg.det(R) < 0
            or np.abs(T[3] - [0, 0, 0, 1]).max() > RIGID_TOL
        ):
            raise ValueError(
                "T_st must be a rigid transform (orthonormal rotation with det +1, bottom row "
                f"0 0 0 1); got |R^T R - I| = {ortho:.2e}, det R = {np.linalg.det(R):.4f}, "
                f"bottom row {T[3].tolist()}"
            )
        p = T[:3, 3]
        if np.any(p < self._ws_low - 1e-9) or np.any(p > self._ws_high + 1e-9):
            raise ValueError(
                f"T_st position {p.round(4).tolist()} m is outside the workspace "
                f"{self._ws_low.tolist()} .. {self._ws_high.tolist()}"
            )
        return T

    def _check_handoff(self, se2: NDArray[np.float64]) -> None:
        """ValueError if the placed grasp misses a pad or parts interpenetrate (after forward)."""
        gaps = self.physics.pad_object_gaps()
        if np.any(gaps > MAX_PAD_GAP):
            raise ValueError(
                f"inhand_se2 {se2.round(4).tolist()} puts the object off the pads: it is "
                f"{1e3 * gaps[0]:.1f} mm from the left pad and {1e3 * gaps[1]:.1f} mm from the "
                f"right pad (at most {1e3 * MAX_PAD_GAP:.1f} mm allowed)"
            )
        deep = self.physics.penetrations(MAX_INITIAL_PENETRATION)
        if deep:
            worst = max(deep, key=lambda c: c[2])
            raise ValueError(
                f"the handoff interpenetrates: {len(deep)} contact(s) deeper than "
                f"{1e3 * MAX_INITIAL_PENETRATION:.1f} mm, the deepest {1e3 * worst[2]:.2f} mm "
                f"between geoms {worst[0]!r} and {worst[1]!r} (move T_st or inhand_se2)"
            )

    def _warning_counts(self, data: mujoco.MjData) -> list[int]:
        return data.warning.number[self._warn_ids].tolist()

    def _simulate(self, nstep: int, data: mujoco.MjData | None = None) -> str | None:
        """Run ``nstep`` substeps; return a description of a physics error, or ``None``.

        A physics error is a new MuJoCo warning of :data:`PHYSICS_ERROR_WARNINGS` or a
        non-finite state. MuJoCo answers a bad acceleration by resetting the data (which zeroes
        its warning counters and the time), so any change of the counters, and time going
        backwards, count as errors too: every blow-up is reported, not only the first.
        """
        data = self.data if data is None else data
        before = self._warning_counts(data)
        t_before = data.time
        if nstep > 0:
            mujoco.mj_step(self.model, data, nstep)
        after = self._warning_counts(data)
        if after != before or data.time < t_before + 0.5 * nstep * self.model.opt.timestep:
            names = [mujoco.mjtWarning(w).name for w, n in zip(self._warn_ids, after) if n > 0]
            return f"MuJoCo warning(s) {names or ['auto-reset']} at t={data.time:.3f}s"
        # (the sum is non-finite if any element is, or the state is astronomically large)
        if not math.isfinite(float(data.qpos.sum() + data.qvel.sum() + data.qacc.sum())):
            return f"non-finite state at t={data.time:.3f}s"
        return None

    def _simulate_until(
        self,
        data: mujoco.MjData,
        done: Callable[[mujoco.MjData], bool],
        max_steps: int,
        chunk: int = 50,
    ) -> str | None:
        """Step ``data`` in chunks of ``chunk`` substeps until ``done(data)`` or ``max_steps``."""
        steps = 0
        while steps < max_steps:
            n = min(chunk, max_steps - steps)
            error = self._simulate(n, data)
            if error is not None:
                return error
            steps += n
            if done(data):
                break
        return None

    def _action_to_target(self, action: np.ndarray) -> NDArray[np.float64]:
        # float64 without overflow, NaN/inf, booleans, strings or complex numbers (checked)
        a = finite_float64(action, "action")
        expected = self.action_space.shape
        if a.shape != expected:
            raise ValueError(
                f"action must have shape {expected} ({self.action_mode} mode), got {a.shape}"
            )
        if self.action_mode == "absolute":
            T = pose9_to_matrix_single(a)
        else:
            T = apply_twist_increment(
                self._target,
                np.clip(a, -1.0, 1.0),
                self.delta_rot_scale,
                self.delta_pos_scale,
            )
        return clip_position(T, self._ws_low, self._ws_high)

    # ================================================================== pickling
    def __getstate__(self) -> dict[str, Any]:
        size = mujoco.mj_stateSize(self.model, mujoco.mjtState.mjSTATE_INTEGRATION)
        state = np.zeros(size)
        mujoco.mj_getState(self.model, self.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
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
            "physics_state": state,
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

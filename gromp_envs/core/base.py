"""Base class of the GrOMP assembly environments (a floating gel-pad gripper holding an object).

HOOK API STABLE

:class:`GrompEnv` owns everything the four tasks share: MJCF loading and compilation, the
Cartesian impedance controller and force-closing gripper, the handoff reset, action validation,
observations, ``info``, the tactile sensor, physics-error handling, rendering and pickling
(several of them in the sibling modules listed under "Layout").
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

The task hooks (what a task overrides, with their defaults) are documented and defined in
:mod:`gromp_envs.core.task_hooks`; the helpers ``self._simulate(nstep, data=None)``,
``self._simulate_until(data, done, max_steps)`` (:mod:`gromp_envs.core.stepping`) and
``self.check_success()`` (*the* judge) serve them.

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

Layout: the env is the Gymnasium loop here (``__init__``, ``reset``, ``step``, the judge),
composed with the task hooks (:mod:`~gromp_envs.core.task_hooks`), the handoff
(:mod:`~gromp_envs.core.handoff`), physics stepping (:mod:`~gromp_envs.core.stepping`),
cameras and rendering (:mod:`~gromp_envs.core.env_views`), fingerprint and pickling
(:mod:`~gromp_envs.core.env_state`) and the keyword checks (:mod:`~gromp_envs.core.keywords`);
the read-outs are :class:`~gromp_envs.core.physics.Physics`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from numpy.typing import NDArray

from gromp_envs.core.controller import (
    HandController,
    ImpedanceGains,
    apply_gains,
    set_grip_range,
)
from gromp_envs.core.env_state import JUDGE_VERSION, EnvState  # noqa: F401 (re-exported)
from gromp_envs.core.env_views import EnvViews, display_available
from gromp_envs.core.handoff import (  # noqa: F401 (re-exported: the reset-option limits)
    MAX_INITIAL_PENETRATION,
    MAX_PAD_GAP,
    RIGID_TOL,
    HandoffMixin,
)
from gromp_envs.core.keywords import flag, pixel_count, positive_number, real_number
from gromp_envs.core.physics import Physics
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
from gromp_envs.core.stepping import PHYSICS_ERROR_WARNINGS, SimulationMixin
from gromp_envs.core.task_hooks import TaskHooks
from gromp_envs.geometry import inhand_se2_to_matrix

#: Accepted ``action_mode`` values.
ACTION_MODES = ("absolute", "delta")
#: Largest physics timestep accepted (s).
MAX_TIMESTEP = 0.002


class GrompEnv(
    TaskHooks,
    EnvState,
    EnvViews,
    HandoffMixin,
    SimulationMixin,
    gym.Env[dict[str, np.ndarray], np.ndarray],
):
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
        flow_preset: Optical flow of ``"flow"`` (:data:`gromp_envs.tactile.flow.FLOW_PRESETS`):
            ``"gelslim"`` (default, OpenCV DIS) or ``"lk"`` (``benchmarks.flow_presets``).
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
        flow_preset: str = "gelslim",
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
        if render_mode == "human" and not display_available():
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
        self.flow_preset = flow_preset
        self.obs_tactile_rgb = flag("obs_tactile_rgb", obs_tactile_rgb)
        self.dense_reward = flag("dense_reward", dense_reward)
        timestep = positive_number("timestep", timestep)
        if timestep > MAX_TIMESTEP:
            raise ValueError(f"timestep must be <= {MAX_TIMESTEP} s, got {timestep}")
        control_dt = positive_number("control_dt", control_dt)
        # An instance lists the render modes it can do here: "human" only with a display (so
        # tools that try every listed mode, like Gymnasium's check_env, work headless).
        modes = [m for m in self.metadata["render_modes"] if m != "human" or display_available()]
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
        self.grip_force = positive_number(
            "grip_force", self.default_grip_force if grip_force is None else grip_force
        )
        base_gains = ImpedanceGains() if gains is None else gains
        if not isinstance(base_gains, ImpedanceGains):
            raise TypeError(f"gains must be an ImpedanceGains, got {type(gains).__name__}")
        overrides = {
            k: real_number(k, v)
            for k, v in (
                ("stiffness_trans", stiffness_trans),
                ("stiffness_rot", stiffness_rot),
                ("damping_trans", damping_trans),
                ("damping_rot", damping_rot),
            )
            if v is not None
        }
        self.gains = dataclasses.replace(base_gains, **overrides) if overrides else base_gains
        self.delta_rot_scale = positive_number("delta_rot_scale", delta_rot_scale)
        self.delta_pos_scale = positive_number("delta_pos_scale", delta_pos_scale)
        self.render_width = pixel_count("render_width", render_width)
        self.render_height = pixel_count("render_height", render_height)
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
            self.model, mode=tactile, render_images=self.obs_tactile_rgb, flow_preset=flow_preset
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
        #: How many times :meth:`reset` was called (a scripted expert re-plans when it grows).
        self.reset_count = 0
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

    # ==================================================================== public API
    @property
    def dt(self) -> float:
        """Control period in seconds."""
        return self.control_dt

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
        options = self._check_reset_options(options)  # before the seed: a refusal changes nothing
        super().reset(seed=seed)
        self.reset_count += 1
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
        # with the dense reward terms of the reset state: the same info keys as after a step
        return self._get_obs(), {**self._get_info(False), **self._get_rew(False)[1]}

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

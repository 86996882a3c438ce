"""The realism ladder: real-robot imperfections of a GrOMP cell, as ``gym.make`` keywords.

The simulation is kinder than a lab: the reported tool pose is exact, every command is executed
on the next control step, the fixed part never moves, nothing pushes the part and the gel
images carry no noise. :class:`Realism` lists the imperfections a real cell adds, each one a
``gym.make`` keyword with a unit; all are off by default (:data:`RUNGS` ``["ideal"]``), which is
the simulation bit for bit. Named rungs set them together and individual keywords override a
rung::

    gym.make("gromp_envs/PegInsertion-v1", realism="lab")               # a calibrated lab cell
    gym.make("gromp_envs/PegInsertion-v1", realism="lab", latency=2)     # ... with 2 steps lag

The imperfections (units, and what each models):

Proprioception (kinematic calibration). The robot works in its own frame, which differs from the
world (where the fixed part is) by a per-episode rigid offset ``B`` (the residual of a hand-eye
/ base / TCP calibration): the reported pose ``obs["proprio"]`` *and* the commanded pose are in
the robot's frame, ``T_robot = B T_world`` (``B`` rotates about the world origin, the nominal
fixture), so an arm that commands its reported pose stays put. ``info["T_st"]`` stays the true
(world) pose. ``proprio_bias_pos`` (m) and ``proprio_bias_rot`` (rad) are the standard deviations
per axis of ``B``; ``proprio_noise_pos`` (m) / ``proprio_noise_rot`` (rad) the per-step noise of
the report (encoder and timing noise), in the tool frame.

Actuation. ``latency`` (control steps): a command takes effect that many steps after it is sent
(perception, inference and transport delay); ``exec_noise_pos`` (m) / ``exec_noise_rot`` (rad):
per-step standard deviation of the error with which the arm's low-level controller places the
impedance set point; ``compliance`` (m/N): a series compliance of arm and wrist added to the
impedance controller's own (``K_eff = 1 / (1/K + compliance)``), so the tracking error under a
contact force grows by ``compliance`` metres per newton.

External disturbance. One pulse per episode on the held part: ``push_force`` (N, a random
horizontal direction) and ``push_torque`` (N m, a random axis), for ``push_duration`` (s,
rounded up to whole control steps), starting ``U(0, push_delay)`` s after the part first
touches the fixed part (the contact phase): a bump of the table, a cable tugging, a person.

Fixed part. ``fixture_pos`` (m) and ``fixture_rot`` (rad): standard deviations of a per-episode
offset of the fixed part in the table plane (x, y) and about the vertical, that the policy is not
told (an imperfect fixture or registration). The experts, being privileged, see it.

Tactile sensor. ``tactile_image_noise`` (grey levels, 8-bit): per-pixel Gaussian camera noise on
every gel frame (the optical-flow input and ``obs["tactile_rgb"]``; ``tactile="direct"`` has no
frames, so there it only touches the images); ``tactile_illumination`` (fraction per 10 s): the
LED brightness drifts linearly by ``U(-1, 1)`` times this from the reference frame's; and, on the
shear field of both modes, ``tactile_dropout`` (probability per cell and step that its marker is
lost and it reads 0) and ``tactile_shear_noise`` (mm, residual flow noise per cell).

The keywords take SI units (m, rad, s, N, m/N; the shear noise is in the shear field's mm); the
table shows lengths in mm and angles in degrees:

| keyword | unit | ``"lab"`` | ``"field"`` |
|---|---|---|---|
| ``proprio_bias_pos`` | mm | 0.3 | 1 |
| ``proprio_bias_rot`` | deg | 0.1 | 0.3 |
| ``proprio_noise_pos`` | mm | 0.02 | 0.05 |
| ``proprio_noise_rot`` | deg | 0.005 | 0.01 |
| ``latency`` | steps | 1 | 2 |
| ``exec_noise_pos`` | mm | 0.05 | 0.1 |
| ``exec_noise_rot`` | deg | 0.01 | 0.02 |
| ``compliance`` | mm/N | 0.1 | 0.2 |
| ``push_force`` | N | 1 | 3 |
| ``push_torque`` | N m | 0.005 | 0.015 |
| ``push_duration`` | s | 0.2 | 0.2 |
| ``push_delay`` | s | 2 | 2 |
| ``fixture_pos`` | mm | 0.3 | 0.8 |
| ``fixture_rot`` | deg | 0.2 | 0.5 |
| ``tactile_image_noise`` | grey levels | 2 | 5 |
| ``tactile_illumination`` | fraction / 10 s | 0.02 | 0.05 |
| ``tactile_dropout`` | probability | 0.01 | 0.05 |
| ``tactile_shear_noise`` | mm of shear | 0.01 | 0.03 |

At ``"ideal"`` every value is 0 (``push_duration`` 0.2 s and ``push_delay`` 2 s, unused). Why
these values: :data:`LAB` and :data:`FIELD`.

All draws of an episode come from a generator seeded by the reset seed (separate from the task's
``np_random``), so an episode at a rung starts from the same handoff as at ``"ideal"`` and is a
deterministic function of its seed.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gromp_envs.geometry import se3_inv, so3_exp

#: Seed-sequence tag of the realism generator (kept apart from the task's ``np_random``).
_RNG_TAG = 0x5EA1_15A


@dataclass(frozen=True)
class Realism:
    """One setting of every real-robot imperfection (see the module docstring for each).

    Attributes:
        proprio_bias_pos: std per axis of the per-episode calibration offset (m).
        proprio_bias_rot: std per axis of its rotation (rad).
        proprio_noise_pos: std of the per-step noise of the reported position (m).
        proprio_noise_rot: std of the per-step noise of the reported rotation (rad).
        latency: command latency (control steps, int >= 0).
        exec_noise_pos: std of the per-step execution error of the set point (m).
        exec_noise_rot: std of its rotation (rad).
        compliance: series compliance of arm and wrist (m/N).
        push_force: force of the disturbance pulse on the held part (N).
        push_torque: torque of the pulse (N m).
        push_duration: length of the pulse (s).
        push_delay: latest start of the pulse after the first contact with the fixed part (s).
        fixture_pos: std per axis of the fixed part's offset in the table plane (m).
        fixture_rot: std of its rotation about the vertical (rad).
        tactile_image_noise: std of the per-pixel gel-camera noise (grey levels).
        tactile_illumination: brightness drift, fraction per 10 s (max; drawn per episode).
        tactile_dropout: probability per cell and step that a shear vector reads 0.
        tactile_shear_noise: std of the per-cell shear noise (mm).
    """

    proprio_bias_pos: float = 0.0
    proprio_bias_rot: float = 0.0
    proprio_noise_pos: float = 0.0
    proprio_noise_rot: float = 0.0
    latency: int = 0
    exec_noise_pos: float = 0.0
    exec_noise_rot: float = 0.0
    compliance: float = 0.0
    push_force: float = 0.0
    push_torque: float = 0.0
    push_duration: float = 0.2
    push_delay: float = 2.0
    fixture_pos: float = 0.0
    fixture_rot: float = 0.0
    tactile_image_noise: float = 0.0
    tactile_illumination: float = 0.0
    tactile_dropout: float = 0.0
    tactile_shear_noise: float = 0.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "latency":
                if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
                    raise TypeError(
                        f"latency must be an int number of control steps, got "
                        f"{type(value).__name__} {value!r}"
                    )
                if not 0 <= value <= 20:
                    raise ValueError(f"latency must be 0..20 control steps, got {value}")
                object.__setattr__(self, f.name, int(value))
                continue
            if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
                raise TypeError(
                    f"{f.name} must be a real number, got {type(value).__name__} {value!r}"
                )
            value = float(value)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{f.name} must be a finite number >= 0, got {value}")
            if f.name == "tactile_dropout" and value >= 1:
                raise ValueError(f"tactile_dropout must be a probability < 1, got {value}")
            if f.name == "push_duration" and value <= 0:
                raise ValueError(f"push_duration must be > 0 s, got {value}")
            object.__setattr__(self, f.name, value)

    # ------------------------------------------------------------------ groups
    @property
    def ideal(self) -> bool:
        """Whether every imperfection is off (the simulation bit for bit)."""
        return self == IDEAL

    @property
    def biased(self) -> bool:
        return self.proprio_bias_pos > 0 or self.proprio_bias_rot > 0

    @property
    def pushes(self) -> bool:
        return self.push_force > 0 or self.push_torque > 0

    @property
    def moves_fixture(self) -> bool:
        return self.fixture_pos > 0 or self.fixture_rot > 0

    @property
    def corrupts_frames(self) -> bool:
        return self.tactile_image_noise > 0 or self.tactile_illumination > 0

    @property
    def corrupts_shear(self) -> bool:
        return self.tactile_dropout > 0 or self.tactile_shear_noise > 0

    def effective_stiffness(self, stiffness: float) -> float:
        """Translational stiffness (N/m) of the impedance controller in series with
        :attr:`compliance`."""
        return stiffness if self.compliance == 0 else 1.0 / (1.0 / stiffness + self.compliance)


#: Every imperfection off: the simulation as it is (the default of every env).
IDEAL = Realism()

#: A calibrated research arm (a Franka-class 7-DoF arm under Cartesian impedance control, 10 Hz
#: policy) with a GelSlim-class sensor. Values, and why:
#:
#: - calibration 0.3 mm / 0.1 deg per axis: the residual of a hand-eye and TCP calibration of
#:   such an arm (repeatability 0.1 mm, calibrated absolute accuracy a few tenths of a mm);
#:   report noise 0.02 mm / 0.005 deg (encoder-level);
#: - latency 1 step (100 ms: camera + tactile capture, diffusion inference, transport; the
#:   Diffusion Policy paper reports about 0.1 s on its real setup); set-point error 0.05 mm /
#:   0.01 deg; a series compliance of 0.1 mm/N (arm and wrist flex, a few kN/m at the flange);
#: - one 1 N / 0.005 N m pulse of 0.2 s in the contact phase (a cable, a bump of the bench);
#: - fixture 0.3 mm / 0.2 deg (a clamped, not dowel-pinned, part);
#: - 2 grey levels of camera noise, 2 % per 10 s of LED drift, 1 % marker dropout and
#:   0.01 mm of residual flow noise per cell.
LAB = Realism(
    proprio_bias_pos=3e-4,
    proprio_bias_rot=math.radians(0.1),
    proprio_noise_pos=2e-5,
    proprio_noise_rot=math.radians(0.005),
    latency=1,
    exec_noise_pos=5e-5,
    exec_noise_rot=math.radians(0.01),
    compliance=1e-4,
    push_force=1.0,
    push_torque=0.005,
    fixture_pos=3e-4,
    fixture_rot=math.radians(0.2),
    tactile_image_noise=2.0,
    tactile_illumination=0.02,
    tactile_dropout=0.01,
    tactile_shear_noise=0.01,
)

#: A worse but plausible cell: an uncalibrated TCP and a loosely placed part (1 mm / 0.3 deg;
#: 0.8 mm / 0.5 deg), 2 steps of latency, twice the set-point error and compliance, a 3 N /
#: 0.015 N m pulse, 5 grey levels of noise, 5 % drift, 5 % dropout and 0.03 mm flow noise.
FIELD = Realism(
    proprio_bias_pos=1e-3,
    proprio_bias_rot=math.radians(0.3),
    proprio_noise_pos=5e-5,
    proprio_noise_rot=math.radians(0.01),
    latency=2,
    exec_noise_pos=1e-4,
    exec_noise_rot=math.radians(0.02),
    compliance=2e-4,
    push_force=3.0,
    push_torque=0.015,
    fixture_pos=8e-4,
    fixture_rot=math.radians(0.5),
    tactile_image_noise=5.0,
    tactile_illumination=0.05,
    tactile_dropout=0.05,
    tactile_shear_noise=0.03,
)

#: The named rungs of the ladder, from kindest to harshest.
RUNGS: dict[str, Realism] = {"ideal": IDEAL, "lab": LAB, "field": FIELD}

#: The keyword names (the fields of :class:`Realism`), accepted by every env constructor.
REALISM_KEYS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Realism))


def resolve_realism(
    realism: str | Realism = "ideal", overrides: dict[str, Any] | None = None
) -> tuple[str, Realism]:
    """The rung name and the :class:`Realism` in effect for ``realism`` plus ``overrides``.

    Args:
        realism: a rung name of :data:`RUNGS` or a :class:`Realism`.
        overrides: individual keywords (names in :data:`REALISM_KEYS`) that override the rung.

    Returns:
        ``(name, realism)``; the name is the rung's, ``"custom"`` for a :class:`Realism`
        instance, with ``"+"`` appended when keywords changed it (``"lab+"``), and the rung's
        own name when the overrides leave it as it is.

    Raises:
        ValueError: an unknown rung name (the message lists the rungs) or an invalid value.
        TypeError: ``realism`` of another type, or a keyword of the wrong type.
    """
    if isinstance(realism, Realism):
        name, base = "custom", realism
        for rung, value in RUNGS.items():
            if value == realism:
                name = rung
    elif isinstance(realism, str):
        if realism not in RUNGS:
            raise ValueError(f"unknown realism rung {realism!r}; choose from {list(RUNGS)}")
        name, base = realism, RUNGS[realism]
    else:
        raise TypeError(
            f"realism must be a rung name {list(RUNGS)} or a Realism, got "
            f"{type(realism).__name__} {realism!r}"
        )
    overrides = dict(overrides or {})
    unknown = sorted(set(overrides) - set(REALISM_KEYS))
    if unknown:
        raise TypeError(f"unknown realism keyword(s) {unknown}; they are {list(REALISM_KEYS)}")
    if not overrides:
        return name, base
    changed = dataclasses.replace(base, **overrides)
    return (name if changed == base else f"{name}+"), changed


def realism_generator(seed: int | None) -> np.random.Generator:
    """The env's realism generator for a reset ``seed`` (``None``: fresh entropy); each episode
    draws its own generator from it (:meth:`episode_generator`), so ``reset(seed=s)`` followed
    by seedless resets repeats, as Gymnasium's ``np_random`` does."""
    entropy = [_RNG_TAG] if seed is None else [_RNG_TAG, int(seed)]
    if seed is None:
        entropy.append(int(np.random.SeedSequence().entropy % (1 << 63)))
    return np.random.default_rng(np.random.SeedSequence(entropy))


def episode_generator(parent: np.random.Generator) -> np.random.Generator:
    """One episode's generator, spawned from the env's realism generator."""
    return np.random.default_rng(int(parent.integers(1 << 63)))


def _rotation(rng: np.random.Generator, std: float) -> NDArray[np.float64]:
    return so3_exp(rng.normal(0.0, std, 3)) if std > 0 else np.eye(3)


def _rigid(rot: NDArray[np.float64], pos: NDArray[np.float64]) -> NDArray[np.float64]:
    T = np.eye(4)
    T[:3, :3] = rot
    T[:3, 3] = pos
    return T


class RealismEpisode:
    """The draws and buffers of one episode at a :class:`Realism` setting.

    Built by the env at every reset; it owns the episode's generator, so its draws do not touch
    the task's ``np_random``. All state is plain NumPy (it pickles with the env).

    Args:
        realism: the setting.
        rng: the episode's generator (see :func:`realism_generator`).
        control_dt: the env's control period (s), to convert times to steps.
    """

    def __init__(self, realism: Realism, rng: np.random.Generator, control_dt: float) -> None:
        self.realism = r = realism
        self.rng = rng
        # per-episode draws, in a fixed order (each drawn whether or not it is used, so that
        # turning one imperfection on does not change the draws of the others)
        bias_rot = so3_exp(rng.normal(0.0, 1.0, 3) * r.proprio_bias_rot)
        bias_pos = rng.normal(0.0, 1.0, 3) * r.proprio_bias_pos
        self.bias = _rigid(bias_rot, bias_pos)  # T_robot = bias @ T_world
        self.bias_inv = se3_inv(self.bias)
        fx = rng.normal(0.0, 1.0, 3) * np.array([r.fixture_pos, r.fixture_pos, r.fixture_rot])
        self.fixture_offset = (np.array([fx[0], fx[1], 0.0]), float(fx[2]))
        angle = rng.uniform(0.0, 2.0 * math.pi)
        axis = rng.normal(size=3)
        axis /= max(float(np.linalg.norm(axis)), 1e-12)
        self.push_wrench = np.concatenate(
            [r.push_force * np.array([math.cos(angle), math.sin(angle), 0.0]), r.push_torque * axis]
        )
        self.push_delay_steps = int(rng.uniform(0.0, r.push_delay) / control_dt)
        self.push_steps = max(1, math.ceil(r.push_duration / control_dt - 1e-9))
        self.illumination_rate = float(rng.uniform(-1.0, 1.0)) * r.tactile_illumination / 10.0
        self.control_dt = float(control_dt)
        # running state
        self.step_index = 0
        self.contact_step: int | None = None
        self.queue: list[NDArray[np.float64]] = []
        self.proprio_noise = np.eye(4)
        self.shear_mask: NDArray[np.bool_] | None = None
        self.shear_noise: NDArray[np.float32] | None = None

    # ------------------------------------------------------------------ frames
    def to_robot(self, T_world: NDArray[np.float64]) -> NDArray[np.float64]:
        """A world pose in the robot's (miscalibrated) frame."""
        return self.bias @ T_world if self.realism.biased else T_world

    def to_world(self, T_robot: NDArray[np.float64]) -> NDArray[np.float64]:
        """A robot-frame pose in the world."""
        return self.bias_inv @ T_robot if self.realism.biased else T_robot

    # ------------------------------------------------------------------ actuation
    def start(self, command: NDArray[np.float64]) -> None:
        """Fill the latency queue with the reset's command (robot frame)."""
        self.queue = [command.copy() for _ in range(self.realism.latency)]

    def execute(self, command: NDArray[np.float64]) -> NDArray[np.float64]:
        """The world set point the arm tracks this step for a robot-frame ``command``: the
        command sent ``latency`` steps ago, in the world, with the execution error."""
        r = self.realism
        if r.latency:
            self.queue.append(command.copy())
            command = self.queue.pop(0)
        T = self.to_world(command)
        if r.exec_noise_pos > 0 or r.exec_noise_rot > 0:
            T = T.copy()
            T[:3, :3] = _rotation(self.rng, r.exec_noise_rot) @ T[:3, :3]
            T[:3, 3] += self.rng.normal(0.0, r.exec_noise_pos, 3)
        return T

    def push_now(self) -> bool:
        """Whether the disturbance pulse acts during the coming step."""
        if not self.realism.pushes or self.contact_step is None:
            return False
        k = self.step_index - (self.contact_step + self.push_delay_steps)
        return 0 <= k < self.push_steps

    def note_contact(self, touching: bool) -> None:
        """Record the first step at which the part touches the fixed part (after a step)."""
        if touching and self.contact_step is None:
            self.contact_step = self.step_index

    # ------------------------------------------------------------------ observation
    def draw_observation_noise(self, shear_shape: tuple[int, ...]) -> None:
        """Draw this step's report noise and shear corruption (once per reset / step)."""
        r = self.realism
        if r.proprio_noise_pos > 0 or r.proprio_noise_rot > 0:
            self.proprio_noise = _rigid(
                _rotation(self.rng, r.proprio_noise_rot),
                self.rng.normal(0.0, r.proprio_noise_pos, 3),
            )
        if r.tactile_dropout > 0:
            # a lost marker loses both components of its cell, on its own pad
            lost = self.rng.random((shear_shape[0] // 2, *shear_shape[1:])) < r.tactile_dropout
            self.shear_mask = np.repeat(lost, 2, axis=0)
        if r.tactile_shear_noise > 0:
            self.shear_noise = self.rng.normal(0.0, r.tactile_shear_noise, shear_shape).astype(
                np.float32
            )

    def report(self, T_true: NDArray[np.float64]) -> NDArray[np.float64]:
        """The reported tool pose (robot frame, with this step's noise)."""
        T = self.to_robot(T_true)
        if self.realism.proprio_noise_pos > 0 or self.realism.proprio_noise_rot > 0:
            T = T @ self.proprio_noise
        return T

    def corrupt_shear(self, shear: NDArray[np.float32]) -> NDArray[np.float32]:
        """``shear`` with this step's flow noise and marker dropout (a new array)."""
        out = np.array(shear, dtype=np.float32, copy=True)
        if self.shear_noise is not None:
            out += self.shear_noise
        if self.shear_mask is not None:
            out[self.shear_mask] = 0.0
        return out

    def corrupt_frame(self, frame: NDArray[np.uint8]) -> None:
        """Camera noise and illumination drift on one gel frame (uint8, in place)."""
        r = self.realism
        gain = 1.0 + self.illumination_rate * self.step_index * self.control_dt
        x = frame.astype(np.float32)
        if gain != 1.0:
            x *= gain
        if r.tactile_image_noise > 0:
            x += self.rng.normal(0.0, r.tactile_image_noise, frame.shape).astype(np.float32)
        np.clip(np.rint(x), 0, 255, out=x)
        frame[...] = x.astype(np.uint8)


__all__ = [
    "FIELD",
    "IDEAL",
    "LAB",
    "REALISM_KEYS",
    "RUNGS",
    "Realism",
    "RealismEpisode",
    "episode_generator",
    "realism_generator",
    "resolve_realism",
]

"""Scripted experts: a human-like demonstrator that plans the *object's* path.

A person guiding a compliant arm watches the part in the gripper, not the wrist. The experts do
the same with privileged state: every step they read the true object pose ``T_so`` and in-hand
pose ``T_to`` from the env they are bound to, advance an object-pose reference along a plan of
waypoints, and convert it to a tool command ``T_st = T_so^ref (T_to)^-1`` with the *current*
``T_to`` - so slip in the grasp is compensated as soon as it happens.

Demonstrations differ like human ones do: each episode draws (from a generator seeded by
:meth:`ObjectPathExpert.reset`) a random lateral detour on the approach, a speed profile, small
hand tremor, and the moments of small corrective pauses. All randomness of an episode comes
from that seed, so ``reset(seed)`` + the env's seed reproduce a demonstration exactly.

Two demonstration styles (:data:`STYLES`):

* ``"clean"`` (default): the part is steered around the fixed part to a pre-contact pose, lined
  up and inserted; it barely touches anything before the insertion, so the grasp does not shift.
* ``"kinesthetic"``: as a person guiding a compliant arm by hand (the paper's demonstrations):
  the part is brought onto the fixed part a little off, *touches* it and is pressed on until it
  slips in the grasp by a drawn amount, *pushed along* the fixed part towards the opening, then
  *corrected* (lined up again with the slipped grasp) and inserted. Each task's expert documents
  how far its grasp shifts. A press is a :class:`Waypoint` with ``until_slip``: its target lies
  beyond the contact, so the impedance controller presses (about ``press_factor`` times the
  grasp's slip load, see :meth:`ObjectPathExpert.press_depth`), until the in-hand pose has
  changed by the drawn amount.

Subclasses implement :meth:`ObjectPathExpert.plan` (the task's waypoints, following
:attr:`ObjectPathExpert.style`) and may override :meth:`ObjectPathExpert.on_waypoint` for
task-specific behaviour (e.g. opening the gripper).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_envs.data.schema import EXPERT_STYLES
from gromp_envs.geometry import matrix_to_pose9, so3_exp, so3_log, tool_pose

#: Standard deviation (m) of the hand tremor added to commands at full tremor.
TREMOR_STD = 1e-4
#: Bounds of the accumulated tracking correction (m, rad).
MAX_CORR_LIN = 0.004
MAX_CORR_ANG = 0.05
#: Demonstration styles of :class:`ObjectPathExpert` (defined once, as the dataset schema's
#: :data:`~gromp_envs.data.schema.EXPERT_STYLES`).
STYLES = EXPERT_STYLES


def pose_error(T_from: ArrayLike, T_to: ArrayLike) -> tuple[float, float]:
    """Translation distance (m) and rotation angle (rad) between two poses."""
    A, B = np.asarray(T_from, np.float64), np.asarray(T_to, np.float64)
    dp = float(np.linalg.norm(B[:3, 3] - A[:3, 3]))
    dr = float(np.linalg.norm(so3_log(A[:3, :3].T @ B[:3, :3])))
    return dp, dr


def step_towards(
    T_from: ArrayLike, T_goal: ArrayLike, max_lin: float, max_ang: float
) -> NDArray[np.float64]:
    """Move ``T_from`` towards ``T_goal`` by at most ``max_lin`` metres and ``max_ang`` radians.

    Translation moves on the straight line, rotation on the geodesic (world-frame increment),
    both scaled by the same fraction so the motion is a straight screw-like blend.
    """
    if max_lin < 0 or max_ang < 0:
        raise ValueError("max_lin and max_ang must be non-negative")
    A, B = np.asarray(T_from, np.float64), np.asarray(T_goal, np.float64)
    dp = B[:3, 3] - A[:3, 3]
    w = so3_log(B[:3, :3] @ A[:3, :3].T)
    lin, ang = float(np.linalg.norm(dp)), float(np.linalg.norm(w))
    frac = 1.0
    if lin > max_lin:
        frac = min(frac, max_lin / lin)
    if ang > max_ang:
        frac = min(frac, max_ang / ang)
    out = A.copy()
    out[:3, 3] = A[:3, 3] + frac * dp
    out[:3, :3] = so3_exp(frac * w) @ A[:3, :3]
    return out


def translate(T: ArrayLike, dp: ArrayLike) -> NDArray[np.float64]:
    """Copy of ``T`` moved by the world-frame offset ``dp``."""
    out = np.array(T, dtype=np.float64)
    out[:3, 3] += np.asarray(dp, dtype=np.float64)
    return out


def rotate_about_world_z(T: ArrayLike, angle: float) -> NDArray[np.float64]:
    """Copy of ``T`` rotated by ``angle`` about the world z axis through its own origin."""
    out = np.array(T, dtype=np.float64)
    out[:3, :3] = so3_exp([0.0, 0.0, angle]) @ out[:3, :3]
    return out


@dataclass
class Waypoint:
    """One target of the object's path.

    Attributes:
        T_so: Object pose to reach (world frame).
        lin_speed: Reference speed (m per control step).
        ang_speed: Reference angular speed (rad per control step).
        tol_lin, tol_ang: The waypoint counts as reached when the *true* object pose is this
            close (m, rad) and the reference has arrived.
        hold: Steps to dwell after reaching it.
        max_steps: Give up waiting for the true pose after this many steps past the
            reference's arrival (the contact may hold it back); ``None``: wait forever.
        tag: Name used by :meth:`ObjectPathExpert.on_waypoint`.
        track_gain: Fraction of the remaining true-pose error added to the command each step
            (integral-like correction against the impedance controller's lag).
        tremor: Scale of the hand tremor while heading for this waypoint (0 = steady).
        until_slip: ``(lin, ang)``: a press. The waypoint is reached as soon as the in-hand pose
            has changed by at least ``lin`` metres or ``ang`` radians since it became the target,
            whether or not the reference has arrived (the pose tolerances are then not used;
            ``max_steps`` after the reference's arrival still ends it). The reference then
            restarts from the part's actual pose: the press stops at once.
    """

    T_so: NDArray[np.float64]
    lin_speed: float
    ang_speed: float
    tol_lin: float = 1e-3
    tol_ang: float = 0.02
    hold: int = 0
    max_steps: int | None = 40
    tag: str = ""
    track_gain: float = 0.0
    tremor: float = 1.0
    until_slip: tuple[float, float] | None = None
    meta: dict[str, Any] = field(default_factory=dict)


class ObjectPathExpert:
    """Base class of the scripted experts (SB3-style policy API).

    Args:
        env: The environment (possibly wrapped) the expert acts in; privileged state is read
            from ``env.unwrapped`` through its named accessors.
        style: Demonstration style, one of :data:`STYLES` (see the module docstring).

    Subclasses set :attr:`name`, :attr:`version` and implement :meth:`plan`.
    """

    name = "object-path-expert"
    version = 1
    #: Press force of a kinesthetic touch, as a multiple of the grasp's slip load.
    press_factor = 1.1

    def __init__(self, env: Any, style: str = "clean") -> None:
        mode = getattr(env.unwrapped, "action_mode", "absolute")
        if mode != "absolute":
            raise ValueError(
                f"{type(self).__name__} commands absolute tool poses; build the env with "
                f"action_mode='absolute' (got {mode!r})"
            )
        if style not in STYLES:
            raise ValueError(f"style must be one of {STYLES}, got {style!r}")
        self.style = style
        self.env = env
        self.rng = np.random.default_rng()
        self._plan: list[Waypoint] | None = None
        self._planned_at: int | None = None  # the env's reset_count when the plan was made
        self._i = 0
        self._ref: NDArray[np.float64] | None = None
        self._wait = 0
        self._held = 0
        self._steps = 0
        self._corr_p = np.zeros(3)
        self._corr_r = np.zeros(3)
        self._tremor = 0.0
        self._T_to_start: NDArray[np.float64] | None = None
        self.finished = False

    @property
    def label(self) -> str:
        """``name/style``, e.g. ``"peg-insertion-expert/kinesthetic"``."""
        return f"{self.name}/{self.style}"

    # ------------------------------------------------------------------ privileged state
    @property
    def task(self):
        """The unwrapped env (privileged accessors)."""
        return self.env.unwrapped

    def object_pose(self) -> NDArray[np.float64]:
        """True object pose ``T_so``."""
        return np.asarray(self.task.physics.object_pose())

    def inhand_pose(self) -> NDArray[np.float64]:
        """True in-hand pose ``T_to``."""
        return np.asarray(self.task.physics.inhand_pose())

    def slip_load(self) -> float:
        """Tangential load (N) at which the grasp slips: ``2 mu F_grip`` (both pads)."""
        u = self.task
        pad = int(u.physics.pad_geoms[0])
        return 2.0 * float(u.model.geom_friction[pad, 0]) * float(u.grip_force)

    def press_depth(self, factor: float | None = None) -> float:
        """How far (m) beyond a contact to command the part so that the impedance controller
        presses with ``factor`` (default :attr:`press_factor`) times the slip load."""
        factor = self.press_factor if factor is None else factor
        return factor * self.slip_load() / float(self.task.gains.stiffness_trans)

    # ------------------------------------------------------------------------ policy API
    def reset(self, seed: int | None = None) -> None:
        """Start a new episode; all of its randomness is drawn from ``seed``."""
        self.rng = np.random.default_rng(seed)
        self._plan = None
        self._i = 0
        self._ref = None
        self._wait = 0
        self._held = 0
        self._steps = 0
        self._tremor = float(self.rng.uniform(0.2, 1.0))
        self.finished = False

    def plan(self) -> Sequence[Waypoint]:
        """Waypoints of the object's path for the current episode (called at its first step)."""
        raise NotImplementedError

    def on_waypoint(self, wp: Waypoint) -> None:
        """Hook called once when ``wp`` is reached (default: nothing)."""

    def shape_command(
        self, wp: Waypoint, T_cmd: NDArray[np.float64], T_so: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Hook: adjust the commanded object pose (e.g. push along an axis); default: as is.

        Args:
            wp: The waypoint being approached.
            T_cmd: Object pose about to be commanded (reference plus tracking correction).
            T_so: True object pose.
        """
        return T_cmd

    def command(self, T_so_cmd: NDArray[np.float64]) -> NDArray[np.float32]:
        """Tool command (pose9) that puts the object at ``T_so_cmd`` with the current grasp, in
        the robot's frame (the env's calibration bias, if any, is known to the expert)."""
        T_st = tool_pose(T_so_cmd, self.inhand_pose())
        return matrix_to_pose9(self.task.robot_pose(T_st)).astype(np.float32)

    def predict(
        self,
        obs: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[NDArray[np.float32], Any]:
        """Next action: the commanded absolute tool pose ``T_st`` as pose9 ``(9,)`` float32.

        ``obs`` is accepted for API compatibility; the expert reads privileged state. It
        re-plans at the first call after the env was reset (as an SB3 policy needs no reset of
        its own), and when ``episode_start`` is true after the first step of an episode; call
        :meth:`reset` with a seed to make the new episode's randomness reproducible.
        ``deterministic=True`` disables the hand tremor (the plan's randomness stays).
        """
        if (
            self._plan is None
            or getattr(self.task, "reset_count", None) != self._planned_at
            or (episode_start is not None and bool(np.any(episode_start)) and self._steps > 0)
        ):
            self._start_episode()
        self._steps += 1
        T_so = self.object_pose()
        wp = self._plan[min(self._i, len(self._plan) - 1)]
        if self._T_to_start is None:
            self._T_to_start = self.inhand_pose()
        self._ref = step_towards(self._ref, wp.T_so, wp.lin_speed, wp.ang_speed)
        active = self._i < len(self._plan)
        arrived = active and np.allclose(self._ref, wp.T_so, atol=1e-12)
        slipped = False
        if active and wp.until_slip is not None:  # a press ends as soon as the grasp slipped
            dp, dr = pose_error(self._T_to_start, self.inhand_pose())
            slipped = dp >= wp.until_slip[0] or dr >= wp.until_slip[1]
        if arrived or slipped:
            self._wait += int(arrived)
            if wp.until_slip is not None:
                reached = slipped
            else:
                dp, dr = pose_error(T_so, wp.T_so)
                reached = dp <= wp.tol_lin and dr <= wp.tol_ang
            if reached or (wp.max_steps is not None and self._wait > wp.max_steps):
                self._held += 1
                if self._held > wp.hold:
                    self.on_waypoint(wp)
                    self._i += 1
                    self._wait = self._held = 0
                    self._T_to_start = None
                    if wp.until_slip is not None:  # the press is over: stop pushing at once
                        self._ref = T_so.copy()
                        self._corr_p[:] = 0.0
                        self._corr_r[:] = 0.0
                    if self._i >= len(self._plan):
                        self.finished = True
        # Integral-like correction: the impedance controller lags (gravity, contact), a person
        # pushes a little further until the part is where they want it.
        if wp.track_gain > 0:
            err_p = self._ref[:3, 3] - T_so[:3, 3]
            err_r = so3_log(self._ref[:3, :3] @ T_so[:3, :3].T)
            self._corr_p = np.clip(
                self._corr_p + wp.track_gain * err_p, -MAX_CORR_LIN, MAX_CORR_LIN
            )
            self._corr_r = np.clip(
                self._corr_r + wp.track_gain * err_r, -MAX_CORR_ANG, MAX_CORR_ANG
            )
        else:
            self._corr_p *= 0.5
            self._corr_r *= 0.5
        T_cmd = translate(self._ref, self._corr_p)
        T_cmd[:3, :3] = so3_exp(self._corr_r) @ T_cmd[:3, :3]
        T_cmd = self.shape_command(wp, T_cmd, T_so)
        if not deterministic and wp.tremor > 0:
            T_cmd = translate(T_cmd, self.rng.normal(0.0, TREMOR_STD * wp.tremor * self._tremor, 3))
        return self.command(T_cmd), state

    def _start_episode(self) -> None:
        self._planned_at = getattr(self.task, "reset_count", None)
        self._i = self._wait = self._held = self._steps = 0
        self._T_to_start = None
        self._ref = self.object_pose()
        self._corr_p = np.zeros(3)
        self._corr_r = np.zeros(3)
        self.finished = False
        self._plan = list(self.plan())
        if not self._plan:
            raise RuntimeError(f"{type(self).__name__}.plan() returned no waypoints")

"""The 7-arm bandit that adapts GrOMP's manifold dimension (paper, "7-Arm Bandit Adjustment").

Arm ``i`` (``i = 0..6``) means "project onto the first ``i`` PGA axes". The values start at the
prior ``Q_0(i) = 1 - L_proj^i``; after ``K`` task attempts with the selected arm, the reward is
the success rate ``R = alpha / (alpha + beta)`` and the selected arm's value is moved by a
constant step (non-stationary bandit, Sutton & Barto 2.5):

    Q_{k+1}(i*) = Q_k(i*) + gamma (R - Q_k(i*))

The arm is chosen epsilon-greedily: with probability ``epsilon`` uniformly among all seven arms,
otherwise ``argmax_i Q_k(i)``.
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Number of arms: manifold dimensions 0..6.
N_ARMS = 7
#: Version of the dict / JSON layout written by :meth:`ManifoldBandit.state_dict`.
STATE_VERSION = 1
_KIND = "gromp.ManifoldBandit"
_BIT_GENERATORS = {
    "PCG64": np.random.PCG64,
    "PCG64DXSM": np.random.PCG64DXSM,
    "MT19937": np.random.MT19937,
    "Philox": np.random.Philox,
    "SFC64": np.random.SFC64,
}


def _check_q(q: ArrayLike, name: str) -> NDArray[np.float64]:
    q = np.array(q, dtype=np.float64)
    if q.shape != (N_ARMS,):
        raise ValueError(f"{name} must have {N_ARMS} entries (arms 0..6), got shape {q.shape}")
    if not np.isfinite(q).all():
        raise ValueError(f"{name} contains NaN or inf")
    return q


class ManifoldBandit:
    """Epsilon-greedy, constant-step-size bandit over the manifold dimensions 0..6.

    One *iteration* ``k`` is ``trials_per_update`` (``K``) task attempts with the same arm:
    :meth:`select` draws a new arm only when no iteration is in progress and otherwise returns
    the arm of the running iteration; :meth:`record` adds one attempt's outcome and, after
    ``K`` of them, applies the update and ends the iteration. Every :meth:`record` must be
    preceded by a :meth:`select` (one selection per attempt); calling :meth:`select` twice without
    a :meth:`record` in between returns the same arm again (an attempt that was abandoned
    without an outcome is simply not counted).

    Greedy ties are broken deterministically by the lowest arm index (``np.argmax``).

    Args:
        q0: initial values ``Q_0``, 7 finite numbers (see :meth:`from_manifold`).
        step_size: ``gamma`` in ``(0, 1]`` (paper: 0.025).
        epsilon: exploration probability in ``[0, 1]`` (paper: 0.1).
        trials_per_update: ``K >= 1`` attempts per update (paper: 1).
        seed: seed or ``numpy.random.Generator`` for the exploration draws.

    Example:
        >>> b = ManifoldBandit([0.0, 0.8, 0.6, 0.5, 0.3, 0.2, 0.0], epsilon=0.0, seed=0)
        >>> b.select()
        1
        >>> b.record(False)
        >>> round(float(b.values[1]), 4)  # 0.8 + 0.025 * (0 - 0.8)
        0.78
    """

    def __init__(
        self,
        q0: ArrayLike,
        step_size: float = 0.025,
        epsilon: float = 0.1,
        trials_per_update: int = 1,
        seed: int | np.random.Generator | None = None,
    ) -> None:
        q0 = _check_q(q0, "q0")
        step_size = float(step_size)
        if not (np.isfinite(step_size) and 0.0 < step_size <= 1.0):
            raise ValueError(f"step_size must be in (0, 1], got {step_size}")
        epsilon = float(epsilon)
        if not (np.isfinite(epsilon) and 0.0 <= epsilon <= 1.0):
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon}")
        if (
            isinstance(trials_per_update, bool)
            or not isinstance(trials_per_update, int | np.integer)
            or trials_per_update < 1
        ):
            raise ValueError(f"trials_per_update must be an int >= 1, got {trials_per_update!r}")
        self.q0 = q0
        self.q0.flags.writeable = False
        self.step_size = step_size
        self.epsilon = epsilon
        self.trials_per_update = int(trials_per_update)
        if isinstance(seed, np.random.Generator):
            self.rng = seed
        else:
            self.rng = np.random.default_rng(seed)
        self._q = q0.copy()
        self._history: list[NDArray[np.float64]] = [q0.copy()]
        self._updates: list[tuple[int, float]] = []
        self._arm: int | None = None  # arm of the running iteration
        self._pending = False  # a select() awaits its record()
        self._successes = 0
        self._failures = 0

    @classmethod
    def from_manifold(cls, manifold: Any, **kwargs: Any) -> ManifoldBandit:
        """Bandit with the paper's prior ``Q_0(i) = 1 - L_proj^i`` of a :class:`TaskManifold`.

        ``kwargs`` go to the constructor.
        """
        return cls(1.0 - np.asarray(manifold.projection_loss(), dtype=np.float64), **kwargs)

    # ------------------------------------------------------------------ interaction

    def select(self) -> int:
        """Arm (manifold dimension) for the next attempt, epsilon-greedy over ``0..6``.

        Draws a new arm only at the start of an iteration; within an iteration (fewer than
        ``trials_per_update`` outcomes recorded) it returns the running arm.
        """
        if self._arm is None:
            if self.epsilon > 0.0 and self.rng.random() < self.epsilon:
                self._arm = int(self.rng.integers(N_ARMS))
            else:
                self._arm = int(np.argmax(self._q))
        self._pending = True
        return self._arm

    def record(self, success: bool) -> None:
        """Record the outcome of the attempt made with the last :meth:`select`'s arm.

        After ``trials_per_update`` outcomes the selected arm's value becomes
        ``Q + gamma (successes / trials - Q)``, the counts reset and the next :meth:`select`
        draws a new arm.

        Raises:
            RuntimeError: if no :meth:`select` precedes this call.
            TypeError: if ``success`` is not a bool (numpy bools are accepted).
        """
        if not self._pending or self._arm is None:
            raise RuntimeError("ManifoldBandit.record() called without a preceding select()")
        if not isinstance(success, bool | np.bool_):
            raise TypeError(f"success must be a bool, got {type(success).__name__}")
        self._pending = False
        if success:
            self._successes += 1
        else:
            self._failures += 1
        trials = self._successes + self._failures
        if trials >= self.trials_per_update:
            reward = self._successes / trials
            arm = self._arm
            self._q[arm] += self.step_size * (reward - self._q[arm])
            self._history.append(self._q.copy())
            self._updates.append((arm, reward))
            self._successes = self._failures = 0
            self._arm = None

    # ------------------------------------------------------------------ read-outs

    @property
    def values(self) -> NDArray[np.float64]:
        """Copy of the current values ``Q_k`` (7,)."""
        return self._q.copy()

    @property
    def history(self) -> NDArray[np.float64]:
        """``(n_updates + 1, 7)`` array: ``Q_0`` followed by ``Q`` after each update."""
        return np.stack(self._history)

    @property
    def updates(self) -> list[tuple[int, float]]:
        """``(arm, reward)`` of every update so far."""
        return list(self._updates)

    @property
    def current_arm(self) -> int | None:
        """Arm of the running iteration, or None between iterations."""
        return self._arm

    @property
    def greedy_arm(self) -> int:
        """``argmax_i Q(i)`` (lowest index on ties)."""
        return int(np.argmax(self._q))

    # ------------------------------------------------------------------ persistence

    def state_dict(self) -> dict[str, Any]:
        """JSON-serialisable snapshot of the whole state, including the RNG state."""
        bitgen = self.rng.bit_generator
        return {
            "kind": _KIND,
            "format_version": STATE_VERSION,
            "q0": self.q0.tolist(),
            "q": self._q.tolist(),
            "step_size": self.step_size,
            "epsilon": self.epsilon,
            "trials_per_update": self.trials_per_update,
            "history": [h.tolist() for h in self._history],
            "updates": [[a, r] for a, r in self._updates],
            "arm": self._arm,
            "pending": self._pending,
            "successes": self._successes,
            "failures": self._failures,
            "rng": {"bit_generator": type(bitgen).__name__, "state": bitgen.state},
        }

    @classmethod
    def from_state_dict(cls, state: dict[str, Any]) -> ManifoldBandit:
        """Rebuild a bandit from :meth:`state_dict`; it continues exactly where it stopped.

        Raises:
            ValueError: on another ``format_version``, a missing entry or inconsistent values.
        """
        if not isinstance(state, dict) or state.get("kind") != _KIND:
            raise ValueError("not a ManifoldBandit state (missing or wrong 'kind')")
        if state.get("format_version") != STATE_VERSION:
            raise ValueError(
                f"unsupported ManifoldBandit format_version {state.get('format_version')!r} "
                f"(this code reads version {STATE_VERSION})"
            )
        required = (
            "q0 q step_size epsilon trials_per_update history updates arm pending successes "
            "failures rng"
        ).split()
        missing = [k for k in required if k not in state]
        if missing:
            raise ValueError(f"ManifoldBandit state misses entries {missing}")
        rng_state = state["rng"]
        name = rng_state.get("bit_generator") if isinstance(rng_state, dict) else None
        if name not in _BIT_GENERATORS:
            raise ValueError(f"unsupported bit generator {name!r} in ManifoldBandit state")
        bitgen = _BIT_GENERATORS[name]()
        try:
            bitgen.state = rng_state["state"]
        except (TypeError, ValueError, KeyError) as e:
            raise ValueError(f"invalid RNG state in ManifoldBandit state: {e}") from e
        b = cls(
            state["q0"],
            step_size=state["step_size"],
            epsilon=state["epsilon"],
            trials_per_update=state["trials_per_update"],
            seed=np.random.Generator(bitgen),
        )
        b._q = _check_q(state["q"], "q")
        history = [_check_q(h, "history entry") for h in state["history"]]
        if not history:
            raise ValueError("ManifoldBandit state has an empty history")
        b._history = history
        b._updates = [(int(a), float(r)) for a, r in state["updates"]]
        arm = state["arm"]
        if arm is not None and not (isinstance(arm, int) and 0 <= arm < N_ARMS):
            raise ValueError(f"invalid arm {arm!r} in ManifoldBandit state")
        b._arm = arm
        b._pending = bool(state["pending"]) and arm is not None
        b._successes = int(state["successes"])
        b._failures = int(state["failures"])
        if b._successes < 0 or b._failures < 0:
            raise ValueError("negative trial counts in ManifoldBandit state")
        return b

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write :meth:`state_dict` as JSON to ``path``."""
        with open(path, "w", encoding="utf-8") as f:
            json.dump(self.state_dict(), f)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ManifoldBandit:
        """Read a bandit written by :meth:`save`.

        Raises:
            ValueError: if the file is not valid JSON (corrupt/truncated) or not a valid state.
        """
        try:
            with open(path, encoding="utf-8") as f:
                state = json.load(f)
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise ValueError(f"{path}: not a readable ManifoldBandit JSON file ({e})") from e
        try:
            return cls.from_state_dict(state)
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from e

    def __repr__(self) -> str:
        q = np.array2string(self._q, precision=3)
        return (
            f"ManifoldBandit(Q={q}, step_size={self.step_size}, epsilon={self.epsilon}, "
            f"K={self.trials_per_update}, updates={len(self._updates)})"
        )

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

from gromp_envs.safeio import atomic_write_json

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


_STATE_KEYS = (
    "q0 q step_size epsilon trials_per_update history updates arm pending successes failures rng"
).split()


def _real(x: Any, name: str) -> float:
    """A JSON number as float (booleans, strings and non-finite values refused)."""
    if isinstance(x, bool) or not isinstance(x, int | float | np.integer | np.floating):
        raise ValueError(f"ManifoldBandit state: {name} must be a number, got {x!r}")
    x = float(x)
    if not np.isfinite(x):
        raise ValueError(f"ManifoldBandit state: {name} must be finite, got {x!r}")
    return x


def _real_list(x: Any, name: str) -> list[float]:
    if not isinstance(x, list | tuple):
        raise ValueError(f"ManifoldBandit state: {name} must be a list of numbers, got {x!r}")
    return [_real(v, f"{name}[{i}]") for i, v in enumerate(x)]


def _count(x: Any, name: str, minimum: int = 1) -> int:
    """A JSON integer (``3`` or ``3.0``; not ``2.5``, ``True`` or ``"3"``) >= ``minimum``."""
    if isinstance(x, float | np.floating) and np.isfinite(x) and float(x).is_integer():
        x = int(x)
    if isinstance(x, bool) or not isinstance(x, int | np.integer) or x < minimum:
        raise ValueError(f"ManifoldBandit state: {name} must be an integer >= {minimum}, got {x!r}")
    return int(x)


def _arm(x: Any, name: str) -> int:
    if isinstance(x, bool) or not isinstance(x, int | np.integer) or not 0 <= x < N_ARMS:
        raise ValueError(f"ManifoldBandit state: {name} must be an integer 0..6, got {x!r}")
    return int(x)


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"JSON constant {name} is not allowed in a ManifoldBandit file")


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

        The state is checked strictly, as if it came from an untrusted file: numbers must be
        JSON numbers of the right kind (no booleans for counts or arms, no fractional counts,
        no strings), every value in range, no unknown entries, and the values and history must
        be the ones the recorded updates produce from ``q0`` (an edited value is refused).

        Raises:
            ValueError: on another ``format_version``, a missing or unknown entry, a value of
                the wrong type or out of range, or an inconsistent history (the entry is named).
        """
        if not isinstance(state, dict) or state.get("kind") != _KIND:
            raise ValueError("not a ManifoldBandit state (missing or wrong 'kind')")
        if state.get("format_version") != STATE_VERSION or isinstance(
            state.get("format_version"), bool
        ):
            raise ValueError(
                f"unsupported ManifoldBandit format_version {state.get('format_version')!r} "
                f"(this code reads version {STATE_VERSION})"
            )
        missing = [k for k in _STATE_KEYS if k not in state]
        if missing:
            raise ValueError(f"ManifoldBandit state misses entries {missing}")
        unknown = sorted(set(state) - set(_STATE_KEYS) - {"kind", "format_version"})
        if unknown:
            raise ValueError(f"ManifoldBandit state has unknown entries {unknown}")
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
            _real_list(state["q0"], "q0"),
            step_size=_real(state["step_size"], "step_size"),
            epsilon=_real(state["epsilon"], "epsilon"),
            trials_per_update=_count(state["trials_per_update"], "trials_per_update"),
            seed=np.random.Generator(bitgen),
        )
        K = b.trials_per_update
        b._q = _check_q(_real_list(state["q"], "q"), "q")
        if not isinstance(state["history"], list) or not state["history"]:
            raise ValueError("ManifoldBandit state has an empty or invalid history")
        b._history = [
            _check_q(_real_list(h, f"history[{k}]"), f"history[{k}]")
            for k, h in enumerate(state["history"])
        ]
        if not isinstance(state["updates"], list):
            raise ValueError("ManifoldBandit state: updates must be a list of [arm, reward]")
        updates = []
        for k, u in enumerate(state["updates"]):
            if not isinstance(u, list | tuple) or len(u) != 2:
                raise ValueError(f"ManifoldBandit state: updates[{k}] must be [arm, reward]")
            arm_k = _arm(u[0], f"updates[{k}] arm")
            reward = _real(u[1], f"updates[{k}] reward")
            if not 0.0 <= reward <= 1.0 or abs(reward * K - round(reward * K)) > 1e-9:
                raise ValueError(
                    f"ManifoldBandit state: updates[{k}] reward {reward!r} is not a success "
                    f"rate of {K} trial(s)"
                )
            updates.append((arm_k, reward))
        b._updates = updates
        b._check_history()
        arm = state["arm"]
        if arm is not None:
            arm = _arm(arm, "arm")
        b._arm = arm
        pending = state["pending"]
        if not isinstance(pending, bool):
            raise ValueError(
                f"ManifoldBandit state: pending must be true or false, got {pending!r}"
            )
        b._successes = _count(state["successes"], "successes", minimum=0)
        b._failures = _count(state["failures"], "failures", minimum=0)
        trials = b._successes + b._failures
        if trials >= K:
            raise ValueError(
                f"ManifoldBandit state: {trials} outcomes recorded in the running iteration, "
                f"but an iteration ends after trials_per_update={K}"
            )
        if arm is None and (trials or pending):
            raise ValueError(
                "ManifoldBandit state: outcomes or a pending selection without a running arm"
            )
        b._pending = pending
        return b

    def _check_history(self) -> None:
        """Refuse a history that the recorded updates do not produce from ``q0``."""
        if len(self._history) != len(self._updates) + 1:
            raise ValueError(
                f"ManifoldBandit state: {len(self._history)} history entries for "
                f"{len(self._updates)} updates (expected one more)"
            )
        if not np.array_equal(self._history[0], self.q0):
            raise ValueError("ManifoldBandit state: history[0] differs from q0")
        q = self.q0.copy()
        for k, (arm, reward) in enumerate(self._updates):
            q[arm] += self.step_size * (reward - q[arm])
            if not np.allclose(self._history[k + 1], q, rtol=0.0, atol=1e-12):
                raise ValueError(
                    f"ManifoldBandit state: history[{k + 1}] is not what update {k} "
                    f"(arm {arm}, reward {reward}) gives"
                )
        if not np.allclose(self._q, q, rtol=0.0, atol=1e-12):
            raise ValueError("ManifoldBandit state: q differs from the result of the updates")

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write :meth:`state_dict` as JSON to ``path``, atomically.

        The state goes to a temporary file in the same folder that then replaces ``path``, so
        an interrupted save leaves the previous file intact.
        """
        atomic_write_json(path, self.state_dict(), allow_nan=False)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> ManifoldBandit:
        """Read a bandit written by :meth:`save` (checked as in :meth:`from_state_dict`).

        Raises:
            FileNotFoundError: if ``path`` does not exist.
            ValueError: naming ``path``, if the file is not valid JSON (corrupt/truncated) or
                not a valid state.
        """
        try:
            with open(path, encoding="utf-8") as f:
                state = json.load(f, parse_constant=_refuse_constant)
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise ValueError(f"{path}: not a readable ManifoldBandit JSON file ({e})") from e
        except ValueError as e:  # NaN / Infinity in the file
            raise ValueError(f"{path}: {e}") from e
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

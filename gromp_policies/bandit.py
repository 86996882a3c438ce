"""The 7-arm bandit that adapts GrOMP's manifold dimension (paper, "7-Arm Bandit Adjustment").

Arm ``i`` (``i = 0..6``) means "project onto the first ``i`` PGA axes"; arm 6 is "no
projection" (the policy alone). The prior is ``Q_0(i) = 1 - L_proj^i``. One *iteration* is
``K`` task attempts with the selected arm; its reward is the success rate
``R = alpha / (alpha + beta)``. :data:`RULES` are the ways to pick the next arm:

* ``"paper"``: the paper's rule. Values start at ``Q_0`` and the selected arm's value moves by a
  constant step (non-stationary bandit, Sutton & Barto 2.5),
  ``Q_{k+1}(i*) = Q_k(i*) + gamma (R - Q_k(i*))``; the arm is chosen epsilon-greedily (with
  probability ``epsilon`` uniformly among all seven arms, otherwise ``argmax_i Q_k(i)``).
* ``"thompson"``: Beta-Bernoulli Thompson sampling. Arm ``i`` has a ``Beta(a_i, b_i)``
  posterior of its success rate, starting at the pseudo-counts ``a_i = 1 + n0 m_i``,
  ``b_i = 1 + n0 (1 - m_i)`` of :func:`beta_prior` (``m = clip(Q_0, 0, 1)``, prior strength
  ``n0``) with an optimistic ``m_6 = max(m)``: the paper's loss makes ``Q_0(6) = 0``, but the
  policy alone is not known to fail. Each iteration draws one sample per arm and takes the
  largest; an iteration adds its successes to ``a`` and its failures to ``b``.
* ``"ucb"``: UCB1 on the same posterior: the arm maximising
  ``a_i / n_i + c sqrt(2 ln N / n_i)`` with ``n_i = a_i + b_i`` and ``N = sum_i n_i``.

Why the default is not the paper's rule: ``Q_0(6) = 0`` means "no projection" is reached only
by exploration (``epsilon / 7`` per iteration), and with ``gamma = 0.025`` the values barely
move in 20-60 trials, so a GrOMP that projects where projecting hurts cannot switch it off.
``python -m benchmarks.bandit_rules --runs 4000 --seed 0`` (:mod:`benchmarks.bandit_rules`)
simulates the rules on the paper's prior shapes (scenarios: per-arm success probabilities where
low dims hurt, where projection helps, where only "off" works, random ones) and chooses
:data:`DEFAULT_RULE` as the smallest worst-case final gap ``max(p) - p[greedy arm]`` after 60
trials among the rules within 0.02 of the best mean success over 20 trials:

* ``"paper"`` (gamma 0.025, epsilon 0.1): worst-case gap 0.80 ("only off works": it never
  leaves the prior's arm), mean success over 20 trials 0.43.
* ``"thompson"``, ``n0`` = 1, 2, 4: worst-case gap 0.023-0.040, but mean success over 20
  trials only 0.57-0.59 (it keeps sampling arms it has barely tried).
* ``"ucb"``, ``n0 = 1``, ``c = 0.3``: worst-case gap 0.023 and mean success 0.667 over 20 trials
  (0.707 over 60); the best mean success, 0.679 (``n0 = 4``, ``c = 0.3``), has a worst-case gap
  of 0.052. Hence ``DEFAULT_RULE = "ucb"`` with ``prior_strength = 1``, ``ucb_scale = 0.3``. The
  UCB choice is deterministic given the outcomes: it draws nothing from the RNG.

Size: one module (over 500 lines) because the three rules share the iteration bookkeeping and
one strict state format whose loader replays the updates through the rule; split, the rules and
their file format would drift apart.
"""

from __future__ import annotations

import json
import numbers
import os
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gromp_envs.atomic_files import atomic_write_json

#: Number of arms: manifold dimensions 0..6.
N_ARMS = 7
#: Arm-selection rules (see the module docstring).
RULES = ("paper", "thompson", "ucb")
#: Rule of :meth:`ManifoldBandit.from_prior` / :meth:`ManifoldBandit.from_manifold`.
DEFAULT_RULE = "ucb"
#: Default prior strength ``n0`` (pseudo-trials of the prior) of ``"thompson"`` and ``"ucb"``.
DEFAULT_PRIOR_STRENGTH = 1.0
#: Default exploration scale ``c`` of ``"ucb"``.
DEFAULT_UCB_SCALE = 0.3
#: Version of the dict / JSON layout written by :meth:`ManifoldBandit.state_dict`.
STATE_VERSION = 2
_KIND = "gromp.ManifoldBandit"
_BIT_GENERATORS = {
    "PCG64": np.random.PCG64,
    "PCG64DXSM": np.random.PCG64DXSM,
    "MT19937": np.random.MT19937,
    "Philox": np.random.Philox,
    "SFC64": np.random.SFC64,
}
#: Parameters of each rule (constructor keywords) and its defaults.
_PARAMS: dict[str, dict[str, float]] = {
    "paper": {"step_size": 0.025, "epsilon": 0.1},
    "thompson": {"prior_strength": DEFAULT_PRIOR_STRENGTH},
    "ucb": {"prior_strength": DEFAULT_PRIOR_STRENGTH, "ucb_scale": DEFAULT_UCB_SCALE},
}
_COMMON_KEYS = "q0 trials_per_update history updates arm pending successes failures rng".split()


def _state_keys(rule: str) -> list[str]:
    counts = ["q"] if rule == "paper" else ["alpha", "beta"]
    return _COMMON_KEYS + list(_PARAMS[rule]) + counts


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


def _check_param(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    x = float(value)
    ok = {
        "step_size": 0.0 < x <= 1.0,
        "epsilon": 0.0 <= x <= 1.0,
        "prior_strength": x >= 0.0,
        "ucb_scale": x >= 0.0,
    }[name]
    if not (np.isfinite(x) and ok):
        rng = {"step_size": "(0, 1]", "epsilon": "[0, 1]"}.get(name, "[0, inf) (finite)")
        raise ValueError(f"{name} must be in {rng}, got {value!r}")
    return x


def beta_prior(q0: ArrayLike, prior_strength: float) -> tuple[NDArray[np.float64], ...]:
    """Beta pseudo-counts ``(a, b)`` of the ``"thompson"`` / ``"ucb"`` prior.

    Args:
        q0: prior values, shape ``(..., 7)``; ``m = clip(q0, 0, 1)`` is the prior mean, except
            for arm 6 ("no projection"), whose mean is the optimistic ``max(m)``.
        prior_strength: ``n0 >= 0``, how many trials the prior is worth.

    Returns:
        ``a = 1 + n0 m`` and ``b = 1 + n0 (1 - m)``, each of the shape of ``q0``.
    """
    m = np.clip(np.asarray(q0, dtype=np.float64), 0.0, 1.0)
    m[..., N_ARMS - 1] = m.max(axis=-1)
    return 1.0 + prior_strength * m, 1.0 + prior_strength * (1.0 - m)


def thompson_arms(a: NDArray[np.float64], b: NDArray[np.float64], rng: np.random.Generator) -> Any:
    """Thompson choice: argmax over the last axis of one ``Beta(a, b)`` sample per arm.

    Works on one bandit (shape ``(7,)``, returns an int-like) or a batch (``(n, 7)``).
    """
    return np.argmax(rng.beta(a, b), axis=-1)


def ucb_arms(a: NDArray[np.float64], b: NDArray[np.float64], scale: float) -> Any:
    """UCB1 choice: argmax of ``a/n + scale sqrt(2 ln N / n)``, ``n = a + b``, ``N = sum n``."""
    n = a + b
    bonus = np.sqrt(2.0 * np.log(n.sum(axis=-1, keepdims=True)) / n)
    return np.argmax(a / n + scale * bonus, axis=-1)


class ManifoldBandit:
    """Bandit over the manifold dimensions 0..6 with one of the :data:`RULES`.

    One *iteration* ``k`` is ``trials_per_update`` (``K``) task attempts with the same arm:
    :meth:`select` draws a new arm only when no iteration is in progress and otherwise returns
    the arm of the running iteration; :meth:`record` adds one attempt's outcome and, after
    ``K`` of them, applies the update and ends the iteration. Every :meth:`record` must be
    preceded by a :meth:`select` (one selection per attempt); calling :meth:`select` twice without
    a :meth:`record` in between returns the same arm again (an attempt that was abandoned
    without an outcome is simply not counted).

    The constructor's rule is ``"paper"`` (so ``ManifoldBandit(q0, step_size=..., epsilon=...)``
    is the paper's bandit); :meth:`from_prior` and :meth:`from_manifold` default to
    :data:`DEFAULT_RULE`, the rule to use with ``GrOMPWrapper`` and in the sweep. Each rule takes
    only its own parameters: ``step_size`` and ``epsilon`` belong to ``"paper"`` (Thompson
    sampling and UCB explore through their posterior, so an epsilon would only add uniform
    draws of arms known to fail), ``prior_strength`` to ``"thompson"`` and ``"ucb"``,
    ``ucb_scale`` to ``"ucb"``; another rule's parameter is refused. Ties of the greedy arm are
    broken by the lowest index (``np.argmax``).

    Args:
        q0: prior values ``Q_0``, 7 finite numbers (see :meth:`from_manifold`).
        step_size: ``"paper"``: ``gamma`` in ``(0, 1]`` (default and paper: 0.025).
        epsilon: ``"paper"``: exploration probability in ``[0, 1]`` (default and paper: 0.1).
        trials_per_update: ``K >= 1`` attempts per update (paper: 1).
        seed: seed or ``numpy.random.Generator`` for the exploration / Thompson draws.
        rule: one of :data:`RULES`.
        prior_strength: ``"thompson"``/``"ucb"``: ``n0 >= 0`` (default
            :data:`DEFAULT_PRIOR_STRENGTH`), see :func:`beta_prior`.
        ucb_scale: ``"ucb"``: exploration scale ``c >= 0`` (default :data:`DEFAULT_UCB_SCALE`).

    Raises:
        ValueError: for an unknown rule, a parameter of another rule, or a value out of range.

    Example:
        >>> b = ManifoldBandit([0.0, 0.8, 0.6, 0.5, 0.3, 0.2, 0.0], epsilon=0.0, seed=0)
        >>> b.select()
        1
        >>> b.record(False)
        >>> round(float(b.values[1]), 4)  # 0.8 + 0.025 * (0 - 0.8)
        0.78
    """

    RULES = RULES
    DEFAULT_RULE = DEFAULT_RULE

    def __init__(
        self,
        q0: ArrayLike,
        step_size: float | None = None,
        epsilon: float | None = None,
        trials_per_update: int = 1,
        seed: int | np.random.Generator | None = None,
        *,
        rule: str = "paper",
        prior_strength: float | None = None,
        ucb_scale: float | None = None,
    ) -> None:
        q0 = _check_q(q0, "q0")
        if not isinstance(rule, str) or rule not in RULES:
            raise ValueError(f"unknown bandit rule {rule!r}; choose one of {', '.join(RULES)}")
        given = {
            "step_size": step_size,
            "epsilon": epsilon,
            "prior_strength": prior_strength,
            "ucb_scale": ucb_scale,
        }
        for name, value in given.items():
            if value is not None and name not in _PARAMS[rule]:
                owners = [r for r in RULES if name in _PARAMS[r]]
                raise ValueError(
                    f"{name} is a parameter of rule {' / '.join(map(repr, owners))}, not of "
                    f"rule {rule!r} (whose parameters are {', '.join(_PARAMS[rule])})"
                )
        params = {
            k: _check_param(k, given[k] if given[k] is not None else d)
            for k, d in _PARAMS[rule].items()
        }
        if (
            isinstance(trials_per_update, bool)
            or not isinstance(trials_per_update, int | np.integer)
            or trials_per_update < 1
        ):
            raise ValueError(f"trials_per_update must be an int >= 1, got {trials_per_update!r}")
        self.rule = rule
        self.q0 = q0
        self.q0.flags.writeable = False
        self.step_size: float | None = params.get("step_size")
        self.epsilon: float | None = params.get("epsilon")
        self.prior_strength: float | None = params.get("prior_strength")
        self.ucb_scale: float | None = params.get("ucb_scale")
        self.trials_per_update = int(trials_per_update)
        if isinstance(seed, np.random.Generator):
            self.rng = seed
        else:
            self.rng = np.random.default_rng(seed)
        self._q = q0.copy()  # "paper": the values
        self._a = self._b = np.zeros(0)  # "thompson" / "ucb": the Beta counts
        if rule != "paper":
            self._a, self._b = beta_prior(q0, self.prior_strength)
        self._history: list[NDArray[np.float64]] = [self.values]
        self._updates: list[tuple[int, float]] = []
        self._arm: int | None = None  # arm of the running iteration
        self._pending = False  # a select() awaits its record()
        self._successes = 0
        self._failures = 0

    @property
    def params(self) -> dict[str, float]:
        """The rule's parameters by name (e.g. ``{"prior_strength": 2.0}``)."""
        return {k: getattr(self, k) for k in _PARAMS[self.rule]}

    @classmethod
    def from_prior(
        cls,
        q0: ArrayLike,
        rule: str = DEFAULT_RULE,
        seed: int | np.random.Generator | None = None,
        **kwargs: Any,
    ) -> ManifoldBandit:
        """Bandit with prior values ``q0`` and, by default, :data:`DEFAULT_RULE`.

        ``kwargs`` (the rule's parameters, ``trials_per_update``) go to the constructor.
        """
        return cls(q0, seed=seed, rule=rule, **kwargs)

    @classmethod
    def from_manifold(
        cls, manifold: Any, rule: str = DEFAULT_RULE, **kwargs: Any
    ) -> ManifoldBandit:
        """Bandit with the paper's prior ``Q_0(i) = 1 - L_proj^i`` of a :class:`TaskManifold`.

        ``rule`` defaults to :data:`DEFAULT_RULE`; ``kwargs`` go to :meth:`from_prior`
        (``rule="paper"`` takes ``step_size`` / ``epsilon``).
        """
        q0 = 1.0 - np.asarray(manifold.projection_loss(), dtype=np.float64)
        return cls.from_prior(q0, rule=rule, **kwargs)

    # ------------------------------------------------------------------ interaction

    def select(self) -> int:
        """Arm (manifold dimension) for the next attempt, chosen by the rule over ``0..6``.

        Draws a new arm only at the start of an iteration; within an iteration (fewer than
        ``trials_per_update`` outcomes recorded) it returns the running arm.
        """
        if self._arm is None:
            if self.rule == "thompson":
                self._arm = int(thompson_arms(self._a, self._b, self.rng))
            elif self.rule == "ucb":
                self._arm = int(ucb_arms(self._a, self._b, self.ucb_scale))
            elif self.epsilon > 0.0 and self.rng.random() < self.epsilon:
                self._arm = int(self.rng.integers(N_ARMS))
            else:
                self._arm = int(np.argmax(self._q))
        self._pending = True
        return self._arm

    def record(self, success: bool) -> None:
        """Record the outcome of the attempt made with the last :meth:`select`'s arm.

        After ``trials_per_update`` outcomes the selected arm is updated (``"paper"``:
        ``Q + gamma (successes / trials - Q)``; otherwise the successes and failures are added
        to its Beta counts), the counts reset and the next :meth:`select` draws a new arm.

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
            self._update(self._arm, self._successes / trials)
            self._successes = self._failures = 0
            self._arm = None

    def _update(self, arm: int, reward: float) -> None:
        """Apply one iteration's success rate ``reward`` to ``arm`` (also used to replay)."""
        if self.rule == "paper":
            self._q[arm] += self.step_size * (reward - self._q[arm])
        else:
            wins = round(reward * self.trials_per_update)
            self._a[arm] += wins
            self._b[arm] += self.trials_per_update - wins
        self._history.append(self.values)
        self._updates.append((arm, reward))

    # ------------------------------------------------------------------ read-outs

    @property
    def values(self) -> NDArray[np.float64]:
        """Copy of the current values (7,): ``Q_k`` (``"paper"``) or posterior means."""
        if self.rule == "paper":
            return self._q.copy()
        return self._a / (self._a + self._b)

    @property
    def counts(self) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """Copies of the Beta counts ``(a, b)`` (prior included); None for ``"paper"``."""
        return None if self.rule == "paper" else (self._a.copy(), self._b.copy())

    @property
    def history(self) -> NDArray[np.float64]:
        """``(n_updates + 1, 7)`` array: the starting values, then the values after each update.

        The starting values are ``Q_0`` for ``"paper"``, the prior means otherwise.
        """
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
        """``argmax_i`` of :attr:`values` (lowest index on ties)."""
        return int(np.argmax(self.values))

    # ------------------------------------------------------------------ persistence

    def state_dict(self) -> dict[str, Any]:
        """JSON-serialisable snapshot of the whole state, including the RNG state."""
        bitgen = self.rng.bit_generator
        state = {"kind": _KIND, "format_version": STATE_VERSION, "rule": self.rule}
        state.update(self.params)
        if self.rule == "paper":
            state["q"] = self._q.tolist()
        else:
            state.update(alpha=self._a.tolist(), beta=self._b.tolist())
        return state | {
            "q0": self.q0.tolist(),
            "trials_per_update": self.trials_per_update,
            "history": [h.tolist() for h in self._history],
            "updates": [[a, r] for a, r in self._updates],
            "arm": self._arm,
            "pending": self._pending,
            "successes": self._successes,
            "failures": self._failures,
            "rng": {"bit_generator": type(bitgen).__name__, "state": _plain(bitgen.state)},
        }

    @classmethod
    def from_state_dict(cls, state: dict[str, Any]) -> ManifoldBandit:
        """Rebuild a bandit from :meth:`state_dict`; it continues exactly where it stopped.

        The state is checked strictly, as if it came from an untrusted file: numbers must be
        JSON numbers of the right kind (no booleans for counts or arms, no fractional counts,
        no strings), every value in range, no unknown entries (nor another rule's), and the
        values, Beta counts and history must be the ones the recorded updates produce when
        replayed through the rule from ``q0`` (an edited value is refused). A version-1 state
        (written before there were rules) is read as rule ``"paper"``.

        Raises:
            ValueError: on an unsupported ``format_version`` or rule, a missing or unknown entry,
                a value of the wrong type or out of range, or an inconsistent history or count
                (the entry is named).
        """
        if not isinstance(state, dict) or state.get("kind") != _KIND:
            raise ValueError("not a ManifoldBandit state (missing or wrong 'kind')")
        version = state.get("format_version")
        if isinstance(version, bool) or version not in (1, STATE_VERSION):
            raise ValueError(
                f"unsupported ManifoldBandit format_version {version!r} "
                f"(this code reads versions 1 and {STATE_VERSION})"
            )
        rule = state.get("rule", "paper") if version == STATE_VERSION else "paper"
        if not isinstance(rule, str) or rule not in RULES:
            raise ValueError(f"ManifoldBandit state: unknown rule {rule!r} (one of {RULES})")
        keys = _state_keys(rule) + (["rule"] if version == STATE_VERSION else [])
        missing = [k for k in keys if k not in state]
        if missing:
            raise ValueError(f"ManifoldBandit state misses entries {missing}")
        unknown = sorted(set(state) - set(keys) - {"kind", "format_version"})
        if unknown:
            raise ValueError(f"ManifoldBandit state ({rule!r}) has unknown entries {unknown}")
        rng_state = state["rng"]
        name = rng_state.get("bit_generator") if isinstance(rng_state, dict) else None
        if name not in _BIT_GENERATORS:
            raise ValueError(f"unsupported bit generator {name!r} in ManifoldBandit state")
        bitgen = _BIT_GENERATORS[name]()
        try:
            bitgen.state = rng_state["state"]
        except (TypeError, ValueError, KeyError) as e:
            raise ValueError(f"invalid RNG state in ManifoldBandit state: {e}") from e
        q0 = _real_list(state["q0"], "q0")
        params = {k: _real(state[k], k) for k in _PARAMS[rule]}
        K = _count(state["trials_per_update"], "trials_per_update")
        b = cls(q0, trials_per_update=K, seed=np.random.Generator(bitgen), rule=rule, **params)
        if not isinstance(state["history"], list) or not state["history"]:
            raise ValueError("ManifoldBandit state has an empty or invalid history")
        history = [
            _check_q(_real_list(h, f"history[{k}]"), f"history[{k}]")
            for k, h in enumerate(state["history"])
        ]
        if not isinstance(state["updates"], list):
            raise ValueError("ManifoldBandit state: updates must be a list of [arm, reward]")
        replay = cls(q0, trials_per_update=K, seed=0, rule=rule, **params)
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
            replay._update(arm_k, reward)
        _check_replay(history, replay)
        b._history, b._updates = history, replay._updates
        for key, attr in (("q", "_q"), ("alpha", "_a"), ("beta", "_b")):
            if key in state:
                stored = _check_q(_real_list(state[key], key), key)
                if not np.allclose(stored, getattr(replay, attr), rtol=0.0, atol=1e-12):
                    raise ValueError(
                        f"ManifoldBandit state: {key} differs from the result of the updates"
                    )
                setattr(b, attr, stored)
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
        if os.path.isdir(path):
            raise ValueError(f"{path}: is a folder, not a ManifoldBandit JSON file")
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
        q = np.array2string(self.values, precision=3)
        params = ", ".join(f"{k}={v}" for k, v in self.params.items())
        return (
            f"ManifoldBandit(rule={self.rule!r}, values={q}, {params}, "
            f"K={self.trials_per_update}, updates={len(self._updates)})"
        )


def _plain(value: Any) -> Any:
    """A bit generator's state with numpy arrays and scalars as JSON lists and numbers (MT19937,
    Philox and SFC64 hold arrays; their ``state`` setter takes the lists back)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    return value


def _check_replay(history: list[NDArray[np.float64]], replay: ManifoldBandit) -> None:
    """Refuse a history that the recorded updates, replayed through the rule, do not produce."""
    n = len(replay._updates)
    if len(history) != n + 1:
        raise ValueError(
            f"ManifoldBandit state: {len(history)} history entries for {n} updates "
            "(expected one more)"
        )
    for k, (h, ref) in enumerate(zip(history, replay._history, strict=True)):
        if not np.allclose(h, ref, rtol=0.0, atol=1e-12):
            what = "the starting values" if k == 0 else f"what update {k - 1} gives"
            raise ValueError(f"ManifoldBandit state: history[{k}] is not {what}")

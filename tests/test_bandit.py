"""Tests of gromp_policies.bandit.ManifoldBandit."""

import doctest
import json

import numpy as np
import pytest

import gromp_policies.bandit
from gromp_policies.bandit import N_ARMS, ManifoldBandit
from gromp_policies.lie import se3_exp
from gromp_policies.manifold import TaskManifold

Q0 = np.array([0.0, 0.8, 0.6, 0.5, 0.3, 0.2, 0.0])


def test_update_rule_matches_hand_computation():
    b = ManifoldBandit(Q0, step_size=0.1, epsilon=0.0, trials_per_update=1)
    assert b.select() == 1
    b.record(True)  # Q1 = 0.8 + 0.1 * (1 - 0.8) = 0.82
    assert b.values[1] == pytest.approx(0.82)
    assert b.select() == 1
    b.record(False)  # 0.82 + 0.1 * (0 - 0.82) = 0.738
    assert b.values[1] == pytest.approx(0.738)
    np.testing.assert_allclose(b.history, [Q0, Q0 + [0, 0.02, 0, 0, 0, 0, 0], b.values])
    assert b.updates == [(1, 1.0), (1, 0.0)]
    np.testing.assert_array_equal(np.delete(b.values, 1), np.delete(Q0, 1))


def test_trials_per_update_uses_success_rate():
    b = ManifoldBandit(Q0, step_size=0.5, epsilon=0.0, trials_per_update=3)
    outcomes = [True, False, True]
    for k, o in enumerate(outcomes):
        assert b.select() == 1
        b.record(o)
        if k < 2:
            np.testing.assert_array_equal(b.values, Q0)  # no update yet
            assert b.current_arm == 1
    # R = 2/3; Q = 0.8 + 0.5 * (2/3 - 0.8)
    assert b.values[1] == pytest.approx(0.8 + 0.5 * (2 / 3 - 0.8))
    assert b.current_arm is None
    assert len(b.history) == 2


def test_arm_is_kept_within_an_iteration():
    b = ManifoldBandit(Q0, epsilon=1.0, trials_per_update=4, seed=3)
    arm = b.select()
    for _ in range(3):
        b.record(True)
        assert b.select() == arm
    b.record(True)
    assert b.current_arm is None


def test_epsilon_zero_is_greedy_and_ties_lowest_index():
    b = ManifoldBandit(Q0, step_size=1.0, epsilon=0.0)
    picks = []
    for _ in range(5):
        picks.append(b.select())
        b.record(False)  # step 1: the chosen arm's value drops to 0
    assert picks == [1, 2, 3, 4, 5]
    tie = ManifoldBandit([0.5] * 7, epsilon=0.0)
    assert tie.select() == 0


def test_epsilon_one_explores_uniformly():
    b = ManifoldBandit(Q0, epsilon=1.0, seed=123)
    n = 7000
    counts = np.zeros(N_ARMS)
    for _ in range(n):
        counts[b.select()] += 1
        b.record(True)
    expected = n / N_ARMS
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert chi2 < 22.46  # chi-square, 6 dof, p = 0.001
    assert counts.min() > 0


def test_epsilon_fraction_of_exploration():
    b = ManifoldBandit(Q0, step_size=1e-9, epsilon=0.3, seed=5)
    picks = []
    for _ in range(4000):
        picks.append(b.select())
        b.record(True)
    non_greedy = np.mean(np.array(picks) != 1)
    assert non_greedy == pytest.approx(0.3 * 6 / 7, abs=0.03)


def test_seeded_determinism():
    def run(seed):
        b = ManifoldBandit(Q0, epsilon=0.5, seed=seed)
        rng = np.random.default_rng(0)
        out = []
        for _ in range(50):
            out.append(b.select())
            b.record(bool(rng.random() < 0.5))
        return out, b.values

    a, qa = run(7)
    b, qb = run(7)
    c, _ = run(8)
    assert a == b and np.array_equal(qa, qb)
    assert a != c


def _drive(b, n, rng):
    picks = []
    for _ in range(n):
        picks.append(b.select())
        b.record(bool(rng.random() < 0.6))
    return picks


@pytest.mark.parametrize("mid_iteration", [False, True])
def test_save_load_continues_identically(tmp_path, mid_iteration):
    b = ManifoldBandit(Q0, epsilon=0.4, trials_per_update=3, seed=11)
    _drive(b, 10, np.random.default_rng(1))
    if mid_iteration:
        b.select()  # a pending selection survives the round trip
    path = tmp_path / "bandit.json"
    b.save(path)
    c = ManifoldBandit.load(path)
    d = ManifoldBandit.from_state_dict(json.loads(json.dumps(b.state_dict())))
    np.testing.assert_array_equal(c.values, b.values)
    np.testing.assert_array_equal(c.history, b.history)
    if mid_iteration:
        for x in (b, c, d):
            x.record(True)
    ref = _drive(b, 40, np.random.default_rng(2))
    assert _drive(c, 40, np.random.default_rng(2)) == ref
    assert _drive(d, 40, np.random.default_rng(2)) == ref
    np.testing.assert_array_equal(c.values, b.values)
    np.testing.assert_array_equal(d.history, b.history)


def test_load_errors(tmp_path):
    b = ManifoldBandit(Q0, seed=0)
    state = b.state_dict()
    with pytest.raises(ValueError, match="format_version"):
        ManifoldBandit.from_state_dict({**state, "format_version": 99})
    with pytest.raises(ValueError, match="kind"):
        ManifoldBandit.from_state_dict({**state, "kind": "other"})
    with pytest.raises(ValueError, match="misses"):
        ManifoldBandit.from_state_dict({k: v for k, v in state.items() if k != "q"})
    with pytest.raises(ValueError, match="bit generator"):
        ManifoldBandit.from_state_dict({**state, "rng": {"bit_generator": "os.system"}})
    with pytest.raises(ValueError, match="q must have 7"):
        ManifoldBandit.from_state_dict({**state, "q": [0.0] * 6})
    bad = tmp_path / "bad.json"
    b.save(bad)
    bad.write_text(bad.read_text()[:40])
    with pytest.raises(ValueError, match="not a readable"):
        ManifoldBandit.load(bad)


def test_input_validation():
    with pytest.raises(ValueError, match="7 entries"):
        ManifoldBandit([0.1] * 6)
    with pytest.raises(ValueError, match="NaN"):
        ManifoldBandit([0.1] * 6 + [np.nan])
    for eps in (-0.1, 1.5, np.nan):
        with pytest.raises(ValueError, match="epsilon"):
            ManifoldBandit(Q0, epsilon=eps)
    for g in (0.0, 1.5):
        with pytest.raises(ValueError, match="step_size"):
            ManifoldBandit(Q0, step_size=g)
    for k in (0, 1.5, True):
        with pytest.raises(ValueError, match="trials_per_update"):
            ManifoldBandit(Q0, trials_per_update=k)
    b = ManifoldBandit(Q0)
    with pytest.raises(RuntimeError, match="select"):
        b.record(True)
    b.select()
    with pytest.raises(TypeError, match="bool"):
        b.record(1)
    b.record(np.bool_(True))
    with pytest.raises(RuntimeError, match="select"):
        b.record(True)


def test_from_manifold_prior():
    s = np.linspace(-1, 1, 30)[:, None]
    m = TaskManifold.fit(se3_exp(s * np.array([0, 0, 1.0, 0, 0, 4e-4])))
    b = ManifoldBandit.from_manifold(m, epsilon=0.0, seed=0)
    np.testing.assert_allclose(b.values, 1.0 - m.projection_loss())
    assert b.greedy_arm == m.best_dim == b.select()
    assert b.epsilon == 0.0


def test_doctests():
    assert doctest.testmod(gromp_policies.bandit).failed == 0

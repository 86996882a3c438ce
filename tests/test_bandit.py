"""Tests of gromp_policies.bandit.ManifoldBandit."""

import doctest
import json

import numpy as np
import pytest

import gromp_policies.bandit
from benchmarks import bandit_rules
from gromp_policies.bandit import (
    DEFAULT_PRIOR_STRENGTH,
    DEFAULT_RULE,
    DEFAULT_UCB_SCALE,
    N_ARMS,
    RULES,
    ManifoldBandit,
    beta_prior,
    thompson_arms,
)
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


@pytest.mark.parametrize("bit_generator", ["PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64"])
def test_every_supported_bit_generator_saves_and_continues(tmp_path, bit_generator):
    """MT19937, Philox and SFC64 keep numpy arrays in their state: the file holds them as JSON
    lists and the loaded bandit draws what the saved one draws."""
    seed = np.random.Generator(getattr(np.random, bit_generator)(5))
    b = ManifoldBandit(Q0, epsilon=0.5, seed=seed)
    _drive(b, 7, np.random.default_rng(3))
    path = tmp_path / "bandit.json"
    b.save(path)
    c = ManifoldBandit.load(path)
    assert type(c.rng.bit_generator).__name__ == bit_generator
    assert _drive(c, 30, np.random.default_rng(4)) == _drive(b, 30, np.random.default_rng(4))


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
    b = ManifoldBandit.from_manifold(m, rule="paper", epsilon=0.0, seed=0)
    np.testing.assert_allclose(b.values, 1.0 - m.projection_loss())
    assert b.greedy_arm == m.best_dim == b.select()
    assert b.epsilon == 0.0
    d = ManifoldBandit.from_manifold(m, seed=0, trials_per_update=2)
    assert d.rule == DEFAULT_RULE and d.trials_per_update == 2
    np.testing.assert_array_equal(d.q0, 1.0 - m.projection_loss())
    with pytest.raises(ValueError, match="step_size is a parameter of rule 'paper'"):
        ManifoldBandit.from_manifold(m, step_size=0.025)


def test_doctests():
    assert doctest.testmod(gromp_policies.bandit).failed == 0


# ---------------------------------------------------------------------- rules

V1_STATE = (
    '{"kind": "gromp.ManifoldBandit", "format_version": 1, "q0": [0.0, 0.8, 0.6, 0.5, 0.3, 0.2, '
    '0.0], "q": [0.0, 0.7976875000000001, 0.6, 0.5, 0.3, 0.2, 0.0], "step_size": 0.025, '
    '"epsilon": 0.5, "trials_per_update": 2, "history": [[0.0, 0.8, 0.6, 0.5, 0.3, 0.2, 0.0], '
    "[0.0, 0.7925000000000001, 0.6, 0.5, 0.3, 0.2, 0.0], [0.0, 0.7976875000000001, 0.6, 0.5, "
    '0.3, 0.2, 0.0]], "updates": [[1, 0.5], [1, 1.0]], "arm": 1, "pending": true, '
    '"successes": 0, "failures": 1, "rng": {"bit_generator": "PCG64", "state": {"bit_generator": '
    '"PCG64", "state": {"state": 137168942637733307759803898166625471579, "inc": '
    '278272906083703887290699702293328866393}, "has_uint32": 0, "uinteger": 0}}}'
)


def test_rule_constants_and_defaults():
    assert ManifoldBandit.RULES == RULES and "paper" in RULES and {"thompson", "ucb"} <= set(RULES)
    assert ManifoldBandit.DEFAULT_RULE == DEFAULT_RULE in RULES
    assert ManifoldBandit(Q0).rule == "paper"  # the constructor keeps the paper's semantics
    b = ManifoldBandit.from_prior(Q0, seed=0)
    assert b.rule == DEFAULT_RULE
    if DEFAULT_RULE != "paper":
        assert b.prior_strength == DEFAULT_PRIOR_STRENGTH and b.step_size is b.epsilon is None
    assert ManifoldBandit.from_prior(Q0, rule="ucb").params == {
        "prior_strength": DEFAULT_PRIOR_STRENGTH,
        "ucb_scale": DEFAULT_UCB_SCALE,
    }


def test_rule_and_parameter_refusals():
    with pytest.raises(ValueError, match="unknown bandit rule 'greedy'; choose one of paper"):
        ManifoldBandit(Q0, rule="greedy")
    refused = [
        ("thompson", {"step_size": 0.1}, "step_size is a parameter of rule 'paper'"),
        ("ucb", {"epsilon": 0.1}, "epsilon is a parameter of rule 'paper', not of rule 'ucb'"),
        ("paper", {"prior_strength": 2.0}, "prior_strength is a parameter of rule 'thompson'"),
        ("thompson", {"ucb_scale": 1.0}, "ucb_scale is a parameter of rule 'ucb'"),
        ("thompson", {"prior_strength": -1.0}, r"prior_strength must be in \[0, inf\)"),
        ("ucb", {"prior_strength": np.inf}, "prior_strength must be in"),
        ("ucb", {"ucb_scale": np.nan}, "ucb_scale must be in"),
        ("ucb", {"ucb_scale": -0.1}, "ucb_scale must be in"),
    ]
    for rule, kwargs, match in refused:
        with pytest.raises(ValueError, match=match):
            ManifoldBandit.from_prior(Q0, rule=rule, **kwargs)
    for value in ("0.5", True, [0.1]):
        with pytest.raises(TypeError, match=r"epsilon must be a real number, got"):
            ManifoldBandit(Q0, epsilon=value)
    assert ManifoldBandit(Q0, epsilon=np.float32(0.25)).epsilon == 0.25


def test_loading_a_folder_is_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match=r"is a folder, not a ManifoldBandit JSON file"):
        ManifoldBandit.load(tmp_path)


def test_beta_prior_pseudo_counts_with_optimistic_off_arm():
    a, b = beta_prior([-0.2, 0.8, 0.6, 0.5, 0.3, 1.5, 0.0], 2.0)
    m = np.array([0.0, 0.8, 0.6, 0.5, 0.3, 1.0, 1.0])  # clipped; arm 6 = max
    np.testing.assert_allclose(a, 1 + 2 * m)
    np.testing.assert_allclose(b, 1 + 2 * (1 - m))
    t = ManifoldBandit.from_prior(Q0, rule="thompson", prior_strength=4.0)
    m = np.array([0.0, 0.8, 0.6, 0.5, 0.3, 0.2, 0.8])
    np.testing.assert_allclose(t.values, (1 + 4 * m) / 6)
    np.testing.assert_allclose(t.history, [t.values])
    assert t.greedy_arm == 1  # arm 1 and "off" tie; lowest index


def test_thompson_posterior_counts_after_known_outcomes():
    b = ManifoldBandit.from_prior(Q0, rule="thompson", prior_strength=2.0, trials_per_update=3)
    a0, b0 = b.counts
    arm = b.select()
    for o in (True, False, True):
        assert b.select() == arm
        b.record(o)
    arm2 = b.select()
    for o in (False, False, False):
        b.record(o)
        b.select()
    a, f = b.counts
    exp_a, exp_b = a0.copy(), b0.copy()
    exp_a[arm] += 2
    exp_b[arm] += 1
    exp_b[arm2] += 3
    np.testing.assert_array_equal(a, exp_a)
    np.testing.assert_array_equal(f, exp_b)
    np.testing.assert_allclose(b.values, a / (a + f))
    assert b.updates == [(arm, 2 / 3), (arm2, 0.0)]
    assert len(b.history) == 3 and b.greedy_arm == int(np.argmax(a / (a + f)))
    assert ManifoldBandit(Q0).counts is None


def test_thompson_selection_is_the_argmax_of_beta_draws():
    b = ManifoldBandit.from_prior(Q0, rule="thompson", seed=np.random.default_rng(9))
    twin = np.random.default_rng(9)
    outcomes = np.random.default_rng(1).random(200) < 0.5
    for o in outcomes:
        a, f = b.counts
        assert b.select() == int(np.argmax(twin.beta(a, f)))
        b.record(bool(o))
    c = ManifoldBandit.from_prior(Q0, rule="thompson", seed=9)
    d = ManifoldBandit.from_prior(Q0, rule="thompson", seed=9)
    e = ManifoldBandit.from_prior(Q0, rule="thompson", seed=10)
    picks = [_drive(x, 60, np.random.default_rng(3)) for x in (c, d, e)]
    assert picks[0] == picks[1] != picks[2]


def test_thompson_selection_distribution():
    # prior strength 0: every arm Beta(1, 1), the first choice is uniform over the 7 arms
    n = 3500
    counts = np.bincount(
        [
            ManifoldBandit.from_prior(Q0, "thompson", seed=s, prior_strength=0.0).select()
            for s in range(n)
        ],
        minlength=N_ARMS,
    )
    chi2 = ((counts - n / N_ARMS) ** 2 / (n / N_ARMS)).sum()
    assert chi2 < 22.46  # chi-square, 6 dof, p = 0.001
    # the choice rule itself: Beta(1, 1) vs Beta(2, 1) -> P(second) = 2/3; a batch of bandits
    a, f = np.tile([1.0, 2.0], (20000, 1)), np.ones((20000, 2))
    picks = thompson_arms(a, f, np.random.default_rng(4))
    assert picks.shape == (20000,) and np.mean(picks == 1) == pytest.approx(2 / 3, abs=0.01)


def test_thompson_learns_that_only_off_works():
    b = ManifoldBandit.from_prior(Q0, rule="thompson", seed=0)
    rng = np.random.default_rng(0)
    picks = []
    for _ in range(60):
        picks.append(arm := b.select())
        b.record(bool(arm == 6 and rng.random() < 0.8))
    assert b.greedy_arm == 6 and picks[-20:].count(6) >= 15


def test_ucb_index_by_hand_and_no_rng_draws():
    b = ManifoldBandit.from_prior(Q0, rule="ucb", prior_strength=2.0, ucb_scale=0.5, seed=0)
    rng_before = b.rng.bit_generator.state
    outcomes = np.random.default_rng(2).random(40) < 0.4
    for o in outcomes:
        a, f = b.counts
        n = a + f
        index = a / n + 0.5 * np.sqrt(2 * np.log(n.sum()) / n)
        assert b.select() == int(np.argmax(index))
        b.record(bool(o))
    assert b.rng.bit_generator.state == rng_before
    tries = np.bincount([arm for arm, _ in b.updates], minlength=N_ARMS)
    np.testing.assert_allclose(b.counts[0] + b.counts[1], 2 + 2.0 + tries)  # Beta(1,1) + n0
    # scale 0: greedy on the posterior mean; ties (arm 1 and the optimistic arm 6) lowest index
    g = ManifoldBandit.from_prior(Q0, rule="ucb", ucb_scale=0.0)
    assert g.select() == 1
    g.record(False)
    assert g.select() == 6  # the optimistic "off" arm is next


def test_ucb_large_scale_tries_the_least_tried_arm():
    b = ManifoldBandit.from_prior(Q0, rule="ucb", prior_strength=2.0, ucb_scale=100.0)
    picks = []
    for _ in range(7):
        picks.append(b.select())
        b.record(True)
    assert sorted(picks) == list(range(7))  # each arm once before any twice


@pytest.mark.parametrize("rule", RULES)
@pytest.mark.parametrize("mid_iteration", [False, True])
def test_every_rule_round_trips_and_continues_exactly(tmp_path, rule, mid_iteration):
    b = ManifoldBandit.from_prior(Q0, rule=rule, trials_per_update=2, seed=11)
    _drive(b, 13, np.random.default_rng(1))
    if mid_iteration:
        b.select()
    state = b.state_dict()
    assert state["format_version"] == 2 and state["rule"] == rule
    b.save(tmp_path / "b.json")
    c = ManifoldBandit.load(tmp_path / "b.json")
    assert c.rule == rule and c.params == b.params and repr(c) == repr(b)
    if mid_iteration:
        b.record(True)
        c.record(True)
    ref = _drive(b, 40, np.random.default_rng(2))
    assert _drive(c, 40, np.random.default_rng(2)) == ref
    np.testing.assert_array_equal(c.history, b.history)
    assert c.updates == b.updates


def test_version_1_state_loads_as_paper():
    b = ManifoldBandit.from_state_dict(json.loads(V1_STATE))
    assert b.rule == "paper" and b.epsilon == 0.5 and b.trials_per_update == 2
    b.record(True)
    rng = np.random.default_rng(1)
    picks = []
    for _ in range(20):  # what the version-1 code continued with
        picks.append(b.select())
        b.record(bool(rng.random() < 0.5))
    assert picks == [3, 3, 4, 4, 1, 1, 4, 4, 1, 1, 1, 1, 6, 6, 0, 0, 1, 1, 5, 5]
    np.testing.assert_allclose(
        b.values, [0.025, 0.774189416404419, 0.6, 0.4875, 0.309875, 0.22, 0.0125], atol=1e-15
    )
    with pytest.raises(ValueError, match=r"unknown entries \['rule'\]"):
        ManifoldBandit.from_state_dict({**json.loads(V1_STATE), "rule": "paper"})


def test_version_2_refusals():
    b = ManifoldBandit.from_prior(Q0, rule="thompson", trials_per_update=2, seed=0)
    _drive(b, 6, np.random.default_rng(0))
    state = json.loads(json.dumps(b.state_dict()))
    bad_alpha = list(state["alpha"])
    bad_alpha[3] += 1.0
    bad_history = [list(h) for h in state["history"]]
    bad_history[1][1] += 0.01
    cases = [
        ({"format_version": 3}, "format_version 3"),
        ({"rule": "greedy"}, "unknown rule 'greedy'"),
        ({"rule": "ucb"}, r"misses entries \['ucb_scale'\]"),
        ({"step_size": 0.025}, r"unknown entries \['step_size'\]"),
        ({"alpha": bad_alpha}, "alpha differs from the result of the updates"),
        ({"beta": state["beta"][:6]}, "beta must have 7"),
        ({"history": bad_history}, r"history\[1\] is not what update 0 gives"),
        ({"history": state["history"][:-1]}, "history entries for 3 updates"),
        ({"prior_strength": "2"}, "prior_strength must be a number"),
        ({"updates": [[1, 0.25]] + state["updates"][1:]}, "not a success rate of 2"),
    ]
    for edit, match in cases:
        with pytest.raises(ValueError, match=match):
            ManifoldBandit.from_state_dict({**state, **edit})
    with pytest.raises(ValueError, match="misses"):
        ManifoldBandit.from_state_dict({k: v for k, v in state.items() if k != "alpha"})
    paper = ManifoldBandit(Q0).state_dict()
    with pytest.raises(ValueError, match=r"unknown entries \['prior_strength'\]"):
        ManifoldBandit.from_state_dict({**paper, "prior_strength": 1.0})


# ---------------------------------------------------------------------- the simulation


@pytest.mark.parametrize(
    "cand", [bandit_rules.Candidate("thompson", 2.0), bandit_rules.Candidate("ucb", 1.0, 0.3)]
)
def test_simulation_reproduces_the_class(cand):
    """One simulated run is the class's run, draw for draw (same bandit and outcome seeds)."""
    p = np.array(bandit_rules.SCENARIOS["b: policy drifts, projection helps"])
    q0 = bandit_rules.PRIORS["A"]
    kwargs = {k: v for k, v in vars(cand).items() if k != "rule" and v is not None}
    b = ManifoldBandit.from_prior(q0, rule=cand.rule, seed=5, **kwargs)
    outcomes = np.random.default_rng(6)
    wins = 0
    for _ in range(60):
        arm = b.select()
        win = bool(outcomes.random() < p[arm])
        wins += win
        b.record(win)
    sim = bandit_rules.simulate(
        cand, p[None], q0[None], (60,), np.random.default_rng(5), np.random.default_rng(6)
    )
    success, greedy = sim[60]
    assert success[0] == wins / 60 and greedy[0] == b.greedy_arm


def test_table_replay_is_the_class_on_the_measured_outcomes():
    """Replayed on a measured table, each run is the class's run on that run's order of the
    seeds, and horizon 20 of a 60-trial table reads the first 20 trials of the order."""
    rng = np.random.default_rng(3)
    table = rng.random((7, 60)) < np.array([0.0, 0.9, 0.7, 0.5, 0.5, 0.4, 0.3])[:, None]
    q0 = bandit_rules.PRIORS["A"]
    names, results = bandit_rules.replay_tables([("t", table, q0)], runs=40, seed=2)
    assert names == ["t"] and set(results) == set(bandit_rules.CANDIDATES)
    res = results[bandit_rules.DEFAULT]
    assert res["t", 60].best == pytest.approx(table.mean(axis=1).max())
    # one run by hand: the default (UCB, deterministic given the outcomes) on a fixed order
    order = rng.permutation(60)
    b = ManifoldBandit.from_prior(q0, rule="ucb", seed=0)
    wins = []
    for t in order:
        arm = b.select()
        wins.append(bool(table[arm, t]))
        b.record(wins[-1])
    sim = bandit_rules.run_rule(
        bandit_rules.DEFAULT,
        q0[None],
        (20, 60),
        np.random.default_rng(0),
        lambda arm, t: table[arm, order[t]],
    )
    assert sim[60][0][0] == np.mean(wins) and sim[20][0][0] == np.mean(wins[:20])
    assert sim[60][1][0] == b.greedy_arm
    # the projection-helps table: the default ends on a projecting dim in most runs
    assert np.mean(np.isin(res["t", 60].greedy, [1, 2])) > 0.7


def test_simulation_default_finds_off_and_projection():
    names, results = bandit_rules.run_all(
        60, seed=0, candidates=(bandit_rules.Candidate("paper"), bandit_rules.DEFAULT)
    )
    paper, default = results[bandit_rules.Candidate("paper")], results[bandit_rules.DEFAULT]
    off = "e: only off works (prior A)"
    drift = "b: policy drifts, projection helps (prior A)"
    assert np.mean(default[off, 60].greedy == 6) > 0.8
    assert np.mean(paper[off, 60].greedy == 6) < 0.2
    assert np.mean(np.isin(default[drift, 60].greedy, [1, 2, 3, 4, 5])) > 0.9
    assert default[off, 60].success > paper[off, 60].success + 0.4


def test_simulation_command_prints_tables(capsys):
    assert bandit_rules.main(["--runs", "30", "--seed", "1"]) == 0
    out = capsys.readouterr().out
    assert "### Horizon 20" in out and "### Horizon 60" in out and "**chosen**" in out
    assert "reproduce: python -m benchmarks.bandit_rules --runs 30 --seed 1" in out

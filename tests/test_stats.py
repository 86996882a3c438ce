"""benchmarks.stats against independent references (score-test inversion, binomial sums,
a published example), not against a second copy of the same formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from benchmarks import stats

Z = 1.959963984540054


def _score_test_bounds(k: int, n: int) -> tuple[float, float]:
    """Wilson's interval by its definition: the rates the score test does not reject."""

    def excess(p: float) -> float:
        return abs(k - n * p) / math.sqrt(n * p * (1 - p)) - Z

    phat = min(max(k / n, 1e-12), 1 - 1e-12)
    lo = 0.0 if k == 0 else brentq(excess, 1e-12, phat, xtol=1e-14)
    hi = 1.0 if k == n else brentq(excess, phat, 1 - 1e-12, xtol=1e-14)
    return lo, hi


@pytest.mark.parametrize(("k", "n"), [(0, 10), (1, 10), (5, 10), (9, 10), (10, 10), (3, 40)])
def test_wilson_matches_score_test_inversion(k, n):
    lo, hi = stats.wilson_interval(k, n)
    ref = _score_test_bounds(k, n)
    assert lo == pytest.approx(ref[0], abs=1e-9)
    assert hi == pytest.approx(ref[1], abs=1e-9)


def test_wilson_textbook_values():
    # 0/10: upper bound z^2 / (n + z^2) = 0.2775 (the "rule of three" is 0.30)
    assert stats.wilson_interval(0, 10) == (0.0, pytest.approx(Z**2 / (10 + Z**2)))
    assert stats.wilson_interval(10, 10) == (pytest.approx(10 / (10 + Z**2)), 1.0)
    lo, hi = stats.wilson_interval(5, 10)
    assert (round(lo, 4), round(hi, 4)) == (0.2366, 0.7634)
    assert stats.proportion(7, 10).format() == "7/10 = 0.70 [0.40, 0.89]"
    with pytest.raises(ValueError, match="trials"):
        stats.wilson_interval(0, 0)
    with pytest.raises(ValueError, match="successes"):
        stats.wilson_interval(11, 10)


def _mcnemar_reference(b: int, c: int) -> float:
    """Two-sided exact McNemar by summing binomial(b + c, 1/2) probabilities directly."""
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2 * tail)


@pytest.mark.parametrize(("b", "c"), [(12, 2), (2, 12), (0, 0), (3, 3), (0, 7), (10, 4), (1, 0)])
def test_mcnemar_matches_binomial_sum(b, c):
    assert stats.mcnemar_exact(b, c) == pytest.approx(_mcnemar_reference(b, c), rel=1e-12)


def test_newcombe_published_example():
    # Newcombe (1998), Table II, example with cells (36, 12, 2, 0): method 10 gives
    # +0.0569 to +0.3404 for a difference of 0.20.
    lo, hi = stats.newcombe_paired_interval(36, 12, 2, 0)
    assert (round(lo, 4), round(hi, 4)) == (0.0569, 0.3404)
    cmp = stats.paired_comparison([1] * 48 + [0] * 2, [1] * 36 + [0] * 12 + [1, 1])
    assert (cmp.both, cmp.only_a, cmp.only_b, cmp.neither) == (36, 12, 2, 0)
    assert cmp.difference == pytest.approx(0.2)
    assert cmp.p_value == pytest.approx(_mcnemar_reference(12, 2))
    assert cmp.format().startswith("+0.20 [+0.06, +0.34], p = 0.0129 (12:2)")


def test_paired_interval_properties():
    rng = np.random.default_rng(0)
    for _ in range(200):
        n = int(rng.integers(1, 60))
        a = rng.random(n) < rng.random()
        b = np.where(rng.random(n) < 0.7, a, rng.random(n) < 0.5)
        cmp = stats.paired_comparison(a, b)
        assert -1.0 <= cmp.low <= cmp.difference <= cmp.high <= 1.0
        # swapping the arms mirrors the interval and keeps the p-value
        rev = stats.paired_comparison(b, a)
        assert rev.low == pytest.approx(-cmp.high) and rev.high == pytest.approx(-cmp.low)
        assert rev.p_value == pytest.approx(cmp.p_value)
    # identical arms: no difference, p = 1, and the interval still has width
    same = stats.paired_comparison([1, 0, 1, 1], [1, 0, 1, 1])
    assert same.difference == 0.0 and same.p_value == 1.0 and same.low < 0 < same.high
    # pairs carry information: a consistently better arm on 20 seeds is significant
    win = stats.paired_comparison([1] * 20, [0] * 8 + [1] * 12)
    assert win.p_value == pytest.approx(2 / 2**8) and win.low > 0
    with pytest.raises(ValueError, match="equal lengths"):
        stats.paired_comparison([1, 0], [1])


def test_rate_interval_is_scipys_wilson_and_vacuous_without_trials():
    from scipy.stats import binomtest

    from benchmarks.stats import rate_interval

    for k, n in ((0, 10), (7, 10), (40, 40), (19, 20)):
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        np.testing.assert_allclose(rate_interval(k, n), (ci.low, ci.high), atol=1e-6)
    assert rate_interval(0, 0) == (0.0, 1.0)

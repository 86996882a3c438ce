"""Statistics of the sweep's success rates: Wilson intervals and paired (McNemar) comparisons.

Pure functions on counts and paired outcomes, no I/O:

- :func:`proportion`: successes out of trials with the 95 % Wilson score interval
  (Wilson 1927), which keeps its coverage for small ``n`` and rates near 0 or 1, where the
  normal-approximation interval collapses to a point.
- :func:`paired_comparison`: two arms run on the same seeds (trial ``i`` of both arms shares
  its reset seed), so their outcomes are paired. The difference of success rates gets
  Newcombe's (1998) method-10 interval for paired proportions (Wilson intervals of both rates
  combined with the correlation of the pairs, the phi coefficient with Newcombe's continuity
  correction) and the exact two-sided McNemar p-value: under "no difference" each discordant
  pair (one arm succeeds, the other fails) goes either way with probability 1/2, so the number
  won by the first arm is Binomial(discordant, 1/2) (``scipy.stats.binomtest``).

References:
    E. B. Wilson, "Probable inference, the law of succession, and statistical inference",
    JASA 22 (1927). R. G. Newcombe, "Improved confidence intervals for the difference between
    binomial proportions based on paired data", Statistics in Medicine 17 (1998), 2635-2650.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from scipy.stats import binomtest, norm

#: Confidence level of every interval the sweep reports.
CONFIDENCE = 0.95


def _z(confidence: float) -> float:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    return float(norm.ppf(0.5 + confidence / 2.0))


def _check_counts(successes: int, trials: int) -> None:
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    if not 0 <= successes <= trials:
        raise ValueError(f"successes must be in 0..trials ({trials}), got {successes}")


def wilson_interval(
    successes: int, trials: int, confidence: float = CONFIDENCE
) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion.

    The set of rates ``p`` the score test ``|k - n p| / sqrt(n p (1 - p)) <= z`` does not
    reject, in closed form.

    Args:
        successes: ``k``, number of successes.
        trials: ``n >= 1``, number of trials.
        confidence: two-sided confidence level.

    Returns:
        ``(low, high)`` within ``[0, 1]``.

    Raises:
        ValueError: ``trials < 1``, ``successes`` outside ``0..trials`` or a bad level.
    """
    _check_counts(successes, trials)
    z = _z(confidence)
    n, p = float(trials), successes / trials
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2.0 * n)) / denom
    half = z / denom * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n))
    # exact 0 and 1 at the ends (the formula gives them up to round-off)
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return low, high


def rate_interval(successes: int, trials: int) -> tuple[float, float]:
    """:func:`wilson_interval` at 95 %, and ``(0, 1)`` - no information - for no trials (a table
    cell whose arm has not run yet); every study's rate column goes through it."""
    return (0.0, 1.0) if trials <= 0 else wilson_interval(successes, trials)


@dataclass(frozen=True)
class Proportion:
    """A success rate with its Wilson interval."""

    successes: int
    trials: int
    low: float
    high: float

    @property
    def rate(self) -> float:
        return self.successes / self.trials

    def format(self) -> str:
        """``"7/10 = 0.70 [0.40, 0.89]"``."""
        return f"{self.successes}/{self.trials} = {self.rate:.2f} [{self.low:.2f}, {self.high:.2f}]"


def proportion(successes: int, trials: int, confidence: float = CONFIDENCE) -> Proportion:
    """``successes`` of ``trials`` with its Wilson interval (see :func:`wilson_interval`)."""
    low, high = wilson_interval(successes, trials, confidence)
    return Proportion(int(successes), int(trials), low, high)


def mcnemar_exact(only_a: int, only_b: int) -> float:
    """Exact two-sided McNemar p-value from the discordant pair counts.

    Args:
        only_a: pairs in which only the first arm succeeded.
        only_b: pairs in which only the second arm succeeded.

    Returns:
        ``binomtest(only_a, only_a + only_b, 0.5).pvalue``; 1.0 without discordant pairs.
    """
    if only_a < 0 or only_b < 0:
        raise ValueError(f"discordant counts must be >= 0, got {only_a}, {only_b}")
    n = only_a + only_b
    if n == 0:
        return 1.0
    return float(binomtest(int(only_a), int(n), 0.5, alternative="two-sided").pvalue)


def newcombe_paired_interval(
    both: int, only_a: int, only_b: int, neither: int, confidence: float = CONFIDENCE
) -> tuple[float, float]:
    """Newcombe's method-10 interval for ``rate_a - rate_b`` of paired binary outcomes.

    Args:
        both, only_a, only_b, neither: the four cells of the paired 2x2 table.
        confidence: two-sided confidence level.

    Returns:
        ``(low, high)`` within ``[-1, 1]``.
    """
    for name, v in (("both", both), ("only_a", only_a), ("only_b", only_b), ("neither", neither)):
        if v < 0:
            raise ValueError(f"{name} must be >= 0, got {v}")
    n = both + only_a + only_b + neither
    if n < 1:
        raise ValueError("the table holds no pairs")
    pa, pb = (both + only_a) / n, (both + only_b) / n
    la, ua = wilson_interval(both + only_a, n, confidence)
    lb, ub = wilson_interval(both + only_b, n, confidence)
    margins = (both + only_a) * (only_b + neither) * (both + only_b) * (only_a + neither)
    phi = 0.0
    if margins > 0:
        cross = both * neither - only_a * only_b
        if cross > n / 2.0:
            cross -= n / 2.0  # Newcombe's continuity correction of phi
        elif cross > 0:
            cross = 0.0
        phi = cross / math.sqrt(margins)
    diff = pa - pb
    low = diff - math.sqrt(
        max(0.0, (pa - la) ** 2 - 2.0 * phi * (pa - la) * (ub - pb) + (ub - pb) ** 2)
    )
    high = diff + math.sqrt(
        max(0.0, (ua - pa) ** 2 - 2.0 * phi * (ua - pa) * (pb - lb) + (pb - lb) ** 2)
    )
    return max(-1.0, low), min(1.0, high)


@dataclass(frozen=True)
class PairedComparison:
    """Arm A against arm B on the same seeds: the paired 2x2 table and its statistics."""

    both: int
    only_a: int
    only_b: int
    neither: int
    low: float
    high: float
    p_value: float

    @property
    def pairs(self) -> int:
        return self.both + self.only_a + self.only_b + self.neither

    @property
    def difference(self) -> float:
        """``rate_a - rate_b``."""
        return (self.only_a - self.only_b) / self.pairs

    def format(self) -> str:
        """``"+0.20 [+0.06, +0.34], p = 0.013 (12:2)"`` (discordant pairs won by A:B)."""
        return (
            f"{self.difference:+.2f} [{self.low:+.2f}, {self.high:+.2f}], "
            f"p = {self.p_value:.3g} ({self.only_a}:{self.only_b})"
        )


def paired_comparison(
    a: Sequence[bool | int], b: Sequence[bool | int], confidence: float = CONFIDENCE
) -> PairedComparison:
    """Compare two arms' outcomes on the same seeds (``a[i]`` and ``b[i]`` share trial ``i``).

    Args:
        a, b: success flags of arm A and arm B, paired by index.
        confidence: level of the difference's interval.

    Returns:
        The table, Newcombe's interval of ``rate_a - rate_b`` and the exact McNemar p-value.

    Raises:
        ValueError: on sequences of different or zero length.
    """
    if len(a) != len(b):
        raise ValueError(f"paired outcomes need equal lengths, got {len(a)} and {len(b)}")
    if len(a) == 0:
        raise ValueError("no paired outcomes")
    pairs = [(bool(x), bool(y)) for x, y in zip(a, b)]
    both = pairs.count((True, True))
    only_a = pairs.count((True, False))
    only_b = pairs.count((False, True))
    neither = pairs.count((False, False))
    low, high = newcombe_paired_interval(both, only_a, only_b, neither, confidence)
    return PairedComparison(both, only_a, only_b, neither, low, high, mcnemar_exact(only_a, only_b))

"""Binomial statistics for success rates: Wilson intervals, a two-proportion test and McNemar's exact test."""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping
from functools import cache


@cache
def _scipy_stats():
    """``scipy.stats``, imported on first use: it costs ~0.7 s, and every process that imports grasp_sim (each
    benchmark worker among them) imported it at start-up without ever computing an interval."""
    from scipy import stats

    return stats


def _check_counts(successes: int, n: int, what: str = "") -> None:
    for name, x in (("successes", successes), ("n", n)):
        try:
            if isinstance(x, bool):
                raise TypeError
            operator.index(x)
        except TypeError:
            raise TypeError(f"{what}{name} must be an integer count, got {x!r}") from None
    if n < 0 or successes < 0 or successes > n:
        raise ValueError(f"{what}need 0 <= successes <= n, got successes={successes}, n={n}")


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval ``(lo, hi)`` for a binomial proportion ``successes / n``.

    ``lo = (p + z²/2n - z·sqrt(p(1-p)/n + z²/4n²)) / (1 + z²/n)`` (``hi`` with ``+``), ``z`` the two-sided
    normal quantile of ``confidence``. ``lo`` is exactly 0 when ``successes == 0`` and ``hi`` exactly 1 when
    ``successes == n``. No data (``n == 0``) gives ``(0.0, 1.0)``.
    """
    _check_counts(successes, n)
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if n == 0:
        return 0.0, 1.0
    z = float(_scipy_stats().norm.ppf(0.5 + confidence / 2.0))
    p = successes / n
    z2n = z * z / n
    denom = 1.0 + z2n
    centre = (p + z2n / 2.0) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z2n / (4.0 * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def two_proportion_test(s1: int, n1: int, s2: int, n2: int) -> float:
    """One-sided p-value that proportion 2 is lower than proportion 1 (pooled two-proportion z-test).

    ``z = (p1 - p2) / sqrt(p (1 - p) (1/n1 + 1/n2))`` with the pooled ``p = (s1 + s2) / (n1 + n2)``;
    the p-value is ``P(Z >= z)``. Small when sample 2 succeeds clearly less often than sample 1; above 0.5
    when it succeeds more often. Returns 1.0 when there is no evidence either way: an empty sample, or both
    samples all successes or all failures.
    """
    _check_counts(s1, n1, "sample 1: ")
    _check_counts(s2, n2, "sample 2: ")
    if n1 == 0 or n2 == 0:
        return 1.0
    pooled = (s1 + s2) / (n1 + n2)
    var = pooled * (1.0 - pooled) * (1.0 / n1 + 1.0 / n2)
    if var <= 0.0:
        return 1.0
    z = (s1 / n1 - s2 / n2) / math.sqrt(var)
    return float(_scipy_stats().norm.sf(z))


def mcnemar_exact(b: int, c: int, *, one_sided: bool = False) -> float:
    """Exact McNemar test for paired runs (the same seeds under two conditions).

    b: pairs that succeeded in run 1 and failed in run 2; c: pairs that failed in run 1, succeeded in run 2.
    Under the null the ``b + c`` discordant pairs split as Binomial(b + c, 1/2). Two-sided (default):
    ``min(1, 2 · P(X <= min(b, c)))``. ``one_sided=True`` tests "run 2 is worse than run 1": ``P(X >= b)``.
    No discordant pairs gives 1.0.
    """
    _check_counts(b, b + c, "b: ")
    _check_counts(c, b + c, "c: ")
    n = b + c
    if n == 0:
        return 1.0
    if one_sided:
        return float(_scipy_stats().binom.sf(b - 1, n, 0.5))
    return float(min(1.0, 2.0 * _scipy_stats().binom.cdf(min(b, c), n, 0.5)))


def paired_counts(first: Mapping[str, bool], second: Mapping[str, bool]) -> tuple[int, int, int]:
    """``(b, c, n_common)`` for :func:`mcnemar_exact` from two ``{attempt key: success}`` maps.

    Only keys present in both count; b = success in ``first`` and failure in ``second``, c the reverse.
    """
    common = first.keys() & second.keys()
    b = sum(1 for k in common if first[k] and not second[k])
    c = sum(1 for k in common if second[k] and not first[k])
    return b, c, len(common)

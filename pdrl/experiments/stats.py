"""Confidence intervals used by the evaluation: Student t over seeds, Wilson for proportions.

Stdlib only (no scipy): the t quantile inverts the t CDF, written through the
regularised incomplete beta function (continued fraction, Lentz's method).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from statistics import NormalDist


@dataclass(frozen=True)
class Interval:
    """An estimate with a two-sided confidence interval (NaN bounds where none exists)."""

    estimate: float
    low: float
    high: float
    n: int
    """Number of values (seeds) or trials (episodes) behind the estimate."""

    @property
    def half_width(self) -> float:
        return (self.high - self.low) / 2.0


def _betacf(a: float, b: float, x: float) -> float:
    """Continued fraction of the incomplete beta function (modified Lentz)."""
    tiny = 1e-300
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 500):
        m2 = 2 * m
        aa = m * (b - m) * x / ((qam + m2) * (a + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        h *= d * c
        aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))
        d = 1.0 + aa * d
        d = 1.0 / (d if abs(d) > tiny else tiny)
        c = 1.0 + aa / c
        c = c if abs(c) > tiny else tiny
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < 1e-15:
            break
    return h


def betainc(a: float, b: float, x: float) -> float:
    """Regularised incomplete beta function I_x(a, b), for a, b > 0 and 0 <= x <= 1."""
    if not 0.0 <= x <= 1.0:
        raise ValueError(f"betainc: x must be in [0, 1], got {x}")
    if x in (0.0, 1.0):
        return x
    lbt = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(lbt) * _betacf(a, b, x) / a
    return 1.0 - math.exp(lbt) * _betacf(b, a, 1.0 - x) / b


def t_cdf(t: float, df: float) -> float:
    """CDF of Student's t distribution with ``df`` degrees of freedom."""
    if df <= 0:
        raise ValueError(f"t_cdf: df must be > 0, got {df}")
    tail = 0.5 * betainc(df / 2.0, 0.5, df / (df + t * t))
    return 1.0 - tail if t > 0 else tail


def t_quantile(p: float, df: float) -> float:
    """Inverse of :func:`t_cdf` (bisection to a relative 1e-12)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"t_quantile: p must be in (0, 1), got {p}")
    if p == 0.5:
        return 0.0
    if p < 0.5:
        return -t_quantile(1.0 - p, df)
    lo, hi = 0.0, 1.0
    while t_cdf(hi, df) < p:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < p:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12 * max(1.0, hi):
            break
    return 0.5 * (lo + hi)


def t_interval(values: Sequence[float], confidence: float = 0.95) -> Interval:
    """Mean of ``values`` with a two-sided Student t interval (sample std, n - 1 dof).

    NaN values are dropped. One value gives NaN bounds (no spread to estimate);
    no value gives a NaN estimate."""
    _check_confidence(confidence)
    xs = [float(v) for v in values if not math.isnan(float(v))]
    n = len(xs)
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, 0)
    mean = math.fsum(xs) / n
    if n == 1:
        return Interval(mean, math.nan, math.nan, 1)
    var = math.fsum((x - mean) ** 2 for x in xs) / (n - 1)
    half = t_quantile(0.5 + confidence / 2.0, n - 1) * math.sqrt(var / n)
    return Interval(mean, mean - half, mean + half, n)


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> Interval:
    """Proportion ``successes / trials`` with the Wilson score interval.

    Unlike the normal approximation it stays inside [0, 1] and is sensible at 0 or
    ``trials`` successes. No trial gives NaN everywhere."""
    _check_confidence(confidence)
    if trials < 0 or successes < 0 or successes > trials:
        raise ValueError(f"wilson_interval: need 0 <= successes <= trials, got {successes}/{trials}")
    if trials == 0:
        return Interval(math.nan, math.nan, math.nan, 0)
    z = NormalDist().inv_cdf(0.5 + confidence / 2.0)
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return Interval(p, low, high, trials)


def _check_confidence(confidence: float) -> None:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")


def difference(a: Interval, b: Interval) -> Interval:
    """``a - b`` of two independent estimates, its interval from theirs by the MOVER method
    (Zou & Donner 2008): exact for the normal case, and it keeps the asymmetry of Wilson
    intervals. NaN bounds when either has none (a single seed with no episode interval)."""
    d = a.estimate - b.estimate
    if any(math.isnan(x) for x in (a.low, a.high, b.low, b.high)):
        return Interval(d, math.nan, math.nan, min(a.n, b.n))
    low = d - math.hypot(a.estimate - a.low, b.high - b.estimate)
    high = d + math.hypot(a.high - a.estimate, b.estimate - b.low)
    return Interval(d, low, high, min(a.n, b.n))


def mean_difference(pairs: Sequence[tuple[Interval, Interval]]) -> Interval:
    """Mean over strata of ``a - b`` (e.g. over the DQN variants), its interval by MOVER for a sum
    of independent differences."""
    diffs = [difference(a, b) for a, b in pairs]
    if not diffs:
        return Interval(math.nan, math.nan, math.nan, 0)
    k = len(diffs)
    d = math.fsum(x.estimate for x in diffs) / k
    if any(math.isnan(x.low) or math.isnan(x.high) for x in diffs):
        return Interval(d, math.nan, math.nan, k)
    low = d - math.sqrt(math.fsum((x.estimate - x.low) ** 2 for x in diffs)) / k
    high = d + math.sqrt(math.fsum((x.high - x.estimate) ** 2 for x in diffs)) / k
    return Interval(d, low, high, k)

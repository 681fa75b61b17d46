"""Confidence intervals used by the evaluation: Student t over seeds, Wilson for proportions, and
the differences between methods' event rates that the results page tests.

- :func:`t_interval`, :func:`wilson_interval`: a method's interval (stdlib only: the t quantile
  inverts the t CDF, written through the regularised incomplete beta function).
- :func:`grid_comparison`, :func:`rate_interval`: differences of event rates (collisions per
  episode) between cells of a grid of runs, from the runs' event counts: the binomial variance of
  the pooled episodes plus the between-seed (overdispersion) variance estimated from the runs'
  spread, pooled over each variant's state modes and floored at zero, with a Satterthwaite t
  quantile. Chosen by the coverage test (tests/evaluate/test_coverage.py; docs/evaluation.md):
  numpy arrays throughout, so that test runs thousands of simulated grids in seconds.
- ``variance="poisson"`` (:func:`cell_moments`, :func:`grid_comparison`, :func:`rate_cells`): a count
  that may exceed its trials (unsafe lane changes per episode), Poisson's within-run variance.
- :func:`value_moments`, :func:`value_grid_comparison`, :func:`value_cells`: the same differences of a
  continuous per-run measure (TET per km): the runs' spread alone, pooled per variant likewise.
- :func:`difference`, :func:`mean_difference`: MOVER differences of two intervals (kept for
  callers that have only the intervals; the page no longer uses them where it has the runs).
- :func:`min_detectable_difference`, :func:`episodes_per_arm`, :func:`resolution_sentence`: what
  size of effect a comparison can resolve, and how many test episodes a given one needs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from statistics import NormalDist
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Interval:
    """An estimate with a two-sided confidence interval (NaN bounds where none exists)."""

    estimate: float
    low: float
    high: float
    n: int
    """Number of values (seeds) or trials (episodes) behind the estimate."""
    se: float = math.nan
    """The standard error the interval was built from (NaN where it was not built from one, e.g.
    Wilson or MOVER)."""
    df: float = math.inf
    """Degrees of freedom of its t quantile (inf: a normal quantile)."""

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


# --- event-rate differences from the runs' counts ------------------------------------------------
#
# A cell of the grid (variant x state x traffic) has r runs, one per training seed; run i saw k_i
# events in n_i test episodes. Per-run rate x_i = k_i / n_i, cell rate m = mean_i x_i (the mean over
# seeds, as in the tables). Its variance has two parts:
#   binomial  sum_i m (1 - m) / n_i / r^2              (the test episodes; known given m; m at
#             (K + 1/2) / (T + 1) for a single run or no event, so a rule's 0 of 200 is not certain)
#   seeds     e / r, e = the between-run variance of the true per-run rate (overdispersion)
# With 2-3 seeds a cell alone estimates e with 1-2 degrees of freedom, so e is modelled as
# v * m^2 (a relative seed spread v, as for a multiplicative seed effect) with v pooled over the
# cells of a group, a variant's state modes: X = sum_c (s_c^2 - mean_i m_c (1 - m_c) / n_ci) is
# unbiased for sum_c e_c and v = X / sum_c m_c^2. A linear combination sum_j w_j m_j (a difference,
# a mean of differences) then has variance B + max(0, sum_g a_g X_g), B = sum_j w_j^2 B_j,
# a_g = sum_{j in g} w_j^2 m_j^2 / (sum_g m^2 * r_j): floored at the binomial variance once, after
# summing the groups (a floor per group would bias the mean over variants upwards). Its t quantile
# has Satterthwaite's degrees of freedom, 2 (B + E)^2 / Var(E), Var(X_g) = sum_c 2 s_c^4 / (r_c + 1)
# (unbiased for Var(s^2) under normality), (B + E)^2 less Var(E) (unbiased for the squared mean)
# and at least B^2.

FloatArray = np.ndarray[Any, np.dtype[np.float64]]


def _quantile(p: float, df: FloatArray) -> FloatArray:
    """Student t quantile for an array of degrees of freedom (inf: normal), through scipy."""
    from scipy.special import ndtri, stdtrit

    df = np.asarray(df, dtype=float)
    finite = np.isfinite(df)
    out = np.full(df.shape, float(ndtri(p)))
    if finite.any():
        out[finite] = stdtrit(np.maximum(df[finite], 1e-3), p)
    return out


@dataclass(frozen=True)
class CellMoments:
    """What a cell's runs say about its rate; arrays over the cells (the input's last axis, the
    runs, summed out). A cell without a run has a NaN rate and zeros elsewhere."""

    rate: FloatArray
    """Mean over the runs of each run's events / trials."""
    binomial_var: FloatArray
    """Variance of ``rate`` from the runs' test episodes alone: sum_i m (1 - m) / n_i / r^2, with m
    at (K + 1/2) / (T + 1) (K events in T trials) for a cell of one run or without an event."""
    excess: FloatArray
    """Between-run variance beyond the binomial, s^2 - mean_i m (1 - m) / n_i: unbiased for the
    variance of the true per-run rate, may be negative; 0 with fewer than two runs."""
    excess_var: FloatArray
    """Estimated variance of ``excess``: 2 s^4 / (r + 1); 0 with fewer than two runs."""
    runs: FloatArray
    """Runs with at least one trial."""


VARIANCES = ("binomial", "poisson")
"""The within-run variance of a count: ``binomial`` (at most one event per trial: collisions per
episode, unsafe lane changes out of lane changes), ``poisson`` (any number per trial: unsafe lane
changes per episode)."""


def cell_moments(events: Any, trials: Any, variance: str = "binomial") -> CellMoments:
    """:class:`CellMoments` of cells whose runs lie on the last axis of ``events`` and ``trials``
    (a run with 0 trials is absent: cells with fewer seeds than others are padded with it).
    ``variance="poisson"``: a count that may exceed its trials (several events per episode); its
    within-run variance is m / n_i instead of m (1 - m) / n_i (dispersion beyond it, e.g. episodes
    with several unsafe lane changes, shows in the runs' spread and enters the excess)."""
    if variance not in VARIANCES:
        raise ValueError(f"cell_moments: variance must be one of {VARIANCES}, got {variance!r}")
    k = np.asarray(events, dtype=float)
    n = np.asarray(trials, dtype=float)
    if k.shape != n.shape:
        raise ValueError(f"cell_moments: events {k.shape} and trials {n.shape} differ in shape")
    if (n < 0).any() or (k < 0).any() or (variance == "binomial" and (k > n).any()):
        raise ValueError("cell_moments: need 0 <= events <= trials" if variance == "binomial"
                         else "cell_moments: need events >= 0 and trials >= 0")
    binomial = variance == "binomial"
    present = n > 0
    r = present.sum(-1).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        x = np.where(present, k / np.where(present, n, 1.0), 0.0)
        m = np.where(r > 0, x.sum(-1) / np.maximum(r, 1.0), np.nan)
        mm = np.nan_to_num(m)[..., None]
        inv_n = np.where(present, 1.0 / np.where(present, n, 1.0), 0.0)
        pq = mm * (1.0 - mm) if binomial else mm
        # a single run (a rule-based driver, a one-seed cell) or no event at all: the binomial
        # variance at (K + 1/2) / (T + 1), not at a plug-in rate that may be 0 (the coverage test)
        total_k, total_n = k.sum(-1), np.where(present, n, 0.0).sum(-1)
        shrunk = (total_k + 0.5) / (total_n + 1.0)
        m0 = np.nan_to_num(m)
        pq_b = np.where((r == 1) | (total_k == 0), shrunk * (1.0 - shrunk) if binomial else shrunk,
                        m0 * (1.0 - m0) if binomial else m0)
        binom = np.where(r > 0, pq_b * inv_n.sum(-1) / np.maximum(r, 1.0) ** 2, 0.0)
        s2 = np.where(present, (x - mm) ** 2, 0.0).sum(-1) / np.maximum(r - 1.0, 1.0)
        mean_b = (pq * inv_n).sum(-1) / np.maximum(r, 1.0)
    several = r >= 2
    return CellMoments(rate=m, binomial_var=binom, excess=np.where(several, s2 - mean_b, 0.0),
                       excess_var=np.where(several, 2.0 * s2**2 / (r + 1.0), 0.0), runs=r)


def value_moments(values: Any) -> CellMoments:
    """:class:`CellMoments` of cells of a continuous per-run measure (TET per km: no count, no known
    within-run variance), the runs on the last axis of ``values`` (NaN: no such run). The whole
    between-run variance s^2 is the excess (it holds the test episodes' noise and the seeds'
    spread); ``binomial_var`` is 0."""
    x = np.asarray(values, dtype=float)
    present = ~np.isnan(x)
    r = present.sum(-1).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = np.where(r > 0, np.where(present, x, 0.0).sum(-1) / np.maximum(r, 1.0), np.nan)
        s2 = np.where(present, (x - np.nan_to_num(m)[..., None]) ** 2, 0.0).sum(-1) / np.maximum(r - 1.0, 1.0)
    several = r >= 2
    zero = np.zeros(r.shape)
    return CellMoments(rate=m, binomial_var=zero, excess=np.where(several, s2, 0.0),
                       excess_var=np.where(several, 2.0 * s2**2 / (r + 1.0), 0.0), runs=r)


@dataclass(frozen=True)
class SeedSpread:
    """A group's pooled between-seed variance: the sums over its cells with two runs or more."""

    excess: FloatArray
    excess_var: FloatArray
    rate_sq: FloatArray
    """sum_c m_c^2 over those cells: the relative spread is ``excess / rate_sq``."""


def seed_spread(cells: CellMoments, axis: int = -1) -> SeedSpread:
    """The :class:`SeedSpread` of groups of cells lying along ``axis`` (e.g. a variant's states)."""
    several = cells.runs >= 2
    return SeedSpread(excess=cells.excess.sum(axis), excess_var=cells.excess_var.sum(axis),
                      rate_sq=np.where(several, np.nan_to_num(cells.rate) ** 2, 0.0).sum(axis))


def spread_loading(cells: CellMoments, spread: SeedSpread, axis: int = -1) -> FloatArray:
    """Each cell's share of its group's excess: its seed variance is ``loading * excess``
    (m_c^2 / (sum m^2 * r_c); 0 where the group has no cell with two runs)."""
    total = np.expand_dims(spread.rate_sq, axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.nan_to_num(cells.rate) ** 2 / (total * np.maximum(cells.runs, 1.0))
    return np.where((total > 0) & (cells.runs > 0), out, 0.0)


@dataclass(frozen=True)
class RateIntervals:
    """Estimates with two-sided intervals, their standard errors and degrees of freedom, as arrays."""

    estimate: FloatArray
    low: FloatArray
    high: FloatArray
    se: FloatArray
    df: FloatArray

    def interval(self, index: Any = (), n: int = 0, scale: float = 1.0) -> Interval:
        """One of them as an :class:`Interval` (``scale``: e.g. 100 for per 100 episodes)."""
        return Interval(scale * float(self.estimate[index]), scale * float(self.low[index]),
                        scale * float(self.high[index]), n, scale * float(self.se[index]),
                        float(self.df[index]))


def combined_interval(estimate: Any, binomial_var: Any, loadings: Any, excess: Any, excess_var: Any,
                      confidence: float = 0.95) -> RateIntervals:
    """Interval of a linear combination of cell rates: ``estimate``, its binomial variance, and for
    each group g whose seed spread enters (the last axis of the other three) the loading
    a_g = sum_j w_j^2 (the cell's :func:`spread_loading`) and the group's excess and its variance.
    Variance B + max(0, sum a_g X_g); t quantile with Satterthwaite's degrees of freedom."""
    _check_confidence(confidence)
    est = np.asarray(estimate, dtype=float)
    b = np.asarray(binomial_var, dtype=float)
    a = np.asarray(loadings, dtype=float)
    e_raw = (a * np.asarray(excess, dtype=float)).sum(-1)
    var_e = (a**2 * np.asarray(excess_var, dtype=float)).sum(-1)
    e = np.maximum(e_raw, 0.0)
    var = b + e
    num = np.maximum(var**2 - var_e, b**2)
    spread = (e > 0) & (var_e > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        df = np.where(spread, np.maximum(2.0 * num / np.where(spread, var_e, 1.0), 1.0), np.inf)
    se = np.sqrt(var)
    half = _quantile(0.5 + confidence / 2.0, df) * se
    nan = np.isnan(est)
    se = np.where(nan, np.nan, se)
    return RateIntervals(estimate=est, low=est - half, high=est + half, se=se, df=np.where(nan, np.nan, df))


@dataclass(frozen=True)
class GridComparison:
    """:func:`grid_comparison`'s answer, in rates per trial (multiply by 100 for per 100)."""

    cells: RateIntervals
    """Per variant and state, that state minus the reference state: shape (..., variants, states - 1)."""
    mean: RateIntervals
    """The mean over the variants that have both cells: shape (..., states - 1)."""
    variants: FloatArray
    """How many variants enter each mean."""


def grid_comparison(events: Any, trials: Any, confidence: float = 0.95, variance: str = "binomial") -> GridComparison:
    """Differences of event rates in a grid of runs shaped like the results page: ``events`` and
    ``trials`` of shape (..., variants, states, runs) (0 trials: no such run), state 0 the reference
    (base). Each variant's seed spread is pooled over its states; see the comment above
    :class:`CellMoments`. Leading axes are independent grids (the coverage test's repetitions).
    ``variance``: the counts' within-run variance (:data:`VARIANCES`)."""
    return _grid_comparison(cell_moments(events, trials, variance), confidence)


def value_grid_comparison(values: Any, confidence: float = 0.95) -> GridComparison:
    """:func:`grid_comparison` of a continuous per-run measure (``values`` of shape (..., variants,
    states, runs), NaN: no such run): the cells' between-run variances, modelled as v m^2 with v
    pooled over each variant's states (:func:`value_moments`), Satterthwaite t."""
    return _grid_comparison(value_moments(values), confidence)


def _grid_comparison(cm: CellMoments, confidence: float) -> GridComparison:
    spread = seed_spread(cm, axis=-1)
    load = spread_loading(cm, spread, axis=-1)
    d = cm.rate[..., 1:] - cm.rate[..., :1]
    b = cm.binomial_var[..., 1:] + cm.binomial_var[..., :1]
    a = load[..., 1:] + load[..., :1]
    x, vx = spread.excess[..., None, None], spread.excess_var[..., None, None]
    cells = combined_interval(d, b, a[..., None], x, vx, confidence)
    ok = ~np.isnan(d)
    k = ok.sum(-2).astype(float)
    w = np.where(ok, 1.0, 0.0) / np.maximum(k, 1.0)[..., None, :]  # (..., V, S-1)
    with np.errstate(invalid="ignore"):
        est = np.where(k > 0, np.where(ok, d, 0.0).sum(-2) / np.maximum(k, 1.0), np.nan)
    bm = (w**2 * np.where(ok, b, 0.0)).sum(-2)
    am = np.moveaxis(w**2 * a, -2, -1)  # (..., S-1, V): one group per variant
    mean = combined_interval(est, bm, am, spread.excess[..., None, :], spread.excess_var[..., None, :], confidence)
    return GridComparison(cells=cells, mean=mean, variants=k)


@dataclass(frozen=True)
class RateCell:
    """One cell's rate for :func:`rate_interval`: its moments and its group's seed spread."""

    rate: float
    binomial_var: float
    loading: float
    group: object
    """Key of its group (cells of one group share ``excess``)."""
    excess: float
    excess_var: float
    runs: int


def rate_cells(cells: Mapping[Any, tuple[Sequence[int], Sequence[int]]],
               group_of: Any = lambda key: key, variance: str = "binomial") -> dict[Any, RateCell]:
    """:class:`RateCell` of each cell ``key -> (events per run, trials per run)``; cells with equal
    ``group_of(key)`` pool their seed spread (the page: a variant's state modes in one traffic).
    ``variance``: the counts' within-run variance (:data:`VARIANCES`)."""
    def moments(keys: list[Any]) -> CellMoments:
        width = max(len(cells[key][0]) for key in keys)
        ev = np.zeros((len(keys), max(width, 1)))
        tr = np.zeros_like(ev)
        for i, key in enumerate(keys):
            k, n = cells[key]
            if len(k) != len(n):
                raise ValueError(f"rate_cells: cell {key!r} has {len(k)} event counts and {len(n)} trial counts")
            ev[i, :len(k)], tr[i, :len(n)] = k, n
        return cell_moments(ev, tr, variance)
    return _rate_cells(cells, group_of, moments)


def value_cells(cells: Mapping[Any, Sequence[float]], group_of: Any = lambda key: key) -> dict[Any, RateCell]:
    """:class:`RateCell` of each cell ``key -> per-run values`` of a continuous measure (NaN values
    are absent runs), for :func:`rate_interval`; the arithmetic of :func:`value_grid_comparison`."""
    def moments(keys: list[Any]) -> CellMoments:
        width = max(len(cells[key]) for key in keys)
        x = np.full((len(keys), max(width, 1)), np.nan)
        for i, key in enumerate(keys):
            x[i, :len(cells[key])] = cells[key]
        return value_moments(x)
    return _rate_cells(cells, group_of, moments)


def _rate_cells(cells: Mapping[Any, Any], group_of: Any, moments: Any) -> dict[Any, RateCell]:
    groups: dict[object, list[Any]] = {}
    for key in cells:
        groups.setdefault(group_of(key), []).append(key)
    out: dict[Any, RateCell] = {}
    for g, keys in groups.items():
        cm = moments(keys)
        spread = seed_spread(cm, axis=-1)
        load = spread_loading(cm, spread, axis=-1)
        for i, key in enumerate(keys):
            out[key] = RateCell(float(cm.rate[i]), float(cm.binomial_var[i]), float(load[i]), g,
                                float(spread.excess), float(spread.excess_var), int(cm.runs[i]))
    return out


def rate_interval(terms: Sequence[tuple[float, RateCell]], confidence: float = 0.95) -> Interval:
    """Interval of ``sum w * cell.rate`` over ``terms`` (w, cell): e.g. [(1, a), (-1, b)] for a - b,
    or a mean over variants of differences. Same arithmetic as :func:`grid_comparison`."""
    if not terms or any(math.isnan(c.rate) for _, c in terms):
        return Interval(math.nan, math.nan, math.nan, 0)
    est = math.fsum(w * c.rate for w, c in terms)
    b = math.fsum(w * w * c.binomial_var for w, c in terms)
    groups: dict[object, list[float]] = {}
    for w, c in terms:
        g = groups.setdefault(c.group, [0.0, c.excess, c.excess_var])
        g[0] += w * w * c.loading
    a, x, vx = (np.array([g[i] for g in groups.values()]) for i in range(3))
    iv = combined_interval(est, b, a, x, vx, confidence)
    return iv.interval(n=min(c.runs for _, c in terms))


# --- what a comparison can resolve -------------------------------------------------------------


def min_detectable_difference(se: Any, df: Any = math.inf, confidence: float = 0.95,
                              power: float = 0.8) -> Any:
    """Smallest true difference a two-sided test at ``1 - confidence`` detects with ``power``, from
    the standard error (and t degrees of freedom) its interval uses: (q_{1-alpha/2} + q_power) * se,
    (1.96 + 0.84) * se for a normal quantile. Float in, float out; arrays work too."""
    _check_confidence(confidence)
    if not 0.0 < power < 1.0:
        raise ValueError(f"power must be in (0, 1), got {power}")
    dfa = np.asarray(df, dtype=float)
    q = _quantile(0.5 + confidence / 2.0, dfa) + _quantile(power, dfa)
    out = q * np.asarray(se, dtype=float)
    out = np.where(np.asarray(se, dtype=float) > 0, out, np.nan)
    return float(out) if out.ndim == 0 else out


def interval_mdd(iv: Interval, confidence: float = 0.95, power: float = 0.8) -> float:
    """:func:`min_detectable_difference` of a comparison's interval: from its standard error, or for
    an interval without one (MOVER) from its half-width, half * (z_{1-alpha/2} + z_power) / z_{1-alpha/2}."""
    if not math.isnan(iv.se):
        return float(min_detectable_difference(iv.se, iv.df, confidence, power))
    if math.isnan(iv.low) or math.isnan(iv.high) or iv.high <= iv.low:
        return math.nan
    za, zb = NormalDist().inv_cdf(0.5 + confidence / 2.0), NormalDist().inv_cdf(power)
    return iv.half_width * (za + zb) / za


def episodes_per_arm(rate1: float, rate2: float, confidence: float = 0.95, power: float = 0.8,
                     variance: str = "poisson") -> int:
    """Test episodes per arm to detect a change of an event rate ``rate1 -> rate2`` (per episode)
    with a two-sided test at ``1 - confidence`` and ``power``: (z_{1-alpha/2} + z_power)^2
    (rate1 + rate2) / (rate1 - rate2)^2 (Poisson counts; no seed spread, which only adds to it).
    1.5 -> 1.275 per 100 needs about 43,000 per arm. ``variance="binomial"``: trials with at most
    one event each (a share of lane changes), p (1 - p) in place of p."""
    _check_confidence(confidence)
    if variance not in VARIANCES:
        raise ValueError(f"episodes_per_arm: variance must be one of {VARIANCES}, got {variance!r}")
    if rate1 == rate2 or rate1 < 0 or rate2 < 0:
        raise ValueError(f"episodes_per_arm: need two different non-negative rates, got {rate1}, {rate2}")
    z = NormalDist().inv_cdf(0.5 + confidence / 2.0) + NormalDist().inv_cdf(power)
    var = rate1 + rate2 if variance == "poisson" else rate1 * (1 - rate1) + rate2 * (1 - rate2)
    return math.ceil(z * z * var / (rate1 - rate2) ** 2)


def resolution_sentence(what: str, claimed_relative: float, base: float, mdd: float, *,
                        per_arm: int | None = None, per: float = 100.0, confidence: float = 0.95,
                        power: float = 0.8, unit: str | None = None, trials: str | None = "test episodes",
                        variance: str = "poisson", digits: int = 2,
                        interval: tuple[float, float] | None = None) -> str:
    """Whether a claimed relative effect (``-0.155``: 15.5 % fewer than base) at rate ``base`` (per
    ``per`` episodes) lies inside what a comparison with minimum detectable difference ``mdd``
    (same unit) resolves; ``per_arm``: the test episodes each side of the comparison has now.

    Other measures: ``unit`` names the unit (default "per 100"); ``trials`` what a count counts
    (e.g. "lane changes", with ``variance="binomial"`` for a share of them), or None for a
    continuous measure (TET per km), which has no episode count: the sentence then says how many
    times the runs detecting it takes, (MDD / claimed)^2 (the standard error shrinks with the root
    of the runs; a rough figure, the t quantile's degrees of freedom grow too).

    ``interval``: the measured difference's 95 % interval (low, high), same unit. Where it excludes
    the claimed change the sentence says the data contradict the claim; where it excludes 0 but not
    the claim, that a difference was detected in the claim's range. Where the episodes per arm
    already exceed those the test episodes' noise alone would need, the seeds' spread is named as
    what limits the comparison."""
    u = unit or f"per {per:g}"
    pct = f"{100 * claimed_relative:+.1f} %"
    if math.isnan(base) or base <= 0:
        return f"{what}: the claimed {pct} cannot be sized here (no event in the base cells)."
    size = abs(claimed_relative) * base
    head = (f"{what}: the claimed {pct} is {size:.{digits}f} {u} at this base rate ({base:.{digits}f} {u})")
    if math.isnan(mdd):
        return head + "; this comparison has no standard error to size it by (no event on either side)."
    level = f"{100 * power:.0f} % power, two-sided {100 * (1 - confidence):g} %"
    res = f"the comparison detects differences of {mdd:.{digits}f} {u} ({100 * mdd / base:.0f} % of base) at {level}"
    if interval is not None and not any(math.isnan(x) for x in interval):
        lo, hi = interval
        claim, iv = claimed_relative * base, f"[{lo:+.{digits}f}, {hi:+.{digits}f}]"
        if not lo <= claim <= hi:
            return (f"{head}; {res}. The measured difference's 95 % interval {iv} excludes the claimed "
                    f"{claim:+.{digits}f} {u}: the data contradict the claim.")
        if lo > 0 or hi < 0:
            return (f"{head}; {res}. The measured difference's 95 % interval {iv} excludes 0 and contains the "
                    f"claimed {claim:+.{digits}f} {u}: a difference is detected, in the claim's range.")
    if size >= mdd:
        return f"{head}; {res}: the claimed effect lies inside what it resolves."
    below = f"{head}; {res}: the claimed effect is below what it resolves, so *no detectable difference* does not contradict it"
    if trials is None:
        times = (mdd / size) ** 2
        return f"{below} (detecting it needs roughly {times:.{1 if times < 10 else 0}f} times the runs per cell here)."
    need = episodes_per_arm(base / per, base * (1 + claimed_relative) / per, confidence, power, variance)
    if per_arm and per_arm >= need:
        return (f"{below} (the {trials}' noise alone would let {need:,} per arm detect it and it has {per_arm:,}: "
                "the spread between training seeds is what limits it, so more seeds, not more test episodes, "
                "would resolve it).")
    now = f", against {per_arm:,} here" if per_arm else ""
    return f"{below} (detecting it needs at least {need:,} {trials} per arm{now})."

"""Do the results page's intervals cover? Grids shaped like the page (5 variants x 3 state modes x
3 training seeds x N test episodes per run) are simulated with a known true difference between the
states, a seed-level spread of the per-run rate (per-run rate = cell rate x lognormal(0, sigma)) and
rare events (0.5-3 collisions per 100) or a frequent measure (10-40 per 100). The page's intervals
(``stats.grid_comparison``: per-cell differences and the mean over the variants) must cover the true
difference in 93-97 % of the repetitions, and without a difference the *lower* / *higher* verdicts
must fire in at most 5 %.

The default run has a small seeded form (a few hundred repetitions, bands widened by their sampling
margin); ``pytest -m slow -s tests/evaluate/test_coverage.py`` runs thousands and prints the figures
of the page's method beside the method it replaced (t over seeds widened to the pooled Wilson
interval, MOVER differences) and an rliable-style stratified bootstrap over seeds.
``python tests/evaluate/test_coverage.py [REPS]`` prints the same table.

The ego-caused measures of the page have their own simulations, each shaped like its numbers: unsafe
lane changes per episode (a count that may exceed one per episode, clustered in episodes: negative
binomial per episode; ``stats.grid_comparison(..., variance="poisson")``), the unsafe share of the
lane changes (a binomial over a random number of lane changes per run) and TET per km (a continuous
rate per run: a few episodes with exposure, gamma-distributed; ``stats.value_grid_comparison``).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pytest
from scipy.special import ndtr

from pdrl.experiments import report, stats
from pdrl.experiments.tables import METRICS, PROPORTIONS, method_metrics

V, S, R = 5, 3, 3  # variants, states (base, ground truth, predicted), training seeds
N = 200  # test episodes per run, as on docs/results
RARE = np.linspace(0.5, 3.0, V) / 100  # base collision rate of each variant, per episode
FREQUENT = np.linspace(10.0, 40.0, V) / 100
EFFECT = np.array([1.0, 1 - 0.155, 1 - 0.082])  # the paper's mean improvements with GT / predicted TTLC
NULL = np.array([1.0, 1.0, 1.0])
Z = 1.959963984540054

# (cell low, cell high, mean low, mean high) in rates per episode, shapes (reps, V, S-1) and (reps, S-1)
Bounds = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
Method = Callable[[np.ndarray, np.ndarray, np.random.Generator], Bounds]


def expected_rate(lam: np.ndarray, sigma: float) -> np.ndarray:
    """E[min(1, lam * L)], L ~ lognormal(0, sigma): the cell's true rate (the mean over seeds)."""
    lam = np.asarray(lam, dtype=float)
    if sigma == 0:
        return np.minimum(lam, 1.0)
    c = np.log(1.0 / lam)
    return lam * np.exp(sigma**2 / 2) * ndtr((c - sigma**2) / sigma) + (1.0 - ndtr(c / sigma))


def simulate(rng: np.random.Generator, reps: int, base: np.ndarray, mult: np.ndarray, sigma: float,
             n: int = N, sigmas: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Events and trials, shape (reps, V, S, R): run rate min(1, base_v * mult_s * L), L lognormal.
    ``sigmas``: one seed spread per variant instead of ``sigma``."""
    lam = base[:, None] * mult[None, :]
    sig = np.full(V, sigma) if sigmas is None else np.asarray(sigmas, dtype=float)
    spread = np.exp(sig[None, :, None, None] * rng.standard_normal((reps, V, S, R)))
    events = rng.binomial(n, np.minimum(1.0, lam[None, :, :, None] * spread))
    return events, np.full(events.shape, n)


def true_differences(base: np.ndarray, mult: np.ndarray, sigma: float,
                     sigmas: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    sig = np.full(V, sigma) if sigmas is None else np.asarray(sigmas, dtype=float)
    lam = base[:, None] * mult[None, :]
    truth = np.stack([expected_rate(lam[v], float(sig[v])) for v in range(V)])
    d = truth[:, 1:] - truth[:, :1]
    return d, d.mean(0)


def page_method(events: np.ndarray, trials: np.ndarray, rng: np.random.Generator) -> Bounds:
    """What the page uses: :func:`pdrl.experiments.stats.grid_comparison`."""
    g = stats.grid_comparison(events, trials)
    return g.cells.low, g.cells.high, g.mean.low, g.mean.high


def _wilson(k: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = k / n
    d = 1 + Z * Z / n
    c = (p + Z * Z / (2 * n)) / d
    h = Z * np.sqrt(p * (1 - p) / n + Z * Z / (4 * n * n)) / d
    return np.where(k == 0, 0.0, np.maximum(0.0, c - h)), np.where(k == n, 1.0, np.minimum(1.0, c + h))


def old_method(events: np.ndarray, trials: np.ndarray, rng: np.random.Generator) -> Bounds:
    """The method the page used before (vectorised; test_old_method_is_the_library_s checks it against
    stats.t_interval, stats.wilson_interval, stats.difference and stats.mean_difference): a cell's t
    interval over its seeds' rates, widened to the pooled episodes' Wilson interval and kept >= 0;
    differences by MOVER; the mean over variants by MOVER over the five."""
    rate = events / trials
    m = rate.mean(-1)
    t = stats.t_quantile(0.975, R - 1) * rate.std(-1, ddof=1) / np.sqrt(R)
    wl, wh = _wilson(events.sum(-1), trials.sum(-1))
    lo, hi = np.maximum(0.0, np.minimum(m - t, wl)), np.minimum(1.0, np.maximum(m + t, wh))
    a, b = m[..., 1:], m[..., :1]
    d = a - b
    dl = d - np.hypot(a - lo[..., 1:], hi[..., :1] - b)
    dh = d + np.hypot(hi[..., 1:] - a, b - lo[..., :1])
    md = d.mean(-2)
    return (dl, dh, md - np.sqrt(((d - dl) ** 2).sum(-2)) / V, md + np.sqrt(((dh - d) ** 2).sum(-2)) / V)


def bootstrap_method(events: np.ndarray, trials: np.ndarray, rng: np.random.Generator,
                     resamples: int = 400) -> Bounds:
    """rliable's stratified bootstrap (Agarwal et al. 2021), here by hand: each cell's seeds are
    resampled with replacement, the differences recomputed, 2.5 / 97.5 % percentiles."""
    rate = events / trials
    idx = rng.integers(0, R, (resamples, *rate.shape))
    boot = np.take_along_axis(np.broadcast_to(rate, idx.shape), idx, -1).mean(-1)
    d = boot[..., 1:] - boot[..., :1]
    lo, hi = np.percentile(d, [2.5, 97.5], axis=0)
    mlo, mhi = np.percentile(d.mean(-2), [2.5, 97.5], axis=0)
    return lo, hi, mlo, mhi


@dataclass(frozen=True)
class Figures:
    cells: float
    """Share of the per-cell difference intervals that contain the true difference."""
    mean: float
    """The same for the mean over the variants."""
    cells_verdicts: float
    """Share of the per-cell intervals that exclude 0 (a *lower* / *higher* verdict)."""
    mean_verdicts: float


def measure(method: Method, reps: int, base: np.ndarray, mult: np.ndarray, sigma: float, seed: int,
            n: int = N, sigmas: np.ndarray | None = None) -> Figures:
    rng = np.random.default_rng(seed)
    events, trials = simulate(rng, reps, base, mult, sigma, n, sigmas)
    d, md = true_differences(base, mult, sigma, sigmas)
    lo, hi, mlo, mhi = method(events, trials, rng)
    return Figures(cells=float(((lo <= d) & (d <= hi)).mean()), mean=float(((mlo <= md) & (md <= mhi)).mean()),
                   cells_verdicts=float(((hi < 0) | (lo > 0)).mean()), mean_verdicts=float(((mhi < 0) | (mlo > 0)).mean()))


def against_rule(events: np.ndarray, trials: np.ndarray, rule_events: np.ndarray, rule_trials: int) -> stats.RateIntervals:
    """Every agent cell minus a rule-based driver's single run (report.against_rules's arithmetic:
    the agent's variant group and the rule's own group, which has no seed spread)."""
    cm = stats.cell_moments(events, trials)
    spread = stats.seed_spread(cm, axis=-1)
    load = stats.spread_loading(cm, spread, axis=-1)
    rule = stats.cell_moments(rule_events[:, None], np.full((len(rule_events), 1), rule_trials))
    return stats.combined_interval(cm.rate - rule.rate[:, None, None], cm.binomial_var + rule.binomial_var[:, None, None],
                                   load[..., None], spread.excess[..., None, None], spread.excess_var[..., None, None])


def rule_figures(reps: int, base: np.ndarray, mult: np.ndarray, rule_rate: float, sigma: float, seed: int) -> Figures:
    rng = np.random.default_rng(seed)
    events, trials = simulate(rng, reps, base, mult, sigma)
    iv = against_rule(events, trials, rng.binomial(N, rule_rate, size=reps), N)
    truth = np.stack([expected_rate(base[v] * mult, sigma) for v in range(V)]) - rule_rate
    inside = (iv.low <= truth) & (truth <= iv.high)
    return Figures(cells=float(inside.mean()), mean=math.nan,
                   cells_verdicts=float(((iv.high < 0) | (iv.low > 0)).mean()), mean_verdicts=math.nan)


def margin(count: int, p: float = 0.05, k: float = 2.5) -> float:
    """k binomial standard errors of a share p measured over ``count`` repetitions."""
    return k * math.sqrt(p * (1 - p) / count)


# --- the ego-caused measures ----------------------------------------------------------------------

KM = 80.0  # km per run: 200 episodes of 400 m
EGO_REGIMES: dict[str, dict[str, np.ndarray]] = {
    # unsafe lane changes per episode
    "unsafe": {"rare": np.linspace(1.0, 5.0, V) / 100, "frequent": np.linspace(10.0, 50.0, V) / 100},
    # share of the lane changes that are unsafe
    "share": {"rare": np.linspace(3.0, 10.0, V) / 100, "frequent": np.linspace(10.0, 40.0, V) / 100},
    # share of the episodes with any exposure to a low TTC (TET)
    "tet": {"rare": np.linspace(2.0, 10.0, V) / 100, "frequent": np.linspace(20.0, 60.0, V) / 100},
}
NB_SIZE = 0.5  # per-episode negative binomial size of the unsafe count: variance m (1 + 2 m) per episode
LANE_CHANGES = 1.5  # per episode (the share's trials: Poisson per run)
TET_SHAPE, TET_SCALE = 0.7, 0.5  # an exposed episode's TET, gamma (s)


def simulate_ego(kind: str, rng: np.random.Generator, reps: int, base: np.ndarray, mult: np.ndarray, sigma: float,
                 n: int = N, sigmas: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """One ego-caused measure's grids, shape (reps, V, S, R), with the run's rate scaled by
    lognormal(0, sigma) (``sigmas``: one per variant): ``unsafe`` (events, trials = episodes): the
    sum over n episodes of negative binomial counts of mean base x mult x L; ``share`` (events, trials):
    Binomial(lane changes ~ Poisson(1.5 n), min(1, rate x L)); ``tet`` (values,): TET per km, B ~
    Binomial(n, min(1, rate x L)) exposed episodes of gamma(0.7, 0.5 s) each."""
    lam = base[:, None] * mult[None, :]
    sig = np.full(V, sigma) if sigmas is None else np.asarray(sigmas, dtype=float)
    rate = lam[None, :, :, None] * np.exp(sig[None, :, None, None] * rng.standard_normal((reps, V, S, R)))
    if kind == "unsafe":  # the sum of n iid NB(size, mean m) is NB(n size, size / (size + m))
        events = rng.negative_binomial(n * NB_SIZE, NB_SIZE / (NB_SIZE + rate))
        return events, np.full(events.shape, n)
    if kind == "share":
        trials = rng.poisson(LANE_CHANGES * n, rate.shape)
        return rng.binomial(trials, np.minimum(1.0, rate)), trials
    exposed = rng.binomial(n, np.minimum(1.0, rate))
    tet = np.where(exposed > 0, rng.gamma(np.maximum(TET_SHAPE * exposed, 1e-12), TET_SCALE), 0.0)
    return (tet / KM,)


def true_ego_differences(kind: str, base: np.ndarray, mult: np.ndarray, sigma: float, n: int = N,
                         sigmas: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    sig = np.full(V, sigma) if sigmas is None else np.asarray(sigmas, dtype=float)
    lam = base[:, None] * mult[None, :]
    if kind == "unsafe":  # no cap: E[lam L] = lam exp(sigma^2 / 2)
        truth = lam * np.exp(sig[:, None] ** 2 / 2)
    else:
        truth = np.stack([expected_rate(lam[v], float(sig[v])) for v in range(V)])
        if kind == "tet":
            truth = truth * n * TET_SHAPE * TET_SCALE / KM
    d = truth[:, 1:] - truth[:, :1]
    return d, d.mean(0)


def ego_method(kind: str, data: tuple[np.ndarray, ...]) -> stats.GridComparison:
    """What the page uses for each (report.family_of): Poisson counts, binomial counts, per-run values."""
    if kind == "unsafe":
        return stats.grid_comparison(*data, variance="poisson")
    if kind == "share":
        return stats.grid_comparison(*data)
    return stats.value_grid_comparison(data[0])


def measure_ego(kind: str, reps: int, base: np.ndarray, mult: np.ndarray, sigma: float, seed: int,
                sigmas: np.ndarray | None = None) -> Figures:
    data = simulate_ego(kind, np.random.default_rng(seed), reps, base, mult, sigma, sigmas=sigmas)
    d, md = true_ego_differences(kind, base, mult, sigma, sigmas=sigmas)
    g = ego_method(kind, data)
    lo, hi, mlo, mhi = g.cells.low, g.cells.high, g.mean.low, g.mean.high
    return Figures(cells=float(((lo <= d) & (d <= hi)).mean()), mean=float(((mlo <= md) & (md <= mhi)).mean()),
                   cells_verdicts=float(((hi < 0) | (lo > 0)).mean()), mean_verdicts=float(((mhi < 0) | (mlo > 0)).mean()))


def paired_t_figures(reps: int, base: np.ndarray, mult: np.ndarray, sigma: float, seed: int) -> tuple[Figures, float, float]:
    """TET per km by a t interval over the seeds paired by number (2 degrees of freedom; the mean over
    variants: t over the seeds' means over variants), and its median half-widths over the page's
    (cells, mean)."""
    (x,) = simulate_ego("tet", np.random.default_rng(seed), reps, base, mult, sigma)
    d, md = true_ego_differences("tet", base, mult, sigma)
    diff = x[..., 1:, :] - x[..., :1, :]  # (reps, V, S-1, R)
    q = stats.t_quantile(0.975, R - 1)
    m, h = diff.mean(-1), q * diff.std(-1, ddof=1) / math.sqrt(R)
    over = diff.mean(-3)
    mm, mh = over.mean(-1), q * over.std(-1, ddof=1) / math.sqrt(R)
    g = stats.value_grid_comparison(x)
    f = Figures(cells=float(((m - h <= d) & (d <= m + h)).mean()), mean=float(((mm - mh <= md) & (md <= mm + mh)).mean()),
                cells_verdicts=math.nan, mean_verdicts=math.nan)
    return (f, float(np.median(h) / np.median(g.cells.high - g.cells.estimate)),
            float(np.median(mh) / np.median(g.mean.high - g.mean.estimate)))


@pytest.mark.parametrize("kind", list(EGO_REGIMES))
@pytest.mark.parametrize("regime", ["rare", "frequent"])
def test_the_ego_measures_intervals_cover_in_a_small_seeded_simulation(kind, regime):
    base = EGO_REGIMES[kind][regime]
    m_cells, m_mean = margin(SMALL * V), margin(SMALL)
    for mult, seed in ((EFFECT, 51), (NULL, 52)):
        f = measure_ego(kind, SMALL, base, mult, 0.3, seed)
        assert 0.93 - m_cells <= f.cells <= 0.97 + m_cells, (kind, regime, mult, f)
        assert 0.93 - m_mean <= f.mean <= 0.97 + m_mean, (kind, regime, mult, f)
        if mult is NULL:
            assert f.cells_verdicts <= 0.05 + m_cells, (kind, regime, f)
            assert f.mean_verdicts <= 0.05 + m_mean, (kind, regime, f)


def test_the_binomial_variance_does_not_fit_several_events_per_episode():
    """Why the unsafe lane changes per episode take Poisson's variance: a run may have more of them
    than episodes, which the binomial refuses, and at such rates m (1 - m) / n is too small."""
    with pytest.raises(ValueError, match="events <= trials"):
        stats.cell_moments([[250, 180, 210]], [[200, 200, 200]])
    cm = stats.cell_moments([[250, 180, 210]], [[200, 200, 200]], variance="poisson")
    m = (1.25 + 0.9 + 1.05) / 3
    assert cm.binomial_var[0] == pytest.approx(m * 3 / 200 / 9) and cm.excess[0] == pytest.approx(
        np.var([1.25, 0.9, 1.05], ddof=1) - m / 200)
    events, trials = simulate_ego("unsafe", np.random.default_rng(3), 2, EGO_REGIMES["unsafe"]["frequent"], EFFECT, 0.3)
    b, p = stats.cell_moments(events, trials).binomial_var, stats.cell_moments(events, trials, variance="poisson").binomial_var
    assert (p > b).all()  # by 1 / (1 - m): 11-100 % at 10-50 per 100
    with pytest.raises(ValueError, match="variance must be one of"):
        stats.cell_moments(events, trials, variance="normal")


def test_the_ego_measures_are_the_page_s_own_comparison():
    """report.comparison of the Poisson count and the continuous measure, from a run table, gives the
    grid functions' numbers (so the coverage above is the page's), with one run missing."""
    rng = np.random.default_rng(8)
    events, trials = simulate_ego("unsafe", rng, 1, EGO_REGIMES["unsafe"]["frequent"], EFFECT, 0.3, n=40)
    (tet,) = simulate_ego("tet", rng, 1, EGO_REGIMES["tet"]["frequent"], EFFECT, 0.3, n=40)
    events, trials, tet = events[0], trials[0].copy(), tet[0].copy()
    trials[2, 1, 0] = 0  # averaged DQN / ground truth lacks its first seed
    events = np.where(trials > 0, events, 0)
    tet[2, 1, 0] = np.nan
    names = list(GRID_VARIANTS)
    runs = _grid_runs(trials, lambda v, s, seed, n: dict(
        unsafe_lane_changes_per_100=100.0 * events[v, s, seed] / n, tet_3_per_km=tet[v, s, seed],
        tet_1_5_per_km=tet[v, s, seed]))
    meth = method_metrics(runs)
    for metric, g, scale in (("unsafe_lane_changes_per_100", stats.grid_comparison(events, trials, variance="poisson"), 100.0),
                             ("tet_3_per_km", stats.value_grid_comparison(tet), 1.0)):
        assert report.family_of(metric) == ("poisson" if scale == 100.0 else "value")
        cmp = report.comparison(meth, metric=metric, runs=runs).set_index("variant")
        for v, name in enumerate(names):
            for s, state in ((0, "ground_truth"), (1, "predicted")):
                want = g.cells.interval((v, s), scale=scale)
                got = cmp.loc[name, [f"{state}_minus_base", f"{state}_minus_base_low", f"{state}_minus_base_high"]]
                assert list(got) == pytest.approx([want.estimate, want.low, want.high], rel=1e-9, abs=1e-12), (metric, name)
                assert cmp.loc[name, f"{state}_minus_base_mdd"] == pytest.approx(
                    stats.min_detectable_difference(want.se, want.df), rel=1e-9)
        for s, state in ((0, "ground_truth"), (1, "predicted")):
            want = g.mean.interval(s, scale=scale)
            got = cmp.loc["mean", [f"{state}_minus_base", f"{state}_minus_base_low", f"{state}_minus_base_high"]]
            assert list(got) == pytest.approx([want.estimate, want.low, want.high], rel=1e-9)


def test_a_true_tet_difference_of_one_mdd_is_detected_with_80_percent_power():
    """The continuous method's MDD means what it says: as the power check above, on TET per km."""
    base, rel = EGO_REGIMES["tet"]["frequent"], 0.0
    for step in range(4):
        mult = np.array([1.0, 1.0 - rel, 1.0 - rel])
        (x,) = simulate_ego("tet", np.random.default_rng(71 + step), SMALL, base, mult, 0.3)
        g = stats.value_grid_comparison(x)
        mdd = float(np.median(stats.min_detectable_difference(g.mean.se[:, 0], g.mean.df[:, 0])))
        rel = mdd / float(expected_rate(base, 0.3).mean() * N * TET_SHAPE * TET_SCALE / KM)
    f = measure_ego("tet", SMALL, base, np.array([1.0, 1.0 - rel, 1.0 - rel]), 0.3, 79)
    assert 0.8 - margin(SMALL, 0.2, 3) <= f.mean_verdicts <= 0.8 + margin(SMALL, 0.2, 3), (rel, f)


# --- the small seeded form (default run) -------------------------------------------------------

SMALL = 400


@pytest.mark.parametrize("regime, base", [("rare", RARE), ("frequent", FREQUENT)])
def test_the_page_s_intervals_cover_in_a_small_seeded_simulation(regime, base):
    # bands: 93-97 % widened by 2.5 standard errors; the per-cell count is the repetitions x variants
    # (the cells of one repetition share their base cells and seed spreads: not fully independent),
    # the mean's the repetitions
    m_cells, m_mean = margin(SMALL * V), margin(SMALL)
    for mult, seed in ((EFFECT, 11), (NULL, 12)):
        f = measure(page_method, SMALL, base, mult, 0.3, seed)
        assert 0.93 - m_cells <= f.cells <= 0.97 + m_cells, (regime, mult, f)
        assert 0.93 - m_mean <= f.mean <= 0.97 + m_mean, (regime, mult, f)
        if mult is NULL:
            assert f.cells_verdicts <= 0.05 + m_cells, (regime, f)
            assert f.mean_verdicts <= 0.05 + m_mean, (regime, f)


def test_the_old_method_is_too_wide():
    """Why it was replaced: t over 3 seeds has 2 degrees of freedom (quantile 4.30), and MOVER adds
    the two cells' half-widths at that quantile, and the mean's over five variants too."""
    for base in (RARE, FREQUENT):
        f = measure(old_method, SMALL, base, EFFECT, 0.3, 13)
        assert f.cells > 0.97 + margin(SMALL * V) and f.mean > 0.97 + margin(SMALL), f


def test_old_method_is_the_library_s():
    rng = np.random.default_rng(5)
    events, trials = simulate(rng, 3, RARE, EFFECT, 0.3)
    lo, hi, mlo, mhi = old_method(events, trials, rng)
    for rep in range(3):
        pairs: dict[int, list[tuple[stats.Interval, stats.Interval]]] = {1: [], 2: []}
        for v in range(V):
            cells = []
            for s in range(S):
                k, n = events[rep, v, s], trials[rep, v, s]
                t = stats.t_interval(list(k / n))
                w = stats.wilson_interval(int(k.sum()), int(n.sum()))
                cells.append(stats.Interval(t.estimate, max(0.0, min(t.low, w.low)), min(1.0, max(t.high, w.high)), R))
            for s in (1, 2):
                d = stats.difference(cells[s], cells[0])
                assert (d.low, d.high) == pytest.approx((lo[rep, v, s - 1], hi[rep, v, s - 1]))
                pairs[s].append((cells[s], cells[0]))
        for s in (1, 2):
            md = stats.mean_difference(pairs[s])
            assert (md.low, md.high) == pytest.approx((mlo[rep, s - 1], mhi[rep, s - 1]))


def test_the_coverage_is_measured_on_the_page_s_own_comparison():
    """report.comparison (from a run table) gives grid_comparison's numbers, so the coverage above is
    the page's: a simulated grid, with one run and one cell missing, through the run table."""
    rng = np.random.default_rng(7)
    events, trials = simulate(rng, 1, FREQUENT, EFFECT, 0.3, n=40)
    events, trials = events[0], trials[0].copy()
    trials[1, 2, 2] = 0  # double DQN / predicted lacks its third seed
    trials[4, 1, :] = 0  # noisy DQN / ground truth has no run
    events = np.where(trials > 0, events, 0)
    names = list(GRID_VARIANTS)
    runs = _grid_runs(trials, collisions=events)
    meth = method_metrics(runs)
    cmp = report.comparison(meth, runs=runs).set_index("variant")
    g = stats.grid_comparison(events, trials)
    for v, name in enumerate(names):
        for s, state in ((0, "ground_truth"), (1, "predicted")):
            want = g.cells.interval((v, s), scale=100.0)
            got = cmp.loc[name, [f"{state}_minus_base", f"{state}_minus_base_low", f"{state}_minus_base_high"]]
            if math.isnan(want.estimate):
                assert got.isna().all()
                continue
            assert list(got) == pytest.approx([want.estimate, want.low, want.high], rel=1e-9, abs=1e-12)
            assert cmp.loc[name, f"{state}_minus_base_mdd"] == pytest.approx(
                stats.min_detectable_difference(want.se, want.df), rel=1e-9)
    for s, state in ((0, "ground_truth"), (1, "predicted")):
        want = g.mean.interval(s, scale=100.0)
        got = cmp.loc["mean", [f"{state}_minus_base", f"{state}_minus_base_low", f"{state}_minus_base_high"]]
        assert list(got) == pytest.approx([want.estimate, want.low, want.high], rel=1e-9)
    assert g.mean.estimate.shape == (2,) and list(g.variants) == [4, 5]
    # agents against a rule-based driver: against_rules is against_rule's arithmetic
    rule_k = 1
    runs = pd.concat([runs, pd.DataFrame([{**_run_row("mobil", "base", 0, 40, rule_k), "kind": "rule",
                                          "method": "mobil", "run": ""}])], ignore_index=True)
    vs = report.against_rules(method_metrics(runs), runs=runs).set_index(["variant", "state"])
    iv = against_rule(events[None], trials[None], np.array([rule_k]), 40)
    for v, name in enumerate(names):
        for s, state in enumerate(GRID_STATES):
            if (name, state) in vs.index:
                want = iv.interval((0, v, s), scale=100.0)
                assert vs.loc[(name, state), ["minus_rule_low", "minus_rule_high"]].tolist() == pytest.approx(
                    [want.low, want.high], rel=1e-9)


GRID_VARIANTS = ("dqn", "double", "averaged", "duelling", "noisy")
GRID_STATES = ("base", "ground_truth", "predicted")


def _grid_runs(trials: np.ndarray, extra=None, collisions: np.ndarray | None = None) -> pd.DataFrame:
    """The run table of a simulated (variant, state, seed) grid: one row per run with trials > 0,
    ``collisions[v, s, seed]`` collisions (0 without), and ``extra(v, s, seed, n)``'s columns."""
    rows = []
    for v, name in enumerate(GRID_VARIANTS):
        for s, state in enumerate(GRID_STATES):
            for seed in range(trials.shape[2]):
                n = int(trials[v, s, seed])
                if n:
                    k = 0 if collisions is None else int(collisions[v, s, seed])
                    row = _run_row(name, state, seed + 1, n, k)
                    if extra is not None:
                        row.update(extra(v, s, seed, n))
                    rows.append(row)
    return pd.DataFrame(rows)


def _run_row(variant: str, state: str, seed: int, n: int, k: int) -> dict:
    """A run-table row (pdrl.experiments.tables.run_metrics's columns) with k collisions, all the ego's."""
    row: dict = dict(kind="agent", method=f"{variant}/{state}", variant=variant, state=state, traffic="replay",
                     seed=seed, run=f"{variant}-{state}-s{seed}", episodes=n, collisions=k, distance_km=0.4 * n)
    for name in PROPORTIONS:
        hits = {"collisions_per_100": k, "ego_fault_per_100": k, "success_pct": n - k}.get(name, 0)
        w = stats.wilson_interval(hits, n)
        row[name], row[f"{name}_low"], row[f"{name}_high"] = 100 * w.estimate, 100 * w.low, 100 * w.high
        row[f"{name}_trials"] = n
    for name in METRICS:
        row.setdefault(name, 1.0)
    return row


# --- minimum detectable difference and sample size ---------------------------------------------


def test_min_detectable_difference_is_the_se_times_the_two_quantiles():
    assert stats.min_detectable_difference(1.0) == pytest.approx(1.959964 + 0.841621, rel=1e-6)
    assert stats.min_detectable_difference(0.5, 4.0) == pytest.approx(0.5 * (2.776445 + 0.940965), rel=1e-5)
    assert math.isnan(stats.min_detectable_difference(0.0))
    # an interval without a standard error (MOVER): from its half-width
    iv = stats.Interval(0.0, -1.959964, 1.959964, 3)
    assert stats.interval_mdd(iv) == pytest.approx(1.959964 + 0.841621, rel=1e-6)
    assert stats.interval_mdd(stats.Interval(0.0, -1.0, 1.0, 3, se=0.25, df=math.inf)) == pytest.approx(0.25 * 2.801585)


def test_a_true_difference_of_one_mdd_is_detected_with_80_percent_power():
    """Power check on the page's mean over variants, frequent measure: a relative effect whose true
    difference equals the median MDD the grids with that effect report (found by a few fixed-point
    steps: the MDD shrinks with the rate) is called lower in about 80 % of the repetitions."""
    rel = 0.0
    for step in range(4):
        mult = np.array([1.0, 1.0 - rel, 1.0 - rel])
        events, trials = simulate(np.random.default_rng(21 + step), SMALL, FREQUENT, mult, 0.3)
        g = stats.grid_comparison(events, trials)
        mdd = float(np.median(stats.min_detectable_difference(g.mean.se[:, 0], g.mean.df[:, 0])))
        rel = mdd / float(expected_rate(FREQUENT, 0.3).mean())
    f = measure(page_method, SMALL, FREQUENT, np.array([1.0, 1.0 - rel, 1.0 - rel]), 0.3, 29)
    assert 0.8 - margin(SMALL, 0.2, 3) <= f.mean_verdicts <= 0.8 + margin(SMALL, 0.2, 3), (rel, f)


def test_episodes_per_arm_worked_example():
    # FIELD_NOTES: 1.5 -> 1.275 per 100 at alpha 0.05 two-sided and 80 % power: about 43,000 per arm
    n = stats.episodes_per_arm(0.015, 0.01275)
    assert n == pytest.approx(43_000, rel=0.005)
    assert n == math.ceil((1.959964 + 0.841621) ** 2 * 0.02775 / 0.00225**2)
    with pytest.raises(ValueError):
        stats.episodes_per_arm(0.01, 0.01)


def test_resolution_sentence_says_whether_the_claim_is_resolved():
    small = stats.resolution_sentence("Ground truth", -0.155, 1.5, 1.0, per_arm=3000)
    assert "below what it resolves" in small and "3,000 here" in small
    assert f"{stats.episodes_per_arm(0.015, 0.015 * 0.845):,}" in small
    big = stats.resolution_sentence("Ground truth", -0.155, 12.0, 1.0)
    assert "lies inside what it resolves" in big and "1.86 per 100" in big
    assert "no standard error" in stats.resolution_sentence("x", -0.1, 1.0, math.nan)
    assert "cannot be sized" in stats.resolution_sentence("x", -0.1, 0.0, 1.0)


def test_resolution_sentence_reads_the_measured_interval():
    """The claim -15.5 % of 3.17 per 100 is -0.49: an interval above 0 contradicts it, one around it
    below 0 detects it, one around 0 and the claim is the MDD's sentence; enough episodes with a
    too-wide interval name the seeds' spread."""
    args = ("Ground truth", -0.155, 3.17, 0.76)
    up = stats.resolution_sentence(*args, per_arm=59_175, interval=(0.24, 1.31))
    assert "[+0.24, +1.31] excludes the claimed -0.49 per 100: the data contradict the claim" in up
    assert "does not contradict" not in up
    down = stats.resolution_sentence(*args, interval=(-0.9, -0.1))
    assert "excludes 0 and contains the claimed -0.49" in down
    tie = stats.resolution_sentence(*args, per_arm=59_175, interval=(-0.6, 0.4))
    need = stats.episodes_per_arm(0.0317, 0.0317 * 0.845)
    assert "does not contradict it" in tie and need < 59_175
    assert f"alone would let {need:,} per arm detect it and it has 59,175" in tie and "more seeds" in tie
    few = stats.resolution_sentence(*args, per_arm=3_000, interval=(-0.6, 0.4))
    assert f"needs at least {need:,} test episodes per arm, against 3,000 here" in few


# --- the long form -----------------------------------------------------------------------------

LONG = 5000
METHODS: dict[str, Method] = {"page": page_method, "old": old_method, "bootstrap": bootstrap_method}


def coverage_table(reps: int, methods: dict[str, Method] = METHODS) -> list[dict]:
    rows = []
    for regime, base in (("rare", RARE), ("frequent", FREQUENT)):
        for sigma in (0.0, 0.25, 0.5):
            for effect, mult in (("effect", EFFECT), ("null", NULL)):
                seed = 1000 + 100 * (regime == "rare") + int(40 * sigma) + (effect == "null")
                for name, method in methods.items():
                    f = measure(method, reps if name != "bootstrap" else min(reps, 1000), base, mult, sigma, seed)
                    rows.append(dict(regime=regime, sigma=sigma, effect=effect, method=name, **f.__dict__))
    return rows


def print_table(rows: list[dict], reps: int) -> None:
    print(f"\ncoverage over {reps} simulated grids each ({V} variants x {S} states x {R} seeds x {N} episodes; "
          "bootstrap over at most 1000), % [null: verdict rate %]")
    print(f"{'regime':9s} {'sigma':>5s} {'effect':7s} " + " ".join(f"{m:>27s}" for m in METHODS))
    keyed = {(r["regime"], r["sigma"], r["effect"], r["method"]): r for r in rows}
    for regime, sigma, effect in dict.fromkeys((r["regime"], r["sigma"], r["effect"]) for r in rows):
        cells = []
        for m in METHODS:
            r = keyed[regime, sigma, effect, m]
            c = f"{100 * r['cells']:5.1f}/{100 * r['mean']:5.1f}"
            if effect == "null":
                c += f" [{100 * r['cells_verdicts']:4.1f}/{100 * r['mean_verdicts']:4.1f}]"
            cells.append(f"{c:>27s}")
        print(f"{regime:9s} {sigma:5.2f} {effect:7s} " + " ".join(cells))
    print("(cells / mean over variants)")


@pytest.mark.slow
def test_the_page_s_intervals_cover_93_to_97_percent():
    rows = coverage_table(LONG)
    print_table(rows, LONG)
    hetero = []
    for base in (RARE, FREQUENT):
        sig = np.array([0.7, 0.5, 0.3, 0.15, 0.0])  # seed spread differs between the variants
        for s in (sig, sig[::-1]):
            hetero.append(measure(page_method, LONG, base, EFFECT, 0.0, 31, sigmas=s))
    print("seed spread differing by variant (0 to 0.7): page " + ", ".join(
        f"{100 * f.cells:.1f}/{100 * f.mean:.1f}" for f in hetero))
    rules = []
    for rule_rate in (0.005, 0.01, 0.02):
        for sigma in (0.0, 0.25, 0.5):
            f = rule_figures(LONG, RARE, EFFECT, rule_rate, sigma, 41)
            z = rule_figures(LONG, np.full(V, rule_rate), NULL, rule_rate, sigma, 42)
            rules.append((f, z))
            print(f"agents (rare) minus a rule driver at {100 * rule_rate:.1f} per 100, sigma {sigma}: "
                  f"coverage {100 * f.cells:.1f}; agents at the rule's rate: {100 * z.cells:.1f} "
                  f"[verdicts {100 * z.cells_verdicts:.1f}]")
    for r in rows:
        if r["method"] != "page":
            continue
        # with no seed spread at all the floor at the binomial variance can only widen: up to 98 % there
        top = 0.97 if r["sigma"] > 0 else 0.98
        assert 0.93 <= r["cells"] <= top and 0.93 <= r["mean"] <= top, r
        if r["effect"] == "null":
            # at most 5 % plus the sampling margin of LONG repetitions
            assert r["cells_verdicts"] <= 0.05 + margin(LONG * V, k=2) and r["mean_verdicts"] <= 0.05 + margin(LONG, k=2), r
    for f in hetero:
        assert 0.93 <= f.cells <= 0.975 and 0.93 <= f.mean <= 0.975, f
    for f, z in rules:  # a rule's single run (often no collision): conservative, never below 93 %
        assert f.cells >= 0.93 and z.cells_verdicts <= 0.05 + margin(LONG * V * S, k=2), (f, z)


def ego_coverage_table(reps: int) -> list[dict]:
    rows = []
    for kind, regimes in EGO_REGIMES.items():
        for regime, base in regimes.items():
            for sigma in (0.0, 0.25, 0.5):
                for effect, mult in (("effect", EFFECT), ("null", NULL)):
                    seed = 2000 + 300 * list(EGO_REGIMES).index(kind) + 100 * (regime == "rare") + int(40 * sigma) \
                        + (effect == "null")
                    f = measure_ego(kind, reps, base, mult, sigma, seed)
                    rows.append(dict(kind=kind, regime=regime, sigma=sigma, effect=effect, **f.__dict__))
    return rows


def print_ego_table(rows: list[dict], reps: int) -> None:
    print(f"\nego-caused measures: coverage over {reps} simulated grids each, cells / mean over variants, % "
          "[null: verdict rate %]")
    for r in rows:
        c = f"{100 * r['cells']:5.1f}/{100 * r['mean']:5.1f}"
        if r["effect"] == "null":
            c += f" [{100 * r['cells_verdicts']:4.1f}/{100 * r['mean_verdicts']:4.1f}]"
        print(f"{r['kind']:7s} {r['regime']:9s} {r['sigma']:5.2f} {r['effect']:7s} {c}")


@pytest.mark.slow
def test_the_ego_measures_intervals_cover_93_to_97_percent():
    rows = ego_coverage_table(LONG)
    print_ego_table(rows, LONG)
    for r in rows:
        top = 0.97 if r["sigma"] > 0 else 0.98
        assert 0.93 <= r["cells"] <= top and 0.93 <= r["mean"] <= top, r
        if r["effect"] == "null":
            assert r["cells_verdicts"] <= 0.05 + margin(LONG * V, k=2) and r["mean_verdicts"] <= 0.05 + margin(LONG, k=2), r
    sig = np.array([0.7, 0.5, 0.3, 0.15, 0.0])
    hetero = [measure_ego(kind, LONG, EGO_REGIMES[kind]["frequent"], EFFECT, 0.0, 61, sigmas=s)
              for kind in EGO_REGIMES for s in (sig, sig[::-1])]
    print("seed spread differing by variant (0 to 0.7), frequent: " + ", ".join(
        f"{kind} {100 * f.cells:.1f}/{100 * f.mean:.1f}" for kind, f in zip(np.repeat(list(EGO_REGIMES), 2), hetero, strict=True)))
    for f in hetero:
        assert 0.93 <= f.cells <= 0.975 and 0.93 <= f.mean <= 0.975, f
    # TET on the edge: 0.2-1 % of the episodes exposed (0.4-2 per run; many runs without any)
    edge = [measure_ego("tet", LONG, np.linspace(0.2, 1.0, V) / 100, mult, 0.25, 62) for mult in (EFFECT, NULL)]
    print("TET with 0.4-2 exposed episodes per run, sigma 0.25: effect {:.1f}/{:.1f}, null {:.1f}/{:.1f}".format(
        *(100 * x for f in edge for x in (f.cells, f.mean))))
    for f in edge:
        assert 0.93 <= f.cells <= 0.985 and 0.93 <= f.mean <= 0.985, f
    for regime, base in EGO_REGIMES["tet"].items():
        for sigma in (0.0, 0.25, 0.5):
            f, wc, wm = paired_t_figures(LONG, base, EFFECT, sigma, 63)
            print(f"TET {regime}, sigma {sigma}: t over paired seeds covers {100 * f.cells:.1f}/{100 * f.mean:.1f}, "
                  f"half-width {wc:.2f} / {wm:.2f} times the page's")


if __name__ == "__main__":
    reps = int(sys.argv[1]) if len(sys.argv) > 1 else LONG
    print_table(coverage_table(reps), reps)
    print_ego_table(ego_coverage_table(reps), reps)

"""Confidence-interval helpers against tabulated values and hand computations."""

from __future__ import annotations

import math

import pytest

from pdrl.experiments.stats import betainc, t_cdf, t_interval, t_quantile, wilson_interval


@pytest.mark.parametrize("df, q975", [(1, 12.7062047), (2, 4.3026527), (4, 2.7764451), (9, 2.2621572),
                                      (29, 2.0452296), (1000, 1.9623391)])
def test_t_quantile_matches_tables(df, q975):
    assert t_quantile(0.975, df) == pytest.approx(q975, abs=1e-6)
    assert t_quantile(0.025, df) == pytest.approx(-q975, abs=1e-6)
    assert t_cdf(q975, df) == pytest.approx(0.975, abs=1e-8)


def test_betainc_closed_forms():
    # I_x(1, 1) = x; I_x(a, 1) = x**a; symmetry I_x(a, b) = 1 - I_{1-x}(b, a)
    assert betainc(1, 1, 0.3) == pytest.approx(0.3)
    assert betainc(3, 1, 0.7) == pytest.approx(0.7**3)
    assert betainc(2.5, 4.0, 0.2) == pytest.approx(1 - betainc(4.0, 2.5, 0.8))
    with pytest.raises(ValueError, match="x must be in"):
        betainc(1, 1, 1.5)


def test_t_interval_by_hand():
    xs = [10.0, 12.0, 14.0]  # mean 12, sd 2, se 2/sqrt(3)
    iv = t_interval(xs)
    half = 4.3026527 * 2 / math.sqrt(3)
    assert (iv.estimate, iv.n) == (12.0, 3)
    assert iv.low == pytest.approx(12 - half, abs=1e-6)
    assert iv.high == pytest.approx(12 + half, abs=1e-6)
    assert iv.half_width == pytest.approx(half, abs=1e-6)


def test_t_interval_edges():
    one = t_interval([5.0])
    assert one.estimate == 5.0 and math.isnan(one.low) and math.isnan(one.high)
    assert math.isnan(t_interval([]).estimate)
    assert t_interval([1.0, float("nan"), 3.0]).n == 2
    same = t_interval([2.0, 2.0, 2.0])
    assert (same.low, same.high) == (2.0, 2.0)
    with pytest.raises(ValueError, match="confidence"):
        t_interval([1.0, 2.0], confidence=95)


def test_wilson_by_hand():
    # 10/100, z = 1.959964: centre (0.1 + z²/200) / (1 + z²/100), half as in Wilson (1927)
    z = 1.959963984540054
    n, p = 100, 0.1
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    iv = wilson_interval(10, 100)
    assert iv.estimate == 0.1
    assert iv.low == pytest.approx(centre - half) and iv.high == pytest.approx(centre + half)
    assert iv.low == pytest.approx(0.0552, abs=1e-4) and iv.high == pytest.approx(0.1744, abs=1e-4)


def test_wilson_edges():
    zero = wilson_interval(0, 20)
    assert zero.low == 0.0 and 0.0 < zero.high < 0.2
    full = wilson_interval(20, 20)
    assert full.high == 1.0 and 0.8 < full.low < 1.0
    assert math.isnan(wilson_interval(0, 0).estimate)
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(5, 3)


def test_difference_of_two_intervals_is_mover():
    from pdrl.experiments.stats import Interval, difference, mean_difference

    a, b = Interval(10.0, 6.0, 14.0, 3), Interval(4.0, 1.0, 9.0, 3)
    d = difference(a, b)
    assert d.estimate == 6.0
    assert math.isclose(d.low, 6.0 - math.hypot(4.0, 5.0)) and math.isclose(d.high, 6.0 + math.hypot(4.0, 3.0))
    # symmetric normal intervals: MOVER is the usual sqrt of summed variances
    n1, n2 = Interval(0.0, -2.0, 2.0, 3), Interval(0.0, -1.5, 1.5, 3)
    assert math.isclose(difference(n1, n2).high, 2.5)
    assert math.isnan(difference(a, Interval(1.0, math.nan, math.nan, 1)).low)
    m = mean_difference([(a, b), (n1, n2)])
    assert m.estimate == 3.0
    assert math.isclose(m.high, 3.0 + math.sqrt(5.0**2 + 2.5**2) / 2)
    assert math.isnan(mean_difference([]).estimate)


def test_verdict_reads_the_interval():
    from pdrl.experiments.report import verdict
    from pdrl.experiments.stats import Interval

    assert verdict(Interval(-3.0, -5.0, -1.0, 3)) == "lower"
    assert verdict(Interval(3.0, 1.0, 5.0, 3)) == "higher"
    assert verdict(Interval(0.5, -1.0, 2.0, 3)) == "no detectable difference"
    assert verdict(Interval(0.5, math.nan, math.nan, 1)) == "no interval"

"""95% intervals for success rates: known values, and exact coverage computed from the binomial / multinomial law."""
import math

import numpy as np
import pytest

from echo_model.policy.intervals import Z95, mean_interval, paired_difference, welch_difference, wilson_interval


def test_wilson_known_values_and_symmetry():
    assert Z95 == pytest.approx(1.959964, abs=1e-6)
    assert wilson_interval(8, 16) == pytest.approx((0.28, 0.72), abs=1e-4)  # statsmodels' wilson for 8 / 16
    low, high = wilson_interval(0, 16)
    assert low == 0.0 and high == pytest.approx(Z95 ** 2 / (16 + Z95 ** 2))  # 0.1936: never collapses at 0 / n
    for k in range(17):
        lo, hi = wilson_interval(k, 16)
        mirror = wilson_interval(16 - k, 16)
        assert lo <= k / 16 <= hi and (lo, hi) == pytest.approx((1 - mirror[1], 1 - mirror[0]))
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(5, 4)


def _wilson_coverage(n: int, p: float) -> float:
    return sum(math.comb(n, k) * p ** k * (1 - p) ** (n - k) for k in range(n + 1)
               if wilson_interval(k, n)[0] <= p <= wilson_interval(k, n)[1])


def test_wilson_covers_95_percent_at_16_episodes():
    coverage = [_wilson_coverage(16, p) for p in np.linspace(0.05, 0.95, 91)]
    # the normal (Wald) interval averages 0.88 here, with 0.56 at the worst p
    assert 0.945 < np.mean(coverage) < 0.96 and min(coverage) > 0.92


def _paired_coverage(n: int, p_a_only: float, p_b_only: float) -> float:
    """Exact coverage of the true difference over every paired table of n episodes."""
    total = 0.0
    for a in range(n + 1):
        for b in range(n + 1 - a):
            prob = (math.comb(n, a) * math.comb(n - a, b) * p_a_only ** a * p_b_only ** b
                    * (1 - p_a_only - p_b_only) ** (n - a - b))
            _, low, high = paired_difference([True] * a + [False] * b + [True] * (n - a - b),
                                             [False] * a + [True] * b + [True] * (n - a - b))
            total += prob if low <= p_a_only - p_b_only <= high else 0.0
    return total


def test_paired_difference_covers_95_percent():
    grid = [(x, y) for x in (0.05, 0.1, 0.2, 0.3, 0.4) for y in (0.05, 0.1, 0.2, 0.3, 0.4) if x + y <= 0.8]
    coverage = [_paired_coverage(16, x, y) for x, y in grid]
    # the unadjusted Wald interval of the discordant pairs gives 0.927 on average and 0.875 at the worst point
    assert 0.945 < np.mean(coverage) < 0.96 and min(coverage) > 0.93


def test_paired_difference_counts_discordant_pairs_only():
    a = [True, True, False, False, True, False]
    b = [True, False, False, True, False, False]
    diff, low, high = paired_difference(a, b)
    assert diff == pytest.approx((2 - 1) / 6) and -1 <= low < diff < high <= 1
    same, low0, high0 = paired_difference(a, a)  # no discordant pair: 0, with an interval that is not a point
    assert same == 0 and low0 < 0 < high0 and low0 == pytest.approx(-high0)
    swapped = paired_difference(b, a)
    assert swapped == pytest.approx((-diff, -high, -low))
    assert all(math.isnan(v) for v in paired_difference([], []))
    with pytest.raises(ValueError, match="equal lengths"):
        paired_difference([True], [True, False])


def test_mean_interval_is_students_t_over_runs():
    mean, low, high = mean_interval([0.0, 10.0, 20.0])  # sd 10, t(0.975, 2) = 4.302653
    assert mean == 10.0 and (low, high) == pytest.approx((10 - 4.302653 * 10 / 3 ** 0.5, 10 + 4.302653 * 10 / 3 ** 0.5))
    assert all(math.isnan(v) for v in mean_interval([50.0]))


def test_mean_interval_covers_95_percent_of_normal_samples():
    rng = np.random.default_rng(0)
    samples = rng.normal(30.0, 12.0, size=(4000, 3))
    hits = [low <= 30.0 <= high for _, low, high in map(mean_interval, samples.tolist())]
    assert 0.94 < np.mean(hits) < 0.96


def test_welch_difference_matches_scipy():
    from scipy.stats import ttest_ind

    a, b = [31.2, 43.8, 37.5], [68.8, 37.5, 50.0, 56.2]
    ci = ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    diff, low, high = welch_difference(a, b)
    assert diff == pytest.approx(np.mean(a) - np.mean(b)) and (low, high) == pytest.approx((ci.low, ci.high))
    assert all(math.isnan(v) for v in welch_difference(a, [1.0]))

"""95% intervals for closed-loop success rates over independent episodes.

`wilson_interval`: Wilson's score interval for k successes in n episodes (Wilson 1927). Unlike the normal (Wald)
interval p +- z sqrt(p (1 - p) / n) it keeps its coverage near the nominal level at small n and never collapses to
a point at 0 or n successes, which 16-episode cells often reach.

`paired_difference`: the difference of two success rates measured on the same seeds (row A and row B run episode i
on one seed), with Agresti and Min's adjusted Wald interval for matched proportions (Agresti & Min 2005, "Simple
improved confidence intervals for comparing matched proportions", Stat. Med. 24: 729-740): add 0.5 to each cell of
the paired 2 x 2 table, then use the Wald interval of the discordant pairs. Pairing removes the seed-to-seed
variation both rows share, so it is tighter than comparing two unpaired intervals.

Both cover the evaluation seeds only: a second training run of the same recipe can land elsewhere. Where a row has
several training runs (seeds), `mean_interval` (Student's t over the runs' success rates) and `welch_difference`
(Welch's t between two rows' runs) cover the spread between training runs as well.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from statistics import NormalDist

Z95 = NormalDist().inv_cdf(0.975)  # 1.95996...


def wilson_interval(successes: int, episodes: int, z: float = Z95) -> tuple[float, float]:
    """(low, high) as fractions in [0, 1] for `successes` out of `episodes`; (nan, nan) for no episodes."""
    if not 0 <= successes <= episodes:
        raise ValueError(f"need 0 <= successes <= episodes, got {successes} of {episodes}")
    if episodes == 0:
        return math.nan, math.nan
    n, p, z2 = episodes, successes / episodes, z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def paired_difference(a: Sequence[bool], b: Sequence[bool], z: float = Z95) -> tuple[float, float, float]:
    """(difference, low, high) of success rate A minus B as fractions in [-1, 1], from the outcomes of the same
    episodes (a[i], b[i] on one seed); (nan, nan, nan) for no pairs. The difference is the plain one,
    (A-only successes - B-only successes) / pairs; the interval is Agresti-Min's."""
    if len(a) != len(b):
        raise ValueError(f"paired outcomes need equal lengths, got {len(a)} and {len(b)}")
    n = len(a)
    if n == 0:
        return math.nan, math.nan, math.nan
    only_a = sum(1 for x, y in zip(a, b) if x and not y)
    only_b = sum(1 for x, y in zip(a, b) if y and not x)
    n_adj = n + 2.0
    p12, p21 = (only_a + 0.5) / n_adj, (only_b + 0.5) / n_adj
    centre = p12 - p21
    half = z * math.sqrt(max(0.0, p12 + p21 - centre * centre) / n_adj)
    return (only_a - only_b) / n, max(-1.0, centre - half), min(1.0, centre + half)


def _t95(dof: float) -> float:
    from scipy.stats import t  # loaded only when a table pools training seeds

    return float(t.ppf(0.975, dof))


def mean_interval(values: Sequence[float]) -> tuple[float, float, float]:
    """(mean, low, high) of `values` (one number per independent training run) with Student's t interval,
    mean +- t_{0.975, k-1} s / sqrt(k); (nan, nan, nan) for fewer than two values."""
    k = len(values)
    if k < 2:
        return math.nan, math.nan, math.nan
    mean = sum(values) / k
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (k - 1))
    half = _t95(k - 1) * sd / math.sqrt(k)
    return mean, mean - half, mean + half


def welch_difference(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    """(mean(a) - mean(b), low, high): Welch's t interval for two independent samples of runs (unequal variances,
    Welch-Satterthwaite degrees of freedom); (nan, nan, nan) unless both have two values or more."""
    if len(a) < 2 or len(b) < 2:
        return math.nan, math.nan, math.nan
    ma, mb = sum(a) / len(a), sum(b) / len(b)
    va = sum((v - ma) ** 2 for v in a) / (len(a) - 1) / len(a)
    vb = sum((v - mb) ** 2 for v in b) / (len(b) - 1) / len(b)
    if va + vb == 0:
        return ma - mb, ma - mb, ma - mb
    dof = (va + vb) ** 2 / (va ** 2 / (len(a) - 1) + vb ** 2 / (len(b) - 1))
    half = _t95(dof) * math.sqrt(va + vb)
    return ma - mb, ma - mb - half, ma - mb + half

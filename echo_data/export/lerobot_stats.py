"""Feature statistics of meta/stats.json and the stats/* columns of the episodes table, as LeRobot 0.4 writes them.

Each statistic holds min, max, mean, std, count (frames) and the quantiles q01, q10, q50, q90, q99. Vector features
get one value per float (shape (n,)); the wrist video one per RGB channel in [0, 1] (shape (3, 1, 1)); the event
volume one per time bin (shape (bins, 1, 1)). Per episode the quantiles are exact (inverse of the empirical CDF);
over the dataset they are the frame-weighted mean of the episodes' quantiles, and mean and std are pooled exactly,
as LeRobot's aggregate_stats does.
"""
from __future__ import annotations

import numpy as np

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{int(round(q * 100)):02d}" for q in QUANTILES)


def vector_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """(F, n) or (F,) values -> per-column statistics of shape (n,) (or (1,) for a scalar feature)."""
    v = np.asarray(values, np.float64)
    v = v.reshape(len(v), -1)
    stats = {"min": v.min(axis=0), "max": v.max(axis=0), "mean": v.mean(axis=0), "std": v.std(axis=0),
             "count": np.array([len(v)])}
    for key, q in zip(QUANTILE_KEYS, QUANTILES):
        stats[key] = np.quantile(v, q, axis=0, method="inverted_cdf")
    return stats


class HistogramStats:
    """Exact statistics of values that take a few known levels, accumulated frame batch by frame batch.

    levels: (L,) the possible values in increasing order; counts per channel and level are added with `add`.
    """

    def __init__(self, levels: np.ndarray, channels: int):
        self.levels = np.asarray(levels, np.float64)
        self.counts = np.zeros((channels, len(self.levels)), np.int64)
        self.frames = 0

    def add(self, level_index: np.ndarray, frames: int) -> None:
        """level_index: (C, ...) int level indices of `frames` frames, channel first."""
        channels = self.counts.shape[0]
        flat = level_index.reshape(channels, -1)
        for c in range(channels):
            self.counts[c] += np.bincount(flat[c], minlength=len(self.levels))
        self.frames += frames

    def stats(self) -> dict[str, np.ndarray]:
        """Per channel, shaped (C, 1, 1) like LeRobot's image statistics."""
        counts = self.counts.astype(np.float64)
        total = counts.sum(axis=1)
        present = counts > 0
        lo = np.array([self.levels[np.argmax(row)] for row in present])
        hi = np.array([self.levels[len(row) - 1 - np.argmax(row[::-1])] for row in present])
        mean = counts @ self.levels / total
        std = np.sqrt(np.maximum(counts @ self.levels ** 2 / total - mean ** 2, 0.0))
        cdf = np.cumsum(counts, axis=1) / total[:, None]
        out = {"min": lo, "max": hi, "mean": mean, "std": std}
        for key, q in zip(QUANTILE_KEYS, QUANTILES):
            out[key] = self.levels[np.argmax(cdf >= q - 1e-12, axis=1)]
        out = {k: v.reshape(-1, 1, 1) for k, v in out.items()}
        out["count"] = np.array([self.frames])
        return out


def rgb_histogram() -> HistogramStats:
    """Statistics of uint8 RGB frames in [0, 1]: add(frames.transpose(3, 0, 1, 2), F)."""
    return HistogramStats(np.arange(256) / 255.0, 3)


def volume_histogram(bins: int) -> HistogramStats:
    """Statistics of voxel volumes (values k / 2 in [-1, 1]): add(volume_levels(v), F)."""
    return HistogramStats(np.array([-1.0, -0.5, 0.0, 0.5, 1.0]), bins)


def volume_levels(volumes: np.ndarray) -> np.ndarray:
    """(F, bins, H, W) volumes -> (bins, F, H, W) level indices 0..4 of volume_histogram."""
    return (np.rint(volumes * 2).astype(np.int64) + 2).transpose(1, 0, 2, 3)


def aggregate(per_episode: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """One feature's statistics over episodes: min of mins, max of maxes, pooled mean and std, frame-weighted mean
    of the quantiles."""
    counts = np.array([s["count"][0] for s in per_episode], np.float64)
    shape = (-1,) + (1,) * (np.asarray(per_episode[0]["mean"]).ndim)
    w = counts.reshape(shape)
    means = np.stack([s["mean"] for s in per_episode])
    total = counts.sum()
    mean = (means * w).sum(axis=0) / total
    var = ((np.stack([s["std"] for s in per_episode]) ** 2 + (means - mean) ** 2) * w).sum(axis=0) / total
    out = {"min": np.min(np.stack([s["min"] for s in per_episode]), axis=0),
           "max": np.max(np.stack([s["max"] for s in per_episode]), axis=0),
           "mean": mean, "std": np.sqrt(var), "count": np.array([int(total)])}
    for key in QUANTILE_KEYS:
        out[key] = (np.stack([s[key] for s in per_episode]) * w).sum(axis=0) / total
    return out


def to_json(stats: dict[str, dict[str, np.ndarray]]) -> dict:
    """Nested lists, the way stats.json stores them."""
    return {feature: {k: np.asarray(v).tolist() for k, v in s.items()} for feature, s in stats.items()}

"""Event windows: the half-open time ranges [t0, t1) (integer us) that get voxelized.

`keysteps` arguments are the keysteps table of one episode (`EpisodeReader.keysteps`, a pyarrow Table) or any mapping
from its column names to arrays; `t_us` arguments are an episode's (F,) int64 frame times.
"""
from __future__ import annotations

import numpy as np

MAX_DURATION_JITTER = 0.2  # duration jitter of the positive view (paper Sec. V-A)
RECENT_INTERVALS = 16  # RGB intervals of the real-robot observation window (paper Sec. V-D)


def _column(keysteps, name: str) -> np.ndarray:
    try:
        column = keysteps[name]
    except KeyError:
        raise KeyError(f"keysteps need the '{name}' column of keysteps.parquet") from None
    return np.asarray(column, np.int64)


def keystep_window(keysteps, k: int) -> tuple[int, int]:
    """Keystep k's event segment [t_us of keystep k-1, t_us of keystep k); keystep 0's is empty (t0 == t1)."""
    return int(_column(keysteps, "segment_t0_us")[k]), int(_column(keysteps, "segment_t1_us")[k])


def keystep_windows(keysteps) -> np.ndarray:
    """(K, 2) int64: every keystep's segment window, row k = keystep_window(keysteps, k)."""
    return np.stack([_column(keysteps, "segment_t0_us"), _column(keysteps, "segment_t1_us")], axis=1)


def span_window(keysteps, k: int, delta: int) -> tuple[int, int]:
    """The window from keystep k to keystep k + delta: [t_us(k), t_us(k + delta)), i.e. delta keystep segments
    (pretraining pairs use delta in {1, 2, 3}, paper Sec. V-A).

    span_window(keysteps, k, 1) == keystep_window(keysteps, k + 1). Raises ValueError if k + delta is past the end.
    """
    t = _column(keysteps, "t_us")
    if delta < 1:
        raise ValueError(f"a span covers at least one keystep segment, got delta={delta}")
    if not 0 <= k < k + delta < len(t):
        raise ValueError(f"keystep {k} + {delta} is outside the episode's {len(t)} keysteps")
    return int(t[k]), int(t[k + delta])


def jittered_window(t0: int, t1: int, rng: np.random.Generator, max_jitter: float = MAX_DURATION_JITTER,
                    t_min: int | None = None) -> tuple[int, int]:
    """The window [t0, t1) with its duration scaled by a factor drawn uniformly from [1 - max_jitter, 1 + max_jitter].

    The end t1 (the decision time) stays fixed and the start moves, so the view shows the same moment with a
    shorter or longer history. The start is clipped at t_min (e.g. the episode start) when given; the duration
    stays >= 1 us. Raises ValueError for an empty or reversed window, max_jitter outside [0, 1) or t_min >= t1.
    """
    t0, t1 = int(t0), int(t1)
    if t1 <= t0:
        raise ValueError(f"cannot jitter the empty or reversed window [{t0}, {t1}) us")
    if not 0.0 <= max_jitter < 1.0:
        raise ValueError(f"max_jitter must be in [0, 1), got {max_jitter}")
    if t_min is not None and t_min >= t1:
        raise ValueError(f"t_min={t_min} us leaves no room before the window end {t1} us")
    scale = rng.uniform(1.0 - max_jitter, 1.0 + max_jitter)
    start = t1 - max(1, int(round((t1 - t0) * scale)))
    if t_min is not None:
        start = max(start, int(t_min))
    return start, t1


def recent_intervals_window(t_us: np.ndarray, f: int, n: int = RECENT_INTERVALS) -> tuple[int, int]:
    """The last n RGB intervals before frame f: [t_us[f - n], t_us[f]), clipped at the episode's first frame.

    Frame 0 gets the empty window (t_us[0], t_us[0]).
    """
    if n < 1:
        raise ValueError(f"the window covers at least one RGB interval, got n={n}")
    if not 0 <= f < len(t_us):
        raise ValueError(f"frame {f} is outside the episode's {len(t_us)} frames")
    return int(t_us[max(f - n, 0)]), int(t_us[f])


def interval_windows(t_us: np.ndarray, interval_us: int | None = None) -> np.ndarray:
    """(F, 2) int64: one window per RGB frame, ending at the frame's time.

    interval_us=None: frame f's window is the RGB interval before it, [t_us[f-1], t_us[f]) (the frame interval, exact
    also for irregular frame times). interval_us=N: [max(t_us[f] - N, t_us[0]), t_us[f]). Frame 0's window is empty.
    """
    t = np.asarray(t_us, np.int64)
    if t.ndim != 1 or len(t) == 0:
        raise ValueError(f"frame times must be a non-empty (F,) array, got shape {t.shape}")
    if interval_us is None:
        starts = np.concatenate([t[:1], t[:-1]])
    else:
        if interval_us < 1:
            raise ValueError(f"interval_us must be >= 1, got {interval_us}")
        starts = np.maximum(t - int(interval_us), t[0])
    return np.stack([starts, t], axis=1)

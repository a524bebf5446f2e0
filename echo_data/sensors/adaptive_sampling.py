"""ESIM's adaptive sampling rule: render the next sub-frame sooner when brightness changes fast.

ESIM (data_provider_online_simple.cpp, method 0) schedules the next render at dt = lambda / max|dL/dt|, with a
minimum frame rate. The renderer here gives no optic flow, so max|dL/dt| is estimated from the last two samples.
`SAMPLINGS` names the settings `generate --sampling` offers; docs/sensors.md measures what each costs and loses.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AdaptiveSampler:
    """min_rate_hz: never sample less often than this (ESIM's simulation_minimum_framerate, 30 Hz).
    max_log_step: the predicted log-intensity change of the fastest pixel between samples (ESIM's lambda, 0.5).
    floor_substeps: never sample more often than every this many physics substeps (ESIM: 1, every substep).
    adaptive: False ignores the rule and samples every floor_substeps substeps (with 1: every substep, dense)."""

    min_rate_hz: float = 30.0
    max_log_step: float = 0.5
    floor_substeps: int = 1
    adaptive: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_rate_hz) and self.min_rate_hz > 0):
            raise ValueError(f"AdaptiveSampler.min_rate_hz must be positive, got {self.min_rate_hz!r}")
        if not (math.isfinite(self.max_log_step) and self.max_log_step > 0):
            raise ValueError(f"AdaptiveSampler.max_log_step must be positive, got {self.max_log_step!r}")
        if int(self.floor_substeps) != self.floor_substeps or self.floor_substeps < 1:
            raise ValueError(f"AdaptiveSampler.floor_substeps must be a positive integer, got {self.floor_substeps!r}")

    @property
    def max_interval_us(self) -> int:
        """Longest interval between samples, 1e6 / min_rate_hz, in microseconds."""
        return int(1e6 / self.min_rate_hz)

    def next_interval_us(self, prev_log: np.ndarray, cur_log: np.ndarray, dt_us: int, min_interval_us: int) -> int:
        """Microseconds until the next sample.

        prev_log, cur_log: (H, W) log intensity of the last two samples, dt_us apart. The fastest pixel's rate
        max|cur - prev| / dt predicts when it will have moved by max_log_step; the result is clamped to
        [min_interval_us (the floor: floor_substeps physics substeps), max_interval_us] (min_interval_us wins if
        they conflict). Not adaptive: always min_interval_us.
        """
        if int(dt_us) <= 0:
            raise ValueError(f"AdaptiveSampler.next_interval_us: dt_us must be positive, got {dt_us}")
        if int(min_interval_us) <= 0:
            raise ValueError(f"AdaptiveSampler.next_interval_us: min_interval_us must be positive, got {min_interval_us}")
        prev_log, cur_log = np.asarray(prev_log), np.asarray(cur_log)
        if prev_log.shape != cur_log.shape:
            raise ValueError(f"AdaptiveSampler.next_interval_us: shapes differ, {prev_log.shape} vs {cur_log.shape}")
        if not self.adaptive:
            return int(min_interval_us)
        max_change = float(np.max(np.abs(cur_log - prev_log))) if cur_log.size else 0.0
        interval = self.max_interval_us
        if max_change > 0:
            interval = min(interval, math.floor(self.max_log_step * int(dt_us) / max_change))
        return int(max(interval, int(min_interval_us)))


SAMPLINGS: dict[str, AdaptiveSampler] = {
    "dense": AdaptiveSampler(adaptive=False),  # every physics substep: the reference the others are measured against
    "esim": AdaptiveSampler(),  # ESIM's rule down to one substep
    "floor2": AdaptiveSampler(floor_substeps=2),
    "floor5": AdaptiveSampler(floor_substeps=5),
    "floor10": AdaptiveSampler(floor_substeps=10),
    "floor13": AdaptiveSampler(floor_substeps=13),  # one sub-frame render per 20 Hz frame (26 ms of a 50 ms frame)
    "floor25": AdaptiveSampler(floor_substeps=25),  # the 20 Hz frames only
}

"""A plain per-pixel Python transcription of ESIM's EventSimulator::imageCallback loop.

It is the cross-check of the compiled kernel (tests) and the baseline it is timed against (bench/events.py). It models
what ESIM models: log(eps + I) reference levels, per-pixel thresholds, interpolated crossing times, refractory
period. No photoreceptor filter, leak or shot noise: those are v2e's additions and run only in the compiled kernel.
"""
from __future__ import annotations

import math

import numpy as np


class ReferenceEsim:
    """ESIM on an (H, W) array; c_on, c_off: (H, W) thresholds (fixed, i.e. mismatch drawn once), refractory in us."""

    def __init__(self, c_on: np.ndarray, c_off: np.ndarray, refractory_us: int, log_eps: float):
        self.c_on, self.c_off = np.asarray(c_on, np.float64), np.asarray(c_off, np.float64)
        self.refractory_us, self.log_eps = int(refractory_us), float(log_eps)

    def reset(self, frame: np.ndarray, t_us: int) -> None:
        self.last_img = np.log(self.log_eps + np.asarray(frame, np.float32).astype(np.float64))
        self.ref_values = self.last_img.copy()
        self.last_event = {}
        self.current_time = int(t_us)

    def step(self, frame: np.ndarray, t_us: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t int64, x uint16, y uint16, p int8) sorted by time, ties in row-major pixel order."""
        img = np.log(self.log_eps + np.asarray(frame, np.float32).astype(np.float64))
        dt = int(t_us) - self.current_time
        events = []
        height, width = img.shape
        for y in range(height):
            for x in range(width):
                itdt, it = float(img[y, x]), float(self.last_img[y, x])
                if itdt == it:
                    continue
                pol = 1 if itdt >= it else -1
                c = float(self.c_on[y, x] if pol > 0 else self.c_off[y, x])
                ref = float(self.ref_values[y, x])
                k = 0
                while True:
                    level = (k + 1) * c  # crossing k+1, measured from the reference level
                    if not (level <= pol * (itdt - ref)):
                        break
                    k += 1
                    frac = (level - pol * (it - ref)) / (pol * (itdt - it))
                    t = self.current_time + math.floor(frac * dt + 0.5)
                    last = self.last_event.get((y, x))
                    if last is None or t - last >= self.refractory_us:
                        events.append((t, y * width + x, x, y, pol))
                        self.last_event[(y, x)] = t
                self.ref_values[y, x] = ref + pol * k * c
        self.current_time = int(t_us)
        self.last_img = img
        events.sort(key=lambda e: (e[0], e[1]))
        return (np.array([e[0] for e in events], np.int64), np.array([e[2] for e in events], np.uint16),
                np.array([e[3] for e in events], np.uint16), np.array([e[4] for e in events], np.int8))

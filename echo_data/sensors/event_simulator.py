"""The wrist event camera: an ESIM-style simulator with v2e's non-idealities, fed linear luminance samples."""
from __future__ import annotations

import numpy as np

from echo_data.sensors.counter_rng import derive_key
from echo_data.sensors.esim_kernel import NEVER_US, advance_pixels, input_image
from echo_data.sensors.event_config import EventConfig

MIN_THRESHOLD = 0.01  # v2e clamps mismatched thresholds here so no pixel fires on rounding noise
LEAK_RATE_SPREAD_DECADES = 0.1  # v2e's noise_rate_cov_decades: per-pixel leak rate is log-normal, this many decades
_UINT16_SPAN = 1 << 16


class EventSimulator:
    """Events of an (height, width) pixel array watching a sequence of linear-intensity samples.

    Usage: `reset(frame, t0)` once per episode, then `step(frame, t)` for every later sample, t strictly increasing.
    Samples may come at any spacing (adaptive sub-frame rendering); events are timestamped at their interpolated
    crossing times, not at sample times.

    The per-pixel threshold mismatch and leak rates are drawn once, at construction, from config.seed. Noise draws are
    a function of (config.seed, number of resets so far, number of steps since the reset), so a simulator built with
    the same config and fed the same calls returns the same events, byte for byte.
    """

    def __init__(self, height: int, width: int, config: EventConfig = EventConfig()):
        if not (0 < int(height) <= _UINT16_SPAN and 0 < int(width) <= _UINT16_SPAN):
            raise ValueError(f"EventSimulator size must be 1..{_UINT16_SPAN} pixels per side, got {height}x{width}")
        self.height, self.width, self.config = int(height), int(width), config
        shape = (self.height, self.width)
        rng = np.random.default_rng(config.seed)
        self._c_on = self._mismatched(rng, config.c_pos, shape)
        self._c_off = self._mismatched(rng, config.c_neg, shape)
        self._shot_on_weight = config.c_pos / self._c_on  # v2e: lower-threshold pixels make more noise
        self._shot_off_weight = config.c_neg / self._c_off
        if config.leak_hz > 0:
            self._leak_rate = config.leak_hz * 10.0 ** (LEAK_RATE_SPREAD_DECADES * rng.standard_normal(shape))
        else:
            self._leak_rate = np.zeros(shape)
        self._resets = 0
        self._steps = 0
        self._t_us: int | None = None
        self._state: tuple[np.ndarray, ...] | None = None
        self._buffers = self._allocate(self.height * self.width)

    def _mismatched(self, rng: np.random.Generator, nominal: float, shape: tuple[int, int]) -> np.ndarray:
        if self.config.sigma_mismatch == 0:
            return np.full(shape, nominal)
        return np.maximum(rng.normal(nominal, self.config.sigma_mismatch, shape), MIN_THRESHOLD)

    @staticmethod
    def _allocate(capacity: int) -> tuple[np.ndarray, ...]:
        return (np.empty(capacity, np.int64), np.empty(capacity, np.uint16), np.empty(capacity, np.uint16),
                np.empty(capacity, np.int8))

    @property
    def c_on(self) -> np.ndarray:
        """(H, W) float64 per-pixel ON thresholds in log units (after mismatch)."""
        return self._c_on

    @property
    def c_off(self) -> np.ndarray:
        """(H, W) float64 per-pixel OFF thresholds in log units (after mismatch)."""
        return self._c_off

    @property
    def leak_rate_hz(self) -> np.ndarray:
        """(H, W) float64 per-pixel leak event rates."""
        return self._leak_rate

    @property
    def t_us(self) -> int | None:
        """Time of the last sample, None before reset."""
        return self._t_us

    @property
    def log_frame(self) -> np.ndarray:
        """(H, W) float64 pixel input (log(log_eps + I), or lin-log) of the last sample, what AdaptiveSampler
        compares. The array is never modified later, so holding on to it across steps is safe."""
        if self._state is None:
            raise RuntimeError("EventSimulator.log_frame: call reset(frame, t_us) first")
        return self._state[0]

    def _check_frame(self, frame: np.ndarray, where: str) -> np.ndarray:
        frame = np.ascontiguousarray(frame, dtype=np.float32)
        if frame.shape != (self.height, self.width):
            raise ValueError(f"EventSimulator.{where}: frame must be ({self.height}, {self.width}) linear intensity, "
                             f"got shape {frame.shape}")
        return frame

    def reset(self, frame: np.ndarray, t_us: int) -> None:
        """Start a new stream: every pixel's reference level and photoreceptor take this (H, W) float32 linear frame."""
        frame = self._check_frame(frame, "reset")
        if not (np.isfinite(frame).all() and (frame >= 0).all()):
            raise ValueError("EventSimulator.reset: frame has negative or non-finite intensities; pass linear light >= 0")
        log_in = input_image(frame, self.config.log_eps, self.config.lin_log_dn)
        self._state = (log_in, log_in.copy(), log_in.copy(), np.full(frame.shape, NEVER_US, np.int64))
        self._t_us = int(t_us)
        self._resets += 1
        self._steps = 0

    def step(self, frame: np.ndarray, t_us: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Events between the previous sample and this (H, W) float32 linear frame at t_us.

        Returns (t int64 us, x uint16, y uint16, p int8 +-1), sorted by t (ties in row-major pixel order); every t
        lies in [previous t_us, t_us].
        """
        if self._state is None:
            raise RuntimeError("EventSimulator.step: call reset(frame, t_us) first")
        frame = self._check_frame(frame, "step")
        t_us = int(t_us)
        if t_us <= self._t_us:
            raise ValueError(f"EventSimulator.step: t_us={t_us} must be after the previous sample at {self._t_us}")
        cfg = self.config
        key = derive_key(cfg.seed, self._resets, self._steps)
        new_state = (np.empty_like(self._state[0]), np.empty_like(self._state[1]), np.empty_like(self._state[2]),
                     np.empty_like(self._state[3]))
        while True:
            n, invalid = advance_pixels(frame, self._t_us, t_us, cfg.log_eps, cfg.lin_log_dn, cfg.cutoff_hz,
                                        cfg.shot_noise_hz, cfg.refractory_us, bool(cfg.refractory_holds), self._c_on,
                                        self._c_off, self._leak_rate, self._shot_on_weight, self._shot_off_weight, key,
                                        *self._state, *new_state, *self._buffers)
            if invalid:
                raise ValueError(f"EventSimulator.step: {invalid} pixels have negative or non-finite intensity; "
                                 f"pass linear light >= 0")
            if n <= self._buffers[0].shape[0]:
                break
            self._buffers = self._allocate(n + n // 2)  # the kernel left the state untouched: rerun, same result
        t0_us = self._t_us
        self._state, self._t_us = new_state, t_us
        self._steps += 1
        t, x, y, p = (b[:n] for b in self._buffers)
        if t_us - t0_us < _UINT16_SPAN:  # offsets fit 16 bits: numpy's stable sort is then a radix sort
            order = np.argsort((t - t0_us).astype(np.uint16), kind="stable")
        else:
            order = np.argsort(t, kind="stable")
        return t[order], x[order], y[order], p[order]

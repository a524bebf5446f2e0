"""Event camera parameters and the four presets (ESIM's ideal pixel, our default, v2e's default and noisy DVS).

Every contrast value is in natural-log units of intensity, every rate is per pixel. The values and where they come
from are tabulated in docs/sensors.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar


@dataclass(frozen=True)
class EventConfig:
    """Parameters of the simulated event pixel; the defaults are the `default` preset.

    c_pos, c_neg: nominal ON / OFF contrast thresholds in log intensity (v2e's 0.2).
    sigma_mismatch: std of the per-pixel threshold mismatch, drawn once per pixel (v2e's `sigma_thres`).
    refractory_us: after an emitted event the pixel stays silent this long.
    refractory_holds: False (ESIM): the reference level still advances over the crossings the refractory period drops,
        so they are lost. True (v2e): the reference stays, and the pixel fires when the period ends if it is still a
        threshold away.
    log_eps: the pixel sees log(log_eps + I) for linear intensity I in [0, 1] (ESIM's `log_eps`).
    lin_log_dn: > 0 replaces log(log_eps + I) by v2e's lin_log of 255 I: linear below this many DN, log above (v2e's
        20); 0 = log everywhere.
    cutoff_hz: photoreceptor low-pass cutoff at full intensity, scaled down in the dark like v2e; 0 = unlimited.
    shot_noise_hz: shot-noise event rate (ON + OFF) at zero intensity; 0.25x of it at full intensity (v2e).
    leak_hz: leak (ON) event rate of a static pixel; 0 = none.
    seed: seeds the per-pixel mismatch and every noise draw, so the same seed gives the same events.
    """

    PRESETS: ClassVar[tuple[str, ...]] = ("ideal", "default", "v2e", "noisy")

    c_pos: float = 0.2
    c_neg: float = 0.2
    sigma_mismatch: float = 0.03
    refractory_us: int = 500
    refractory_holds: bool = False
    log_eps: float = 1e-3
    lin_log_dn: float = 0.0
    cutoff_hz: float = 300.0
    shot_noise_hz: float = 0.001
    leak_hz: float = 0.01
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("c_pos", "c_neg", "log_eps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"EventConfig.{name} must be a positive number, got {value!r}")
        for name in ("sigma_mismatch", "cutoff_hz", "shot_noise_hz", "leak_hz", "lin_log_dn"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"EventConfig.{name} must be >= 0, got {value!r}")
        if int(self.refractory_us) != self.refractory_us or self.refractory_us < 0:
            raise ValueError(f"EventConfig.refractory_us must be a non-negative integer (microseconds), "
                             f"got {self.refractory_us!r}")
        if int(self.seed) != self.seed:
            raise ValueError(f"EventConfig.seed must be an integer, got {self.seed!r}")

    @classmethod
    def preset(cls, name: str) -> "EventConfig":
        """The named preset: `ideal` (ESIM's noise-free pixel), `default` (v2e's default non-idealities on ESIM's log
        pixel and refractory rule), `v2e` (v2e's default sensor) or `noisy` (v2e's `--dvs_params noisy`)."""
        if name not in _PRESET_VALUES:
            raise ValueError(f"unknown event preset {name!r}; choose one of {', '.join(cls.PRESETS)}")
        return cls(**_PRESET_VALUES[name])


_PRESET_VALUES: dict[str, dict] = {
    # ESIM: per-pixel log reference, interpolated crossings, nothing else.
    "ideal": dict(sigma_mismatch=0.0, refractory_us=0, cutoff_hz=0.0, shot_noise_hz=0.0, leak_hz=0.0),
    # v2e's command-line noise and bandwidth (v2e_args.py) on ESIM's pixel: log everywhere, refractory drops.
    "default": {},
    # v2e's command-line defaults as its EventEmulator runs them: lin-log input, refractory holds.
    "v2e": dict(refractory_holds=True, lin_log_dn=20.0),
    # v2e's EventEmulator.set_dvs_params('noisy').
    "noisy": dict(sigma_mismatch=0.05, refractory_us=0, cutoff_hz=30.0, shot_noise_hz=5.0, leak_hz=0.1),
}
assert set(_PRESET_VALUES) == set(EventConfig.PRESETS)

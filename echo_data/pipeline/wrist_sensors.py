"""The wrist sensors riding along a simulated demonstration: events from adaptive sub-frame samples, 20 Hz RGB.

Each render (sRGB at nominal light) is decoded to linear light and shifted by 2**ev in float; its luminance drives the
event simulator, and at the 20 Hz frame boundaries the RGB camera model captures the same exposed image. The next
sub-frame sample is scheduled by ESIM's adaptive rule, between the sampler's minimum rate and its floor of physics
substeps (`--sampling`).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from echo_data.sensors import (SAMPLINGS, AdaptiveSampler, CameraConfig, EventConfig, EventSimulator, RgbCamera,
                               apply_exposure, luminance, srgb_to_linear)
from echo_data.store.episode import EventArrays

DEFAULT_SAMPLING = "floor13"  # the densest setting within 2x of physics + one render per frame (docs/sensors.md)


@dataclass(frozen=True)
class SensorSetup:
    """Everything that decides what the wrist sensors record (all of it goes into dataset.json).

    ev: exposure shift in stops applied in linear light (paper: 0 and -4). event_preset names `event` (build both
    with `from_preset`). event, camera: sensor models; `WristSensors` combines their seeds with each episode's seed,
    so an episode's noise does not depend on which worker recorded it. sampling names `sampler`, the sub-frame rule.
    """

    ev: float = 0.0
    event_preset: str = "default"
    event: EventConfig = EventConfig()
    camera: CameraConfig = CameraConfig()
    sampling: str = DEFAULT_SAMPLING
    sampler: AdaptiveSampler = SAMPLINGS[DEFAULT_SAMPLING]

    @classmethod
    def from_preset(cls, ev: float, event_preset: str, sampling: str = DEFAULT_SAMPLING) -> "SensorSetup":
        """The paper's sensors at exposure `ev` with the named event camera preset and sub-frame sampling."""
        if event_preset not in EventConfig.PRESETS:
            raise ValueError(f"--event-preset must be one of {', '.join(EventConfig.PRESETS)}, got {event_preset!r}")
        if sampling not in SAMPLINGS:
            raise ValueError(f"--sampling must be one of {', '.join(SAMPLINGS)}, got {sampling!r}")
        if not np.isfinite(ev):
            raise ValueError(f"--ev must be a finite number of stops, got {ev}")
        return cls(ev=float(ev), event_preset=event_preset, event=EventConfig.preset(event_preset), sampling=sampling,
                   sampler=SAMPLINGS[sampling])


class WristSensors:
    """A `SubframeSink` for `echo_data.sim.demo.run_demo`: collects RGB frames (F, R, R, 3) uint8 and events.

    One instance per episode: `episode_seed` seeds this episode's event pixel mismatch and noise and its camera noise.
    """

    def __init__(self, setup: SensorSetup, resolution: int, substep_us: int, episode_seed: int):
        mixed = int(np.random.SeedSequence([setup.event.seed, setup.camera.seed, int(episode_seed)]).generate_state(1)[0])
        self.setup = setup
        self.substep_us = int(substep_us)
        self.events_sim = EventSimulator(resolution, resolution, replace(setup.event, seed=mixed))
        self.camera = RgbCamera(replace(setup.camera, seed=mixed))
        self.frames: list[np.ndarray] = []
        self.sample_times_us: list[int] = []
        self._parts: list[tuple[np.ndarray, ...]] = []
        self._prev: tuple[np.ndarray, int] | None = None
        self._next_us = 0
        self.num_events = 0

    def wants(self, t_us: int) -> bool:
        return t_us >= self._next_us

    def sample(self, image: np.ndarray, t_us: int, is_frame: bool) -> None:
        exposed = apply_exposure(srgb_to_linear(image), self.setup.ev)
        intensity = luminance(exposed)
        if self._prev is None:
            self.events_sim.reset(intensity, t_us)
        else:
            self._parts.append(self.events_sim.step(intensity, t_us))
            self.num_events += len(self._parts[-1][0])
        self.sample_times_us.append(int(t_us))
        log_now = self.events_sim.log_frame
        floor = self.setup.sampler.floor_substeps * self.substep_us
        if self._prev is None:
            interval = floor  # no rate estimate yet: look again at the floor
        else:
            log_before, t_before = self._prev
            interval = self.setup.sampler.next_interval_us(log_before, log_now, t_us - t_before, floor)
        self._prev = (log_now, t_us)
        self._next_us = t_us + interval
        if is_frame:
            self.frames.append(self.camera.capture(exposed))

    @property
    def num_samples(self) -> int:
        """Renders seen so far (frames and sub-frame samples)."""
        return len(self.sample_times_us)

    @property
    def rgb(self) -> np.ndarray:
        """(F, R, R, 3) uint8 frames as the camera recorded them."""
        return np.stack(self.frames)

    @property
    def events(self) -> EventArrays:
        """All events so far, sorted by time (each step's events lie after the previous step's)."""
        if not self._parts:
            return EventArrays.empty()
        return EventArrays(*(np.concatenate([p[i] for p in self._parts]) for i in range(4)))

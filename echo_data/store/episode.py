"""The in-memory episode a producer (simulator, MCAP importer, synthetic generator) hands the writer."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class EventArrays:
    """An event stream sorted by time. t: (N,) int64 us; x, y: (N,) uint16 pixels; p: (N,) int8 +-1."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    p: np.ndarray

    @classmethod
    def empty(cls) -> "EventArrays":
        return cls(np.zeros(0, np.int64), np.zeros(0, np.uint16), np.zeros(0, np.uint16), np.zeros(0, np.int8))

    @classmethod
    def concatenate(cls, parts: list["EventArrays"]) -> "EventArrays":
        if not parts:
            return cls.empty()
        if len(parts) == 1:
            return parts[0]
        return cls(*(np.concatenate([getattr(e, k) for e in parts]) for k in "txyp"))

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def typed(self) -> "EventArrays":
        """The same events in the format's dtypes."""
        return EventArrays(
            np.ascontiguousarray(self.t, np.int64),
            np.ascontiguousarray(self.x, np.uint16),
            np.ascontiguousarray(self.y, np.uint16),
            np.ascontiguousarray(self.p, np.int8),
        )


@dataclass
class TriggerArrays:
    """External trigger edges on the event camera's clock. t: (N,) int64 us; channel: (N,) int16 trigger input id;
    polarity: (N,) int8, +1 rising / -1 falling edge."""

    t: np.ndarray
    channel: np.ndarray
    polarity: np.ndarray

    @classmethod
    def empty(cls) -> "TriggerArrays":
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int16), np.zeros(0, np.int8))

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def select(self, rows) -> "TriggerArrays":
        return TriggerArrays(self.t[rows], self.channel[rows], self.polarity[rows])


@dataclass
class ImuSamples:
    """Inertial samples of the camera. t: (N,) int64 us; accel: (N, 3) float32 m/s^2; gyro: (N, 3) float32 rad/s;
    temperature: (N,) float32 degrees C (NaN where the sensor gives none)."""

    t: np.ndarray
    accel: np.ndarray
    gyro: np.ndarray
    temperature: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def select(self, rows) -> "ImuSamples":
        return ImuSamples(self.t[rows], self.accel[rows], self.gyro[rows], self.temperature[rows])


@dataclass
class Episode:
    """One demonstration. F frames, K keysteps, N events; times are integer microseconds from the episode start.

    rgb: (F, H, W, 3) uint8 wrist images; t_us: (F,) int64, strictly increasing.
    eef_pos (F, 3) m and eef_quat (F, 4) xyzw in the robot base frame; gripper (F,) opening in [0, 1];
    joints (F, J) rad; action (F, A) the command sent after frame f.
    keystep_frame (K,) frame index of each keystep, starting with 0 and strictly increasing;
    keystep_target_pos (K, 3), keystep_target_quat (K, 4) xyzw, keystep_gripper (K,) command (-1 open, +1 closed).
    events: the wrist event stream, every t in [t_us[0], t_us[-1] + frame interval).
    rgb is (F, 0, 0, 3) in a dataset without RGB, whose frames are ticks of a frame clock (schemas/README.md).
    triggers, imu: the camera's external triggers and inertial samples on the same timeline (None: not recorded,
    no table is written).
    """

    episode: int
    task: str
    instruction: str
    ev: float
    seed: int
    success: bool
    t_us: np.ndarray
    rgb: np.ndarray
    eef_pos: np.ndarray
    eef_quat: np.ndarray
    gripper: np.ndarray
    joints: np.ndarray
    action: np.ndarray
    keystep_frame: np.ndarray
    keystep_target_pos: np.ndarray
    keystep_target_quat: np.ndarray
    keystep_gripper: np.ndarray
    events: EventArrays = field(default_factory=EventArrays.empty)
    attempts: int = 1
    source: str = "sim"
    triggers: TriggerArrays | None = None
    imu: ImuSamples | None = None

    @property
    def num_frames(self) -> int:
        return int(self.t_us.shape[0])

    @property
    def num_keysteps(self) -> int:
        return int(self.keystep_frame.shape[0])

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

    def __iter__(self):
        """`t, x, y, p = events` unpacks the four arrays."""
        return iter((self.t, self.x, self.y, self.p))

    def typed(self) -> "EventArrays":
        """The same events in the format's dtypes."""
        return EventArrays(
            np.ascontiguousarray(self.t, np.int64),
            np.ascontiguousarray(self.x, np.uint16),
            np.ascontiguousarray(self.y, np.uint16),
            np.ascontiguousarray(self.p, np.int8),
        )


@dataclass
class Episode:
    """One demonstration. F frames, K keysteps, N events; times are integer microseconds from the episode start.

    rgb: (F, H, W, 3) uint8 wrist images; t_us: (F,) int64, strictly increasing.
    eef_pos (F, 3) m and eef_quat (F, 4) xyzw in the robot base frame; gripper (F,) opening in [0, 1];
    joints (F, J) rad; action (F, A) the command sent after frame f.
    keystep_frame (K,) frame index of each keystep, starting with 0 and strictly increasing;
    keystep_target_pos (K, 3), keystep_target_quat (K, 4) xyzw, keystep_gripper (K,) command (-1 open, +1 closed).
    events: the wrist event stream, every t in [t_us[0], t_us[-1] + frame interval).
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

    @property
    def num_frames(self) -> int:
        return int(self.t_us.shape[0])

    @property
    def num_keysteps(self) -> int:
        return int(self.keystep_frame.shape[0])

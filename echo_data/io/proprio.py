"""Proprioception messages (`sensor_msgs/msg/JointState`, `geometry_msgs/msg/PoseStamped`) as time series, and their
resampling onto frame times (each frame takes the nearest sample at or before it)."""
from __future__ import annotations

import numpy as np

from echo_data.io.cdr import CdrCursor


def previous_sample(sample_ns: np.ndarray, frame_ns: np.ndarray) -> np.ndarray:
    """(F,) index of the last sample at or before each frame time; frames before the first sample take sample 0.

    sample_ns: (S,) sorted int64, S >= 1; frame_ns: (F,) int64.
    """
    return np.maximum(np.searchsorted(sample_ns, frame_ns, side="right") - 1, 0)


class JointSeries:
    """Joint positions and velocities per joint name, from JointState messages that may each name a subset of the
    joints (an arm and a gripper publishing on one topic). Velocity is NaN where a message leaves it empty."""

    def __init__(self):
        self._samples: dict[str, list[tuple[int, float, float]]] = {}

    def add(self, data: bytes | memoryview, log_time_ns: int) -> None:
        cur = CdrCursor(data)
        stamp = cur.header_ns() or int(log_time_ns)
        names = cur.string_array()
        position, velocity = cur.f64_array(), cur.f64_array()
        if len(position) != len(names):
            return  # a message with names but no positions (effort-only publishers) says nothing about the pose
        has_velocity = len(velocity) == len(names)
        for i, name in enumerate(names):
            self._samples.setdefault(name, []).append((stamp, position[i], velocity[i] if has_velocity else np.nan))

    @property
    def names(self) -> list[str]:
        """Joint names in the order they were first seen."""
        return list(self._samples)

    def series(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t_ns (S,) int64 sorted, position (S,) float64 rad or m, velocity (S,) float64, NaN if not recorded)."""
        rows = sorted(self._samples[name], key=lambda r: r[0])
        t = np.array([r[0] for r in rows], np.int64)
        return t, np.array([r[1] for r in rows], np.float64), np.array([r[2] for r in rows], np.float64)

    def at_frames(self, name: str, frame_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(F,) position and (F,) velocity of joint `name` at each frame (nearest previous sample).

        Velocity is the recorded one where every sample has it, else the time derivative of the positions
        (central differences over the samples, rad/s).
        """
        t, q, v = self.series(name)
        if np.isnan(v).any():
            v = np.gradient(q, t * 1e-9) if len(t) > 1 else np.zeros_like(q)
        idx = previous_sample(t, frame_ns)
        return q[idx], v[idx]


class PoseSeries:
    """End-effector poses from PoseStamped messages: position (m) and orientation quaternion xyzw."""

    def __init__(self):
        self._rows: list[tuple[int, tuple[float, ...]]] = []

    def add(self, data: bytes | memoryview, log_time_ns: int) -> None:
        cur = CdrCursor(data)
        stamp = cur.header_ns() or int(log_time_ns)
        self._rows.append((stamp, tuple(cur.f64() for _ in range(7))))

    def __len__(self) -> int:
        return len(self._rows)

    def at_frames(self, frame_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(F, 3) float32 position and (F, 4) float32 quaternion xyzw at each frame (nearest previous sample)."""
        rows = sorted(self._rows, key=lambda r: r[0])
        t = np.array([r[0] for r in rows], np.int64)
        pose = np.array([r[1] for r in rows], np.float64)[previous_sample(t, frame_ns)]
        return pose[:, :3].astype(np.float32), pose[:, 3:].astype(np.float32)

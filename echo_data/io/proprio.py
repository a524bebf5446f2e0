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
    joints (an arm and a gripper publishing on one topic). Velocity is NaN where a message leaves it empty.

    Messages are kept per list of names (a publisher sends the same names every time, so their strings are parsed
    once: they were most of the cost of a message)."""

    def __init__(self):
        self._groups: dict[tuple[str, ...], list[tuple[int, int, np.ndarray, np.ndarray | None]]] = {}
        self._count = 0
        self._last_names: tuple[int, bytes, tuple[str, ...]] | None = None  # (offset, raw bytes, names)

    def _names(self, cur: CdrCursor) -> tuple[str, ...]:
        """The string[] at the cursor, from the last message's parse when its bytes (at the same offset) match."""
        last = self._last_names
        if last is not None and last[0] == cur.pos and cur.data[cur.pos: cur.pos + len(last[1])] == last[1]:
            cur.pos += len(last[1])
            return last[2]
        start = cur.pos
        names = tuple(cur.string_array())
        self._last_names = (start, bytes(cur.data[start: cur.pos]), names)
        return names

    def add(self, data: bytes | memoryview, log_time_ns: int) -> None:
        cur = CdrCursor(data)
        stamp = cur.header_ns() or int(log_time_ns)
        names = self._names(cur)
        position, velocity = cur.f64_array(), cur.f64_array()
        if len(position) != len(names):
            return  # a message with names but no positions (effort-only publishers) says nothing about the pose
        self._groups.setdefault(names, []).append(
            (stamp, self._count, position, velocity if len(velocity) == len(names) else None))
        self._count += 1

    @property
    def names(self) -> list[str]:
        """Joint names in the order they were first seen."""
        return list(dict.fromkeys(n for names in self._groups for n in names))

    def series(self, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t_ns (S,) int64 sorted, position (S,) float64 rad or m, velocity (S,) float64, NaN if not recorded)."""
        rows = []
        for names, messages in self._groups.items():
            if name in names:
                i = names.index(name)
                rows += [(stamp, seq, q[i], np.nan if v is None else v[i]) for stamp, seq, q, v in messages]
        rows.sort(key=lambda r: (r[0], r[1]))  # by time; ties in arrival order
        t = np.array([r[0] for r in rows], np.int64)
        return t, np.array([r[2] for r in rows], np.float64), np.array([r[3] for r in rows], np.float64)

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

"""Rigid-body pose math for the planners: rotation matrices, quaternions (xyzw unless named wxyz), yaw frames."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def rot_z(yaw: float) -> np.ndarray:
    """(3, 3) rotation about +z by `yaw` rad."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_axis(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) rotation about a unit `axis` by `angle` rad (Rodrigues)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * kx + (1.0 - np.cos(angle)) * kx @ kx


def mat_to_quat(m: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> (4,) unit quaternion xyzw with w >= 0."""
    m = np.asarray(m, float)
    t = np.trace(m)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    q = np.asarray(q) / np.linalg.norm(q)
    return -q if q[3] < 0 else q


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    """(4,) quaternion xyzw -> (3, 3) rotation."""
    x, y, z, w = np.asarray(q, float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def mat_to_rotvec(m: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> (3,) axis * angle, angle in [0, pi]."""
    q = mat_to_quat(m)
    s = np.linalg.norm(q[:3])
    if s < 1e-12:
        return np.zeros(3)
    angle = 2.0 * np.arctan2(s, q[3])
    return q[:3] / s * angle


def rotation_angle(m: np.ndarray) -> float:
    """Angle (rad) of the rotation `m`, in [0, pi]."""
    return float(np.arccos(np.clip((np.trace(m) - 1.0) / 2.0, -1.0, 1.0)))


def slerp_mat(a: np.ndarray, b: np.ndarray, u: float) -> np.ndarray:
    """Rotation a fraction `u` in [0, 1] of the way from `a` to `b` along the shortest arc."""
    rel = a.T @ b
    rv = mat_to_rotvec(rel)
    angle = np.linalg.norm(rv)
    if angle < 1e-12:
        return a.copy()
    return a @ rot_axis(rv / angle, u * angle)


@dataclass(frozen=True)
class Frame2D:
    """A planar object frame on the table: origin (x, y, z) in world metres and yaw (rad) about +z."""

    origin: tuple[float, float, float]
    yaw: float

    @property
    def rotation(self) -> np.ndarray:
        return rot_z(self.yaw)

    def point(self, local: np.ndarray) -> np.ndarray:
        """(3,) local point -> (3,) world point."""
        return np.asarray(self.origin) + self.rotation @ np.asarray(local, float)

    def vector(self, local: np.ndarray) -> np.ndarray:
        """(3,) local direction -> (3,) world direction."""
        return self.rotation @ np.asarray(local, float)

    @property
    def quat_wxyz(self) -> np.ndarray:
        """MuJoCo body quaternion of this frame."""
        return np.array([np.cos(self.yaw / 2), 0.0, 0.0, np.sin(self.yaw / 2)])

"""Scripted keystep planner: follow waypoints with a speed-limited straight-line reference, one keystep per waypoint."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from echo_data.sim.geometry import rotation_angle, slerp_mat

GRIPPER_OPEN, GRIPPER_CLOSED = -1.0, 1.0
REACH_TOL_M, REACH_ROT_TOL_RAD = 0.01, 0.1  # a waypoint's default arrival tolerances


@dataclass(frozen=True)
class Waypoint:
    """A world-frame eef target. The reference moves there at `speed` m/s and `turn_speed` rad/s, in a straight
    line or through the `via` points (a polyline: sweeping a hinged panel follows its arc), with the gripper command
    (-1 open, +1 closed) held; the waypoint is reached when the eef is within
    `tol` m and `rot_tol` rad (or `patience` steps after the reference arrived: contact may stop the arm short),
    then `dwell` more control steps pass (fingers closing, water pouring) before its keystep.
    """

    label: str
    pos: np.ndarray
    rot: np.ndarray
    gripper: float
    speed: float = 0.25
    turn_speed: float = 1.5
    tol: float = REACH_TOL_M
    rot_tol: float = REACH_ROT_TOL_RAD
    patience: int = 20
    dwell: int = 0
    via: tuple[np.ndarray, ...] = ()


def gripper_change(label: str, at: Waypoint, gripper: float, dwell: int = 10) -> Waypoint:
    """Stay at `at`'s pose and switch the gripper; a keystep once the fingers had `dwell` steps to move."""
    return Waypoint(label, at.pos, at.rot, gripper, tol=0.02, rot_tol=0.2, patience=0, dwell=dwell)


class WaypointFollower:
    """Turns waypoints into one 20 Hz pose reference per control step and reports when each waypoint is reached.

    Usage per control step: `ref = follower.reference()`, apply it, then `follower.update(eef_pos, eef_rot)`,
    which returns the finished waypoint (its keystep falls on the frame after this step) or None.
    """

    def __init__(self, start_pos: np.ndarray, start_rot: np.ndarray, waypoints: list[Waypoint], dt: float):
        self.waypoints = list(waypoints)
        self.dt = dt
        self.index = 0
        self._from = (np.asarray(start_pos, float), np.asarray(start_rot, float))
        self._k = 0  # steps into the current segment
        self._late = 0  # steps since the reference arrived without the eef reaching the target
        self._dwelt = 0
        self._reached = False
        self._steps = self._start_segment()

    @property
    def done(self) -> bool:
        return self.index >= len(self.waypoints)

    @property
    def current(self) -> Waypoint:
        return self.waypoints[min(self.index, len(self.waypoints) - 1)]

    def _start_segment(self) -> int:
        """Lay out the path from the previous target through `via` to the current one; its length in steps."""
        if self.done:
            return 1
        w = self.current
        self._path = np.stack([self._from[0], *w.via, w.pos])
        self._cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self._path, axis=0), axis=1))])
        angle = rotation_angle(self._from[1].T @ w.rot)
        return max(1, math.ceil(max(self._cum[-1] / w.speed, angle / w.turn_speed) / self.dt))

    def _along_path(self, u: float) -> np.ndarray:
        if self._cum[-1] == 0.0:
            return self._path[-1]
        s = u * self._cum[-1]
        i = min(int(np.searchsorted(self._cum, s, side="right")) - 1, len(self._path) - 2)
        f = (s - self._cum[i]) / max(self._cum[i + 1] - self._cum[i], 1e-12)
        return self._path[i] + f * (self._path[i + 1] - self._path[i])

    def reference(self) -> tuple[np.ndarray, np.ndarray, float]:
        """World target position (3,), rotation (3, 3) and gripper command for the next control step."""
        w = self.current
        if self.done:
            return w.pos, w.rot, w.gripper
        u = min(1.0, (self._k + 1) / self._steps)
        return self._along_path(u), slerp_mat(self._from[1], w.rot, u), w.gripper

    def update(self, eef_pos: np.ndarray, eef_rot: np.ndarray) -> Waypoint | None:
        if self.done:
            return None
        w = self.current
        self._k += 1
        if self._k >= self._steps and not self._reached:
            close = (np.linalg.norm(eef_pos - w.pos) <= w.tol and rotation_angle(eef_rot.T @ w.rot) <= w.rot_tol)
            self._late += 0 if close else 1
            self._reached = close or self._late > w.patience
        if not self._reached:
            return None
        if self._dwelt < w.dwell:
            self._dwelt += 1
            return None
        self.index += 1
        self._from = (w.pos, w.rot)
        self._k = self._late = self._dwelt = 0
        self._reached = False
        self._steps = self._start_segment()
        return w

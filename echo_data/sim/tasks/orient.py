"""Gripper orientations the planners use (world frame)."""
from __future__ import annotations

import numpy as np

from echo_data.sim.geometry import rot_z

# The Panda's home orientation in robosuite: fingertips pointing down (-z), fingers closing along world y.
DOWN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def down_rotation(yaw: float) -> np.ndarray:
    """Fingertips down, fingers closing along the y axis turned by `yaw` rad about +z.

    The two-finger grip is symmetric under a half turn, so the yaw is taken modulo pi into [-pi/2, pi/2): the
    wrist then never has to turn past its joint limit.
    """
    return rot_z((yaw + np.pi / 2) % np.pi - np.pi / 2) @ DOWN

"""The wrist camera's mount on the end effector and its lens, where the dataset knows them (simulated episodes)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CameraMount:
    """A wrist camera's optical frame in the eef frame (m, quaternion xyzw) and its vertical field of view."""

    pos: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float]
    fovy_deg: float

    def focal_px(self, height: int) -> float:
        """Focal length in pixels of an image `height` rows high (square pixels)."""
        return float((height / 2) / np.tan(np.radians(self.fovy_deg) / 2))

    def camera_info(self, height: int, width: int) -> dict:
        """The sensor_msgs/CameraInfo fields of an undistorted pinhole with square pixels, centred."""
        f = self.focal_px(height)
        cx, cy = (width - 1) / 2, (height - 1) / 2
        return {"height": height, "width": width, "distortion_model": "plumb_bob", "d": [0.0] * 5,
                "k": [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0], "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                "p": [f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0], "binning_x": 0, "binning_y": 0,
                "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}}


# robosuite 1.5.2's Panda `robot0_eye_in_hand` relative to the grip site `gripper0_right_grip_site` (read from the
# MuJoCo model; a test checks it): 5 cm along the eef y axis, 9.7 cm back towards the wrist. MuJoCo cameras look
# along -z with y up; the optical frame (z forward, y down) of that camera is the eef frame turned 180 deg about z.
SIM_WRIST_CAMERA = CameraMount(pos=(0.0, 0.05, -0.097), quat_xyzw=(0.0, 0.0, 1.0, 0.0), fovy_deg=75.0)


def camera_mount(ep) -> CameraMount | None:
    """The episode's wrist camera mount: known for the simulator's Panda wrist camera, None for recordings."""
    sim = ep.dataset.meta.get("config", {}).get("sim", {})
    if ep.info["source"] == "sim" and sim.get("robot") == "Panda" and sim.get("camera") == "robot0_eye_in_hand":
        return SIM_WRIST_CAMERA
    return None

"""laptop: close the laptop lid (it opens toward the robot; the fingers sweep its back shut)."""
from __future__ import annotations

from echo_data.sim.assets.laptop import LAPTOP_BODY, LID_BODY, LID_JOINT, LaptopSize, laptop_asset
from echo_data.sim.tasks.base import PoseRange
from echo_data.sim.tasks.hinged import HingedPanel, PushToCloseTask

SIZE = LaptopSize()


class LaptopTask(PushToCloseTask):
    name = "laptop"
    instruction = "close the laptop lid"
    ranges = {"laptop": PoseRange(x=(0.0, 0.1), y=(-0.12, 0.12), yaw_deg=(-25, 25))}
    object_name, body, panel_body, joint = "laptop", LAPTOP_BODY, LID_BODY, LID_JOINT
    panel = HingedPanel(hinge=SIZE.hinge_local, axis=(0, -1, 0), closed_dir=(1, 0, 0), closed_normal=(0, 0, 1))
    open_deg = SIZE.max_open_deg
    height = SIZE.hinge_local[2] + SIZE.lid_length
    panel_half_thickness = SIZE.lid_half_thickness
    push_radius = 0.8 * SIZE.lid_length

    def build(self):
        return laptop_asset(SIZE)

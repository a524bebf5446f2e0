"""fridge: close the fridge. The door stands open toward the robot; the fingers sweep its outer face shut."""
from __future__ import annotations

from echo_data.sim.assets.fridge import DOOR_BODY, DOOR_JOINT, FRIDGE_BODY, FridgeSize, fridge_asset
from echo_data.sim.tasks.base import PoseRange
from echo_data.sim.tasks.hinged import HingedPanel, PushToCloseTask

SIZE = FridgeSize()


class FridgeTask(PushToCloseTask):
    name = "fridge"
    instruction = "close the fridge"
    ranges = {"fridge": PoseRange(x=(0.1, 0.2), y=(-0.12, 0.02), yaw_deg=(-15, 15))}
    object_name, body, panel_body, joint = "fridge", FRIDGE_BODY, DOOR_BODY, DOOR_JOINT
    panel = HingedPanel(hinge=SIZE.hinge_local, axis=(0, 0, -1), closed_dir=(0, -1, 0), closed_normal=(-1, 0, 0))
    open_deg = 85.0
    height = SIZE.door_height
    panel_half_thickness = SIZE.door_half_thickness
    push_radius = 0.8 * SIZE.door_width
    push_along = -(SIZE.door_height - 0.025)  # fingertips just below the door's top edge (axis points down)
    mid_deg = 40.0
    approach_lift = 0.05

    def build(self):
        return fridge_asset(SIZE)

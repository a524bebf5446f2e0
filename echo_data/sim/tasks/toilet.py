"""toilet: put the toilet seat down. The toilet stands side-on, so the sweep runs across the robot's view; the arm
starts parked beside the workspace."""
from __future__ import annotations

from echo_data.sim.assets.toilet import SEAT_BODY, SEAT_JOINT, TOILET_BODY, ToiletSize, toilet_asset
from echo_data.sim.tasks.base import PoseRange
from echo_data.sim.tasks.hinged import HingedPanel, PushToCloseTask

SIZE = ToiletSize()


class ToiletTask(PushToCloseTask):
    name = "toilet"
    instruction = "put the toilet seat down"
    ranges = {"toilet": PoseRange(x=(-0.06, 0.10), y=(-0.20, 0.06), yaw_deg=(55, 125))}
    start_turn_deg = 60.0  # the arm starts parked to the left: the seat is out of the wrist view until the approach
    object_name, body, panel_body, joint = "toilet", TOILET_BODY, SEAT_BODY, SEAT_JOINT
    panel = HingedPanel(hinge=SIZE.hinge_local, axis=(0, -1, 0), closed_dir=(1, 0, 0), closed_normal=(0, 0, 1))
    open_deg = SIZE.seat_up_deg
    height = SIZE.hinge_local[2] + SIZE.seat_length
    panel_half_thickness = SIZE.seat_half[2]
    push_radius = 0.9 * SIZE.seat_length
    mid_deg = 45.0
    # The raised seat stands upright: from 4 cm above its top the down-looking wrist camera sees only its edge, from
    # 10 cm it sees the seat's front face (target share 1.4-4.3% at "above panel" on seeds 0-3, 0.02% at 4 cm).
    approach_lift = 0.10

    def build(self):
        return toilet_asset(SIZE)

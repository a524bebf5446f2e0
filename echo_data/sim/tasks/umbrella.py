"""umbrella: take the umbrella out of the umbrella stand. From a parked start beside the workspace, grasp the handle
from above, lift it clear, carry it off."""
from __future__ import annotations

import numpy as np

from echo_data.sim.assets.umbrella import (HANDLE_SITE, STAND_BODY, TIP_SITE, TOP_SITE, UMBRELLA_BODY,
                                           UMBRELLA_JOINT, UmbrellaSize, stand_asset, umbrella_asset)
from echo_data.sim.planner import GRIPPER_CLOSED, GRIPPER_OPEN, Waypoint, gripper_change
from echo_data.sim.tasks.base import PoseRange, Task, body_geoms, set_body_pose, set_free_pose, subtree_bodies
from echo_data.sim.tasks.orient import down_rotation

SIZE = UmbrellaSize()
CLEARANCE = 0.03  # m the tip is lifted above the rim before carrying the umbrella off


class UmbrellaTask(Task):
    name = "umbrella"
    instruction = "take the umbrella out of the umbrella stand"
    success_rule = "umbrella's lowest point above the stand's rim while both fingers hold it"
    ranges = {"stand": PoseRange(x=(-0.04, 0.08), y=(-0.12, 0.12), yaw_deg=(-45, 45))}
    num_waypoints = 5
    start_turn_deg = 60.0  # the arm starts parked to the left: the stand comes into the wrist view on the approach

    def build(self):
        return stand_asset(SIZE).extend(umbrella_asset(SIZE))

    def bind(self, sim) -> None:
        self._stand = sim.model.body_name2id(STAND_BODY)
        self._umbrella = sim.model.body_name2id(UMBRELLA_BODY)
        self._umbrella_geoms = self.target_geoms = body_geoms(sim, subtree_bodies(sim, self._umbrella))
        self._sites = [sim.model.site_name2id(s) for s in (TIP_SITE, TOP_SITE, HANDLE_SITE)]

    def reset(self, sim, rng) -> None:
        stand = self.sample_poses(rng)["stand"]
        set_body_pose(sim, self._stand, stand)
        tip = np.array(stand.origin) + [0, 0, SIZE.stand_floor + 0.001]
        set_free_pose(sim, UMBRELLA_JOINT, tip, _leaning_quat(rng.uniform(0, 2 * np.pi)))

    def _site(self, sim, i: int) -> np.ndarray:
        return np.array(sim.data.site_xpos[self._sites[i]])

    def plan(self, env) -> list[Waypoint]:
        stand = self.object_poses["stand"]
        rot = down_rotation(stand.yaw)
        handle = self._site(env.sim, 2)
        rim_z = stand.origin[2] + SIZE.rim_height
        lift = rim_z + CLEARANCE - self._site(env.sim, 0)[2]
        above = Waypoint("above handle", handle + [0, 0, 0.1], rot, GRIPPER_OPEN)
        grasp = Waypoint("reach handle", handle, rot, GRIPPER_OPEN, speed=0.1, tol=0.006)
        lifted = handle + [0, 0, lift]
        toward_robot = np.array([-0.12, -0.1 * np.sign(stand.origin[1] or 1.0), 0.03])
        return [
            above,
            grasp,
            gripper_change("grasp handle", grasp, GRIPPER_CLOSED, dwell=10),
            Waypoint("lift out", lifted, rot, GRIPPER_CLOSED, speed=0.12, tol=0.015),
            Waypoint("carry away", lifted + toward_robot, rot, GRIPPER_CLOSED, speed=0.15, tol=0.02),
        ]

    def success(self, env) -> bool:
        stand = self.object_poses["stand"]
        lowest = min(self._site(env.sim, 0)[2], self._site(env.sim, 1)[2])
        above = lowest > stand.origin[2] + SIZE.rim_height
        return bool(above and env.grasping(self._umbrella_geoms))


def _leaning_quat(direction: float) -> np.ndarray:
    """wxyz orientation of an umbrella resting against the stand's wall toward `direction` (rad), the way it
    ends up anyway; starting there keeps the handle still while the gripper approaches."""
    gap = SIZE.stand_inner_radius - SIZE.canopy_radius
    lean = 0.9 * np.arctan2(gap, SIZE.rim_height - SIZE.stand_floor)
    axis = np.array([-np.sin(direction), np.cos(direction), 0.0])
    return np.concatenate([[np.cos(lean / 2)], np.sin(lean / 2) * axis])

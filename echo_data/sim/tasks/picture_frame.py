"""frame: take the frame off the hanger. Pinch its hanging loop, lift the loop off the peg, slide it out, set it down."""
from __future__ import annotations

import numpy as np

from echo_data.sim.assets.picture_frame import (FRAME_BODY, FRAME_JOINT, GRASP_SITE, HANGER_BODY, FrameSize,
                                                frame_asset, hanger_asset)
from echo_data.sim.planner import GRIPPER_CLOSED, GRIPPER_OPEN, Waypoint, gripper_change
from echo_data.sim.tasks.base import PoseRange, Task, body_geoms, set_body_pose, set_free_pose, subtree_bodies
from echo_data.sim.tasks.orient import down_rotation

SIZE = FrameSize()
PLACE_LOCAL = np.array([-0.2, 0.0])  # where the frame is set down, in the hanger frame (toward the robot)


class PictureFrameTask(Task):
    name = "frame"
    instruction = "take the frame off the hanger"
    success_rule = "frame off the peg, touching the table, fingers released"
    ranges = {"hanger": PoseRange(x=(0.08, 0.18), y=(-0.12, 0.12), yaw_deg=(-25, 25))}
    num_waypoints = 7

    def build(self):
        return hanger_asset(SIZE).extend(frame_asset(SIZE))

    def bind(self, sim) -> None:
        self._hanger = sim.model.body_name2id(HANGER_BODY)
        self._frame = sim.model.body_name2id(FRAME_BODY)
        self._hanger_geoms = body_geoms(sim, {self._hanger})
        self._frame_geoms = self.target_geoms = body_geoms(sim, subtree_bodies(sim, self._frame))
        self._table_geoms = {sim.model.geom_name2id("table_collision")}
        self._grasp = sim.model.site_name2id(GRASP_SITE)

    def reset(self, sim, rng) -> None:
        hanger = self.sample_poses(rng)["hanger"]
        set_body_pose(sim, self._hanger, hanger)
        set_free_pose(sim, FRAME_JOINT, hanger.point(SIZE.hung_centre()), hanger.quat_wxyz)

    def plan(self, env) -> list[Waypoint]:
        hanger = self.object_poses["hanger"]
        rot = down_rotation(hanger.yaw)  # fingers close on the loop's posts, the hand parallel to the board
        grasp = np.array(env.sim.data.site_xpos[self._grasp])
        centre = np.array(env.sim.data.xpos[self._frame])
        lift = grasp + [0, 0, 0.6 * (SIZE.loop_window - 2 * SIZE.peg_radius)]
        off_peg = lift + hanger.vector([-(SIZE.peg_length + 0.03), 0, 0])
        place_centre = hanger.point([*PLACE_LOCAL, 0.0])
        place_centre[2] = hanger.origin[2] + SIZE.outer_half[1] + 0.004
        placed = place_centre + (grasp - centre)
        reach = Waypoint("reach loop", grasp, rot, GRIPPER_OPEN, speed=0.15, tol=0.006,
                         via=(grasp + [0, 0, 0.08],))
        down = Waypoint("set down", placed, rot, GRIPPER_CLOSED, speed=0.15, tol=0.012, patience=10)
        release = gripper_change("release", down, GRIPPER_OPEN, dwell=6)
        return [
            reach,
            gripper_change("grasp frame", reach, GRIPPER_CLOSED, dwell=10),
            Waypoint("lift off peg", lift, rot, GRIPPER_CLOSED, speed=0.06, tol=0.008),
            Waypoint("slide off peg", off_peg, rot, GRIPPER_CLOSED, speed=0.1, tol=0.012),
            down,
            release,
            Waypoint("retreat", placed + [0, 0, 0.1], rot, GRIPPER_OPEN, speed=0.15, tol=0.02),
        ]

    def success(self, env) -> bool:
        frame = self._frame_geoms
        return bool(not env.touching(frame, self._hanger_geoms) and env.touching(frame, self._table_geoms)
                    and not env.touching(frame, env.gripper_geoms))

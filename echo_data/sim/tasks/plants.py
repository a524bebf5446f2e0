"""plants: water the plants. Grasp the can's handle, carry it over the pot, tilt it so the spout pours, set upright.

Water is a stream of drops: while the spout points below the horizontal, a parked drop is released from its tip
every `DROP_INTERVAL_S` with the spout's velocity plus an outflow speed. Drops are real spheres, so whether they land
in the pot is up to physics.
"""
from __future__ import annotations

import numpy as np

from echo_data.sim.assets.watering import (CAN_BODY, CAN_JOINT, HANDLE_SITE, POT_BODY, SPOUT_BASE_SITE,
                                           SPOUT_TIP_SITE, WateringSize, can_asset, drop_joint, drops_asset,
                                           parked_drop, pot_asset)
from echo_data.sim.geometry import Frame2D, rot_axis
from echo_data.sim.planner import GRIPPER_CLOSED, GRIPPER_OPEN, Waypoint, gripper_change
from echo_data.sim.tasks.base import PoseRange, Task, body_geoms, set_body_pose, set_free_pose
from echo_data.sim.tasks.orient import down_rotation

SIZE = WateringSize()
DROPS_NEEDED = 5
DROP_INTERVAL_S = 0.06
OUTFLOW_SPEED = 0.3  # m/s along the spout
POUR_TILT_DEG = 60.0
POUR_HEIGHT = 0.07  # m of the spout tip above the pot rim while pouring
POUR_STEPS = 24  # control steps held tilted


class PlantsTask(Task):
    name = "plants"
    instruction = "water the plants"
    success_rule = f"at least {DROPS_NEEDED} water drops released from the spout inside the pot"
    # The spout faces the robot, so pouring tips the fingers forward, the Panda's easy direction.
    ranges = {
        "can": PoseRange(x=(0.02, 0.12), y=(0.04, 0.14), yaw_deg=(150, 210)),
        "pot": PoseRange(x=(-0.1, 0.0), y=(-0.16, -0.06), yaw_deg=(-180, 180)),
    }
    num_waypoints = 7

    def build(self):
        return can_asset(SIZE).extend(pot_asset(SIZE)).extend(drops_asset(SIZE))

    def bind(self, sim) -> None:
        self._can = sim.model.body_name2id(CAN_BODY)
        self._pot = sim.model.body_name2id(POT_BODY)
        self.target_geoms = body_geoms(sim, {self._pot})
        self._handle, self._tip, self._base = (sim.model.site_name2id(s)
                                               for s in (HANDLE_SITE, SPOUT_TIP_SITE, SPOUT_BASE_SITE))
        self._drop_q = [sim.model.get_joint_qpos_addr(drop_joint(i))[0] for i in range(SIZE.num_drops)]
        self._drop_v = [sim.model.get_joint_qvel_addr(drop_joint(i))[0] for i in range(SIZE.num_drops)]

    def reset(self, sim, rng) -> None:
        poses = self.sample_poses(rng)
        can = poses["can"]
        set_free_pose(sim, CAN_JOINT, np.array(can.origin) + [0, 0, 0.001], can.quat_wxyz)
        set_body_pose(sim, self._pot, poses["pot"])
        for i in range(SIZE.num_drops):
            set_free_pose(sim, drop_joint(i), np.array(parked_drop(i, SIZE)), np.array([1.0, 0, 0, 0]))
        self.released = 0
        self._next_release = 0.0

    # --- the water ---------------------------------------------------------------------------------------
    def after_substep(self, sim) -> None:
        tip, base = sim.data.site_xpos[self._tip], sim.data.site_xpos[self._base]
        if tip[2] >= base[2] or self.released >= SIZE.num_drops or sim.data.time < self._next_release:
            return
        direction = (tip - base) / np.linalg.norm(tip - base)
        velocity = _site_velocity(sim, self._tip, self._can) + OUTFLOW_SPEED * direction
        q, v = self._drop_q[self.released], self._drop_v[self.released]
        sim.data.qpos[q:q + 7] = np.concatenate([tip + (SIZE.drop_radius + 0.002) * direction, [1.0, 0, 0, 0]])
        sim.data.qvel[v:v + 6] = np.concatenate([velocity, np.zeros(3)])
        self.released += 1
        self._next_release = sim.data.time + DROP_INTERVAL_S

    def drops_in_pot(self, sim) -> int:
        pot = self.object_poses["pot"]
        n = 0
        for q in self._drop_q[: self.released]:
            p = sim.data.qpos[q:q + 3]
            radial = np.hypot(p[0] - pot.origin[0], p[1] - pot.origin[1])
            height = p[2] - pot.origin[2]
            n += bool(radial < SIZE.pot_inner_radius and SIZE.pot_floor - 0.002 < height < SIZE.rim_height)
        return n

    # --- the plan ---------------------------------------------------------------------------------------
    def plan(self, env) -> list[Waypoint]:
        sim = env.sim
        can: Frame2D = self.object_poses["can"]
        pot: Frame2D = self.object_poses["pot"]
        rot = down_rotation(can.yaw)  # fingers close across the handle bar
        handle = np.array(sim.data.site_xpos[self._handle])
        tip = np.array(sim.data.site_xpos[self._tip])
        tilt = rot_axis(can.vector([0, 1, 0]), np.deg2rad(POUR_TILT_DEG))
        tip_target = np.array(pot.origin) + [0, 0, SIZE.rim_height + POUR_HEIGHT]
        pour_at = tip_target - tilt @ (tip - handle)
        lifted = handle + [0, 0, 0.14]
        reach = Waypoint("reach handle", handle, rot, GRIPPER_OPEN, speed=0.1, tol=0.006)
        return [
            Waypoint("above handle", handle + [0, 0, 0.08], rot, GRIPPER_OPEN),
            reach,
            gripper_change("grasp handle", reach, GRIPPER_CLOSED, dwell=10),
            Waypoint("lift can", lifted, rot, GRIPPER_CLOSED, speed=0.12, tol=0.015),
            Waypoint("over pot", np.array([pour_at[0], pour_at[1], max(pour_at[2], lifted[2])]), rot, GRIPPER_CLOSED,
                     speed=0.15, tol=0.015),
            Waypoint("tilt and pour", pour_at, tilt @ rot, GRIPPER_CLOSED, speed=0.1, turn_speed=0.8, tol=0.02,
                     rot_tol=0.15, dwell=POUR_STEPS),
            Waypoint("set upright", pour_at + [0, 0, 0.06], rot, GRIPPER_CLOSED, speed=0.1, turn_speed=0.8, tol=0.02,
                     rot_tol=0.15),
        ]

    def success(self, env) -> bool:
        return self.drops_in_pot(env.sim) >= DROPS_NEEDED


def _site_velocity(sim, site: int, body: int) -> np.ndarray:
    """World linear velocity (3,) of a site fixed to `body`."""
    import mujoco

    vel = np.zeros(6)
    mujoco.mj_objectVelocity(sim.model._model, sim.data._data, mujoco.mjtObj.mjOBJ_SITE, site, vel, 0)
    return vel[3:]

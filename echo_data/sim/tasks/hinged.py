"""The push-to-close tasks (laptop, toilet, fridge): sweep a hinged panel's outer face from open to shut."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from echo_data.sim.geometry import Frame2D, rot_axis
from echo_data.sim.planner import GRIPPER_CLOSED, GRIPPER_OPEN, Waypoint, gripper_change
from echo_data.sim.tasks.base import Task, body_geoms, set_body_pose, subtree_bodies
from echo_data.sim.tasks.orient import down_rotation


@dataclass(frozen=True)
class HingedPanel:
    """A panel on a hinge in an object frame. At joint angle q (rad) the panel points along
    `rot(axis, q) @ closed_dir` from `hinge`; its outer face normal is `rot(axis, q) @ closed_normal`.
    """

    hinge: tuple[float, float, float]
    axis: tuple[float, float, float]
    closed_dir: tuple[float, float, float]
    closed_normal: tuple[float, float, float]

    def point(self, frame: Frame2D, q_deg: float, radius: float, offset: float, along: float = 0.0) -> np.ndarray:
        """World point `radius` m along the panel, `offset` m off its outer face, `along` m along the hinge."""
        r = rot_axis(np.asarray(self.axis, float), np.deg2rad(q_deg))
        local = (np.asarray(self.hinge) + radius * r @ np.asarray(self.closed_dir)
                 + offset * r @ np.asarray(self.closed_normal) + along * np.asarray(self.axis, float))
        return frame.point(local)

    def normal(self, frame: Frame2D, q_deg: float) -> np.ndarray:
        r = rot_axis(np.asarray(self.axis, float), np.deg2rad(q_deg))
        return frame.vector(r @ np.asarray(self.closed_normal))


class PushToCloseTask(Task):
    """Close the fingers, come down beside the panel's outer face, sweep it shut, back off.

    Subclasses give the object (`object_name`, `body`, `panel_body`, `joint`), its `height` above the table, the
    `panel`, the opening angle, where the fingertips push (`push_radius` along the panel, `push_along` the hinge)
    and `mid_deg`. The approach first climbs above the whole object: the arm may start on the panel's inner side.
    """

    object_name: str
    body: str
    panel_body: str
    joint: str
    panel: HingedPanel
    open_deg: float
    panel_half_thickness: float
    height: float
    push_radius: float
    push_along: float = 0.0
    mid_deg: float = 50.0
    shut_deg: float = -4.0
    closed_within_deg: float = 10.0
    moved_deg: float = 5.0  # turned this far from open, the panel is being pushed (waypoints_done)
    clearance: float = 0.06
    approach_lift: float = 0.04
    num_waypoints = 6

    @property
    def success_rule(self) -> str:
        return f"{self.joint.replace('_', ' ')} within {self.closed_within_deg:.0f} deg of closed"

    def bind(self, sim) -> None:
        self._body = sim.model.body_name2id(self.body)
        self._panel = sim.model.body_name2id(self.panel_body)
        self._q = sim.model.get_joint_qpos_addr(self.joint)
        self.target_geoms = body_geoms(sim, subtree_bodies(sim, self._panel))

    def reset(self, sim, rng) -> None:
        set_body_pose(sim, self._body, self.sample_poses(rng)[self.object_name])
        sim.data.qpos[self._q] = np.deg2rad(self.open_deg)

    def angle_deg(self, sim) -> float:
        """Current hinge angle, 0 = closed."""
        return float(np.rad2deg(sim.data.qpos[self._q]))

    def plan(self, env) -> list[Waypoint]:
        frame = self.object_poses[self.object_name]
        rot = down_rotation(frame.yaw)
        q0 = self.angle_deg(env.sim)
        touch = self.panel_half_thickness + 0.012
        p = self.panel
        r, a = self.push_radius, self.push_along
        above = p.point(frame, q0, r, self.clearance, a) + [0, 0, self.approach_lift]
        start = p.point(frame, q0, r, touch, a)
        mid = p.point(frame, self.mid_deg, r, touch, a)
        shut = p.point(frame, self.shut_deg, r, touch, a)
        arc_to_mid = tuple(p.point(frame, q, r, touch, a) for q in np.linspace(q0, self.mid_deg, 6)[1:-1])
        arc_to_shut = tuple(p.point(frame, q, r, touch, a) for q in np.linspace(self.mid_deg, self.shut_deg, 6)[1:-1])
        retreat = shut + 0.1 * p.normal(frame, 0.0) + [0, 0, 0.08]
        here = Waypoint("start", *env.eef_world, GRIPPER_OPEN)
        safe_z = max(frame.origin[2] + self.height + 0.06, above[2], here.pos[2])
        over = (np.array([*here.pos[:2], safe_z]), np.array([*above[:2], safe_z]))
        return [
            gripper_change("close fingers", here, GRIPPER_CLOSED, dwell=6),
            Waypoint("above panel", above, rot, GRIPPER_CLOSED, via=over),
            Waypoint("touch panel", start, rot, GRIPPER_CLOSED, speed=0.1),
            Waypoint("push panel", mid, rot, GRIPPER_CLOSED, speed=0.12, tol=0.02, via=arc_to_mid),
            Waypoint("press shut", shut, rot, GRIPPER_CLOSED, speed=0.12, tol=0.015, patience=10, via=arc_to_shut),
            Waypoint("retreat", retreat, rot, GRIPPER_CLOSED),
        ]

    def waypoints_done(self, env) -> int:
        """The panel at or past `mid_deg`: through "push panel" (4); turned `moved_deg` from open: through "touch
        panel" (3), the fingers are on it."""
        angle = self.angle_deg(env.sim)
        if angle <= self.mid_deg:
            return 4
        return 3 if angle <= self.open_deg - self.moved_deg else 0

    def success(self, env) -> bool:
        return self.angle_deg(env.sim) <= self.closed_within_deg

"""What a task is: its assets, how its objects are randomised, its scripted waypoints and its success test."""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from echo_data.sim.env import TABLE_TOP_Z
from echo_data.sim.geometry import Frame2D
from echo_data.sim.mjcf import Asset
from echo_data.sim.planner import Waypoint


@dataclass(frozen=True)
class PoseRange:
    """Uniform ranges of an object's table pose: x, y (m, table centre = 0, +x away from the robot), yaw (deg)."""

    x: tuple[float, float]
    y: tuple[float, float]
    yaw_deg: tuple[float, float]

    def sample(self, rng: np.random.Generator) -> Frame2D:
        x, y = rng.uniform(*self.x), rng.uniform(*self.y)
        yaw = np.deg2rad(rng.uniform(*self.yaw_deg))
        return Frame2D((float(x), float(y), TABLE_TOP_Z), float(yaw))

    def describe(self) -> str:
        return (f"x {self.x[0]:+.2f}..{self.x[1]:+.2f} m, y {self.y[0]:+.2f}..{self.y[1]:+.2f} m, "
                f"yaw {self.yaw_deg[0]:+.0f}..{self.yaw_deg[1]:+.0f} deg")


class Task(ABC):
    """One manipulation task. An instance holds the poses of the current episode.

    Life cycle, driven by `WristEnv`: `build()` once for the MJCF, `bind(sim)` whenever robosuite sets up its
    model references (construction and every reset), `reset(sim, rng)` on every episode, `after_substep(sim)` after every physics substep, then `plan(env)` once
    the scene settled and `success(env)` at the end.
    """

    name: str
    instruction: str
    success_rule: str
    ranges: dict[str, PoseRange]
    num_waypoints: int

    @property
    def num_keysteps(self) -> int:
        """Keysteps per episode: the start frame plus one per waypoint."""
        return self.num_waypoints + 1

    @abstractmethod
    def build(self) -> Asset: ...

    @abstractmethod
    def bind(self, sim) -> None: ...

    @abstractmethod
    def reset(self, sim, rng: np.random.Generator) -> None: ...

    @abstractmethod
    def plan(self, env) -> list[Waypoint]: ...

    @abstractmethod
    def success(self, env) -> bool: ...

    target_geoms: set[int]  # geom ids of the object the task acts on, set by `bind`
    # The arm starts with its base joint turned this far (deg, + = to the robot's left) from the home pose: the wrist
    # camera begins looking at bare table beside the workspace and the plan's first approach brings the target in.
    start_turn_deg: float = 0.0

    def after_substep(self, sim) -> None:
        """Scripted effects between physics substeps (none by default)."""

    def waypoints_done(self, env) -> int:
        """How many of the plan's first waypoints the scene's state shows done, whatever path the eef took (a
        panel already pushed past halfway needs no approach); 0 where the state says nothing of it (the default)."""
        return 0

    @property
    def object_poses(self) -> dict[str, Frame2D]:
        """The sampled table poses of this episode, by object name."""
        return dict(self._poses)

    def sample_poses(self, rng: np.random.Generator) -> dict[str, Frame2D]:
        self._poses = {name: r.sample(rng) for name, r in self.ranges.items()}
        return self._poses


def set_body_pose(sim, body_id: int, frame: Frame2D, z: float | None = None) -> None:
    """Place a fixed (jointless) body at a table pose by editing the compiled model."""
    pos = np.array(frame.origin)
    if z is not None:
        pos[2] = z
    sim.model.body_pos[body_id] = pos
    sim.model.body_quat[body_id] = frame.quat_wxyz


def set_free_pose(sim, joint_name: str, pos: np.ndarray, quat_wxyz: np.ndarray) -> None:
    """Place a free-jointed body and zero its velocity."""
    qadr = sim.model.get_joint_qpos_addr(joint_name)[0]
    vadr = sim.model.get_joint_qvel_addr(joint_name)[0]
    sim.data.qpos[qadr:qadr + 7] = np.concatenate([pos, quat_wxyz])
    sim.data.qvel[vadr:vadr + 6] = 0.0


def body_geoms(sim, body_ids: set[int]) -> set[int]:
    """Geom ids attached to the given bodies."""
    return {g for g in range(sim.model.ngeom) if int(sim.model.geom_bodyid[g]) in body_ids}


def subtree_bodies(sim, root: int) -> set[int]:
    """The body `root` and all its descendants."""
    out = {root}
    for b in range(root + 1, sim.model.nbody):
        if int(sim.model.body_parentid[b]) in out:
            out.add(b)
    return out

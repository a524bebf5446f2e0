"""Run one scripted demonstration: reset from a seed, follow the task's waypoints, record frames, state and keysteps.

Rendering inside a control interval is left to a `SubframeSink` (the event pipeline decides which physics substeps
it wants to see); the 20 Hz frame boundaries are always rendered and handed over with `is_frame=True`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from echo_data.sim import DEFAULT_MAX_FRAMES
from echo_data.sim.env import FRAME_US, SUBSTEP_US, SUBSTEPS, WristEnv
from echo_data.sim.geometry import mat_to_quat
from echo_data.sim.planner import GRIPPER_OPEN, WaypointFollower


def demo_seed(seed: int, episode: int, attempt: int) -> int:
    """The simulator seed of attempt `attempt` of episode `episode` (63-bit, stored in episodes.parquet: rerunning
    `run_demo` with it reproduces the episode)."""
    words = np.random.SeedSequence([int(seed), int(episode), int(attempt)]).generate_state(2, np.uint32)
    return int((int(words[0]) << 31) ^ int(words[1]))


class SubframeSink(Protocol):
    """Consumer of wrist renders at nominal light. Times are integer microseconds from the episode start."""

    def wants(self, t_us: int) -> bool:
        """Whether a sample is due at the physics substep ending at `t_us` (frame boundaries are always sampled)."""

    def sample(self, image: np.ndarray, t_us: int, is_frame: bool) -> None:
        """(H, W, 3) uint8 sRGB render at `t_us`; `is_frame` marks the 20 Hz frames, including frame 0 at t=0."""


class FrameSink:
    """Keeps only the 20 Hz frames (no sub-frame samples)."""

    def __init__(self) -> None:
        self.frames: list[np.ndarray] = []

    def wants(self, t_us: int) -> bool:
        return False

    def sample(self, image: np.ndarray, t_us: int, is_frame: bool) -> None:
        if is_frame:
            self.frames.append(image)


@dataclass
class Demo:
    """One scripted episode. F frames at 20 Hz, K keysteps; poses in the robot base frame, quaternions xyzw.

    t_us (F,) int64; eef_pos (F, 3) m; eef_quat (F, 4); gripper (F,) opening in [0, 1]; joints (F, 7) rad;
    action (F, 7): OSC target pos (3) + axis-angle (3) in the base frame + gripper command, applied after frame f.
    keystep_frame (K,) starts at 0; keystep_target_pos (K, 3), keystep_target_quat (K, 4), keystep_gripper (K,);
    keystep_labels (K,) names the waypoint; keystep_target_share (K,) fraction of wrist pixels showing the task's
    target object at each keystep frame (0 = out of sight; NaN where run_demo was asked not to measure it).
    """

    task: str
    seed: int
    success: bool
    t_us: np.ndarray
    eef_pos: np.ndarray
    eef_quat: np.ndarray
    gripper: np.ndarray
    joints: np.ndarray
    action: np.ndarray
    keystep_frame: np.ndarray
    keystep_target_pos: np.ndarray
    keystep_target_quat: np.ndarray
    keystep_gripper: np.ndarray
    keystep_labels: list[str]
    keystep_target_share: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.t_us.shape[0])


def run_demo(env: WristEnv, seed: int, sink: SubframeSink | None = None,
             max_frames: int = DEFAULT_MAX_FRAMES, target_share: bool = True) -> Demo:
    """Reset `env` from `seed` and run the task's scripted plan until its last keystep (or `max_frames`).

    Without a `sink` the only renders are the segmentation views measuring `keystep_target_share` at each keystep;
    `target_share=False` skips them (rendering never changes the physics, so the episode is the same).
    """
    def share_now() -> float:
        return env.wrist_share(task.target_geoms) if target_share else float("nan")

    env.reset_episode(seed)
    task = env.task
    start_pos, start_rot = env.eef_world
    follower = WaypointFollower(start_pos, start_rot, task.plan(env), dt=FRAME_US / 1e6)

    states, actions = [env.proprio()], []
    pos0, rot0 = env.to_base(start_pos, start_rot)
    keysteps = [(0, pos0, mat_to_quat(rot0), GRIPPER_OPEN, "start")]
    share = [share_now()]
    if sink is not None:
        sink.sample(env.render_wrist(), 0, True)

    frame = 0
    while not follower.done and frame + 1 < max_frames:
        action = env.pose_action(*follower.reference())
        actions.append(action)
        t_frame = frame * FRAME_US

        def on_substep(i: int) -> None:
            t = t_frame + i * SUBSTEP_US
            is_frame = i == SUBSTEPS
            if is_frame or sink.wants(t):
                sink.sample(env.render_wrist(), t, is_frame)

        env.control_step(action, on_substep if sink is not None else None)
        frame += 1
        states.append(env.proprio())
        reached = follower.update(*env.eef_world)
        if reached is not None:
            pos, rot = env.to_base(reached.pos, reached.rot)
            keysteps.append((frame, pos, mat_to_quat(rot), reached.gripper, reached.label))
            share.append(share_now())
    actions.append(env.pose_action(*follower.reference()))

    success = follower.done and not env.diverged and bool(task.success(env))
    return Demo(
        task=task.name,
        seed=int(seed),
        success=success,
        **state_arrays(states),
        action=np.stack(actions).astype(np.float32),
        **keystep_arrays(keysteps),
        keystep_labels=[k[4] for k in keysteps],
        keystep_target_share=np.array(share, np.float32),
    )


def state_arrays(states: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """One `WristEnv.proprio()` per 20 Hz frame as the episode arrays: t_us (F,) int64 from 0, eef_pos (F, 3),
    eef_quat (F, 4), gripper (F,) and joints (F, 7) float32."""
    return {
        "t_us": np.arange(len(states), dtype=np.int64) * FRAME_US,
        "eef_pos": np.stack([s["eef_pos"] for s in states]).astype(np.float32),
        "eef_quat": np.stack([s["eef_quat"] for s in states]).astype(np.float32),
        "gripper": np.array([s["gripper"] for s in states], np.float32),
        "joints": np.stack([s["joints"] for s in states]).astype(np.float32),
    }


def keystep_arrays(keysteps: list[tuple]) -> dict[str, np.ndarray]:
    """Keysteps (frame, target pos (3,), target quat (4,), gripper command, ...) as the episode arrays
    keystep_frame (K,) int64, keystep_target_pos (K, 3), keystep_target_quat (K, 4), keystep_gripper (K,) float32."""
    return {
        "keystep_frame": np.array([k[0] for k in keysteps], np.int64),
        "keystep_target_pos": np.stack([k[1] for k in keysteps]).astype(np.float32),
        "keystep_target_quat": np.stack([k[2] for k in keysteps]).astype(np.float32),
        "keystep_gripper": np.array([k[3] for k in keysteps], np.float32),
    }

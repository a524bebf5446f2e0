"""Closed-loop rollouts in robosuite with the wrist sensors rendering online, exactly as `echo-data generate` does.

Keystep mode: at every keystep the pilot sees the current wrist RGB frame, the events of the segment since the
previous keystep (6-bin volume), the proprioceptive state and the eef trajectory so far, and names the next
keystep target; the scripted planner's straight-line follower (echo_data.sim.planner) drives the arm there at the
planner's default speed and tolerances, the gripper held at the target's command (10 settle steps when it
changes, as the planner's gripper keysteps). The task's success check runs at every keystep; an episode ends on
success, when the pilot has nothing more to do, after `max_queries` keysteps (25) or after `max_frames` control
steps (the task's step budget).

Chunk mode: every H control steps the pilot sees the last 16 RGB intervals of events and returns H absolute pose
targets, one per control step.

Both loops also measure how far along the task's scripted plan (computed from the scene at the start) the eef got:
`plan_progress`, the diagnosis for a task a policy fails.

Pilots: `PolicyPilot` (a trained policy), `PlannerPilot` (the task's scripted waypoints through the same loop: the
sanity row) and `MeanActionPilot` (the training set's mean action every time: the trivial baseline).
"""
from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np
import torch

from echo_data.events.voxelize import VOXEL_BINS, voxelize
from echo_data.sensors.wrist import SensorSetup, WristSensors
from echo_data.sim.demo import DEFAULT_MAX_FRAMES
from echo_data.sim.env import FRAME_US, SUBSTEP_US, SUBSTEPS, WristEnv
from echo_data.sim.planner import Waypoint, WaypointFollower
from echo_data.store.episode import EventArrays
from echo_model.policy.conventions import action_target, observation, state_vector
from echo_model.policy.model import EchoPolicy

DecisionHook = Callable[[int, int], None]
GRIPPER_SETTLE_STEPS = 10  # the planner's dwell for a gripper keystep
PLAN_REACH_M = 0.02  # the eef "reached" a planned waypoint within this distance (plan_progress)
MAX_KEYSTEP_QUERIES = 25  # keystep decisions per episode, the budget of PerAct-style keyframe evaluations


@dataclass
class Moment:
    """What the pilot sees at a decision: the frame index, its RGB frame (H, W, 3) uint8, the events of the
    observation window [t0_us, t1_us), the proprioception in the base frame (eef_pos, eef_quat, gripper) and the
    eef positions of every frame so far (T, 3)."""

    frame: int
    rgb: np.ndarray
    events: EventArrays
    window_us: tuple[int, int]
    proprio: dict[str, np.ndarray]
    positions: np.ndarray


@dataclass
class Rollout:
    """One closed-loop episode: success, control steps run, decisions taken, and for the contact sheet the RGB
    frame and window events at every decision. physics_error: the MuJoCo error that ended it ("" if none).
    plan_reached, plan_closest_mm: how far along the task's scripted plan the eef got (`plan_progress`).
    recording: everything the episode's sensors and state recorded (`OnlineEpisode`)."""

    seed: int
    success: bool
    frames: int
    queries: int
    moments: list[Moment] = field(default_factory=list)
    physics_error: str = ""
    plan_reached: int = 0
    plan_closest_mm: list[float] = field(default_factory=list)
    recording: OnlineEpisode | None = None


@contextlib.contextmanager
def _ends_on_physics_error(rollout: Rollout):
    """A MuJoCo fatal error inside ends the rollout as a failure with its message (see the module doc)."""
    try:
        yield
    except mujoco.FatalError as exc:
        rollout.success, rollout.physics_error = False, " ".join(str(exc).split())


class OnlineEpisode:
    """The environment and its wrist sensors for one episode: control steps render sub-frames into the sensors
    exactly as `run_demo` does, and record the proprioception of every frame (states, `env.proprio()`) and the OSC
    action (7,) applied after it (actions)."""

    def __init__(self, env: WristEnv, setup: SensorSetup, seed: int):
        self.env = env
        env.reset_episode(seed)
        self.sensors = WristSensors(setup, env.resolution, SUBSTEP_US, seed)
        self.sensors.sample(env.render_wrist(), 0, True)
        self.frame = 0
        self.states = [env.proprio()]
        self.actions: list[np.ndarray] = []

    def step(self, action: np.ndarray) -> None:
        """Apply one 20 Hz OSC action (7,) and render its sub-frames."""
        t_frame = self.frame * FRAME_US

        def on_substep(i: int) -> None:
            t = t_frame + i * SUBSTEP_US
            is_frame = i == SUBSTEPS
            if is_frame or self.sensors.wants(t):
                self.sensors.sample(self.env.render_wrist(), t, is_frame)

        self.env.control_step(action, on_substep)
        self.frame += 1
        self.actions.append(np.asarray(action))
        self.states.append(self.env.proprio())

    @property
    def positions(self) -> np.ndarray:
        """(T, 3) eef position of every frame so far, base frame, m."""
        return np.array([s["eef_pos"] for s in self.states])

    def moment(self, t0_us: int) -> Moment:
        """The observation now, with the events of [t0_us, now)."""
        t1 = self.frame * FRAME_US
        events = self.sensors.events
        i0, i1 = np.searchsorted(events.t, [t0_us, t1], side="left")
        window = EventArrays(*(getattr(events, k)[i0:i1] for k in "txyp"))
        return Moment(self.frame, self.sensors.frames[-1], window, (int(t0_us), int(t1)), self.env.proprio(),
                      self.positions)


def event_volume(moment: Moment, height: int, width: int) -> np.ndarray:
    """(6, H, W) float32 volume of the moment's window; all zero for an empty window (keystep 0)."""
    t0, t1 = moment.window_us
    if t1 <= t0:
        return np.zeros((VOXEL_BINS, height, width), np.float32)
    e = moment.events
    return voxelize(e.t, e.x, e.y, e.p, t0, t1, VOXEL_BINS, height, width)


def plan_progress(plan_pos: np.ndarray, positions: np.ndarray, reach_m: float = PLAN_REACH_M
                  ) -> tuple[int, list[float]]:
    """How far along a scripted plan an eef trajectory got: the planned positions (K, 3) are taken in order, each
    reached at the first frame, from the previous one's on, where the eef (positions (T, 3), same frame, m) is within
    `reach_m`. Returns the number reached and, per waypoint up to and including the first one missed, the closest
    the eef came to it (mm) from the previous one's frame on. A gripper change that stays in place counts as reached
    with the waypoint before it: the position says nothing about the fingers."""
    start, closest = 0, []
    for target in plan_pos:
        distance = np.linalg.norm(positions[start:] - target, axis=1)
        closest.append(round(float(distance.min()) * 1000, 1))
        within = np.flatnonzero(distance <= reach_m)
        if not len(within):
            return len(closest) - 1, closest
        start += int(within[0])
    return len(closest), closest


def planned_positions(env: WristEnv) -> np.ndarray:
    """The task's scripted waypoints for the scene as it is now, in the base frame (K, 3) m."""
    base_pos, base_rot = env.base_pose
    return np.array([base_rot.T @ (w.pos - base_pos) for w in env.task.plan(env)])


# ----------------------------------------------------------------------------------------------- pilots


class PolicyPilot:
    """A trained policy: each decision is one `sample_actions` call (10 Euler steps, prefix cached); the flow
    noise is drawn from a generator seeded by the episode seed and multiplied by `noise_scale` (ours: 0 starts
    every flow at the Gaussian's mean, so one observation gives one action)."""

    def __init__(self, model: EchoPolicy, instruction: str, device: torch.device | str = "cpu",
                 noise_scale: float = 1.0):
        self.model, self.instruction, self.device = model.eval(), instruction, torch.device(device)
        self.noise_scale = noise_scale
        self.config = model.config
        self._generator = torch.Generator()

    def begin(self, env: WristEnv, seed: int) -> None:
        self._generator.manual_seed(int(seed) % 2**63)

    def actions(self, moment: Moment) -> np.ndarray:
        """(H, 10) actions in physical units (echo_model.policy.conventions) for this moment."""
        p = moment.proprio
        height, width = moment.rgb.shape[:2]
        volume = event_volume(moment, height, width) if self.config.variant.events else None
        obs = observation(self.config, moment.rgb, self.instruction, state_vector(p["eef_pos"], p["eef_quat"],
                                                                                   p["gripper"]),
                          moment.positions, volume)
        batch = {k: torch.from_numpy(np.asarray(v))[None].to(self.device) for k, v in obs.items()}
        noise = self.noise_scale * torch.randn(1, self.config.horizon, 10, generator=self._generator)
        noise = noise.to(self.device)
        return self.model.sample_actions(batch, noise=noise)[0].cpu().double().numpy()

    def next_waypoint(self, moment: Moment, env: WristEnv, previous: Waypoint | None) -> Waypoint | None:
        return waypoint_from_action(self.actions(moment)[0], moment, env, previous)


class MeanActionPilot:
    """The trivial baseline: the training set's mean action (the policy's normalisation mean) at every decision."""

    def __init__(self, mean_action: np.ndarray, horizon: int = 1):
        self.mean = np.asarray(mean_action, np.float64)
        self.horizon = horizon

    def begin(self, env: WristEnv, seed: int) -> None:
        pass

    def actions(self, moment: Moment) -> np.ndarray:
        return np.tile(self.mean, (self.horizon, 1))

    def next_waypoint(self, moment: Moment, env: WristEnv, previous: Waypoint | None) -> Waypoint | None:
        return waypoint_from_action(self.mean, moment, env, previous)


class PlannerPilot:
    """The task's scripted plan, one waypoint per decision (computed once the scene settled, as in run_demo)."""

    def begin(self, env: WristEnv, seed: int) -> None:
        self._plan = list(env.task.plan(env))

    def next_waypoint(self, moment: Moment, env: WristEnv, previous: Waypoint | None) -> Waypoint | None:
        return self._plan.pop(0) if self._plan else None


def waypoint_from_action(action: np.ndarray, moment: Moment, env: WristEnv, previous: Waypoint | None) -> Waypoint:
    """A keystep action (10,) taken at `moment` as a world-frame waypoint for the follower."""
    target = action_target(action, moment.proprio["eef_pos"])
    base_pos, base_rot = env.base_pose
    return policy_waypoint(base_pos + base_rot @ target.pos, base_rot @ target.rot, target.gripper, previous)


def policy_waypoint(pos: np.ndarray, rot: np.ndarray, gripper: float, previous: Waypoint | None) -> Waypoint:
    """A policy's world-frame target (pos (3,) m, rot (3, 3), gripper +-1) as the follower drives it: default speed
    and tolerances, a straight line, the settle dwell only where the gripper command changes from `previous`'s."""
    gripper_before = previous.gripper if previous is not None else -1.0
    dwell = GRIPPER_SETTLE_STEPS if gripper != gripper_before else 0
    return Waypoint("policy", pos, rot, gripper, dwell=dwell)


# ----------------------------------------------------------------------------------------------- loops


def run_keysteps(env: WristEnv, pilot, setup: SensorSetup, seed: int, max_queries: int,
                 max_frames: int = DEFAULT_MAX_FRAMES, on_decision: DecisionHook | None = None,
                 requery_frames: int = 0) -> Rollout:
    """One keystep-mode episode (see the module doc). The follower starts each segment from the previous target,
    as the planner's follower does, so the planner pilot reproduces `run_demo` frame for frame.
    on_decision(frames run, decisions taken) runs after each decision has been driven (progress reporting).
    requery_frames > 0 (ours): while the arm drives to a target the pilot is asked again every that many control
    steps, with the events since the last keystep (what a dense keystep sample holds), and the arm turns toward the
    new target from where its reference is; max_queries counts the keysteps reached, not these re-asks."""
    episode = OnlineEpisode(env, setup, seed)
    plan_pos = planned_positions(env)
    pilot.begin(env, seed)
    start = env.eef_world
    rollout = Rollout(seed=int(seed), success=False, frames=0, queries=0)
    previous, t_keystep, keysteps = None, 0, 0
    with _ends_on_physics_error(rollout):
        while True:
            moment = episode.moment(t_keystep)
            rollout.moments.append(moment)
            rollout.success = bool(env.task.success(env))
            if rollout.success or keysteps >= max_queries or episode.frame + 1 >= max_frames:
                break
            waypoint = pilot.next_waypoint(moment, env, previous)
            rollout.queries += 1
            keysteps += 1
            if waypoint is None:
                break
            follower = WaypointFollower(*((previous.pos, previous.rot) if previous is not None else start),
                                        [waypoint], dt=FRAME_US / 1e6)
            since_asked = 0
            while not follower.done and episode.frame + 1 < max_frames:
                if requery_frames and since_asked == requery_frames:
                    again = episode.moment(moment.window_us[1])
                    rollout.moments.append(again)
                    rollout.success = bool(env.task.success(env))
                    if rollout.success:
                        break
                    waypoint = pilot.next_waypoint(again, env, previous) or waypoint
                    rollout.queries += 1
                    follower = WaypointFollower(reference[0], reference[1], [waypoint], dt=FRAME_US / 1e6)
                    since_asked = 0
                reference = follower.reference()
                episode.step(env.pose_action(*reference))
                follower.update(*env.eef_world)
                since_asked += 1
            if rollout.success:
                break
            previous, t_keystep = waypoint, moment.window_us[1]
            if on_decision is not None:
                on_decision(episode.frame, rollout.queries)
    rollout.frames, rollout.recording = episode.frame, episode
    rollout.plan_reached, rollout.plan_closest_mm = plan_progress(plan_pos, episode.positions)
    return rollout


def run_chunks(env: WristEnv, pilot, setup: SensorSetup, seed: int, window_intervals: int,
               max_frames: int = DEFAULT_MAX_FRAMES, on_decision: DecisionHook | None = None) -> Rollout:
    """One chunk-mode episode: every H steps the pilot's H pose targets (relative to the eef position at the
    decision) are applied one per control step; success is checked at every decision. on_decision as in
    run_keysteps."""
    episode = OnlineEpisode(env, setup, seed)
    plan_pos = planned_positions(env)
    pilot.begin(env, seed)
    rollout = Rollout(seed=int(seed), success=False, frames=0, queries=0)
    base_pos, base_rot = env.base_pose
    with _ends_on_physics_error(rollout):
        while True:
            moment = episode.moment(max(episode.frame - window_intervals, 0) * FRAME_US)
            rollout.moments.append(moment)
            rollout.success = bool(env.task.success(env))
            if rollout.success or episode.frame + 1 >= max_frames:
                break
            rollout.queries += 1
            for action in pilot.actions(moment):
                if episode.frame + 1 >= max_frames:
                    break
                target = action_target(action, moment.proprio["eef_pos"])
                episode.step(env.pose_action(base_pos + base_rot @ target.pos, base_rot @ target.rot,
                                             target.gripper))
            if on_decision is not None:
                on_decision(episode.frame, rollout.queries)
    rollout.frames, rollout.recording = episode.frame, episode
    rollout.plan_reached, rollout.plan_closest_mm = plan_progress(plan_pos, episode.positions)
    return rollout

"""`echo-eval collect`: a policy's own closed-loop episodes stored as a dataset, every decision relabelled with the
task's planner (DAgger's expert), so that training sees the frames and event windows the policy's own moves make.

Episodes run echo-eval's keystep loop (`run_keysteps`: the run's sensors and step budget, the flow noise seeded by
the episode seed; episode i uses `demo_seed(seed, i, 0)`). At decision d the planner's answer is the first waypoint
of the scene's scripted plan (computed once the scene settled) not yet done, taken back to a grasp or release whose
command the policy has not given yet. Which waypoints are done is the relabel rule (`RELABEL_RULES`):
"in-order", those the eef reached in order within 2 cm (echo-eval's `plan_progress`); "progress", in order too, but
a waypoint is also done once the eef came within 2 cm of the path leading on from it, and every waypoint the
scene's state shows done is (`Task.waypoints_done`: a panel being pushed needs no approach).

A stored episode holds the frames, state, actions and events as recorded, source "rollout". Its keysteps are the
decision frames: keystep 0 at frame 0 with the start pose, keystep d + 1 at decision d + 1's frame (the end of the
segment the policy drove) with the planner's answer at decision d as its target. So the keystep sample at decision
d (its frame, the events since decision d - 1) is labelled with what the planner names there, and a dense sample
between decisions with the answer at the decision before it. The keysteps end before the first decision with no
answer (the plan done) or whose segment is empty (the policy named where the arm already was). The planner through
this loop gives back `echo-data generate`'s episode (tests). `keep="failures"` stores only the episodes the policy
did not succeed in, so that training sees the planner's answers where the policy's own moves went wrong.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from echo_data.api import EchoDataset
from echo_data.sim import DEFAULT_MAX_FRAMES
from echo_data.sim.demo import demo_seed, keystep_arrays, state_arrays
from echo_data.sim.env import WristEnv
from echo_data.sim.geometry import mat_to_quat
from echo_data.sim.planner import GRIPPER_OPEN, Waypoint
from echo_data.sim.tasks import TASKS, make_task
from echo_data.store import DatasetWriter, Episode
from echo_model.policy.closed_loop import PolicyRun, open_run
from echo_model.policy.rollout import (MAX_KEYSTEP_QUERIES, PLAN_REACH_M, PolicyPilot, Rollout, plan_progress,
                                       run_keysteps)

SOURCE = "rollout"
KEPT_ROLLOUTS = ("all", "failures")  # which rollouts collect stores (--keep)


@dataclass(frozen=True)
class PlanPath:
    """A scene's scripted plan in the base frame: pos (K, 3) m its waypoints, ahead (K, 3) m the first point of the
    path after each (the next waypoint's first via point, or the next waypoint; the last waypoint's own), quat
    (K, 4) xyzw the waypoints' orientations."""

    plan: list[Waypoint]
    pos: np.ndarray
    ahead: np.ndarray
    quat: np.ndarray

    @classmethod
    def of(cls, env: WristEnv) -> PlanPath:
        plan = list(env.task.plan(env))
        ahead = [(w.via[0] if w.via else w.pos) for w in plan[1:]] + [plan[-1].pos]
        poses = [env.to_base(w.pos, w.rot) for w in plan]
        return cls(plan, np.array([pos for pos, _ in poses]),
                   np.array([env.to_base(np.asarray(p, float), np.eye(3))[0] for p in ahead]),
                   np.array([mat_to_quat(rot) for _, rot in poses]))


def segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (m) of each of points (T, 3) from the segment a-b (3,)."""
    ab = b - a
    t = np.clip((points - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def done_in_order(path: PlanPath, positions: np.ndarray, state_done: int) -> int:
    """"in-order": the waypoints the eef (positions (T, 3), base frame, m) reached in order within 2 cm; the
    scene's state is not asked."""
    return plan_progress(path.pos, positions)[0]


def done_by_progress(path: PlanPath, positions: np.ndarray, state_done: int) -> int:
    """"progress": in order, waypoint k is done at the first frame from waypoint k - 1's on where the eef is within
    2 cm of the segment from k to the path's next point; at least `state_done` (`Task.waypoints_done`)."""
    start = 0
    for k in range(len(path.pos)):
        within = np.flatnonzero(segment_distance(positions[start:], path.pos[k], path.ahead[k]) <= PLAN_REACH_M)
        if not len(within):
            return max(k, state_done)
        start += int(within[0])
    return len(path.pos)


RELABEL_RULES = {"in-order": done_in_order, "progress": done_by_progress}


def relabel_rule(name: str):
    """The done-waypoints function of a rule in `RELABEL_RULES`."""
    if name not in RELABEL_RULES:
        raise ValueError(f"--relabel: unknown rule {name!r}; choose from {', '.join(RELABEL_RULES)}")
    return RELABEL_RULES[name]


def planner_answer(plan: list[Waypoint], done: int, eef_pos: np.ndarray, start_pos: np.ndarray,
                   command: float) -> int | None:
    """Index of the waypoint the planner names next once the first `done` of `plan` are done, for an eef at
    `eef_pos` (3,) (the plan's first waypoint at `start_pos`, same frame, m) with gripper `command` (-1 open, +1
    closed) last given: waypoint `done`, unless the last one done holds the fingers otherwise: then the gripper
    change that set them so (a change in place is done by position alone). A change at the plan's first waypoint
    (the press tasks close the fingers before they move) is gone back to only while the eef is still there: it just
    sets the fingers, and every later waypoint carries the command. None: the plan is done."""
    if done and plan[done - 1].gripper != command:
        change = done - 1
        while change > 0 and plan[change - 1].gripper == plan[change].gripper:
            change -= 1
        if change > 0 or np.linalg.norm(eef_pos - start_pos) <= PLAN_REACH_M:
            done = change
    return done if done < len(plan) else None


class RelabellingPilot:
    """Drives with `pilot` and keeps, for every decision, the planner's answer there (`planner_answer` after the
    `rule`'s done waypoints) and the scene's plan as keystep targets in the base frame: targets[i] = (pos (3,),
    quat xyzw (4,), gripper)."""

    def __init__(self, pilot, rule: str = "progress"):
        self.pilot = pilot
        self.done = relabel_rule(rule)

    def begin(self, env: WristEnv, seed: int) -> None:
        self.pilot.begin(env, seed)
        self.path = PlanPath.of(env)
        self.targets = [(pos, quat, float(w.gripper))
                        for pos, quat, w in zip(self.path.pos, self.path.quat, self.path.plan)]
        self.answers: list[int | None] = []

    def next_waypoint(self, moment, env: WristEnv, previous: Waypoint | None) -> Waypoint | None:
        command = previous.gripper if previous is not None else GRIPPER_OPEN
        done = self.done(self.path, moment.positions, env.task.waypoints_done(env))
        self.answers.append(planner_answer(self.path.plan, done, moment.positions[-1], self.path.pos[0], command))
        return self.pilot.next_waypoint(moment, env, previous)


def relabelled_keysteps(rollout: Rollout, pilot: RelabellingPilot) -> list[tuple[int, np.ndarray, np.ndarray, float]]:
    """(frame, target pos (3,), target quat (4,), gripper command) per keystep of the stored episode (module doc)."""
    start = rollout.recording.states[0]
    keysteps = [(0, start["eef_pos"], start["eef_quat"], GRIPPER_OPEN)]
    frames = [m.frame for m in rollout.moments]
    for d, answer in enumerate(pilot.answers):
        if answer is None or d + 1 >= len(frames) or frames[d + 1] <= keysteps[-1][0]:
            break
        keysteps.append((frames[d + 1], *pilot.targets[answer]))
    return keysteps


def rollout_episode(rollout: Rollout, pilot: RelabellingPilot, episode: int, task: str, ev: float) -> Episode:
    """The format v1 episode of a finished rollout (no MuJoCo error) with the planner's keysteps."""
    rec = rollout.recording
    actions = rec.actions + [rec.actions[-1]]  # the last frame's command: the one it was reached with
    return Episode(
        episode=episode, task=task, instruction=make_task(task).instruction, ev=float(ev), seed=rollout.seed,
        success=rollout.success, rgb=rec.sensors.rgb, **state_arrays(rec.states),
        action=np.stack(actions).astype(np.float32), **keystep_arrays(relabelled_keysteps(rollout, pilot)),
        events=rec.sensors.events, source=SOURCE,
    )


def dataset_config(run: PolicyRun, task: str, ev: float, seed: int, rule: str, keep: str) -> dict:
    """The creation config of a rollout dataset (dataset.json): the run, the relabelling rule, which rollouts are
    kept and the sensors and simulator of the run's demonstrations of the task."""
    source = run.demonstrations(task)[0].meta["config"]
    setup = run.sensor_setup(task, ev)
    return {
        "source": SOURCE, "task": task, "instruction": make_task(task).instruction, "ev": float(ev), "seed": int(seed),
        "policy": {"run": str(run.path), "label": run.label, "noise_scale": run.noise_scale},
        "relabel": {"rule": rule, "answer": "the scripted plan's first waypoint not done, by the rule "
                                              "(echo_model.policy.relabel)"},
        "keep": keep,
        "sim": source.get("sim", {}),
        "sensor": {"event_preset": setup.event_preset, "event": asdict(setup.event), "camera": asdict(setup.camera),
                   "sampling": setup.sampling, "sampler": asdict(setup.sampler)},
    }


def collect_dir(out: Path, task: str, ev: float) -> Path:
    """<out>/<task>_ev<ev>, e.g. rollouts/laptop_ev-4: one dataset per task and EV, like `echo-data generate`."""
    return Path(out) / f"{task}_ev{float(ev):g}"


@dataclass
class CollectSummary:
    """Counts of one collect run; `str()` is its one-line summary."""

    out: Path
    stored: int = 0
    skipped: int = 0
    successes: int = 0
    successes_dropped: int = 0  # rolled out but not stored (keep="failures")
    keysteps: int = 0
    physics_errors: int = 0
    off_plan_mm: list[float] = field(default_factory=list)  # per relabelled keystep (_segment_end_off_plan_mm)
    empty: list[str] = field(default_factory=list)  # datasets left with no episode (every rollout kept out)
    seconds: float = 0.0

    def __str__(self) -> str:
        off = (f", segments ending a median {np.median(self.off_plan_mm):.0f} mm from the planner's targets"
               if self.off_plan_mm else "")
        errors = f", {self.physics_errors} stopped by MuJoCo (not stored)" if self.physics_errors else ""
        dropped = f" ({self.successes_dropped} not stored: --keep failures)" if self.successes_dropped else ""
        empty = f"; no episode in {', '.join(self.empty)} (leave them out of training)" if self.empty else ""
        return (f"collected {self.stored} rollouts ({self.skipped} already there{errors}): {self.successes} "
                f"successes{dropped}, {self.keysteps} relabelled keysteps{off}, in {self.seconds:.0f} s -> "
                f"{self.out}{empty}")


def collect(run_path: Path, tasks: tuple[str, ...], evs: tuple[float, ...], episodes: int, seed: int, out: Path,
            device: str = "cpu", data: list[Path] | None = None, noise_scale: float = 1.0,
            max_frames: int = DEFAULT_MAX_FRAMES, rule: str = "progress", keep: str = "all",
            progress: bool = True) -> CollectSummary:
    """Roll out the run's keystep policy `episodes` times per task and EV and store the relabelled episodes in
    `collect_dir(out, task, ev)`, labelled by the relabel `rule` (module doc); `keep` "failures" stores only the
    episodes that did not succeed. Episodes already stored are skipped, so a rerun resumes (successes that were not
    kept are rolled out again). The step budget is echo-eval's (1.5 x the run's longest demonstration of the task;
    `max_frames` without one)."""
    started = time.perf_counter()
    unknown = [t for t in tasks if t not in TASKS]
    if not tasks or unknown:
        raise ValueError(f"--task: unknown task(s) {', '.join(unknown) or '(none given)'}; choose from "
                         f"{', '.join(TASKS)}")
    if episodes < 1 or noise_scale < 0 or max_frames < 2:
        raise ValueError(f"--episodes must be >= 1, --noise-scale >= 0 and --max-frames >= 2, got {episodes}, "
                         f"{noise_scale} and {max_frames}")
    relabel_rule(rule)
    if keep not in KEPT_ROLLOUTS:
        raise ValueError(f"--keep: unknown choice {keep!r}; choose from {', '.join(KEPT_ROLLOUTS)}")
    run = open_run(run_path, device, data, noise_scale=noise_scale)
    if run.model.config.mode != "keystep":
        raise ValueError(f"{run_path}: collect relabels keystep decisions; this run acts in chunk mode")
    summary = CollectSummary(Path(out))
    writers, todo = {}, []
    for task in tasks:
        for ev in evs:
            writer = writers[(task, ev)] = DatasetWriter(collect_dir(out, task, ev),
                                                         dataset_config(run, task, ev, seed, rule, keep),
                                                         rgb_size=run.rgb_size, event_size=run.rgb_size)
            pending = set(writer.pending(list(range(episodes))))
            summary.skipped += episodes - len(pending)
            todo += [(task, ev, i) for i in range(episodes) if i in pending]
    envs: dict[str, WristEnv] = {}
    try:
        for task, ev, i in tqdm(todo, desc="echo-eval collect", unit="episode", disable=not progress):
            if task not in envs:
                envs[task] = WristEnv(make_task(task), resolution=run.rgb_size[0])
            env = envs[task]
            pilot = RelabellingPilot(PolicyPilot(run.model, env.task.instruction, run.model.action_mean.device,
                                                 run.noise_scale), rule)
            rollout = run_keysteps(env, pilot, run.sensor_setup(task, ev), demo_seed(seed, i, 0),
                                   MAX_KEYSTEP_QUERIES, run.step_budget(task, max_frames))
            if rollout.physics_error:
                summary.physics_errors += 1
                continue
            summary.successes += int(rollout.success)
            if rollout.success and keep == "failures":
                summary.successes_dropped += 1
                continue
            ep = rollout_episode(rollout, pilot, i, task, ev)
            writers[(task, ev)].write_shard([ep])
            summary.stored += 1
            summary.keysteps += ep.num_keysteps - 1
            summary.off_plan_mm += _segment_end_off_plan_mm(ep)
    finally:
        for env in envs.values():
            env.close()
    for writer in writers.values():
        writer.finish()
        if not EchoDataset(writer.root).episode_ids:
            summary.empty.append(writer.root.name)
    summary.seconds = time.perf_counter() - started
    return summary


def _segment_end_off_plan_mm(ep: Episode) -> list[float]:
    """Per relabelled keystep: how far (mm) from the planner's target the arm ended the segment the policy drove."""
    return [float(np.linalg.norm(ep.eef_pos[f] - ep.keystep_target_pos[k])) * 1000
            for k, f in enumerate(ep.keystep_frame[1:].tolist(), start=1)]

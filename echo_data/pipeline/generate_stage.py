"""The `generate` stage: scripted robosuite demonstrations with wrist RGB and events, written as format v1 shards.

Episode e is recorded from a seed derived from (--seed, e, attempt); a failed scripted demo is retried with the next
attempt's seed and counted, never stored. One episode per shard, so a rerun resumes by skipping finished shards, and
`--num-shards K --shard-index i` runs a deterministic slice of the episode range on each of many machines.
"""
from __future__ import annotations

import multiprocessing
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm import tqdm

from echo_data.pipeline.sharing import Split
from echo_data.pipeline.workers import WorkerDied, run_tasks, tell_parent
from echo_data.sensors.wrist import SensorSetup, WristSensors
from echo_data.sim.demo import DEFAULT_MAX_FRAMES, Demo, demo_seed, run_demo
from echo_data.sim.env import CONTROL_HZ, MAX_RESOLUTION, MIN_RESOLUTION, SUBSTEP_US, WRIST_CAMERA, WristEnv
from echo_data.sim.tasks import TASKS, make_task
from echo_data.store import DatasetError, DatasetWriter, Episode
from echo_data.store.claims import sweep_free_claims
from echo_data.store.tempnames import sweep_dataset_temps

DEFAULT_EPISODES = 5
MAX_ATTEMPTS = 10
DEFAULT_RESOLUTION = 128


@dataclass(frozen=True)
class GenerateConfig:
    """What a dataset is made of. Everything here except `episodes` goes into dataset.json, so a rerun with other
    settings into the same directory is refused instead of mixing data; `episodes` may grow between runs.
    A demo still short of its last keystep after `max_frames` frames counts as failed."""

    task: str
    episodes: int = DEFAULT_EPISODES
    seed: int = 0
    resolution: int = DEFAULT_RESOLUTION
    sensors: SensorSetup = field(default_factory=SensorSetup)
    max_attempts: int = MAX_ATTEMPTS
    max_frames: int = DEFAULT_MAX_FRAMES

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"--task: unknown task {self.task!r}; choose one of {', '.join(TASKS)}")
        if not MIN_RESOLUTION <= self.resolution <= MAX_RESOLUTION:
            raise ValueError(f"--resolution must be between {MIN_RESOLUTION} and {MAX_RESOLUTION} pixels, "
                             f"got {self.resolution}")
        if self.episodes < 1:
            raise ValueError(f"--episodes must be at least 1, got {self.episodes}")
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts must be at least 1, got {self.max_attempts}")
        if self.max_frames < 2:
            raise ValueError(f"max_frames must be at least 2, got {self.max_frames}")

    def dataset_config(self) -> dict:
        """The creation config recorded in dataset.json."""
        task = make_task(self.task)
        s = self.sensors
        return {
            "source": "sim",
            "task": self.task,
            "instruction": task.instruction,
            "ev": float(s.ev),
            "seed": int(self.seed),
            "sim": {
                "simulator": "robosuite 1.5 / mujoco", "robot": "Panda", "camera": WRIST_CAMERA,
                "resolution": self.resolution, "control_hz": CONTROL_HZ, "substep_us": SUBSTEP_US,
                "controller": "OSC_POSE, absolute eef targets in the robot base frame",
                "max_attempts": self.max_attempts, "max_frames": self.max_frames,
                "ranges": {name: asdict(r) for name, r in task.ranges.items()},
            },
            "sensor": {"event_preset": s.event_preset, "event": asdict(s.event), "camera": asdict(s.camera),
                       "sampling": s.sampling, "sampler": asdict(s.sampler)},
        }


def default_out(task: str, ev: float) -> Path:
    """data/<task>_ev<ev>, e.g. data/umbrella_ev-4."""
    return Path("data") / f"{task}_ev{float(ev):g}"


@dataclass(frozen=True)
class ScaleOut:
    """How a run is spread: `workers` local processes; machine `shard_index` of `num_shards` (a SLURM array task,
    a Ray actor) records its contiguous slice of the episode range, all machines writing into one dataset."""

    workers: int = 1
    num_shards: int = 1
    shard_index: int = 0

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ValueError(f"--workers must be at least 1, got {self.workers}")
        Split(self.num_shards, self.shard_index)  # checks the split flags

    def episodes(self, num_episodes: int) -> list[int]:
        """This machine's episode ids."""
        return list(range(*Split(self.num_shards, self.shard_index).bounds(num_episodes)))


@dataclass(frozen=True)
class EpisodeOutcome:
    """What recording one episode id gave: `attempts` scripted demos were run, the last one succeeded unless
    `stored` is False (every attempt failed)."""

    episode: int
    attempts: int
    stored: bool
    frames: int = 0
    events: int = 0
    samples: int = 0
    claimed_elsewhere: bool = False  # another run holds the episode's shard: nothing was recorded
    done_elsewhere: bool = False  # another run stored it meanwhile


# (frames, renders, events) recorded since the last report, in any attempt
ProgressReport = Callable[[int, int, int], None]
PROGRESS_EVERY_FRAMES = 20


class _Reporting:
    """A SubframeSink passing everything to `sensors` and reporting its progress every PROGRESS_EVERY_FRAMES frames."""

    def __init__(self, sensors: WristSensors, report: ProgressReport):
        self.sensors, self.report = sensors, report
        self._reported = (0, 0, 0)

    def wants(self, t_us: int) -> bool:
        return self.sensors.wants(t_us)

    def sample(self, image: np.ndarray, t_us: int, is_frame: bool) -> None:
        self.sensors.sample(image, t_us, is_frame)
        if is_frame and len(self.sensors.frames) % PROGRESS_EVERY_FRAMES == 0:
            self.flush()

    def flush(self) -> None:
        now = (len(self.sensors.frames), self.sensors.num_samples, self.sensors.num_events)
        self.report(*(a - b for a, b in zip(now, self._reported)))
        self._reported = now


class EpisodeRecorder:
    """Records episodes of one task in this process (one robosuite environment, reused across episodes)."""

    def __init__(self, config: GenerateConfig, report: ProgressReport | None = None):
        self.config = config
        self.env = WristEnv(make_task(config.task), resolution=config.resolution)
        self.report = report

    def record(self, episode: int) -> tuple[Episode | None, EpisodeOutcome]:
        """Run attempts until a scripted demo succeeds; (None, outcome) if all `max_attempts` failed."""
        cfg = self.config
        for attempt in range(cfg.max_attempts):
            seed = demo_seed(cfg.seed, episode, attempt)
            sensors = WristSensors(cfg.sensors, cfg.resolution, SUBSTEP_US, seed)
            sink = sensors if self.report is None else _Reporting(sensors, self.report)
            demo = run_demo(self.env, seed, sink, max_frames=cfg.max_frames, target_share=False)
            if sink is not sensors:
                sink.flush()
            if demo.success:
                ep = _episode(demo, sensors, episode, self.env.task.instruction, cfg.sensors.ev, attempt + 1)
                return ep, EpisodeOutcome(episode, attempt + 1, True, ep.num_frames, len(ep.events), sensors.num_samples)
        return None, EpisodeOutcome(episode, cfg.max_attempts, False)


def _episode(demo: Demo, sensors: WristSensors, episode: int, instruction: str, ev: float, attempts: int) -> Episode:
    return Episode(
        episode=episode, task=demo.task, instruction=instruction, ev=float(ev), seed=demo.seed, success=True,
        t_us=demo.t_us, rgb=sensors.rgb, eef_pos=demo.eef_pos, eef_quat=demo.eef_quat, gripper=demo.gripper,
        joints=demo.joints, action=demo.action, keystep_frame=demo.keystep_frame,
        keystep_target_pos=demo.keystep_target_pos, keystep_target_quat=demo.keystep_target_quat,
        keystep_gripper=demo.keystep_gripper, events=sensors.events, attempts=attempts, source="sim",
    )


def _open_writer(config: GenerateConfig, out: Path) -> DatasetWriter:
    r = config.resolution
    return DatasetWriter(out, config.dataset_config(), rgb_size=(r, r), event_size=(r, r), episodes_per_shard=1)


class _Worker:
    """Per-process state of a generate run: the recorder and the writer (each worker writes its own shards)."""

    recorder: EpisodeRecorder | None = None
    writer: DatasetWriter | None = None


def _init_worker(config: GenerateConfig, out: Path, report: ProgressReport | None = None) -> None:
    _Worker.recorder = EpisodeRecorder(config, report)
    _Worker.writer = _open_writer(config, out)


def _record_and_write(task: tuple[int, bool]) -> EpisodeOutcome:
    """Record and store one episode while holding its shard's claim; (episode, wait): wait for another run's claim
    instead of passing the episode over."""
    episode, wait = task
    with _Worker.writer.claim(episode, wait) as mine:
        if not mine:
            return EpisodeOutcome(episode, 0, False, claimed_elsewhere=True)
        if not _Worker.writer.pending([episode]):
            return EpisodeOutcome(episode, 0, False, done_elsewhere=True)
        ep, outcome = _Worker.recorder.record(episode)
        if ep is not None:
            _Worker.writer.write_shard([ep])
        return outcome


@dataclass
class GenerateSummary:
    """Counts of one generate run; `str()` is its one-line summary."""

    out: Path
    stored: int = 0
    skipped: int = 0
    failed_attempts: int = 0
    frames: int = 0
    events: int = 0
    samples: int = 0
    seconds: float = 0.0
    unrecorded: list[int] = field(default_factory=list)
    elsewhere: int = 0
    died: list[WorkerDied] = field(default_factory=list)

    def add(self, o: EpisodeOutcome) -> None:
        if o.done_elsewhere:
            self.elsewhere += 1
        elif o.stored:
            self.stored += 1
            self.failed_attempts += o.attempts - 1
            self.frames += o.frames
            self.events += o.events
            self.samples += o.samples
        else:
            self.failed_attempts += o.attempts
            self.unrecorded.append(o.episode)

    def __str__(self) -> str:
        skipped = f", {self.skipped} already there" if self.skipped else ""
        skipped += f", {self.elsewhere} by another run" if self.elsewhere else ""
        return (f"generated {self.stored} episode{'' if self.stored == 1 else 's'}{skipped} "
                f"({self.failed_attempts} failed attempts retried), "
                f"{self.frames} frames, {self.events} events from {self.samples} renders in {self.seconds:.1f} s "
                f"-> {self.out}")


def generate(config: GenerateConfig, out: Path, scale: ScaleOut = ScaleOut(), progress: bool = True) -> GenerateSummary:
    """Record the episodes of this machine's slice that are not on disk yet, `scale.workers` processes in parallel."""
    out = Path(out)
    wanted = scale.episodes(config.episodes)
    writer = _open_writer(config, out)
    todo = writer.pending(wanted)
    summary = GenerateSummary(out=out, skipped=len(wanted) - len(todo))
    start = time.perf_counter()
    bar = tqdm(total=len(todo), desc=f"generate {config.task}", unit="ep", disable=not progress or not todo)
    frames = tqdm(desc="  frames simulated", unit="frame", disable=not progress or not todo, position=1)
    done = [0, 0]  # renders, events

    def report(n_frames: int, renders: int, events: int) -> None:
        done[0] += renders
        done[1] += events
        frames.set_postfix(renders=done[0], events=done[1], refresh=False)
        frames.update(n_frames)

    try:
        later = []  # episodes another run was recording: waited for at the end, recorded if it died first
        for wait, episodes in ((False, todo), (True, later)):
            for episode, outcome in _run(config, out, [(e, wait) for e in episodes], scale.workers, report):
                if isinstance(outcome, WorkerDied):
                    summary.died.append(outcome)
                elif outcome.claimed_elsewhere:
                    later.append(episode)
                    continue
                else:
                    summary.add(outcome)
                bar.set_postfix(failed=summary.failed_attempts, events=summary.events, refresh=False)
                bar.update(1)
    finally:
        frames.close()
        bar.close()
        summary.seconds = time.perf_counter() - start
        sweep_dataset_temps(out)  # temps and claims of workers stopped mid-write (Ctrl-C)
        sweep_free_claims(out)
        writer.finish()
    if summary.died:
        first = summary.died[0]
        others = f" (and {len(summary.died) - 1} more episodes the same way)" if len(summary.died) > 1 else ""
        raise DatasetError(out, f"episode {first.task[0]}: its worker process died before storing it ({first.how()})"
                                f"{others}; {summary}",
                           "the other episodes are stored; rerun the same command to record the rest, with fewer "
                           "--workers if memory ran out")
    if summary.unrecorded:
        raise DatasetError(out, f"episodes {summary.unrecorded} failed all {config.max_attempts} scripted attempts "
                                f"({summary})", "the other episodes are stored; rerun with another --seed")
    return summary


def _run(config: GenerateConfig, out: Path, todo: list[tuple[int, bool]], workers: int, report: ProgressReport):
    """(episode, EpisodeOutcome or WorkerDied) for each task, in this process or `workers` worker processes (their
    progress comes back through their pipes, as it happens)."""
    if not todo:
        return
    if workers == 1 or len(todo) == 1:
        _init_worker(config, out, report)
        for task in todo:
            yield task[0], _record_and_write(task)
        return
    # spawn: every worker opens its own MuJoCo/EGL context; forked GL state is not safe to share.
    ctx = multiprocessing.get_context("spawn")
    for task, outcome in run_tasks(ctx, min(workers, len(todo)), _init_worker, (config, out, _to_parent),
                                   _record_and_write, todo, on_note=lambda counts: report(*counts)):
        yield task[0], outcome


def _to_parent(frames: int, renders: int, events: int) -> None:
    """A worker's ProgressReport: the counts go to the parent through the worker's pipe."""
    tell_parent((frames, renders, events))

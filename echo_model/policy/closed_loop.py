"""`echo-eval run`: closed-loop success rates of policy runs, shaped like the paper's Table I.

Rows are the runs (each a Table I variant) plus two reference rows: the scripted planner through the same loop (the
sanity row: what the controller can do on these seeds) and the first run's mean action (the trivial baseline).
Columns are task x EV (N = 0, D = -4 when those are evaluated), plus the mean over tasks per EV with a 95% interval,
and every row's mean is compared with the first row's on the same seeds (echo_model.policy.success_table).

Episodes are seeded from `--seed`: episode i uses `demo_seed(seed, i, 0)`, the rule `echo-data generate` uses, so
seeds are held out from training by choosing another `--seed` than the datasets'; a seed that a run trained on is
refused. The sensors are set up from the run's training demonstrations (event preset, camera, sampler) with the
evaluated EV. Every finished episode is appended to the log (`<out>.jsonl` unless another is named) at once; a rerun
skips what is there, and the tables (`<out>` Markdown, `<out>.csv`) and the contact sheet (`<out>.png`) are written
from it. Each log line also says how far along the task's scripted plan the episode got ("plan_reached" waypoints
within 2 cm, in order, and "plan_closest_mm" per waypoint up to the first missed: echo_model.policy.rollout's
`plan_progress`). An episode that MuJoCo stopped with a fatal error is a failure; its log line keeps the message
("physics_error") and the summary counts them. Tables of other rows or tasks (the ablations beside Table I, say)
can be drawn from the same log.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from echo_data.api import EchoDataset
from echo_data.sensors import AdaptiveSampler, CameraConfig, EventConfig
from echo_data.sensors.wrist import SensorSetup
from echo_data.sim.demo import demo_seed
from echo_data.sim.env import WristEnv
from echo_data.sim.tasks import make_task
from echo_data.store import DatasetError
from echo_data.viz import decision_sheet, write_png
from echo_model.policy.eval_config import EvalConfig
from echo_model.policy.rollout import (MAX_KEYSTEP_QUERIES, MeanActionPilot, PlannerPilot, PolicyPilot, Rollout,
                                       run_chunks, run_keysteps)
from echo_model.policy.saved import COMMAND, RUN_KIND, load_policy
from echo_model.policy.success_table import Row, markdown_table, write_csv
from echo_model.training.run_dir import read_record, resolve_datasets, run_identity

PLANNER_ROW = "scripted planner"
MEAN_ROW = "mean action"
BUDGET_MARGIN = 1.5  # step budget: this many times the task's longest training demo


@dataclass
class PolicyRun:
    """A trained run as the evaluation needs it."""

    path: Path
    label: str
    model: object
    rgb_size: tuple[int, int]
    datasets: list[EchoDataset]
    recipe: str  # its run identity without the training seed, and its step: equal for replicas of a recipe
    noise_scale: float = 1.0  # the flow noise of its policy rows (rollout.PolicyPilot)

    @property
    def training_seeds(self) -> set[int]:
        return {int(s) for ds in self.datasets for s in ds.episodes.column("seed").to_pylist()}

    def demonstrations(self, task: str) -> list[EchoDataset]:
        """The run's datasets other than stored rollouts (echo_model.policy.relabel), those of `task` if any."""
        demos = [ds for ds in self.datasets if ds.meta["config"].get("source") != "rollout"] or self.datasets
        return [ds for ds in demos if ds.meta["config"].get("task") == task] or demos

    def sensor_setup(self, task: str, ev: float) -> SensorSetup:
        """The sensors of the run's demonstrations of `task` (else of its first dataset), at exposure `ev`; the
        default event preset for data that records no simulated sensors (synthetic or imported recordings)."""
        sensor = self.demonstrations(task)[0].meta["config"].get("sensor")
        if sensor is None:
            return SensorSetup.from_preset(ev, "default")
        return SensorSetup(ev=float(ev), event_preset=sensor["event_preset"], event=EventConfig(**sensor["event"]),
                           camera=CameraConfig(**sensor["camera"]), sampling=sensor.get("sampling", "esim"),
                           sampler=AdaptiveSampler(**sensor["sampler"]))

    def step_budget(self, task: str, default: int) -> int:
        """BUDGET_MARGIN x the longest demonstration of `task` (rollouts, which run to the budget, not counted)."""
        frames = [int(n) for ds in self.demonstrations(task) if ds.meta["config"].get("task") == task
                  for n in ds.episodes.column("num_frames").to_pylist()]
        return math.ceil(BUDGET_MARGIN * max(frames)) if frames else default


def open_run(path: Path, device: str, data: list[Path] | None = None, requery_frames: int = 0,
             noise_scale: float = 1.0) -> PolicyRun:
    """Load a policy run directory: its checkpoint and its training datasets, where run.json says (relative to the
    run) or, when they moved, among the directories `data` (matched by fingerprint). A keystep run evaluated with
    `requery_frames`, or any run with a `noise_scale` other than 1, is labelled with it, so its episodes are logged
    apart from the default ones."""
    record = read_record(path, RUN_KIND, COMMAND)
    model, step = load_policy(path, device)
    datasets = [EchoDataset(root) for root in resolve_datasets(path, record, data)]
    requery = requery_frames if model.config.mode == "keystep" else 0
    if requery and model.config.dense_last_segment:
        raise ValueError(f"--requery-frames: {path} trained with --dense-last-segment, whose samples between keysteps "
                         f"hold the last whole segment's events, not those a re-ask would see; evaluate it without "
                         f"--requery-frames")
    asked = f", asked every {requery} steps" if requery else ""
    noise = f", noise x{noise_scale:g}" if noise_scale != 1.0 else ""
    label = f"{Path(path).name} ({model.config.variant.name}, step {step}{asked}{noise})"
    identity = run_identity(record, type(model.config), ignore=("seed",))
    recipe = json.dumps({**identity, "step": step, "requery_frames": requery, "noise_scale": noise_scale},
                        sort_keys=True)
    return PolicyRun(Path(path), label, model, tuple(record["data"]["rgb_size"]), datasets, recipe, noise_scale)


def table_rows(runs: list[PolicyRun], pool_seeds: bool) -> list[Row]:
    """One row per run; with `pool_seeds` one row per recipe, holding its runs in the order given (named after the
    first, with "x k" for k runs)."""
    if not pool_seeds:
        return [Row(r.label, (r.label,)) for r in runs]
    groups: dict[str, list[str]] = {}
    for run in runs:
        groups.setdefault(run.recipe, []).append(run.label)
    return [Row(labels[0] if len(labels) == 1 else f"{labels[0]} x {len(labels)}", tuple(labels))
            for labels in groups.values()]


def eval_seeds(config: EvalConfig) -> list[int]:
    return [demo_seed(config.seed, i, 0) for i in range(config.episodes)]


def _rollout(run: PolicyRun, kind: str, env: WristEnv, task: str, ev: float, seed: int, budget: int,
             on_decision, requery_frames: int = 0) -> Rollout:
    """One episode of a row: kind "policy" (the run's policy), "planner" or "mean" (the run's mean action).
    requery_frames: re-asks within a segment, for the policy rows (the planner's plan is one waypoint per ask)."""
    cfg = run.model.config
    setup = run.sensor_setup(task, ev)
    if kind == "planner":
        return run_keysteps(env, PlannerPilot(), setup, seed, max_queries=10**6, max_frames=budget,
                            on_decision=on_decision)
    if kind == "mean":
        pilot = MeanActionPilot(run.model.action_mean.cpu().numpy(), cfg.horizon)
    else:
        pilot = PolicyPilot(run.model, make_task(task).instruction, run.model.action_mean.device, run.noise_scale)
    if cfg.mode == "chunk":
        return run_chunks(env, pilot, setup, seed, cfg.chunk_event_intervals, max_frames=budget,
                          on_decision=on_decision)
    return run_keysteps(env, pilot, setup, seed, max_queries=MAX_KEYSTEP_QUERIES, max_frames=budget,
                        on_decision=on_decision, requery_frames=requery_frames if kind == "policy" else 0)


@dataclass
class EvalSummary:
    out: Path
    rows: int
    cells: int
    episodes: int
    new: int
    seconds: float
    physics_errors: int = 0  # of the new episodes

    def __str__(self) -> str:
        errors = (f"; {self.physics_errors} ended by a MuJoCo error (failures, \"physics_error\" in the log)"
                  if self.physics_errors else "")
        return (f"evaluated {self.rows} rows x {self.cells} task/EV cells, {self.episodes} episodes ({self.new} new"
                f"{errors}) in {self.seconds:.0f} s -> {self.out}, {self.out.with_suffix('.csv')}")


def evaluate(run_paths: list[Path], config: EvalConfig, out: Path, device: str = "cpu",
             progress: bool = True, data: list[Path] | None = None, rollouts: bool = True,
             log: Path | None = None) -> EvalSummary:
    """Roll out every row on every task x EV cell (see the module doc) and write the tables and contact sheet.
    data: where the runs' datasets are now, when they moved since training (matched by fingerprint).
    rollouts=False runs nothing and writes the tables from the episodes in the log (a row evaluated on some of the
    tasks by an earlier call then shows those only). log: the episode log (default `out` with suffix .jsonl).
    config.pool_seeds: runs of one recipe that differ only in the training seed make one row of the tables (each
    run still rolls out and logs its own episodes).

    The progress bar counts control frames against the step budgets of the episodes still to run and moves at
    every decision, so its time left is an upper bound that tightens as episodes succeed early."""
    started = time.perf_counter()
    out = Path(out)
    if out.suffix.lower() != ".md":
        raise ValueError(f"--out {out}: name the Markdown table, e.g. results.md (.csv, .jsonl, .png go beside it)")
    runs = [open_run(p, device, data, config.requery_frames, config.noise_scale) for p in run_paths]
    labels = [r.label for r in runs]
    if len(set(labels)) != len(labels):
        raise ValueError(f"a run is given twice: {', '.join(str(p) for p in run_paths)}")
    seeds = eval_seeds(config)
    for run in runs:
        overlap = run.training_seeds.intersection(seeds)
        if overlap:
            raise DatasetError(run.path, f"{len(overlap)} evaluation seed(s) of --seed {config.seed} were training "
                                         f"episodes", "pass another --seed")
    rows = [(r.label, "policy", r) for r in runs]
    if config.baselines:
        rows += [(PLANNER_ROW, "planner", runs[0]), (f"{MEAN_ROW} ({runs[0].path.name})", "mean", runs[0])]
    table = table_rows(runs, config.pool_seeds) + [Row(label, (label,)) for label, _, _ in rows[len(runs):]]
    log_path = Path(log) if log is not None else out.with_suffix(".jsonl")
    done = read_log(log_path, seeds)
    out.parent.mkdir(parents=True, exist_ok=True)
    todo = [(label, kind, run, task, float(ev), i) for task in config.tasks for label, kind, run in rows
            for ev in config.evs for i in range(config.episodes) if (label, task, float(ev), i) not in done]
    if not rollouts:
        todo = []
    budgets = [run.step_budget(task, config.max_frames) for _, _, run, task, _, _ in todo]
    bar = tqdm(total=sum(budgets), desc="echo-eval", unit="frame", disable=not progress or not todo)
    sheet_key = (rows[0][0], config.tasks[0], float(config.evs[0]), 0)
    envs: dict[tuple[str, int], WristEnv] = {}
    physics_errors = 0
    try:
        with open(log_path, "a") as log:
            for n, ((label, kind, run, task, ev, i), budget) in enumerate(zip(todo, budgets)):
                resolution = run.rgb_size[0]
                env = envs.get((task, resolution))
                if env is None:
                    env = envs[(task, resolution)] = WristEnv(make_task(task), resolution=resolution)
                shown = [0]

                def on_decision(frames: int, decisions: int) -> None:
                    bar.update(frames - shown[0])
                    shown[0] = frames
                    bar.set_postfix(episode=f"{n + 1}/{len(todo)}", decision=decisions, row=label[:24], task=task,
                                    ev=f"{ev:g}")

                on_decision(0, 0)
                rollout = _rollout(run, kind, env, task, ev, seeds[i], budget, on_decision, config.requery_frames)
                line = {"row": label, "task": task, "ev": ev, "episode": i, "seed": rollout.seed,
                        "success": rollout.success, "frames": rollout.frames, "queries": rollout.queries,
                        "plan_reached": rollout.plan_reached, "plan_closest_mm": rollout.plan_closest_mm}
                if rollout.physics_error:
                    line["physics_error"] = rollout.physics_error
                    physics_errors += 1
                    bar.write(f"{label} | {task} EV {ev:g} | episode {i}: MuJoCo stopped it at frame {rollout.frames} "
                              f"({rollout.physics_error}); counted as a failure")
                log.write(json.dumps(line) + "\n")
                log.flush()
                done[(label, task, ev, i)] = line
                if (label, task, ev, i) == sheet_key:
                    write_png(rollout_sheet(rollout, f"{label} | {task} EV {ev:g} | seed {rollout.seed}"),
                              out.with_suffix(".png"))
                bar.update(budget - shown[0])  # the rest of this episode's budget
    finally:
        bar.close()
        for env in envs.values():
            env.close()
    write_tables(done, table, config, out)
    total = len(rows) * len(config.tasks) * len(config.evs) * config.episodes
    return EvalSummary(out, len(rows), len(config.tasks) * len(config.evs), total, len(todo),
                       time.perf_counter() - started, physics_errors)


def write_tables(done: dict[tuple, dict], rows: list[Row], config: EvalConfig, out: Path) -> str:
    """Write the Markdown table `out` and the CSV beside it for `rows` from the logged episodes `done`; returns the
    Markdown."""
    text = markdown_table(done, rows, config)
    out.write_text(text + "\n")
    write_csv(done, rows, config, out.with_suffix(".csv"))
    return text


def read_log(path: Path, seeds: list[int]) -> dict[tuple, dict]:
    """Finished episodes by (row, task, ev, episode) whose seed is `seeds[episode]` (a log written with another
    --seed holds other episodes under the same indices); a last line cut short by a crash is ignored."""
    done = {}
    if path.is_file():
        for ln in path.read_text().splitlines():
            try:
                r = json.loads(ln)
                key = (r["row"], r["task"], float(r["ev"]), int(r["episode"]))
            except (json.JSONDecodeError, KeyError):
                continue
            if key[3] < len(seeds) and r.get("seed") == seeds[key[3]]:
                done[key] = r
    return done


def rollout_sheet(rollout: Rollout, title: str, scale: int = 3) -> np.ndarray:
    """The episode's sheet (echo_data.viz.decision_sheet): per decision, its RGB frame beside its window's events."""
    decisions = [(m.rgb, m.events, [f"decision {i}, frame {m.frame}", f"d{i} f{m.frame}"])
                 for i, m in enumerate(rollout.moments)]
    outcome = "success" if rollout.success else "failure"
    return decision_sheet(decisions, [f"{title} | {outcome}", f"{outcome} | {title}"], rollout.moments[0].rgb.shape[:2],
                          scale)

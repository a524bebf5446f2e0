"""Closed-loop rollouts: the online sensors match `echo-data generate`, pilots, budgets, `echo-eval run`."""
import csv
import json
from dataclasses import replace

import mujoco
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from cli.evaluate import app
from echo_data.events import voxelize
from echo_data.sim.demo import demo_seed
from echo_data.sensors.wrist import SensorSetup, WristSensors
from echo_data.sim.demo import run_demo
from echo_data.sim.env import FRAME_US, SUBSTEP_US, SUBSTEPS, WristEnv
from echo_data.sim.planner import Waypoint
from echo_data.sim.tasks import make_task
from echo_data.store import DatasetError, DatasetWriter, EventArrays
from echo_data.store.synthetic import synthetic_episode
from echo_model.training.config import TrainConfig
from echo_model.policy.closed_loop import EvalConfig, eval_seeds, evaluate
from echo_model.policy.model import EchoPolicy
from echo_model.policy.conventions import pose_action
from echo_model.policy.rollout import (MeanActionPilot, Moment, PlannerPilot, PolicyPilot, event_volume, plan_progress,
                                      run_chunks, run_keysteps, waypoint_from_action)
from echo_model.policy.trainer import train_policy
from tests.echo_model.policy.test_model import small_config

pytestmark = pytest.mark.usefixtures("one_torch_thread")

RES = 32
SEED = 7


@pytest.fixture(scope="module")
def env():
    e = WristEnv(make_task("laptop"), resolution=RES)
    yield e
    e.close()


def test_planner_through_the_loop_reproduces_generate(env):
    setup = SensorSetup.from_preset(-4.0, "default")
    sink = WristSensors(setup, RES, SUBSTEP_US, SEED)
    demo = run_demo(env, SEED, sink, max_frames=36)
    rollout = run_keysteps(env, PlannerPilot(), setup, SEED, max_queries=100, max_frames=36)
    keystep_frames = [m.frame for m in rollout.moments]
    assert keystep_frames[: len(demo.keystep_frame)] == demo.keystep_frame.tolist() and len(demo.keystep_frame) >= 3
    events = sink.events
    for k, m in enumerate(rollout.moments[: len(demo.keystep_frame)]):
        assert np.array_equal(m.rgb, sink.frames[m.frame])  # same camera noise, same exposure
        t0 = int(demo.t_us[demo.keystep_frame[k - 1]]) if k else 0
        assert m.window_us == (t0, int(demo.t_us[m.frame]))
        inside = (events.t >= m.window_us[0]) & (events.t < m.window_us[1])
        assert np.array_equal(m.events.t, events.t[inside]) and np.array_equal(m.events.x, events.x[inside])
        assert np.array_equal(m.events.p, events.p[inside])
    assert len(rollout.moments[2].events) > 0
    assert rollout.frames == 35 and not rollout.success  # the step budget stops it before the lid is shut
    assert rollout.plan_reached == len(demo.keystep_frame) - 1  # every waypoint the follower finished, no more


def test_plan_progress_takes_the_waypoints_in_order():
    line = np.linspace([0, 0, 0], [0.3, 0, 0], 31)  # 1 cm per frame along x
    plan = np.array([[0.1, 0.0, 0.0], [0.2, 0.015, 0.0], [0.05, 0.0, 0.0], [0.3, 0.0, 0.05]])
    reached, closest = plan_progress(plan, line)
    # the third waypoint lies behind the second one's frame: passed before, so missed in order
    assert reached == 2 and closest == [0.0, 15.0, 140.0]  # from x = 0.19 m, where the second was reached
    assert plan_progress(plan[[0, 1, 3]], line) == (2, [0.0, 15.0, 50.0])
    assert plan_progress(plan[:2], line) == (2, [0.0, 15.0])
    assert plan_progress(plan[:2], line, reach_m=0.01) == (1, [0.0, 15.0])


class Recording:
    """Wraps an pilot and keeps the moments it was shown."""

    def __init__(self, pilot):
        self.pilot, self.seen = pilot, []

    def begin(self, env, seed):
        self.pilot.begin(env, seed)

    def next_waypoint(self, moment, env, previous):
        self.seen.append(moment)
        return self.pilot.next_waypoint(moment, env, previous)

    def actions(self, moment):
        self.seen.append(moment)
        return self.pilot.actions(moment)


def test_policy_pilot_keystep_and_chunk_loops(env):
    torch.manual_seed(0)
    setup = SensorSetup.from_preset(0.0, "ideal")
    model = EchoPolicy(small_config("full"))
    pilot = Recording(PolicyPilot(model, env.task.instruction))
    progress = []
    rollout = run_keysteps(env, pilot, setup, SEED, max_queries=3, max_frames=30,
                           on_decision=lambda frames, decisions: progress.append((frames, decisions)))
    assert rollout.queries == len(pilot.seen) <= 3 and rollout.frames <= 29 and len(rollout.moments) >= 2
    assert [d for _, d in progress] == list(range(1, rollout.queries + 1))  # progress after every decision
    assert [f for f, _ in progress] == [m.frame for m in rollout.moments[1:]]
    windows = [m.window_us for m in rollout.moments]
    assert windows[0] == (0, 0) and all(a[1] == b[0] for a, b in zip(windows, windows[1:]))  # segments chain
    assert all(m.window_us[1] == m.frame * FRAME_US for m in rollout.moments)
    assert not event_volume(rollout.moments[0], RES, RES).any()
    m = rollout.moments[1]
    np.testing.assert_array_equal(event_volume(m, RES, RES),
                                  voxelize(m.events.t, m.events.x, m.events.y, m.events.p, *m.window_us, 6, RES, RES))
    first = PolicyPilot(model, env.task.instruction)
    first.begin(env, SEED)
    again = PolicyPilot(model, env.task.instruction)
    again.begin(env, SEED)
    assert np.array_equal(first.actions(rollout.moments[1]), again.actions(rollout.moments[1]))  # seeded noise

    def act(noise_scale: float, seed: int) -> np.ndarray:
        pilot = PolicyPilot(model, env.task.instruction, noise_scale=noise_scale)
        pilot.begin(env, seed)
        return pilot.actions(m)

    assert not np.array_equal(act(1.0, SEED), act(1.0, SEED + 1))  # sampled: the episode seed matters
    assert np.array_equal(act(0.0, SEED), act(0.0, SEED + 1))  # from the Gaussian's mean: one action per moment
    assert not np.array_equal(act(0.0, SEED), act(0.5, SEED))

    chunk_model = EchoPolicy(small_config("full", "chunk", horizon=4))
    chunk_pilot = Recording(PolicyPilot(chunk_model, env.task.instruction))
    progress.clear()
    chunked = run_chunks(env, chunk_pilot, setup, SEED, window_intervals=4, max_frames=11,
                         on_decision=lambda frames, decisions: progress.append((frames, decisions)))
    assert chunked.frames == 10 and chunked.queries == 3  # 4 + 4 + 2 control steps
    assert progress == [(4, 1), (8, 2), (10, 3)]
    assert [m.frame for m in chunk_pilot.seen] == [0, 4, 8]
    assert [m.window_us for m in chunk_pilot.seen] == [(0, 0), (0, 4 * FRAME_US), (4 * FRAME_US, 8 * FRAME_US)]


class FarTarget:
    """A pilot whose every target lies 30 cm ahead of the eef: no segment ends within a few frames."""

    def begin(self, env, seed):
        pass

    def next_waypoint(self, moment, env, previous):
        pos, rot = env.eef_world
        return Waypoint("far", pos + [0.3, 0.0, 0.0], rot, -1.0)


def test_requery_asks_again_inside_a_segment_with_the_events_since_the_keystep(env):
    setup = SensorSetup.from_preset(0.0, "ideal")
    pilot = Recording(FarTarget())
    rollout = run_keysteps(env, pilot, setup, SEED, max_queries=2, max_frames=13, requery_frames=3)
    assert [m.frame for m in pilot.seen] == [0, 3, 6, 9] and rollout.queries == 4
    assert [m.frame for m in rollout.moments] == [0, 3, 6, 9, 12]
    assert all(m.window_us == (0, m.frame * FRAME_US) for m in rollout.moments)  # one segment: since keystep 0
    once = run_keysteps(env, Recording(FarTarget()), setup, SEED, max_queries=2, max_frames=13)
    assert once.queries == 1 and [m.frame for m in once.moments] == [0, 12]


NINE_CONTACTS = ("mj_narrowphase: collision function returned 9 contacts for geom pair (88, 90), expected at most 8 "
                 "from mj_maxContact")  # what MuJoCo 3.9 raised in a laptop rollout whose lid shut onto the base


def fail_physics_at(monkeypatch, env, call: int) -> None:
    """MuJoCo's fatal error from inside the `call`-th mj_step1 of `env` (after it ran: the data is mid-step)."""
    step1, calls = env.sim.step1, [0]

    def failing():
        step1()
        calls[0] += 1
        if calls[0] == call:
            raise mujoco.FatalError(NINE_CONTACTS)

    monkeypatch.setattr(env.sim, "step1", failing)


def test_a_mujoco_error_ends_the_episode_as_a_failure_and_the_next_episode_is_unaffected(env, monkeypatch):
    setup = SensorSetup.from_preset(-4.0, "default")
    clean = run_keysteps(env, PlannerPilot(), setup, SEED, max_queries=100, max_frames=36)
    fail_physics_at(monkeypatch, env, (10 + 20) * SUBSTEPS + 3)  # reset's 10 settle steps, 20 of the episode
    broken = run_keysteps(env, PlannerPilot(), setup, SEED, max_queries=100, max_frames=36)
    assert not broken.success and broken.physics_error == NINE_CONTACTS
    assert broken.frames == 20 and [m.frame for m in broken.moments] == [m.frame for m in clean.moments
                                                                         if m.frame <= 20]
    monkeypatch.undo()
    again = run_keysteps(env, PlannerPilot(), setup, SEED, max_queries=100, max_frames=36)
    assert again.physics_error == "" and again.frames == clean.frames == 35
    assert all(np.array_equal(a.rgb, b.rgb) and np.array_equal(a.events.t, b.events.t)
               for a, b in zip(again.moments, clean.moments, strict=True))


def test_actions_become_world_waypoints(env):
    env.reset_episode(SEED)
    proprio = env.proprio()
    moment = Moment(0, np.zeros((RES, RES, 3), np.uint8), EventArrays.empty(), (0, 0), proprio, proprio["eef_pos"][None])
    target_base = proprio["eef_pos"] + np.array([0.05, -0.02, -0.1])
    action = pose_action(proprio["eef_pos"], target_base, np.array([1.0, 0.0, 0.0, 0.0]), 1.0)
    w = waypoint_from_action(action, moment, env, None)
    base_pos, base_rot = env.base_pose
    np.testing.assert_allclose(w.pos, base_pos + base_rot @ target_base, atol=1e-6)
    np.testing.assert_allclose(env.to_base(w.pos, w.rot)[1], np.diag([1.0, -1.0, -1.0]), atol=1e-6)
    assert w.gripper == 1.0 and w.dwell == 10  # closing from open: the fingers get settle steps
    closed = Waypoint("policy", w.pos, w.rot, 1.0)
    assert waypoint_from_action(action, moment, env, closed).dwell == 0
    mean = MeanActionPilot(action, horizon=4)
    assert mean.actions(moment).shape == (4, 10)


TRAINING_SEED = 77


@pytest.fixture(scope="module")
def policy_run(tmp_path_factory):
    """A tiny run trained on synthetic episodes that carry the seeds `generate --seed 77` would give them."""
    root = tmp_path_factory.mktemp("evalrun")
    writer = DatasetWriter(root / "ds", {"source": "synthetic"}, rgb_size=(RES, RES), event_size=(RES, RES))
    for e in range(3):
        ep = synthetic_episode(e, 1, num_frames=12, height=RES, width=RES, num_keysteps=4)
        ep.seed = demo_seed(TRAINING_SEED, e, 0)
        writer.write_shard([ep])
    writer.finish()
    data = root / "ds"
    train = TrainConfig(steps=2, batch_size=2, workers=0, threads=1, warmup_steps=1, holdout=0.0)
    train_policy([data], root / "run", small_config("no-pretrained-encoder"), train, device="cpu", progress=False)
    return root / "run"


def test_echo_eval_writes_tables_sheet_and_resumes(policy_run, tmp_path):
    out = tmp_path / "results.md"
    config = EvalConfig(tasks=("laptop",), evs=(0.0, -4.0), episodes=1, seed=1000, max_frames=4)
    summary = evaluate([policy_run], config, out, progress=False)
    assert summary.rows == 3 and summary.new == 6 and summary.cells == 2
    lines = [json.loads(ln) for ln in out.with_suffix(".jsonl").read_text().splitlines()]
    assert len(lines) == 6 and {ln["ev"] for ln in lines} == {0.0, -4.0}
    assert all(ln["frames"] <= 3 and ln["seed"] == eval_seeds(config)[0] for ln in lines)
    assert all(len(ln["plan_closest_mm"]) == ln["plan_reached"] + 1 for ln in lines)  # 3 frames end no plan
    assert all(ln["plan_reached"] >= 1 for ln in lines if ln["row"] == "scripted planner")
    table = out.read_text()
    assert "| laptop N | laptop D | SR N | SR D |" in table and "scripted planner" in table and "mean action" in table
    assert out.with_suffix(".png").is_file() and out.with_suffix(".csv").read_text().count("\n") == 13
    again = evaluate([policy_run], config, out, progress=False)
    assert again.new == 0 and out.with_suffix(".jsonl").read_text().count("\n") == 6
    # the log's episodes of --seed 1000 are not taken for those of another seed under the same indices
    other = EvalConfig(tasks=("laptop",), evs=(0.0,), episodes=1, seed=1001, max_frames=4)
    assert evaluate([policy_run], other, out, progress=False, rollouts=False).new == 0
    assert "| laptop N | SR N |" in out.read_text() and out.read_text().count("| – | – |") == 3
    assert evaluate([policy_run], other, out, progress=False).new == 3
    # another table drawn from the same log rolls nothing out and shows the same cells
    elsewhere = tmp_path / "ablations.md"
    shared = evaluate([policy_run], config, elsewhere, progress=False, log=out.with_suffix(".jsonl"))
    assert shared.new == 0 and not elsewhere.with_suffix(".jsonl").exists()
    assert elsewhere.read_text().splitlines()[4] == table.splitlines()[4]
    with pytest.raises(DatasetError, match="training episodes"):
        evaluate([policy_run], EvalConfig(tasks=("laptop",), episodes=1, seed=TRAINING_SEED), tmp_path / "x.md",
                 progress=False)
    runner = CliRunner()
    bad = runner.invoke(app, ["run", str(policy_run), "--task", "nope", "--out", str(tmp_path / "y.md")])
    assert bad.exit_code == 2 and "unknown task" in bad.output
    missing = runner.invoke(app, ["run", str(tmp_path / "none"), "--task", "laptop", "--out", str(tmp_path / "z.md")])
    assert missing.exit_code == 1 and missing.output.startswith("error:") and "Traceback" not in missing.output


def test_echo_eval_requery_and_noise_rows_are_named_and_logged_apart(policy_run, tmp_path):
    out = tmp_path / "results.md"
    plain = EvalConfig(tasks=("laptop",), evs=(0.0,), episodes=1, seed=1000, max_frames=6, baselines=False)
    assert evaluate([policy_run], plain, out, progress=False).new == 1
    asked = replace(plain, requery_frames=2)
    assert evaluate([policy_run], asked, out, progress=False).new == 1  # not taken for the keystep-only episode
    rows = [json.loads(ln)["row"] for ln in out.with_suffix(".jsonl").read_text().splitlines()]
    assert len(rows) == 2 and rows[1] == rows[0].replace(")", ", asked every 2 steps)")
    assert "asked every 2 steps" in out.read_text()
    assert evaluate([policy_run], replace(plain, noise_scale=0.0), out, progress=False).new == 1
    rows = [json.loads(ln)["row"] for ln in out.with_suffix(".jsonl").read_text().splitlines()]
    assert len(rows) == 3 and rows[2] == rows[0].replace(")", ", noise x0)")
    with pytest.raises(ValueError, match="--requery-frames"):
        replace(plain, requery_frames=-1)
    with pytest.raises(ValueError, match="--noise-scale"):
        replace(plain, noise_scale=-0.5)


def test_echo_eval_refuses_to_requery_a_last_segment_run(policy_run, tmp_path):
    config = replace(small_config("no-pretrained-encoder"), dense_keysteps=True, dense_last_segment=True)
    train = TrainConfig(steps=1, batch_size=2, workers=0, threads=1, warmup_steps=1, holdout=0.0)
    train_policy([policy_run.parent / "ds"], tmp_path / "run", config, train, device="cpu", progress=False)
    asked = EvalConfig(tasks=("laptop",), evs=(0.0,), episodes=1, seed=1000, max_frames=4, requery_frames=2)
    with pytest.raises(ValueError, match="without --requery-frames"):
        evaluate([tmp_path / "run"], asked, tmp_path / "results.md", progress=False)


def test_echo_eval_logs_an_episode_mujoco_stopped_and_counts_it(policy_run, tmp_path, monkeypatch):
    step = WristEnv.control_step

    def failing(self, action, on_substep=None):
        if self.timestep == 11:  # the episode's second control step, after reset's 10 settle steps
            raise mujoco.FatalError(NINE_CONTACTS)
        step(self, action, on_substep)

    monkeypatch.setattr(WristEnv, "control_step", failing)
    out = tmp_path / "results.md"
    config = EvalConfig(tasks=("laptop",), evs=(0.0,), episodes=2, seed=1000, max_frames=4, baselines=False)
    summary = evaluate([policy_run], config, out, progress=False)
    lines = [json.loads(ln) for ln in out.with_suffix(".jsonl").read_text().splitlines()]
    assert [(ln["success"], ln["frames"], ln["physics_error"]) for ln in lines] == [(False, 1, NINE_CONTACTS)] * 2
    assert summary.physics_errors == 2 and '2 ended by a MuJoCo error (failures, "physics_error" in the log)' in str(
        summary)
    assert "| run (no-pretrained-encoder, step 2) | 0 | 0.0 [0.0, 65.8] |" in out.read_text()


def test_pool_seeds_makes_one_row_of_runs_that_differ_only_in_their_seed(policy_run, tmp_path):
    data = policy_run.parent / "ds"
    for name, changes in (("seed1", {"seed": 1, "threads": 2}), ("lr", {"lr": 1e-3})):
        train = TrainConfig(steps=2, batch_size=2, workers=0, threads=1, warmup_steps=1, holdout=0.0)
        train_policy([data], tmp_path / name, small_config("no-pretrained-encoder"), replace(train, **changes),
                     device="cpu", progress=False)
    older = json.loads((tmp_path / "seed1" / "run.json").read_text())  # as written before event_drop existed
    del older["model"]["event_drop"]
    (tmp_path / "seed1" / "run.json").write_text(json.dumps(older))
    runs = [policy_run, tmp_path / "seed1", tmp_path / "lr"]
    config = EvalConfig(tasks=("laptop",), evs=(0.0,), episodes=2, seed=1000, max_frames=4, baselines=False,
                        pool_seeds=True)
    out = tmp_path / "pooled.md"
    assert evaluate(runs, config, out, progress=False).new == 6  # every run rolls out its own episodes
    table = out.read_text().split("\n\n")[1].splitlines()[2:]  # the success table's rows, not the differences
    assert [line.split(" | ")[0] for line in table] == ["| run (no-pretrained-encoder, step 2) x 2",
                                                        "| lr (no-pretrained-encoder, step 2)"]
    first = next(csv.DictReader(out.with_suffix(".csv").open()))
    assert (first["row"], first["runs"], first["episodes"]) == ("run (no-pretrained-encoder, step 2) x 2", "2", "4")
    apart = evaluate(runs, replace(config, pool_seeds=False), out, progress=False)
    assert apart.new == 0 and len(out.read_text().split("\n\n")[1].splitlines()[2:]) == 3

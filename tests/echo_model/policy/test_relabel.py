"""`echo-eval collect`: the planner's answers, the stored rollout episodes, and training on them."""
import numpy as np
import pytest
from typer.testing import CliRunner

from cli.evaluate import app
from echo_data.api import EchoDataset
from echo_data.loader import split_episodes
from echo_data.sensors.wrist import SensorSetup, WristSensors
from echo_data.sim.demo import demo_seed, run_demo
from echo_data.sim.env import FRAME_US, SUBSTEP_US, WristEnv
from echo_data.sim.planner import Waypoint
from echo_data.sim.tasks import make_task
from echo_data.store.errors import DatasetError
from echo_data.store.validate import validate_dataset
from echo_model.policy.closed_loop import open_run
from echo_model.policy.relabel import (RELABEL_RULES, PlanPath, RelabellingPilot, collect, collect_dir, planner_answer,
                                       relabelled_keysteps, rollout_episode, segment_distance)
from echo_model.policy.rollout import MAX_KEYSTEP_QUERIES, PlannerPilot, PolicyPilot, run_keysteps
from echo_model.policy.samples import EpisodeTables, sample_state_actions
from echo_model.policy.trainer import train_policy
from echo_model.training.config import TrainConfig
from tests.echo_model.policy.test_model import small_config
from tests.echo_model.policy.test_rollout import policy_run  # noqa: F401 (fixture)

pytestmark = pytest.mark.usefixtures("one_torch_thread")

RES = 32


def _waypoint(label: str, x: float, gripper: float) -> Waypoint:
    return Waypoint(label, np.array([x, 0.0, 0.0]), np.eye(3), gripper)


def _path(plan: list[Waypoint]) -> PlanPath:
    pos = np.array([w.pos for w in plan])
    return PlanPath(plan, pos, np.concatenate([pos[1:], pos[-1:]]), np.tile([0.0, 0.0, 0.0, 1.0], (len(plan), 1)))


def _answer(path: PlanPath, positions: np.ndarray, command: float, rule: str = "in-order",
            state_done: int = 0) -> int | None:
    done = RELABEL_RULES[rule](path, positions, state_done)
    return planner_answer(path.plan, done, positions[-1], path.pos[0], command)


def test_planner_answer_is_the_first_waypoint_not_reached_and_waits_for_the_gripper():
    path = _path([_waypoint("above", 0.1, -1), _waypoint("reach", 0.2, -1), _waypoint("grasp", 0.2, 1),
                  _waypoint("lift", 0.3, 1)])
    line = np.linspace([0, 0, 0], [0.3, 0, 0], 31)  # 1 cm per frame along x
    assert _answer(path, line[:1], -1) == 0
    assert _answer(path, line[:12], -1) == 1  # above reached at x = 0.10
    # at the grasp pose with open fingers: "grasp" (by position alone it counts as reached with "reach")
    assert _answer(path, line[:21], -1) == 2
    assert _answer(path, line[:21], 1) == 3  # fingers commanded closed: lift
    # lifted without ever closing: back to the grasp
    assert _answer(path, line, -1) == 2
    assert _answer(path, line, 1) is None  # the plan is done
    # passed "reach" 3 cm to the side: it is not reached, whatever came after
    beside = line + np.array([0.0, 0.03, 0.0])
    assert _answer(path, np.concatenate([line[:12], beside[12:]]), -1) == 1
    # the press tasks close the fingers at the start: open fingers later are not sent back there
    press = _path([_waypoint("close fingers", 0.0, 1), _waypoint("above", 0.1, 1), _waypoint("push", 0.2, 1)])
    assert _answer(press, line[:1], -1) == 0 and _answer(press, line[:12], -1) == 2
    assert _answer(press, line[:12], 1) == 2


def test_segment_distance_is_the_distance_to_the_nearest_point_of_the_segment():
    a, b = np.zeros(3), np.array([0.1, 0.0, 0.0])
    points = np.array([[0.05, 0.03, 0.0], [-0.03, 0.04, 0.0], [0.13, 0.0, 0.04], [0.02, 0.0, 0.0]])
    np.testing.assert_allclose(segment_distance(points, a, b), [0.03, 0.05, 0.05, 0.0], atol=1e-12)
    np.testing.assert_allclose(segment_distance(points, a, a), np.linalg.norm(points, axis=1), atol=1e-12)


def test_the_progress_rule_counts_waypoints_passed_along_the_path_and_the_scenes_state():
    path = _path([_waypoint("close fingers", 0.0, 1), _waypoint("above", 0.1, 1), _waypoint("touch", 0.2, 1),
                  _waypoint("push", 0.3, 1), _waypoint("shut", 0.4, 1)])
    # the arm comes down on the line from "above" to "touch" 1.5 cm off it, never within 2 cm of "above"
    onto = np.array([[0.0, 0.0, 0.0], [0.1, 0.04, 0.0], [0.15, 0.015, 0.0]])
    assert _answer(path, onto, 1, "in-order") == 1  # back to "above"
    assert _answer(path, onto, 1, "progress") == 2  # on towards "touch"
    # 2.5 cm off the line is not on it
    assert _answer(path, onto + [0.0, 0.01, 0.0], 1, "progress") == 1
    # the scene says the panel is being pushed: "push" whatever the eef did, and the path still counts beyond
    assert _answer(path, onto[:1], 1, "progress", state_done=3) == 3
    assert _answer(path, onto[:1], 1, "in-order", state_done=3) == 1  # in order the state says nothing
    along = np.linspace([0, 0, 0], [0.35, 0, 0], 36)
    assert _answer(path, along, 1, "progress", state_done=3) == 4
    assert _answer(path, np.linspace([0, 0, 0], [0.4, 0, 0], 41), 1, "progress") is None
    with pytest.raises(ValueError, match="--relabel: unknown rule 'nope'; choose from in-order, progress"):
        RelabellingPilot(PlannerPilot(), "nope")


def test_a_hinged_panel_reports_its_approach_and_push_done_by_its_angle():
    env = WristEnv(make_task("fridge"), resolution=RES)
    try:
        env.reset_episode(3)
        task, q = env.task, env.sim.model.get_joint_qpos_addr(env.task.joint)
        labels = [w.label for w in task.plan(env)]
        for angle, done in ((task.open_deg, 0), (task.open_deg - 4, 0), (task.open_deg - 6, 3),
                            (task.mid_deg + 1, 3), (task.mid_deg, 4), (20.0, 4)):
            env.sim.data.qpos[q] = np.deg2rad(angle)
            assert task.waypoints_done(env) == done
            assert labels[done] == {0: "close fingers", 3: "push panel", 4: "press shut"}[done]
    finally:
        env.close()


@pytest.mark.parametrize("rule", ["in-order", "progress"])
def test_the_planner_through_the_relabelling_loop_gives_back_the_generated_episode(rule):
    env = WristEnv(make_task("laptop"), resolution=RES)
    try:
        seed, setup = 11, SensorSetup.from_preset(-4.0, "default")
        sink = WristSensors(setup, RES, SUBSTEP_US, seed)
        demo = run_demo(env, seed, sink)
        pilot = RelabellingPilot(PlannerPilot(), rule)
        rollout = run_keysteps(env, pilot, setup, seed, max_queries=100, max_frames=demo.num_frames + 10)
    finally:
        env.close()
    assert demo.success and rollout.success and len(demo.keystep_frame) >= 5
    ep = rollout_episode(rollout, pilot, 0, "laptop", -4.0)
    # the loop stops at the keystep where the task's check first passes, the demo runs its plan to the end
    n, f = ep.num_keysteps, ep.num_frames
    assert pilot.answers == list(range(n - 1)) and n == rollout.queries + 1 >= 5  # the planner's own waypoints
    np.testing.assert_array_equal(ep.keystep_frame, demo.keystep_frame[:n])
    assert f == ep.keystep_frame[-1] + 1 == rollout.frames + 1
    np.testing.assert_allclose(ep.keystep_target_pos, demo.keystep_target_pos[:n], atol=1e-6)
    np.testing.assert_allclose(ep.keystep_target_quat, demo.keystep_target_quat[:n], atol=1e-6)
    np.testing.assert_array_equal(ep.keystep_gripper, demo.keystep_gripper[:n])
    assert np.array_equal(ep.rgb, sink.rgb[:f])
    inside = sink.events.t <= (f - 1) * FRAME_US  # up to the last frame: the loop stepped no further
    for ours, theirs in zip(ep.events, sink.events):
        assert np.array_equal(ours, theirs[inside])
    for name in ("eef_pos", "eef_quat", "gripper", "joints"):
        np.testing.assert_array_equal(getattr(ep, name), getattr(demo, name)[:f])
    np.testing.assert_array_equal(ep.action[:-1], demo.action[: f - 1])


def test_collect_stores_relabelled_rollouts_that_resume_validate_and_train(policy_run, tmp_path):  # noqa: F811
    out = tmp_path / "rollouts"
    summary = collect(policy_run, ("laptop",), (0.0,), 2, 2000, out, max_frames=30, progress=False)
    root = collect_dir(out, "laptop", 0.0)
    assert summary.stored == 2 and summary.skipped == 0 and root.name == "laptop_ev0"
    assert validate_dataset(root) == []
    ds = EchoDataset(root)
    assert ds.meta["config"]["source"] == "rollout" and ds.meta["config"]["policy"]["run"] == str(policy_run)
    assert ds.episodes.column("seed").to_pylist() == [demo_seed(2000, i, 0) for i in range(2)]
    assert summary.keysteps == sum(n - 1 for n in ds.episodes.column("num_keysteps").to_pylist()) >= 2
    # rerun: the stored keysteps are the decision frames, their targets the plan's waypoints the planner named
    env = WristEnv(make_task("laptop"), resolution=RES)
    run = open_run(policy_run, "cpu")
    try:
        for e in range(2):
            ep, seed = ds.episode(e), demo_seed(2000, e, 0)
            pilot = RelabellingPilot(PolicyPilot(run.model, env.task.instruction))
            rollout = run_keysteps(env, pilot, run.sensor_setup("laptop", 0.0), seed, MAX_KEYSTEP_QUERIES, 30)
            tables = EpisodeTables.read(ep)
            n = len(tables.keystep_frame)
            assert tables.keystep_frame.tolist() == [m.frame for m in rollout.moments][:n]
            assert None not in pilot.answers[: n - 1]
            plan = np.array([t[0] for t in pilot.targets])
            np.testing.assert_allclose(tables.target_pos[1:], plan[pilot.answers[: n - 1]], atol=1e-6)
            np.testing.assert_array_equal(ep.rgb, rollout.recording.sensors.rgb)
            # the keystep sample at decision 0 is labelled with the planner's answer there
            _, action = sample_state_actions(small_config("rgb"), tables, 0)
            np.testing.assert_allclose(action[0, :3], tables.target_pos[1] - tables.eef_pos[0], atol=1e-5)
    finally:
        env.close()
    again = collect(policy_run, ("laptop",), (0.0,), 3, 2000, out, max_frames=30, progress=False)
    assert (again.stored, again.skipped) == (1, 2)
    train = TrainConfig(steps=1, batch_size=2, workers=0, threads=1, warmup_steps=1, holdout=0.0)
    train_policy([policy_run.parent / "ds", root], tmp_path / "run", small_config("no-pretrained-encoder"), train,
                 device="cpu", progress=False)
    mixed = open_run(tmp_path / "run", "cpu")
    assert mixed.step_budget("laptop", 30) == 30  # rollouts do not lengthen the budget
    runner = CliRunner()
    bad = runner.invoke(app, ["collect", str(policy_run), "--task", "nope", "--out", str(out)])
    assert bad.exit_code == 2 and "unknown task" in bad.output


def test_collect_keep_failures_stores_only_the_failed_episodes(policy_run, tmp_path, monkeypatch):  # noqa: F811
    import echo_model.policy.relabel as relabel

    def first_seed_succeeds(env, pilot, setup, seed, *args):
        rollout = run_keysteps(env, pilot, setup, seed, *args)
        rollout.success = seed == demo_seed(2000, 0, 0)
        return rollout

    monkeypatch.setattr(relabel, "run_keysteps", first_seed_succeeds)
    out = tmp_path / "rollouts"
    summary = collect(policy_run, ("laptop",), (0.0,), 2, 2000, out, max_frames=30, keep="failures", progress=False)
    assert (summary.stored, summary.successes, summary.successes_dropped) == (1, 1, 1)
    assert "1 successes (1 not stored: --keep failures)" in str(summary)
    ds = EchoDataset(collect_dir(out, "laptop", 0.0))
    assert ds.meta["config"]["keep"] == "failures"
    assert ds.episode_ids == [1] and ds.episodes.column("success").to_pylist() == [False]
    again = collect(policy_run, ("laptop",), (0.0,), 2, 2000, out, max_frames=30, keep="failures", progress=False)
    assert (again.stored, again.skipped, again.successes_dropped) == (0, 1, 1)  # the success is rolled out again
    everything = collect(policy_run, ("laptop",), (0.0,), 1, 2000, tmp_path / "won", max_frames=30, keep="failures",
                         progress=False)
    assert everything.stored == 0 and everything.empty == ["laptop_ev0"]
    assert "no episode in laptop_ev0" in str(everything)
    with pytest.raises(DatasetError, match="holds no episodes"):
        split_episodes([collect_dir(tmp_path / "won", "laptop", 0.0)], 0.0)
    bad = CliRunner().invoke(app, ["collect", str(policy_run), "--task", "laptop", "--keep", "some", "--out", str(out)])
    assert bad.exit_code == 2 and "--keep: unknown choice 'some'; choose from all, failures" in bad.output

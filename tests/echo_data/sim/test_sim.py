"""The six robosuite tasks: reset, step, render, scripted success, keystep structure, seeds and determinism."""
import gc
import hashlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from echo_data.sensors.wrist import SensorSetup, WristSensors
from echo_data.sim.demo import FrameSink, run_demo
from echo_data.sim.env import FRAME_US, SUBSTEP_US, WristEnv
from echo_data.sim.geometry import mat_to_quat, mat_to_rotvec, quat_to_mat, rot_axis, slerp_mat
from echo_data.sim.planner import GRIPPER_CLOSED, GRIPPER_OPEN, Waypoint, WaypointFollower, gripper_change
from echo_data.sim.tasks import TASKS, make_task

RES = 64
_ENVS: dict[str, WristEnv] = {}
_DEMOS: dict[str, tuple] = {}


def env_of(name: str) -> WristEnv:
    if name not in _ENVS:
        _ENVS[name] = WristEnv(make_task(name), resolution=RES)
    return _ENVS[name]


def demo_of(name: str):
    """Seed 0 of the task with its 20 Hz wrist frames (one simulation per task for the whole module)."""
    if name not in _DEMOS:
        sink = FrameSink()
        _DEMOS[name] = (run_demo(env_of(name), 0, sink), np.stack(sink.frames))
    return _DEMOS[name]


@pytest.mark.parametrize("name", list(TASKS))
def test_scripted_planner_succeeds_and_records_keysteps(name):
    demo, frames = demo_of(name)
    task = env_of(name).task
    f, k = demo.num_frames, len(demo.keystep_frame)
    assert demo.success, f"{name}: the scripted demo failed on seed 0"
    assert frames.shape == (f, RES, RES, 3) and frames.dtype == np.uint8
    assert frames.std() > 10  # a textured scene, not a blank render
    assert np.abs(np.diff(frames.astype(np.int16), axis=0)).mean() > 1  # the wrist camera moves
    np.testing.assert_array_equal(demo.t_us, np.arange(f) * FRAME_US)
    assert 4 <= k == task.num_keysteps <= 8
    assert demo.keystep_frame[0] == 0 and np.all(np.diff(demo.keystep_frame) > 0) and demo.keystep_frame[-1] == f - 1
    assert set(demo.keystep_gripper.tolist()) <= {GRIPPER_OPEN, GRIPPER_CLOSED}
    assert demo.keystep_labels[0] == "start" and len(set(demo.keystep_labels)) == k
    np.testing.assert_allclose(np.linalg.norm(demo.eef_quat, axis=1), 1.0, atol=1e-5)
    # keystep k's target is where the arm is at keystep k's frame (contact stops pushes a little short)
    reached = np.linalg.norm(demo.eef_pos[demo.keystep_frame] - demo.keystep_target_pos, axis=1)
    assert reached.max() < 0.05, dict(zip(demo.keystep_labels, reached.round(3)))
    # the action after each frame commands the eef in the same base frame as the proprioception
    assert demo.action.shape == (f, 7) and demo.joints.shape == (f, 7)
    step = np.linalg.norm(np.diff(demo.eef_pos, axis=0), axis=1)
    assert step.max() < 0.03  # at most 0.6 m/s between 20 Hz frames
    assert 0.0 <= demo.gripper.min() and demo.gripper.max() <= 1.0


def test_keystep_quaternions_point_the_fingers_down():
    demo, _ = demo_of("laptop")
    for q in demo.keystep_target_quat:
        z_axis = quat_to_mat(q)[:, 2]  # the grip site's z axis runs along the fingers
        assert z_axis[2] < -0.95


def test_wrist_camera_keeps_or_loses_sight_of_the_target():
    """Every task sees its target at some keystep; in plants the pot leaves the view while the can is grasped; toilet
    and umbrella start parked beside the workspace, out of sight of the target until the approach."""
    for name in TASKS:
        share = demo_of(name)[0].keystep_target_share
        assert share.max() > 0.01, (name, share)
    plants = demo_of("plants")[0]
    by_label = dict(zip(plants.keystep_labels, plants.keystep_target_share))
    assert by_label["start"] > 0.01 and by_label["grasp handle"] < 0.005, by_label
    for name, first_seen in (("toilet", "above panel"), ("umbrella", "above handle")):
        demo = demo_of(name)[0]
        share = demo.keystep_target_share
        seen = demo.keystep_labels.index(first_seen)
        assert share[:seen].max() == 0.0 and share[seen:].min() > 0.005, (name, dict(zip(demo.keystep_labels, share)))


@pytest.mark.parametrize("name", list(TASKS))
def test_seed_sets_object_poses_within_their_ranges(name):
    env = env_of(name)
    poses = []
    for seed in (11, 12, 11):
        env.reset_episode(seed, settle_steps=0)
        poses.append(env.task.object_poses)
    assert poses[0] == poses[2]
    for obj, r in env.task.ranges.items():
        a, b = poses[0][obj], poses[1][obj]
        assert (a.origin, a.yaw) != (b.origin, b.yaw)
        for pose in (a, b):
            assert r.x[0] <= pose.origin[0] <= r.x[1] and r.y[0] <= pose.origin[1] <= r.y[1]
            assert np.deg2rad(r.yaw_deg[0]) - 1e-9 <= pose.yaw <= np.deg2rad(r.yaw_deg[1]) + 1e-9


@pytest.mark.parametrize("name", list(TASKS))
def test_no_task_is_done_while_the_arm_holds_still(name):
    env = env_of(name)
    for seed in (3, 4):
        env.reset_episode(seed)
        for _ in range(20):  # 1 s
            env.control_step(env.hold_action(GRIPPER_OPEN))
        assert not env.task.success(env), f"{name} seed {seed} succeeded without the robot"


def test_reset_is_exact_within_one_environment():
    """hard_reset=False reuses one simulator for many episodes: a seed must replay identically after others."""
    env = env_of("frame")
    runs = []
    for seed in (5, 6, 5):
        sink = FrameSink()
        demo = run_demo(env, seed, sink, max_frames=25)
        runs.append((np.stack(sink.frames), demo.eef_pos, demo.joints))
    for a, b in zip(runs[0], runs[2]):
        assert a.tobytes() == b.tobytes()
    assert runs[0][0].tobytes() != runs[1][0].tobytes()


def sensor_digest(env: WristEnv) -> tuple[str, int]:
    """sha256 of everything a generate run stores for seed 9 at -4 EV with the noisy event camera (12 frames)."""
    sensors = WristSensors(SensorSetup.from_preset(-4.0, "noisy"), env.resolution, SUBSTEP_US, episode_seed=9)
    demo = run_demo(env, 9, sensors, max_frames=12)
    h = hashlib.sha256()
    for a in (sensors.rgb, *(getattr(sensors.events, k) for k in "txyp"), demo.eef_pos, demo.joints, demo.action):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest(), len(sensors.events)


_CHILD = textwrap.dedent(f"""
    from echo_data.sim.env import WristEnv
    from echo_data.sim.tasks import make_task
    from tests.echo_data.sim.test_sim import sensor_digest
    print(*sensor_digest(WristEnv(make_task("plants"), resolution={RES})))
""")


def test_same_seed_gives_identical_bytes_across_processes():
    child = subprocess.Popen([sys.executable, "-c", _CHILD], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, cwd=Path(__file__).resolve().parents[3])
    here = sensor_digest(env_of("plants"))  # this process, after other seeds ran in the same simulator
    out, err = child.communicate(timeout=120)
    assert child.returncode == 0, err[-2000:]
    assert out.split() == [here[0], str(here[1])]
    assert here[1] > 0  # the wrist event camera fired


_IMPORT_CHILD = textwrap.dedent("""
    import os, subprocess, sys
    started, start = [], subprocess.Popen.__init__
    def record(self, args, *rest, **kw):
        started.append(args)
        start(self, args, *rest, **kw)
    subprocess.Popen.__init__ = record
    os.environ.pop("PYGLFW_LIBRARY", None)
    import echo_data.sim.env
    print(sum(args[0] == sys.executable for args in started))
""")


def test_importing_the_simulator_starts_no_python_process():
    """glfw (robosuite -> mujoco.viewer) would start a version probe per library that prints a traceback when the
    worker importing it is stopped; with headless rendering the simulator names glfw's library instead."""
    out = subprocess.run([sys.executable, "-c", _IMPORT_CHILD], capture_output=True, text=True, timeout=120,
                         env={k: v for k, v in os.environ.items() if k != "MUJOCO_GL"})
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["0"]


def test_fast_rendering_matches_stock_rendering():
    """Reflections off, no multisampling, off-screen culling: the same picture as robosuite's defaults."""
    fast = env_of("toilet")
    stock = WristEnv(make_task("toilet"), resolution=RES, fast_render=False)
    for env in (fast, stock):
        env.reset_episode(3, settle_steps=2)
    a, b = fast.render_wrist().astype(int), stock.render_wrist().astype(int)
    assert a.std() > 10 and np.abs(a - b).mean() < 4.0  # multisampling only changes edge pixels


def test_dropping_an_environment_leaves_the_others_rendering():
    """robosuite frees a render context in whichever GL context is current; ours frees it in its own."""
    env = env_of("toilet")
    env.reset_episode(3, settle_steps=2)
    before = env.render_wrist()
    other = WristEnv(make_task("fridge"), resolution=32)
    other.render_wrist()
    env.render_wrist()  # this environment's context is the current one when the other goes
    del other
    gc.collect()
    assert np.array_equal(env.render_wrist(), before) and before.std() > 10


def test_follower_moves_at_its_speed_through_via_points_and_dwells():
    down = np.diag([1.0, -1.0, -1.0])
    target = Waypoint("a", np.array([0.1, 0.1, 0.0]), down, GRIPPER_OPEN, speed=0.1, via=(np.array([0.0, 0.1, 0.0]),))
    follower = WaypointFollower(np.zeros(3), down, [target, gripper_change("grip", target, GRIPPER_CLOSED, dwell=3)],
                                dt=0.05)
    refs, finished = [], {}
    for step in range(1, 100):
        pos, rot, grip = follower.reference()
        refs.append((pos, grip))
        if (w := follower.update(pos, rot)) is not None:  # an arm that tracks its reference exactly
            finished[w.label] = step
        if follower.done:
            break
    # 0.2 m of path at 0.1 m/s in 0.05 s steps: 40 steps, 5 mm each, through the via point at step 20
    assert finished == {"a": 40, "grip": 44}
    np.testing.assert_allclose(refs[19][0], [0.0, 0.1, 0.0], atol=1e-12)
    np.testing.assert_allclose(refs[39][0], [0.1, 0.1, 0.0], atol=1e-12)
    steps = np.linalg.norm(np.diff([p for p, _ in refs[:40]], axis=0), axis=1)
    np.testing.assert_allclose(steps, 0.005, atol=1e-12)
    assert [g for _, g in refs] == [GRIPPER_OPEN] * 40 + [GRIPPER_CLOSED] * 4


def test_quaternion_and_rotation_vector_round_trips():
    rng = np.random.default_rng(0)
    for _ in range(50):
        axis = rng.normal(size=3)
        angle = rng.uniform(0, np.pi)
        m = rot_axis(axis, angle)
        np.testing.assert_allclose(quat_to_mat(mat_to_quat(m)), m, atol=1e-12)
        rv = mat_to_rotvec(m)
        np.testing.assert_allclose(np.linalg.norm(rv), angle, atol=1e-9)
        np.testing.assert_allclose(rot_axis(rv, np.linalg.norm(rv)), m, atol=1e-9)
        np.testing.assert_allclose(slerp_mat(np.eye(3), m, 0.5) @ slerp_mat(np.eye(3), m, 0.5), m, atol=1e-9)

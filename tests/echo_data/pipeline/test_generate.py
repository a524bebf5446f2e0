"""`echo-data generate`: format v1 output with wrist RGB + events, resume, retries, scale-out split, flag errors."""
import dataclasses
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.data import app
from echo_data.pipeline.generate_stage import (PROGRESS_EVERY_FRAMES, EpisodeRecorder, GenerateConfig, ScaleOut,
                                               default_out, demo_seed, generate)
from echo_data.pipeline.wrist_sensors import DEFAULT_SAMPLING, SensorSetup, WristSensors
from echo_data.sensors import SAMPLINGS, EventConfig
from echo_data.sim.demo import run_demo
from echo_data.sim.env import FRAME_US, SUBSTEP_US
from echo_data.sim.preview import keystep_views
from echo_data.store import Dataset, DatasetError
from echo_data.store.validate import validate_dataset

RES = 32
runner = CliRunner()


ARGS = ["generate", "--task", "umbrella", "--ev", "-4", "--episodes", "2", "--resolution", str(RES)]


@pytest.fixture(scope="module")
def umbrella_dark(tmp_path_factory):
    """`echo-data generate --task umbrella --ev -4`: two small episodes from two worker processes."""
    out = tmp_path_factory.mktemp("gen") / "umbrella_ev-4"
    result = runner.invoke(app, [*ARGS, "--workers", "2", "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out, result.output


def test_generate_writes_a_valid_dataset(umbrella_dark):
    out, output = umbrella_dark
    assert "generated 2 episodes" in output and str(out) in output
    assert "frames simulated" in output  # the two workers' in-episode progress
    assert validate_dataset(out) == []
    ds = Dataset(out)
    assert ds.episode_ids == [0, 1]
    assert ds.episode(0).info["seed"] != ds.episode(1).info["seed"]
    cfg = ds.meta["config"]
    assert cfg["task"] == "umbrella" and cfg["ev"] == -4.0 and cfg["sim"]["resolution"] == RES
    assert cfg["sensor"]["event"] == dataclasses.asdict(EventConfig.preset("default"))
    assert cfg["sensor"]["sampling"] == DEFAULT_SAMPLING == "floor13"  # the CLI's default is generate's
    assert cfg["sensor"]["sampler"] == dataclasses.asdict(SAMPLINGS[DEFAULT_SAMPLING])
    ep = ds.episode(0)
    info = ep.info
    assert info["success"] and info["task"] == "umbrella" and info["source"] == "sim"
    assert info["seed"] == demo_seed(0, 0, info["attempts"] - 1)
    f = ep.num_frames
    np.testing.assert_array_equal(ep.t_us, np.arange(f) * FRAME_US)
    assert ep.rgb().shape == (f, RES, RES, 3) and ep.num_keysteps == 6
    ks = ep.keysteps.to_pydict()
    assert ks["frame"][0] == 0 and ks["frame"][-1] == f - 1
    assert set(ks["gripper_command"]) == {-1.0, 1.0}
    steps = ep.steps.to_pydict()
    assert len(steps["joints"][0]) == 7 and len(steps["action"][0]) == 7
    events = ep.events(0, int(ep.t_us[-1]) + FRAME_US)
    assert len(events) == info["num_events"] > 1000
    assert np.all(np.diff(events.t) >= 0) and events.t[0] >= 0 and events.t[-1] <= ep.t_us[-1]
    assert events.x.max() < RES and events.y.max() < RES and set(np.unique(events.p)) == {-1, 1}
    # keystep k's segment holds exactly the events between keysteps k-1 and k
    for t0, t1, n in zip(ks["segment_t0_us"], ks["segment_t1_us"], ks["event_count"]):
        assert n == len(ep.events(t0, t1))
    assert np.mean(ep.rgb()) < 80  # -4 EV: 1/16 of the light


def test_generate_rerun_resumes_without_touching_shards(umbrella_dark):
    out, _ = umbrella_dark
    shards = sorted((out / "shards").iterdir())
    before = [s.stat().st_mtime_ns for s in shards]
    result = runner.invoke(app, [*ARGS, "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "generated 0 episodes, 2 already there" in result.output
    assert [s.stat().st_mtime_ns for s in sorted((out / "shards").iterdir())] == before


def test_other_settings_into_the_same_dataset_are_refused(umbrella_dark):
    out, _ = umbrella_dark
    result = runner.invoke(app, [*ARGS[:4], "0", *ARGS[5:], "--out", str(out)])
    assert result.exit_code == 1
    assert "error:" in result.output and "dataset.json" in result.output and "ev" in result.output
    assert json.loads((out / "dataset.json").read_text())["config"]["ev"] == -4.0


@pytest.mark.parametrize("args, flag", [
    (["--task", "teapot"], "--task"),
    (["--task", "laptop", "--resolution", "999"], "--resolution"),
    (["--task", "laptop", "--event-preset", "grainy"], "--event-preset"),
    (["--task", "laptop", "--sampling", "sparse"], "--sampling"),
    (["--task", "laptop", "--episodes", "0"], "--episodes"),
    (["--task", "laptop", "--workers", "0"], "--workers"),
    (["--task", "laptop", "--num-shards", "4", "--shard-index", "4"], "--shard-index"),
])
def test_bad_flags_exit_2_naming_the_flag(args, flag, tmp_path):
    result = runner.invoke(app, ["generate", *args, "--out", str(tmp_path / "ds")])
    assert result.exit_code == 2 and flag in result.output
    assert not (tmp_path / "ds").exists()


def test_default_out_names_task_and_ev():
    assert str(default_out("umbrella", -4.0)) == "data/umbrella_ev-4"
    assert str(default_out("plants", 0.0)) == "data/plants_ev0"
    assert str(default_out("frame", -2.5)) == "data/frame_ev-2.5"


@pytest.mark.parametrize("episodes, shards", [(10, 3), (5, 5), (3, 7), (1000, 16)])
def test_scale_out_split_covers_every_episode_once(episodes, shards):
    parts = [ScaleOut(num_shards=shards, shard_index=i).episodes(episodes) for i in range(shards)]
    assert sorted(e for p in parts for e in p) == list(range(episodes))
    assert max(map(len, parts)) - min(map(len, parts)) <= 1
    for p in parts:  # contiguous slices
        assert p == list(range(p[0], p[-1] + 1)) if p else True


def test_demo_seeds_are_distinct_and_reproducible():
    seeds = {demo_seed(s, e, a) for s in range(3) for e in range(50) for a in range(10)}
    assert len(seeds) == 3 * 50 * 10
    assert demo_seed(7, 3, 1) == demo_seed(7, 3, 1) and 0 <= demo_seed(7, 3, 1) < 2**63


def test_failed_demos_are_retried_counted_and_never_stored(tmp_path):
    """A demo cut short (max_frames) fails: every attempt is counted and no shard is written."""
    config = GenerateConfig(task="laptop", episodes=2, resolution=RES, max_attempts=2, max_frames=3)
    with pytest.raises(DatasetError, match=r"episodes \[0, 1\] failed all 2 scripted attempts") as err:
        generate(config, tmp_path / "ds", progress=False)
    assert "4 failed attempts" in str(err.value)
    assert list((tmp_path / "ds" / "shards").iterdir()) == []


def test_wrist_sensors_sample_adaptively_and_expose_in_linear_light():
    config = GenerateConfig(task="fridge", resolution=RES)
    recorder = EpisodeRecorder(config)
    runs = {}
    for ev in (0.0, -4.0):
        sensors = WristSensors(SensorSetup.from_preset(ev, "ideal", "esim"), RES, SUBSTEP_US, episode_seed=4)
        demo = run_demo(recorder.env, 4, sensors, max_frames=16)
        runs[ev] = (demo, sensors)
    demo, sensors = runs[0.0]
    times = np.array(sensors.sample_times_us)
    assert np.all(np.diff(times) > 0) and np.all(times % SUBSTEP_US == 0)
    assert set(demo.t_us.tolist()) <= set(times.tolist())  # every 20 Hz frame is a sample
    max_gap = sensors.setup.sampler.max_interval_us + SUBSTEP_US
    assert np.diff(times).max() <= max_gap
    assert len(times) > demo.num_frames  # moving camera: sub-frame samples between frames
    bright, dark = runs[0.0][1], runs[-4.0][1]
    assert bright.rgb.shape == (demo.num_frames, RES, RES, 3)
    ratio = dark.rgb.astype(float).mean() / bright.rgb.astype(float).mean()
    assert 0.15 < ratio < 0.5  # 1/16 of the light is about 0.28 of the sRGB code value
    # an ideal pixel sees log(eps + I): dimming by 16 keeps most contrast, so events remain
    assert len(dark.events) > 0.3 * len(bright.events) > 0


def test_sampling_settings_set_the_render_schedule():
    recorder = EpisodeRecorder(GenerateConfig(task="fridge", resolution=RES))
    schedules = {}
    for sampling in ("dense", "floor5"):
        sensors = WristSensors(SensorSetup.from_preset(0.0, "ideal", sampling), RES, SUBSTEP_US, episode_seed=4)
        demo = run_demo(recorder.env, 4, sensors, max_frames=8)
        schedules[sampling] = np.array(sensors.sample_times_us)
    end = int(demo.t_us[-1])
    np.testing.assert_array_equal(schedules["dense"], np.arange(0, end + 1, SUBSTEP_US))  # every physics substep
    times = schedules["floor5"]
    assert set(demo.t_us.tolist()) <= set(times.tolist())  # every 20 Hz frame is still a sample
    sub_frame = times[1:] % FRAME_US != 0
    assert sub_frame.any() and (np.diff(times)[sub_frame] >= 5 * SUBSTEP_US).all()  # none sooner than the floor


def test_progress_is_reported_inside_an_episode():
    """Frames, renders and events come every PROGRESS_EVERY_FRAMES frames and add up to what the attempt recorded."""
    reports = []
    setup = SensorSetup.from_preset(-4.0, "default", "floor10")
    config = GenerateConfig(task="laptop", resolution=RES, sensors=setup, max_attempts=1, max_frames=45)
    recorder = EpisodeRecorder(config, lambda *counts: reports.append(counts))
    _, outcome = recorder.record(0)
    assert not outcome.stored  # cut short by max_frames: the counts still come
    sensors = WristSensors(setup, RES, SUBSTEP_US, demo_seed(0, 0, 0))
    run_demo(recorder.env, demo_seed(0, 0, 0), sensors, max_frames=45)
    frames, renders, events = (sum(r[i] for r in reports) for i in range(3))
    assert [r[0] for r in reports] == [PROGRESS_EVERY_FRAMES, PROGRESS_EVERY_FRAMES, 45 - 2 * PROGRESS_EVERY_FRAMES]
    assert (frames, renders, events) == (45, sensors.num_samples, len(sensors.events)) and events > 0


def test_stored_seed_replays_the_episode_for_an_external_preview(umbrella_dark):
    out, _ = umbrella_dark
    ep = Dataset(out).episode(1)
    frames = np.asarray(ep.keysteps.column("frame").to_numpy())
    # raises unless the replay from the stored seed hits the stored keystep frames exactly
    views = keystep_views("umbrella", ep.info["seed"], frames, camera="agentview", size=32, resolution=RES)
    assert views.shape == (len(frames), 32, 32, 3) and views.std() > 10

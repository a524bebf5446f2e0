"""`export-lerobot`: the LeRobotDataset v3.0 layout, values equal to the store's, exact stats, resume and errors."""
import json
import os
import socket

import av
import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cli.data import app
from echo_data.events import episode_volume
from echo_data.export import lerobot_format as fmt
from echo_data.export.lerobot import LeRobotConfig, export_lerobot
from echo_data.export.steps import EpisodeSteps
from echo_data.store import Dataset, DatasetError
from echo_data.store.synthetic import synthetic_dataset
from tests.processes import dead_pid

EPISODES, FRAMES, SIZE = 3, 12, 32


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    return synthetic_dataset(tmp_path_factory.mktemp("lerobot") / "ds", num_episodes=EPISODES, seed=6,
                             num_frames=FRAMES, height=SIZE, width=SIZE, num_keysteps=3)


@pytest.fixture(scope="module")
def export(source):
    out = source.parent / "lerobot"
    result = export_lerobot(source, out, LeRobotConfig(episodes=(0, 2)), progress=False)
    return out, result


def data_table(out):
    return pq.read_table(out / fmt.DATA_PATH.format(chunk_index=0, file_index=0))


def episodes_table(out):
    return pq.read_table(out / fmt.EPISODES_PATH.format(chunk_index=0, file_index=0))


def test_info_json_and_files(export):
    out, result = export
    info = json.loads((out / fmt.INFO_PATH).read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 20 and info["splits"] == {"train": "0:2"}
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (2, 2 * FRAMES, 1)
    f = info["features"]
    assert f[fmt.WRIST]["dtype"] == "video" and f[fmt.WRIST]["shape"] == [SIZE, SIZE, 3]
    assert f[fmt.STATE]["shape"] == [15] and f[fmt.STATE]["names"][:8] == fmt.state_names(0)
    assert f[fmt.ACTION]["names"] == ["dx", "dy", "dz", "drx", "dry", "drz", "gripper_command"]
    assert f[fmt.EVENTS]["shape"] == [6, SIZE, SIZE]
    for template in ("data_path", "events_path"):
        assert (out / info[template].format(chunk_index=0, file_index=0)).is_file()
    assert (out / info["video_path"].format(video_key=fmt.WRIST, chunk_index=0, file_index=0)).is_file()
    assert (result.episodes_written, result.frames, result.timestamps) == (2, 2 * FRAMES, "t_us / 1e6")
    card = (out / "README.md").read_text()
    assert card.startswith("---\n") and "LeRobot" in card and "data_files: data/*/*.parquet" in card
    tasks = pq.read_table(out / fmt.TASKS_PATH)
    assert tasks.to_pydict() == {"task": ["follow the drifting pattern"], "task_index": [0]}
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]


def test_frames_equal_the_store(source, export):
    out, _ = export
    data = data_table(out).to_pydict()
    assert data["index"] == list(range(2 * FRAMES)) and data["episode_index"] == [0] * FRAMES + [1] * FRAMES
    for i, e in enumerate((0, 2)):
        ep = Dataset(source).episode(e)
        steps = EpisodeSteps.of(ep)
        rows = slice(i * FRAMES, (i + 1) * FRAMES)
        want_state = np.concatenate([steps.eef_pos, steps.eef_quat, steps.gripper[:, None], steps.joints], axis=1)
        np.testing.assert_array_equal(np.asarray(data[fmt.STATE][rows], np.float32), want_state)
        np.testing.assert_array_equal(np.asarray(data[fmt.ACTION][rows], np.float32), steps.action)
        np.testing.assert_array_equal(data[fmt.T_US][rows], steps.t_us)
        np.testing.assert_array_equal(data["timestamp"][rows], (steps.t_us / 1e6).astype(np.float32))
        volumes = np.asarray(data[fmt.EVENTS][rows], np.float32)
        assert not volumes[0].any()
        for f in (1, 7):
            np.testing.assert_array_equal(volumes[f], episode_volume(ep, int(ep.t_us[f - 1]), int(ep.t_us[f])))
        assert np.abs(volumes).sum() > 0


def test_video_frames_and_episode_offsets(source, export):
    out, _ = export
    episodes = episodes_table(out).to_pylist()
    with av.open(str(out / fmt.VIDEO_PATH.format(video_key=fmt.WRIST, chunk_index=0, file_index=0))) as c:
        stream = c.streams.video[0]
        assert stream.codec_context.name == "h264" and stream.average_rate == 20
        frames = [(float(fr.pts * stream.time_base), fr.to_ndarray(format="rgb24")) for fr in c.decode(stream)]
    assert len(frames) == 2 * FRAMES
    for i, e in enumerate((0, 2)):
        row = episodes[i]
        assert row["echo/episode"] == e and row["length"] == FRAMES
        assert row["echo/keystep_frames"] == Dataset(source).episode(e).keysteps.column("frame").to_pylist()
        assert row[f"videos/{fmt.WRIST}/from_timestamp"] == pytest.approx(i * FRAMES / 20)
        rgb = Dataset(source).episode(e).rgb()
        for f in range(FRAMES):
            t, frame = frames[i * FRAMES + f]
            assert t == pytest.approx(row[f"videos/{fmt.WRIST}/from_timestamp"] + f / 20, abs=1e-6)
            errors = np.abs(frame.astype(int)[None] - rgb).mean(axis=(1, 2, 3))
            assert errors[f] < 6 and errors.argmin() == f  # 4:2:0 on 32x32 costs ~3.5 levels; the right frame


def test_raw_events_beside(source, export):
    out, _ = export
    events = pq.read_table(out / fmt.EVENTS_PATH.format(chunk_index=0, file_index=0))
    for row in episodes_table(out).to_pylist():
        want = Dataset(source).episode(row["echo/episode"]).all_events()
        got = events.slice(row["events/from_index"], row["events/to_index"] - row["events/from_index"]).to_pydict()
        assert set(got["episode_index"]) == {row["episode_index"]}
        for k, name in zip("txyp", ("t_us", "x", "y", "p")):
            np.testing.assert_array_equal(got[name], getattr(want, k))


def test_stats_are_exact_over_the_frames(source, export):
    out, _ = export
    stats = json.loads((out / fmt.STATS_PATH).read_text())
    data = data_table(out).to_pydict()
    state = np.asarray(data[fmt.STATE], np.float64)
    np.testing.assert_allclose(stats[fmt.STATE]["mean"], state.mean(axis=0), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(stats[fmt.STATE]["std"], state.std(axis=0), rtol=1e-5, atol=1e-9)
    np.testing.assert_array_equal(stats[fmt.STATE]["min"], state.min(axis=0))
    assert stats[fmt.STATE]["count"] == [2 * FRAMES]
    rgb = np.concatenate([Dataset(source).episode(e).rgb() for e in (0, 2)]) / 255.0
    np.testing.assert_allclose(np.asarray(stats[fmt.WRIST]["mean"]).reshape(3), rgb.mean(axis=(0, 1, 2)), rtol=1e-9)
    np.testing.assert_allclose(np.asarray(stats[fmt.WRIST]["std"]).reshape(3), rgb.std(axis=(0, 1, 2)), rtol=1e-9)
    per_episode = episodes_table(out).to_pylist()
    for row in per_episode:  # per episode the quantiles are exact
        ep_rgb = Dataset(source).episode(row["echo/episode"]).rgb() / 255.0
        q50 = np.quantile(ep_rgb.reshape(-1, 3), 0.5, axis=0, method="inverted_cdf")
        np.testing.assert_allclose(np.asarray(row[f"stats/{fmt.WRIST}/q50"]).reshape(3), q50)
    volumes = np.asarray(data[fmt.EVENTS], np.float64)
    np.testing.assert_allclose(np.asarray(stats[fmt.EVENTS]["mean"]).reshape(6), volumes.mean(axis=(0, 2, 3)), atol=1e-12)
    assert set(stats[fmt.EVENTS]) == {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}


def test_a_killed_export_resumes_after_its_last_part(source, tmp_path, monkeypatch):
    from echo_data.export import lerobot

    monkeypatch.setattr(fmt, "DATA_FILE_MB", 0)  # every episode closes its part
    calls = {"n": 0}
    add = lerobot._Part.add

    def add_then_die(self, *args):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return add(self, *args)

    monkeypatch.setattr(lerobot._Part, "add", add_then_die)
    out = tmp_path / "lr"
    with pytest.raises(KeyboardInterrupt):
        export_lerobot(source, out, progress=False)
    assert len(list((out / "meta" / "episodes").rglob("*.parquet"))) == 2
    assert not [p for p in out.rglob(".*") if p.is_file()]  # no temporary file left behind
    host, pid = socket.gethostname(), dead_pid()  # what a SIGKILLed export leaves: temps of a dead process
    dead = [out / fmt.DATA_PATH.format(chunk_index=0, file_index=2), out / "meta" / "info.json",
            out / fmt.VIDEO_PATH.format(video_key=fmt.WRIST, chunk_index=0, file_index=2)]
    dead = [p.with_name(f".{p.name}.tmp-{host}-{pid}") for p in dead]
    live = out / "data" / f".other.parquet.tmp-{host}-{os.getpid()}"
    for p in dead + [live]:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"half")
    monkeypatch.setattr(lerobot._Part, "add", add)
    result = export_lerobot(source, out, progress=False)
    assert [p for p in dead if p.exists()] == [] and live.exists()
    assert (result.episodes_skipped, result.episodes_written) == (2, 1)
    info = json.loads((out / fmt.INFO_PATH).read_text())
    assert info["total_episodes"] == 3
    last = pq.read_table(out / fmt.DATA_PATH.format(chunk_index=0, file_index=2)).to_pydict()
    assert last["index"] == list(range(2 * FRAMES, 3 * FRAMES)) and set(last["episode_index"]) == {2}
    row = pq.read_table(out / fmt.EPISODES_PATH.format(chunk_index=0, file_index=2)).to_pylist()[0]
    assert (row[f"videos/{fmt.WRIST}/file_index"], row[f"videos/{fmt.WRIST}/from_timestamp"]) == (2, 0.0)
    with av.open(str(out / fmt.VIDEO_PATH.format(video_key=fmt.WRIST, chunk_index=0, file_index=2))) as c:
        assert c.streams.video[0].frames == FRAMES


def test_other_parameters_are_refused_unless_overwrite(source, tmp_path):
    out = tmp_path / "lr"
    export_lerobot(source, out, LeRobotConfig(episodes=(1,), bins=0), progress=False)
    assert fmt.EVENTS not in json.loads((out / fmt.INFO_PATH).read_text())["features"]
    with pytest.raises(DatasetError, match="other parameters"):
        export_lerobot(source, out, LeRobotConfig(episodes=(1,)), progress=False)
    export_lerobot(source, out, LeRobotConfig(episodes=(1,)), overwrite=True, progress=False)
    assert fmt.EVENTS in json.loads((out / fmt.INFO_PATH).read_text())["features"]
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(DatasetError, match="not a LeRobot export"):
        export_lerobot(source, tmp_path / "other", progress=False)


def test_cli_summary_and_one_line_errors(source, tmp_path):
    runner = CliRunner()
    result = runner.invoke(app, ["export-lerobot", str(source), "--out", str(tmp_path / "lr"), "--episodes", "1"])
    assert result.exit_code == 0 and result.stdout.startswith(f"exported 1 episodes, {FRAMES} frames")
    result = runner.invoke(app, ["export-lerobot", str(source), "--out", str(tmp_path / "x"), "--episodes", "7"])
    assert result.exit_code == 1 and result.stderr.strip().splitlines() == [
        f"error: {source}: no episode 7 (episodes here: 0, 1, 2)"]
    result = runner.invoke(app, ["export-lerobot", str(source), "--out", str(tmp_path / "no" / "lr")])
    assert result.exit_code == 1 and "no such folder" in result.stderr


def test_an_irregular_clock_gets_nominal_timestamps_and_keeps_t_us(tmp_path):
    """Frames 0.3 ms off the 20 Hz grid are past LeRobot's 0.1 ms video tolerance: timestamp = frame / fps."""
    import dataclasses

    from echo_data.store.synthetic import synthetic_config, synthetic_episode
    from echo_data.store.writer import DatasetWriter

    ep = synthetic_episode(0, 2, num_frames=8, height=16, width=16, num_keysteps=2)
    jitter = np.array([0, 300, -300, 0, 250, 0, -200, 0], np.int64)
    writer = DatasetWriter(tmp_path / "ds", synthetic_config(2, 8, 16, 16, 2), rgb_size=(16, 16), event_size=(16, 16))
    writer.write_shard([dataclasses.replace(ep, t_us=ep.t_us + jitter)])
    writer.finish()
    result = export_lerobot(tmp_path / "ds", tmp_path / "lr", progress=False)
    assert result.timestamps.startswith("frame_index / fps")
    data = data_table(tmp_path / "lr").to_pydict()
    np.testing.assert_array_equal(data["timestamp"], (np.arange(8) / 20).astype(np.float32))
    np.testing.assert_array_equal(data[fmt.T_US], ep.t_us + jitter)

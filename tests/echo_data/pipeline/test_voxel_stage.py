"""`echo-data voxelize`: stored volumes per keystep / per frame, resume, parameter conflicts, validate, CLI."""
import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.data import app
from echo_data.events import (
    episode_volume,
    interval_windows,
    keystep_window,
    stored_to_volume,
    stored_volumes,
    voxelize,
)
from echo_data.pipeline.voxelize_stage import STAGE_NAME, VoxelizeConfig, voxelize_dataset
from echo_data.store import Dataset, StageConflict
from echo_data.store.validate import validate_dataset
from echo_data.store.synthetic import FRAME_INTERVAL_US, synthetic_dataset

SIZE = 32


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """3 episodes in 2 shards (the first shard holds two episodes, so row offsets matter)."""
    return synthetic_dataset(tmp_path_factory.mktemp("syn") / "ds", num_episodes=3, seed=5, episodes_per_shard=2,
                             num_frames=24, height=SIZE, width=SIZE, num_keysteps=5)


@pytest.fixture
def dataset(source, tmp_path):
    return shutil.copytree(source, tmp_path / "ds")


def full_scan_volume(ep, t0, t1, bins=6):
    """The window's volume from the episode's whole event stream (no reader binary search)."""
    ev = ep.all_events()
    return voxelize(ev.t, ev.x, ev.y, ev.p, t0, t1, bins, SIZE, SIZE)


def test_keystep_volumes_follow_keysteps_rows(dataset):
    summary = voxelize_dataset(dataset, progress=False)
    assert (summary.shards_written, summary.shards_skipped, summary.volumes) == (2, 0, 15)
    ds = Dataset(dataset)
    assert ds.meta["stages"][STAGE_NAME]["params"] == {"bins": 6, "window": "keystep", "interval_us": None}
    assert ds.meta["stages"][STAGE_NAME]["arrays"] == {"voxels": "keysteps"}
    nonzero = 0
    for shard in ds.shards:
        raw = shard.array("voxels")
        assert raw.dtype == np.int8 and raw.shape == (shard.keysteps.num_rows, 6, SIZE, SIZE)
    for eid in ds.episode_ids:
        ep = ds.episode(eid)
        stored = stored_volumes(ep)
        assert stored.dtype == np.float32 and stored.shape == (ep.num_keysteps, 6, SIZE, SIZE)
        assert not stored[0].any()  # keystep 0 has an empty window
        for k in range(ep.num_keysteps):
            t0, t1 = keystep_window(ep.keysteps, k)
            on_the_fly = episode_volume(ep, t0, t1)
            np.testing.assert_array_equal(stored[k], on_the_fly)
            if k:
                np.testing.assert_array_equal(on_the_fly, full_scan_volume(ep, t0, t1))
        np.testing.assert_array_equal(stored_to_volume(ep.stage_rows("voxels")), stored)
        nonzero += int(np.count_nonzero(stored))
    assert nonzero > 1000  # the drifting pattern does make events
    assert validate_dataset(dataset) == []


def test_interval_volumes_one_per_frame(dataset):
    voxelize_dataset(dataset, VoxelizeConfig(window="interval"), progress=False)
    ds = Dataset(dataset)
    ep = ds.episode(2)
    stored = stored_volumes(ep)
    assert stored.shape == (ep.num_frames, 6, SIZE, SIZE)
    assert not stored[0].any()
    for f in (1, 7, ep.num_frames - 1):
        np.testing.assert_array_equal(stored[f], full_scan_volume(ep, ep.t_us[f - 1], ep.t_us[f]))
    assert validate_dataset(dataset) == []

    length = 5 * FRAME_INTERVAL_US // 2
    voxelize_dataset(dataset, VoxelizeConfig(window="interval", interval_us=length), overwrite=True, progress=False)
    ep = Dataset(dataset).episode(1)
    stored = stored_volumes(ep)
    windows = interval_windows(ep.t_us, length)
    assert tuple(windows[1]) == (ep.t_us[0], ep.t_us[1])  # clipped at the episode start
    for f in (1, 2, 3, 10):
        np.testing.assert_array_equal(stored[f], full_scan_volume(ep, *windows[f]))
        np.testing.assert_array_equal(stored[f], episode_volume(ep, *windows[f]))


def test_rerun_resumes_and_skips_finished_shards(dataset):
    voxelize_dataset(dataset, progress=False)
    first = [s.array("voxels").read() for s in Dataset(dataset).shards]
    again = voxelize_dataset(dataset, progress=False)
    assert (again.shards_written, again.shards_skipped) == (0, 2)
    # a run killed before the second shard: its array never appeared
    shutil.rmtree(Dataset(dataset).shards[1].path / "arrays.zarr" / "voxels")
    resumed = voxelize_dataset(dataset, progress=False)
    assert (resumed.shards_written, resumed.shards_skipped) == (1, 1)
    for before, shard in zip(first, Dataset(dataset).shards):
        np.testing.assert_array_equal(shard.array("voxels").read(), before)
    assert validate_dataset(dataset) == []


def test_other_parameters_conflict_unless_overwrite(dataset):
    voxelize_dataset(dataset, progress=False)
    with pytest.raises(StageConflict, match="--overwrite"):
        voxelize_dataset(dataset, VoxelizeConfig(bins=4), progress=False)
    summary = voxelize_dataset(dataset, VoxelizeConfig(bins=4), overwrite=True, progress=False)
    assert summary.shards_written == 2
    ds = Dataset(dataset)
    assert ds.meta["stages"][STAGE_NAME]["params"]["bins"] == 4
    ep = ds.episode(0)
    t0, t1 = keystep_window(ep.keysteps, 2)
    np.testing.assert_array_equal(stored_volumes(ep)[2], episode_volume(ep, t0, t1, bins=4))
    assert validate_dataset(dataset) == []


def test_on_the_fly_window_edge_cases(dataset):
    ep = Dataset(dataset).episode(0)
    assert not episode_volume(ep, 1000, 1000).any()
    with pytest.raises(ValueError, match="reversed"):
        episode_volume(ep, 2000, 1000)


@pytest.mark.parametrize("kwargs,match", [
    ({"bins": 0}, "--bins"),
    ({"window": "segment"}, "--window"),
    ({"interval_us": 1000}, "--interval-us applies only"),
    ({"window": "interval", "interval_us": 0}, "--interval-us must be"),
])
def test_config_rejects_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        VoxelizeConfig(**kwargs)


def test_cli(dataset, tmp_path):
    runner = CliRunner()
    result = runner.invoke(app, ["voxelize", str(dataset)])
    assert result.exit_code == 0, result.output
    assert "voxelized 2 shards" in result.output and "15 volumes" in result.output

    result = runner.invoke(app, ["voxelize", str(dataset), "--bins", "3"])
    assert result.exit_code == 1
    assert "error:" in result.output and "dataset.json" in result.output and "--overwrite" in result.output
    assert "Traceback" not in result.output

    result = runner.invoke(app, ["voxelize", str(dataset), "--window", "interval", "--overwrite"])
    assert result.exit_code == 0, result.output
    assert json.loads((dataset / "dataset.json").read_text())["stages"][STAGE_NAME]["arrays"] == {"voxels": "frames"}

    result = runner.invoke(app, ["voxelize", str(dataset), "--interval-us", "100"])
    assert result.exit_code == 2 and "--interval-us" in result.output

    result = runner.invoke(app, ["voxelize", str(tmp_path / "missing")])
    assert result.exit_code == 1 and "no such dataset directory" in result.output


def test_events_outside_the_recorded_sensor_are_a_dataset_error(dataset):
    meta = json.loads((dataset / "dataset.json").read_text())
    meta["event_size"] = [SIZE // 2, SIZE // 2]
    (dataset / "dataset.json").write_text(json.dumps(meta))
    result = CliRunner().invoke(app, ["voxelize", str(dataset)])
    assert result.exit_code == 1
    assert "error:" in result.output and "arrays.zarr" in result.output and "outside the 16x16 sensor" in result.output
    assert not any((s / "arrays.zarr" / "voxels").exists() for s in (dataset / "shards").iterdir())

"""echo_data.open_dataset: episodes, frames, events, tables and stored stage arrays against the store's own arrays."""
from __future__ import annotations

import numpy as np
import pytest

import echo_data
from echo_data.store import Dataset, DatasetError
from echo_data.store.synthetic import synthetic_episode


@pytest.fixture(scope="module")
def staged(dataset_factory):
    return dataset_factory(num_episodes=3, size=32, num_frames=20, num_keysteps=4, voxels=True)


@pytest.fixture(scope="module")
def bare(dataset_factory):
    return dataset_factory(num_episodes=2, size=32, num_frames=20, num_keysteps=4, teacher=False)


def test_episodes_frames_and_events_are_the_written_ones(bare):
    ds = echo_data.open_dataset(bare)
    assert len(ds) == 2 and [ep.id for ep in ds] == [0, 1] and ds.rgb_size == (32, 32)
    ep = ds.episode(1)
    written = synthetic_episode(1, 0, num_frames=20, height=32, width=32, num_keysteps=4)
    assert ep.rgb.shape == (20, 32, 32, 3) and ep.rgb.dtype == np.uint8
    assert np.array_equal(np.asarray(ep.rgb), written.rgb)
    assert np.array_equal(ep.rgb[3:7], written.rgb[3:7]) and np.array_equal(ep.rgb[[5, 2]], written.rgb[[5, 2]])
    assert np.array_equal(ep.rgb[-1], written.rgb[-1]) and np.array_equal(ep.rgb[::4], written.rgb[::4])
    assert np.array_equal(ep.t_us, written.t_us)
    t0, t1 = int(written.t_us[4]) + 1234, int(written.t_us[9]) - 17
    t, x, y, p = ep.events(t0, t1)
    keep = (written.events.t >= t0) & (written.events.t < t1)
    assert keep.sum() > 0 and np.array_equal(t, written.events.t[keep]) and np.array_equal(p, written.events.p[keep])
    assert np.array_equal(x, written.events.x[keep]) and np.array_equal(y, written.events.y[keep])
    assert len(ep.events()) == len(written.events)
    assert ep.steps.num_rows == 20 and ep.keysteps.num_rows == 4
    with pytest.raises(IndexError, match="2 episodes"):
        ds.episode(2)
    assert ds.episode_with_id(1).id == 1 and np.array_equal(ds.episode_with_id(1).t_us, ep.t_us)
    with pytest.raises(DatasetError, match="episode 7"):
        ds.episode_with_id(7)


def test_stage_arrays_and_their_absence(bare, staged):
    ep = echo_data.open_dataset(bare).episode(0)
    assert not ep.has_voxels() and not ep.has_teacher()
    with pytest.raises(DatasetError, match="echo-data voxelize"):
        ep.voxels()
    with pytest.raises(DatasetError, match="echo-data cache-teacher"):
        ep.teacher()
    ep = echo_data.open_dataset(staged).episode(2)
    store = Dataset(staged).episode(2)
    assert ep.voxels().shape == (4, 6, 32, 32) and ep.voxels().dtype == np.float32
    assert ep.teacher().shape == (4, 256, 256) and ep.teacher().dtype == np.float16
    assert np.array_equal(ep.teacher()[3], store.stage_rows("teacher/features")[3])
    for k in range(4):  # a stored row is the very volume of its keystep segment
        t0, t1 = (ep.keysteps.column(c)[k].as_py() for c in ("segment_t0_us", "segment_t1_us"))
        assert np.array_equal(ep.voxels()[k], ep.volume(t0, t1) if t1 > t0 else np.zeros((6, 32, 32), np.float32))
        assert ep.stored_volume_row(t0, t1) == k and np.array_equal(ep.window_volume(t0, t1), ep.voxels()[k])
    assert ep.stored_volume_row(0, 1) is None and ep.stored_volume_row(t0, t1, bins=5) is None


def test_a_directory_that_is_not_a_dataset_names_the_file(tmp_path):
    with pytest.raises(DatasetError, match="dataset.json"):
        echo_data.open_dataset(tmp_path)

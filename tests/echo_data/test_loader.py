"""The shared torch loader: delta timestamps, event windows, packed collate, DataLoader workers."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

import echo_data
from echo_data.loader import (EpisodeSelection, EventWindow, FrameSamples, StreamOrder, collate, nearest_frames,
                              split_episodes)


@pytest.fixture(scope="module")
def roots(dataset_factory):
    return [dataset_factory(num_episodes=2, size=32, num_frames=20, num_keysteps=4, teacher=False),
            dataset_factory(num_episodes=1, size=32, num_frames=12, num_keysteps=3, teacher=False, seed=9)]


def test_items_cover_every_frame_with_delta_timestamps_and_padding(roots):
    samples = FrameSamples(roots, delta_timestamps={"rgb": [-0.1, 0.0], "action": [0.0, 0.05, 0.1]})
    assert len(samples) == 20 * 2 + 12
    ep = echo_data.open_dataset(roots[1]).episode(0)
    item = samples[40 + 11]  # dataset 1, last frame
    assert (item["dataset"], item["episode"], item["frame"]) == (1, 0, 11)
    assert item["rgb"].shape == (2, 32, 32, 3) and np.array_equal(item["rgb"][0].numpy(), ep.rgb[9])
    assert item["rgb_is_pad"].tolist() == [False, False] and item["action_is_pad"].tolist() == [False, True, True]
    action = np.asarray(ep.steps.column("action").to_pylist(), np.float32)
    assert np.array_equal(item["action"].numpy(), action[[11, 11, 11]])
    first = samples[0]
    assert first["rgb_is_pad"].tolist() == [True, False] and first["state"].shape == (8,)


def test_nearest_frames_rounds_to_the_closer_frame():
    t = np.array([0, 50_000, 100_000])
    index, pad = nearest_frames(t, np.array([-1, 24_999, 25_001, 100_000, 130_000]))
    assert index.tolist() == [0, 0, 1, 2, 2] and pad.tolist() == [True, False, False, False, True]


@pytest.mark.parametrize("window, expected", [
    (EventWindow("keystep"), lambda t, k, f: (t[k[np.searchsorted(k, f) - 1]] if f > 0 else t[f], t[f])),
    (EventWindow("intervals", intervals=3), lambda t, k, f: (t[max(f - 3, 0)], t[f])),
    (EventWindow("duration", duration_us=70_000), lambda t, k, f: (max(t[f] - 70_000, 0), t[f])),
])
def test_event_windows_end_at_the_frame(roots, window, expected):
    samples = FrameSamples(roots[:1], events=window)
    ep = echo_data.open_dataset(roots[0]).episode(0)
    t, k = ep.t_us, ep.keysteps.column("frame").to_numpy()
    for f in (0, 1, 6, 7, 13, 19):
        item = samples[f]
        t0, t1 = expected(t, k, f)
        assert item["event_window_us"].tolist() == [t0, t1]
        assert np.array_equal(item["events"]["t"].numpy(), ep.events(t0, t1).t)


def test_collate_packs_ragged_events_with_offsets_and_workers_agree(roots):
    samples = FrameSamples(roots, delta_timestamps={"state": [-0.05, 0.0]}, events=EventWindow("intervals", 2))
    picks = [3, 0, 25, 51]
    batch = collate([samples[i] for i in picks])
    o = batch["events"]["offsets"]
    assert o.tolist()[0] == 0 and len(o) == 5 and batch["state"].shape == (4, 2, 8)
    for b, i in enumerate(picks):
        assert torch.equal(batch["events"]["x"][o[b]:o[b + 1]], samples[i]["events"]["x"])
    loader = DataLoader(samples, batch_size=4, num_workers=2, collate_fn=collate,
                        sampler=torch.utils.data.SequentialSampler(samples))
    for b, got in enumerate(loader):
        want = collate([samples[i] for i in range(4 * b, min(4 * b + 4, len(samples)))])
        assert torch.equal(got["events"]["t"], want["events"]["t"]) and torch.equal(got["rgb"], want["rgb"])
        if b == 2:
            break


def test_selection_split_and_stream_order(roots):
    train, held = split_episodes(roots[:1], 0.5)
    assert train.episodes == ((0,),) and held.episodes == ((1,),)
    assert EpisodeSelection.all(roots).count() == 3
    order = StreamOrder(5, seed=3)
    epoch0 = [order(p) for p in range(5)]
    assert sorted(epoch0) == list(range(5)) and [order(p) for p in range(5, 10)] != epoch0
    assert [StreamOrder(5, 3, shuffle=False)(p) for p in range(7)] == [0, 1, 2, 3, 4, 0, 1]
    with pytest.raises(ValueError, match="delta_timestamps"):
        FrameSamples(roots, delta_timestamps={"image": [0.0]})
    with pytest.raises(ValueError, match="event window kind"):
        EventWindow("segment")

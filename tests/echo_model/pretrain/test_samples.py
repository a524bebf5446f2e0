"""Pretraining samples from synthetic datasets: content against references, determinism, splits, errors."""
from __future__ import annotations

import collections
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from echo_data.events import reverse
from echo_data.loader import EpisodeSelection, split_episodes
from echo_data.store import Dataset, DatasetError
from echo_data.store.synthetic import synthetic_dataset
from echo_model.pretrain.config import PretrainDataConfig
from echo_model.pretrain.samples import PretrainSamples
from echo_model.training.loop import StreamBatches
from tests.dataset_factories import TEACHER_ARRAY, make_dataset

@pytest.fixture(scope="module")
def dataset(dataset_factory) -> Path:
    return dataset_factory()


def all_of(root: Path) -> EpisodeSelection:
    return EpisodeSelection((root,), (tuple(Dataset(root).episode_ids),))


def reference_volume(events, t0: int, t1: int, bins: int, height: int, width: int) -> np.ndarray:
    """Straightforward numpy voxelization of a whole episode's events: the definition, no binary search."""
    t, x, y, p = (np.asarray(a).astype(np.int64) for a in (events.t, events.x, events.y, events.p))
    keep = (t >= t0) & (t < t1)
    counts = np.zeros((bins, height, width), np.int64)
    b = ((t[keep] - t0) * bins) // (t1 - t0)
    np.add.at(counts, (b, y[keep], x[keep]), np.where(p[keep] > 0, 1, -1))
    return np.clip(counts, -2, 2).astype(np.float32) / 2


def test_a_sample_matches_the_stored_features_and_a_reference_voxelization(dataset):
    samples = PretrainSamples(all_of(dataset), seed=3)
    ds = Dataset(dataset)
    for position in range(0, 30, 7):
        s = samples[position]
        e, k, delta = int(s["episode"]), int(s["keystep"]), int(s["delta"])
        ep = ds.episode(e)
        features = ep.stage_rows(TEACHER_ARRAY)
        assert s["u_t"].dtype == torch.float16 and s["u_t"].shape == (256, 256)
        assert np.array_equal(s["u_t"].numpy(), features[k])
        assert np.array_equal(s["u_next"].numpy(), features[k + delta])
        key_t = ep.keysteps.column("t_us").to_numpy()
        t0, t1 = s["window_us"].tolist()
        assert (t0, t1) == (key_t[k], key_t[k + delta])  # the span from keystep k to k + delta
        events = ep.all_events()
        assert np.array_equal(s["v_anc"].numpy(), reference_volume(events, t0, t1, 6, 64, 64))
        assert s["v_anc"].abs().sum() > 0  # the synthetic pattern moves: the window has events
        p0, p1 = s["pos_window_us"].tolist()
        assert p1 == t1 and 0.8 * (t1 - t0) - 1 <= p1 - p0 <= 1.2 * (t1 - t0) + 1 and p0 >= key_t[0]
        assert np.array_equal(s["v_pos"].numpy(), reference_volume(events, p0, p1, 6, 64, 64))
        assert np.array_equal(s["v_rev"].numpy(), reverse(s["v_anc"].numpy()))
        assert torch.equal(s["v_rev"], -s["v_anc"].flip(0))


def test_deltas_stay_inside_the_episode_and_are_uniform_among_those_that_exist(dataset):
    samples = PretrainSamples(all_of(dataset), seed=0)
    counts = collections.defaultdict(collections.Counter)
    num_keysteps = {e: Dataset(dataset).episode(e).num_keysteps for e in Dataset(dataset).episode_ids}
    for position in range(len(samples) * 40):
        s = samples[position]
        k, delta = int(s["keystep"]), int(s["delta"])
        assert delta in (1, 2, 3) and k + delta < num_keysteps[int(s["episode"])]
        counts[k][delta] += 1
    assert set(counts[0]) == {1, 2, 3} and min(counts[0].values()) > 0.25 * sum(counts[0].values())
    last = max(counts)  # the last pair only has delta 1
    assert set(counts[last]) == {1}


def test_each_epoch_visits_every_pair_once_in_a_seeded_order(dataset):
    a = PretrainSamples(all_of(dataset), seed=1)
    n = len(a)
    assert n == 4 * 4  # 4 episodes x (5 keysteps - 1)
    epoch0 = [a.pair(p) for p in range(n)]
    epoch1 = [a.pair(p) for p in range(n, 2 * n)]
    assert sorted(epoch0) == sorted(epoch1) == sorted(set(epoch0)) and len(set(epoch0)) == n
    assert epoch0 != epoch1
    assert epoch0 == [PretrainSamples(all_of(dataset), seed=1).pair(p) for p in range(n)]
    assert epoch0 != [PretrainSamples(all_of(dataset), seed=2).pair(p) for p in range(n)]
    ordered = PretrainSamples(all_of(dataset), seed=1, shuffle=False)
    assert [ordered.pair(p) for p in range(n)] == [tuple(int(v) for v in r) for r in ordered.pairs]


def test_same_samples_with_and_without_workers_and_stores_open_only_in_workers(dataset):
    samples = PretrainSamples(all_of(dataset), seed=5)
    state = pickle.loads(pickle.dumps(samples)).cache.__dict__
    assert state["_datasets"] == {} and state["_episodes"] == {}

    def batches(workers):
        loader = DataLoader(samples, batch_sampler=StreamBatches(3, 0, 4), num_workers=workers)
        return [b for b in loader]

    in_workers = batches(2)
    assert samples.cache._datasets == {}  # the parent process never opened a store
    for a, b in zip(in_workers, batches(0)):
        for key in a:
            assert torch.equal(a[key], b[key]), key


def test_stream_batches_split_the_global_batch_over_ranks_and_resume_in_place():
    one = list(StreamBatches(4, 0, 3))
    assert one == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]]
    r0, r1 = list(StreamBatches(2, 0, 3, rank=0, world_size=2)), list(StreamBatches(2, 0, 3, rank=1, world_size=2))
    assert [a + b for a, b in zip(r0, r1)] == one
    assert list(StreamBatches(4, 1, 3)) == one[1:]
    assert len(StreamBatches(4, 5, 9)) == 4


def test_split_holds_out_the_last_episodes(dataset):
    train, held = split_episodes([dataset], 0.25)
    assert train.episodes == ((0, 1, 2),) and held.episodes == ((3,),)
    train, held = split_episodes([dataset], 0.0)
    assert train.episodes == ((0, 1, 2, 3),) and held.count() == 0
    with pytest.raises(ValueError, match="holdout"):
        split_episodes([dataset], 1.0)


def test_too_few_episodes_to_hold_out_is_an_error(tmp_path):
    root = make_dataset(tmp_path / "one", num_episodes=1)
    with pytest.raises(DatasetError, match="--holdout 0"):
        split_episodes([root], 0.2)


def test_missing_teacher_features_name_the_file_and_the_stage(tmp_path):
    root = synthetic_dataset(tmp_path / "bare", num_episodes=2)
    with pytest.raises(DatasetError) as info:
        PretrainSamples(all_of(root))
    assert "dataset.json" in str(info.value) and "cache-teacher" in str(info.value)


def test_datasets_of_different_event_sizes_are_refused(tmp_path, dataset):
    other = make_dataset(tmp_path / "wide", num_episodes=1, size=128)
    with pytest.raises(DatasetError, match="event sizes differ"):
        PretrainSamples(EpisodeSelection((dataset, other), ((0,), (0,))))


def test_positive_view_jitter_follows_the_config(dataset):
    samples = PretrainSamples(all_of(dataset), PretrainDataConfig(max_jitter=0.0), seed=0)
    for position in range(8):
        s = samples[position]
        assert torch.equal(s["pos_window_us"], s["window_us"]) and torch.equal(s["v_pos"], s["v_anc"])

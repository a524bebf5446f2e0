"""Pretraining samples over one or more format v1 datasets (paper Sec. IV-B, V-A).

A sample is a keystep pair (k, k + delta), delta drawn uniformly from the configured deltas that stay inside
the episode:

    u_t, u_next   (T, C) float16   teacher features of keystep k and k + delta, as stored (T = 256, C = 256)
    v_anc         (6, He, We) float32   events of [t_us(k), t_us(k + delta)), voxelized on the fly
    v_pos         (6, He, We) float32   the same window with its duration jittered by up to 20% (end fixed)
    v_rev         (6, He, We) float32   reverse(v_anc) = -Flip(v_anc)
    dataset, episode, keystep, delta    int64 identifiers
    window_us, pos_window_us            (2,) int64 [t0, t1) of v_anc and of v_pos, us

Items are addressed by a position p in an endless stream (echo_data.loader.StreamOrder): epoch p // n visits
every pair once in an order seeded by (seed, epoch); the delta and the jitter of item p are drawn from a generator
seeded by (seed, p). The same seed gives the same samples whatever the number of workers or ranks, and a resumed
run continues the stream where it stopped. Datasets are opened lazily in each worker process
(echo_data.loader.EpisodeCache).

Prepared shards: the teacher features are always the stored ones (`echo-data cache-teacher`); where
`echo-data voxelize` stored keystep volumes, v_anc of a one-segment pair (delta = 1) is read from them, bit-identical
to voxelizing it (the other windows do not exist in the store and are voxelized on the fly).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset as TorchDataset

from echo_data.events.reverse import reverse
from echo_data.events.windows import jittered_window, span_window
from echo_data.loader import EpisodeCache, EpisodeSelection, StreamOrder
from echo_data.store import Dataset, DatasetError
from echo_data.store.layout import DATASET_JSON
from echo_model.pretrain.config import PretrainDataConfig


class PretrainSamples(TorchDataset):
    """Map-style dataset of pretraining samples; `samples[p]` for any position p >= 0 (see the module doc).

    shuffle=False visits the pairs in index order every epoch (used for the held-out report).
    Raises DatasetError when a dataset lacks teacher features, the event sizes differ, or no pair exists.
    """

    def __init__(self, selection: EpisodeSelection, config: PretrainDataConfig = PretrainDataConfig(), seed: int = 0,
                 shuffle: bool = True):
        self.selection, self.config, self.seed, self.shuffle = selection, config, seed, shuffle
        if not config.deltas or min(config.deltas) < 1:
            raise ValueError(f"deltas must be positive keystep counts, got {config.deltas}")
        pairs, self.keystep_t_us, sizes, shapes = [], {}, set(), set()
        for d, (root, ids) in enumerate(zip(selection.roots, selection.episodes)):
            ds = Dataset(root)
            sizes.add(tuple(ds.event_size))
            if ids:
                shapes.add(_teacher_shape(ds, config.teacher_array))
            for e in ids:
                t = ds.episode(e).keysteps.column("t_us").to_numpy()
                self.keystep_t_us[(d, e)] = t
                pairs.extend((d, e, k) for k in range(len(t) - min(config.deltas)))
        if len(sizes) > 1:
            raise DatasetError(selection.roots[0], f"event sizes differ between datasets: {sorted(sizes)}",
                               "pretrain on datasets of one event sensor size at a time")
        if len(shapes) > 1:
            raise DatasetError(selection.roots[0], f"teacher feature shapes differ between datasets: {sorted(shapes)}",
                               "cache the teacher features of every dataset with the same settings")
        if not pairs:
            raise DatasetError(selection.roots[0] if selection.roots else Path("."),
                               f"no keystep pairs with delta in {config.deltas} in the selected episodes",
                               "use episodes with at least two keysteps")
        self.pairs = np.asarray(pairs, np.int64)  # (n, 3): dataset, episode, keystep
        self.event_size = sizes.pop()
        self.teacher_shape = shapes.pop()  # (T, C)
        self.cache = EpisodeCache(selection.roots)
        self.order = StreamOrder(len(self.pairs), seed, shuffle)

    def __len__(self) -> int:
        """Pairs per epoch."""
        return len(self.pairs)

    def prepared(self) -> list[dict]:
        """Per dataset, which prepared arrays the samples read (what run.json records)."""
        return [{"teacher": "stored", "voxels": "stored (delta = 1 anchors)" if self._has_voxels(d) else "computed"}
                for d in range(len(self.selection.roots))]

    @property
    def volume_source(self) -> str:
        stored = [self._has_voxels(d) for d in range(len(self.selection.roots))]
        return "stored where one segment long" if all(stored) else "stored in part" if any(stored) else "computed"

    def _has_voxels(self, d: int) -> bool:
        """Whether every selected episode of dataset d has the stored volume of its first keystep segment."""
        for e in self.selection.episodes[d]:
            t = self.keystep_t_us[(d, e)]
            if self.cache.episode(d, e).stored_volume_row(int(t[0]), int(t[1]), self.config.bins) is None:
                return False
        return bool(self.selection.episodes[d])

    def pair(self, position: int) -> tuple[int, int, int]:
        """(dataset, episode, keystep) of stream position p."""
        d, e, k = (int(v) for v in self.pairs[self.order(position)])
        return d, e, k

    def __getitem__(self, position: int) -> dict[str, torch.Tensor]:
        cfg = self.config
        d, e, k = self.pair(position)
        rng = np.random.default_rng([self.seed, int(position)])
        t_keys = self.keystep_t_us[(d, e)]
        valid = [x for x in cfg.deltas if k + x < len(t_keys)]
        delta = valid[int(rng.integers(len(valid)))]
        keysteps = {"t_us": t_keys}
        t0, t1 = span_window(keysteps, k, delta)
        p0, p1 = jittered_window(t0, t1, rng, cfg.max_jitter, t_min=int(t_keys[0]))
        ep = self.cache.episode(d, e)
        features = ep.stage_array(cfg.teacher_array)
        v_anc = ep.window_volume(t0, t1, cfg.bins)
        return {
            "u_t": torch.from_numpy(np.asarray(features[k])),
            "u_next": torch.from_numpy(np.asarray(features[k + delta])),
            "v_anc": torch.from_numpy(v_anc),
            "v_pos": torch.from_numpy(ep.volume(p0, p1, cfg.bins)),
            "v_rev": torch.from_numpy(np.ascontiguousarray(reverse(v_anc))),
            "dataset": torch.tensor(d), "episode": torch.tensor(e), "keystep": torch.tensor(k),
            "delta": torch.tensor(delta),
            "window_us": torch.tensor([t0, t1]), "pos_window_us": torch.tensor([p0, p1]),
        }


def _teacher_shape(ds: Dataset, array: str) -> tuple[int, ...]:
    """(T, C) of the dataset's teacher features; DatasetError when the stage has not run on every shard."""
    if ds.stage_array_rows(array) != "keysteps":
        raise DatasetError(ds.root / DATASET_JSON, f"'{array}' follows frames, pretraining needs one row per keystep",
                           "cache the teacher features per keystep (echo-data cache-teacher)")
    shapes = set()
    for shard in ds.shards:
        if not shard.has_array(array):
            raise DatasetError(shard.path, f"no '{array}' array", f"run echo-data cache-teacher {ds.root} (it resumes)")
        shapes.add(tuple(shard.array(array).shape[1:]))
    if len(shapes) > 1:
        raise DatasetError(ds.root, f"shards hold '{array}' of different shapes {sorted(shapes)}",
                           f"rerun echo-data cache-teacher {ds.root} --overwrite")
    return shapes.pop()

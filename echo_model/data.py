"""Pretraining samples over one or more format v1 datasets (paper Sec. IV-B, V-A).

A sample is a keystep pair (k, k + delta), delta drawn uniformly from the configured deltas that stay inside
the episode:

    u_t, u_next   (T, C) float16   teacher features of keystep k and k + delta, as stored (T = 256, C = 256)
    v_anc         (6, He, We) float32   events of [t_us(k), t_us(k + delta)), voxelized on the fly
    v_pos         (6, He, We) float32   the same window with its duration jittered by up to 20% (end fixed)
    v_rev         (6, He, We) float32   reverse(v_anc) = -Flip(v_anc)
    dataset, episode, keystep, delta    int64 identifiers
    window_us, pos_window_us            (2,) int64 [t0, t1) of v_anc and of v_pos, us

Items are addressed by a position p in an endless stream: epoch p // n visits every pair once in an order
seeded by (seed, epoch); the delta and the jitter of item p are drawn from a generator seeded by (seed, p).
The same seed gives the same samples whatever the number of workers or ranks, and a resumed run continues
the stream where it stopped. Datasets are opened lazily in each worker process (zarr keeps an event loop
thread, which must not cross a fork).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset as TorchDataset

from echo_data.events import episode_volume, jittered_window, reverse, span_window
from echo_data.store import Dataset, DatasetError, EpisodeReader
from echo_data.store.layout import DATASET_JSON
from echo_model.config import PretrainDataConfig


@dataclass(frozen=True)
class EpisodeSelection:
    """Which episodes of which dataset directories a sample set draws from."""

    roots: tuple[Path, ...]
    episodes: tuple[tuple[int, ...], ...]  # per root, sorted episode ids

    def count(self) -> int:
        return sum(len(e) for e in self.episodes)


def split_episodes(roots: list[Path | str], holdout: float) -> tuple[EpisodeSelection, EpisodeSelection]:
    """(train, held-out): the last ceil(holdout * n) episode ids of each dataset are held out (the paper trains on
    episodes 0-99 and evaluates on 100-124). holdout = 0 gives an empty held-out selection."""
    if not 0.0 <= holdout < 1.0:
        raise ValueError(f"holdout must be in [0, 1), got {holdout}")
    roots = tuple(Path(r) for r in roots)
    train, held = [], []
    for root in roots:
        ids = sorted(Dataset(root).episode_ids)
        n_held = math.ceil(holdout * len(ids))
        if len(ids) - n_held < 1 or (holdout > 0 and n_held < 1):
            raise DatasetError(root, f"{len(ids)} episode(s) cannot be split into training and held-out episodes",
                               "generate more episodes or pass --holdout 0")
        train.append(tuple(ids[: len(ids) - n_held]))
        held.append(tuple(ids[len(ids) - n_held:]))
    return EpisodeSelection(roots, tuple(train)), EpisodeSelection(roots, tuple(held))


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
        self._pid = None
        self._datasets: dict[int, Dataset] = {}
        self._episodes: dict[tuple[int, int], EpisodeReader] = {}
        self._orders: dict[int, np.ndarray] = {}

    def __len__(self) -> int:
        """Pairs per epoch."""
        return len(self.pairs)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state.update(_pid=None, _datasets={}, _episodes={}, _orders={})
        return state

    def _episode(self, d: int, e: int) -> EpisodeReader:
        if self._pid != os.getpid():  # first use in this process: open the stores here, not in the parent
            self._pid, self._datasets, self._episodes = os.getpid(), {}, {}
        ep = self._episodes.get((d, e))
        if ep is None:
            ds = self._datasets.get(d)
            if ds is None:
                ds = self._datasets[d] = Dataset(self.selection.roots[d])
            ep = self._episodes[(d, e)] = ds.episode(e)
        return ep

    def _order(self, epoch: int) -> np.ndarray:
        order = self._orders.get(epoch)
        if order is None:
            order = np.random.default_rng([self.seed, epoch]).permutation(len(self.pairs))
            self._orders = {epoch: order}  # positions arrive in order: keep only the current epoch
        return order

    def pair(self, position: int) -> tuple[int, int, int]:
        """(dataset, episode, keystep) of stream position p."""
        epoch, r = divmod(int(position), len(self.pairs))
        i = self._order(epoch)[r] if self.shuffle else r
        d, e, k = (int(v) for v in self.pairs[i])
        return d, e, k

    def __getitem__(self, position: int) -> dict[str, torch.Tensor]:
        if position < 0:
            raise IndexError(f"stream positions are >= 0, got {position}")
        cfg = self.config
        d, e, k = self.pair(position)
        rng = np.random.default_rng([self.seed, int(position)])
        t_keys = self.keystep_t_us[(d, e)]
        valid = [x for x in cfg.deltas if k + x < len(t_keys)]
        delta = valid[int(rng.integers(len(valid)))]
        keysteps = {"t_us": t_keys}
        t0, t1 = span_window(keysteps, k, delta)
        p0, p1 = jittered_window(t0, t1, rng, cfg.max_jitter, t_min=int(t_keys[0]))
        ep = self._episode(d, e)
        features = ep.shard.array(cfg.teacher_array)
        row = int(ep.info["keystep_start"]) + k
        v_anc = episode_volume(ep, t0, t1, cfg.bins)
        return {
            "u_t": torch.from_numpy(np.asarray(features[row])),
            "u_next": torch.from_numpy(np.asarray(features[row + delta])),
            "v_anc": torch.from_numpy(v_anc),
            "v_pos": torch.from_numpy(episode_volume(ep, p0, p1, cfg.bins)),
            "v_rev": torch.from_numpy(np.ascontiguousarray(reverse(v_anc))),
            "dataset": torch.tensor(d), "episode": torch.tensor(e), "keystep": torch.tensor(k),
            "delta": torch.tensor(delta),
            "window_us": torch.tensor([t0, t1]), "pos_window_us": torch.tensor([p0, p1]),
        }


class StreamBatches:
    """Batch sampler of stream positions for steps [start_step, stop_step) of one rank.

    Step s covers the global positions [s * B * world, (s + 1) * B * world); rank r takes its r-th block of B.
    """

    def __init__(self, batch_size: int, start_step: int, stop_step: int, rank: int = 0, world_size: int = 1):
        self.batch_size, self.start, self.stop = batch_size, start_step, stop_step
        self.rank, self.world = rank, world_size

    def __len__(self) -> int:
        return max(0, self.stop - self.start)

    def __iter__(self):
        b = self.batch_size
        for step in range(self.start, self.stop):
            first = (step * self.world + self.rank) * b
            yield list(range(first, first + b))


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

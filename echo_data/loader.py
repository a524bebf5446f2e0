"""The torch loader over format v1 datasets that users and the ECHO trainers share (the only echo_data module,
beside the DINOv3 teacher, that imports torch).

`FrameSamples` is a map-style torch Dataset with one item per RGB frame of one or more datasets:

    samples = FrameSamples(["data/umbrella_ev-4"], delta_timestamps={"rgb": [-0.1, 0.0], "action": [0.0, 0.05]},
                           events=EventWindow("intervals", intervals=4))
    loader = DataLoader(samples, batch_size=8, shuffle=True, num_workers=2, collate_fn=collate)

Item i (dataset d, episode e, frame f at time t = t_us[f]):

    rgb        (n, H, W, 3) uint8    the frames nearest t + delta for each delta (s) of delta_timestamps["rgb"]
    state      (n, 8) float32        [eef_pos (3) m, eef_quat (4) xyzw, gripper opening (1)] at t + delta
    action     (n, A) float32        steps.action (schemas/README.md) at t + delta
    <key>_is_pad  (n,) bool          True where t + delta lies outside the episode (the nearest frame is repeated)
    events     {"t", "x", "y", "p"}  the events of the item's window: int64 us, int16, int16, int8; ragged
    event_window_us (2,) int64       [t0, t1) of that window
    dataset, episode, frame, t_us    ints (dataset index, episode id, frame index, frame time in us)

As in LeRobot, a key missing from delta_timestamps is the frame itself, without the time axis. `collate` stacks
everything but the events, which it packs: batch["events"]["t"] is the concatenation of the items' events and
batch["events"]["offsets"] (B + 1,) int64 says that item b's events are rows offsets[b]:offsets[b + 1].

Workers: datasets are opened lazily in the process that reads them (`EpisodeCache`), so a FrameSamples pickles
small and each DataLoader worker opens its own memory maps (zarr keeps an event-loop thread that must not cross a
fork). The trainers' sample sets (echo_model.pretrain.samples, echo_model.policy.samples) build on `EpisodeCache`,
`StreamOrder` and `EpisodeSelection` below.
"""
from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset as TorchDataset
from torch.utils.data import default_collate

from echo_data.api import EchoDataset, EchoEpisode
from echo_data.events.windows import recent_intervals_window
from echo_data.store.errors import DatasetError

DELTA_KEYS = ("rgb", "state", "action")
WINDOW_KINDS = ("keystep", "intervals", "duration")
EVENT_KEYS = ("t", "x", "y", "p")


# ----------------------------------------------------------------------------------------------- episode selection


@dataclass(frozen=True)
class EpisodeSelection:
    """Which episodes (by id) of which dataset directories a sample set draws from."""

    roots: tuple[Path, ...]
    episodes: tuple[tuple[int, ...], ...]  # per root, sorted episode ids

    @classmethod
    def all(cls, roots: Sequence[Path | str]) -> "EpisodeSelection":
        roots = tuple(Path(r) for r in roots)
        return cls(roots, tuple(tuple(EchoDataset(r).episode_ids) for r in roots))

    def count(self) -> int:
        return sum(len(e) for e in self.episodes)


def split_episodes(roots: Sequence[Path | str], holdout: float) -> tuple[EpisodeSelection, EpisodeSelection]:
    """(train, held-out): the last ceil(holdout * n) episode ids of each dataset are held out (the paper trains on
    episodes 0-99 and evaluates on 100-124). holdout = 0 gives an empty held-out selection."""
    if not 0.0 <= holdout < 1.0:
        raise ValueError(f"holdout must be in [0, 1), got {holdout}")
    roots = tuple(Path(r) for r in roots)
    train, held = [], []
    for root in roots:
        ids = sorted(EchoDataset(root).episode_ids)
        if not ids:
            raise DatasetError(root, "holds no episodes", "leave it out of the datasets given")
        n_held = math.ceil(holdout * len(ids))
        if len(ids) - n_held < 1 or (holdout > 0 and n_held < 1):
            raise DatasetError(root, f"{len(ids)} episode(s) cannot be split into training and held-out episodes",
                               "generate more episodes or pass --holdout 0")
        train.append(tuple(ids[: len(ids) - n_held]))
        held.append(tuple(ids[len(ids) - n_held:]))
    return EpisodeSelection(roots, tuple(train)), EpisodeSelection(roots, tuple(held))


# ----------------------------------------------------------------------------------------------- worker-safe access


class EpisodeCache:
    """Datasets and episodes opened on first use in the current process; pickling drops them, so every DataLoader
    worker opens its own."""

    def __init__(self, roots: Sequence[Path | str]):
        self.roots = tuple(Path(r) for r in roots)
        self._pid: int | None = None
        self._datasets: dict[int, EchoDataset] = {}
        self._episodes: dict[tuple[int, int], EchoEpisode] = {}

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_pid": None, "_datasets": {}, "_episodes": {}}

    def dataset(self, d: int) -> EchoDataset:
        if self._pid != os.getpid():  # first use in this process: open the stores here, not in the parent
            self._pid, self._datasets, self._episodes = os.getpid(), {}, {}
        ds = self._datasets.get(d)
        if ds is None:
            ds = self._datasets[d] = EchoDataset(self.roots[d])
        return ds

    def episode(self, d: int, episode_id: int) -> EchoEpisode:
        """Episode `episode_id` (its stored id) of dataset d."""
        ds = self.dataset(d)
        ep = self._episodes.get((d, episode_id))
        if ep is None:
            ep = self._episodes[(d, episode_id)] = EchoEpisode(ds.store.episode(episode_id))
        return ep


class StreamOrder:
    """Stream positions -> item indices: epoch p // n visits every index once, in an order seeded by (seed, epoch)
    (or in index order without shuffle). The same seed gives the same stream whatever the workers or ranks."""

    def __init__(self, n: int, seed: int, shuffle: bool = True):
        self.n, self.seed, self.shuffle = n, seed, shuffle
        self._epoch: tuple[int, np.ndarray] | None = None

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_epoch": None}

    def __call__(self, position: int) -> int:
        if position < 0:
            raise IndexError(f"stream positions are >= 0, got {position}")
        epoch, r = divmod(int(position), self.n)
        if not self.shuffle:
            return r
        if self._epoch is None or self._epoch[0] != epoch:  # positions arrive in order: keep the current epoch
            self._epoch = (epoch, np.random.default_rng([self.seed, epoch]).permutation(self.n))
        return int(self._epoch[1][r])


# ----------------------------------------------------------------------------------------------- event windows


@dataclass(frozen=True)
class EventWindow:
    """The events an item at frame f (time t_us[f]) carries, always ending at t_us[f]:

    keystep    since the last keystep before f (at keystep k's frame: keystep k's segment; frame 0: none)
    intervals  the last `intervals` RGB intervals, [t_us[f - n], t_us[f]) clipped at the first frame
    duration   the last `duration_us` microseconds, clipped at the first frame
    """

    kind: str = "keystep"
    intervals: int = 16
    duration_us: int = 50_000

    def __post_init__(self):
        if self.kind not in WINDOW_KINDS:
            raise ValueError(f"event window kind must be one of {', '.join(WINDOW_KINDS)}, got {self.kind!r}")
        if self.intervals < 1 or self.duration_us < 1:
            raise ValueError(f"intervals and duration_us must be >= 1, got {self.intervals}, {self.duration_us}")

    def window(self, t_us: np.ndarray, keystep_frames: np.ndarray, f: int) -> tuple[int, int]:
        """[t0, t1) us of frame f's window; t_us (F,) frame times, keystep_frames (K,) keystep frame indices."""
        t1 = int(t_us[f])
        if self.kind == "intervals":
            return recent_intervals_window(t_us, f, self.intervals)
        if self.kind == "duration":
            return max(t1 - self.duration_us, int(t_us[0])), t1
        before = int(np.searchsorted(keystep_frames, f, side="left")) - 1  # last keystep strictly before f
        return (int(t_us[keystep_frames[before]]) if before >= 0 else t1), t1


# ----------------------------------------------------------------------------------------------- frame samples


def nearest_frames(t_us: np.ndarray, times_us: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(indices, is_pad) shaped like times_us: the frame nearest each time, and whether the time lies outside
    [t_us[0], t_us[-1]]."""
    i = np.clip(np.searchsorted(t_us, times_us), 1, len(t_us) - 1) if len(t_us) > 1 else np.zeros(times_us.shape, int)
    if len(t_us) > 1:
        i = np.where(np.abs(times_us - t_us[i - 1]) <= np.abs(t_us[i] - times_us), i - 1, i)
    return i.astype(np.int64), (times_us < t_us[0]) | (times_us > t_us[-1])


def _list_column(table, name: str) -> np.ndarray:
    """(rows, width) float32 of a list column with one width."""
    column = table.column(name).combine_chunks()
    return np.array(column.flatten(), np.float32).reshape(len(column), -1)


class FrameSamples(TorchDataset):
    """One item per RGB frame of the selected episodes (see the module doc). `roots` are dataset directories (all
    their episodes) or an EpisodeSelection; delta_timestamps maps "rgb" / "state" / "action" to offsets in
    seconds; events=None leaves the events out. Raises DatasetError for unreadable datasets, ValueError for
    unknown keys."""

    def __init__(self, roots: Sequence[Path | str] | EpisodeSelection,
                 delta_timestamps: dict[str, Sequence[float]] | None = None, events: EventWindow | None = None):
        self.selection = roots if isinstance(roots, EpisodeSelection) else EpisodeSelection.all(roots)
        self.delta_timestamps = {k: tuple(float(x) for x in v) for k, v in (delta_timestamps or {}).items()}
        unknown = set(self.delta_timestamps) - set(DELTA_KEYS)
        if unknown:
            raise ValueError(f"delta_timestamps: unknown key(s) {', '.join(sorted(unknown))}; use {', '.join(DELTA_KEYS)}")
        self.events = events
        self.cache = EpisodeCache(self.selection.roots)
        index, self._tables = [], {}
        for d, ids in enumerate(self.selection.episodes):
            for e in ids:
                ep = self.cache.episode(d, e)
                s = ep.steps
                t = ep.t_us.astype(np.int64)
                self._tables[(d, e)] = {
                    "t_us": t,
                    "keystep_frames": ep.keysteps.column("frame").to_numpy().astype(np.int64),
                    "state": np.concatenate([_list_column(s, "eef_pos"), _list_column(s, "eef_quat"),
                                             s.column("gripper").to_numpy().astype(np.float32)[:, None]], axis=1),
                    "action": _list_column(s, "action"),
                    # per key: (F, n) nearest frame of every frame + delta, and whether it falls outside the episode
                    **{f"{key}_frames": nearest_frames(t, t[:, None] + np.round(np.asarray(deltas) * 1e6).astype(
                        np.int64)[None]) for key, deltas in self.delta_timestamps.items()},
                }
                index.extend((d, e, f) for f in range(ep.num_frames))
        self.index = np.asarray(index, np.int64).reshape(-1, 3)  # (n, 3): dataset, episode id, frame

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict:
        d, e, f = (int(v) for v in self.index[i])
        tables, ep = self._tables[(d, e)], self.cache.episode(d, e)
        t = tables["t_us"]
        item: dict = {"dataset": d, "episode": e, "frame": f, "t_us": int(t[f])}
        for key in DELTA_KEYS:
            if key in self.delta_timestamps:
                frames, pad = (a[f] for a in tables[f"{key}_frames"])
                item[f"{key}_is_pad"] = torch.from_numpy(pad)
            else:
                frames = f
            value = ep.rgb[frames] if key == "rgb" else tables[key][frames]
            item[key] = torch.from_numpy(np.ascontiguousarray(value))
        if self.events is not None:
            t0, t1 = self.events.window(t, tables["keystep_frames"], f)
            ev = ep.events(t0, t1)
            item["events"] = {"t": torch.from_numpy(np.ascontiguousarray(ev.t, np.int64)),
                              "x": torch.from_numpy(ev.x.astype(np.int16)),
                              "y": torch.from_numpy(ev.y.astype(np.int16)),
                              "p": torch.from_numpy(np.ascontiguousarray(ev.p, np.int8))}
            item["event_window_us"] = torch.tensor([t0, t1])
        return item


def collate(items: list[dict]) -> dict:
    """torch's default collate for the fixed-size keys; the ragged "events" packed with offsets (module doc)."""
    events = [it["events"] for it in items] if items and "events" in items[0] else None
    batch = default_collate([{k: v for k, v in it.items() if k != "events"} for it in items])
    if events is not None:
        counts = torch.tensor([len(ev["t"]) for ev in events], dtype=torch.int64)
        batch["events"] = {k: torch.cat([ev[k] for ev in events]) for k in EVENT_KEYS}
        batch["events"]["offsets"] = torch.cat([torch.zeros(1, dtype=torch.int64), torch.cumsum(counts, 0)])
    return batch

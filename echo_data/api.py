"""The public Python API of format v1 datasets: `open_dataset(path)` -> episodes -> frames, events, tables, voxels.

    ds = open_dataset("data/umbrella_ev-4")
    ep = ds.episode(0)                     # the first episode (in id order); len(ds) episodes
    ep.rgb[10]                             # (H, W, 3) uint8; ep.rgb is (F, H, W, 3) array-like, read on demand
    t, x, y, p = ep.events(0, 100_000)     # events with t in [t0_us, t1_us): int64 us, uint16, uint16, int8 +-1
    ep.steps, ep.keysteps                  # pyarrow tables (schemas/README.md names every column)
    ep.voxels()[k], ep.teacher()[k]        # keystep k's stored voxel volume / DINOv3 features, once the stages ran

Arrays are memory-mapped and sliced lazily: `ep.rgb[i]`, `ep.rgb[i:j]` and `ep.teacher()[k]` read only those rows.
This module reads the store (echo_data.store) and decodes voxels (echo_data.events); nothing below it imports it.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
from functools import cached_property
from pathlib import Path

import numpy as np
import pyarrow as pa

from echo_data.events.volumes import VOXELS_ARRAY, episode_volume
from echo_data.events.voxelize import VOXEL_BINS, stored_to_volume
from echo_data.events.windows import interval_windows, keystep_windows
from echo_data.store.episode import EventArrays
from echo_data.store.errors import DatasetError
from echo_data.store.layout import DATASET_JSON
from echo_data.store.reader import Dataset, EpisodeReader

TEACHER_ARRAY = "teacher/features"
STAGE_COMMANDS = {VOXELS_ARRAY: "echo-data voxelize", TEACHER_ARRAY: "echo-data cache-teacher"}


class Rows:
    """A read-only (n, ...) array-like over rows [start, start + n) of a stored array: `len`, `shape`, `dtype`,
    `r[i]`, `r[i:j]`, `r[[i, j]]`, `np.asarray(r)`. `decode` maps what is read (e.g. int8 voxels -> float32)."""

    def __init__(self, array, start: int, count: int, decode: Callable[[np.ndarray], np.ndarray] | None = None,
                 dtype: np.dtype | None = None):
        self._array, self._start, self._count, self._decode = array, int(start), int(count), decode
        self.shape = (self._count, *array.shape[1:])
        self.dtype = np.dtype(dtype if dtype is not None else array.dtype)

    def __len__(self) -> int:
        return self._count

    def _read(self, rows: np.ndarray | int | slice) -> np.ndarray:
        data = self._array[rows]
        return self._decode(data) if self._decode is not None else data

    def __getitem__(self, key) -> np.ndarray:
        if isinstance(key, (int, np.integer)):
            i = int(key) + (self._count if key < 0 else 0)
            if not 0 <= i < self._count:
                raise IndexError(f"row {key} outside 0..{self._count - 1}")
            return self._read(self._start + i)
        if isinstance(key, slice):
            start, stop, step = key.indices(self._count)
            if step == 1:
                return self._read(slice(self._start + start, self._start + max(start, stop)))
            key = np.arange(start, stop, step)
        index = np.asarray(key)
        if index.dtype == bool:
            index = np.flatnonzero(index)
        if index.ndim != 1 or not np.issubdtype(index.dtype, np.integer):
            raise TypeError("rows are indexed by an int, a slice, or a 1-D integer or boolean array")
        index = np.where(index < 0, index + self._count, index)
        if len(index) and (index.min() < 0 or index.max() >= self._count):
            raise IndexError(f"rows outside 0..{self._count - 1}")
        if not len(index):
            return self._read(slice(self._start, self._start))
        return np.stack([self._read(self._start + int(i)) for i in index])

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        data = self[:]
        return data.astype(dtype) if dtype is not None else data

    def __iter__(self) -> Iterator[np.ndarray]:
        return (self[i] for i in range(self._count))

    def __repr__(self) -> str:
        return f"Rows(shape={self.shape}, dtype={self.dtype})"


class EchoEpisode:
    """One episode: F RGB frames at `t_us`, its event stream, its tables and, once the stages ran, one voxel volume
    and one teacher feature map per keystep. Frame indices are episode-local (0..F-1); times are us from the
    episode start."""

    def __init__(self, reader: EpisodeReader):
        self.reader = reader
        self.info: dict = reader.info  # this episode's row of episodes.parquet
        self.id: int = reader.episode
        self.num_frames: int = reader.num_frames
        self.num_keysteps: int = reader.num_keysteps

    @property
    def task(self) -> str:
        return str(self.info["task"])

    @property
    def instruction(self) -> str:
        return str(self.info["instruction"])

    @property
    def ev(self) -> float:
        """Exposure shift of the recording in stops (0 = nominal light, -4 = 16x darker)."""
        return float(self.info["ev"])

    @cached_property
    def rgb(self) -> Rows:
        """(F, H, W, 3) uint8 wrist frames, read on demand; (F, 0, 0, 3) for an event-only import (its frames are
        ticks of a frame clock, dataset.json `frame_clock`)."""
        if not self.reader.dataset.has_rgb:
            return Rows(np.zeros((self.num_frames, 0, 0, 3), np.uint8), 0, self.num_frames)
        return Rows(self.reader.shard.array("rgb"), self.reader.info["frame_start"], self.num_frames)

    @property
    def t_us(self) -> np.ndarray:
        """(F,) int64 frame times, us."""
        return self.reader.t_us

    @property
    def steps(self) -> pa.Table:
        """One row per frame (schemas/README.md): t_us, eef_pos, eef_quat, gripper, joints, action, keystep."""
        return self.reader.steps

    @property
    def keysteps(self) -> pa.Table:
        """One row per keystep (schemas/README.md): frame, t_us, target pose, gripper command, event segment."""
        return self.reader.keysteps

    def events(self, t0_us: int | None = None, t1_us: int | None = None) -> EventArrays:
        """Events with t in [t0_us, t1_us) (default: the whole episode), as `t, x, y, p` (unpackable):
        t (N,) int64 us, x, y (N,) uint16 pixels, p (N,) int8 +1 ON / -1 OFF. Only the window's rows are read."""
        if t0_us is None and t1_us is None:
            return self.reader.all_events()
        start = int(self.t_us[0]) if t0_us is None else int(t0_us)
        stop = np.iinfo(np.int64).max if t1_us is None else int(t1_us)
        return self.reader.events(start, stop)

    def triggers(self):
        """External trigger edges of an imported recording (t us, channel, polarity), or None where none were
        recorded (schemas/README.md, "Triggers and IMU")."""
        return self.reader.triggers()

    def imu(self):
        """IMU samples of an imported recording (t us, accel m/s^2, gyro rad/s, temperature), or None."""
        return self.reader.imu()

    def volume(self, t0_us: int, t1_us: int, bins: int = VOXEL_BINS) -> np.ndarray:
        """(bins, He, We) float32 signed voxel volume of [t0_us, t1_us), values in [-1, 1], computed now."""
        return episode_volume(self.reader, t0_us, t1_us, bins)

    def has_voxels(self) -> bool:
        """Whether `echo-data voxelize` stored volumes for this episode."""
        return self._has_stage_array(VOXELS_ARRAY)

    def has_teacher(self) -> bool:
        """Whether `echo-data cache-teacher` stored features for this episode."""
        return self._has_stage_array(TEACHER_ARRAY)

    def voxels(self) -> Rows:
        """(R, bins, He, We) float32 stored voxel volumes, R = keysteps (or frames with `--window interval`): row k
        is the event segment of keystep k (all zero for keystep 0). DatasetError before `echo-data voxelize`."""
        return self.stage_array(VOXELS_ARRAY, decode=stored_to_volume, dtype=np.float32)

    def teacher(self) -> Rows:
        """(K, T, C) float16 DINOv3 teacher features of the keystep frames (T = 16x16 tokens row-major, C = 256 PCA
        dims). DatasetError before `echo-data cache-teacher`."""
        return self.stage_array(TEACHER_ARRAY)

    @cached_property
    def voxel_windows(self) -> tuple[dict[tuple[int, int], int], int] | None:
        """({(t0_us, t1_us): row of voxels()}, bins) of the stored volumes, None before `echo-data voxelize`."""
        if not self.has_voxels():
            return None
        record = next(r for r in self.reader.dataset.meta["stages"].values() if VOXELS_ARRAY in r["arrays"])
        params = record["params"]
        if params["window"] == "keystep":
            windows = keystep_windows(self.keysteps)
        else:
            windows = interval_windows(self.t_us, params.get("interval_us"))
        return {(int(t0), int(t1)): row for row, (t0, t1) in enumerate(windows)}, int(params["bins"])

    def window_volume(self, t0_us: int, t1_us: int, bins: int = VOXEL_BINS) -> np.ndarray:
        """(bins, He, We) float32 volume of [t0_us, t1_us): the stored row when `echo-data voxelize` wrote this
        very window with these bins (bit-identical to computing it: the store keeps 2x the value as int8), else
        computed now."""
        row = self.stored_volume_row(t0_us, t1_us, bins)
        return self.volume(t0_us, t1_us, bins) if row is None else self.voxels()[row]

    def stored_volume_row(self, t0_us: int, t1_us: int, bins: int = VOXEL_BINS) -> int | None:
        """The row of `voxels()` holding exactly the window [t0_us, t1_us) at `bins` bins, or None."""
        stored = self.voxel_windows
        if stored is None or stored[1] != bins:
            return None
        return stored[0].get((int(t0_us), int(t1_us)))

    def _has_stage_array(self, name: str) -> bool:
        stages = self.reader.dataset.meta["stages"].values()
        return any(name in r["arrays"] for r in stages) and self.reader.shard.has_array(name)

    def stage_array(self, name: str, decode: Callable[[np.ndarray], np.ndarray] | None = None,
                    dtype: np.dtype | None = None) -> Rows:
        """This episode's rows of the stage array `name` (one per keystep or per frame, as its stage recorded).
        DatasetError naming the command to run when no stage wrote it."""
        ds = self.reader.dataset
        if not self._has_stage_array(name):
            command = STAGE_COMMANDS.get(name, "the stage that writes it on")
            raise DatasetError(ds.root / DATASET_JSON, f"no '{name}' array for episode {self.id}",
                               f"run {command} {ds.root}")
        info = self.reader.info
        if ds.stage_array_rows(name) == "keysteps":
            rows = (info["keystep_start"], self.num_keysteps)
        else:
            rows = (info["frame_start"], self.num_frames)
        return Rows(self.reader.shard.array(name), *rows, decode=decode, dtype=dtype)

    def __repr__(self) -> str:
        return (f"EchoEpisode(id={self.id}, task={self.task!r}, ev={self.ev:g}, frames={self.num_frames}, "
                f"keysteps={self.num_keysteps})")


class EchoDataset:
    """A format v1 dataset directory: `len(ds)` episodes, `ds.episode(i)` the i-th in id order (its `.id` is the
    stored episode id; the two agree unless a scale-out run left gaps), iteration over episodes."""

    def __init__(self, root: Path | str):
        self.store = Dataset(root)
        self.root: Path = self.store.root
        self.meta: dict = self.store.meta  # dataset.json
        self.episode_ids: list[int] = self.store.episode_ids

    @property
    def rgb_size(self) -> tuple[int, int]:
        """(H, W) of the RGB frames."""
        return self.store.rgb_size

    @property
    def event_size(self) -> tuple[int, int]:
        """(He, We) of the event sensor."""
        return self.store.event_size

    @property
    def episodes(self) -> pa.Table:
        """episodes.parquet: one row per episode (task, instruction, ev, seed, counts, where its rows start)."""
        return self.store.episodes

    def __len__(self) -> int:
        return len(self.episode_ids)

    def episode(self, i: int) -> EchoEpisode:
        n = len(self.episode_ids)
        if not -n <= int(i) < n:
            raise IndexError(f"{self.root} has {n} episodes (0..{n - 1}), not {i}")
        return EchoEpisode(self.store.episode(self.episode_ids[int(i)]))

    def episode_with_id(self, episode_id: int) -> EchoEpisode:
        """The episode whose stored id is `episode_id` (the ids echo-data commands take, e.g. --episode)."""
        return EchoEpisode(self.store.episode(int(episode_id)))

    def __getitem__(self, i: int) -> EchoEpisode:
        return self.episode(i)

    def __iter__(self) -> Iterator[EchoEpisode]:
        return (self.episode(i) for i in range(len(self)))

    def __repr__(self) -> str:
        return f"EchoDataset({str(self.root)!r}, episodes={len(self)}, rgb={self.rgb_size}, events={self.event_size})"


def open_dataset(path: Path | str) -> EchoDataset:
    """Open the format v1 dataset directory at `path` (checks its dataset.json; nothing else is read yet).
    Raises DatasetError naming the file and the fix when it is not a readable dataset."""
    return EchoDataset(path)

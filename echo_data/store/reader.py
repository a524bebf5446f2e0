"""Reading a dataset: episodes, frame ranges and event windows by time, without scanning whole arrays."""
from __future__ import annotations

import json
from functools import cached_property
from pathlib import Path

import numpy as np
import pyarrow as pa

from echo_data.store import layout
from echo_data.store.arrays import RowArray, array_names
from echo_data.store.episode import EventArrays, ImuSamples, TriggerArrays
from echo_data.store.errors import DatasetError
from echo_data.store.index import episodes_index, read_parquet
from echo_data.store.metadata import has_rgb, read_dataset_json


class Shard:
    """One shard directory: its tables (read on first use) and arrays (memory-mapped)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.name = self.path.name
        self._arrays: dict[str, RowArray] = {}

    @cached_property
    def steps(self) -> pa.Table:
        return read_parquet(self.path / layout.STEPS_PARQUET)

    @cached_property
    def keysteps(self) -> pa.Table:
        return read_parquet(self.path / layout.KEYSTEPS_PARQUET)

    @cached_property
    def episodes(self) -> pa.Table:
        return read_parquet(self.path / layout.SHARD_EPISODES_PARQUET)

    @cached_property
    def meta(self) -> dict:
        path = self.path / layout.SHARD_JSON
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            what = "missing" if isinstance(exc, FileNotFoundError) else f"unreadable: {exc}"
            raise DatasetError(path, what, "delete the shard directory and rerun the command that wrote it") from None

    def sidecar(self, name: str) -> pa.Table | None:
        """A table only some shards have (layout.TRIGGERS_PARQUET, layout.IMU_PARQUET), or None."""
        path = self.path / name
        return read_parquet(path) if path.is_file() else None

    @cached_property
    def frame_t_us(self) -> np.ndarray:
        return self.steps.column("t_us").to_numpy()

    def array_names(self) -> list[str]:
        return array_names(self.path / layout.ARRAYS_ZARR)

    def has_array(self, name: str) -> bool:
        return (self.path / layout.ARRAYS_ZARR / name / "zarr.json").is_file()

    def array(self, name: str) -> RowArray:
        arr = self._arrays.get(name)
        if arr is None:
            if not self.has_array(name):
                raise DatasetError(self.path / layout.ARRAYS_ZARR / name, "array missing",
                                   "run the stage that writes it, or delete the shard and regenerate")
            arr = self._arrays[name] = RowArray(self.path / layout.ARRAYS_ZARR / name)
        return arr


class EpisodeReader:
    """One episode of a shard. Frame indices are episode-local (0..F-1); times are us from the episode start."""

    def __init__(self, dataset: "Dataset", shard: Shard, info: dict):
        self.dataset = dataset
        self.shard = shard
        self.info = info
        self.episode = int(info["episode"])
        self.num_frames = int(info["num_frames"])
        self.num_keysteps = int(info["num_keysteps"])
        self._f0 = int(info["frame_start"])
        self._k0 = int(info["keystep_start"])

    @cached_property
    def t_us(self) -> np.ndarray:
        """(F,) int64 frame timestamps."""
        return self.shard.frame_t_us[self._f0: self._f0 + self.num_frames]

    @cached_property
    def steps(self) -> pa.Table:
        return self.shard.steps.slice(self._f0, self.num_frames)

    @cached_property
    def keysteps(self) -> pa.Table:
        return self.shard.keysteps.slice(self._k0, self.num_keysteps)

    @cached_property
    def frame_event_offsets(self) -> np.ndarray:
        """(F+1,) int64 row offsets into the shard's events/* for this episode's frames."""
        return self.shard.array(layout.FRAME_EVENT_OFFSETS)[self._f0: self._f0 + self.num_frames + 1]

    def rgb(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """(n, H, W, 3) uint8 frames [start, stop); (n, 0, 0, 3) in a dataset without RGB."""
        start, stop, _ = slice(start, stop).indices(self.num_frames)
        if not self.dataset.has_rgb:
            return np.zeros((max(stop - start, 0), 0, 0, 3), np.uint8)
        return self.shard.array(layout.RGB)[self._f0 + start: self._f0 + max(start, stop)]

    def frame(self, index: int) -> np.ndarray:
        """(H, W, 3) uint8; (0, 0, 3) in a dataset without RGB."""
        if not 0 <= index < self.num_frames:
            raise IndexError(f"episode {self.episode} has frames 0..{self.num_frames - 1}, not {index}")
        if not self.dataset.has_rgb:
            return np.zeros((0, 0, 3), np.uint8)
        return self.shard.array(layout.RGB)[self._f0 + index]

    def _sidecar_rows(self, name: str) -> pa.Table | None:
        table = self.shard.sidecar(name)
        if table is None:
            return None
        import pyarrow.compute as pc

        return table.filter(pc.equal(table.column("episode_id"), self.episode))

    def triggers(self) -> TriggerArrays | None:
        """The episode's external triggers (t us from the episode start), or None where none were recorded."""
        table = self._sidecar_rows(layout.TRIGGERS_PARQUET)
        if table is None:
            return None
        return TriggerArrays(table.column("t_us").to_numpy(), table.column("channel").to_numpy(),
                             table.column("polarity").to_numpy())

    def imu(self) -> ImuSamples | None:
        """The episode's inertial samples (t us from the episode start), or None where none were recorded."""
        table = self._sidecar_rows(layout.IMU_PARQUET)
        if table is None:
            return None
        vec = lambda name: np.asarray(table.column(name).to_pylist(), np.float32).reshape(-1, 3)  # noqa: E731
        return ImuSamples(table.column("t_us").to_numpy(), vec("accel"), vec("gyro"),
                          table.column("temperature").to_numpy())

    def _event_rows(self, i0: int, i1: int) -> EventArrays:
        a = self.shard.array
        return EventArrays(a(layout.EVENTS_T)[i0:i1], a(layout.EVENTS_X)[i0:i1],
                           a(layout.EVENTS_Y)[i0:i1], a(layout.EVENTS_P)[i0:i1])

    def events(self, t0_us: int, t1_us: int) -> EventArrays:
        """Events with t in [t0_us, t1_us): frame offsets bound the rows, a binary search over that slice finds them."""
        if t1_us <= t0_us:
            return EventArrays.empty()
        offsets = self.frame_event_offsets
        f_lo = max(int(np.searchsorted(self.t_us, t0_us, side="right")) - 1, 0)
        f_hi = int(np.searchsorted(self.t_us, t1_us, side="left"))
        r0, r1 = int(offsets[f_lo]), int(offsets[f_hi])
        t = self.shard.array(layout.EVENTS_T)[r0:r1]
        i0 = r0 + int(np.searchsorted(t, t0_us, side="left"))
        i1 = r0 + int(np.searchsorted(t, t1_us, side="left"))
        a = self.shard.array
        return EventArrays(t[i0 - r0: i1 - r0], a(layout.EVENTS_X)[i0:i1], a(layout.EVENTS_Y)[i0:i1], a(layout.EVENTS_P)[i0:i1])

    def frame_events(self, f0: int, f1: int) -> EventArrays:
        """Events between the frames f0 and f1 (f1 = F means to the end of the episode)."""
        offsets = self.frame_event_offsets
        return self._event_rows(int(offsets[f0]), int(offsets[f1]))

    def all_events(self) -> EventArrays:
        return self.frame_events(0, self.num_frames)

    def stage_rows(self, name: str) -> np.ndarray:
        """This episode's rows of a stage array (e.g. 'voxels', 'teacher/features'), in the stored dtype."""
        rows = self.dataset.stage_array_rows(name)
        start, count = (self._k0, self.num_keysteps) if rows == "keysteps" else (self._f0, self.num_frames)
        return self.shard.array(name)[start: start + count]



class Dataset:
    """A format v1 dataset directory. Opening it checks dataset.json; shards and arrays are read on demand."""

    def __init__(self, root: Path | str):
        self.root = Path(root)
        self.meta = read_dataset_json(self.root)
        self.rgb_size = tuple(self.meta["rgb_size"])
        self.event_size = tuple(self.meta["event_size"])
        self.has_rgb = has_rgb(self.meta)  # False: frames are ticks of meta["frame_clock"], no rgb array
        self.shards = [Shard(p) for p in layout.shard_dirs(self.root)]
        self._by_name = {s.name: s for s in self.shards}

    @cached_property
    def episodes(self) -> pa.Table:
        """One row per episode (EPISODES_SCHEMA), gathered from the shards, sorted by id. A shard folder copied or
        renamed (its rows name another shard, or repeat another shard's episodes) is refused."""
        return episodes_index([(s.path, s.episodes) for s in self.shards])

    @cached_property
    def _episode_rows(self) -> dict[int, dict]:
        return {int(r["episode"]): r for r in self.episodes.to_pylist()}

    @property
    def episode_ids(self) -> list[int]:
        return list(self._episode_rows)

    def episode(self, episode_id: int) -> EpisodeReader:
        info = self._episode_rows.get(int(episode_id))
        if info is None:
            raise DatasetError(self.root, f"no episode {episode_id}", f"episodes here: {_ranges(self.episode_ids)}")
        return EpisodeReader(self, self._by_name[info["shard"]], info)

    def stage_record(self, name: str) -> dict | None:
        return self.meta["stages"].get(name)

    def stage_array_rows(self, array: str) -> str:
        """'keysteps' or 'frames': the table whose rows a stage array follows."""
        for stage, record in self.meta["stages"].items():
            if array in record["arrays"]:
                return record["arrays"][array]
        raise DatasetError(self.root / layout.DATASET_JSON, f"no stage has written '{array}'",
                           "run the stage first (echo-data voxelize / echo-data cache-teacher)")


def _ranges(ids: list[int]) -> str:
    if not ids:
        return "none"
    parts, start, prev = [], ids[0], ids[0]
    for i in ids[1:] + [None]:
        if i is not None and i == prev + 1:
            prev = i
            continue
        parts.append(f"{start}" if start == prev else f"{start}-{prev}")
        if i is not None:
            start = prev = i
    return ", ".join(parts)

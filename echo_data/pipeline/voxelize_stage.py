"""The `voxelize` stage: one signed voxel volume per event window, written into every shard as `voxels`.

`voxels` is (R, bins, He, We) int8 holding twice the volume value (the signed count clipped to [-2, 2], lossless).
With window "keystep" row i belongs to row i of the shard's keysteps.parquet and covers that keystep's segment
(keystep 0's is empty: all zeros). With window "interval" row i belongs to row i of steps.parquet (one per RGB
frame) and covers the time before that frame: the previous RGB interval [t_us[f-1], t_us[f]) by default, or
[max(t_us[f] - interval_us, t_us[0]), t_us[f]) with interval_us; frame 0's window is empty.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from enum import Enum
from pathlib import Path

import numpy as np
from tqdm import tqdm

from echo_data.events.volumes import VOXELS_ARRAY, episode_counts
from echo_data.events.voxelize import VOXEL_BINS, counts_to_stored
from echo_data.events.windows import interval_windows, keystep_windows
from echo_data.pipeline.sharing import Split, Tally, check_refused, shards_line, stage_shards
from echo_data.store import Dataset, DatasetError, EpisodeReader, Shard
from echo_data.store.layout import ARRAYS_ZARR
from echo_data.store.stages import begin_stage, write_shard_array

STAGE_NAME = "voxelize"
CHUNK_ROWS = 16  # volumes per chunk file: 1.5 MB at 6x128x128


class WindowKind(str, Enum):
    """Which windows get a volume: keystep segments (simulation) or the time before each RGB frame (real robot)."""

    keystep = "keystep"
    interval = "interval"


@dataclass(frozen=True)
class VoxelizeConfig:
    """bins: temporal bins C (paper: 6). window: WindowKind. interval_us: window length for window "interval"
    (None = the RGB interval before each frame)."""

    bins: int = VOXEL_BINS
    window: str = WindowKind.keystep.value
    interval_us: int | None = None

    def __post_init__(self):
        kinds = [k.value for k in WindowKind]
        if self.window not in kinds:
            raise ValueError(f"--window must be one of {', '.join(kinds)}, got {self.window!r}")
        object.__setattr__(self, "window", WindowKind(self.window).value)
        if self.bins < 1:
            raise ValueError(f"--bins must be >= 1, got {self.bins}")
        if self.interval_us is not None:
            if self.window != WindowKind.interval.value:
                raise ValueError("--interval-us applies only to --window interval")
            if self.interval_us < 1:
                raise ValueError(f"--interval-us must be >= 1 microsecond, got {self.interval_us}")

    @property
    def rows(self) -> str:
        """The table whose rows `voxels` follows."""
        return "keysteps" if self.window == WindowKind.keystep.value else "frames"

    def windows(self, ep: EpisodeReader) -> np.ndarray:
        """(R, 2) int64 [t0, t1) of each volume of the episode, in the order of its rows."""
        if self.window == WindowKind.keystep.value:
            return keystep_windows(ep.keysteps)
        return interval_windows(ep.t_us, self.interval_us)


@dataclass(frozen=True)
class VoxelizeSummary:
    """What a run did; str() is its one-line report."""

    root: Path
    shards_written: int
    shards_skipped: int
    volumes: int
    events: int
    seconds: float
    shards_elsewhere: int = 0
    split: Split = Split()

    def __str__(self) -> str:
        shards = shards_line(self.shards_written, self.shards_skipped, self.shards_elsewhere, self.split)
        return (f"voxelized {shards}: {self.volumes} volumes from {self.events} events of the written shards in "
                f"{self.seconds:.1f} s -> {self.root}")


def shard_voxels(ds: Dataset, shard: Shard, config: VoxelizeConfig) -> np.ndarray:
    """(R, bins, He, We) int8 `voxels` of one shard, R = its keysteps or frames rows."""
    height, width = ds.event_size
    table = shard.keysteps if config.rows == "keysteps" else shard.steps
    out = np.zeros((table.num_rows, config.bins, height, width), np.int8)
    start_column = "keystep_start" if config.rows == "keysteps" else "frame_start"
    for info in shard.episodes.to_pylist():
        ep = ds.episode(info["episode"])
        first = int(info[start_column])
        for row, (t0, t1) in enumerate(config.windows(ep)):
            try:
                counts = episode_counts(ep, t0, t1, config.bins)
            except ValueError as exc:  # events that do not fit the recorded sensor size
                raise DatasetError(shard.path / ARRAYS_ZARR, f"episode {ep.episode}: {exc}",
                                   "event_size in dataset.json must match the events; regenerate this shard") from None
            out[first + row] = counts_to_stored(counts)
    return out


def voxelize_dataset(root: Path | str, config: VoxelizeConfig = VoxelizeConfig(), overwrite: bool = False,
                     progress: bool = True, split: Split = Split()) -> VoxelizeSummary:
    """Write `voxels` into every shard of the dataset at root (this machine's part of them under `split`) that lacks
    it; finished shards are skipped (resume), and runs started at once share the shards (sharing.claimed).

    Records the stage in dataset.json; raises StageConflict if it was run with other parameters, unless overwrite
    (which deletes the old volumes first). Each shard's array appears atomically, so an interrupted run loses
    nothing already written. A shard that fails the quick integrity check is refused (the others are done, then
    the run ends with an error naming the first damaged file).
    """
    started = time.perf_counter()
    ds = Dataset(root)
    height, width = ds.event_size
    record = begin_stage(root, STAGE_NAME, asdict(config), {VOXELS_ARRAY: config.rows}, overwrite=overwrite,
                         array_types={VOXELS_ARRAY: {"dtype": "int8", "row_shape": [config.bins, height, width]}})
    written = volumes = events = 0
    tally = Tally()
    with tqdm(total=len(split.part(ds.shards)), desc="voxelize", unit="shard", disable=not progress) as bar:
        for shard in stage_shards(ds, STAGE_NAME, record, split, tally):
            voxels = shard_voxels(ds, shard, config)
            write_shard_array(shard.path, VOXELS_ARRAY, voxels, CHUNK_ROWS, record)
            written += 1
            volumes += len(voxels)
            events += sum(shard.episodes.column("num_events").to_pylist())
            bar.update(1)
    summary = VoxelizeSummary(ds.root, written, tally.done_before, volumes, events, time.perf_counter() - started,
                              tally.done_elsewhere, split)
    check_refused(tally, summary)
    return summary


"""Writing a dataset: dataset.json once, then whole shards built under a temporary name and renamed into place."""
from __future__ import annotations

import json
import os
import shutil
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import google_crc32c
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from echo_data.store import layout
from echo_data.store.arrays import array_chunks, write_chunk
from echo_data.store.claims import claim, dataset_lock
from echo_data.store.episode import Episode
from echo_data.store.errors import DatasetError, os_error
from echo_data.store.index import check_placement, episodes_index, parquet_table, read_parquet
from echo_data.store.metadata import config_differences, has_rgb, new_dataset_meta, read_dataset_json
from echo_data.store.tables import EPISODES_SCHEMA, imu_table, keysteps_table, steps_table, triggers_table
from echo_data.store.tempnames import replacing, sweep_dataset_temps, temp_path

WRITE_THREADS = min(4, os.cpu_count() or 1)  # checks and chunk writes of a shard (numpy and file writes free the GIL)


def make_shards_dir(root: Path) -> None:
    """Create root/shards/ (and root); a file in the way is one error line naming it."""
    if root.exists() and not root.is_dir():
        raise DatasetError(root, "is a file, not a dataset directory", "choose another --out")
    try:
        layout.shards_dir(root).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise os_error(exc, root) from None


def shard_claim(root: Path | str, shard: int, wait: bool = False):
    """The claim on writing shard number `shard` of the dataset at `root` (DatasetWriter.claim), also before the
    dataset exists: a run that must read a recording to learn the dataset's sizes claims first."""
    make_shards_dir(Path(root))
    return claim(root, layout.shard_name(shard), "write", wait)


class DatasetWriter:
    """Adds episodes to the dataset at `root`, one shard at a time; safe to run from several processes at once.

    Episode id e lives in shard e // episodes_per_shard. A shard directory exists only once it is complete, so a
    killed run leaves nothing half-written visible and a rerun writes exactly the shards still missing.
    frame_clock: None for RGB frames, or {"source": "rate", "rate_hz": r} with rgb_size (0, 0) for a dataset
    without RGB (no rgb array is written; see schemas/README.md).
    """

    def __init__(self, root: Path | str, config: dict, rgb_size: tuple[int, int], event_size: tuple[int, int],
                 episodes_per_shard: int = 1, frame_clock: dict | None = None):
        self.root = Path(root)
        make_shards_dir(self.root)
        try:
            self.meta = self._create_or_check(new_dataset_meta(config, rgb_size, event_size, episodes_per_shard,
                                                               frame_clock))
        except OSError as exc:
            raise os_error(exc, self.root) from None
        self.episodes_per_shard = self.meta["episodes_per_shard"]
        sweep_dataset_temps(self.root)  # what killed writers left

    def _create_or_check(self, wanted: dict) -> dict:
        path = self.root / layout.DATASET_JSON
        if not path.exists():
            tmp = temp_path(path)
            try:
                tmp.write_text(json.dumps(wanted, indent=2, sort_keys=True) + "\n")
                os.link(tmp, path)  # fails if another process created it first
            except FileExistsError:
                pass
            finally:
                tmp.unlink(missing_ok=True)
        meta = read_dataset_json(self.root)
        keys = ("config_hash", "rgb_size", "event_size", "episodes_per_shard")
        differ = [k for k in keys if meta[k] != wanted[k]] + (
            ["frame_clock"] if meta.get("frame_clock") != wanted.get("frame_clock") else [])
        if differ:
            changes = config_differences(meta["config"], wanted["config"])
            changes += [(k, json.dumps(meta[k]), json.dumps(wanted[k])) for k in differ if k != "config_hash"]
            names = ", ".join(where for where, _, _ in changes) or "config"
            shown = "; ".join(f"{where} {a} here, {b} asked" for where, a, b in changes[:3])
            raise DatasetError(path, f"the dataset was made with other settings ({names} differ: {shown})",
                               "rerun with the same flags to resume it, or choose another --out")
        return meta

    def claim(self, episode_id: int, wait: bool = False):
        """The claim on the shard of `episode_id` (echo_data.store.claims), held while its episodes are recorded and
        written, so that two runs on one dataset never record the same shard: `with writer.claim(e) as mine:`."""
        return shard_claim(self.root, self.shard_of(episode_id), wait)

    def shard_of(self, episode_id: int) -> int:
        return episode_id // self.episodes_per_shard

    def pending(self, episode_ids: list[int]) -> list[int]:
        """The ids among `episode_ids` whose shard is not in place yet."""
        return [e for e in episode_ids if not layout.shard_path(self.root, self.shard_of(e)).exists()]

    def write_shard(self, episodes: list[Episode]) -> Path:
        """Write the episodes of one shard atomically and return its path (existing shards are left untouched)."""
        episodes = sorted(episodes, key=lambda e: e.episode)
        index = self.shard_of(episodes[0].episode)
        if any(self.shard_of(e.episode) != index for e in episodes):
            raise ValueError(f"episodes {[e.episode for e in episodes]} do not all belong to shard {index}")
        final = layout.shard_path(self.root, index)
        if final.exists():
            return final
        tmp = temp_path(final)
        shutil.rmtree(tmp, ignore_errors=True)
        try:
            tmp.mkdir(parents=True)
            self._build_shard(tmp, episodes)
            os.rename(tmp, final)
        except OSError as exc:
            shutil.rmtree(tmp, ignore_errors=True)
            if not final.exists():  # else another writer renamed the same shard into place first
                raise os_error(exc, final) from None
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        try:
            add_to_episodes_table(self.root, final)
        except OSError as exc:
            raise os_error(exc, self.root / layout.EPISODES_PARQUET) from None
        return final

    def _build_shard(self, path: Path, episodes: list[Episode]) -> None:
        """Check, then write: the events are checked a chunk at a time on the threads that write them, each chunk
        right before its files (it is in cache then), while this thread writes the tables."""
        for ep in episodes:
            check_episode(ep, tuple(self.meta["rgb_size"]))
        events = [ep.events.typed() for ep in episodes]
        first_rows = np.cumsum([0] + [len(ev) for ev in events[:-1]])
        found = [(int(row), _FAULT_RANK["start"]) for row, ep, ev in zip(first_rows, episodes, events)
                 if len(ev) and ev.t[0] < ep.t_us[0]]
        all_events = type(events[0]).concatenate(events)
        rgb = episodes[0].rgb if len(episodes) == 1 else np.concatenate([ep.rgb for ep in episodes])
        zarr_root = path / layout.ARRAYS_ZARR
        event_chunks = zip(*(array_chunks(zarr_root, name, values, layout.EVENT_CHUNK) for name, values in (
            (layout.EVENTS_T, all_events.t), (layout.EVENTS_X, all_events.x), (layout.EVENTS_Y, all_events.y),
            (layout.EVENTS_P, all_events.p))))
        event_size = tuple(self.meta["event_size"])
        with ThreadPoolExecutor(WRITE_THREADS, thread_name_prefix="shard-write") as pool:
            faults = [pool.submit(_check_and_write_events, all_events, i * layout.EVENT_CHUNK, chunks, first_rows,
                                  event_size) for i, chunks in enumerate(event_chunks)]
            writes = [pool.submit(write_chunk, *job) for job in array_chunks(zarr_root, layout.RGB, rgb,
                                                                              layout.RGB_CHUNK_FRAMES)
                      ] if has_rgb(self.meta) else []
            offsets = self._write_tables(path, episodes, events)
            writes += [pool.submit(write_chunk, *job) for job in array_chunks(
                zarr_root, layout.FRAME_EVENT_OFFSETS, offsets, layout.EVENT_CHUNK)]
            found += [fault for fault in (f.result() for f in faults) if fault is not None]
            for w in writes:
                w.result()
        if found:  # the first episode's first fault in the order of EVENT_FAULTS
            index = lambda row: int(np.searchsorted(first_rows, row, side="right")) - 1  # noqa: E731
            row, rank = min(found, key=lambda fault: (index(fault[0]), fault[1]))
            message = list(EVENT_FAULTS.values())[rank].format(w=event_size[1], h=event_size[0])
            raise ValueError(f"episode {episodes[index(row)].episode}: {message}")

    def _write_tables(self, path: Path, episodes: list[Episode], events: list) -> np.ndarray:
        """steps, keysteps, episodes tables and shard.json; returns frame_event_offsets (F + 1,) int64."""
        offsets, steps, keysteps, rows = [], [], [], []
        frame_base = keystep_base = event_base = 0
        for ep, ev in zip(episodes, events):
            local = np.append(np.searchsorted(ev.t, ep.t_us, side="left"), len(ev)).astype(np.int64)
            offsets.append(local[:-1] + event_base)
            steps.append(steps_table(ep))
            keysteps.append(keysteps_table(ep, local))
            rows.append(episode_row(ep, layout.shard_name(self.shard_of(ep.episode)), frame_base, keystep_base, event_base))
            frame_base += ep.num_frames
            keystep_base += ep.num_keysteps
            event_base += len(ev)
        offsets.append(np.array([event_base], np.int64))
        tables = [(layout.STEPS_PARQUET, pa.concat_tables(steps)), (layout.KEYSTEPS_PARQUET, pa.concat_tables(keysteps)),
                  (layout.SHARD_EPISODES_PARQUET, pa.Table.from_pylist(rows, schema=EPISODES_SCHEMA))]
        for name, table, recorded in ((layout.TRIGGERS_PARQUET, triggers_table, [ep.triggers for ep in episodes]),
                                      (layout.IMU_PARQUET, imu_table, [ep.imu for ep in episodes])):
            if any(r is not None for r in recorded):  # sidecar tables of recordings that have them
                tables.append((name, pa.concat_tables([table(ep) for ep, r in zip(episodes, recorded) if r is not None])))
        files = {name: write_table_file(table, path / name) for name, table in tables}
        shard_meta = {
            "format": layout.FORMAT_NAME, "version": layout.FORMAT_VERSION,
            "config_hash": self.meta["config_hash"], "episodes": [ep.episode for ep in episodes],
            "num_frames": frame_base, "num_keysteps": keystep_base, "num_events": event_base, "files": files,
        }
        (path / layout.SHARD_JSON).write_text(json.dumps(shard_meta, indent=2) + "\n")
        return np.concatenate(offsets)

    def finish(self) -> Path:
        """Rebuild root/episodes.parquet from all shards in place (also those written on other hosts)."""
        return rebuild_episodes_table(self.root)


def episode_row(ep: Episode, shard: str, frame_start: int, keystep_start: int, event_start: int) -> dict:
    interval = int(np.median(np.diff(ep.t_us))) if ep.num_frames > 1 else 0
    return {
        "episode": ep.episode, "shard": shard, "task": ep.task, "instruction": ep.instruction, "ev": float(ep.ev),
        "seed": int(ep.seed), "success": bool(ep.success), "attempts": int(ep.attempts), "source": ep.source,
        "num_frames": ep.num_frames, "num_keysteps": ep.num_keysteps, "num_events": len(ep.events),
        "duration_us": int(ep.t_us[-1] - ep.t_us[0]) + interval,
        "frame_start": frame_start, "keystep_start": keystep_start, "event_start": event_start,
    }


def check_episode(ep: Episode, rgb_size: tuple[int, int]) -> None:
    """Raise ValueError naming the first field of `ep` that does not fit format v1; the events are checked as they
    are written (_check_and_write_events)."""
    f, k = ep.num_frames, ep.num_keysteps
    name = f"episode {ep.episode}"
    if f < 1 or ep.rgb.shape != (f,) + tuple(rgb_size) + (3,) or ep.rgb.dtype != np.uint8:
        raise ValueError(f"{name}: rgb must be ({f}, {rgb_size[0]}, {rgb_size[1]}, 3) uint8, got {ep.rgb.shape} {ep.rgb.dtype}")
    if np.any(np.diff(ep.t_us) <= 0):
        raise ValueError(f"{name}: frame times t_us must be strictly increasing")
    for field, width in (("eef_pos", 3), ("eef_quat", 4)):
        if getattr(ep, field).shape != (f, width):
            raise ValueError(f"{name}: {field} must be ({f}, {width})")
    if ep.gripper.shape != (f,) or ep.joints.ndim != 2 or len(ep.joints) != f or ep.action.ndim != 2 or len(ep.action) != f:
        raise ValueError(f"{name}: gripper (F,), joints (F, J) and action (F, A) must have F = {f} rows")
    frames = np.asarray(ep.keystep_frame)
    if k < 1 or frames[0] != 0 or np.any(np.diff(frames) <= 0) or frames[-1] >= f:
        raise ValueError(f"{name}: keystep_frame must start at 0, increase strictly and stay below {f}")
    if ep.keystep_target_pos.shape != (k, 3) or ep.keystep_target_quat.shape != (k, 4) or ep.keystep_gripper.shape != (k,):
        raise ValueError(f"{name}: keystep targets must be (K, 3), (K, 4) and (K,) with K = {k}")


# An episode's event faults, in the order they are reported.
EVENT_FAULTS = {"order": "events must be sorted by t", "start": "events start before the first frame",
                "sensor": "event coordinates outside the {w}x{h} sensor", "polarity": "event polarity must be +1 or -1"}
_FAULT_RANK = {kind: i for i, kind in enumerate(EVENT_FAULTS)}


def _check_and_write_events(ev, a: int, chunks: tuple, first_rows: np.ndarray, event_size: tuple[int, int]
                            ) -> tuple[int, int] | None:
    """Check the shard's events from row a on (one chunk of t, x, y, p; the order from row a - 1 on, except at an
    episode's first row), then write the chunk files unless a check fails. Returns None, or (first row of the
    fault, its rank in EVENT_FAULTS)."""
    b = a + len(chunks[0][1])
    t = ev.t[max(a - 1, 0):b]
    down = np.less(t[1:], t[:-1])
    if down.any():
        rows = np.flatnonzero(down) + max(a - 1, 0) + 1
        rows = rows[~np.isin(rows, first_rows)]
        if len(rows):
            return int(rows[0]), _FAULT_RANK["order"]
    x, y, p = ev.x[a:b], ev.y[a:b], ev.p[a:b]
    if x.max() >= event_size[1] or y.max() >= event_size[0]:
        return a + int(np.argmax((x >= event_size[1]) | (y >= event_size[0]))), _FAULT_RANK["sensor"]
    if p.min() < -1 or p.max() > 1 or np.count_nonzero(p) != len(p):
        return a + int(np.argmax((p != 1) & (p != -1))), _FAULT_RANK["polarity"]
    for job in chunks:
        write_chunk(*job)
    return None


def write_table_file(table: pa.Table, path: Path) -> dict:
    """Write a shard's table and return what shard.json records of it: {"bytes": size, "crc32c": CRC-32C}."""
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    data = sink.getvalue()
    with open(path, "wb") as f:
        f.write(data)
    return {"bytes": data.size, "crc32c": google_crc32c.value(memoryview(data))}


def _write_table_atomic(table: pa.Table, out: Path) -> None:
    with replacing(out) as tmp:
        pq.write_table(table, tmp)


def add_to_episodes_table(root: Path, shard: Path) -> None:
    """Merge one finished shard's rows into root/episodes.parquet, under a lock shared by the dataset's writers."""
    out = Path(root) / layout.EPISODES_PARQUET
    with dataset_lock(root, "episodes"):
        new = parquet_table(shard / layout.SHARD_EPISODES_PARQUET)
        if out.exists():
            old = parquet_table(out)
            import pyarrow.compute as pc  # imported when needed: it costs ~0.2 s

            old = old.filter(pc.invert(pc.is_in(old.column("shard"), value_set=pa.array([shard.name]))))
            new = pa.concat_tables([old, new])
        _write_table_atomic(new.sort_by("episode"), out)


def reindex(root: Path) -> Path:
    """`echo-data reindex`: rebuild root/episodes.parquet from the shards, refusing anything in shards/ that is
    not a shard (a file, a folder named otherwise) as well as what rebuild_episodes_table refuses."""
    strays = layout.stray_entries(root)
    if strays:
        raise DatasetError(strays[0], "is not a shard (shards are folders named shard-NNNNN)",
                           f"move it out of {layout.shards_dir(root)}, then rerun")
    return rebuild_episodes_table(root)


def rebuild_episodes_table(root: Path) -> Path:
    """Concatenate every shard's episodes.parquet into root/episodes.parquet, sorted by episode id. Refuses an
    episode stored in two shards, a copied or renamed shard folder, and an episode in a shard it does not belong to."""
    root = Path(root)
    meta = read_dataset_json(root)
    table = episodes_index([(p, read_parquet(p / layout.SHARD_EPISODES_PARQUET)) for p in layout.shard_dirs(root)])
    check_placement(table, meta["episodes_per_shard"], layout.shards_dir(root))
    out = root / layout.EPISODES_PARQUET
    try:
        with dataset_lock(root, "episodes"):
            _write_table_atomic(table, out)
    except OSError as exc:
        raise os_error(exc, out) from None
    return out

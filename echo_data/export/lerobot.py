"""`echo-data export-lerobot`: a format v1 dataset as a LeRobotDataset v3.0 (layout in lerobot_format).

Per frame f of an episode (F frames at the dataset's frame rate, 20 Hz for the simulator):
  observation.images.wrist  the wrist RGB frame, H.264 video (viz.h264)
  observation.state         eef pose, gripper opening, joints (lerobot_format.STATE_DOC)
  action                    the command after the frame (lerobot_format.action_names)
  observation.events        the signed `bins`-bin voxel volume (paper Sec. III-B, echo_data.events) of the events
                            of the interval before the frame, [t_us[f-1], t_us[f]); all zeros at f = 0
  t_us                      the frame's time on the store's integer-microsecond clock, from the episode start
  timestamp                 t_us / 1e6 s (float32), when the clock is regular (every frame within 0.1 ms of
                            f / fps, LeRobot's tolerance for video frames); otherwise f / fps, and t_us keeps the
                            measured times
The raw events go to events/ (lerobot_format), with their t_us on the same clock, and the episodes table keeps each
episode's keystep frames (`echo/keystep_frames`) beside its source id, task, EV, seed and success.

Written part by part: a part's data, video and events files are written under temporary names and renamed, and
its episodes file is renamed last, so a killed export resumes after its last complete part. meta/ and the card
are written at the end.
"""
from __future__ import annotations

import hashlib
import json
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from echo_data.api import EchoDataset, EchoEpisode, open_dataset
from echo_data.export import lerobot_format as fmt
from echo_data.export import lerobot_stats as st
from echo_data.export.lerobot_card import dataset_card
from echo_data.export.steps import EpisodeSteps
from echo_data.outputs import writing
from echo_data.store.errors import DatasetError
from echo_data.store.metadata import atomic_write_text
from echo_data.store.tempnames import sweep_temps_below, temp_path
from echo_data.viz.h264 import H264Config, H264Writer

TIMESTAMP_TOLERANCE_US = 100  # LeRobot decodes a video frame only within 1e-4 s of the asked timestamp
PARAMS_KEY = b"echo_export"
MB = 1 << 20


@dataclass(frozen=True)
class LeRobotConfig:
    """episodes: source episode ids (None = all); bins: time bins of observation.events (0 leaves it out);
    video: H.264 settings of the wrist video; repo_id and license go into the dataset card."""

    episodes: tuple[int, ...] | None = None
    bins: int = 6
    video: H264Config = field(default_factory=H264Config)
    repo_id: str = "local/echo-dataset"
    license: str | None = None


@dataclass
class ExportResult:
    episodes_written: int
    episodes_skipped: int
    frames: int
    events: int
    seconds: float
    timestamps: str  # how the timestamp feature was made


@dataclass(frozen=True)
class Plan:
    """What the whole export needs to know before the first episode: fixed by the source and the config."""

    episodes: list[int]
    tasks: list[str]
    task_of: dict[int, int]
    fps: int
    regular_clock: bool
    num_joints: int
    actions: list[str]
    action_doc: str
    params: dict


def _plan(ds: EchoDataset, cfg: LeRobotConfig) -> Plan:
    rows = {int(r["episode"]): r for r in ds.episodes.to_pylist()}
    wanted = sorted(rows) if cfg.episodes is None else sorted(set(cfg.episodes))
    missing = [e for e in wanted if e not in rows]
    if missing or not wanted:
        raise DatasetError(ds.root, f"no episode {missing[0]}" if missing else "no episodes",
                           f"episodes here: {', '.join(map(str, sorted(rows))) or 'none'}")
    tasks: list[str] = []
    task_of = {}
    for e in wanted:
        task = rows[e]["instruction"] or rows[e]["task"]
        if task not in tasks:
            tasks.append(task)
        task_of[e] = tasks.index(task)
    intervals, widths = [], set()
    for e in wanted:
        ep = ds.episode_with_id(e)
        t = np.asarray(ep.t_us, np.int64)
        intervals.append(np.diff(t))
        widths.add((len(ep.steps.column("joints")[0]), len(ep.steps.column("action")[0])))
    if len(widths) > 1:
        raise DatasetError(ds.root, f"episodes differ in joints/action widths {sorted(widths)}",
                           "export episodes of one robot at a time (--episodes)")
    gaps = np.concatenate(intervals)
    fps = int(round(1e6 / float(np.median(gaps)))) if len(gaps) else 20
    regular = all(_max_clock_error(ds.episode_with_id(e).t_us, fps) <= TIMESTAMP_TOLERANCE_US for e in wanted)
    num_joints, action_width = widths.pop()
    source = ds.meta["config"].get("source", "unknown")
    actions, action_doc = fmt.action_names(source, action_width)
    params = {"source_config_sha256": hashlib.sha256(json.dumps(ds.meta["config"], sort_keys=True).encode()).hexdigest(),
              "episodes": wanted, "bins": cfg.bins, "video": asdict(cfg.video), "fps": fps}
    return Plan(wanted, tasks, task_of, fps, regular, num_joints, actions, action_doc, params)


def _max_clock_error(t_us: np.ndarray, fps: int) -> float:
    """Largest |t_us[f] - t_us[0] - f * 1e6 / fps| over the episode, us."""
    t = np.asarray(t_us, np.int64)
    return float(np.abs((t - t[0]) - np.arange(len(t)) * 1e6 / fps).max()) if len(t) else 0.0


def _event_volumes(ep: EchoEpisode, bins: int, f0: int, f1: int, event_size: tuple[int, int]) -> np.ndarray:
    """(f1 - f0, bins, He, We) float32: frame f's volume of [t_us[f-1], t_us[f]); zeros for frame 0."""
    out = np.zeros((f1 - f0, bins, *event_size), np.float32)
    t = ep.t_us
    for i, f in enumerate(range(max(f0, 1), f1), start=max(f0, 1) - f0):
        out[i] = ep.volume(int(t[f - 1]), int(t[f]), bins)
    return out


def _volume_array(volumes: np.ndarray) -> pa.Array:
    """(F, bins, H, W) float32 as nested lists list<list<list<float>>> (the storage of datasets.Array3D)."""
    n, bins, height, width = volumes.shape
    inner = pa.array(np.ascontiguousarray(volumes).reshape(-1), pa.float32())
    rows = pa.ListArray.from_arrays(pa.array(np.arange(n * bins * height + 1, dtype=np.int32) * width), inner)
    planes = pa.ListArray.from_arrays(pa.array(np.arange(n * bins + 1, dtype=np.int32) * height), rows)
    return pa.ListArray.from_arrays(pa.array(np.arange(n + 1, dtype=np.int32) * bins), planes)


def _fixed(values: np.ndarray) -> pa.Array:
    values = np.ascontiguousarray(values, np.float32)
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1), pa.float32()), values.shape[1])


class _Part:
    """The files of one part (data, wrist video, events, episodes), open until `commit`."""

    BATCH_FRAMES = 32  # frames per data row group: bounds the memory of large event volumes

    def __init__(self, out: Path, part: int, plan: Plan, cfg: LeRobotConfig, ds: EchoDataset):
        self.out, self.part, self.plan, self.cfg, self.event_size = out, part, plan, cfg, ds.event_size
        ids = fmt.part_indices(part)
        self.paths = {"data": out / fmt.DATA_PATH.format(**ids),
                      "video": out / fmt.VIDEO_PATH.format(video_key=fmt.WRIST, **ids),
                      "events": out / fmt.EVENTS_PATH.format(**ids), "episodes": out / fmt.EPISODES_PATH.format(**ids)}
        for p in self.paths.values():
            p.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = {k: temp_path(p) for k, p in self.paths.items() if k in ("data", "events")}
        self.data: pq.ParquetWriter | None = None
        self.events = pq.ParquetWriter(self.tmp["events"], fmt.EVENTS_SCHEMA)
        height, width = ds.rgb_size
        self.video = H264Writer(self.paths["video"], plan.fps, width, height, cfg.video)
        self.rows: list[dict] = []
        self.event_rows = 0

    def size_mb(self) -> float:
        return max(self.tmp["data"].stat().st_size if self.data else 0, self.tmp["events"].stat().st_size) / MB

    def video_mb(self) -> float:
        tmp = temp_path(self.paths["video"])
        return tmp.stat().st_size / MB if tmp.exists() else 0.0

    def add(self, ep: EchoEpisode, episode_index: int, index_start: int) -> dict:
        """Write one episode; returns its row of the episodes table."""
        plan, bins, n = self.plan, self.cfg.bins, ep.num_frames
        steps = EpisodeSteps.of(ep)
        t_rel = steps.t_us - steps.t_us[0]
        timestamps = (t_rel / 1e6 if plan.regular_clock else np.arange(n) / plan.fps).astype(np.float32)
        state = np.concatenate([steps.eef_pos, steps.eef_quat, steps.gripper[:, None], steps.joints], axis=1)
        task = plan.task_of[ep.id]
        columns = {fmt.STATE: state, fmt.ACTION: steps.action, fmt.T_US: t_rel, "timestamp": timestamps,
                   "frame_index": np.arange(n), "episode_index": np.full(n, episode_index),
                   "index": index_start + np.arange(n), "task_index": np.full(n, task)}
        stats = {k: st.vector_stats(v) for k, v in columns.items()}
        rgb_stats = st.rgb_histogram()
        events_stats = st.volume_histogram(bins) if bins else None
        video_from = self.video.frames / plan.fps
        for f0 in range(0, n, self.BATCH_FRAMES):
            f1 = min(n, f0 + self.BATCH_FRAMES)
            rgb = ep.rgb[f0:f1]
            for frame in rgb:
                self.video.write(frame)
            rgb_stats.add(rgb.transpose(3, 0, 1, 2), f1 - f0)
            arrays = {fmt.STATE: _fixed(state[f0:f1]), fmt.ACTION: _fixed(steps.action[f0:f1])}
            if bins:
                volumes = _event_volumes(ep, bins, f0, f1, self.event_size)
                events_stats.add(st.volume_levels(volumes), f1 - f0)
                arrays[fmt.EVENTS] = _volume_array(volumes)
            arrays[fmt.T_US] = pa.array(t_rel[f0:f1], pa.int64())
            arrays["timestamp"] = pa.array(timestamps[f0:f1], pa.float32())
            for name in fmt.INDEX_FEATURES[1:]:
                arrays[name] = pa.array(np.asarray(columns[name][f0:f1], np.int64))
            table = pa.table(arrays)
            if self.data is None:
                self.data = pq.ParquetWriter(self.tmp["data"], table.schema)
            self.data.write_table(table)
        stats[fmt.WRIST] = rgb_stats.stats()
        if events_stats:
            stats[fmt.EVENTS] = events_stats.stats()
        events = ep.events()
        self.events.write_table(pa.table({"episode_index": np.full(len(events), episode_index, np.int64),
                                          "t_us": events.t, "x": events.x, "y": events.y, "p": events.p},
                                         schema=fmt.EVENTS_SCHEMA))
        ids = fmt.part_indices(self.part)
        info = ep.info
        row = {"episode_index": episode_index, "tasks": [plan.tasks[task]], "length": n,
               "data/chunk_index": ids["chunk_index"], "data/file_index": ids["file_index"],
               "dataset_from_index": index_start, "dataset_to_index": index_start + n,
               f"videos/{fmt.WRIST}/chunk_index": ids["chunk_index"], f"videos/{fmt.WRIST}/file_index": ids["file_index"],
               f"videos/{fmt.WRIST}/from_timestamp": video_from, f"videos/{fmt.WRIST}/to_timestamp": video_from + n / plan.fps,
               "meta/episodes/chunk_index": ids["chunk_index"], "meta/episodes/file_index": ids["file_index"],
               "events/chunk_index": ids["chunk_index"], "events/file_index": ids["file_index"],
               "events/from_index": self.event_rows, "events/to_index": self.event_rows + len(events),
               "echo/episode": ep.id, "echo/task": info["task"], "echo/ev": float(info["ev"]),
               "echo/seed": int(info["seed"]), "echo/success": bool(info["success"]), "echo/source": info["source"],
               "echo/keystep_frames": ep.keysteps.column("frame").to_pylist()}
        for feature, s in stats.items():
            for key, value in s.items():
                row[f"stats/{feature}/{key}"] = np.asarray(value).tolist()
        self.event_rows += len(events)
        self.rows.append(row)
        return row

    def commit(self) -> None:
        """Close every file and rename it into place, the episodes file last."""
        self.data.close()
        self.events.close()
        self.video.close()
        for key in ("data", "events"):
            self.tmp[key].replace(self.paths[key])
        table = pa.Table.from_pylist(self.rows)
        table = table.replace_schema_metadata({PARAMS_KEY: json.dumps(self.plan.params).encode()})
        with writing(self.paths["episodes"]) as tmp:
            pq.write_table(table, tmp)

    def abort(self) -> None:
        for writer in (self.data, self.events):
            if writer is not None:
                writer.close()
        self.video.abort()
        for tmp in self.tmp.values():
            tmp.unlink(missing_ok=True)


def _committed_parts(out: Path) -> list[Path]:
    return sorted((out / "meta" / "episodes").glob("chunk-*/file-*.parquet"))


def _prepare_out(out: Path, plan: Plan, overwrite: bool) -> list[dict]:
    """The episode rows of the parts already written with these parameters (resume); [] for a fresh export."""
    parts = _committed_parts(out)
    if out.exists() and any(out.iterdir()) and not parts and not (out / fmt.INFO_PATH).is_file():
        raise DatasetError(out, "exists and is not a LeRobot export", "choose an empty or new --out folder")
    rows = []
    for path in parts:
        table = pq.read_table(path)
        params = json.loads((table.schema.metadata or {}).get(PARAMS_KEY, b"{}"))
        if params != plan.params:
            if not overwrite:
                raise DatasetError(out, "holds an export made with other parameters or from another dataset",
                                   "pass --overwrite to replace it, or choose another --out")
            shutil.rmtree(out)
            return []
        rows.extend(table.to_pylist())
    if overwrite and not parts and out.exists():
        shutil.rmtree(out)
    return rows


def _finish(out: Path, ds: EchoDataset, plan: Plan, cfg: LeRobotConfig, rows: list[dict]) -> None:
    """meta/info.json, meta/stats.json, meta/tasks.parquet and the dataset card, from the episodes tables."""
    rows = sorted(rows, key=lambda r: r["episode_index"])
    names = sorted({k.split("/")[1] for k in rows[0] if k.startswith("stats/")})
    stats = {}
    for feature in names:
        keys = [k.split("/")[2] for k in rows[0] if k.startswith(f"stats/{feature}/")]
        stats[feature] = st.aggregate([{k: np.asarray(r[f"stats/{feature}/{k}"]) for k in keys} for r in rows])
    height, width = ds.rgb_size
    feature_dict = fmt.features(ds.rgb_size, ds.event_size, plan.num_joints, plan.actions, cfg.bins, plan.fps,
                                fmt.video_info(height, width, plan.fps))
    source = ds.meta["config"].get("source", "unknown")
    echo = {
        "source": {"format": ds.meta.get("format"), "version": ds.meta.get("version"), "source": source,
                   "dataset": ds.root.name},
        "event_sensor_size": list(ds.event_size),
        "events": "events_path: one row per event: episode_index, t_us (int64 us from the episode start, the "
                  "clock of the t_us feature), x, y (uint16 pixels), p (int8, +1 ON / -1 OFF); the episodes "
                  "table gives each episode's rows as events/from_index .. events/to_index",
        "observation.state": fmt.STATE_DOC,
        "action": plan.action_doc,
        "observation.events": (f"signed {cfg.bins}-bin voxel volume of the events in [t_us of the previous frame, "
                               "t_us of this frame): per bin and pixel (ON - OFF) / 2 clipped to [-1, 1]; zeros "
                               "at frame 0" if cfg.bins else "left out (--event-bins 0)"),
        "timestamp": ("t_us / 1e6" if plan.regular_clock else "frame_index / fps (the frame clock is irregular; "
                      "t_us holds the measured times)"),
    }
    robot = "panda" if source == "sim" else None
    info = fmt.info_json(plan.fps, feature_dict, len(rows), sum(r["length"] for r in rows), len(plan.tasks), robot, echo)
    (out / "meta").mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / fmt.INFO_PATH, json.dumps(info, indent=4))
    atomic_write_text(out / fmt.STATS_PATH, json.dumps(st.to_json(stats), indent=4))
    with writing(out / fmt.TASKS_PATH) as tmp:
        pq.write_table(fmt.tasks_table(plan.tasks), tmp)
    atomic_write_text(out / fmt.CARD_PATH, dataset_card(info, cfg.repo_id, cfg.license, ds, rows))


def export_lerobot(root: Path, out: Path, cfg: LeRobotConfig = LeRobotConfig(), overwrite: bool = False,
                   progress: bool = True) -> ExportResult:
    """Write (or resume) the LeRobotDataset v3.0 of the dataset at `root` into the folder `out`."""
    start = time.time()
    ds = open_dataset(root)
    out = Path(out)
    if not out.parent.is_dir():
        raise DatasetError(out.parent, "no such folder", f"create it first (mkdir -p {out.parent})")
    if cfg.bins < 0:
        raise DatasetError(out, f"--event-bins {cfg.bins}", "give 0 (no observation.events) or more bins")
    plan = _plan(ds, cfg)
    rows = _prepare_out(out, plan, overwrite)
    sweep_temps_below(out)  # what a killed export left
    done = len(rows)
    part_index = len(_committed_parts(out))
    index = sum(r["length"] for r in rows)
    frames = events = 0
    part = None
    try:
        for i in tqdm(range(done, len(plan.episodes)), desc="export-lerobot", unit="episode", disable=not progress):
            ep = ds.episode_with_id(plan.episodes[i])
            if part is None:
                part = _Part(out, part_index, plan, cfg, ds)
            rows.append(part.add(ep, i, index))
            index += ep.num_frames
            frames += ep.num_frames
            events += int(ep.info["num_events"])
            if part.size_mb() >= fmt.DATA_FILE_MB or part.video_mb() >= fmt.VIDEO_FILE_MB:
                part.commit()
                part, part_index = None, part_index + 1
        if part is not None:
            part.commit()
            part = None
    finally:
        if part is not None:
            part.abort()
    _finish(out, ds, plan, cfg, rows)
    return ExportResult(len(plan.episodes) - done, done, frames, events, time.time() - start,
                        "t_us / 1e6" if plan.regular_clock else "frame_index / fps (irregular clock)")

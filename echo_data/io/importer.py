"""`echo-data import-mcap`: real-robot recordings (MCAP) to format v1 episodes, one episode per recording (or per
--split-topic message), written with DatasetWriter; a rerun resumes.

One clock: every stream is on the host clock (header stamps; events through their estimated sensor offset, see
event_messages), floored to integer us, and t = 0 is the episode's first image. Per episode:
  rgb, t_us     the image stream (repeated stamps dropped);
  events        exact us on that timeline, kept in [0, t_last + frame interval); those before the first frame,
                after the end and off the sensor are dropped and counted;
  joints        arm joints at each frame (nearest previous sample; frames before the first sample take it), in the
                JointState name order without the gripper joint; (F, 0) without a joint topic;
  gripper       the --gripper-joint position scaled to [0, 1] by its range over the recording (1 = open; with
                gripper_closed_high the scale is flipped); NaN without --gripper-joint;
  eef_pos/quat  from the pose topic (xyzw); NaN without one;
  action        the next frame's [eef_pos, eef_quat, gripper] (8 values; the last frame repeats its own);
  keysteps      PerAct's rule (keysteps.py) or a JSON file; targets are the eef pose at the keystep frame and
                gripper_command +1 closed (opening < 0.5) / -1 open, NaN without a gripper.
Beside the shards, imports/input-NNNN.json records per input what was read: files, topics, clock offset and
latency, the counts of dropped events and frames, and the bytes a truncated file lost.
"""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from echo_data.io.keysteps import PerActRule, keysteps_from_file, peract_keysteps
from echo_data.io.mcap_files import recording_files
from echo_data.io.recording import Recording, TopicChoice, read_recording
from echo_data.store import layout
from echo_data.store.episode import Episode, EventArrays
from echo_data.store.errors import DatasetError
from echo_data.store.metadata import atomic_write_text, read_dataset_json
from echo_data.store.writer import DatasetWriter

REPORTS_DIR = "imports"
GRIPPER_CLOSED_BELOW = 0.5  # opening under which the gripper counts as closed


@dataclass(frozen=True)
class ImportConfig:
    topics: TopicChoice = TopicChoice()
    gripper_joint: str | None = None
    gripper_closed_high: bool = False  # the gripper joint grows as it closes (e.g. Robotiq), not as it opens
    task: str = "real"
    instruction: str = ""
    ev: float = 0.0  # lighting label of the recordings, in EV relative to normal light
    keysteps: Path | None = None  # JSON of keystep frames; None: PerAct's rule
    rule: PerActRule = PerActRule()

    def dataset_config(self, inputs: list[Path]) -> dict:
        """What dataset.json records; a rerun must give the same to resume."""
        keysteps = "peract" if self.keysteps is None else {
            "file": Path(self.keysteps).name, "sha256": hashlib.sha256(Path(self.keysteps).read_bytes()).hexdigest()[:16]}
        return {
            "source": "mcap", "inputs": [Path(p).name for p in inputs], "task": self.task,
            "instruction": self.instruction, "ev": float(self.ev),
            "topics": {k: v for k, v in vars(self.topics).items() if v is not None},
            "gripper_joint": self.gripper_joint, "gripper_closed_high": self.gripper_closed_high,
            "keysteps": keysteps, "peract": vars(self.rule),
        }


@dataclass
class ImportResult:
    episodes_written: list[int] = field(default_factory=list)
    episodes_skipped: list[int] = field(default_factory=list)
    events: int = 0
    frames: int = 0
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0


def _gripper_opening(rec: Recording, cfg: ImportConfig, where: Path) -> tuple[np.ndarray, dict]:
    """(F,) float32 opening in [0, 1] at every frame of the recording (NaN without a gripper joint)."""
    if cfg.gripper_joint is None:
        return np.full(len(rec.frame_ns), np.nan, np.float32), {}
    names = rec.joints.names if rec.joints is not None else []
    if cfg.gripper_joint not in names:
        raise DatasetError(where, f"no joint '{cfg.gripper_joint}' on {rec.chosen['joints'] or 'any JointState topic'}; "
                                  f"joints found: {', '.join(names) or 'none'}", "pass one of them with --gripper-joint")
    _, q, _ = rec.joints.series(cfg.gripper_joint)
    lo, hi = float(q.min()), float(q.max())
    at_frames, _ = rec.joints.at_frames(cfg.gripper_joint, rec.frame_ns)
    if hi <= lo:
        return np.full(len(rec.frame_ns), np.nan, np.float32), {"joint": cfg.gripper_joint, "range": [lo, hi]}
    opening = (at_frames - lo) / (hi - lo)
    if cfg.gripper_closed_high:
        opening = 1.0 - opening
    return opening.astype(np.float32), {"joint": cfg.gripper_joint, "range": [lo, hi]}


def _episode_bounds(rec: Recording) -> list[tuple[int, int]]:
    """[first, last) frame ranges of the recording's episodes."""
    if len(rec.split_ns) == 0:
        return [(0, len(rec.frame_ns))]
    starts = np.searchsorted(rec.frame_ns, rec.split_ns, side="left")
    ends = np.append(starts[1:], len(rec.frame_ns))
    return [(int(a), int(b)) for a, b in zip(starts, ends) if b > a]


def _host_event_us(rec: Recording) -> tuple[EventArrays, int, int]:
    """(events sorted by time (stable), shift, how many moved): host time in us of event i is events.t[i] + shift."""
    ev = rec.events
    t, shift = ev.host_us()
    if not ev.sorted and len(t) and np.less(t[1:], t[:-1]).any():
        order = np.argsort(t, kind="stable")
        moved = int(np.count_nonzero(order != np.arange(len(t))))
        return EventArrays(t[order], ev.events.x[order], ev.events.y[order], ev.events.p[order]), shift, moved
    return EventArrays(t, ev.events.x, ev.events.y, ev.events.p), shift, 0


def _episode_windows(frame_us: np.ndarray, bounds: list[tuple[int, int]], where: Path, first_id: int
                     ) -> list[tuple[int, int]]:
    """Host-us [first frame, end) of each episode: end = last frame + median frame interval, but not past the next
    episode's first frame."""
    windows = []
    for k, (a, b) in enumerate(bounds):
        if b - a < 2:
            raise DatasetError(where, f"episode {first_id + k} has {b - a} image(s); at least 2 are needed for a frame "
                                      "interval", "check the image topic, or the --split-topic markers")
        end = int(frame_us[b - 1]) + int(np.median(np.diff(frame_us[a:b])))
        if b < len(frame_us):
            end = min(end, int(frame_us[b]))
        windows.append((int(frame_us[a]), end))
    return windows


def build_episodes(rec: Recording, cfg: ImportConfig, first_id: int, single_episode: bool, where: Path
                   ) -> tuple[list[Episode], dict]:
    """The recording's episodes (ids from first_id) and the provenance report of the recording."""
    frame_us = rec.frame_ns // 1000
    events_us, shift_us, reordered = _host_event_us(rec)
    gripper_all, gripper_info = _gripper_opening(rec, cfg, where)
    arm = [n for n in (rec.joints.names if rec.joints else []) if n != cfg.gripper_joint]
    q_all = np.zeros((len(frame_us), len(arm)), np.float64)
    v_all = np.zeros_like(q_all)
    for j, name in enumerate(arm):
        q_all[:, j], v_all[:, j] = rec.joints.at_frames(name, rec.frame_ns)
    if rec.pose is not None:
        pos_all, quat_all = rec.pose.at_frames(rec.frame_ns)
    else:
        pos_all = np.full((len(frame_us), 3), np.nan, np.float32)
        quat_all = np.full((len(frame_us), 4), np.nan, np.float32)

    bounds = _episode_bounds(rec)
    if not bounds:
        raise DatasetError(where, f"no images after the first {rec.chosen['split']} message", "check --split-topic")
    windows = _episode_windows(frame_us, bounds, where, first_id)
    edges = [np.iinfo(np.int64).min] + [t - shift_us for w in windows for t in w] + [np.iinfo(np.int64).max]
    cuts = np.searchsorted(events_us.t, edges, side="left")  # between windows: gaps (dropped), inside: kept
    episodes, infos = [], []
    for k, ((a, b), (origin, end)) in enumerate(zip(bounds, windows)):
        eid = first_id + k
        i0, i1 = cuts[1 + 2 * k], cuts[2 + 2 * k]
        events_us.t[i0:i1] += shift_us - origin  # episodes' rows are disjoint: shift each in place, keep views
        events = EventArrays(events_us.t[i0:i1], events_us.x[i0:i1], events_us.y[i0:i1], events_us.p[i0:i1])
        gripper, pos, quat = gripper_all[a:b], pos_all[a:b], quat_all[a:b]
        if cfg.keysteps is None:
            closed = np.where(np.isnan(gripper), False, gripper < GRIPPER_CLOSED_BELOW)
            keystep_frame = peract_keysteps(~closed, v_all[a:b], cfg.rule)
        else:
            keystep_frame = keysteps_from_file(cfg.keysteps, eid, b - a, single_episode)
        command = np.where(np.isnan(gripper), np.nan, np.where(gripper < GRIPPER_CLOSED_BELOW, 1.0, -1.0))
        state = np.concatenate([pos, quat, gripper[:, None]], axis=1)
        episodes.append(Episode(
            episode=eid, task=cfg.task, instruction=cfg.instruction, ev=float(cfg.ev), seed=0, success=True,
            t_us=(frame_us[a:b] - origin).astype(np.int64), rgb=rec.rgb[a:b], eef_pos=pos, eef_quat=quat,
            gripper=gripper, joints=q_all[a:b].astype(np.float32),
            action=np.concatenate([state[1:], state[-1:]]).astype(np.float32),
            keystep_frame=keystep_frame, keystep_target_pos=pos[keystep_frame], keystep_target_quat=quat[keystep_frame],
            keystep_gripper=command[keystep_frame].astype(np.float32), events=events, source=f"mcap:{where.name}",
        ))
        infos.append({"episode": eid, "frames": b - a, "first_frame_host_us": origin, "end_host_us": end,
                      "events": len(events), "events_before": int(cuts[1 + 2 * k] - cuts[2 * k]),
                      "keysteps": keystep_frame.tolist()})
    ev = rec.events
    report = {
        "files": [str(p) for p in rec.files],
        "topics": {role: t and {"topic": t, "type": rec.topics[t]} for role, t in rec.chosen.items()},
        "events": {"encoding": ev.encoding, "sensor_size": [ev.height, ev.width], "clock": ev.clock,
                   "sensor_to_host_offset_ns": ev.offset_ns, "median_latency_ns": ev.latency_ns, "packets": ev.packets,
                   "decoded": len(events_us), "kept": int(sum(i["events"] for i in infos)),
                   "before_first_frame": int(cuts[1] - cuts[0]), "after_last_frame": int(cuts[-1] - cuts[-2]),
                   "between_episodes": int(sum(cuts[2 * k + 1] - cuts[2 * k] for k in range(1, len(windows)))),
                   "off_sensor": ev.dropped_off_sensor, "untimed_words": ev.untimed_words, "reordered": reordered},
        "frames": {"images": len(frame_us) + rec.repeated_frames, "repeated_stamps_dropped": rec.repeated_frames,
                   "before_first_split": bounds[0][0]},
        "joints": arm, "gripper": gripper_info,
        "read": [{"file": str(s.path), "bytes": s.size, "complete": s.complete, "bytes_lost": s.bytes_lost,
                  "error": s.error, "cut_record_bytes": s.cut_record_bytes, "cut_record_kind": s.cut_record_kind,
                  "cut_chunk_span_ns": s.cut_chunk_span_ns} for s in rec.stats],
        "episodes": infos,
    }
    return episodes, report


def _report_path(root: Path, index: int) -> Path:
    return Path(root) / REPORTS_DIR / f"input-{index:04d}.json"


def loss_warning(report: dict) -> str | None:
    """One line on what a truncated recording lost, or None if every file was read to its end."""
    lost = [r for r in report["read"] if not r["complete"]]
    if not lost:
        return None
    parts = []
    for r in lost:
        name = Path(r["file"]).name
        if r["bytes_lost"] == 0:
            parts.append(f"{name} ends early (recorder killed?) between two records: what came later was never written")
            continue
        text = f"{name} ends early (recorder killed?): its last {r['bytes_lost'] / 1e3:.1f} kB"
        if r["cut_record_bytes"]:
            text += f", part of a {r['cut_record_bytes'] / 1e3:.1f} kB {r['cut_record_kind']} record"
            if r["cut_chunk_span_ns"]:
                t0, t1 = r["cut_chunk_span_ns"]
                text += f" holding {(t1 - t0) / 1e9:.3f} s of messages"
        parts.append(text + ", could not be read")
    first, last = report["episodes"][0], report["episodes"][-1]
    return "; ".join(parts) + f"; imported {(last['end_host_us'] - first['first_frame_host_us']) / 1e6:.2f} s before the cut"


def _check_sizes(writer: DatasetWriter, ep: Episode, rec: Recording, path: Path) -> None:
    sizes = {"rgb": (tuple(ep.rgb.shape[1:3]), tuple(writer.meta["rgb_size"])),
             "event": ((rec.events.height, rec.events.width), tuple(writer.meta["event_size"]))}
    for what, (got, want) in sizes.items():
        if got != want:
            raise DatasetError(path, f"{what} size {got[0]}x{got[1]} differs from the dataset's {want[0]}x{want[1]}",
                               "import recordings of one camera setup into one dataset, or choose another --out")


def import_mcap(inputs: list[Path], out: Path, cfg: ImportConfig = ImportConfig(), progress: bool = True) -> ImportResult:
    """Import recordings (files or bag directories) into the dataset at `out`, one episode per input (or per
    --split-topic message), ids from 0 in input order. Finished inputs are skipped on a rerun."""
    start = time.perf_counter()
    inputs = [Path(p) for p in inputs]
    recordings = [recording_files(p) for p in inputs]
    config = cfg.dataset_config(inputs)
    result = ImportResult()
    writer = None
    if (Path(out) / layout.DATASET_JSON).exists():
        meta = read_dataset_json(out)
        writer = DatasetWriter(out, config, meta["rgb_size"], meta["event_size"], meta["episodes_per_shard"])
    total = sum(f.stat().st_size for files in recordings for f in files)
    next_id = 0
    with tqdm(total=total, unit="B", unit_scale=True, desc="import-mcap", disable=not progress) as bar:
        for index, (path, files) in enumerate(zip(inputs, recordings)):
            report_path = _report_path(out, index)
            if writer is not None and report_path.exists():
                done = [e["episode"] for e in json.loads(report_path.read_text())["episodes"]]
                if not writer.pending(done):
                    result.episodes_skipped += done
                    next_id = max(done) + 1
                    bar.update(sum(f.stat().st_size for f in files))
                    continue
            bar.set_postfix_str(path.name)
            rec = read_recording(files, cfg.topics, bar.update)
            episodes, report = build_episodes(rec, cfg, next_id, len(inputs) == 1 and not len(rec.split_ns), path)
            if writer is None:
                writer = DatasetWriter(out, config, episodes[0].rgb.shape[1:3], (rec.events.height, rec.events.width))
            _check_sizes(writer, episodes[0], rec, path)
            pending = set(writer.pending([ep.episode for ep in episodes]))
            for ep in episodes:
                if ep.episode in pending:
                    writer.write_shard([ep])
                    result.episodes_written.append(ep.episode)
                    result.events += len(ep.events)
                    result.frames += ep.num_frames
                else:
                    result.episodes_skipped.append(ep.episode)
            report_path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(report_path, json.dumps(report, indent=2) + "\n")
            warning = loss_warning(report)
            if warning:
                result.warnings.append(warning)
            if report["events"]["decoded"] == 0:
                result.warnings.append(f"{path.name}: no events decoded from {rec.chosen['events']}")
            next_id += len(episodes)
    if writer is not None:
        writer.finish()
    result.seconds = time.perf_counter() - start
    return result

"""`echo-data import`: real recordings to format v1 episodes, one episode per recording (or per --split-topic
message), written with DatasetWriter; a rerun resumes. The recording's kind is told by its content (sources.py).

One clock: every stream is on the recording's clock (ROS: host time, header stamps, events through their
estimated sensor offset, see event_messages; .raw / .aedat4: the sensor's clock), floored to integer us, and t = 0
is the episode's first frame. Per episode:
  rgb, t_us     the image stream (repeated stamps dropped); a recording without images takes the frame clock
                --frame-rate HZ: ticks k / HZ (rounded to us) from its first event or trigger to its last, rgb
                (F, 0, 0, 3)
                and dataset.json frame_clock {"source": "rate", "rate_hz": HZ} (schemas/README.md);
  events        exact us on that timeline, kept in [0, t_last + frame interval); those before the first frame,
                after the end and off the sensor are dropped and counted;
  triggers      the camera's external triggers in the same window (triggers.parquet); imu its IMU (imu.parquet);
  joints        arm joints at each frame (nearest previous sample; frames before the first sample take it), in the
                JointState name order without the gripper joint, or the joint_* columns of --proprio;
                (F, 0) without either;
  gripper       the --gripper-joint position scaled to [0, 1] by its range over the recording (1 = open; with
                gripper_closed_high the scale is flipped), or the gripper column of --proprio; NaN without;
  eef_pos/quat  from the pose topic or --proprio (xyzw); NaN without;
  action        the next frame's [eef_pos, eef_quat, gripper] (8 values; the last frame repeats its own);
  keysteps      a JSON file, else the keysteps the recording carries (export-mcap's /keysteps), else PerAct's
                rule (keysteps.py); targets are the eef pose at the keystep frame and gripper_command +1 closed
                (opening < 0.5) / -1 open, NaN without a gripper;
  task, instruction, ev   the flags, else what the recording says (export-mcap's metadata), else "real", "", 0.
Beside the shards, imports/input-NNNN.json records per input what was read: files, topics, clock offset and
latency, the counts of dropped events and frames, triggers, and the bytes a truncated file lost.
"""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from echo_data.io.keysteps import PerActRule, keysteps_from_file, peract_keysteps
from echo_data.io.recording import Recording, TopicChoice
from echo_data.io.sources import RawOptions, SourceSpec, detect, read_source
from echo_data.store import layout
from echo_data.store.episode import Episode, EventArrays
from echo_data.store.errors import DatasetError
from echo_data.store.metadata import atomic_write_text, read_dataset_json
from echo_data.store.writer import DatasetWriter, shard_claim

REPORTS_DIR = "imports"
GRIPPER_CLOSED_BELOW = 0.5  # opening under which the gripper counts as closed


def _file_id(path: Path | None) -> dict | None:
    if path is None:
        return None
    return {"file": Path(path).name, "sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]}


@dataclass(frozen=True)
class ImportConfig:
    topics: TopicChoice = TopicChoice()
    gripper_joint: str | None = None
    gripper_closed_high: bool = False  # the gripper joint grows as it closes (e.g. Robotiq), not as it opens
    task: str | None = None  # None: the recording's own label, else "real"
    instruction: str | None = None
    ev: float | None = None  # lighting label of the recordings, in EV relative to normal light
    keysteps: Path | None = None  # JSON of keystep frames; None: recorded keysteps, else PerAct's rule
    rule: PerActRule = PerActRule()
    stamp_anchor: str = "first"  # which event of an evt3 packet its header stamp follows (event_messages)
    frame_rate: float | None = None  # Hz: the frame clock of recordings without images
    proprio: Path | None = None  # robot state table of a rig without ROS (proprio_file)
    raw: RawOptions = RawOptions()

    def dataset_config(self, inputs: list[Path]) -> dict:
        """What dataset.json records; a rerun must give the same to resume."""
        keysteps = "auto" if self.keysteps is None else _file_id(self.keysteps)
        return {
            "source": "import", "inputs": [Path(p).name for p in inputs], "task": self.task,
            "instruction": self.instruction, "ev": None if self.ev is None else float(self.ev),
            "topics": {k: v for k, v in vars(self.topics).items() if v is not None},
            "gripper_joint": self.gripper_joint, "gripper_closed_high": self.gripper_closed_high,
            "keysteps": keysteps, "peract": vars(self.rule), "stamp_anchor": self.stamp_anchor,
            "frame_rate_hz": self.frame_rate, "proprio": _file_id(self.proprio),
            "sensor_size": self.raw.sensor_size, "video": [_file_id(v) for v in self.raw.video],
            "video_times": [_file_id(v) for v in self.raw.video_times],
        }


@dataclass
class ImportResult:
    episodes_written: list[int] = field(default_factory=list)
    episodes_skipped: list[int] = field(default_factory=list)
    events: int = 0
    frames: int = 0
    triggers: int = 0
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0


def _gripper_opening(rec: Recording, cfg: ImportConfig, where: Path, frame_ns: np.ndarray) -> tuple[np.ndarray, dict]:
    """(F,) float32 opening in [0, 1] at every frame of the recording (NaN without a gripper joint)."""
    if cfg.gripper_joint is None:
        return np.full(len(frame_ns), np.nan, np.float32), {}
    names = rec.joints.names if rec.joints is not None else []
    if cfg.gripper_joint not in names:
        raise DatasetError(where, f"no joint '{cfg.gripper_joint}' on {rec.chosen.get('joints') or 'any JointState topic'}; "
                                  f"joints found: {', '.join(names) or 'none'}", "pass one of them with --gripper-joint")
    _, q, _ = rec.joints.series(cfg.gripper_joint)
    lo, hi = float(q.min()), float(q.max())
    at_frames, _ = rec.joints.at_frames(cfg.gripper_joint, frame_ns)
    if hi <= lo:
        return np.full(len(frame_ns), np.nan, np.float32), {"joint": cfg.gripper_joint, "range": [lo, hi]}
    opening = (at_frames - lo) / (hi - lo)
    if cfg.gripper_closed_high:
        opening = 1.0 - opening
    return opening.astype(np.float32), {"joint": cfg.gripper_joint, "range": [lo, hi]}


def frame_state(rec: Recording, cfg: ImportConfig, frame_ns: np.ndarray, where: Path, proprio=None) -> dict:
    """Robot state at every frame: joints (F, J), joint_velocity (F, J), gripper (F,), pos (F, 3), quat (F, 4),
    joint_names, gripper_info; from the recording's topics, or from a ProprioTable."""
    if proprio is not None:
        state = proprio.at_frames(frame_ns)
        return {**state, "joint_names": proprio.joint_names, "gripper_info": {"column": "gripper"}}
    gripper, gripper_info = _gripper_opening(rec, cfg, where, frame_ns)
    arm = [n for n in (rec.joints.names if rec.joints else []) if n != cfg.gripper_joint]
    q = np.zeros((len(frame_ns), len(arm)), np.float64)
    v = np.zeros_like(q)
    for j, name in enumerate(arm):
        q[:, j], v[:, j] = rec.joints.at_frames(name, frame_ns)
    if rec.pose is not None:
        pos, quat = rec.pose.at_frames(frame_ns)
    else:
        pos = np.full((len(frame_ns), 3), np.nan, np.float32)
        quat = np.full((len(frame_ns), 4), np.nan, np.float32)
    return {"joints": q, "joint_velocity": v, "gripper": gripper, "pos": pos, "quat": quat, "joint_names": arm,
            "gripper_info": gripper_info}


def frame_clock_us(first_us: int, last_us: int, rate_hz: float) -> np.ndarray:
    """(F,) int64 ticks first_us + round(k * 1e6 / rate_hz) that are not after last_us."""
    count = int(np.floor((last_us - first_us) * rate_hz / 1e6 + 1e-9)) + 1
    return first_us + np.round(np.arange(count) * (1e6 / rate_hz)).astype(np.int64)


def _episode_bounds(frame_ns: np.ndarray, split_ns: np.ndarray) -> list[tuple[int, int]]:
    """[first, last) frame ranges of the recording's episodes."""
    if len(split_ns) == 0:
        return [(0, len(frame_ns))]
    starts = np.searchsorted(frame_ns, split_ns, side="left")
    ends = np.append(starts[1:], len(frame_ns))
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
            raise DatasetError(where, f"episode {first_id + k} has {b - a} frame(s); at least 2 are needed for a frame "
                                      "interval", "check the image topic, the --split-topic markers or --frame-rate")
        end = int(frame_us[b - 1]) + int(np.median(np.diff(frame_us[a:b])))
        if b < len(frame_us):
            end = min(end, int(frame_us[b]))
        windows.append((int(frame_us[a]), end))
    return windows


def _frames(rec: Recording, cfg: ImportConfig, events_us: EventArrays, shift_us: int, where: Path
            ) -> tuple[np.ndarray, np.ndarray]:
    """(frame_ns (F,), rgb (F, H, W, 3)): the recording's images, or the frame clock of an event-only one."""
    if rec.rgb is not None:
        if cfg.frame_rate is not None:
            raise DatasetError(where, f"--frame-rate is for recordings without images; this one has images on "
                                      f"{rec.chosen.get('image')}", "drop --frame-rate")
        return rec.frame_ns, rec.rgb
    if cfg.frame_rate is None:
        raise DatasetError(where, "no images (no image topic, frame stream or --video)",
                           "import it event-only with --frame-rate HZ, or pair a video with --video FILE.mp4")
    if not len(events_us):
        raise DatasetError(where, "no events to put a frame clock on", "check the recording")
    triggers = rec.events.trigger_host_us()
    first = min([int(events_us.t[0]) + shift_us] + ([int(triggers.min())] if len(triggers) else []))
    last = max([int(events_us.t[-1]) + shift_us] + ([int(triggers.max())] if len(triggers) else []))
    frame_us = frame_clock_us(first, last, cfg.frame_rate)
    return frame_us * 1000, np.zeros((len(frame_us), 0, 0, 3), np.uint8)


def _keystep_frames(rec: Recording, cfg: ImportConfig, eid: int, a: int, b: int, frame_ns: np.ndarray,
                    single_episode: bool, state: dict) -> tuple[np.ndarray, str]:
    """(K,) keystep frames of the episode whose frames are [a, b), and where they came from."""
    if cfg.keysteps is not None:
        return keysteps_from_file(cfg.keysteps, eid, b - a, single_episode), "file"
    if rec.keystep_ns is not None:
        near = np.clip(np.searchsorted(frame_ns, rec.keystep_ns, side="left"), 0, len(frame_ns) - 1)
        before = np.clip(near - 1, 0, len(frame_ns) - 1)
        near = np.where(np.abs(frame_ns[before] - rec.keystep_ns) < np.abs(frame_ns[near] - rec.keystep_ns), before, near)
        inside = near[(near >= a) & (near < b)] - a
        return np.unique(np.concatenate([[0], inside])).astype(np.int64), "recorded"
    gripper = state["gripper"][a:b]
    closed = np.where(np.isnan(gripper), False, gripper < GRIPPER_CLOSED_BELOW)
    return peract_keysteps(~closed, state["joint_velocity"][a:b], cfg.rule), "peract"


def _labels(rec: Recording, cfg: ImportConfig) -> tuple[str, str, float]:
    """(task, instruction, ev): the flags where given, else the recording's own labels, else 'real', '', 0."""
    task = cfg.task if cfg.task is not None else rec.labels.get("task", "real")
    instruction = cfg.instruction if cfg.instruction is not None else rec.labels.get("instruction", "")
    ev = cfg.ev if cfg.ev is not None else float(rec.labels.get("ev", 0.0))
    return task, instruction, float(ev)


def build_episodes(rec: Recording, cfg: ImportConfig, first_id: int, single_episode: bool, where: Path,
                   proprio=None, kind: str = "mcap") -> tuple[list[Episode], dict]:
    """The recording's episodes (ids from first_id) and the provenance report of the recording."""
    events_us, shift_us, reordered = _host_event_us(rec)
    frame_ns, rgb = _frames(rec, cfg, events_us, shift_us, where)
    frame_us = frame_ns // 1000
    state = frame_state(rec, cfg, frame_ns, where, proprio)
    task, instruction, ev_label = _labels(rec, cfg)
    trigger_us = rec.events.trigger_host_us()
    trigger_order = np.argsort(trigger_us, kind="stable")
    trigger_us = trigger_us[trigger_order]
    triggers_all = rec.events.triggers.select(trigger_order)
    imu = rec.imu
    imu_us = None if imu is None else imu.t // 1000

    bounds = _episode_bounds(frame_ns, rec.split_ns)
    if not bounds:
        raise DatasetError(where, f"no frames after the first {rec.chosen.get('split')} message", "check --split-topic")
    windows = _episode_windows(frame_us, bounds, where, first_id)
    edges = [np.iinfo(np.int64).min] + [t - shift_us for w in windows for t in w] + [np.iinfo(np.int64).max]
    cuts = np.searchsorted(events_us.t, edges, side="left")  # between windows: gaps (dropped), inside: kept
    episodes, infos = [], []
    for k, ((a, b), (origin, end)) in enumerate(zip(bounds, windows)):
        eid = first_id + k
        i0, i1 = cuts[1 + 2 * k], cuts[2 + 2 * k]
        events_us.t[i0:i1] += shift_us - origin  # episodes' rows are disjoint: shift each in place, keep views
        events = EventArrays(events_us.t[i0:i1], events_us.x[i0:i1], events_us.y[i0:i1], events_us.p[i0:i1])
        j0, j1 = np.searchsorted(trigger_us, [origin, end], side="left")
        triggers = triggers_all.select(slice(j0, j1))
        triggers.t = trigger_us[j0:j1] - origin
        samples = None
        if imu is not None:
            m0, m1 = np.searchsorted(imu_us, [origin, end], side="left")
            samples = imu.select(slice(m0, m1))
            samples.t = imu_us[m0:m1] - origin
        gripper, pos, quat = state["gripper"][a:b], state["pos"][a:b], state["quat"][a:b]
        keystep_frame, keystep_source = _keystep_frames(rec, cfg, eid, a, b, frame_ns, single_episode, state)
        command = np.where(np.isnan(gripper), np.nan, np.where(gripper < GRIPPER_CLOSED_BELOW, 1.0, -1.0))
        robot = np.concatenate([pos, quat, gripper[:, None]], axis=1)
        episodes.append(Episode(
            episode=eid, task=task, instruction=instruction, ev=ev_label, seed=0, success=True,
            t_us=(frame_us[a:b] - origin).astype(np.int64), rgb=rgb[a:b], eef_pos=pos, eef_quat=quat,
            gripper=gripper, joints=state["joints"][a:b].astype(np.float32),
            action=np.concatenate([robot[1:], robot[-1:]]).astype(np.float32),
            keystep_frame=keystep_frame, keystep_target_pos=pos[keystep_frame], keystep_target_quat=quat[keystep_frame],
            keystep_gripper=command[keystep_frame].astype(np.float32), events=events, source=f"{kind}:{where.name}",
            triggers=triggers, imu=samples,
        ))
        infos.append({"episode": eid, "frames": b - a, "first_frame_host_us": origin, "end_host_us": end,
                      "events": len(events), "events_before": int(cuts[1 + 2 * k] - cuts[2 * k]),
                      "triggers": len(triggers), "keysteps": keystep_frame.tolist(), "keysteps_from": keystep_source})
    ev = rec.events
    kept_triggers = int(sum(i["triggers"] for i in infos))
    report = {
        "kind": kind,
        "files": [str(p) for p in rec.files],
        "topics": {role: t and {"topic": t, "type": rec.topics.get(t, t)} for role, t in rec.chosen.items()},
        "labels": {"task": task, "instruction": instruction, "ev": ev_label, "recorded": rec.labels},
        "events": {"encoding": ev.encoding, "sensor_size": [ev.height, ev.width], "clock": ev.clock,
                   "stamp_anchor": ev.stamp_anchor or None,
                   "sensor_to_host_offset_ns": ev.offset_ns, "median_latency_ns": ev.latency_ns, "packets": ev.packets,
                   "decoded": len(events_us), "kept": int(sum(i["events"] for i in infos)),
                   "before_first_frame": int(cuts[1] - cuts[0]), "after_last_frame": int(cuts[-1] - cuts[-2]),
                   "between_episodes": int(sum(cuts[2 * k + 1] - cuts[2 * k] for k in range(1, len(windows)))),
                   "off_sensor": ev.dropped_off_sensor, "untimed_words": ev.untimed_words, "reordered": reordered},
        "triggers": {"decoded": len(trigger_us), "kept": kept_triggers, "outside_episodes": len(trigger_us) - kept_triggers,
                     "channels": sorted(set(triggers_all.channel.tolist()))},
        "frames": {"source": "images" if rec.rgb is not None else "frame clock",
                   "frame_rate_hz": cfg.frame_rate if rec.rgb is None else None,
                   "images": len(frame_us) + rec.repeated_frames if rec.rgb is not None else 0,
                   "repeated_stamps_dropped": rec.repeated_frames, "before_first_split": bounds[0][0]},
        "imu_samples": None if imu is None else len(imu),
        "joints": state["joint_names"], "gripper": state["gripper_info"],
        "proprio": None if proprio is None else str(cfg.proprio),
        "details": rec.details,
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
        if r["bytes_lost"] == 0 and r["cut_record_kind"]:  # a decoder that does not say where it stopped
            parts.append(f"{name} ends early (recorder killed?) in an {r['cut_record_kind']}: what came later could "
                         "not be read")
            continue
        if r["bytes_lost"] == 0:
            parts.append(f"{name} ends early (recorder killed?) between two records: what came later was never written")
            continue
        text = f"{name} ends early (recorder killed?): its last {r['bytes_lost'] / 1e3:.1f} kB"
        if r["bytes_lost"] < 4:
            text = f"{name} ends early (recorder killed?) inside a word: its last {r['bytes_lost']} byte(s)"
        if r["cut_record_bytes"]:
            text += f", part of a {r['cut_record_bytes'] / 1e3:.1f} kB {r['cut_record_kind']} record"
            if r["cut_chunk_span_ns"]:
                t0, t1 = r["cut_chunk_span_ns"]
                text += f" holding {(t1 - t0) / 1e9:.3f} s of messages"
        parts.append(text + ", could not be read")
    first, last = report["episodes"][0], report["episodes"][-1]
    return "; ".join(parts) + f"; imported {(last['end_host_us'] - first['first_frame_host_us']) / 1e6:.2f} s before the cut"


def _warnings(report: dict, path: Path, rec: Recording) -> list[str]:
    out = [w for w in [loss_warning(report)] if w]
    events = report["events"]
    if events["decoded"] == 0:
        out.append(f"{path.name}: no events decoded from {rec.chosen.get('events')}")
    if events["untimed_words"]:
        out.append(f"{path.name}: {events['untimed_words']} words before the stream's first time word could not be "
                   "timed (a stream that starts mid-way); they were skipped")
    return out


def _check_sizes(writer, ep: Episode, rec: Recording, path: Path) -> None:
    sizes = {"rgb": (tuple(ep.rgb.shape[1:3]), tuple(writer.meta["rgb_size"])),
             "event": ((rec.events.height, rec.events.width), tuple(writer.meta["event_size"]))}
    for what, (got, want) in sizes.items():
        if got != want:
            raise DatasetError(path, f"{what} size {got[0]}x{got[1]} differs from the dataset's {want[0]}x{want[1]}",
                               "import recordings of one camera setup into one dataset, or choose another --out")


def _writer(out: Path, config: dict, episodes: list[Episode], rec: Recording, cfg: ImportConfig, meta: dict | None):
    if meta is not None:
        return DatasetWriter(out, config, meta["rgb_size"], meta["event_size"], meta["episodes_per_shard"],
                             meta.get("frame_clock"))
    clock = None if rec.rgb is not None else {"source": "rate", "rate_hz": float(cfg.frame_rate)}
    return DatasetWriter(out, config, episodes[0].rgb.shape[1:3], (rec.events.height, rec.events.width),
                         frame_clock=clock)


def _raw_options(specs: list[SourceSpec], raw: RawOptions) -> list[RawOptions]:
    """Per input: the sensor size, and the i-th --video / --video-times for the i-th .raw input."""
    raws = [i for i, spec in enumerate(specs) if spec.kind == "raw"]
    for flag, given in (("--video", raw.video), ("--video-times", raw.video_times)):
        if given and len(given) != len(raws):
            raise DatasetError(Path(given[0]), f"{len(given)} {flag} file(s) for {len(raws)} .raw recording(s)",
                               f"give one {flag} per .raw input, in the same order")
    out = [RawOptions(raw.sensor_size) for _ in specs]
    for k, i in enumerate(raws):
        out[i] = RawOptions(raw.sensor_size, raw.video[k] if raw.video else None,
                            raw.video_times[k] if raw.video_times else None)
    return out


class _ImportRun:
    """One `import_recordings` call: the writer (made once the first recording gives the sizes), the result, and
    the import of one input while its claim is held."""

    def __init__(self, out: Path, cfg: ImportConfig, config: dict, single: bool, proprio, bar):
        self.out, self.cfg, self.config, self.single, self.proprio, self.bar = Path(out), cfg, config, single, proprio, bar
        self.writer = None
        self.result = ImportResult()

    def existing_writer(self):
        """The dataset's writer once dataset.json exists (made by this run or by another run at once), else None."""
        if self.writer is None and (self.out / layout.DATASET_JSON).exists():
            self.writer = _writer(self.out, self.config, [], None, self.cfg, read_dataset_json(self.out))
        return self.writer

    def done(self, index: int) -> list[int] | None:
        """The episode ids of input `index` if its report is written and all of them are stored, else None."""
        report_path = _report_path(self.out, index)
        if self.existing_writer() is None or not report_path.exists():
            return None
        ids = [e["episode"] for e in json.loads(report_path.read_text())["episodes"]]
        return None if self.writer.pending(ids) else ids

    def skip(self, ids: list[int], spec: SourceSpec) -> int:
        self.result.episodes_skipped += ids
        self.bar.update(sum(f.stat().st_size for f in spec.files))
        return max(ids) + 1

    def import_input(self, index: int, path: Path, spec: SourceSpec, options: RawOptions, first_id: int) -> int:
        """Read input `index`, store its episodes (ids from first_id) and its report; returns the next free id."""
        self.bar.set_postfix_str(path.name)
        rec = read_source(spec, self.cfg.topics, options, self.cfg.stamp_anchor, self.bar.update)
        episodes, report = build_episodes(rec, self.cfg, first_id, self.single and not len(rec.split_ns), path,
                                          self.proprio, spec.kind)
        if self.existing_writer() is None:
            self.writer = _writer(self.out, self.config, episodes, rec, self.cfg, None)
        _check_sizes(self.writer, episodes[0], rec, path)
        pending = set(self.writer.pending([ep.episode for ep in episodes]))
        for ep in episodes:
            if ep.episode in pending:
                self.writer.write_shard([ep])
                self.result.episodes_written.append(ep.episode)
                self.result.events += len(ep.events)
                self.result.frames += ep.num_frames
                self.result.triggers += len(ep.triggers)
            else:
                self.result.episodes_skipped.append(ep.episode)
        report_path = _report_path(self.out, index)
        report_path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(report_path, json.dumps(report, indent=2) + "\n")
        self.result.warnings += _warnings(report, path, rec)
        return first_id + len(episodes)


def import_recordings(inputs: list[Path], out: Path, cfg: ImportConfig = ImportConfig(), progress: bool = True
                      ) -> ImportResult:
    """Import recordings (files or bag folders, of any kind sources.py reads) into the dataset at `out`, one
    episode per input (or per --split-topic message), ids from 0 in input order. Finished inputs are skipped on a
    rerun.

    Runs at once on one dataset share the inputs: each input is imported while its run holds the claim on the
    shard of its first episode (DatasetWriter.claim). Without --split-topic input i is episode i, so a run passes
    over inputs another run holds and comes back to them at the end (importing one only if its holder died);
    with --split-topic an input's ids follow from the episodes of the inputs before it, so the runs take turns.
    """
    from tqdm import tqdm

    start = time.perf_counter()
    out = Path(out)
    inputs = [Path(p) for p in inputs]
    specs: list[SourceSpec] = [detect(p) for p in inputs]
    options = _raw_options(specs, cfg.raw)
    config = cfg.dataset_config(inputs)
    proprio = None
    if cfg.proprio is not None:
        from echo_data.io.proprio_file import read_proprio

        proprio = read_proprio(cfg.proprio)
    one_each = cfg.topics.split is None  # input i is episode i
    created = not out.exists()
    total = sum(f.stat().st_size for spec in specs for f in spec.files)
    with tqdm(total=total, unit="B", unit_scale=True, desc="import", disable=not progress) as bar:
        run = _ImportRun(out, cfg, config, len(inputs) == 1, proprio, bar)
        try:
            later, next_id = [], 0
            for index, (path, spec) in enumerate(zip(inputs, specs)):
                done = run.done(index)
                if done:
                    next_id = run.skip(done, spec)
                    continue
                with shard_claim(out, next_id, wait=not one_each) as mine:
                    done = run.done(index)  # another run may have finished it meanwhile
                    if not mine:
                        later.append((index, next_id))
                        next_id += 1
                    elif done:
                        next_id = run.skip(done, spec)
                    else:
                        next_id = run.import_input(index, path, spec, options[index], next_id)
            for index, first_id in later:
                with shard_claim(out, first_id, wait=True):
                    done = run.done(index)
                    if done:
                        run.skip(done, specs[index])
                    else:  # its holder died before storing it
                        run.import_input(index, inputs[index], specs[index], options[index], first_id)
        finally:
            if created and run.writer is None:
                _remove_empty(out)
    if run.writer is not None:
        run.writer.finish()
    run.result.seconds = time.perf_counter() - start
    return run.result


def _remove_empty(out: Path) -> None:
    """Remove the folders a failed first import made for its claims (nothing is in them unless another run wrote)."""
    for folder in (layout.shards_dir(out), out):
        try:
            folder.rmdir()
        except OSError:
            return

"""import-mcap / export-mcap: recordings written with mcap_ros2's writer from synthetic episodes with known events,
imported and compared exactly; export -> import round trips; truncated files; errors; keysteps."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer
from typer.testing import CliRunner

from cli.data import app
from echo_data.io import msgdefs
from echo_data.io.evt3 import WRAP_US, Evt3Encoder
from echo_data.io.exporter import export_episode
from echo_data.io.importer import ImportConfig, import_recordings
from echo_data.io.keysteps import peract_keysteps
from echo_data.io.recording import TopicChoice
from echo_data.io.sources import SUPPORTED
from echo_data.store import Dataset, DatasetError, EventArrays
from echo_data.store.synthetic import synthetic_dataset, synthetic_episode
from echo_data.viz import event_frame

HOST0_NS = 1_712_000_000_123_456_000  # host time of frame 0
SENSOR0_US = WRAP_US - 300_000  # evt3 sensor clock at frame 0: the 24-bit time wraps 0.3 s into the recording
PACKET_US = 2000
JOINT_PERIOD_US = 10_000
NAMES = [f"arm_{j}" for j in range(7)]


def host_ns(t_us):
    return HOST0_NS + np.asarray(t_us, np.int64) * 1000


def stamp(ns):
    ns = int(ns)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def header(ns):
    return {"stamp": stamp(ns), "frame_id": "cam"}


@pytest.fixture(scope="module")
def episode():
    """12 frames of a 32x48 sensor (not square, so x/y swaps show), with extra events before frame 0 and after the
    end that an import must drop."""
    ep = synthetic_episode(0, seed=5, num_frames=12, height=32, width=48)
    rng = np.random.default_rng(0)
    early = EventArrays(np.sort(rng.integers(-4000, 0, 50)), rng.integers(0, 48, 50).astype(np.uint16),
                        rng.integers(0, 32, 50).astype(np.uint16), rng.choice(np.array([-1, 1], np.int8), 50))
    end = int(ep.t_us[-1]) + 50_000
    late = EventArrays(np.sort(rng.integers(end, end + 3000, 30)), early.x[:30], early.y[:30], early.p[:30])
    return ep, EventArrays.concatenate([early, ep.events, late]).typed()


def packets(t_us):
    """[start, stop) row ranges of consecutive PACKET_US windows that hold events."""
    cuts = np.flatnonzero(np.diff(np.floor_divide(t_us, PACKET_US))) + 1
    return list(zip(np.concatenate([[0], cuts]), np.append(cuts, len(t_us))))


def event_messages(kind: str, ev: EventArrays, width: int, height: int, rng):
    """(log_time_ns, msg) of the events as `kind`: 'evt3', 'mono', 'dvs' or 'prophesee'."""
    encoder = Evt3Encoder()
    for seq, (a, b) in enumerate(packets(ev.t)):
        t, x, y, p = ev.t[a:b], ev.x[a:b], ev.y[a:b], ev.p[a:b]
        if kind.startswith("evt3"):
            sensor = t + SENSOR0_US
            latency = 0 if seq == 3 else int(rng.integers(0, 2_000_000))  # ns after the packet's first event
            ns = int(host_ns(t[0])) + latency  # the driver stamps a packet when its first buffer arrives
            words = encoder.encode(EventArrays(sensor, x, y, p))
            big = kind == "evt3-mixed-endian" and 100 <= seq < 130  # their chunks go message by message, the rest as runs
            yield ns, {"header": header(ns), "height": height, "width": width, "seq": seq, "time_base": 0,
                       "encoding": "evt3", "is_bigendian": big, "events": words.astype(">u2" if big else "<u2").tobytes()}
        elif kind == "mono":
            window = int(t[0]) // PACKET_US * PACKET_US
            time_base = (SENSOR0_US + window) * 1000
            dt = (SENSOR0_US + t) * 1000 - time_base + 999  # sub-us detail the import floors away
            u64 = np.uint64
            packed = dt.astype(u64) | x.astype(u64) << u64(32) | y.astype(u64) << u64(48) | (p > 0).astype(u64) << u64(63)
            ns = int(host_ns(window))
            yield ns, {"header": header(ns), "height": height, "width": width, "seq": seq, "time_base": time_base,
                       "encoding": "mono", "is_bigendian": False, "events": packed.astype("<u8").tobytes()}
        else:
            ns = int(host_ns(t[-1]))
            yield ns, {"header": header(ns), "height": height, "width": width, "events": [
                {"x": int(xi), "y": int(yi), "ts": stamp(host_ns(ti)), "polarity": bool(pi > 0)}
                for ti, xi, yi, pi in zip(t.tolist(), x.tolist(), y.tolist(), p.tolist())]}


def image_message(rgb: np.ndarray, ns: int, encoding: str):
    h, w, _ = rgb.shape
    if encoding in ("png", "jpeg"):
        ok, buf = cv2.imencode(".png" if encoding == "png" else ".jpg", rgb[..., ::-1].copy())
        return {"header": header(ns), "format": encoding, "data": buf.tobytes()}
    data = {"rgb8": rgb, "bgr8": rgb[..., ::-1], "mono8": rgb[..., :1]}[encoding]
    return {"header": header(ns), "height": h, "width": w, "encoding": encoding, "is_bigendian": 0,
            "step": w * data.shape[2], "data": np.ascontiguousarray(data).tobytes()}


EVENT_TYPE = {"evt3": msgdefs.EVENT_PACKET, "evt3-mixed-endian": msgdefs.EVENT_PACKET, "mono": msgdefs.EVENT_PACKET, "dvs": msgdefs.DVS_EVENT_ARRAY,
              "prophesee": msgdefs.PROPHESEE_EVENT_ARRAY}


def write_recording(paths, ep, events: EventArrays, kind="evt3", image="rgb8", split_at_us=None, chunk_size=1 << 20,
                    markers_us=(), extra_topics=(), joint_period_us=JOINT_PERIOD_US, proprio=True,
                    compression=CompressionType.ZSTD):
    """Write the episode as a recording to `paths` (several: a split bag, cut at split_at_us)."""
    paths = [Path(p) for p in paths]
    h, w = ep.rgb.shape[1:3]
    he, we = 32, 48
    rng = np.random.default_rng(1)
    msgs = [(int(host_ns(t)), "/cam/image", image_message(rgb, int(host_ns(t)), image)) for t, rgb in zip(ep.t_us, ep.rgb)]
    log_ns = 0
    for ns, m in event_messages(kind, events, we, he, rng):  # a recorder logs one topic's packets in order
        log_ns = max(log_ns, ns)
        msgs.append((log_ns, "/dvs/events", m))
    sample_us = np.arange(-20_000, int(ep.t_us[-1]) + 20_000, joint_period_us) if proprio else []
    frame_of = np.clip(np.searchsorted(ep.t_us, sample_us, side="right") - 1, 0, ep.num_frames - 1).astype(int)
    for t, f in zip(sample_us, frame_of):
        ns = int(host_ns(t))
        msgs.append((ns, "/joint_states", {"header": header(ns), "name": NAMES + ["finger"],
                                           "position": ep.joints[f].tolist() + [0.04 * float(ep.gripper[f])],
                                           "velocity": [], "effort": []}))
        msgs.append((ns, "/tcp_pose", {"header": header(ns), "pose": {
            "position": dict(zip("xyz", ep.eef_pos[f].tolist())),
            "orientation": dict(zip("xyzw", ep.eef_quat[f].tolist()))}}))
    msgs += [(int(host_ns(t)), "/episode_start", {"stamp": stamp(host_ns(t)), "level": 20, "name": "", "msg": "start",
                                                  "file": "", "function": "", "line": 0}) for t in markers_us]
    msgs.sort(key=lambda m: m[0])  # stable: packets keep their order
    types = {"/cam/image": msgdefs.COMPRESSED_IMAGE if image in ("png", "jpeg") else msgdefs.IMAGE,
             "/dvs/events": EVENT_TYPE[kind], **dict(extra_topics)}
    if proprio:
        types.update({"/joint_states": msgdefs.JOINT_STATE, "/tcp_pose": msgdefs.POSE_STAMPED})
    if markers_us:
        types["/episode_start"] = msgdefs.LOG
    cut = int(host_ns(split_at_us)) if split_at_us is not None else None
    groups = [[m for m in msgs if cut is None or m[0] < cut], [m for m in msgs if cut is not None and m[0] >= cut]]
    for path, group in zip(paths, groups):
        with open(path, "wb") as f:
            writer = Writer(f, chunk_size=chunk_size, compression=compression)
            schemas = {t: writer.register_msgdef(ty, msgdefs.definition(ty)) for t, ty in types.items()}
            for ns, topic, msg in group:
                writer.write_message(topic, schemas[topic], msg, log_time=ns, publish_time=ns)
            for topic, ty in extra_topics:  # a channel for each extra topic, so it is listed
                writer.write_message(topic, schemas[topic], {"header": header(HOST0_NS)} if ty == msgdefs.POSE_STAMPED
                                     else image_message(ep.rgb[0], HOST0_NS, "rgb8"), log_time=HOST0_NS)
            writer.finish()
    return paths


def assert_same_events(got: EventArrays, want: EventArrays):
    assert len(got) == len(want)
    for k in "txyp":
        np.testing.assert_array_equal(getattr(got, k), getattr(want, k), err_msg=k)


CONFIG = ImportConfig(gripper_joint="finger")


@pytest.mark.parametrize("kind", ["evt3", "evt3-mixed-endian", "mono", "dvs", "prophesee"])
def test_import_each_event_message_type_exactly(tmp_path, episode, kind):
    ep, events = episode
    chunk_size = 1 << 13 if kind == "evt3-mixed-endian" else 1 << 20  # many chunks, with and without big-endian
    (path,) = write_recording([tmp_path / f"{kind}.mcap"], ep, events, kind, chunk_size=chunk_size)
    result = import_recordings([path], tmp_path / "ds", CONFIG, progress=False)
    assert result.episodes_written == [0]
    got = Dataset(tmp_path / "ds").episode(0)
    assert Dataset(tmp_path / "ds").event_size == (32, 48)
    assert_same_events(got.all_events(), ep.events)
    np.testing.assert_array_equal(got.rgb(), ep.rgb)
    np.testing.assert_array_equal(got.t_us, ep.t_us)
    steps = got.steps
    np.testing.assert_array_equal(np.asarray(steps.column("joints").to_pylist(), np.float32), ep.joints)
    np.testing.assert_array_equal(steps.column("gripper").to_numpy(), ep.gripper)
    np.testing.assert_array_equal(np.asarray(steps.column("eef_pos").to_pylist(), np.float32), ep.eef_pos)
    report = json.loads((tmp_path / "ds" / "imports" / "input-0000.json").read_text())
    assert report["events"]["before_first_frame"] == 50 and report["events"]["after_last_frame"] == 30
    assert report["topics"]["events"] == {"topic": "/dvs/events", "type": EVENT_TYPE[kind]}
    offset = 0 if kind in ("dvs", "prophesee") else HOST0_NS - SENSOR0_US * 1000
    assert report["events"]["sensor_to_host_offset_ns"] == offset
    if kind.startswith("evt3"):
        assert 0 < report["events"]["median_latency_ns"] < 2_000_000


def without_chunks(path: Path, out: Path) -> Path:
    """The same recording written with every record at the top level (no chunks, no message indexes)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer as McapWriter

    with open(path, "rb") as f, open(out, "wb") as o:
        writer = McapWriter(o, use_chunking=False)
        writer.start()
        ids = {}
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.id not in ids:
                sid = writer.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding, sid)
            writer.add_message(ids[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()
    return out


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.LZ4, "unchunked"])
def test_chunk_compressions(tmp_path, episode, compression):
    """Records are walked by our reader: uncompressed and lz4 chunks, and a file without chunks, import the same
    events."""
    ep, events = episode
    chunked = CompressionType.ZSTD if compression == "unchunked" else compression
    (path,) = write_recording([tmp_path / "r.mcap"], ep, events, compression=chunked, chunk_size=1 << 14)
    if compression == "unchunked":
        path = without_chunks(path, tmp_path / "flat.mcap")
    import_recordings([path], tmp_path / "ds", CONFIG, progress=False)
    got = Dataset(tmp_path / "ds").episode(0)
    assert_same_events(got.all_events(), ep.events)
    np.testing.assert_array_equal(got.rgb(), ep.rgb)


@pytest.mark.parametrize("image", ["bgr8", "mono8", "png", "jpeg"])
def test_image_encodings(tmp_path, episode, image):
    ep, events = episode
    (path,) = write_recording([tmp_path / "r.mcap"], ep, events, image=image)
    import_recordings([path], tmp_path / "ds", CONFIG, progress=False)
    rgb = Dataset(tmp_path / "ds").episode(0).rgb().astype(np.int16)
    want = np.repeat(ep.rgb[..., :1], 3, axis=3) if image == "mono8" else ep.rgb
    if image == "jpeg":
        assert np.abs(rgb - want).mean() < 4
    else:
        np.testing.assert_array_equal(rgb, want)


def test_evt3_recording_longer_than_the_time_wrap(tmp_path, episode):
    ep, _ = episode
    rng = np.random.default_rng(2)
    n = ep.num_frames
    long_ep = dataclasses.replace(ep, t_us=np.arange(n, dtype=np.int64) * 3_500_000)  # 42 s
    t = np.sort(np.concatenate([rng.integers(0, 12_000_000, 2000), rng.integers(31_000_000, 42_000_000, 2000)]))
    events = EventArrays(t, rng.integers(0, 48, 4000).astype(np.uint16), rng.integers(0, 32, 4000).astype(np.uint16),
                         rng.choice(np.array([-1, 1], np.int8), 4000))  # 19 s without a single event in the middle
    (path,) = write_recording([tmp_path / "long.mcap"], long_ep, events, joint_period_us=500_000)
    import_recordings([path], tmp_path / "ds", CONFIG, progress=False)
    got = Dataset(tmp_path / "ds").episode(0)
    assert_same_events(got.all_events(), events)
    assert got.all_events().t[-1] + SENSOR0_US > 2 * WRAP_US


def test_export_import_round_trip(tmp_path):
    root = synthetic_dataset(tmp_path / "syn", num_episodes=2)
    counts = export_episode(root, 1, tmp_path / "ep1.mcap", progress=False)
    src = Dataset(root).episode(1)
    assert counts["/wrist/image_raw"] == src.num_frames and counts["/keysteps"] == src.num_keysteps
    import_recordings([tmp_path / "ep1.mcap"], tmp_path / "back", ImportConfig(gripper_joint="gripper"), progress=False)
    got = Dataset(tmp_path / "back").episode(0)
    assert_same_events(got.all_events(), src.all_events())
    np.testing.assert_array_equal(got.rgb(), src.rgb())
    np.testing.assert_array_equal(got.t_us, src.t_us)
    for column in ("joints", "eef_pos", "eef_quat", "gripper"):
        assert got.steps.column(column).to_pylist() == src.steps.column(column).to_pylist(), column
    again = tmp_path / "again.mcap"
    export_episode(root, 1, again, progress=False)
    assert again.read_bytes() == (tmp_path / "ep1.mcap").read_bytes()  # same episode, same bytes


def test_event_frames_are_red_and_blue(tmp_path):
    from mcap.reader import make_reader

    root = synthetic_dataset(tmp_path / "syn", num_episodes=1)
    export_episode(root, 0, tmp_path / "e.mcap", progress=False)
    src = Dataset(root).episode(0)
    with open(tmp_path / "e.mcap", "rb") as f:
        reader = make_reader(f)
        schema, channel, message = next(m for m in reader.iter_messages(topics=["/wrist/event_frame"]))
        assert schema.name == "foxglove_msgs/msg/RawImage"
    from mcap_ros2._dynamic import generate_dynamic

    msg = generate_dynamic(schema.name, schema.data.decode())[schema.name](message.data)
    img = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width, 3)
    ev = src.frame_events(0, 1)
    net = np.zeros((64, 64))
    np.add.at(net, (ev.y, ev.x), ev.p)
    np.testing.assert_array_equal(img, event_frame(ev, 64, 64))
    red, blue = img[..., 0].astype(int), img[..., 2].astype(int)
    assert (red[net > 0] > blue[net > 0]).all() and (blue[net < 0] > red[net < 0]).all()
    assert (img[net == 0] == 255).all() and (net != 0).any()
    assert message.log_time == 1_700_000_000 * 10**9 + int(src.t_us[1]) * 1000


def test_truncated_recording_imports_what_is_readable(tmp_path, episode):
    from mcap.reader import make_reader

    ep, events = episode
    (path,) = write_recording([tmp_path / "full.mcap"], ep, events, chunk_size=16 << 10)
    data = path.read_bytes()
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    mid = next(c for c in chunks if c.chunk_start_offset + c.chunk_length > 0.6 * len(data))
    for name, size in (("cut60.mcap", int(len(data) * 0.6)), ("cut_in_chunk.mcap", mid.chunk_start_offset + 100)):
        cut = tmp_path / name
        cut.write_bytes(data[:size])
        out = tmp_path / f"ds_{name}"
        result = import_recordings([cut], out, CONFIG, progress=False)
        assert len(result.warnings) == 1 and f"{name} ends early" in result.warnings[0]
        report = json.loads((out / "imports" / "input-0000.json").read_text())["read"][0]
        assert report["bytes"] == size and 0 < report["bytes_lost"] < report["cut_record_bytes"] < 2 * (16 << 10)
        assert f"its last {report['bytes_lost'] / 1e3:.1f} kB" in result.warnings[0]
        got = Dataset(out).episode(0)
        assert 0.4 * ep.num_frames <= got.num_frames < ep.num_frames
        np.testing.assert_array_equal(got.rgb(), ep.rgb[: got.num_frames])
        ev = got.all_events()  # a prefix of the recorded events
        assert len(ev) > 0.3 * len(ep.events)
        assert_same_events(ev, EventArrays(*(getattr(ep.events, k)[: len(ev)] for k in "txyp")))
    assert report["cut_record_kind"] == "CHUNK"
    assert report["cut_chunk_span_ns"] == [mid.message_start_time, mid.message_end_time]
    assert f"holding {(mid.message_end_time - mid.message_start_time) / 1e9:.3f} s of messages" in result.warnings[0]
    cut = tmp_path / "cut_between.mcap"
    cut.write_bytes(data[: mid.chunk_start_offset])
    result = import_recordings([cut], tmp_path / "ds_between", CONFIG, progress=False)
    assert "cut_between.mcap ends early (recorder killed?) between two records" in result.warnings[0]
    assert Dataset(tmp_path / "ds_between").episode(0).num_frames == Dataset(out).episode(0).num_frames


def test_split_bag_directory_and_split_topic(tmp_path, episode):
    ep, events = episode
    bag = tmp_path / "bag"
    bag.mkdir()
    write_recording([bag / "bag_0.mcap", bag / "bag_1.mcap"], ep, events, split_at_us=262_345,
                    markers_us=[0, 300_000])
    import_recordings([bag], tmp_path / "one", CONFIG, progress=False)
    assert_same_events(Dataset(tmp_path / "one").episode(0).all_events(), ep.events)
    cfg = ImportConfig(gripper_joint="finger", topics=TopicChoice(split="/episode_start"))
    result = import_recordings([bag], tmp_path / "two", cfg, progress=False)
    assert result.episodes_written == [0, 1]
    ds = Dataset(tmp_path / "two")
    first, second = ds.episode(0), ds.episode(1)
    assert (first.num_frames, second.num_frames) == (6, 6)
    np.testing.assert_array_equal(second.t_us, ep.t_us[6:] - 300_000)
    cut = np.searchsorted(ep.events.t, 300_000)
    assert_same_events(first.all_events(), EventArrays(*(getattr(ep.events, k)[:cut] for k in "txyp")))
    second_events = second.all_events()
    np.testing.assert_array_equal(second_events.t, ep.events.t[cut:] - 300_000)


def test_rerun_resumes(tmp_path, episode):
    ep, events = episode
    a, = write_recording([tmp_path / "a.mcap"], ep, events)
    b, = write_recording([tmp_path / "b.mcap"], ep, events, kind="dvs")
    out = tmp_path / "ds"
    assert import_recordings([a, b], out, CONFIG, progress=False).episodes_written == [0, 1]
    shard = out / "shards" / "shard-00001"
    before = (shard / "steps.parquet").read_bytes()
    import shutil

    shutil.rmtree(shard)  # as if the run had died before writing it
    again = import_recordings([a, b], out, CONFIG, progress=False)
    assert (again.episodes_written, again.episodes_skipped) == ([1], [0])
    assert (shard / "steps.parquet").read_bytes() == before
    with pytest.raises(DatasetError, match="inputs differ"):
        import_recordings([b, a], out, CONFIG, progress=False)


def test_errors_name_the_file_and_list_topics(tmp_path, episode):
    ep, events = episode
    (path,) = write_recording([tmp_path / "r.mcap"], ep, events)
    with pytest.raises(DatasetError, match=r"r\.mcap: no topic /nope; topics found: .*/dvs/events "
                                           r"\(event_camera_msgs/msg/EventPacket\)"):
        import_recordings([path], tmp_path / "x", ImportConfig(topics=TopicChoice(events="/nope")), progress=False)
    with pytest.raises(DatasetError, match=r"topic /tcp_pose is geometry_msgs/msg/PoseStamped, --events-topic needs"):
        import_recordings([path], tmp_path / "x", ImportConfig(topics=TopicChoice(events="/tcp_pose")), progress=False)
    with pytest.raises(DatasetError, match="no joint 'gripper'.*joints found: arm_0"):
        import_recordings([path], tmp_path / "x", ImportConfig(gripper_joint="gripper"), progress=False)
    (two,) = write_recording([tmp_path / "two.mcap"], ep, events, extra_topics=[("/cam2/image", msgdefs.IMAGE)])
    with pytest.raises(DatasetError, match="several image topics: /cam/image .*, /cam2/image"):
        import_recordings([two], tmp_path / "x", CONFIG, progress=False)
    no_events = tmp_path / "no_events.mcap"
    with open(no_events, "wb") as f:
        writer = Writer(f)
        schema = writer.register_msgdef(msgdefs.IMAGE, msgdefs.definition(msgdefs.IMAGE))
        writer.write_message("/cam/image", schema, image_message(ep.rgb[0], HOST0_NS, "rgb8"), log_time=HOST0_NS)
        writer.finish()
    runner = CliRunner()
    res = runner.invoke(app, ["import-mcap", str(no_events), "--out", str(tmp_path / "x")])
    assert res.exit_code == 1
    assert res.output.strip().splitlines()[-1].startswith(f"error: {no_events}: no events topic")
    (tmp_path / "notes.mcap").write_text("not a recording")
    res = runner.invoke(app, ["import-mcap", str(tmp_path / "notes.mcap"), "--out", str(tmp_path / "y")])
    assert res.exit_code == 1 and res.output.strip().splitlines()[-1] == (
        f"error: {tmp_path / 'notes.mcap'}: not a recording this import reads (it starts with 'not a record') "
        f"(supported: {SUPPORTED})")
    res = runner.invoke(app, ["export-mcap", str(tmp_path / "x"), "--episode", "0", "--out", str(tmp_path / "a.bag")])
    assert res.exit_code == 2 and res.output.strip() == f"error: --out: {tmp_path / 'a.bag'}: use a .mcap file name"
    res = runner.invoke(app, ["import-mcap", str(no_events), "--out", str(tmp_path / "x"), "--keysteps", "k.json"])
    assert res.exit_code == 2 and res.output.startswith("error: --keysteps: no such file k.json")


def test_keysteps_from_a_file(tmp_path, episode):
    ep, events = episode
    (path,) = write_recording([tmp_path / "r.mcap"], ep, events)
    spec = tmp_path / "keysteps.json"
    spec.write_text(json.dumps([4, 9]))
    import_recordings([path], tmp_path / "ds", ImportConfig(keysteps=spec), progress=False)
    ks = Dataset(tmp_path / "ds").episode(0).keysteps
    assert ks.column("frame").to_pylist() == [0, 4, 9]
    assert ks.column("segment_t0_us").to_pylist() == [0, 0, int(ep.t_us[4])]
    assert np.isnan(ks.column("gripper_command").to_numpy()).all()  # no --gripper-joint
    spec.write_text(json.dumps([4, 40]))
    with pytest.raises(DatasetError, match="keysteps.json: episode 0 has frames 0..11, keysteps name frame 40"):
        import_recordings([path], tmp_path / "ds2", ImportConfig(keysteps=spec), progress=False)


def test_events_out_of_order_are_sorted(tmp_path, episode):
    ep, _ = episode
    rng = np.random.default_rng(3)
    order = np.arange(len(ep.events))
    for a, b in packets(ep.events.t):  # shuffle every packet: EventArray events carry their own times
        order[a:b] = rng.permutation(order[a:b])
    shuffled = EventArrays(*(getattr(ep.events, k)[order] for k in "txyp"))
    write_recording([tmp_path / "r.mcap"], ep, shuffled, kind="dvs")
    import_recordings([tmp_path / "r.mcap"], tmp_path / "ds", CONFIG, progress=False)
    got = Dataset(tmp_path / "ds").episode(0).all_events()
    np.testing.assert_array_equal(got.t, ep.events.t)
    key = lambda e: np.lexsort((e.p, e.x, e.y, e.t))  # noqa: E731
    for k in "xyp":
        np.testing.assert_array_equal(getattr(got, k)[key(got)], getattr(ep.events, k)[key(ep.events)])
    report = json.loads((tmp_path / "ds" / "imports" / "input-0000.json").read_text())
    assert report["events"]["reordered"] > len(ep.events) // 2


def test_missing_proprioception_is_nan(tmp_path, episode):
    ep, events = episode
    (path,) = write_recording([tmp_path / "r.mcap"], ep, events, proprio=False)
    import_recordings([path], tmp_path / "ds", progress=False)
    got = Dataset(tmp_path / "ds").episode(0)
    assert got.steps.column("joints").to_pylist() == [[]] * ep.num_frames
    for column in ("eef_pos", "eef_quat", "gripper", "action"):
        assert np.isnan(np.asarray(got.steps.column(column).to_pylist(), np.float64)).all(), column
    assert got.keysteps.column("frame").to_pylist() == [0, 11]  # no gripper change, no joints to stop: the end
    assert_same_events(got.all_events(), ep.events)


def test_peract_rule():
    n = 30
    gripper_open = np.ones(n, bool)
    gripper_open[12:] = False  # closes at frame 12
    velocity = np.full((n, 7), 0.5)
    velocity[20:24] = 0.05  # the arm pauses for four frames
    assert peract_keysteps(gripper_open, velocity).tolist() == [0, 12, 20, 29]
    velocity[20:] = 0.0  # stops for good: re-arms every stop_buffer + 1 frames, never at n - 2
    assert peract_keysteps(gripper_open, velocity).tolist() == [0, 12, 20, 25, 29]
    assert peract_keysteps(np.ones(5, bool), np.ones((5, 2))).tolist() == [0, 4]
    assert peract_keysteps(np.ones(12, bool), np.zeros((12, 0))).tolist() == [0, 11]


def test_joint_series_from_two_publishers():
    """An arm and a gripper on one JointState topic, headers of changing length: each joint's samples come back in
    time order (the names of a repeated list are parsed once, never across a shifted layout)."""
    from mcap_ros2._dynamic import serialize_dynamic

    from echo_data.io.proprio import JointSeries

    encode = serialize_dynamic(msgdefs.JOINT_STATE, msgdefs.definition(msgdefs.JOINT_STATE))[msgdefs.JOINT_STATE]
    series = JointSeries()
    sent = []
    for k in range(12):
        ns = 1_000_000 * (12 - k)  # arriving newest first
        if k % 3 == 2:
            names, q, frame = ["finger"], [0.01 * k], "gripper_link"
        else:
            names, q, frame = NAMES, [k + 0.1 * j for j in range(7)], "base" + "_" * (k % 2)
        sent += [(n, ns, v) for n, v in zip(names, q)]
        series.add(encode({"header": {"stamp": stamp(ns), "frame_id": frame}, "name": names, "position": q,
                           "velocity": q if names == NAMES else [], "effort": []}), 0)
    assert series.names == NAMES + ["finger"]
    for name in series.names:
        want = sorted((ns, v) for n, ns, v in sent if n == name)
        t, q, v = series.series(name)
        assert t.tolist() == [w[0] for w in want] and q.tolist() == [w[1] for w in want]
        assert np.isnan(v).all() if name == "finger" else v.tolist() == q.tolist()

"""`echo-data import` on what real rigs write, made here with known content: the clock anchor of evt3 packets, a
DVSync-style .raw with its .mp4, robot state from a table, export-mcap's labels, and every refused format."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from cli.data import app
from echo_data.io.event_messages import EventTopicDecoder
from echo_data.io.evt3 import Evt3Encoder
from echo_data.io.exporter import export_episode
from echo_data.io.importer import ImportConfig, import_recordings
from echo_data.io.msgdefs import EVENT_PACKET
from echo_data.io.sources import SUPPORTED, RawOptions
from echo_data.store import Dataset, DatasetError, EventArrays
from echo_data.store.synthetic import synthetic_dataset
from tests.echo_data.io.test_mcap import assert_same_events

SENSOR0_US = 1_700_000_000_000_000  # DVSync-style absolute sensor clock, us
W, H = 64, 48


def packet_cdr(words: np.ndarray, stamp_ns: int) -> bytes:
    from mcap_ros2._dynamic import serialize_dynamic
    from echo_data.io import msgdefs

    encode = serialize_dynamic(EVENT_PACKET, msgdefs.definition(EVENT_PACKET))[EVENT_PACKET]
    return encode({"header": {"stamp": {"sec": stamp_ns // 10**9, "nanosec": stamp_ns % 10**9}, "frame_id": ""},
                   "height": H, "width": W, "seq": 0, "time_base": 0, "encoding": "evt3", "is_bigendian": False,
                   "events": words.astype("<u2").tobytes()})


def test_stamp_anchor_first_finds_the_offset_within_a_millisecond():
    """Packets of 4-12 ms of events; the host stamps each when its first buffer arrives, 0.3-3 ms after the packet's
    first event (USB and driver latency). Anchoring on the first event recovers the sensor-to-host offset within
    1 ms; anchoring on the last moves it by about a packet span."""
    rng = np.random.default_rng(4)
    offset_ns = 1_712_345_678_901_234_000 - 5_000_000 * 1000
    encoder = Evt3Encoder()
    start = 5_000_000
    packets = []
    for _ in range(60):
        span = int(rng.integers(4_000, 12_001))
        t = np.sort(rng.integers(start, start + span, 300))
        t[0], t[-1] = start, start + span - 1
        ev = EventArrays(t, rng.integers(0, W, 300).astype(np.uint16), rng.integers(0, H, 300).astype(np.uint16),
                         np.where(rng.random(300) < 0.5, 1, -1).astype(np.int8))
        latency_ns = int(rng.uniform(0.3e6, 3e6))
        packets.append((encoder.encode(ev), int(t[0]) * 1000 + offset_ns + latency_ns))
        start += span
    estimates = {}
    for anchor in ("first", "last"):
        decoder = EventTopicDecoder(EVENT_PACKET, stamp_anchor=anchor)
        for words, stamp in packets:
            decoder.add(packet_cdr(words, stamp), stamp)
        estimates[anchor] = decoder.finish().offset_ns - offset_ns
    assert abs(estimates["first"]) < 1_000_000
    assert estimates["last"] < -3_000_000  # the last event is 4-12 ms after the first: the offset comes out early


def write_dvsync(tmp_path, aps_start: int | None = SENSOR0_US + 2000, cut_words: int = 0):
    """A .raw of events from SENSOR0_US (header as DVSync writes it) and an .mp4 of 10 frames at 25 fps."""
    rng = np.random.default_rng(5)
    t = np.sort(rng.integers(SENSOR0_US, SENSOR0_US + 420_000, 5000))
    ev = EventArrays(t, rng.integers(0, W, 5000).astype(np.uint16), rng.integers(0, H, 5000).astype(np.uint16),
                     np.where(rng.random(5000) < 0.5, 1, -1).astype(np.int8))
    words = Evt3Encoder().encode(ev)
    noise = np.array([0x2000 | 5, 0x0000 | 7, 0x2000 | 9][:cut_words], np.uint16)  # before any time word
    header = f"% camera_integrator_name DVSense\n% format EVT3;height={H};width={W}\n"
    header += f"% dvs_start_timestamp {SENSOR0_US}\n" + (f"% aps_start_timestamp {aps_start}\n" if aps_start else "")
    raw = tmp_path / "rec.raw"
    raw.write_bytes(header.encode() + b"% end\n" + np.concatenate([noise, words]).astype("<u2").tobytes())
    video = tmp_path / "rec.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 25, (W, H))
    for k in range(10):
        writer.write(np.full((H, W, 3), 20 * k + 10, np.uint8))
    writer.release()
    return raw, video, ev


def test_dvsync_raw_with_its_video(tmp_path):
    raw, video, ev = write_dvsync(tmp_path)
    out = tmp_path / "ds"
    import_recordings([raw], out, ImportConfig(raw=RawOptions(video=(video,))), progress=False)
    ep = Dataset(out).episode(0)
    np.testing.assert_array_equal(ep.t_us, np.arange(10) * 40_000)  # container times from the first frame
    assert np.abs(ep.rgb()[:, 20, 30, 0].astype(int) - (20 * np.arange(10) + 10)).max() <= 5  # mp4v is lossy
    first_frame = SENSOR0_US + 2000
    keep = (ev.t >= first_frame) & (ev.t < first_frame + 400_000)
    assert_same_events(ep.all_events(), EventArrays(ev.t[keep] - first_frame, ev.x[keep], ev.y[keep], ev.p[keep]))
    report = json.loads((out / "imports" / "input-0000.json").read_text())
    assert report["details"]["dvs_start_timestamp_us"] == SENSOR0_US
    assert report["details"]["frame_times"] == "container time + aps_start_timestamp"
    assert report["events"]["before_first_frame"] == int(np.count_nonzero(ev.t < first_frame))


def test_video_times_file_and_missing_start(tmp_path):
    raw, video, ev = write_dvsync(tmp_path, aps_start=None)
    with pytest.raises(DatasetError, match="no aps_start_timestamp.*--video-times"):
        import_recordings([raw], tmp_path / "a", ImportConfig(raw=RawOptions(video=(video,))), progress=False)
    times = tmp_path / "times.csv"
    times.write_text("frame,t_us\n" + "".join(f"{k},{SENSOR0_US + 1000 + 41_000 * k}\n" for k in range(10)))
    import_recordings([raw], tmp_path / "b", ImportConfig(raw=RawOptions(video=(video,), video_times=(times,))),
                      progress=False)
    np.testing.assert_array_equal(Dataset(tmp_path / "b").episode(0).t_us, np.arange(10) * 41_000)
    times.write_text("1\n2\n")
    with pytest.raises(DatasetError, match="2 frame times for a video of 10 frames"):
        import_recordings([raw], tmp_path / "c", ImportConfig(raw=RawOptions(video=(video,), video_times=(times,))),
                          progress=False)


def test_stream_that_starts_mid_way_reports_untimed_words(tmp_path):
    raw, _, ev = write_dvsync(tmp_path, cut_words=3)
    result = import_recordings([raw], tmp_path / "ds", ImportConfig(frame_rate=100), progress=False)
    report = json.loads((tmp_path / "ds" / "imports" / "input-0000.json").read_text())
    assert report["events"]["untimed_words"] == 3 and report["events"]["decoded"] == len(ev)
    assert any("3 words before the stream's first time word could not be timed" in w for w in result.warnings)


def test_proprio_table(tmp_path):
    raw, video, _ = write_dvsync(tmp_path)
    t = SENSOR0_US + 2000 + np.arange(0, 400_000, 10_000)
    table = tmp_path / "robot.csv"
    rows = ["t_us,joint_a,joint_b,gripper,eef_x,eef_y,eef_z,eef_qx,eef_qy,eef_qz,eef_qw"]
    for k, ti in enumerate(t[::-1]):  # any order
        rows.append(f"{ti},{0.01 * ti % 7},{-k},{1.0 if ti < SENSOR0_US + 200_000 else 0.0},{ti % 3},0.5,0.25,0,0,0,1")
    table.write_text("\n".join(rows) + "\n")
    out = tmp_path / "ds"
    import_recordings([raw], out, ImportConfig(proprio=table, raw=RawOptions(video=(video,))), progress=False)
    ep = Dataset(out).episode(0)
    frame_host = SENSOR0_US + 2000 + ep.t_us
    at = np.searchsorted(t, frame_host, side="right") - 1  # the last sample at or before each frame
    np.testing.assert_allclose(np.asarray(ep.steps.column("joints").to_pylist())[:, 0], (0.01 * t[at]) % 7, rtol=1e-6)
    np.testing.assert_array_equal(ep.steps.column("gripper").to_numpy(), np.where(t[at] < SENSOR0_US + 200_000, 1, 0))
    np.testing.assert_allclose(np.asarray(ep.steps.column("eef_pos").to_pylist())[:, 0], t[at] % 3)
    assert 5 in ep.keysteps.column("frame").to_pylist()  # the gripper closes between frames 4 and 5 (PerAct)
    table.write_text("time,joint_a\n1,2\n")
    with pytest.raises(DatasetError, match="robot.csv: no t_us column"):
        import_recordings([raw], tmp_path / "x", ImportConfig(proprio=table, raw=RawOptions(video=(video,))), progress=False)


def test_export_reimports_with_its_labels(tmp_path):
    root = synthetic_dataset(tmp_path / "syn", num_episodes=1)
    src = Dataset(root).episode(0)
    export_episode(root, 0, tmp_path / "e.mcap", progress=False)
    import_recordings([tmp_path / "e.mcap"], tmp_path / "back", progress=False)
    got = Dataset(tmp_path / "back").episode(0)
    assert (got.info["task"], got.info["instruction"], got.info["ev"]) == (src.info["task"], src.info["instruction"],
                                                                           src.info["ev"])
    assert got.keysteps.column("frame").to_pylist() == src.keysteps.column("frame").to_pylist()
    assert got.num_keysteps == src.num_keysteps > 3
    import_recordings([tmp_path / "e.mcap"], tmp_path / "flags", ImportConfig(task="bell", ev=-4.0), progress=False)
    again = Dataset(tmp_path / "flags").episode(0)
    assert (again.info["task"], again.info["ev"]) == ("bell", -4.0)


@pytest.mark.parametrize("name, content, says", [
    ("a.mp4", b"\x00\x00\x00\x18ftypmp42", "a video file, which this import does not read"),
    ("a.aedat", b"#!AER-DAT3.1\r\n", "an AEDAT 3.1 file (cAER)"),
    ("a.h5", b"\x89HDF\r\n\x1a\n", "an HDF5 file"),
    ("a.dat", b"% Data file containing CD events.\n% Version 2\n", "a Prophesee DAT file"),
    ("a.raw", b"% format EVT21;height=720;width=1280\n% end\n", "a Prophesee RAW file in encoding 'EVT21'"),
    ("a.bag", b"#ROSBAG V1.2\n", "a ROS bag of format 1.2 or older"),
    ("a.db3", b"SQLite format 3\x00", "a rosbag2 sqlite3 file without the metadata.yaml of its folder"),
])
def test_refused_formats_say_what_they_are(tmp_path, name, content, says):
    path = tmp_path / name
    path.write_bytes(content + bytes(64))
    res = CliRunner().invoke(app, ["import", str(path), "--out", str(tmp_path / "ds")])
    assert res.exit_code == 1
    line = res.output.strip().splitlines()[-1]
    assert line.startswith(f"error: {path}: ") and says in line and "supported: " in line and "EVT 3.0, EVT 2.0" in line


def test_unsupported_encoding_lists_the_supported_ones():
    decoder = EventTopicDecoder(EVENT_PACKET)
    from mcap_ros2._dynamic import serialize_dynamic
    from echo_data.io import msgdefs

    msg = serialize_dynamic(EVENT_PACKET, msgdefs.definition(EVENT_PACKET))[EVENT_PACKET](
        {"header": {"stamp": {"sec": 1, "nanosec": 0}, "frame_id": ""}, "height": 4, "width": 4, "seq": 0,
         "time_base": 0, "encoding": "trigger", "is_bigendian": False, "events": b"\x00" * 8})
    with pytest.raises(ValueError, match="encoding 'trigger' is not supported \\(supported: evt3, mono, libcaer, "
                                         "libcaer_cmp\\)"):
        decoder.add(msg, 0)


def test_cli_import_and_its_alias(tmp_path):
    raw, video, _ = write_dvsync(tmp_path)
    runner = CliRunner()
    res = runner.invoke(app, ["import", str(raw), "--out", str(tmp_path / "a"), "--frame-rate", "50"])
    assert res.exit_code == 0, res.output
    assert "imported 1 episode, 21 frames, 0.01 M events, 0 triggers" in res.output
    res = runner.invoke(app, ["import-mcap", str(raw), "--out", str(tmp_path / "b"), "--video", str(video)])
    assert res.exit_code == 0 and "10 frames" in res.output
    res = runner.invoke(app, ["import", str(raw), "--out", str(tmp_path / "c")])
    assert res.exit_code == 1 and "--frame-rate HZ" in res.output.strip().splitlines()[-1]
    res = runner.invoke(app, ["import", str(raw), "--out", str(tmp_path / "d"), "--stamp-anchor", "middle"])
    assert res.exit_code == 2 and res.output.strip() == "error: --stamp-anchor: 'middle'; give first or last"
    res = runner.invoke(app, ["import", str(raw), "--out", str(tmp_path / "d"), "--sensor-size", "64by48"])
    assert res.exit_code == 2 and "--sensor-size" in res.output
    other = tmp_path / "other"
    other.mkdir()
    raw2, video2, ev2 = write_dvsync(other, aps_start=SENSOR0_US + 42_000)  # two recordings, each with its video
    res = runner.invoke(app, ["import", str(raw), str(raw2), "--out", str(tmp_path / "e"), "--video", str(video),
                              "--video", str(video2)])
    assert res.exit_code == 0 and "imported 2 episodes, 20 frames" in res.output
    first = SENSOR0_US + 42_000  # the second video's first frame
    keep = (ev2.t >= first) & (ev2.t < first + 400_000)
    assert_same_events(Dataset(tmp_path / "e").episode(1).all_events(),
                       EventArrays(ev2.t[keep] - first, ev2.x[keep], ev2.y[keep], ev2.p[keep]))
    res = runner.invoke(app, ["import", str(raw), str(raw2), "--out", str(tmp_path / "f"), "--video", str(video)])
    assert res.exit_code == 1 and "1 --video file(s) for 2 .raw recording(s)" in res.output

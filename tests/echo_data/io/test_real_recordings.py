"""Real recordings no one here wrote (tests/fixtures/recordings/README.md), imported and compared event by event with
decoders independent of ours: event_camera_codecs for the ROS encodings, evlib (and event_camera_codecs / faery)
for .raw files, dv-processing for AEDAT 4.0. expected.json holds their counts and a sha256 of every event."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from echo_data.io.importer import ImportConfig, import_recordings
from echo_data.store import Dataset, DatasetError
from echo_data.store.validate import validate_dataset

FIXTURES = Path(__file__).resolve().parents[2] / "fixtures" / "recordings"
EXPECTED = json.loads((FIXTURES / "expected.json").read_text())


def event_summary(ev) -> dict:
    """What expected.json holds per recording: count, ON count, span and a sha256 of (t - t0, x, y, on)."""
    h = hashlib.sha256()
    for values, dtype in ((ev.t - ev.t[0], "<i8"), (ev.x, "<u2"), (ev.y, "<u2"), (ev.p > 0, "u1")):
        h.update(np.ascontiguousarray(values, dtype).tobytes())
    return {"events": len(ev), "on": int(np.count_nonzero(ev.p > 0)), "duration_us": int(ev.t[-1] - ev.t[0]),
            "sha256": h.hexdigest()}


def imported(tmp_path, name: str, rate: float | None = 1000.0, **kwargs):
    out = tmp_path / name.replace(".", "_")
    result = import_recordings([FIXTURES / name], out, ImportConfig(frame_rate=rate, **kwargs), progress=False)
    report = json.loads((out / "imports" / "input-0000.json").read_text())
    return Dataset(out), result, report


@pytest.mark.parametrize("name, kind, encoding", [
    ("evt3_trigger", "rosbag2", "evt3"),  # rosbag2 sqlite3, read by rosbags
    ("mono_cd", "rosbag2", "mono"),  # event_array_msgs/msg/EventArray: EventPacket's former name
    ("libcaer_first20", "rosbag2", "libcaer"),
    ("events_ros1_first60.bag", "ros1", "evt3"),  # ROS 1 bag, read by rosbags
    ("libcaer_cmp_first12.mcap", "mcap", "libcaer_cmp"),  # ros2idl schemas, which rosbags cannot parse
    ("evt3_gen41_cut.raw", "raw", "raw evt3.0"),
    ("evt2_gen3_cut.raw", "raw", "raw evt2.0"),
    ("davis_dv_processing.aedat4", "aedat4", "aedat4"),
    ("dvxplorer_cut.aedat4", "aedat4", "aedat4"),
])
def test_real_recording_imports_event_by_event(tmp_path, name, kind, encoding):
    rate = {"mono_cd": 100_000.0, "davis_dv_processing.aedat4": None}.get(name, 1000.0)  # mono_cd spans 99 us
    ds, result, report = imported(tmp_path, name, rate)
    want = EXPECTED[name]
    assert report["kind"] == kind and report["events"]["encoding"] == encoding
    got = event_summary(ds.episode(0).all_events())
    assert got == {k: want[k] for k in ("events", "on", "duration_us", "sha256")}, want["truth"]
    assert report["events"]["decoded"] == want["events"] and report["events"]["off_sensor"] == 0
    if "triggers" in want and isinstance(want["triggers"], dict):
        tr = ds.episode(0).triggers()
        assert len(tr) == want["triggers"]["count"] == report["triggers"]["kept"] == result.triggers
        assert int(np.count_nonzero(tr.polarity > 0)) == want["triggers"]["rising"]
        assert sorted(set(tr.channel.tolist())) == want["triggers"]["channels"]
    assert validate_dataset(ds.root) == []


def test_upstream_checksums_of_the_evt3_trigger_bag(tmp_path):
    """event_camera_codecs' own test of this bag (decoder_test.cpp, evt3_decode): sums of x, y, polarity and of the
    two trigger times."""
    ds, _, report = imported(tmp_path, "evt3_trigger")
    ev = ds.episode(0).all_events()
    assert (int(ev.x.astype(np.int64).sum()), int(ev.y.astype(np.int64).sum()), int((ev.p > 0).sum())) == \
        (42078718, 31656267, 41439)
    tr = ds.episode(0).triggers()
    sensor_us = tr.t + report["episodes"][0]["first_frame_host_us"] - report["events"]["sensor_to_host_offset_ns"] // 1000
    assert int(sensor_us.sum()) * 1000 == 29096982000 and int((tr.polarity > 0).sum()) == 1


def test_cut_raw_files_report_the_bytes_lost(tmp_path):
    for name, lost in (("evt3_gen41_cut.raw", 1), ("evt2_gen3_cut.raw", 2)):
        ds, result, report = imported(tmp_path, name)
        assert report["read"][0]["bytes_lost"] == lost and not report["read"][0]["complete"]
        assert any(f"{name} ends early (recorder killed?) inside a word: its last {lost} byte(s)" in w
                   for w in result.warnings)
        assert ds.event_size == ((720, 1280) if "gen41" in name else (480, 640))  # from the camera plugin


def test_event_only_dataset_has_a_frame_clock(tmp_path):
    ds, _, report = imported(tmp_path, "libcaer_first20", rate=50.0)
    ep = ds.episode(0)
    assert ds.meta["frame_clock"] == {"source": "rate", "rate_hz": 50.0} and ds.meta["rgb_size"] == [0, 0]
    assert not ds.has_rgb and ep.rgb().shape == (ep.num_frames, 0, 0, 3)
    np.testing.assert_array_equal(ep.t_us, np.round(np.arange(ep.num_frames) * 20_000).astype(np.int64))
    ev = ep.all_events()
    assert ev.t[0] == 0 and ep.num_frames == ev.t[-1] // 20_000 + 1
    offsets = ep.frame_event_offsets
    np.testing.assert_array_equal(offsets[:-1], np.searchsorted(ev.t, ep.t_us))
    assert not (ds.root / "shards" / "shard-00000" / "arrays.zarr" / "rgb").exists()
    from echo_data.pipeline.voxelize_stage import voxelize_dataset

    voxelize_dataset(ds.root, progress=False)
    vox = Dataset(ds.root).episode(0).voxels()
    assert vox.shape == (ep.num_keysteps, 6, *ds.event_size) and np.abs(vox).sum() > 0
    assert validate_dataset(ds.root) == []
    from echo_data.viz import contact_sheet

    sheet = contact_sheet(Dataset(ds.root).episode(0), scale=1)  # a gray panel where the RGB frame would be
    assert sheet.shape[0] > ep.num_keysteps * ds.event_size[0] and (sheet[..., 0].astype(int) - sheet[..., 2] > 60).any()
    from echo_data.pipeline.teacher_stage import cache_teacher

    with pytest.raises(DatasetError, match="no RGB frames"):
        cache_teacher(ds.root, None, progress=False)


def test_aedat4_frames_imu_and_triggers(tmp_path):
    """The dv-processing file: 8 gray frames at 25 Hz, 32 IMU samples, 8 triggers alternating rising and falling."""
    ds, _, report = imported(tmp_path, "davis_dv_processing.aedat4", rate=None)
    want = EXPECTED["davis_dv_processing.aedat4"]
    ep = ds.episode(0)
    t0 = want["frames"][0][0]
    np.testing.assert_array_equal(ep.t_us, [t - t0 for t, _ in want["frames"]])
    assert [int(ep.frame(f).astype(np.int64).sum()) for f in range(ep.num_frames)] == [3 * s for _, s in want["frames"]]
    imu = ep.imu()
    assert len(imu) == want["imu"]["count"] == report["imu_samples"]
    assert imu.t[0] == want["imu"]["first"][0] - t0
    np.testing.assert_allclose(imu.accel[0, 0], want["imu"]["first"][1] * 9.80665, rtol=1e-6)
    np.testing.assert_allclose(imu.gyro[0, 0], np.deg2rad(want["imu"]["first"][2]), rtol=1e-6)
    tr = ep.triggers()
    assert tr.t.tolist() == [t - t0 for t, _ in want["triggers"]]
    assert tr.polarity.tolist() == [1 if kind == 1 else -1 for _, kind in want["triggers"]]  # 1 rising, 2 falling


def test_cut_aedat4_imports_its_readable_packets(tmp_path):
    _, result, report = imported(tmp_path, "dvxplorer_cut.aedat4")
    assert not report["read"][0]["complete"]
    assert any("dvxplorer_cut.aedat4 ends early (recorder killed?) in an AEDAT4 packet" in w for w in result.warnings)

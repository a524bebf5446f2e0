"""`view --out FILE.rrd`: the recording read back with rerun's own reader holds every frame, event and joint."""
import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from echo_data.export.rerun_recording import EVENT_SLICE_US, write_recording
from echo_data.export.steps import EpisodeSteps
from echo_data.store import Dataset
from echo_data.store.synthetic import synthetic_dataset


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    root = synthetic_dataset(tmp_path_factory.mktemp("rrd") / "ds", num_episodes=1, num_frames=10, height=32, width=32,
                             num_keysteps=3)
    ep = Dataset(root).episode(0)
    out = root.parent / "ep.rrd"
    counts = write_recording(ep, out)
    columns: dict[tuple[str, str], list] = {}
    for chunk in RrdReader(out).stream():
        batch = chunk.to_record_batch()
        for name, column in zip(batch.schema.names, batch.columns):
            if pa.types.is_temporal(column.type):  # timelines as integer nanoseconds
                column = column.cast(pa.int64())
            columns.setdefault((chunk.entity_path, name), []).extend(column.to_pylist())
    return ep, counts, columns


def test_frames_and_joints(recording):
    ep, counts, columns = recording
    steps = EpisodeSteps.of(ep)
    assert counts["frames"] == ep.num_frames == len(columns[("/wrist/rgb", "Image:buffer")])
    assert columns[("/wrist/rgb", "frame")] == list(range(ep.num_frames))
    assert [t // 1000 for t in columns[("/wrist/rgb", "time")]] == steps.t_us.tolist()  # ns on the timeline
    first = np.asarray(columns[("/wrist/rgb", "Image:buffer")][0][0], np.uint8)
    np.testing.assert_array_equal(first, ep.frame(0).reshape(-1))
    for j in range(steps.joints.shape[1]):
        got = np.asarray(columns[(f"/joints/joint_{j + 1}", "Scalars:scalars")], np.float64).reshape(-1)
        np.testing.assert_allclose(got, steps.joints[:, j], rtol=1e-6)


def test_events_in_one_ms_slices(recording):
    ep, counts, columns = recording
    events = ep.all_events()
    positions = columns[("/wrist/events", "Points2D:positions")]
    assert sum(len(p) for p in positions) == len(events) == counts["events"]
    assert len(positions) == counts["event_slices"] == len(np.unique(events.t // EVENT_SLICE_US))
    flat = np.asarray([xy for row in positions for xy in row], np.float32)
    np.testing.assert_array_equal(flat[:, 0], events.x + 0.5)
    np.testing.assert_array_equal(flat[:, 1], events.y + 0.5)


def test_keysteps_trajectory_and_pose(recording):
    ep, counts, columns = recording
    logs = columns[("/keysteps", "TextLog:text")]
    assert len(logs) == ep.num_keysteps == counts["keysteps"] and logs[1][0].startswith("keystep 1: frame")
    strip = columns[("/world/eef_trajectory", "LineStrips3D:strips")][0][0]
    np.testing.assert_allclose(np.asarray(strip), EpisodeSteps.of(ep).eef_pos, rtol=1e-6)
    assert len(columns[("/world/eef", "Transform3D:translation")]) == ep.num_frames

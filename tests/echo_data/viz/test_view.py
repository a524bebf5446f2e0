"""`echo-data view`: contact sheets and H.264 videos keep the event sensor's shape; output errors are one line."""
import av
import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from cli.data import app
from echo_data.store import Dataset
from echo_data.viz import contact_sheet, decision_sheet, episode_video
from echo_data.viz.colours import event_frame
from echo_data.viz.h264 import even
from echo_data.viz.panels import STRIP_HEIGHT, STRIP_RGB, to_height
from tests.echo_data.viz.datasets import EVENT_SIZE, RGB_SIZE, wide_sensor_dataset

SCALE = 2


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    return Dataset(wide_sensor_dataset(tmp_path_factory.mktemp("view") / "ds")).episode(0)


def run(*args):
    """Exit code and the lines printed: stdout when it succeeds, stderr (the error line) when it fails."""
    result = CliRunner().invoke(app, ["view", *map(str, args)])
    return result.exit_code, (result.stdout if result.exit_code == 0 else result.stderr).strip().splitlines()


def test_contact_sheet_keeps_the_event_sensor_aspect_ratio(episode):
    sheet = contact_sheet(episode, scale=SCALE)
    height = RGB_SIZE[0] * SCALE
    event_width = round(EVENT_SIZE[1] * height / EVENT_SIZE[0])  # 32x24 events shown 4:3, not squashed to 32x32
    assert sheet.shape == (STRIP_HEIGHT + episode.num_keysteps * (height + STRIP_HEIGHT), RGB_SIZE[1] * SCALE + event_width, 3)
    ks = episode.keysteps.to_pylist()[1]
    panel = sheet[STRIP_HEIGHT + height + STRIP_HEIGHT:][:height, RGB_SIZE[1] * SCALE:]
    expected = to_height(event_frame(episode.events(ks["segment_t0_us"], ks["segment_t1_us"]), *EVENT_SIZE), height)
    np.testing.assert_array_equal(panel, expected)


def test_decision_sheet_draws_frames_beside_their_window_events(episode):
    """The closed-loop evaluation's sheet: a title strip, the legend, then per decision its frame and its window's
    events, drawn like the contact sheet's rows."""
    t = episode.t_us
    decisions = [(episode.frame(f), episode.events(int(t[f - 1]), int(t[f])), f"decision {i}, frame {f}")
                 for i, f in enumerate((1, 5))]
    sheet = decision_sheet(decisions, "full | umbrella EV -4 | seed 1 | success", EVENT_SIZE, scale=SCALE)
    height = RGB_SIZE[0] * SCALE
    event_width = round(EVENT_SIZE[1] * height / EVENT_SIZE[0])
    assert sheet.shape == (2 * STRIP_HEIGHT + 2 * (height + STRIP_HEIGHT), RGB_SIZE[1] * SCALE + event_width, 3)
    top = 2 * STRIP_HEIGHT + height + STRIP_HEIGHT  # the second decision's row
    np.testing.assert_array_equal(sheet[top:top + height, :RGB_SIZE[1] * SCALE], to_height(episode.frame(5), height))
    expected = to_height(event_frame(decisions[1][1], *EVENT_SIZE), height)
    np.testing.assert_array_equal(sheet[top:top + height, RGB_SIZE[1] * SCALE:], expected)
    title = sheet[:STRIP_HEIGHT]
    assert (title.min(axis=2) > 150).any() and (title == STRIP_RGB).all(axis=2).mean() > 0.5  # light text, dark strip


def test_video_is_h264_at_the_frame_rate_with_every_frame(episode, tmp_path):
    out = tmp_path / "ep.mp4"
    assert episode_video(episode, out, scale=SCALE, progress=False) == episode.num_frames
    with av.open(str(out)) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264" and stream.average_rate == 20
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(stream)]
    height = RGB_SIZE[0] * SCALE
    assert len(frames) == episode.num_frames
    width = RGB_SIZE[1] * SCALE + round(EVENT_SIZE[1] * height / EVENT_SIZE[0])  # 149, padded to 150 for 4:2:0
    assert frames[0].shape == (STRIP_HEIGHT + height + STRIP_HEIGHT, even(width), 3)
    f = 5  # the RGB panel of frame 5 is frame 5 (within the codec's error), its event panel the events before it
    rgb = frames[f][STRIP_HEIGHT:STRIP_HEIGHT + height, :RGB_SIZE[1] * SCALE].astype(int)
    want = to_height(episode.frame(f), height).astype(int)
    assert np.abs(rgb - want).mean() < 4
    ev = frames[f][STRIP_HEIGHT:STRIP_HEIGHT + height, RGB_SIZE[1] * SCALE:width].astype(int)
    want_ev = to_height(event_frame(episode.frame_events(f - 1, f), *EVENT_SIZE), height).astype(int)
    assert np.abs(ev - want_ev).mean() < 8
    strip = frames[f][STRIP_HEIGHT + height:, :RGB_SIZE[1] * SCALE]
    assert (strip > 200).any() and np.median(strip) < 60  # a caption: light text on the dark strip


def test_view_cli_writes_each_output_and_one_line_errors(episode, tmp_path):
    root = episode.dataset.root
    for name in ("s.png", "v.mp4"):
        code, lines = run(root, "--out", tmp_path / name)
        assert code == 0 and lines[-1].startswith(f"wrote {tmp_path / name}"), lines
    assert cv2.imread(str(tmp_path / "s.png")).shape[0] == STRIP_HEIGHT + 3 * (RGB_SIZE[0] * SCALE + STRIP_HEIGHT)
    code, lines = run(root, "--out", tmp_path / "missing" / "ep.mp4")
    assert code == 1 and lines == [f"error: {tmp_path / 'missing'}: no such folder (create it first (mkdir -p {tmp_path / 'missing'}))"]
    assert not (tmp_path / "missing").exists()
    code, lines = run(root, "--out", tmp_path / "ep.gif")
    assert code == 1 and lines == [f"error: {tmp_path / 'ep.gif'}: unknown output type (give a file name ending in .png, .mp4 or .rrd)"]
    (tmp_path / "d.png").mkdir()
    code, lines = run(root, "--out", tmp_path / "d.png")
    assert code == 1 and len(lines) == 1 and "is a folder" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.png", "s.png", "v.mp4"]  # no temporary files left

"""`echo-data view --out FILE.mp4`: an episode as H.264 video, each RGB frame beside the events that led to it."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from echo_data.outputs import check_output_path
from echo_data.store.episode import EventArrays
from echo_data.viz.h264 import H264Config, H264Writer, even, pad_to
from echo_data.viz.panels import captioned, frame_height, frame_image, legend_strip, row, to_height
from echo_data.viz.sheet import event_panel

VIDEO_LEGEND_NOTE = ["events since the previous frame, shade: ON-OFF per pixel", "events since the previous frame",
                     "since the last frame"]


def frame_rate(t_us: np.ndarray) -> float:
    """Frames per second of a frame clock (F,) int64 us: one over its median interval (20 for the simulator)."""
    if len(t_us) < 2:
        return 20.0
    return 1e6 / float(np.median(np.diff(np.asarray(t_us, np.int64))))


def frame_label(f: int, num_frames: int, t_us: int, keystep: int | None) -> list[str]:
    """Captions of frame f, longest first: 'frame 12/135  0.600 s  keystep 3' (the keystep only on keystep
    frames), then 'f12 0.600 s k3' for narrow panels."""
    long = f"frame {f}/{num_frames - 1}  {t_us / 1e6:.3f} s" + (f"  keystep {keystep}" if keystep is not None else "")
    return [long, f"f{f} {t_us / 1e6:.3f} s" + (f" k{keystep}" if keystep is not None else "")]


def video_frame(ep, f: int, scale: int, keysteps: dict[int, int]) -> np.ndarray:
    """(legend + H * scale + caption, width, 3) uint8: frame f of the episode video (odd sizes not yet padded)."""
    height = frame_height(ep) * scale
    events = ep.frame_events(f - 1, f) if f else EventArrays.empty()
    panels = row([captioned(to_height(frame_image(ep, f), height), frame_label(f, ep.num_frames, int(ep.t_us[f]), keysteps.get(f))),
                  event_panel(events, ep.dataset.event_size, height)])
    return np.concatenate([legend_strip(panels.shape[1], VIDEO_LEGEND_NOTE), panels], axis=0)


def episode_video(ep, out: Path, scale: int = 2, config: H264Config = H264Config(), progress: bool = True) -> int:
    """Write the episode as an H.264 mp4 at its own frame rate; returns the number of frames written."""
    out = check_output_path(out, (".mp4",))
    keysteps = {int(k["frame"]): int(k["keystep"]) for k in ep.keysteps.to_pylist()}
    first = video_frame(ep, 0, scale, keysteps)
    height, width = even(first.shape[0]), even(first.shape[1])
    with H264Writer(out, frame_rate(ep.t_us), width, height, config) as writer:
        writer.write(pad_to(first, height, width))
        for f in tqdm(range(1, ep.num_frames), desc="view", unit="frame", disable=not progress):
            writer.write(pad_to(video_frame(ep, f, scale, keysteps), height, width))
    return writer.frames

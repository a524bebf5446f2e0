"""Frames of a video file paired with an event recording (`--video`): decoded by OpenCV's FFmpeg, each with its
presentation time from the container, and placed on the events' clock by the recording's header or by a file of
frame times (`--video-times`)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from echo_data.store.errors import DatasetError


def read_video(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(pts (F,) int64 us from the container's start, rgb (F, H, W, 3) uint8) of every frame."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "no such video file", "give the .mp4 the camera wrote beside the recording")
    capture = cv2.VideoCapture(str(path))
    pts, frames = [], []
    try:
        while True:
            ok, bgr = capture.read()
            if not ok:
                break
            pts.append(int(round(capture.get(cv2.CAP_PROP_POS_MSEC) * 1000)))
            frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    finally:
        capture.release()
    if not frames:
        raise DatasetError(path, "no frame could be decoded", "check that it is a video file (mp4, avi, mkv)")
    return np.asarray(pts, np.int64), np.stack(frames)


def read_frame_times(path: Path, count: int) -> np.ndarray:
    """(count,) int64 us on the events' clock from a text file: one integer per line, or a CSV whose header names a
    t_us column. Raises DatasetError when the count differs from the video's frames."""
    path = Path(path)
    try:
        lines = [ln.strip() for ln in path.read_text().splitlines() if ln.strip()]
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(path, f"cannot read frame times ({exc})", "give a text file of integer us, one a line")
    if lines and not lines[0].lstrip("-").isdigit():
        names = [n.strip() for n in lines[0].split(",")]
        if "t_us" not in names:
            raise DatasetError(path, f"no t_us column (columns: {', '.join(names)})", "name the frame time column t_us")
        column = names.index("t_us")
        lines = [ln.split(",")[column].strip() for ln in lines[1:]]
    try:
        times = np.array([int(v) for v in lines], np.int64)
    except ValueError as exc:
        raise DatasetError(path, f"frame times must be integers in us ({exc})", "one integer per line")
    if len(times) != count:
        raise DatasetError(path, f"{len(times)} frame times for a video of {count} frames",
                           "give one time per decoded frame")
    return times

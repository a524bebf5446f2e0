"""H.264 mp4 files (libx264 through PyAV's bundled FFmpeg): what browsers, the Hugging Face viewer and LeRobot play.

Frames go in as (H, W, 3) uint8 RGB at a constant rate: frame i is presented at i / fps. The file is written to a
temporary name beside the target and renamed when closed, so a killed run never leaves a half video.
"""
from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from echo_data.outputs import output_temp
from echo_data.store.errors import DatasetError

CODEC = "libx264"
PIXEL_FORMAT = "yuv420p"  # the 4:2:0 format every H.264 player decodes; needs even width and height


@dataclass(frozen=True)
class H264Config:
    """crf: x264's constant quality (0 lossless, 23 its default; lower is better and bigger). gop: frames between
    key frames (LeRobot encodes with 2 so a training sampler decodes at most one extra frame per random access).
    No B-frames, so decoding order is presentation order and frame i is packet i."""

    crf: int = 18
    gop: int = 2
    preset: str = "medium"


class H264Writer:
    """Write an mp4 frame by frame: `with H264Writer(path, fps, width, height) as w: w.write(rgb)`."""

    def __init__(self, path: Path, fps: float, width: int, height: int, config: H264Config = H264Config()):
        if width % 2 or height % 2:
            raise DatasetError(path, f"{width}x{height} frames cannot be H.264 4:2:0 video",
                               "frames need an even width and height")
        self.path = Path(path)
        self.width, self.height = width, height
        self.frames = 0
        self._tmp = output_temp(self.path)
        self._container = av.open(str(self._tmp), mode="w", format="mp4")
        rate = Fraction(fps).limit_denominator(1001)
        self._stream = self._container.add_stream(CODEC, rate=rate, options={
            "crf": str(config.crf), "g": str(config.gop), "bf": "0", "preset": config.preset})
        self._stream.width, self._stream.height, self._stream.pix_fmt = width, height, PIXEL_FORMAT
        self._stream.codec_context.time_base = 1 / rate

    def write(self, rgb: np.ndarray) -> None:
        """Append one (height, width, 3) uint8 RGB frame."""
        if rgb.shape != (self.height, self.width, 3):
            raise ValueError(f"frame of shape {rgb.shape}, the video is ({self.height}, {self.width}, 3)")
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb, np.uint8), format="rgb24")
        frame.pts = self.frames
        self._container.mux(self._stream.encode(frame))
        self.frames += 1

    def close(self) -> Path:
        """Flush the encoder, finish the file and rename it into place."""
        try:
            self._container.mux(self._stream.encode(None))
            self._container.close()
            self._tmp.replace(self.path)
        finally:
            self._tmp.unlink(missing_ok=True)
        return self.path

    def abort(self) -> None:
        """Drop the unfinished file."""
        try:
            self._container.close()
        finally:
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> "H264Writer":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def even(n: int) -> int:
    """n rounded up to an even number (H.264 4:2:0 needs even frame sizes)."""
    return n + (n % 2)


def pad_to(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """The image padded with black on the bottom and right to (height, width, 3)."""
    h, w = image.shape[:2]
    if (h, w) == (height, width):
        return image
    return np.pad(image, ((0, height - h), (0, width - w), (0, 0)))

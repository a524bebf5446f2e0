"""Wrist camera messages to RGB frames: `sensor_msgs/msg/Image` (rgb8, bgr8, mono8) and
`sensor_msgs/msg/CompressedImage` (jpeg, png; any format OpenCV decodes)."""
from __future__ import annotations

import cv2
import numpy as np

from echo_data.io import msgdefs
from echo_data.io.cdr import CdrCursor, CdrError

RAW_ENCODINGS = ("rgb8", "bgr8", "mono8")


def image_stamp_and_rgb(msg_type: str, data: bytes | memoryview, log_time_ns: int) -> tuple[int, np.ndarray]:
    """(stamp ns, (H, W, 3) uint8 RGB, possibly a read-only view of `data`) of one image message; a zero header
    stamp falls back to the log time.

    Raises ValueError (CdrError) for an encoding other than RAW_ENCODINGS or bytes OpenCV cannot decode.
    """
    cur = CdrCursor(data)
    stamp = cur.header_ns() or int(log_time_ns)
    if msg_type == msgdefs.COMPRESSED_IMAGE:
        fmt = cur.string()
        payload = np.frombuffer(cur.raw(cur.u32()), np.uint8)
        bgr = cv2.imdecode(payload, cv2.IMREAD_COLOR) if len(payload) else None
        if bgr is None:
            raise CdrError(f"CompressedImage (format '{fmt}') could not be decoded")
        return stamp, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    height, width = cur.u32(), cur.u32()
    encoding = cur.string()
    cur.u8()  # is_bigendian: irrelevant for 8-bit encodings
    step = cur.u32()
    data_view = cur.raw(cur.u32())
    channels = {"rgb8": 3, "bgr8": 3, "mono8": 1}.get(encoding.lower())
    if channels is None:
        raise CdrError(f"Image encoding '{encoding}' is not supported (supported: {', '.join(RAW_ENCODINGS)})")
    if step < width * channels or len(data_view) < step * height:
        raise CdrError(f"Image of {width}x{height} {encoding} with step {step} has only {len(data_view)} bytes")
    rows = np.frombuffer(data_view[: step * height], np.uint8).reshape(height, step)
    pixels = rows[:, : width * channels].reshape(height, width, channels)
    if channels == 1:
        return stamp, np.repeat(pixels, 3, axis=2)
    if encoding.lower() == "bgr8":
        return stamp, pixels[..., ::-1]
    return stamp, pixels  # a view of the message bytes, copied when the frames are stacked

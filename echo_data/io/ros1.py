"""The ROS 1 wire format of the event messages, read without a generic deserializer (they come ~1000 times a
second, with thousands of events each): little endian, no alignment, strings and arrays prefixed by a uint32
length, std_msgs/Header = uint32 seq, time stamp (uint32 sec, uint32 nsec), string frame_id. Other ROS 1 messages
are converted to CDR by rosbags (bags.py) and read by the ROS 2 code."""
from __future__ import annotations

import struct

import numpy as np

from echo_data.io.cdr import CdrError

_U32 = struct.Struct("<I")
_HEADER = struct.Struct("<III")  # seq, sec, nsec
_SIZE = struct.Struct("<II")
_PACKET = struct.Struct("<QQI")  # seq, time_base, encoding length
_CD_EVENT = np.dtype([("x", "<u2"), ("y", "<u2"), ("sec", "<u4"), ("nsec", "<u4"), ("polarity", "u1")])


def _header(buf: memoryview) -> tuple[int, int]:
    """(stamp ns, position after the header)."""
    _, sec, nsec = _HEADER.unpack_from(buf, 0)
    (n,) = _U32.unpack_from(buf, 12)
    return sec * 1_000_000_000 + nsec, 16 + n


def read_event_packet(data) -> tuple[int, int, int, int, str, bool, memoryview]:
    """event_camera_msgs/EventPacket (and event_array_msgs/EventArray): what cdr.read_event_packet returns."""
    buf = memoryview(data).cast("B")
    try:
        stamp, pos = _header(buf)
        height, width = _SIZE.unpack_from(buf, pos)
        _, time_base, n = _PACKET.unpack_from(buf, pos + 8)
        pos += 28
        encoding = bytes(buf[pos: pos + n]).decode("ascii", "replace")
        big_endian = buf[pos + n] != 0
        (size,) = _U32.unpack_from(buf, pos + n + 1)
        pos += n + 5
    except (struct.error, IndexError):
        raise CdrError(f"ROS 1 EventPacket of {len(buf)} bytes is cut short") from None
    if pos + size > len(buf):
        raise CdrError(f"ROS 1 EventPacket says {size} event bytes, has {len(buf) - pos}")
    return stamp, height, width, time_base, encoding, big_endian, buf[pos: pos + size]


def read_event_array(data) -> tuple[int, int, int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """dvs_msgs/EventArray or prophesee_event_msgs/EventArray: (stamp ns, height, width, (t ns int64, x uint16,
    y uint16, p int8 +-1)); each event is x, y (uint16), ts (uint32 sec, nsec), polarity (uint8): 13 bytes."""
    buf = memoryview(data).cast("B")
    try:
        stamp, pos = _header(buf)
        height, width = _SIZE.unpack_from(buf, pos)
        (n,) = _U32.unpack_from(buf, pos + 8)
    except struct.error:
        raise CdrError(f"ROS 1 EventArray of {len(buf)} bytes is cut short") from None
    pos += 12
    if pos + 13 * n > len(buf):
        raise CdrError(f"ROS 1 EventArray of {n} events needs {pos + 13 * n} bytes, message has {len(buf)}")
    ev = np.frombuffer(buf, _CD_EVENT, n, pos)
    t = ev["sec"].astype(np.int64) * 1_000_000_000 + ev["nsec"]
    p = np.where(ev["polarity"] != 0, 1, -1).astype(np.int8)
    return stamp, height, width, (t, ev["x"].astype(np.uint16), ev["y"].astype(np.uint16), p)

"""Just enough of CDR (the ROS 2 wire format) to read event messages without building a Python object per event.

A CDR message starts with a 4-byte encapsulation header (byte 1 bit 0: little-endian); every primitive is aligned
to its own size, counted from the end of that header. The message types read here are fixed by ROS 2, so a cursor
that reads their fields in order replaces a generic decoder (mcap_ros2 builds one Python object per event).
"""
from __future__ import annotations

import struct

import numpy as np


class CdrError(ValueError):
    """A message shorter than its fields say, or with an unknown encapsulation."""


class CdrCursor:
    """Reads fields in order from one CDR-encoded message (bytes or memoryview, not copied)."""

    def __init__(self, data: bytes | memoryview):
        self.data = memoryview(data).cast("B")
        if len(self.data) < 4 or self.data[0] != 0 or self.data[1] > 3:
            raise CdrError("not a CDR message (bad encapsulation header)")
        self.little = bool(self.data[1] & 1)
        self.endian = "<" if self.little else ">"
        self.pos = 4

    def align(self, size: int) -> None:
        self.pos += (-(self.pos - 4)) % size

    def _take(self, fmt: str, size: int):
        self.align(size)
        if self.pos + size > len(self.data):
            raise CdrError(f"message ends at byte {len(self.data)}, field needs {self.pos + size}")
        value = struct.unpack_from(self.endian + fmt, self.data, self.pos)[0]
        self.pos += size
        return value

    def u8(self) -> int:
        return self._take("B", 1)

    def u32(self) -> int:
        return self._take("I", 4)

    def i32(self) -> int:
        return self._take("i", 4)

    def f64(self) -> float:
        return self._take("d", 8)

    def f64_array(self) -> np.ndarray:
        """float64[] as a (n,) float64 array (a copy)."""
        n = self.u32()
        if n == 0:
            return np.zeros(0, np.float64)
        self.align(8)
        return np.frombuffer(self.raw(8 * n), self.endian + "f8").astype(np.float64)

    def string_array(self) -> list[str]:
        return [self.string() for _ in range(self.u32())]

    def string(self) -> str:
        n = self.u32()
        raw = self.raw(n)
        return bytes(raw[:-1] if n and raw[-1] == 0 else raw).decode("utf-8", "replace")

    def raw(self, n: int) -> memoryview:
        if self.pos + n > len(self.data):
            raise CdrError(f"message ends at byte {len(self.data)}, {n} bytes needed from byte {self.pos}")
        view = self.data[self.pos: self.pos + n]
        self.pos += n
        return view

    def time_ns(self) -> int:
        """builtin_interfaces/Time as integer nanoseconds."""
        sec = self.i32()
        return sec * 1_000_000_000 + self.u32()

    def header_ns(self) -> int:
        """std_msgs/Header: the stamp in ns (frame_id skipped)."""
        stamp = self.time_ns()
        self.string()
        return stamp


_PACKET_HEAD = {e: struct.Struct(e + "4xiII") for e in "<>"}  # (encapsulation), stamp sec, nanosec, frame_id length
_U32_PAIR = {e: struct.Struct(e + "II") for e in "<>"}
_U64_PAIR_U32 = {e: struct.Struct(e + "QQI") for e in "<>"}
_U32 = {e: struct.Struct(e + "I") for e in "<>"}


def _pad(pos: int, size: int) -> int:
    return pos + (-(pos - 4)) % size


def read_event_packet(data: bytes | memoryview) -> tuple[int, int, int, int, str, bool, memoryview]:
    """event_camera_msgs/msg/EventPacket without a cursor (it comes ~1000 times a second): (stamp ns, height,
    width, time_base, encoding, is_bigendian, events payload). Raises CdrError if the message is cut short."""
    buf = memoryview(data).cast("B")
    try:
        if buf[0] != 0 or buf[1] > 3:
            raise CdrError("not a CDR message (bad encapsulation header)")
        e = "<" if buf[1] & 1 else ">"
        sec, nanosec, n = _PACKET_HEAD[e].unpack_from(buf, 0)
        pos = _pad(16 + n, 4)
        height, width = _U32_PAIR[e].unpack_from(buf, pos)
        _, time_base, n = _U64_PAIR_U32[e].unpack_from(buf, _pad(pos + 8, 8))
        pos = _pad(pos + 8, 8) + 20
        encoding = bytes(buf[pos: pos + max(n - 1, 0)]).decode("ascii", "replace")
        big_endian = buf[pos + n] != 0
        pos = _pad(pos + n + 1, 4)
        (n,) = _U32[e].unpack_from(buf, pos)
    except (struct.error, IndexError):
        raise CdrError(f"EventPacket of {len(buf)} bytes is cut short") from None
    if pos + 4 + n > len(buf):
        raise CdrError(f"EventPacket says {n} event bytes, has {len(buf) - pos - 4}")
    return sec * 1_000_000_000 + nanosec, height, width, time_base, encoding, big_endian, buf[pos + 4: pos + 4 + n]


def read_cd_events(cur: CdrCursor) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A sequence of {uint16 x, uint16 y, builtin_interfaces/Time ts, bool polarity} at the cursor.

    Returns (t_ns int64, x uint16, y uint16, p int8 +-1). The elements are read as strided numpy views: with CDR
    alignment the first element takes 14 bytes (x, y, sec, nanosec, polarity, pad) and every later one 16
    (x, y, 2 pad, sec, nanosec, polarity, pad), because the sequence starts 4-aligned.
    """
    n = cur.u32()
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.uint16), np.zeros(0, np.uint16), np.zeros(0, np.int8)
    start = cur.pos
    need = start + 13 + (n - 1) * 16 if n > 1 else start + 13
    if need > len(cur.data):
        raise CdrError(f"event array of {n} events needs {need} bytes, message has {len(cur.data)}")
    e = cur.endian
    buf = cur.data

    def field(dtype: str, first: int, later: int) -> np.ndarray:
        out = np.empty(n, np.dtype(e + dtype))
        out[0] = np.frombuffer(buf, e + dtype, 1, start + first)[0]
        if n > 1:
            out[1:] = np.ndarray((n - 1,), e + dtype, buf, start + 14 + later, (16,))
        return out

    sec = field("i4", 4, 6).astype(np.int64)
    t_ns = sec * 1_000_000_000 + field("u4", 8, 10)
    x = field("u2", 0, 0).astype(np.uint16)
    y = field("u2", 2, 2).astype(np.uint16)
    p = np.where(field("u1", 12, 14) != 0, 1, -1).astype(np.int8)
    cur.pos = need
    return t_ns, x, y, p

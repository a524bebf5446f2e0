"""The headers of many CDR-encoded evt3 EventPackets at once, compiled: a recorder's ~1000 packets a second are read
as offsets into their chunk (mcap_files.MessageRun), without a Python call per message. The layout is the one
cdr.read_event_packet reads field by field."""
from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _u32(buf, pos):
    return np.int64(buf[pos]) | (np.int64(buf[pos + 1]) << 8) | (np.int64(buf[pos + 2]) << 16) | (np.int64(buf[pos + 3]) << 24)


@numba.njit(cache=True, nogil=True)
def _cdr_pad(pos, origin, size):
    return pos + (-(pos - origin)) % size


@numba.njit(cache=True, nogil=True)
def _evt3_packet_heads(buf, starts, ends):
    """Header fields of little-endian evt3 EventPackets at buf[starts[i]:ends[i]] (the layout read_event_packet
    reads): (stamp ns, height, width, payload start, payload end, ok). ok is False for a message that is cut
    short, big-endian, or not evt3: read those one by one."""
    m = starts.shape[0]
    stamp = np.zeros(m, np.int64)
    height = np.zeros(m, np.int64)
    width = np.zeros(m, np.int64)
    first = np.zeros(m, np.int64)
    last = np.zeros(m, np.int64)
    ok = np.zeros(m, np.bool_)
    for i in range(m):
        s, e = starts[i], ends[i]
        if e - s < 16 or buf[s] != 0 or buf[s + 1] != 1:  # CDR_LE encapsulation
            continue
        origin = s + 4
        sec = _u32(buf, s + 4)
        sec -= (sec >> 31) << 32  # int32
        frame_id = _u32(buf, s + 12)
        pos = _cdr_pad(s + 16 + frame_id, origin, 4)
        if pos + 8 > e:
            continue
        h, w = _u32(buf, pos), _u32(buf, pos + 4)
        pos = _cdr_pad(pos + 8, origin, 8) + 16  # seq, time_base (undefined for evt3)
        if pos + 4 > e:
            continue
        n = _u32(buf, pos)
        pos += 4
        if n != 5 or pos + 6 > e or buf[pos] != 101 or buf[pos + 1] != 118 or buf[pos + 2] != 116 or buf[pos + 3] != 51:
            continue  # not "evt3" + NUL
        if buf[pos + 5] != 0:  # is_bigendian
            continue
        pos = _cdr_pad(pos + 6, origin, 4)
        if pos + 4 > e:
            continue
        size = _u32(buf, pos)
        if pos + 4 + size > e:
            continue
        stamp[i] = sec * 1_000_000_000 + _u32(buf, s + 8)
        height[i], width[i] = h, w
        first[i], last[i] = pos + 4, pos + 4 + size
        ok[i] = True
    return stamp, height, width, first, last, ok


def evt3_packet_heads(data: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, ...]:
    """event_camera_msgs/msg/EventPacket headers of many messages at once, for little-endian evt3 packets (the
    recorders' case): (stamp ns, height, width, payload start, payload end, ok), each (M,); data is (B,) uint8 and
    message i is data[starts[i]:ends[i]]. Messages with ok False must be read with read_event_packet."""
    return _evt3_packet_heads(data, np.ascontiguousarray(starts, np.int64), np.ascontiguousarray(ends, np.int64))

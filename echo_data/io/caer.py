"""iniVation event encodings of `event_camera_msgs/msg/EventPacket` as the libcaer_driver writes them, decoded the
way event_camera_codecs does (libcaer_decoder.h, libcaer_cmp_decoder.h). Both put events on the host clock through
the packet's time_base (host time at driver start plus the sensor time's high bits).

  libcaer      8 bytes per event, little endian: uint32 data (polarity bit 1, y bits 2-16, x bits 17-31) and
               int32 timestamp (us, 31 bits); t = time_base (ns) + 1000 timestamp, plus 2^31 us for every step
               back of the timestamp within the packet (a rollover).
  libcaer_cmp  16-bit words, code in the top 4 bits: 0 TIME_HIGH (t bits 12-23), 1 TIME_LOW (t bits 0-11),
               2 ADDR_X (x), 3 ADDR_Y (y, polarity bit 11: one event at the current x), 4 VECT_BASE_Y (base y,
               polarity), 5 VECT_8 (8 bits: events at the current x, base y + bit; base y then advances by 8).
               The time restarts at 0 in every packet; t = time_base // 1000 + (high | low) in us. x, the vector
               base and polarity carry over from one packet to the next.
"""
from __future__ import annotations

import numba
import numpy as np

from echo_data.store.episode import EventArrays

LIBCAER_ROLLOVER_NS = (1 << 31) * 1000

_X, _BASE_Y, _POL = range(3)


def decode_libcaer(payload, time_base_ns: int) -> tuple[EventArrays, int]:
    """One libcaer packet: (events with t in host ns, trailing bytes that make no whole event)."""
    n = len(payload) // 8
    raw = np.frombuffer(payload, np.dtype([("data", "<u4"), ("ts", "<i4")]), n)
    data = raw["data"]
    ts = raw["ts"].astype(np.int64)
    rollovers = np.concatenate([[0], np.cumsum(ts[1:] < ts[:-1])]) if n else np.zeros(0, np.int64)
    t = np.int64(time_base_ns) + ts * 1000 + rollovers * LIBCAER_ROLLOVER_NS
    x = ((data >> 17) & 0x7FFF).astype(np.uint16)
    y = ((data >> 2) & 0x7FFF).astype(np.uint16)
    p = np.where((data >> 1) & 1, 1, -1).astype(np.int8)
    return EventArrays(t, x, y, p), len(payload) - 8 * n


@numba.njit(cache=True, nogil=True)
def _decode_cmp(words, base_us, width, height, state, t, x, y, p):
    """Events of one libcaer_cmp packet into t/x/y/p (room for 8 per word); returns (events, dropped off the
    sensor, unknown words). state: [x, base y, polarity], carried over between packets."""
    ex = state[_X]
    base_y = state[_BASE_Y]
    pol = state[_POL]
    high = 0
    low = 0
    n = 0
    dropped = 0
    unknown = 0
    for i in range(words.shape[0]):
        w = np.int64(words[i])
        code = w >> 12
        if code == 0:
            high = (w & 0xFFF) << 12
        elif code == 1:
            low = w & 0xFFF
        elif code == 2:
            ex = w & 0x7FF
        elif code == 3:
            ey = w & 0x7FF
            if ex < width and ey < height:
                t[n] = base_us + (high | low)
                x[n] = ex
                y[n] = ey
                p[n] = 1 if (w >> 11) & 1 else -1
                n += 1
            else:
                dropped += 1
        elif code == 4:
            base_y = w & 0x7FF
            pol = (w >> 11) & 1
        elif code == 5:
            for b in range(8):
                if (w >> b) & 1:
                    ey = base_y + b
                    if ex < width and ey < height:
                        t[n] = base_us + (high | low)
                        x[n] = ex
                        y[n] = ey
                        p[n] = 1 if pol else -1
                        n += 1
                    else:
                        dropped += 1
            base_y += 8
        else:
            unknown += 1
    state[_X] = ex
    state[_BASE_Y] = base_y
    state[_POL] = pol
    return n, dropped, unknown


class LibcaerCmpDecoder:
    """libcaer_cmp packets one at a time (x, vector base and polarity carry over)."""

    def __init__(self, width: int, height: int):
        self.width = int(width)
        self.height = int(height)
        self._state = np.zeros(3, np.int64)
        self.dropped_off_sensor = 0
        self.unknown_words = 0

    def decode(self, payload, time_base_ns: int) -> EventArrays:
        """Events of one packet, t in host us."""
        words = np.frombuffer(payload, "<u2", len(payload) // 2)
        rows = 8 * len(words)
        t, x, y = np.empty(rows, np.int64), np.empty(rows, np.uint16), np.empty(rows, np.uint16)
        p = np.empty(rows, np.int8)
        n, dropped, unknown = _decode_cmp(words, np.int64(time_base_ns // 1000), self.width, self.height,
                                          self._state, t, x, y, p)
        self.dropped_off_sensor += int(dropped)
        self.unknown_words += int(unknown)
        return EventArrays(t[:n].copy(), x[:n].copy(), y[:n].copy(), p[:n].copy())

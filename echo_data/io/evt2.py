"""Prophesee EVT 2.0: a stream of 32-bit little-endian words, decoded by a compiled state machine.

Word type in the top 4 bits (docs.prophesee.ai, "EVT 2.0 Format"):
  0x0 CD_OFF / 0x1 CD_ON  time bits 0-5 (bits 22-27), x (bits 11-21), y (bits 0-10): one event
  0x8 EVT_TIME_HIGH       time bits 6-33 (bits 0-27)
  0xA EXT_TRIGGER         time bits 0-5 (bits 22-27), channel id (bits 8-12), edge (bit 0: 1 rising)
  0xE OTHERS, 0xF CONTINUED: carry no event and are skipped.
Event time = (time_high << 6) | low in us, 34 bits: a TIME_HIGH far below the previous one (more than
_BACKWARD_STEPS steps of 64 us) starts a new 2^34 us epoch. Words before the first TIME_HIGH carry no valid time
and are counted as untimed. The state carries over from one `decode` call to the next.
"""
from __future__ import annotations

import numba
import numpy as np

from echo_data.io.evt3 import trigger_rows
from echo_data.store.episode import EventArrays, TriggerArrays

CD_OFF, CD_ON, TIME_HIGH, EXT_TRIGGER = 0x0, 0x1, 0x8, 0xA
WRAP_HIGH = 1 << 28  # TIME_HIGH values per epoch
_BACKWARD_STEPS = 1 << 16  # steps back (4.2 s) that are sensor jitter, not a wrap

# decoder state slots
_HIGH, _HAS_HIGH, _SKIPPED, _LATEST, _BACKWARDS, _DROPPED = range(6)


@numba.njit(cache=True, nogil=True)
def _decode(words, width, height, state, t, x, y, p, trig):
    """Decode every word into t/x/y/p (room for one event per word) and trig (3, W) [t, channel, edge]; returns
    (events, triggers). The state (time high with its epoch, validity, counts) is saved for the next call."""
    high = state[_HIGH]
    has_high = state[_HAS_HIGH]
    skipped = state[_SKIPPED]
    latest = state[_LATEST]
    backwards = state[_BACKWARDS]
    dropped = state[_DROPPED]
    n = 0
    m = 0
    for i in range(words.shape[0]):
        w = np.int64(words[i])
        code = w >> 28
        if code == TIME_HIGH:
            th = w & 0xFFFFFFF
            last = high & (WRAP_HIGH - 1)
            if has_high and th < last and last - th > _BACKWARD_STEPS:
                high += WRAP_HIGH
            high = (high - (high & (WRAP_HIGH - 1))) | th
            has_high = 1
        elif code == CD_OFF or code == CD_ON or code == EXT_TRIGGER:
            if not has_high:
                skipped += 1
                continue
            now = (high << 6) | ((w >> 22) & 0x3F)
            if code == EXT_TRIGGER:
                trig[0, m] = now
                trig[1, m] = (w >> 8) & 0x1F
                trig[2, m] = w & 1
                m += 1
                continue
            ex = (w >> 11) & 0x7FF
            ey = w & 0x7FF
            if ex < width and ey < height:
                t[n] = now
                x[n] = ex
                y[n] = ey
                p[n] = 1 if code == CD_ON else -1
                n += 1
                backwards += np.int64(now < latest)
                latest = max(latest, now)
            else:
                dropped += 1
    state[_HIGH] = high
    state[_HAS_HIGH] = has_high
    state[_SKIPPED] = skipped
    state[_LATEST] = latest
    state[_BACKWARDS] = backwards
    state[_DROPPED] = dropped
    return n, m


class Evt2Decoder:
    """Decodes an EVT 2.0 word stream in pieces. width, height: the sensor size; events outside it are dropped and
    counted in `dropped_off_sensor`."""

    def __init__(self, width: int, height: int):
        self.width = int(width)
        self.height = int(height)
        self._state = np.zeros(6, np.int64)
        self._triggers: list[TriggerArrays] = []

    @property
    def skipped_words(self) -> int:
        """Words seen before the stream had a valid time (they cannot be timed)."""
        return int(self._state[_SKIPPED])

    @property
    def dropped_off_sensor(self) -> int:
        return int(self._state[_DROPPED])

    @property
    def events_out_of_order(self) -> int:
        """Events timed before an event decoded earlier: 0 means they come out sorted."""
        return int(self._state[_BACKWARDS])

    def decode(self, words: np.ndarray) -> EventArrays:
        """words: (W,) uint32 (host order). Returns the events (t in sensor us, int64) in stream order."""
        words = np.ascontiguousarray(words, np.uint32)
        out = EventArrays(np.empty(len(words), np.int64), np.empty(len(words), np.uint16),
                          np.empty(len(words), np.uint16), np.empty(len(words), np.int8))
        trig = np.empty((3, len(words)), np.int64)
        n, m = _decode(words, self.width, self.height, self._state, out.t, out.x, out.y, out.p, trig)
        if m:
            self._triggers.append(trigger_rows(trig, m))
        return EventArrays(out.t[:n], out.x[:n], out.y[:n], out.p[:n])

    def triggers(self) -> TriggerArrays:
        """External triggers decoded so far (t in sensor us, channel id, polarity +1 rising / -1 falling)."""
        if not self._triggers:
            return TriggerArrays.empty()
        return TriggerArrays(*(np.concatenate([getattr(tr, k) for tr in self._triggers]) for k in ("t", "channel", "polarity")))

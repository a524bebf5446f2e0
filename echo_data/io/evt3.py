"""Prophesee EVT 3.0: a stream of 16-bit little-endian words, decoded and encoded by compiled state machines.

Word type in the top 4 bits (docs.prophesee.ai, "EVT 3.0 Format"):
  0x0 EVT_ADDR_Y   y (11 bits), system type (bit 11)       0x2 EVT_ADDR_X   x (11 bits), polarity (bit 11): one event
  0x3 VECT_BASE_X  base x (11 bits), polarity (bit 11)     0x4 VECT_12 / 0x5 VECT_8  validity mask of 12 / 8 pixels
  0x6 EVT_TIME_LOW time bits 0-11                          0x8 EVT_TIME_HIGH time bits 12-23
  0xA EXT_TRIGGER         edge (bit 0: 1 rising), channel id (bits 8-11): an external trigger at the current time
  0xE OTHERS, 0x7 / 0xF CONTINUED, 0x9 padding: carry no event and are skipped.
A vector word's events are at base x + bit index with the base's polarity; the base then advances by 12 or 8.
Event time = (time_high << 12) | time_low in us, 24 bits, so it wraps every 2^24 us = 16.777216 s: a TIME_HIGH more
than 10 steps below the previous one starts a new epoch (smaller steps back are sensor jitter), as in
event_camera_codecs. Words before the first TIME_HIGH + TIME_LOW pair carry no valid time and are skipped.

The decoder keeps its state (y, time, base x, polarity, epoch) between calls, so a recording decodes packet batch by
packet batch. The encoder writes what a sensor would: time words when the time changes (a TIME_HIGH at least every
2048 steps of 4.096 ms, so a decoder sees every wrap even across silent gaps), ADDR_Y when y changes, and runs of
3+ events with the same time, row and polarity within 12 pixels (in stream order) as VECT_BASE_X + VECT_12.
"""
from __future__ import annotations

import numba
import numpy as np

from echo_data.store.episode import EventArrays, TriggerArrays

ADDR_Y, ADDR_X, VECT_BASE_X, VECT_12, VECT_8, TIME_LOW, TIME_HIGH, EXT_TRIGGER = 0x0, 0x2, 0x3, 0x4, 0x5, 0x6, 0x8, 0xA
WRAP_US = 1 << 24
MAX_COORD = 2047  # 11-bit addresses
_BACKWARD_JITTER = 10  # TIME_HIGH steps back that are not a wrap (event_camera_codecs' MIN_DISTANCE)
_HIGH_STEP = 2048  # longest gap, in TIME_HIGH steps, the encoder leaves between two TIME_HIGH words
ROOM = 13  # rows a word may need: 12 from a VECT_12, plus the spare row an ADDR_X writes

# decoder state slots
_Y, _LOW, _HIGH, _BASE, _POL, _HAS_HIGH, _VALID, _SKIPPED, _LATEST = range(9)


@numba.njit(cache=True, nogil=True)
def _decode(words, i, packet_ends, k, width, height, state, t, x, y, p, n, packet_event_ends, trig, m):
    """Decode `words` from word i (in packet k, an index into packet_ends), writing events into t/x/y/p from row n
    and triggers into trig (3, T) int64 rows [t, channel, edge] from column m, until the words end, fewer than ROOM
    rows are left or trig is full. Returns (next word, its packet, next row, next trigger, off-sensor drops, events
    timed before an event decoded earlier); the decoder state is saved, so a call resumes there.

    packet_ends: (P,) increasing word index where each packet ends; packet_event_ends[k] gets the row at each end.
    An ADDR_X row is written before knowing whether it is on the sensor and `n` advances only if it is, so the
    hottest word takes no data-dependent branch; ADDR_X / ADDR_Y before the first valid time match no code; the
    indices are unsigned (no negative-index wraparound) and the room is checked once per run of words that cannot
    fill it (together 30% less time per word). Order is checked per event, not per time word: a TIME_HIGH pairs the new high bits
    with the old low bits until its TIME_LOW arrives, a time no event carries.
    """
    ey = state[_Y]
    low = state[_LOW]
    high = state[_HIGH]
    base = state[_BASE]
    pol = state[_POL]
    has_high = state[_HAS_HIGH]
    valid = state[_VALID]
    skipped = state[_SKIPPED]
    latest = state[_LATEST]
    now = high | low
    y_inside = np.int64(ey < height)
    x_code = ADDR_X if valid else -1
    y_code = ADDR_Y if valid else -1
    dropped = 0
    backwards = 0
    if t.shape[0] < ROOM or m >= trig.shape[1]:
        return i, k, n, m, dropped, backwards
    last_row = np.uint64(t.shape[0] - ROOM)
    i = np.uint64(i)
    n = np.uint64(n)
    num_words = words.shape[0]
    num_packets = packet_ends.shape[0]
    trig_full = False
    while k <= num_packets and n <= last_row and not trig_full:
        stop = np.uint64(packet_ends[k] if k < num_packets else num_words)
        run_end = min(stop, i + (last_row - n) // np.uint64(ROOM - 1) + np.uint64(1))  # words that fit for sure
        while i < run_end:
            w = np.int64(words[i])
            i += np.uint64(1)
            code = w >> 12
            if code == x_code:
                v = w & 0x7FF
                inside = np.int64(v < width) & y_inside
                t[n] = now
                x[n] = v
                y[n] = ey
                p[n] = ((w >> 10) & 2) - 1
                n += np.uint64(inside)
                dropped += 1 - inside
                backwards += inside & np.int64(now < latest)
                latest = max(latest, now * inside)
            elif code == y_code:
                ey = w & 0x7FF
                y_inside = np.int64(ey < height)
            elif code == TIME_LOW:
                low = w & 0xFFF
                now = high | low
                valid = has_high
                x_code = ADDR_X if valid else -1
                y_code = ADDR_Y if valid else -1
            elif code == TIME_HIGH:
                th = w & 0xFFF
                last = (high >> 12) & 0xFFF
                if th < last and last - th > _BACKWARD_JITTER:
                    high += WRAP_US
                high = (high & ~np.int64(WRAP_US - 1)) | (th << 12)
                has_high = 1
                now = high | low
            elif not valid:
                skipped += 1
            elif code == VECT_BASE_X:
                base = w & 0x7FF
                pol = (w >> 11) & 1
            elif code == VECT_12 or code == VECT_8:
                bits = 12 if code == VECT_12 else 8
                mask = w & ((1 << bits) - 1)
                while mask:
                    b = 0
                    while not (mask >> b) & 1:
                        b += 1
                    mask &= mask - 1
                    ex = base + b
                    if ex < width and ey < height:
                        t[n] = now
                        x[n] = ex
                        y[n] = ey
                        p[n] = 1 if pol else -1
                        n += np.uint64(1)
                        backwards += np.int64(now < latest)
                        latest = max(latest, now)
                    else:
                        dropped += 1
                base += bits
            elif code == EXT_TRIGGER:
                trig[0, m] = now
                trig[1, m] = (w >> 8) & 0xF
                trig[2, m] = w & 1
                m += 1
                if m == trig.shape[1]:
                    trig_full = True
                    break
        if i == stop:
            if k < num_packets:
                packet_event_ends[k] = n
            k += 1
    state[_Y] = ey
    state[_LOW] = low
    state[_HIGH] = high
    state[_BASE] = base
    state[_POL] = pol
    state[_HAS_HIGH] = has_high
    state[_VALID] = valid
    state[_SKIPPED] = skipped
    state[_LATEST] = latest
    return i, k, n, m, dropped, backwards


class Evt3Decoder:
    """Decodes an EVT 3.0 word stream in pieces; the state carries over from one `decode` call to the next.

    width, height: the sensor size; events outside it are dropped and counted in `dropped_off_sensor`.
    """

    def __init__(self, width: int, height: int):
        self.width = int(width)
        self.height = int(height)
        self._state = np.zeros(9, np.int64)
        self.dropped_off_sensor = 0
        self.events_out_of_order = 0  # events timed before an event decoded earlier: 0 means they come out sorted
        self._trig = np.empty((3, 64), np.int64)
        self._num_triggers = 0

    def set_epoch_near(self, t_us: int, words: np.ndarray) -> None:
        """Before the first decode: put the 24-bit times in the 2^24 us epoch that brings the stream's first
        TIME_HIGH nearest to t_us (a recorder's start timestamp holds the high bits the stream does not carry)."""
        highs = np.flatnonzero((np.asarray(words, np.uint16) >> 12) == TIME_HIGH)
        if not len(highs):
            return
        first = (int(words[highs[0]]) & 0xFFF) << 12
        epoch = t_us - t_us % WRAP_US
        candidates = [epoch - WRAP_US + first, epoch + first, epoch + WRAP_US + first]
        start = min(candidates, key=lambda c: abs(c - t_us))
        self._state[_HIGH] = start - start % WRAP_US

    def triggers(self) -> TriggerArrays:
        """External triggers decoded so far: t in sensor us (epochs unwrapped), channel id, polarity +1 rising /
        -1 falling."""
        return trigger_rows(self._trig, self._num_triggers)

    @property
    def skipped_words(self) -> int:
        """Words seen before the stream had a valid time (they cannot be timed)."""
        return int(self._state[_SKIPPED])

    def decode(self, words: np.ndarray, packet_ends: np.ndarray | None = None) -> tuple[EventArrays, np.ndarray]:
        """words: (W,) uint16 (host order); packet_ends: (P,) int64 word index where each packet ends (optional).

        Returns the events (t in sensor us, int64, epochs unwrapped) in stream order and (P,) int64 event counts at
        each packet end.
        """
        words = np.ascontiguousarray(words, np.uint16)
        out, n, packet_event_ends = self.decode_into(words, packet_ends, empty_events(len(words) + ROOM), 0)
        return EventArrays(out.t[:n], out.x[:n], out.y[:n], out.p[:n]), packet_event_ends

    def decode_into(self, words: np.ndarray, packet_ends: np.ndarray | None, out: EventArrays, start: int
                    ) -> tuple[EventArrays, int, np.ndarray]:
        """Decode into `out` from row `start`; whenever fewer than ROOM rows are left, the decode stops, the rows
        so far move to arrays twice as large and it resumes where it stopped.

        Returns (the arrays written last, the row after the last event, (P,) int64 rows at each packet end,
        counted from `start`).
        """
        words = np.ascontiguousarray(words, np.uint16)
        ends = np.zeros(0, np.int64) if packet_ends is None else np.ascontiguousarray(packet_ends, np.int64)
        packet_event_ends = np.empty(len(ends), np.int64)
        i = k = 0
        n = start
        while True:
            i, k, n, m, dropped, backwards = _decode(words, i, ends, k, self.width, self.height, self._state, out.t,
                                                     out.x, out.y, out.p, n, packet_event_ends, self._trig,
                                                     self._num_triggers)
            self.dropped_off_sensor += int(dropped)
            self.events_out_of_order += int(backwards)
            self._num_triggers = int(m)
            if k > len(ends):
                return out, int(n), packet_event_ends - start
            if m == self._trig.shape[1]:
                self._trig = np.concatenate([self._trig, np.empty_like(self._trig)], axis=1)
            else:
                out = _doubled(out, int(n))


def trigger_rows(trig: np.ndarray, m: int) -> TriggerArrays:
    """The first m triggers of a decoder's (3, T) int64 [t, channel, edge] rows."""
    return TriggerArrays(trig[0, :m].copy(), trig[1, :m].astype(np.int16), np.where(trig[2, :m] > 0, 1, -1).astype(np.int8))


def _doubled(events: EventArrays, rows: int) -> EventArrays:
    """Uninitialised arrays with twice the rows (ROOM more at least) holding the first `rows` rows of `events`."""
    out = empty_events(max(2 * len(events), rows + ROOM))
    for name in "txyp":
        getattr(out, name)[:rows] = getattr(events, name)[:rows]
    return out


def empty_events(rows: int) -> EventArrays:
    """Uninitialised (rows,) event arrays in the format's dtypes."""
    return EventArrays(np.empty(rows, np.int64), np.empty(rows, np.uint16), np.empty(rows, np.uint16),
                       np.empty(rows, np.int8))


@numba.njit(cache=True, nogil=True)
def _encode(t, x, y, p, state, out):
    """EVT 3.0 words of events sorted by t; state = [last time>>12, last time low, last y, base x, base pol,
    started, base valid]. Returns the number of words written to `out`."""
    last_high = state[0]
    last_low = state[1]
    last_y = state[2]
    base = state[3]
    base_pol = state[4]
    started = state[5]
    base_valid = state[6]
    n = t.shape[0]
    w = 0
    i = 0
    while i < n:
        high = t[i] >> 12
        low = t[i] & 0xFFF
        if not started or high != last_high:
            if started:
                h = last_high + _HIGH_STEP
                while h < high:
                    out[w] = (TIME_HIGH << 12) | (h & 0xFFF)
                    w += 1
                    h += _HIGH_STEP
            out[w] = (TIME_HIGH << 12) | (high & 0xFFF)
            out[w + 1] = (TIME_LOW << 12) | low
            w += 2
            started = 1
        elif low != last_low:
            out[w] = (TIME_LOW << 12) | low
            w += 1
        last_high = high
        last_low = low
        yi = np.int64(y[i])
        if yi != last_y:
            out[w] = (ADDR_Y << 12) | yi
            w += 1
            last_y = yi
        pol = 1 if p[i] > 0 else 0
        xi = np.int64(x[i])
        mask = 1
        j = i + 1
        while (j < n and t[j] == t[i] and np.int64(y[j]) == yi and (1 if p[j] > 0 else 0) == pol
               and np.int64(x[j]) > np.int64(x[j - 1]) and np.int64(x[j]) - xi < 12):
            mask |= 1 << (np.int64(x[j]) - xi)
            j += 1
        reuse = base_valid == 1 and base == xi and base_pol == pol
        if j - i >= 3 or (reuse and j - i >= 2):
            if not reuse:
                out[w] = (VECT_BASE_X << 12) | (pol << 11) | xi
                w += 1
            out[w] = (VECT_12 << 12) | mask
            w += 1
            base = xi + 12
            base_pol = pol
            base_valid = 1
            i = j
        else:
            out[w] = (ADDR_X << 12) | (pol << 11) | xi
            w += 1
            i += 1
    state[0] = last_high
    state[1] = last_low
    state[2] = last_y
    state[3] = base
    state[4] = base_pol
    state[5] = started
    state[6] = base_valid
    return w


class Evt3Encoder:
    """Encodes events (sensor time in us, sorted) to EVT 3.0 in pieces; a piece continues the previous one's state,
    as consecutive packets of one camera do."""

    def __init__(self):
        self._state = np.array([0, 0, -1, 0, 0, 0, 0], np.int64)

    def encode(self, events: EventArrays) -> np.ndarray:
        """(W,) uint16 words of `events` (t >= 0 us, non-decreasing and not before the previous piece; x, y < 2048)."""
        t = np.ascontiguousarray(events.t, np.int64)
        if len(t) == 0:
            return np.zeros(0, np.uint16)
        last_high = self._state[0] if self._state[5] else t[0] >> 12
        if t[0] < 0 or t[0] >> 12 < last_high or np.any(np.diff(t) < 0):
            raise ValueError("EVT 3.0 encoding needs non-negative event times in non-decreasing order")
        if int(np.max(events.x)) > MAX_COORD or int(np.max(events.y)) > MAX_COORD:
            raise ValueError(f"EVT 3.0 addresses are 11 bits: x and y must be <= {MAX_COORD}")
        high_steps = np.diff(np.concatenate([[last_high], t >> 12]))
        bound = 5 * len(t) + int(np.sum(high_steps // _HIGH_STEP)) + 2
        out = np.empty(bound, np.uint16)
        n = _encode(t, np.ascontiguousarray(events.x, np.uint16), np.ascontiguousarray(events.y, np.uint16),
                    np.ascontiguousarray(events.p, np.int8), self._state, out)
        return out[:n]

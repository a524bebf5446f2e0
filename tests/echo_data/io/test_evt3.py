"""EVT 3.0 codec: the compiled decoder against a per-word reference, hand-built streams, wraps, and encode/decode
round trips."""
from __future__ import annotations

import numpy as np
import pytest

from echo_data.io.evt3 import WRAP_US, Evt3Decoder, Evt3Encoder, empty_events
from echo_data.io.evt3_pipeline import Evt3Pipeline
from echo_data.store.episode import EventArrays


def reference_decode(words, width, height):
    """The EVT 3.0 spec read one word at a time (list of (t, x, y, p))."""
    y = low = high = base = pol = 0
    has_high = valid = False
    out = []
    for w in (int(v) for v in words):
        code, v = w >> 12, w & 0xFFF
        if code == 0x8:
            last = (high >> 12) & 0xFFF
            if v < last and last - v > 10:
                high += 1 << 24
            high = (high >> 24 << 24) | (v << 12)
            has_high = True
        elif code == 0x6:
            low = v
            valid = valid or has_high
        elif not valid:
            continue
        elif code == 0x0:
            y = v & 0x7FF
        elif code == 0x2:
            if (v & 0x7FF) < width and y < height:
                out.append((high | low, v & 0x7FF, y, 1 if v >> 11 else -1))
        elif code == 0x3:
            base, pol = v & 0x7FF, v >> 11
        elif code in (0x4, 0x5):
            bits = 12 if code == 0x4 else 8
            for b in range(bits):
                if (v >> b) & 1 and base + b < width and y < height:
                    out.append((high | low, base + b, y, 1 if pol else -1))
            base += bits
    return out


def as_tuples(ev: EventArrays):
    return list(zip(ev.t.tolist(), ev.x.tolist(), ev.y.tolist(), ev.p.tolist()))


def word(code, payload):
    return (code << 12) | payload


def test_hand_built_stream():
    words = [
        word(0x3, 5), word(0x2, 7),  # before any time: skipped
        word(0x8, 0x123), word(0x6, 0x456),  # t = 0x123456
        word(0x0, 10), word(0x2, (1 << 11) | 4),  # y 10, x 4 ON
        word(0x3, 100), word(0x4, 0b100000000101),  # base 100 OFF: x 100, 102, 111
        word(0x5, 0b11),  # base advanced to 112: x 112, 113
        word(0x6, 0x457), word(0x0, 11), word(0x2, 3),  # t + 1, y 11, x 3 OFF
        word(0xA, 1), word(0xE, 0x19), word(0xF, 0xFFF),  # trigger, others, continued: no events
    ]
    dec = Evt3Decoder(width=200, height=20)
    ev, _ = dec.decode(np.array(words, np.uint16))
    t = 0x123456
    assert as_tuples(ev) == [(t, 4, 10, 1), (t, 100, 10, -1), (t, 102, 10, -1), (t, 111, 10, -1),
                             (t, 112, 10, -1), (t, 113, 10, -1), (t + 1, 3, 11, -1)]
    assert dec.skipped_words == 2


def test_time_high_wrap_and_jitter():
    words = [word(0x8, 4095), word(0x6, 4095), word(0x0, 0), word(0x2, 1),
             word(0x8, 4090), word(0x6, 0), word(0x2, 2),  # 5 steps back: jitter, no wrap
             word(0x8, 0), word(0x6, 1), word(0x2, 3),  # wrap
             word(0x8, 4095), word(0x8, 1), word(0x6, 2), word(0x2, 4)]  # another wrap
    dec = Evt3Decoder(8, 8)
    ev, _ = dec.decode(np.array(words, np.uint16))
    assert ev.t.tolist() == [(4095 << 12) | 4095, 4090 << 12, WRAP_US + 1, 2 * WRAP_US + (1 << 12) + 2]
    assert dec.events_out_of_order == 1  # the jitter: the second event is earlier than the first
    dec = Evt3Decoder(8, 8)
    dec.decode(np.array([word(0x8, 7), word(0x6, 9), word(0x2, 0), word(0x8, 6), word(0x2, 1)], np.uint16))
    assert dec.events_out_of_order == 1  # a TIME_HIGH step back alone makes the next event earlier
    dec = Evt3Decoder(8, 8)
    dec.decode(np.array([word(0x8, 7), word(0x6, 9), word(0x8, 6), word(0x2, 1)], np.uint16))
    assert dec.events_out_of_order == 0  # ... but not when no event came before


def test_sorted_stream_is_known_sorted_across_time_high_steps():
    """A TIME_HIGH pairs the new high bits with the previous (large) low bits until its TIME_LOW: that passing time
    carries no event and must not count as a step back, or every real stream would look unsorted."""
    rng = np.random.default_rng(3)
    n = 50_000
    t = np.sort(rng.integers(0, 3 * WRAP_US // 2, n))  # ~6000 TIME_HIGH periods and a wrap
    ev = EventArrays(t, rng.integers(0, 64, n).astype(np.uint16), rng.integers(0, 64, n).astype(np.uint16),
                     np.where(rng.random(n) < 0.5, 1, -1).astype(np.int8))
    words = Evt3Encoder().encode(ev)
    dec = Evt3Decoder(64, 64)
    for part in np.array_split(words, 7):  # state, the latest time included, carries over between calls
        dec.decode(part)
    assert dec.events_out_of_order == 0
    assert t[-1] & 0xFFF > 0
    back = Evt3Decoder(64, 64)
    out, _ = back.decode(np.concatenate([words, np.array([word(0x6, (t[-1] - 1) & 0xFFF), word(0x2, 5)], np.uint16)]))
    assert out.t[-1] == t[-1] - 1 and back.events_out_of_order == 1  # one event 1 us before the last


def test_off_sensor_events_dropped_and_counted():
    words = [word(0x8, 0), word(0x6, 0), word(0x0, 3), word(0x2, 9), word(0x2, 2), word(0x0, 50), word(0x2, 1)]
    dec = Evt3Decoder(width=8, height=8)
    ev, _ = dec.decode(np.array(words, np.uint16))
    assert as_tuples(ev) == [(0, 2, 3, -1)]
    assert dec.dropped_off_sensor == 2


def random_words(rng, n):
    codes = rng.choice([0x0, 0x2, 0x2, 0x2, 0x3, 0x4, 0x5, 0x6, 0x6, 0x8, 0x9, 0xA, 0xE, 0xF], n)
    payload = rng.integers(0, 1 << 12, n)
    payload[codes == 0x0] &= 0x3F  # keep rows mostly on a 64-row sensor
    payload[codes == 0x2] &= 0x83F
    payload[codes == 0x3] &= 0x83F
    return ((codes << 12) | payload).astype(np.uint16)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_reference_on_random_streams_in_any_pieces(seed):
    rng = np.random.default_rng(seed)
    words = random_words(rng, 20_000)
    expected = reference_decode(words, 64, 64)
    whole, _ = Evt3Decoder(64, 64).decode(words)
    assert as_tuples(whole) == expected
    dec = Evt3Decoder(64, 64)
    cuts = np.sort(rng.integers(0, len(words), 7))
    parts = [dec.decode(piece)[0] for piece in np.split(words, cuts)]
    assert as_tuples(EventArrays.concatenate(parts)) == expected


def test_decoding_resumes_wherever_the_arrays_fill_up():
    """Arrays too small from the start make the decoder stop, move its rows to larger arrays and resume, at many
    places of the stream (inside packets too)."""
    rng = np.random.default_rng(4)
    words = random_words(rng, 5_000)
    ends = np.sort(rng.integers(0, len(words), 30))
    expected, expected_ends = Evt3Decoder(64, 64).decode(words, ends)
    for rows in range(0, 60, 3):
        out, n, got_ends = Evt3Decoder(64, 64).decode_into(words, ends, empty_events(rows), 0)
        assert len(out.t) > rows
        assert as_tuples(EventArrays(out.t[:n], out.x[:n], out.y[:n], out.p[:n])) == as_tuples(expected)
        assert got_ends.tolist() == expected_ends.tolist()


def test_packet_event_ends():
    words = np.array([word(0x8, 0), word(0x6, 0), word(0x2, 1), word(0x2, 2), word(0x6, 5), word(0x2, 3)], np.uint16)
    ev, ends = Evt3Decoder(8, 8).decode(words, np.array([2, 4, 4, 6]))
    assert ends.tolist() == [0, 2, 2, 3]
    assert ev.t[ends[-1] - 1] == 5


def sorted_events(rng, n, duration_us, width=640, height=480, runs=200):
    t = np.sort(rng.integers(0, duration_us, n))
    x = rng.integers(0, width, n)
    y = rng.integers(0, height, n)
    p = rng.choice([-1, 1], n)
    for start in rng.integers(0, n - 12, runs):  # same-time row runs, as a sensor's vector words carry
        k = rng.integers(2, 12)
        t[start:start + k] = t[start]
        y[start:start + k] = y[start]
        p[start:start + k] = p[start]
        x[start:start + k] = np.minimum(x[start] + np.sort(rng.choice(12, k, replace=False)), width - 1)
    t = np.maximum.accumulate(t)
    return EventArrays(t.astype(np.int64), x.astype(np.uint16), y.astype(np.uint16), p.astype(np.int8))


def test_encode_decode_round_trip_uses_vectors():
    rng = np.random.default_rng(3)
    ev = sorted_events(rng, 50_000, 2_000_000)
    words = Evt3Encoder().encode(ev)
    out, _ = Evt3Decoder(640, 480).decode(words)
    assert as_tuples(out) == as_tuples(ev)
    assert np.count_nonzero(words >> 12 == 0x4) > 50  # runs went out as VECT_12
    assert as_tuples(out) == reference_decode(words, 640, 480)


def test_streams_longer_than_the_24_bit_wrap_with_silent_gaps():
    rng = np.random.default_rng(4)
    a = sorted_events(rng, 3000, 16_000_000, runs=20)
    b = sorted_events(rng, 3000, 9_000_000, runs=20)
    b.t += 37_000_000  # 21 s with no event at all, then 9 s more: 46 s, two wraps
    ev = EventArrays.concatenate([a, b])
    enc = Evt3Encoder()
    pieces = np.array_split(np.arange(len(ev)), 9)
    words = np.concatenate([enc.encode(EventArrays(ev.t[i], ev.x[i], ev.y[i], ev.p[i])) for i in pieces])
    out, _ = Evt3Decoder(640, 480).decode(words)
    assert out.t.max() > 2 * WRAP_US
    assert as_tuples(out) == as_tuples(ev)


def test_encoder_rejects_unsorted_or_wide_events():
    zeros, ones = np.zeros(2, np.uint16), np.ones(2, np.int8)
    with pytest.raises(ValueError, match="non-decreasing"):
        Evt3Encoder().encode(EventArrays(np.array([5, 3]), zeros, zeros, ones))
    with pytest.raises(ValueError, match="11 bits"):
        Evt3Encoder().encode(EventArrays(np.array([0, 1]), np.array([4000, 1], np.uint16), zeros, ones))


@pytest.mark.parametrize("expected_packets", [None, 5, 40, 1000])
def test_pipeline_on_a_worker_thread_equals_one_decode(expected_packets):
    """Batches decoded on the worker, into arrays sized from a right, low or high packet count (or doubling without
    one), give the events and packet ends of one decode of the whole stream."""
    rng = np.random.default_rng(5)
    words = random_words(rng, 30_000)
    cuts = np.sort(rng.integers(0, len(words), 39))
    packets = np.split(words, cuts)  # 40 packets, some empty
    expected, expected_ends = Evt3Decoder(64, 64).decode(words, np.cumsum([len(p) for p in packets]))
    pipe = Evt3Pipeline(64, 64, expected_packets=expected_packets, batch_words=1500)
    for packet in packets:
        pipe.add(memoryview(packet.astype("<u2").tobytes()))
    events, ends = pipe.finish()
    assert as_tuples(events) == as_tuples(expected)
    assert ends.tolist() == expected_ends.tolist()
    one = Evt3Decoder(64, 64)
    one.decode(words)
    assert (pipe.decoder.dropped_off_sensor, pipe.decoder.skipped_words) == (one.dropped_off_sensor, one.skipped_words)

"""EVT 3.0 packets decoded on a worker thread while the caller goes on reading the recording.

Reading an MCAP file is Python work that holds the GIL; the compiled EVT3 decoder releases it. Payloads are queued
as they arrive, one by one (`add`) or as offsets into a decompressed chunk (`add_packets`, no Python object per
packet), and decoded in batches of about `batch_words` words on one thread (in arrival order: EVT3 is stateful):
gathered into one word array, then decoded straight into one set of arrays, so a finished stream needs no final
concatenation. Queued payloads are released once their batch is decoded.

The arrays are sized once from the first batch's words per packet times the packets the recording's summary
announces (growing them batch by batch cost a third of the import); without a count, or past it, they double.
"""
from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor

import numba
import numpy as np

from echo_data.io.evt3 import ROOM, Evt3Decoder, empty_events
from echo_data.store.episode import EventArrays

BATCH_WORDS = 1 << 20  # 2 MiB of words, ~0.4 M events: per-batch costs vanish, and the first batch arrives early
SIZE_MARGIN = 1.05  # rows beyond the estimate from the first batch, for a stream whose event rate rises

Segment = tuple[np.ndarray, np.ndarray, np.ndarray]  # (B,) uint8 bytes, (P,) int64 payload starts and ends in them


@numba.njit(cache=True, nogil=True)
def _gather(data, starts, ends, out, pos, word_ends):
    """Copy each payload's whole words into out (bytes of a word array) from byte `pos`; word_ends[k] gets the
    word index after payload k. Returns the byte after the last."""
    for k in range(starts.shape[0]):
        first = np.uint64(starts[k])
        n = np.uint64((ends[k] - starts[k]) // 2 * 2)
        at = np.uint64(pos)
        for j in range(n):  # an unsigned byte loop compiles to a vectorised copy (a slice assignment is 10x slower)
            out[at + j] = data[first + j]
        pos += np.int64(n)
        word_ends[k] = pos // 2
    return pos


class Evt3Pipeline:
    """Feed packet payloads (little-endian EVT3 bytes) with `add` or `add_packets`, then `finish` for the events
    and packet ends."""

    def __init__(self, width: int, height: int, expected_packets: int | None = None, batch_words: int = BATCH_WORDS):
        self.decoder = Evt3Decoder(width, height)
        self.expected_packets = expected_packets
        self.batch_words = int(batch_words)
        self._packets = 0
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="evt3")
        self._batches: list[Future] = []
        self._segments: list[Segment] = []
        self._loose: list[bytes | memoryview] = []  # payloads from `add`, joined into one segment when needed
        self._queued_words = 0
        self._out: EventArrays | None = None
        self._words = np.zeros(0, "<u2")  # the worker's gather buffer
        self._rows = 0
        self._packet_ends: list[np.ndarray] = []

    def add(self, payload: bytes | memoryview) -> None:
        """Queue one packet's payload."""
        self._loose.append(payload)
        self._queued_words += len(payload) // 2
        if self._queued_words >= self.batch_words:
            self._submit()

    def add_packets(self, data: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> None:
        """Queue the payloads data[starts[i]:ends[i]] of consecutive packets; data: (B,) uint8, kept until decoded."""
        self._join_loose()
        self._segments.append((data, np.asarray(starts, np.int64), np.asarray(ends, np.int64)))
        self._queued_words += int(np.sum((ends - starts) // 2))
        if self._queued_words >= self.batch_words:
            self._submit()

    def _join_loose(self) -> None:
        if self._loose:
            sizes = np.array([len(p) for p in self._loose], np.int64)
            ends = np.cumsum(sizes)
            self._segments.append((np.frombuffer(b"".join(self._loose), np.uint8), ends - sizes, ends))
            self._loose = []

    def _submit(self) -> None:
        self._join_loose()
        segments, self._segments, self._queued_words = self._segments, [], 0
        self._packets += sum(len(s[1]) for s in segments)
        self._batches.append(self._pool.submit(self._decode, segments, self._packets))

    def _decode(self, segments: list[Segment], packets: int) -> None:
        """Worker thread: gather one batch (`packets` packets in all so far) and decode it into the arrays. The
        first batch sizes them: one row per word at its words per packet times the packets announced. Most streams
        hold ~2.4 words per event, and rows never written cost no memory (pages are only taken when touched);
        a stream of vectors with more events than words makes them double."""
        total = sum(int(np.sum((ends - starts) // 2)) for _, starts, ends in segments)
        if len(self._words) < total:  # one buffer for every batch: fresh pages cost as much as the copy
            self._words = np.empty(max(total, 2 * len(self._words)), "<u2")
        words = self._words[:total]
        ends = np.empty(sum(len(s[1]) for s in segments), np.int64)
        pos = k = 0
        for data, starts, stops in segments:
            pos = _gather(data, starts, stops, words.view(np.uint8), pos, ends[k: k + len(starts)])
            k += len(starts)
        if self._out is None:
            self._out = empty_events(max(len(words), int(len(words) / packets * (self.expected_packets or 0)
                                                         * SIZE_MARGIN)) + ROOM)
        start = self._rows
        self._out, self._rows, packet_ends = self.decoder.decode_into(words, ends, self._out, start)
        self._packet_ends.append(packet_ends + start)

    def finish(self) -> tuple[EventArrays, np.ndarray]:
        """(events in stream order, (P,) int64 event count at the end of each packet). Re-raises a worker error."""
        if self._loose or self._segments:
            self._submit()
        try:
            for batch in self._batches:
                batch.result()
        finally:
            self._pool.shutdown()
        n = self._rows
        if self._out is None:
            return empty_events(0), np.zeros(0, np.int64)
        ends = np.concatenate(self._packet_ends)
        return EventArrays(self._out.t[:n], self._out.x[:n], self._out.y[:n], self._out.p[:n]), ends

"""EVT 3.0 packets decoded on a worker thread while the caller goes on reading the recording.

Reading an MCAP file is Python work that holds the GIL; the compiled EVT3 decoder releases it. Payloads are queued
as they arrive and decoded in batches of about `batch_words` words on one thread (in arrival order: EVT3 is
stateful), straight into one set of arrays, so the decode and the join of the batches overlap the read and a
finished stream needs no final concatenation. Queued payloads are released once their batch is decoded.

The arrays are sized once from the first batch's events per packet times the packets the recording's summary
announces (growing them batch by batch cost a third of the import); without a count, or past it, they double.
"""
from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from echo_data.io.evt3 import ROOM, Evt3Decoder, empty_events, resized
from echo_data.store.episode import EventArrays

BATCH_WORDS = 1 << 20  # 2 MiB of words, ~0.4 M events: per-batch costs vanish, and the first batch arrives early
SIZE_MARGIN = 1.05  # rows beyond the estimate from the first batch, for a stream whose event rate rises


class Evt3Pipeline:
    """Feed packet payloads (little-endian EVT3 bytes) with `add`, then `finish` for the events and packet ends."""

    def __init__(self, width: int, height: int, expected_packets: int | None = None, batch_words: int = BATCH_WORDS):
        self.decoder = Evt3Decoder(width, height)
        self.expected_packets = expected_packets
        self.batch_words = int(batch_words)
        self._packets = 0
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="evt3")
        self._batches: list[Future] = []
        self._queued: list[memoryview] = []
        self._queued_words = 0
        self._out: EventArrays | None = None
        self._rows = 0
        self._packet_ends: list[np.ndarray] = []

    def add(self, payload: bytes | memoryview) -> None:
        """Queue one packet's payload (an even number of bytes)."""
        self._queued.append(payload)
        self._queued_words += len(payload) // 2
        if self._queued_words >= self.batch_words:
            self._submit()

    def _submit(self) -> None:
        words = np.frombuffer(b"".join(self._queued), "<u2")
        ends = np.cumsum([len(p) // 2 for p in self._queued], dtype=np.int64)
        self._packets += len(self._queued)
        self._queued, self._queued_words = [], 0
        self._batches.append(self._pool.submit(self._decode, words, ends, self._packets))

    def _decode(self, words: np.ndarray, ends: np.ndarray, packets: int) -> None:
        """Worker thread: decode one batch (`packets` packets in all so far) into the arrays. The first batch gets
        one row per word (more if it needs them), then the arrays are sized for the whole stream at its rate."""
        first = self._out is None
        if first:
            self._out = empty_events(len(words) + ROOM)
        start = self._rows
        self._out, self._rows, packet_ends = self.decoder.decode_into(words, ends, self._out, start)
        self._packet_ends.append(packet_ends + start)
        if first and self.expected_packets and packets < self.expected_packets:
            rows = int(self._rows / packets * self.expected_packets * SIZE_MARGIN) + ROOM
            self._out = resized(self._out, self._rows, max(rows, len(self._out.t)))

    def finish(self) -> tuple[EventArrays, np.ndarray]:
        """(events in stream order, (P,) int64 event count at the end of each packet). Re-raises a worker error."""
        if self._queued:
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

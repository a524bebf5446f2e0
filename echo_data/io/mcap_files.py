"""Reading MCAP recordings: a file, or a rosbag2 directory of split .mcap files, as one stream of raw messages.

Records are read in file order, so a recording whose writer was killed (no footer, no summary, a half-written last
chunk) reads up to its last complete record; `ReadStats` says how many bytes were past that point. Topics are
listed from the summary when the file has one (mcap's reader), else by reading the file.

The file is memory-mapped and walked here: the top level with struct offsets (index records skipped unread), each
chunk decompressed whole and indexed by compiled code on a look-ahead thread. A message's data comes out as a
view of the decompressed chunk, not a copy read through mcap's per-field stream, and the messages of a topic that
comes ~1000 times a second (events) can come a chunk at a time as offsets (MessageRun): Python objects per message
were most of the read time.
"""
from __future__ import annotations

import io
import mmap
import os
import struct
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError, UnsupportedCompressionError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema

try:  # mcap's own optional decompressors
    import zstandard
except ImportError:
    zstandard = None
try:
    import lz4.frame as lz4
except ImportError:
    lz4 = None

from echo_data.store.errors import DatasetError


@dataclass
class ReadStats:
    """How far a file could be read. complete: its data section ended properly (DataEnd or Footer seen); if not,
    the file ends early (recorder killed) or is corrupt from byte `bytes_read` on."""

    path: Path
    size: int
    bytes_read: int = 0
    complete: bool = False
    error: str = ""
    cut_record_bytes: int = 0  # declared size of the record the file ends inside (0 if unknown)
    cut_record_kind: str = ""  # its opcode name, e.g. CHUNK
    cut_chunk_span_ns: tuple[int, int] | None = None  # log-time span of the messages in that record, if a chunk

    @property
    def bytes_lost(self) -> int:
        """Bytes after the last complete record (0 also when a file was cut exactly between records)."""
        return self.size - self.bytes_read


_MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQII")  # message start / end time, uncompressed size and crc, compression's length
_KEPT = (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE, Opcode.CHUNK, Opcode.METADATA, Opcode.DATA_END, Opcode.FOOTER)
LOOKAHEAD_CHUNKS = 2


def _decompressed(compression: str, data: bytes | memoryview, size: int) -> bytes | memoryview:
    if compression == "":
        return data
    if compression == "zstd" and zstandard is not None:
        return zstandard.decompress(data, size)
    if compression == "lz4" and lz4 is not None:
        return lz4.decompress(data)
    raise UnsupportedCompressionError(compression)


def _message(data, view: memoryview, start: int, end: int) -> Message:
    channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(data, start)
    return Message(channel_id=channel_id, sequence=sequence, log_time=log_time, publish_time=publish_time,
                   data=view[start + _MESSAGE_HEAD.size: end])


def _definition(opcode: int, body) -> Schema | Channel:
    return (Channel if opcode == Opcode.CHANNEL else Schema).read(ReadDataStream(io.BytesIO(body)))


def chunk_data(body: bytes | memoryview) -> bytes | memoryview:
    """The decompressed records of one Chunk record's body. Raises (struct.error, McapError) on a bad chunk."""
    _, _, size, _, name_length = _CHUNK_HEAD.unpack_from(body)
    pos = _CHUNK_HEAD.size + name_length
    compression = str(body[_CHUNK_HEAD.size: pos], "utf-8")
    (length,) = struct.unpack_from("<Q", body, pos)
    if pos + 8 + length > len(body):
        raise McapError("a chunk's records run past the end of the chunk")
    return _decompressed(compression, memoryview(body)[pos + 8: pos + 8 + length], size)


@dataclass
class Chunk:
    """One decompressed chunk with an index of its records (one row per record, in order)."""

    data: np.ndarray  # (B,) uint8
    opcodes: np.ndarray  # (R,) uint8
    starts: np.ndarray  # (R,) int64: first byte of the record's body (of a message: of its data)
    ends: np.ndarray  # (R,) int64
    channels: np.ndarray  # (R,) int64 message channel id (0 for other records)
    log_times: np.ndarray  # (R,) int64 ns

    @classmethod
    def from_body(cls, body: bytes | memoryview) -> "Chunk":
        """Decompress and index one Chunk record's body (GIL-free but for a few calls: run on a thread). Raises
        (struct.error, McapError) on a chunk that does not parse."""
        from echo_data.io.mcap_index import index_records  # compiled: loads numba only where MCAP is read

        data = np.frombuffer(chunk_data(body), np.uint8)
        *index, stop = index_records(data)
        if stop != len(data):
            raise McapError(f"the record at byte {stop} of a chunk runs past the chunk's end or is cut short")
        return cls(data, *index)

    def definitions(self) -> list[Schema | Channel]:
        """The Schema and Channel records, in order."""
        rows = np.flatnonzero((self.opcodes == Opcode.SCHEMA) | (self.opcodes == Opcode.CHANNEL))
        return [_definition(int(self.opcodes[r]), self.data[self.starts[r]: self.ends[r]].tobytes()) for r in rows]

    def messages(self, channel_id: int) -> np.ndarray:
        """(M,) rows of the messages on one channel, in order."""
        return np.flatnonzero((self.opcodes == Opcode.MESSAGE) & (self.channels == channel_id))


@dataclass(frozen=True)
class MessageRun:
    """Messages of one topic from one chunk as offsets into the chunk's bytes, for topics that come ~1000 times a
    second (no Python object per message). Message i's data is data[starts[i]:ends[i]]."""

    data: np.ndarray  # (B,) uint8 decompressed chunk
    starts: np.ndarray  # (M,) int64
    ends: np.ndarray  # (M,) int64

    def __len__(self) -> int:
        return len(self.starts)

    def message(self, i: int) -> memoryview:
        return memoryview(self.data)[self.starts[i]: self.ends[i]]


_CUT = -1  # a pseudo opcode: the file cannot be read from here on


def _top_level(buf: memoryview) -> Iterator[tuple[int, int, int, memoryview | str]]:
    """(start, end, opcode, body) of the top-level records worth reading, ending with (start, start, _CUT, why) if
    the data section stops without DataEnd or Footer. Index, statistics and attachment records are skipped unread
    (parsing the message indexes after every chunk cost a fifth of the read); a record that runs past the end of
    the file is where a killed recorder stopped."""
    size = len(buf)
    if buf[: len(_MAGIC)] != _MAGIC:
        yield 0, 0, _CUT, "not an MCAP file (its first bytes are not the MCAP magic)"
        return
    start = len(_MAGIC)
    while True:
        if start + _RECORD_HEAD.size > size:
            yield start, start, _CUT, ("the file ends inside a record header" if start < size
                                       else "the file ends with no DataEnd or Footer")
            return
        opcode, length = _RECORD_HEAD.unpack_from(buf, start)
        end = start + _RECORD_HEAD.size + length
        if end > size:
            yield start, start, _CUT, "the last record runs past the end of the file"
            return
        if opcode in _KEPT:
            yield start, end, opcode, buf[start + _RECORD_HEAD.size: end]
            if opcode in (Opcode.DATA_END, Opcode.FOOTER):  # every message is in; the summary repeats the index
                return
        start = end


def _parsed(opcode: int, body: memoryview) -> list:
    if opcode == Opcode.MESSAGE:
        return [_message(body, memoryview(body), 0, len(body))]
    if opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
        return [_definition(opcode, body)]
    if opcode == Opcode.METADATA:
        return [Metadata.read(ReadDataStream(io.BytesIO(body)))]
    return []


def _records(buf: memoryview, stats: ReadStats, on_bytes) -> Iterator:
    """Records of a mapped file in order (a chunk as one Chunk); stops quietly at the first unreadable byte.

    Chunks are decompressed and indexed LOOKAHEAD_CHUNKS ahead on a thread (zstd, lz4 and the compiled index
    release the GIL) while the caller handles the messages of the current one."""
    with ThreadPoolExecutor(1, thread_name_prefix="mcap-chunks") as pool:
        ahead: deque[tuple[int, int, int, Future | memoryview | str]] = deque()
        try:
            for start, end, opcode, body in _top_level(buf):
                ahead.append((start, end, opcode, pool.submit(Chunk.from_body, body) if opcode == Opcode.CHUNK else body))
                # walk the oldest once enough chunks are in flight, and everything at a record that is no chunk
                while len(ahead) > LOOKAHEAD_CHUNKS or (ahead and not isinstance(ahead[-1][3], Future)):
                    if not (yield from _walk(ahead.popleft(), buf, stats, on_bytes)):
                        return
            while ahead:
                if not (yield from _walk(ahead.popleft(), buf, stats, on_bytes)):
                    return
        finally:
            for *_, job in ahead:
                if isinstance(job, Future):
                    job.cancel()


def _walk(entry, buf: memoryview, stats: ReadStats, on_bytes):
    """Yield the records of one top-level record; returns False where reading stops (cut, error, or the end)."""
    start, end, opcode, job = entry
    on_bytes(start - stats.bytes_read)  # the skipped records before this one
    stats.bytes_read = start
    if opcode == _CUT:
        stats.error = job
        _describe_cut(buf, stats)
        on_bytes(stats.size - stats.bytes_read)
        return False
    try:
        inner = [job.result()] if isinstance(job, Future) else _parsed(opcode, job)
    except Exception as exc:  # any parse failure past this point means the rest of the file is unreadable
        stats.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        _describe_cut(buf, stats)
        on_bytes(stats.size - stats.bytes_read)
        return False
    if opcode in (Opcode.DATA_END, Opcode.FOOTER):
        stats.complete = True
        on_bytes(stats.size - stats.bytes_read)
        stats.bytes_read = stats.size
        return False
    on_bytes(end - stats.bytes_read)
    stats.bytes_read = end
    yield from inner
    return True


def _describe_cut(buf: memoryview, stats: ReadStats) -> None:
    """Read what the header of the record cut short says: its size and, for a chunk, its messages' time span."""
    head = buf[stats.bytes_read: stats.bytes_read + 25]
    if len(head) >= 9:
        opcode, length = struct.unpack_from("<BQ", head)
        stats.cut_record_bytes = 9 + length
        stats.cut_record_kind = Opcode(opcode).name if opcode in Opcode._value2member_map_ else f"opcode {opcode}"
        if opcode == Opcode.CHUNK and len(head) >= 25:
            stats.cut_chunk_span_ns = struct.unpack_from("<QQ", head, 9)


def _mapped(path: Path) -> memoryview:
    """The file's bytes, memory-mapped read-only: records are sliced out of it without copies, and the slices stay
    valid after the file is closed."""
    with open(path, "rb") as f:
        if os.fstat(f.fileno()).st_size == 0:
            return memoryview(b"")
        return memoryview(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ))


def list_topics(files: list[Path]) -> tuple[dict[str, str], dict[str, int]]:
    """(topic -> message type of every channel with a schema, topic -> message count where the summaries say), from
    the summaries (or a full read where missing)."""
    topics: dict[str, str] = {}
    counts: dict[str, int] = {}
    cut_early = None  # (path, ReadStats) of a file cut before any definition in it
    for path in files:
        with open(path, "rb") as f:
            summary = None
            try:
                summary = make_reader(f).get_summary()
            except Exception:  # no footer / summary: a truncated recording, listed by reading it
                summary = None
            if summary is not None and summary.channels:
                message_counts = summary.statistics.channel_message_counts if summary.statistics else {}
                for channel in summary.channels.values():
                    schema = summary.schemas.get(channel.schema_id)
                    if schema is not None:
                        topics.setdefault(channel.topic, schema.name)
                    if channel.id in message_counts:
                        counts[channel.topic] = counts.get(channel.topic, 0) + message_counts[channel.id]
                continue
            schemas: dict[int, str] = {}
            buf = _mapped(path)
            stats = ReadStats(path, len(buf))
            for record in _definitions(_records(buf, stats, lambda n: None)):
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel) and record.schema_id in schemas:
                    topics.setdefault(record.topic, schemas[record.schema_id])
            if stats.bytes_read == 0:
                raise DatasetError(path, stats.error, "give a recording made with ros2 bag record -s mcap, or its folder")
            if not stats.complete and not any(schemas):
                cut_early = cut_early or (path, stats)
    if not topics and cut_early:  # nothing to import: say why, not that the event topic is missing
        path, stats = cut_early
        what = f"its first {stats.cut_record_kind.lower() or 'record'}"
        raise DatasetError(path, f"truncated: the file ends after {stats.size} bytes, inside {what}"
                                 f"{f' of {stats.cut_record_bytes} bytes' if stats.cut_record_bytes else ''}, "
                                 "so it holds no complete message", "the recorder was stopped early: give the complete file")
    return topics, counts


def _definitions(records: Iterator) -> Iterator:
    """The records with each Chunk replaced by its Schema and Channel records."""
    for record in records:
        if isinstance(record, Chunk):
            yield from record.definitions()
        else:
            yield record


def read_messages(files: list[Path], topics: set[str], stats: list[ReadStats], on_bytes=lambda n: None,
                  runs: frozenset[str] = frozenset(), metadata: dict | None = None
                  ) -> Iterator[tuple[str, int | np.ndarray, memoryview | MessageRun]]:
    """(topic, log_time ns, CDR bytes as a memoryview) of every message on `topics`, file after file, in file
    order per topic. A view may point into a whole decompressed chunk: copy what is kept. The messages of a topic
    in `runs` come a chunk at a time instead: (topic, (M,) int64 log times, MessageRun).

    Appends one ReadStats per file to `stats` (filled in as the file is read); on_bytes(n) reports progress; the
    files' Metadata records go into `metadata` (name -> key/value dict).
    """
    for path in files:
        buf = _mapped(path)
        st = ReadStats(path, len(buf))
        stats.append(st)
        wanted: dict[int, str] = {}
        for record in _records(buf, st, on_bytes):
            if isinstance(record, Chunk):
                for definition in record.definitions():  # a channel comes before its messages
                    if isinstance(definition, Channel) and definition.topic in topics:
                        wanted[definition.id] = definition.topic
                yield from _chunk_messages(record, wanted, runs)
            elif isinstance(record, Message):
                topic = wanted.get(record.channel_id)
                if topic is not None:
                    yield topic, record.log_time, record.data
            elif isinstance(record, Channel) and record.topic in topics:
                wanted[record.id] = record.topic
            elif isinstance(record, Metadata) and metadata is not None:
                metadata[record.name] = dict(record.metadata)


class McapSource:
    """The .mcap files of one recording, read by the reader above (see recording.MessageSource)."""

    ros1 = False

    def __init__(self, files: list[Path]):
        self.files = [Path(f) for f in files]
        self.where = self.files[0] if len(self.files) == 1 else self.files[0].parent
        self.stats: list[ReadStats] = []
        self.metadata: dict[str, dict] = {}

    def topics(self) -> tuple[dict[str, str], dict[str, int]]:
        return list_topics(self.files)

    def messages(self, topics: set[str], on_bytes, runs: frozenset[str]) -> Iterator:
        return read_messages(self.files, topics, self.stats, on_bytes, runs, self.metadata)


def _chunk_messages(chunk: Chunk, wanted: dict[int, str], runs: frozenset[str]) -> Iterator:
    view = memoryview(chunk.data)
    for channel_id, topic in wanted.items():
        rows = chunk.messages(channel_id)
        if not len(rows):
            continue
        if topic in runs:
            yield topic, chunk.log_times[rows], MessageRun(chunk.data, chunk.starts[rows], chunk.ends[rows])
            continue
        for r in rows:
            yield topic, int(chunk.log_times[r]), view[chunk.starts[r]: chunk.ends[r]]

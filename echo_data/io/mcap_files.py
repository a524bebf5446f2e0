"""Reading MCAP recordings: a file, or a rosbag2 directory of split .mcap files, as one stream of raw messages.

Messages are read in file order with mcap's StreamReader, so a recording whose writer was killed (no footer, no
summary, a half-written last chunk) reads up to its last complete record; `ReadStats` says how many bytes were
past that point. Topics are listed from the summary when the file has one, else by reading the file.

Chunks are decompressed whole and their records walked here with struct offsets: a message's data comes out as a
memoryview of the decompressed chunk instead of a copy read through mcap's per-field stream (the messages of an
event topic arrive ~1000 times a second, and that stream was half of the read time).
"""
from __future__ import annotations

import io
import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError, UnsupportedCompressionError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
from mcap.stream_reader import StreamReader

try:  # mcap's own optional decompressors
    import zstandard
except ImportError:
    zstandard = None
try:
    import lz4.frame as lz4
except ImportError:
    lz4 = None

from echo_data.store.errors import DatasetError


def recording_files(path: Path) -> list[Path]:
    """The .mcap files of one recording: the file itself, or a bag directory's files in split order (_0, _1, ...)."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise DatasetError(path, "no such file or directory", "give an .mcap file or a rosbag2 directory of them")
    files = sorted(path.glob("*.mcap"), key=lambda p: [int(s) if s.isdigit() else s for s in re.split(r"(\d+)", p.name)])
    if not files:
        other = sorted(p.suffix for p in path.iterdir() if p.suffix in (".db3", ".bag"))
        fix = "convert it first: ros2 bag convert -i BAG -o out.yaml (storage_id: mcap)" if other else "pass .mcap files"
        raise DatasetError(path, "directory holds no .mcap files", fix)
    return files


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


_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


def _chunk_bytes(chunk: Chunk) -> bytes:
    if chunk.compression == "":
        return chunk.data
    if chunk.compression == "zstd" and zstandard is not None:
        return zstandard.decompress(chunk.data, chunk.uncompressed_size)
    if chunk.compression == "lz4" and lz4 is not None:
        return lz4.decompress(chunk.data)
    raise UnsupportedCompressionError(chunk.compression)


def chunk_records(chunk: Chunk) -> list:
    """The Schema, Channel and Message records of one chunk, in order; a Message's data is a memoryview of the
    decompressed chunk. Raises (struct.error, McapError, ValueError) on a chunk that does not parse."""
    data = _chunk_bytes(chunk)
    view = memoryview(data)
    size = len(data)
    records = []
    pos = 0
    while pos < size:
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        start = pos + _RECORD_HEAD.size
        pos = start + length
        if pos > size:
            raise McapError(f"a record of {length} bytes runs past the end of its chunk")
        if opcode == Opcode.MESSAGE:
            channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(data, start)
            records.append(Message(channel_id=channel_id, sequence=sequence, log_time=log_time,
                                   publish_time=publish_time, data=view[start + _MESSAGE_HEAD.size: pos]))
        elif opcode in (Opcode.CHANNEL, Opcode.SCHEMA):
            stream = ReadDataStream(io.BytesIO(data[start:pos]))
            records.append((Channel if opcode == Opcode.CHANNEL else Schema).read(stream))
    return records


def _records(f: io.BufferedReader, stats: ReadStats, on_bytes) -> Iterator:
    """Records of an open file in order, chunks broken up; stops quietly at the first unreadable byte."""
    stream = StreamReader(f, emit_chunks=True, record_size_limit=None)
    records = stream.records
    while True:
        try:
            record = next(records)
            inner = chunk_records(record) if isinstance(record, Chunk) else [record]
        except StopIteration:
            break
        except Exception as exc:  # any parse failure past this point means the rest of the file is unreadable
            stats.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
            _describe_cut(f, stats)
            on_bytes(stats.size - stats.bytes_read)
            return
        if isinstance(record, (DataEnd, Footer)):  # every message is in; the summary after it repeats the index
            stats.complete = True
            on_bytes(stats.size - stats.bytes_read)
            stats.bytes_read = stats.size
            return
        position = f.tell()
        on_bytes(position - stats.bytes_read)
        stats.bytes_read = position
        yield from inner


def _describe_cut(f: io.BufferedReader, stats: ReadStats) -> None:
    """Read what the header of the record cut short says: its size and, for a chunk, its messages' time span."""
    f.seek(stats.bytes_read)
    head = f.read(25)
    if len(head) >= 9:
        opcode, length = struct.unpack_from("<BQ", head)
        stats.cut_record_bytes = 9 + length
        stats.cut_record_kind = Opcode(opcode).name if opcode in Opcode._value2member_map_ else f"opcode {opcode}"
        if opcode == Opcode.CHUNK and len(head) >= 25:
            stats.cut_chunk_span_ns = struct.unpack_from("<QQ", head, 9)


def list_topics(files: list[Path]) -> tuple[dict[str, str], dict[str, int]]:
    """(topic -> message type of every channel with a schema, topic -> message count where the summaries say), from
    the summaries (or a full read where missing)."""
    topics: dict[str, str] = {}
    counts: dict[str, int] = {}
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
            f.seek(0)
            schemas: dict[int, str] = {}
            for record in _records(f, ReadStats(path, path.stat().st_size), lambda n: None):
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel) and record.schema_id in schemas:
                    topics.setdefault(record.topic, schemas[record.schema_id])
    return topics, counts


def read_messages(files: list[Path], topics: set[str], stats: list[ReadStats], on_bytes=lambda n: None
                  ) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log_time ns, CDR bytes as a memoryview) of every message on `topics`, file after file, in file
    order. A view may point into a whole decompressed chunk: copy what is kept.

    Appends one ReadStats per file to `stats` (filled in as the file is read); on_bytes(n) reports progress.
    """
    for path in files:
        st = ReadStats(path, path.stat().st_size)
        stats.append(st)
        wanted: dict[int, str] = {}
        with open(path, "rb") as f:
            for record in _records(f, st, on_bytes):
                if isinstance(record, Message):
                    topic = wanted.get(record.channel_id)
                    if topic is not None:
                        yield topic, record.log_time, record.data
                elif isinstance(record, Channel) and record.topic in topics:
                    wanted[record.id] = record.topic

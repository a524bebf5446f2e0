"""ROS bags read with the `rosbags` library: rosbag2 folders in sqlite3 storage and ROS 1 `.bag` files, as one
stream of raw messages (see recording.MessageSource). rosbag2 folders in mcap storage go to our MCAP reader
(mcap_files), in the order their metadata.yaml lists the files: it is exact, several times faster, reads files cut
short by a killed recorder, and reads the `ros2idl` schemas rosbags cannot parse (README, "Real recordings").

ROS 2 messages come out as CDR; ROS 1 event messages in their own wire format (read by ros1.py), every other ROS 1
message converted to CDR by rosbags, so one set of readers serves both.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterator

from echo_data.io import msgdefs
from echo_data.io.mcap_files import ReadStats
from echo_data.store.errors import DatasetError

ROS1_MAGIC = b"#ROSBAG V2.0\n"


def rosbag2_metadata(folder: Path) -> dict:
    """The parsed metadata.yaml of a rosbag2 folder (its `rosbag2_bagfile_information`)."""
    from ruamel.yaml import YAML

    path = Path(folder) / "metadata.yaml"
    try:
        info = YAML(typ="safe").load(path.read_text())["rosbag2_bagfile_information"]
    except Exception as exc:  # noqa: BLE001 - any YAML or key problem means the same to the user
        raise DatasetError(path, f"not a rosbag2 metadata file ({type(exc).__name__}: {exc})",
                           "restore it with `ros2 bag reindex FOLDER`") from None
    return info


def rosbag2_files(folder: Path) -> tuple[str, list[Path]]:
    """(storage: 'mcap' or 'sqlite3', the bag's files in recording order) from metadata.yaml; an empty storage id
    (some recorders leave it so) is told by the files' suffix."""
    info = rosbag2_metadata(folder)
    files = [Path(folder) / p for p in info.get("relative_file_paths") or []]
    missing = [f.name for f in files if not f.is_file()]
    if missing:
        raise DatasetError(Path(folder), f"metadata.yaml lists files that are not there: {', '.join(missing)}",
                           "copy the whole bag folder")
    storage = info.get("storage_identifier") or (files[0].suffix.lstrip(".") if files else "")
    storage = {"db3": "sqlite3"}.get(storage, storage)
    if storage not in ("mcap", "sqlite3"):
        raise DatasetError(Path(folder) / "metadata.yaml", f"rosbag2 storage '{storage}' is not supported",
                           "supported: mcap, sqlite3; convert with `ros2 bag convert`")
    return storage, files


def _typestore():
    """rosbags' ROS 2 typestore: it holds the standard messages the import converts from ROS 1 (images, joint
    states, poses; the event messages are read in their ROS 1 form)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.LATEST)


class BagSource:
    """A rosbag2 sqlite3 folder or a ROS 1 bag, read by rosbags."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.ros1 = self.path.is_file()
        self.where = self.path
        self.files = [self.path] if self.ros1 else rosbag2_files(self.path)[1]
        self.stats: list[ReadStats] = []
        self.metadata: dict[str, dict] = {}

    def _reader(self):
        from rosbags.rosbag1 import Reader as Reader1
        from rosbags.rosbag2 import Reader as Reader2

        try:
            reader = (Reader1 if self.ros1 else Reader2)(self.path)
            reader.open()
        except Exception as exc:  # noqa: BLE001 - rosbags raises its own error types for every kind of damage
            fix = ("reindex it with `rosbag reindex` (a recorder killed before writing its index)" if self.ros1
                   else "check the folder, or run `ros2 bag reindex` on it")
            raise DatasetError(self.path, f"rosbags cannot open this bag ({type(exc).__name__}: {exc})", fix) from None
        return reader

    def topics(self) -> tuple[dict[str, str], dict[str, int]]:
        reader = self._reader()
        try:
            topics = {c.topic: c.msgtype for c in reader.connections}
            counts: dict[str, int] = {}
            for c in reader.connections:
                counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        finally:
            reader.close()
        return topics, counts

    def messages(self, topics: set[str], on_bytes, runs: frozenset[str]) -> Iterator[tuple[str, int, bytes]]:
        """(topic, log time ns, data): CDR, or for a ROS 1 bag its own format on event topics and CDR converted by
        rosbags on the others."""
        reader = self._reader()
        size = sum(f.stat().st_size for f in self.files)
        stats = ReadStats(self.path, size)
        self.stats.append(stats)
        store = _typestore() if self.ros1 else None
        try:
            connections = [c for c in reader.connections if c.topic in topics]
            read = 0
            for connection, log_time, raw in reader.messages(connections=connections):
                read += len(raw)
                on_bytes(len(raw))
                if store is not None and connection.msgtype not in msgdefs.EVENT_TYPES:
                    raw = store.ros1_to_cdr(raw, connection.msgtype)
                yield connection.topic, log_time, memoryview(raw)
            on_bytes(max(size - read, 0))
            stats.bytes_read, stats.complete = size, True
        finally:
            reader.close()

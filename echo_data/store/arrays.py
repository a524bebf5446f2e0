"""zarr v3 arrays of a shard: written raw (no compression) and read back by memory-mapping their chunk files.

Raw chunks cost disk space but make a random frame or event-window read a memcpy, at the speed of a plain
memmap (bench/store.py); zarr's own per-call overhead is ~100x a 50 kB frame copy. Writing is ours too: the
metadata is the zarr.json that zarr 3.1 writes for such an array (a test compares them for every dtype), without
its async store (~3 ms per array), and the chunk files are plain file writes, which the shard writer spreads over
threads (a write releases the GIL, and an import hands over ~10^8 bytes of events). Any zarr v3 reader opens the arrays; arrays re-encoded
with compression are still read, through zarr.

Every chunk ends with the CRC-32C of its bytes (zarr v3's `crc32c` codec after `bytes`): zarr checks it on each
read, `echo-data validate` checks every chunk, and our reader, which maps the bytes without reading them, checks
each chunk file's size before mapping it (a truncated or missing chunk is an error, never zeros). CRC-32C costs
~4 GiB/s of one core here, a few percent of a shard write (bench/store.py).
"""
from __future__ import annotations

import json
import os
from collections import OrderedDict
from pathlib import Path

import google_crc32c
import numpy as np

from echo_data.store.errors import DatasetError

ZARR_JSON = "zarr.json"
GROUP_METADATA = {"attributes": {}, "zarr_format": 3, "node_type": "group"}
CRC32C_CODEC = {"name": "crc32c"}
CHECKSUM_BYTES = 4  # the crc32c codec appends the little-endian CRC-32C of the chunk's bytes
STAGE_ATTR = "echo_stage"  # attribute naming the stage that wrote an array

# Each memory map holds a file descriptor: keep the most recently used ones, process-wide.
_MAX_OPEN_MAPS = 4096
_open_maps: OrderedDict[str, np.ndarray] = OrderedDict()


def chunk_fix(array_dir: Path, attrs: dict) -> str:
    """How to repair a damaged chunk of the array at array_dir: a stage array is recomputed, a shard rewritten."""
    if STAGE_ATTR in attrs:
        return f"delete {array_dir} and rerun the stage '{attrs[STAGE_ATTR]}' that wrote it"
    return "delete the shard directory and rerun the command that wrote it"


def chunk_size_problem(file: str, expected: int) -> str | None:
    """None if the chunk file exists with `expected` bytes, else what is wrong with it."""
    try:
        size = os.stat(file).st_size
    except FileNotFoundError:
        return "chunk file missing"
    if size != expected:
        return f"chunk file truncated or overwritten: {size} bytes, expected {expected}"
    return None


def _map_chunk(array: "RowArray", index: int) -> np.ndarray:
    file = array._files[index]
    m = _open_maps.get(file)
    if m is not None:
        _open_maps.move_to_end(file)
        return m
    problem = chunk_size_problem(file, array.chunk_file_bytes)
    if problem is not None:  # mapping it would read zeros, or end the process with SIGBUS past the file's end
        raise DatasetError(file, problem, chunk_fix(array.path, array.attrs) + "; `echo-data validate` lists every "
                           "damaged chunk")
    m = np.memmap(file, dtype=array.dtype, mode="r", shape=array._chunk)
    _open_maps[file] = m
    if len(_open_maps) > _MAX_OPEN_MAPS:
        _open_maps.popitem(last=False)
    return m


def _has_checksum(codecs: list[dict]) -> bool:
    return len(codecs) == 2 and codecs[1].get("name") == "crc32c"


def _is_raw(codecs: list[dict], dtype: np.dtype) -> bool:
    """True when chunks are stored as plain little-endian bytes (the bytes codec, with or without crc32c after it)."""
    if len(codecs) not in (1, 2) or codecs[0]["name"] != "bytes" or (len(codecs) == 2 and not _has_checksum(codecs)):
        return False
    endian = codecs[0].get("configuration", {}).get("endian")
    return endian == "little" or (endian is None and dtype.itemsize == 1)


def array_metadata(shape: tuple[int, ...], dtype: np.dtype, chunk_rows: int, attributes: dict | None = None) -> dict:
    """The zarr.json of a raw zarr v3 array chunked `chunk_rows` along axis 0 and whole along the others, each
    chunk followed by its CRC-32C."""
    dtype = np.dtype(dtype)
    codec = {"name": "bytes"} if dtype.itemsize == 1 else {"name": "bytes", "configuration": {"endian": "little"}}
    return {
        "shape": list(shape), "data_type": dtype.name,
        "chunk_grid": {"name": "regular", "configuration": {"chunk_shape": [chunk_rows, *shape[1:]]}},
        "chunk_key_encoding": {"name": "default", "configuration": {"separator": "/"}},
        "fill_value": 0.0 if dtype.kind == "f" else 0, "codecs": [codec, CRC32C_CODEC], "attributes": attributes or {},
        "zarr_format": 3, "node_type": "array", "storage_transformers": [],
    }


def _write_json(path: Path, meta: dict) -> None:
    path.write_text(json.dumps(meta, indent=2))


def _ensure_groups(zarr_root: Path, name: str) -> None:
    """Make the root group and every group above array `name` (like "events/t") where they do not exist yet."""
    node = Path(zarr_root)
    for part in [""] + name.split("/")[:-1]:
        node = node / part
        node.mkdir(parents=True, exist_ok=True)
        if not (node / ZARR_JSON).exists():
            _write_json(node / ZARR_JSON, GROUP_METADATA)


def write_chunk(file: Path, block: np.ndarray, rows: int) -> None:
    """One chunk file: the rows, zeros up to `rows` (zarr v3 stores edge chunks padded to the full chunk shape, and
    so do we), then the CRC-32C of both. A failed write (disk full) names the file."""
    data = memoryview(block).cast("B")
    pad = bytes((rows - len(block)) * block[0].nbytes)
    crc = google_crc32c.extend(google_crc32c.value(data), pad) if pad else google_crc32c.value(data)
    try:
        with open(file, "wb") as f:
            f.write(data)
            f.write(pad)
            f.write(crc.to_bytes(CHECKSUM_BYTES, "little"))
    except OSError as exc:
        if exc.filename is None:
            exc.filename = str(file)
        raise


def array_chunks(zarr_root: Path, name: str, data: np.ndarray, chunk_rows: int, attributes: dict | None = None
                 ) -> list[tuple[Path, np.ndarray, int]]:
    """Create raw zarr v3 array `name` under the group at `zarr_root` for `data`, chunked `chunk_rows` along axis 0
    and whole along the others (its metadata, and the groups above it as needed), and return its chunks as
    (file, block, rows) for write_chunk, in order."""
    data = np.ascontiguousarray(data, data.dtype.newbyteorder("<"))
    rows = max(1, min(chunk_rows, data.shape[0] or 1))
    _ensure_groups(zarr_root, name)
    array_dir = Path(zarr_root) / name
    array_dir.mkdir()
    _write_json(array_dir / ZARR_JSON, array_metadata(data.shape, data.dtype, rows, attributes))
    tail = ["0"] * (data.ndim - 1)
    chunks = []
    for i, start in enumerate(range(0, data.shape[0], rows)):
        file = array_dir.joinpath("c", str(i), *tail)
        file.parent.mkdir(parents=True, exist_ok=True)
        chunks.append((file, data[start:start + rows], rows))
    return chunks


def write_array(zarr_root: Path, name: str, data: np.ndarray, chunk_rows: int, attributes: dict | None = None) -> None:
    """Write `data` as raw array `name` (array_chunks), its chunk files in turn."""
    for job in array_chunks(zarr_root, name, data, chunk_rows, attributes):
        write_chunk(*job)


class RowArray:
    """Read-only view of one zarr v3 array, sliced along axis 0: `a[i]`, `a[i:j]`, `len(a)`, `a.shape`, `a.dtype`.

    Raw little-endian chunks are memory-mapped one file per chunk; anything else falls back to zarr.
    """

    def __init__(self, path: Path):
        self.path = Path(path)
        meta = json.loads((self.path / "zarr.json").read_text())
        self.shape = tuple(meta["shape"])
        self.dtype = np.dtype(meta["data_type"]).newbyteorder("<")
        self.attrs = meta.get("attributes", {})
        self._chunk = tuple(meta["chunk_grid"]["configuration"]["chunk_shape"])
        encoding = meta["chunk_key_encoding"]
        sep = encoding.get("configuration", {}).get("separator", "/" if encoding["name"] == "default" else ".")
        self._prefix = "c" + sep if encoding["name"] == "default" else ""
        raw = _is_raw(meta["codecs"], self.dtype) and self._chunk[1:] == self.shape[1:]
        self.raw = raw
        self.checksummed = _has_checksum(meta["codecs"])
        self.chunk_nbytes = int(np.prod(self._chunk)) * self.dtype.itemsize
        self.chunk_file_bytes = self.chunk_nbytes + CHECKSUM_BYTES * self.checksummed
        if not raw:
            import zarr  # only for arrays re-encoded with compression (importing zarr costs ~0.4 s)
        self._zarr = None if raw else zarr.open_array(str(self.path), mode="r")
        tail = sep.join(["0"] * (len(self.shape) - 1))
        n_chunks = -(-self.shape[0] // self._chunk[0]) if self.shape else 0
        self._files = [str(self.path / (self._prefix + sep.join(filter(None, [str(i), tail])))) for i in range(n_chunks)]

    @property
    def chunk_files(self) -> list[str]:
        """Path of every chunk file, in row order (raw arrays store every one)."""
        return list(self._files)

    @property
    def chunk_rows(self) -> int:
        return self._chunk[0]

    def __len__(self) -> int:
        return self.shape[0]

    def _chunk_map(self, index: int) -> np.ndarray:
        return _map_chunk(self, index)

    def __getitem__(self, key) -> np.ndarray:
        if isinstance(key, (int, np.integer)):
            i = int(key) + (self.shape[0] if key < 0 else 0)
            if not 0 <= i < self.shape[0]:
                raise IndexError(f"{self.path}: row {key} outside 0..{self.shape[0] - 1}")
            if self._zarr is not None:
                return np.asarray(self._zarr[i])
            c, offset = divmod(i, self._chunk[0])
            return np.array(self._chunk_map(c)[offset])
        if not isinstance(key, slice) or key.step not in (None, 1):
            raise TypeError("RowArray supports an integer or a contiguous slice along axis 0")
        start, stop, _ = key.indices(self.shape[0])
        stop = max(start, stop)
        if self._zarr is not None:
            return np.asarray(self._zarr[start:stop])
        rows = self._chunk[0]
        out = np.empty((stop - start,) + self.shape[1:], self.dtype)
        pos = start
        while pos < stop:
            c, offset = divmod(pos, rows)
            n = min(rows - offset, stop - pos)
            out[pos - start: pos - start + n] = self._chunk_map(c)[offset: offset + n]
            pos += n
        return out

    def read(self) -> np.ndarray:
        return self[0: self.shape[0]]


def chunk_problems(array: RowArray, full: bool) -> list[tuple[str, str]]:
    """(chunk file, what is wrong) for every damaged chunk of a raw array: missing, of the wrong size, or with full,
    holding bytes whose CRC-32C differs from the one stored after them."""
    out = []
    buf = bytearray(array.chunk_file_bytes)
    for file in array.chunk_files:
        problem = chunk_size_problem(file, array.chunk_file_bytes)
        if problem is None and full and array.checksummed:
            with open(file, "rb") as f:
                f.readinto(buf)
            view = memoryview(buf)
            stored = int.from_bytes(view[-CHECKSUM_BYTES:], "little")
            if google_crc32c.value(view[:-CHECKSUM_BYTES]) != stored:
                problem = "chunk bytes do not match their CRC-32C checksum (corrupt)"
        if problem is not None:
            out.append((file, problem))
    return out


def array_names(zarr_root: Path) -> list[str]:
    """Paths (like 'events/t') of every array under a zarr v3 hierarchy on disk, sorted; temp names skipped."""
    names = []
    for meta in sorted(Path(zarr_root).rglob("zarr.json")):
        rel = meta.parent.relative_to(zarr_root)
        if any(part.startswith(".") for part in rel.parts):
            continue
        if json.loads(meta.read_text()).get("node_type") == "array":
            names.append(rel.as_posix())
    return names

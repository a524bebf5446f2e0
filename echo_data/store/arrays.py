"""zarr v3 arrays of a shard: created raw (no compression) and read back by memory-mapping their chunk files.

Raw chunks cost disk space but make a random frame or event-window read a memcpy, at the speed of a plain
memmap (bench/store.py); zarr's own per-call overhead is ~100x a 50 kB frame copy. Any zarr v3 reader
opens the arrays; arrays re-encoded with compression are still read, through zarr.
"""
from __future__ import annotations

import json
import os
from collections import OrderedDict
from pathlib import Path

import numpy as np
import zarr


# Each memory map holds a file descriptor: keep the most recently used ones, process-wide.
_MAX_OPEN_MAPS = 4096
_open_maps: OrderedDict[str, np.ndarray] = OrderedDict()


def _map_chunk(file: str, dtype: np.dtype, shape: tuple) -> np.ndarray:
    m = _open_maps.get(file)
    if m is not None:
        _open_maps.move_to_end(file)
        return m
    if os.path.exists(file):
        m = np.memmap(file, dtype=dtype, mode="r", shape=shape)
    else:  # chunk never written: all fill value
        m = np.zeros(shape, dtype)
    _open_maps[file] = m
    if len(_open_maps) > _MAX_OPEN_MAPS:
        _open_maps.popitem(last=False)
    return m


def _is_raw(codecs: list[dict], dtype: np.dtype) -> bool:
    """True when chunks are stored as plain little-endian bytes (the bytes codec alone)."""
    if len(codecs) != 1 or codecs[0]["name"] != "bytes":
        return False
    endian = codecs[0].get("configuration", {}).get("endian")
    return endian == "little" or (endian is None and dtype.itemsize == 1)


def create_array(group: zarr.Group, name: str, data: np.ndarray, chunk_rows: int, attributes: dict | None = None) -> None:
    """Write `data` as array `name` of `group`, chunked `chunk_rows` along axis 0 and whole along the others.

    zarr writes the metadata; the raw chunk files are written here directly (zarr v3 stores edge chunks padded to
    the full chunk shape, and so do we), several times faster than zarr's async write path.
    """
    data = np.ascontiguousarray(data, data.dtype.newbyteorder("<"))
    rows = max(1, min(chunk_rows, data.shape[0] or 1))
    chunks = (rows,) + tuple(data.shape[1:])
    group.create_array(
        name, shape=data.shape, dtype=data.dtype, chunks=chunks, compressors=None, filters=None,
        fill_value=0, attributes=attributes or {},
    )
    array_dir = _group_dir(group) / name
    tail = "/".join(["0"] * (data.ndim - 1))
    for i, start in enumerate(range(0, data.shape[0], rows)):
        block = data[start:start + rows]
        file = array_dir / "c" / "/".join(filter(None, [str(i), tail]))
        file.parent.mkdir(parents=True, exist_ok=True)
        with open(file, "wb") as f:
            f.write(memoryview(block).cast("B"))
            f.write(bytes((rows - len(block)) * block[0].nbytes))


def _group_dir(group: zarr.Group) -> Path:
    """The directory of a zarr group opened from a local path."""
    return Path(str(group.store.root)) / group.path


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
        self._zarr = None if raw else zarr.open_array(str(self.path), mode="r")
        tail = sep.join(["0"] * (len(self.shape) - 1))
        n_chunks = -(-self.shape[0] // self._chunk[0]) if self.shape else 0
        self._files = [str(self.path / (self._prefix + sep.join(filter(None, [str(i), tail])))) for i in range(n_chunks)]

    def __len__(self) -> int:
        return self.shape[0]

    def _chunk_map(self, index: int) -> np.ndarray:
        return _map_chunk(self._files[index], self.dtype, self._chunk)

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

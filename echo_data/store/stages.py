"""Stages that add arrays to finished shards (voxelize, cache-teacher): their records in dataset.json and atomic writes."""
from __future__ import annotations

import os
import shutil
import socket
from pathlib import Path

import numpy as np

from echo_data.store import layout
from echo_data.store.arrays import RowArray, write_array
from echo_data.store.errors import StageConflict
from echo_data.store.metadata import params_hash, read_dataset_json, write_dataset_json

STAGE_ATTR = "echo_stage"
HASH_ATTR = "echo_params_hash"


def begin_stage(root: Path | str, name: str, params: dict, arrays: dict[str, str], overwrite: bool = False) -> dict:
    """Record stage `name` with `params` in dataset.json and return the record.

    arrays maps each array the stage writes to the table its rows follow ('keysteps' or 'frames').
    An existing record with other params raises StageConflict, unless overwrite, which replaces it and deletes the
    stage's arrays from every shard.
    """
    root = Path(root)
    record = {"stage": name, "params": params, "params_hash": params_hash(params), "arrays": dict(arrays)}
    meta = read_dataset_json(root)
    old = meta["stages"].get(name)
    if old is not None and old["params_hash"] == record["params_hash"] and old["arrays"] == record["arrays"]:
        return old
    if old is not None and not overwrite:
        changed = sorted(k for k in set(old["params"]) | set(params) if old["params"].get(k) != params.get(k))
        raise StageConflict(root / layout.DATASET_JSON,
                            f"'{name}' was already run with other parameters ({', '.join(changed) or 'arrays'} differ)",
                            f"rerun with the same parameters to resume, or pass --overwrite to replace its arrays")
    if old is not None:
        for shard in sorted(layout.shards_dir(root).glob("shard-*")):
            for array in old["arrays"]:
                shutil.rmtree(shard / layout.ARRAYS_ZARR / array, ignore_errors=True)
    meta["stages"][name] = record
    write_dataset_json(root, meta)
    return record


def shard_has_stage(shard_path: Path, name: str, record: dict) -> bool:
    """True when every array of the stage is in the shard, written with the record's params."""
    for array in record["arrays"]:
        meta = Path(shard_path) / layout.ARRAYS_ZARR / array / "zarr.json"
        if not meta.is_file():
            return False
        attrs = RowArray(meta.parent).attrs
        if attrs.get(STAGE_ATTR) != name or attrs.get(HASH_ATTR) != record["params_hash"]:
            return False
    return True


def write_shard_array(shard_path: Path, array_name: str, data: np.ndarray, chunks: tuple[int, ...] | int,
                      record: dict) -> None:
    """Write `data` as arrays.zarr/<array_name> of a shard: built under a temp name, then renamed into place.

    chunks: rows per chunk along axis 0 (an int, or a tuple whose first entry is used; chunks span the other axes
    whole so readers can memory-map them). record: what begin_stage returned; it tags the array.
    """
    chunk_rows = chunks if isinstance(chunks, int) else int(chunks[0])
    zroot = Path(shard_path) / layout.ARRAYS_ZARR
    parent, _, leaf = array_name.rpartition("/")
    tmp_name = (parent + "/" if parent else "") + f".tmp-{leaf}-{socket.gethostname()}-{os.getpid()}"
    shutil.rmtree(zroot / tmp_name, ignore_errors=True)
    write_array(zroot, tmp_name, data, chunk_rows, {STAGE_ATTR: record["stage"], HASH_ATTR: record["params_hash"]})
    final = zroot / array_name
    shutil.rmtree(final, ignore_errors=True)
    os.rename(zroot / tmp_name, final)

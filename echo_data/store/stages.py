"""Stages that add arrays to finished shards (voxelize, cache-teacher): their records in dataset.json and atomic writes."""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from echo_data.store import layout
from echo_data.store.arrays import STAGE_ATTR, RowArray, write_array
from echo_data.store.claims import dataset_lock
from echo_data.store.errors import StageConflict, os_error
from echo_data.store.metadata import params_hash, read_dataset_json, write_dataset_json
from echo_data.store.tempnames import sweep_dataset_temps, sweep_dead_temps, temp_path

HASH_ATTR = "echo_params_hash"


def begin_stage(root: Path | str, name: str, params: dict, arrays: dict[str, str], overwrite: bool = False,
                array_types: dict[str, dict] | None = None) -> dict:
    """Record stage `name` with `params` in dataset.json and return the record.

    arrays maps each array the stage writes to the table its rows follow ('keysteps' or 'frames'); array_types
    gives, for any of them, {"dtype": "int8", "row_shape": [6, 128, 128]} (the shape after the row axis), which
    `echo-data validate` checks the stored arrays against. An existing record with other params raises
    StageConflict, unless overwrite, which replaces it and deletes the stage's arrays from every shard. The
    read-modify-write of dataset.json holds the dataset's lock, so stages started at once keep each other's records.
    """
    root = Path(root)
    record = {"stage": name, "params": params, "params_hash": params_hash(params), "arrays": dict(arrays)}
    if array_types:
        record["array_types"] = {k: {"dtype": str(np.dtype(v["dtype"])), "row_shape": [int(n) for n in v["row_shape"]]}
                                 for k, v in array_types.items()}
    read_dataset_json(root)  # a missing or foreign dataset is reported before the lock file is made
    sweep_dataset_temps(root)  # what killed runs left: dataset.json's, the stages' own (teacher/)
    try:
        with dataset_lock(root, "dataset"):
            meta = read_dataset_json(root)
            old = meta["stages"].get(name)
            if old is not None and old["params_hash"] == record["params_hash"] and old["arrays"] == record["arrays"]:
                if "array_types" in record and old.get("array_types") != record["array_types"]:
                    old = meta["stages"][name] = {**old, "array_types": record["array_types"]}
                    write_dataset_json(root, meta)
                return old
            if old is not None and not overwrite:
                changed = sorted(k for k in set(old["params"]) | set(params) if old["params"].get(k) != params.get(k))
                raise StageConflict(root / layout.DATASET_JSON,
                                    f"'{name}' was already run with other parameters ({', '.join(changed) or 'arrays'} differ)",
                                    f"rerun with the same parameters to resume, or pass --overwrite to replace its arrays")
            meta["stages"][name] = record
            write_dataset_json(root, meta)  # first: if it cannot be written, nothing is deleted
            if old is not None:
                for shard in layout.shard_dirs(root):
                    for array in old["arrays"]:
                        shutil.rmtree(shard / layout.ARRAYS_ZARR / array, ignore_errors=True)
    except OSError as exc:
        raise os_error(exc, root / layout.DATASET_JSON) from None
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
    whole so readers can memory-map them). record: what begin_stage returned; it tags the array. An array already
    there (other parameters, or one that a concurrent run just wrote) is replaced without a moment in which the
    array is missing.
    """
    chunk_rows = chunks if isinstance(chunks, int) else int(chunks[0])
    zroot = Path(shard_path) / layout.ARRAYS_ZARR
    final = zroot / array_name
    tmp = temp_path(final)
    sweep_dead_temps(final.parent)
    shutil.rmtree(tmp, ignore_errors=True)
    old = None
    try:
        write_array(zroot, tmp.relative_to(zroot).as_posix(), data, chunk_rows,
                    {STAGE_ATTR: record["stage"], HASH_ATTR: record["params_hash"]})
        if final.exists():
            old = temp_path(final.with_name(final.name + "-old"))
            os.rename(final, old)
        os.rename(tmp, final)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and not final.exists():  # put the array that was there back
            os.rename(old, final)
            old = None
        if isinstance(exc, OSError):
            raise os_error(exc, final) from None
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

"""dataset.json: format name and version, creation config, sensor sizes and stage records."""
from __future__ import annotations

import hashlib
import json
from functools import cache
from pathlib import Path

from echo_data.store.errors import DatasetError
from echo_data.store.layout import DATASET_JSON, FORMAT_NAME, FORMAT_VERSION
from echo_data.store.tempnames import replacing

DATASET_JSON_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "echo-dataset/v1/dataset.json",
    "title": "ECHO dataset description (format v1)",
    "type": "object",
    "required": ["format", "version", "config", "config_hash", "rgb_size", "event_size", "episodes_per_shard", "stages"],
    "properties": {
        "format": {"const": FORMAT_NAME},
        "version": {"type": "integer"},
        "config": {"type": "object", "description": "creation config: task, ev, sensor, sim, seeds, source"},
        "config_hash": {"type": "string", "description": "sha256 of the canonical JSON of config, first 16 hex"},
        "rgb_size": {"type": "array", "items": {"type": "integer", "minimum": 0}, "minItems": 2, "maxItems": 2,
                     "description": "[height, width] of rgb frames, pixels; [0, 0] in a dataset without RGB "
                                    "(frame_clock source 'rate')"},
        "event_size": {"type": "array", "items": {"type": "integer", "minimum": 1}, "minItems": 2, "maxItems": 2,
                       "description": "[height, width] of the event sensor, pixels"},
        "episodes_per_shard": {"type": "integer", "minimum": 1},
        "frame_clock": {
            "type": "object",
            "description": "where the frames (rows of steps.parquet) come from; absent: 'rgb'",
            "required": ["source"],
            "properties": {
                "source": {"enum": ["rgb", "rate"], "description": "rgb: one row per RGB image; rate: a clock "
                           "of rate_hz ticks from the episode's first event, for recordings without images"},
                "rate_hz": {"type": "number", "exclusiveMinimum": 0},
            },
            "if": {"properties": {"source": {"const": "rate"}}},
            "then": {"required": ["source", "rate_hz"]},
        },
        "stages": {
            "type": "object",
            "description": "one record per stage that added arrays to the shards",
            "additionalProperties": {
                "type": "object",
                "required": ["params", "params_hash", "arrays"],
                "properties": {
                    "params": {"type": "object"},
                    "params_hash": {"type": "string"},
                    "arrays": {"type": "object", "additionalProperties": {"enum": ["keysteps", "frames"]},
                               "description": "array path -> the table its rows follow"},
                    "array_types": {
                        "type": "object",
                        "description": "array path -> its dtype and its shape after the row axis (checked by validate)",
                        "additionalProperties": {
                            "type": "object", "required": ["dtype", "row_shape"],
                            "properties": {"dtype": {"type": "string"},
                                           "row_shape": {"type": "array", "items": {"type": "integer", "minimum": 0}}},
                        },
                    },
                },
            },
        },
    },
}


def params_hash(params: dict) -> str:
    """Short stable hash of a JSON-serialisable dict (key order does not matter)."""
    canonical = json.dumps(params, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(canonical.encode()).hexdigest()[:16]


def config_differences(old: dict, new: dict) -> list[tuple[str, str, str]]:
    """(dotted path like sensor.event.refractory_us, old value, new value as JSON) of every leaf that differs
    between two configs as they read back from JSON (a tuple equals the list it becomes)."""
    old, new = json.loads(json.dumps(old, default=str)), json.loads(json.dumps(new, default=str))
    out: list[tuple[str, str, str]] = []

    def walk(a, b, where: str) -> None:
        if isinstance(a, dict) and isinstance(b, dict):
            for key in sorted(set(a) | set(b)):
                walk(a.get(key), b.get(key), f"{where}.{key}" if where else key)
        elif a != b:
            out.append((where, json.dumps(a), json.dumps(b)))

    walk(old, new, "")
    return out


def atomic_write_text(path: Path, text: str) -> None:
    """Write via a temp file in the same directory and rename, so readers never see half a file."""
    with replacing(path) as tmp:
        tmp.write_text(text)


@cache
def _dataset_json_validator():
    """Built once: jsonschema.validate checks the schema itself and builds a validator on every call (~5 ms)."""
    import jsonschema

    return jsonschema.Draft202012Validator(DATASET_JSON_SCHEMA)


def read_dataset_json(root: Path) -> dict:
    """Parse and check root/dataset.json: JSON Schema, format name and version."""
    import jsonschema

    path = Path(root) / DATASET_JSON
    if Path(root).is_file():
        raise DatasetError(root, "is a file, not a dataset directory", "give the dataset's folder")
    if not Path(root).is_dir():
        raise DatasetError(root, "no such dataset directory", "check the path, or create it with `echo-data generate`")
    if not path.is_file():
        raise DatasetError(path, "missing", "not an ECHO dataset; create one with `echo-data generate` or `echo-data import-mcap`")
    try:
        meta = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(path, f"not valid JSON ({exc})", "restore it from the shards' shard.json or regenerate")
    if isinstance(meta, dict) and meta.get("format") == FORMAT_NAME and meta.get("version") != FORMAT_VERSION:
        raise DatasetError(path, f"format version {meta.get('version')!r}, this toolkit reads version {FORMAT_VERSION}",
                           "convert it or use the toolkit release that wrote it")
    error = jsonschema.exceptions.best_match(_dataset_json_validator().iter_errors(meta))
    if error is not None:
        where = "/".join(str(p) for p in error.absolute_path) or "top level"
        raise DatasetError(path, f"does not match the format v1 schema at {where}: {error.message}",
                           "see schemas/dataset.schema.json")
    return meta


def write_dataset_json(root: Path, meta: dict) -> None:
    atomic_write_text(Path(root) / DATASET_JSON, json.dumps(meta, indent=2, sort_keys=True) + "\n")


def new_dataset_meta(config: dict, rgb_size, event_size, episodes_per_shard: int, frame_clock: dict | None = None
                     ) -> dict:
    """frame_clock: None for RGB frames, or {"source": "rate", "rate_hz": r} for a dataset without RGB."""
    extra = {} if frame_clock is None else {"frame_clock": dict(frame_clock)}
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "config": config,
        "config_hash": params_hash(config),
        "rgb_size": [int(v) for v in rgb_size],
        "event_size": [int(v) for v in event_size],
        "episodes_per_shard": int(episodes_per_shard),
        "stages": {},
        **extra,
    }


def has_rgb(meta: dict) -> bool:
    """Whether the dataset's frames are RGB images (else ticks of a frame clock, and no rgb array is stored)."""
    return meta.get("frame_clock", {"source": "rgb"})["source"] == "rgb"

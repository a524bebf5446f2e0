"""A run directory and its run.json: what the run is, which datasets it read, and how a rerun continues it.

    run.json        kind, datasets (path relative to the run directory + fingerprint), train / held-out episodes,
                    model, data and train configs, and which prepared arrays the samples read
    heldout.json    the held-out report written at the end

Datasets are recorded by fingerprint (a hash of their creation config and episode list, not of where they lie), so
a run whose datasets moved is pointed at them again (`echo-eval run RUN --data DIR...`), and a resumed run accepts
its datasets at a new place but refuses other data.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from echo_data.api import EchoDataset
from echo_data.store.errors import DatasetError
from echo_model.config_dicts import from_dict, to_dict
from echo_model.training.config import RESUMABLE_CHANGES, TrainConfig

RUN_JSON = "run.json"
HELDOUT = "heldout.json"


def dataset_fingerprint(root: Path | str) -> str:
    """16 hex digits identifying a dataset's content: format version, creation config, and each episode's id,
    seed and frame, keystep and event counts. Stage outputs added later (voxels, teacher) do not change it."""
    ds = EchoDataset(root)
    columns = ["episode", "seed", "num_frames", "num_keysteps", "num_events"]
    identity = {"format": ds.meta.get("format"), "version": ds.meta.get("version"), "config": ds.meta.get("config"),
                "episodes": ds.episodes.select(columns).to_pydict()}
    return hashlib.sha256(json.dumps(identity, sort_keys=True, default=str).encode()).hexdigest()[:16]


def dataset_refs(roots: list[Path], out: Path) -> list[dict]:
    """[{"path": root relative to the run directory, "fingerprint": ...}] for run.json."""
    return [{"path": os.path.relpath(Path(r).resolve(), Path(out).resolve()), "fingerprint": dataset_fingerprint(r)}
            for r in roots]


def resolve_datasets(run: Path | str, record: dict, data: list[Path | str] | None = None) -> list[Path]:
    """The directories of a run's datasets, in its order: where run.json says (relative to the run), or, with
    `data`, the given directories matched by fingerprint. DatasetError names the dataset that cannot be found."""
    run, run_json = Path(run), Path(run) / RUN_JSON
    refs = record["datasets"]
    if data:
        found = {dataset_fingerprint(d): Path(d) for d in data}
        missing = [r["path"] for r in refs if r["fingerprint"] not in found]
        if missing:
            raise DatasetError(run_json, f"none of --data holds the run's dataset(s) {', '.join(missing)}",
                               "pass the moved copies of every dataset the run was trained on")
        return [found[r["fingerprint"]] for r in refs]
    roots = []
    for ref in refs:
        root = run / ref["path"]
        if not (root / "dataset.json").is_file():
            raise DatasetError(run_json, f"its dataset {ref['path']} is not at {root}",
                               "pass the datasets' new places with --data DIR (matched by fingerprint)")
        if dataset_fingerprint(root) != ref["fingerprint"]:
            raise DatasetError(root, "holds other data than the run was trained on (fingerprints differ)",
                               "pass the run's datasets with --data DIR")
        roots.append(root)
    return roots


def read_record(run: Path | str, kind: str, command: str) -> dict:
    """run.json of a run directory of `kind`; DatasetError naming the file otherwise."""
    path = Path(run) / RUN_JSON
    if not path.is_file():
        raise DatasetError(path, "missing: not a run directory", f"pass the --out directory of {command}")
    record = json.loads(path.read_text())
    if record.get("kind") != kind:
        raise DatasetError(path, f"is a {record.get('kind', 'unknown')} run, not {kind}",
                           f"pass the --out directory of {command}")
    return record


def run_identity(record: dict, model_config: type, ignore: tuple[str, ...] = ()) -> dict:
    """What makes two run.json records the same training: the datasets' fingerprints (not their paths), kind,
    episodes, model and data configs, and the train settings but those a resume may change and the `ignore`d ones
    (("seed",): the same recipe trained from another seed). The train section and the model section (its
    dataclass `model_config`) are read through their config classes, so a field added since the run was
    made counts as its default."""
    model = _with_defaults(model_config, record.get("model"))
    train = _with_defaults(TrainConfig, record.get("train", {}))
    return {"datasets": [d.get("fingerprint") for d in record.get("datasets", [])],
            **{k: record.get(k) for k in ("kind", "train_episodes", "heldout_episodes", "data")}, "model": model,
            "train": {k: v for k, v in train.items() if k not in (*RESUMABLE_CHANGES, *ignore)}}


def _with_defaults(cls: type, section: dict) -> dict:
    """`section` as `cls` reads it (missing fields at their defaults), as JSON gives it back; unchanged if `cls`
    cannot read it (a field since removed): then it differs from any new record, as it should."""
    try:
        return json.loads(json.dumps(to_dict(from_dict(cls, section))))
    except TypeError:
        return section


def _check_resumable(path: Path, old: dict, new: dict, model_config: type) -> None:
    """DatasetError naming what differs when a run is resumed with other settings or other data."""
    old, new = run_identity(old, model_config), run_identity(new, model_config)
    changed = [k for k in new if k != "train" and old[k] != new[k]]
    changed += [f"train.{k}" for k, v in new["train"].items() if old["train"].get(k) != v]
    if changed:
        raise DatasetError(path, f"the run was made with other settings ({', '.join(changed)} differ)",
                           "resume with the original flags and datasets, or pass another --out for a new run")


def prepare_run(out: Path, record: dict, resume: bool, model_config: type) -> None:
    """Create the run directory and write `record` as its run.json; a directory holding a run is continued only with
    `resume`, and only if `record` matches it (run_identity, with `model_config` the model's config class).
    Raises DatasetError naming the directory."""
    run_json = out / RUN_JSON
    if out.exists() and not out.is_dir():
        raise DatasetError(out, "is a file, not a run directory", "pass a directory to --out")
    if run_json.is_file():
        if not resume:
            raise DatasetError(out, "already holds a run", "pass --resume to continue it, or choose another --out")
        _check_resumable(run_json, json.loads(run_json.read_text()), record, model_config)
    elif out.exists() and any(out.iterdir()):
        raise DatasetError(out, f"is not empty and has no {RUN_JSON}, so it is not a run directory",
                           "choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    tmp = run_json.with_name(f".{RUN_JSON}.tmp-{os.getpid()}")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    os.replace(tmp, run_json)


def write_heldout(out: Path, report: dict) -> None:
    (out / HELDOUT).write_text(json.dumps(report, indent=2) + "\n")

"""The `cache-teacher` stage: DINOv3 features of every keystep frame, written into each shard as `teacher/features`.

`teacher/features` is (K, T, pca_dim) float16, T = (image_size / 16)^2 tokens in row-major grid order (16 x 16 x
256 with the paper's settings); row i belongs to row i of the shard's keysteps.parquet and is computed from the RGB
frame at that row's `frame` (keystep 0 is the episode's first frame). The PCA basis lives in DIR/teacher/pca.npz:
fitted on a seeded sample of the dataset's keystep frames, or copied byte for byte from `--pca FILE` so several
datasets share one basis. dataset.json records the model, layers, image size, basis hash and transformers
version; a rerun with the same ones resumes, other ones are refused unless overwrite.
"""
from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from echo_data.pipeline.sharing import Split, Tally, check_refused, shards_line, stage_shards
from echo_data.store import Dataset, DatasetError, Shard, StageConflict
from echo_data.store.claims import dataset_lock
from echo_data.store.layout import DATASET_JSON
from echo_data.store.stages import begin_stage, shard_has_stage, write_shard_array
from echo_data.store.tempnames import replacing
from echo_data.teacher import (FeatureExtractor, PcaBasis, Teacher, TeacherConfig, TeacherError, check_config,
                               feature_width, file_sha256, fit_basis, grid_size, load_basis, load_teacher)

STAGE_NAME = "teacher"
FEATURES_ARRAY = "teacher/features"
PCA_FILE = "teacher/pca.npz"  # relative to the dataset root
CHUNK_ROWS = 8  # keystep rows per chunk file: 1 MiB at 256 x 256 float16
PCA_HASH = "pca_sha256"


@dataclass(frozen=True)
class TeacherSummary:
    root: Path
    shards_written: int
    shards_skipped: int
    keysteps: int
    grid: int
    dim: int
    pca: str
    device: str
    seconds: float
    shards_elsewhere: int = 0
    split: Split = Split()

    def __str__(self) -> str:
        shards = shards_line(self.shards_written, self.shards_skipped, self.shards_elsewhere, self.split)
        return (f"teacher features for {self.keysteps} keysteps in {shards}, {self.grid}x{self.grid}x{self.dim} "
                f"float16, PCA {self.pca}, {self.seconds:.1f} s on {self.device} -> {self.root}")


def keystep_frames(shard: Shard) -> list[tuple[int, int]]:
    """(episode, frame) of every row of the shard's keysteps.parquet, in row order."""
    table = shard.keysteps
    return list(zip(table.column("episode").to_pylist(), table.column("frame").to_pylist()))


def read_frames(ds: Dataset, rows: list[tuple[int, int]]) -> np.ndarray:
    """(n, H, W, 3) uint8 RGB frames at (episode, frame), through the store's reader."""
    return np.stack([ds.episode(episode).frame(frame) for episode, frame in rows])


def stage_params(teacher: Teacher, config: TeacherConfig) -> dict:
    """Everything but the basis hash that determines the features, as it reads back from dataset.json."""
    model = teacher.describe()
    params = {
        "model": model["name"],
        "model_config": {k: model[k] for k in ("hidden_size", "num_layers", "num_heads", "num_register_tokens",
                                               "patch_size")},
        "transformers": model["transformers"],
        "normalization": model["normalization"],
        "layers": list(config.layers),
        "final_norm": "the model's final LayerNorm on every chosen layer",
        "image_size": config.image_size,
        "resize": "bilinear, antialiased, to image_size x image_size",
        "pca_dim": config.pca_dim,
        "pca_file": PCA_FILE,
        "layer_norm": {"eps": config.layer_norm_eps, "affine": False},
        "shifts": [list(s) for s in config.shifts],
        "shift_padding": "replicate",
        "order": "per shift: layers -> PCA -> LayerNorm; then mean over shifts",
    }
    return json.loads(json.dumps(params))


def _copy_basis(source: Path, target: Path) -> None:
    """Byte-for-byte copy via a temp file + rename, so the basis stays bit-identical and never half-written."""
    if target.exists() and os.path.samefile(source, target):
        return
    target.parent.mkdir(parents=True, exist_ok=True)
    with replacing(target) as tmp:
        shutil.copyfile(source, tmp)


def _pca_sample(ds: Dataset, config: TeacherConfig) -> list[tuple[int, int]]:
    """The keystep frames the basis is fitted on: up to pca_max_frames of them, drawn with pca_seed."""
    rows = [row for shard in ds.shards for row in keystep_frames(shard)]
    rng = np.random.default_rng(config.pca_seed)
    picked = np.sort(rng.choice(len(rows), min(config.pca_max_frames, len(rows)), replace=False))
    return [rows[i] for i in picked]


def _fit(ds: Dataset, teacher: Teacher, config: TeacherConfig, batch_size: int, progress: bool) -> tuple[PcaBasis, str]:
    sample = _pca_sample(ds, config)
    bar = tqdm(total=len(sample), desc="teacher PCA", unit="frame", disable=not progress)

    def batches():
        for i in range(0, len(sample), batch_size):
            rows = sample[i:i + batch_size]
            yield read_frames(ds, rows)
            bar.update(len(rows))

    with bar:
        basis = fit_basis(teacher, config, batches())
    tokens = len(sample) * min(config.pca_tokens_per_frame, grid_size(teacher, config) ** 2)
    return basis, f"fitted on {tokens} tokens of {len(sample)} keystep frames"


def _recorded_basis(ds: Dataset, base: dict, config: TeacherConfig, width: int) -> tuple[PcaBasis, str] | None:
    """The basis of an earlier run with the same parameters (to resume), None if there was none.
    Raises StageConflict if the earlier run used other parameters."""
    record = ds.stage_record(STAGE_NAME)
    if record is None:
        return None
    old = record["params"]
    changed = sorted(k for k in set(old) | set(base) if k != PCA_HASH and old.get(k) != base.get(k))
    if changed:
        raise StageConflict(ds.root / DATASET_JSON,
                            f"'{STAGE_NAME}' was already run with other parameters ({', '.join(changed)} differ)",
                            "rerun with the same parameters to resume, or pass --overwrite to replace its arrays")
    target = ds.root / PCA_FILE
    if not target.is_file() or file_sha256(target) != old.get(PCA_HASH):
        raise DatasetError(target, "missing, or not the basis dataset.json records for the cached features",
                           "pass the original basis with --pca, or --overwrite to refit and recompute every shard")
    return load_basis(target, width, config.pca_dim), f"reused {target}"


def cache_teacher(root: Path | str, weights: str | Path | None, config: TeacherConfig = TeacherConfig(),
                  pca_file: Path | str | None = None, device: str = "cpu", batch_size: int = 8,
                  overwrite: bool = False, progress: bool = True, split: Split = Split()) -> TeacherSummary:
    """Write `teacher/features` into every shard of the dataset at root (this machine's part of them under
    `split`) that lacks it; finished shards are skipped, and runs started at once share the shards.

    weights: a DINOv3 directory or hub id. pca_file: a basis to reuse instead of fitting one. batch_size: frames
    per forward pass (each pass runs all shifts of them, len(config.shifts) x batch_size images). The basis is
    chosen under the dataset's lock: of runs started at once (a SLURM array), the first fits it and the others
    reuse it. A shard that fails the quick integrity check is refused (the run ends with an error naming it).
    Raises DatasetError / StageConflict for the dataset or basis file, TeacherError for weights, layers, device.
    """
    started = time.perf_counter()
    if batch_size < 1:
        raise TeacherError("--batch-size", f"--batch-size must be >= 1, got {batch_size}")
    ds = Dataset(root)
    if not ds.has_rgb:
        raise DatasetError(ds.root, "the dataset has no RGB frames (an event-only import on a frame clock)",
                           "the teacher needs the wrist RGB: import the recording with its images")
    if not any(shard.keysteps.num_rows for shard in ds.shards):
        raise DatasetError(ds.root, "has no keystep frames", "write episodes first (echo-data generate / import-mcap)")
    teacher = load_teacher(weights, device)
    check_config(teacher, config)
    width = feature_width(teacher, config)
    base = stage_params(teacher, config)
    arrays = {FEATURES_ARRAY: "keysteps"}
    target = ds.root / PCA_FILE

    grid = grid_size(teacher, config)
    types = {FEATURES_ARRAY: {"dtype": "float16", "row_shape": [grid * grid, config.pca_dim]}}
    with dataset_lock(ds.root, "teacher-basis"):
        if pca_file is not None:
            basis = load_basis(Path(pca_file), width, config.pca_dim)
            record = begin_stage(ds.root, STAGE_NAME, {**base, PCA_HASH: file_sha256(pca_file)}, arrays, overwrite,
                                 types)
            _copy_basis(Path(pca_file), target)
            source = f"given {pca_file}"
        else:
            found = None if overwrite else _recorded_basis(Dataset(ds.root), base, config, width)
            if found is None:
                basis, source = _fit(ds, teacher, config, batch_size, progress)
                basis.save(target)
            else:
                basis, source = found
            record = begin_stage(ds.root, STAGE_NAME, {**base, PCA_HASH: file_sha256(target)}, arrays, overwrite,
                                 types)

    extractor = FeatureExtractor(teacher, config, basis)
    todo = [s for s in split.part(ds.shards) if not shard_has_stage(s.path, STAGE_NAME, record)]
    keysteps = written = 0
    tally = Tally()
    with tqdm(total=sum(s.keysteps.num_rows for s in todo), desc="teacher", unit="frame", disable=not progress) as bar:
        for shard in stage_shards(ds, STAGE_NAME, record, split, tally):
            rows = keystep_frames(shard)
            out = np.empty((len(rows), grid * grid, config.pca_dim), np.float16)
            for i in range(0, len(rows), batch_size):
                chunk = rows[i:i + batch_size]
                out[i:i + len(chunk)] = extractor(read_frames(ds, chunk))
                bar.update(len(chunk))
            write_shard_array(shard.path, FEATURES_ARRAY, out, CHUNK_ROWS, record)
            keysteps += len(rows)
            written += 1
    summary = TeacherSummary(ds.root, written, tally.done_before, keysteps, grid, config.pca_dim, source,
                             str(teacher.device), time.perf_counter() - started, tally.done_elsewhere, split)
    check_refused(tally, summary)
    return summary

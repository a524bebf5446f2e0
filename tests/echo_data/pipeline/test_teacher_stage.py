"""`cache-teacher` on synthetic datasets with a tiny random DINOv3 saved by `save_pretrained`."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import transformers
from typer.testing import CliRunner

from cli.data import app
from echo_data.pipeline.teacher_stage import FEATURES_ARRAY, PCA_FILE, STAGE_NAME, cache_teacher, keystep_frames
from echo_data.store import Dataset, DatasetError, StageConflict
from echo_data.store.synthetic import synthetic_dataset
from echo_data.store.validate import validate_dataset
from echo_data.teacher import FeatureExtractor, PcaBasis, TeacherConfig, file_sha256, load_basis, load_teacher
from echo_data.teacher.model import DEFAULTS_SOURCE
from echo_data.teacher.random_model import save_random_dinov3

CONFIG = TeacherConfig(layers=(1, 2, 3, 4))
KEYSTEPS = 3  # per episode; 3 episodes in 2 shards (2 + 1)


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    return save_random_dinov3(tmp_path_factory.mktemp("dinov3") / "tiny")


def make_dataset(root, seed=0):
    return synthetic_dataset(root, num_episodes=3, seed=seed, episodes_per_shard=2, num_frames=12, height=32,
                             width=32, num_keysteps=KEYSTEPS)


@pytest.fixture(scope="module")
def cached(tmp_path_factory, weights):
    """A dataset after one cache-teacher run (and its summary); copy it before changing it."""
    root = make_dataset(tmp_path_factory.mktemp("cached") / "ds")
    return root, cache_teacher(root, weights, CONFIG, progress=False)


@pytest.fixture
def dataset(tmp_path, cached):
    """A private copy of the cached dataset."""
    return Path(shutil.copytree(cached[0], tmp_path / "ds"))


def stored(root) -> list[np.ndarray]:
    return [shard.array(FEATURES_ARRAY).read() for shard in Dataset(root).shards]


def test_features_of_every_keystep_frame(cached, weights):
    dataset, summary = cached
    assert (summary.shards_written, summary.shards_skipped, summary.keysteps) == (2, 0, 3 * KEYSTEPS)
    assert validate_dataset(dataset) == []

    pca = dataset / PCA_FILE
    basis = load_basis(pca, 384, 256)
    np.testing.assert_allclose(basis.components @ basis.components.T, np.eye(256), atol=1e-5)
    with np.load(pca) as npz:
        assert npz["mean"].shape == (384,) and npz["components"].shape == (256, 384)

    params = json.loads((dataset / "dataset.json").read_text())["stages"][STAGE_NAME]["params"]
    assert params["model"] == str(weights.resolve()) and params["layers"] == [1, 2, 3, 4]
    assert params["image_size"] == 256 and params["transformers"] == transformers.__version__
    assert params["pca_sha256"] == file_sha256(pca) and params["pca_dim"] == 256
    assert params["normalization"]["source"] == DEFAULTS_SOURCE

    # reference: the frame at keysteps.frame of each row, read independently, through the same extractor
    extractor = FeatureExtractor(load_teacher(weights), CONFIG, basis)
    ds = Dataset(dataset)
    for shard, features in zip(ds.shards, stored(dataset)):
        rows = keystep_frames(shard)
        assert features.shape == (len(rows), 256, 256) and features.dtype == np.float16
        rgb = shard.array("rgb")
        episodes = shard.episodes
        starts = dict(zip(episodes.column("episode").to_pylist(), episodes.column("frame_start").to_pylist()))
        frames = np.stack([rgb[starts[e] + f] for e, f in rows])
        np.testing.assert_allclose(features.astype(np.float32), extractor(frames), atol=4e-3, rtol=2e-3)
        keystep = shard.keysteps.column("keystep").to_pylist()
        assert [f for (e, f), k in zip(rows, keystep) if k == 0] == [0] * len(starts)  # keystep 0 is frame 0
    ep = ds.episode(2)
    assert ep.stage_rows(FEATURES_ARRAY).shape == (KEYSTEPS, 256, 256)
    np.testing.assert_allclose(ep.stage_rows(FEATURES_ARRAY).astype(np.float32).mean(-1), 0, atol=2e-3)


def test_rerun_resumes_and_a_fresh_run_gives_the_same_bytes(dataset, weights, tmp_path):
    before = stored(dataset)
    shutil.rmtree(dataset / "shards" / "shard-00001" / "arrays.zarr" / "teacher" / "features")  # killed mid-run
    summary = cache_teacher(dataset, weights, CONFIG, progress=False)
    assert (summary.shards_written, summary.shards_skipped, summary.keysteps) == (1, 1, KEYSTEPS)
    assert summary.pca.startswith("reused")
    assert all(np.array_equal(a, b) for a, b in zip(before, stored(dataset)))
    assert validate_dataset(dataset) == []

    twin = make_dataset(tmp_path / "twin")
    cache_teacher(twin, weights, CONFIG, progress=False)
    assert (twin / PCA_FILE).read_bytes() == (dataset / PCA_FILE).read_bytes()
    assert all(np.array_equal(a, b) for a, b in zip(before, stored(twin)))


def test_other_model_or_parameters_are_refused_unless_overwrite(dataset, weights, tmp_path):
    other = save_random_dinov3(tmp_path / "other", seed=1)
    with pytest.raises(StageConflict, match=r"dataset.json: 'teacher' was already run .*model differ.*--overwrite"):
        cache_teacher(dataset, other, CONFIG, progress=False)
    with pytest.raises(StageConflict, match="layers, pca_dim differ"):
        cache_teacher(dataset, weights, TeacherConfig(layers=(2, 4), pca_dim=64), progress=False)

    summary = cache_teacher(dataset, weights, TeacherConfig(layers=(2, 4), pca_dim=64), overwrite=True, progress=False)
    assert summary.shards_written == 2 and summary.pca.startswith("fitted")
    assert [f.shape for f in stored(dataset)] == [(2 * KEYSTEPS, 256, 64), (KEYSTEPS, 256, 64)]
    assert load_basis(dataset / PCA_FILE, 192, 64).components.shape == (64, 192)
    assert validate_dataset(dataset) == []

    (dataset / PCA_FILE).unlink()
    with pytest.raises(DatasetError, match=r"pca.npz: missing, or not the basis dataset.json records.*--overwrite"):
        cache_teacher(dataset, weights, TeacherConfig(layers=(2, 4), pca_dim=64), progress=False)


def test_a_given_basis_is_reused_bit_identically(dataset, weights, tmp_path):
    shared = tmp_path / "shared-pca.npz"
    shutil.copyfile(dataset / PCA_FILE, shared)
    second = make_dataset(tmp_path / "second", seed=7)
    summary = cache_teacher(second, weights, CONFIG, pca_file=shared, progress=False)
    assert summary.pca == f"given {shared}"
    assert (second / PCA_FILE).read_bytes() == shared.read_bytes()
    record = json.loads((second / "dataset.json").read_text())["stages"][STAGE_NAME]["params"]
    assert record["pca_sha256"] == file_sha256(shared)
    assert validate_dataset(second) == []

    extractor = FeatureExtractor(load_teacher(weights), CONFIG, load_basis(shared, 384, 256))
    ds = Dataset(second)
    rows = keystep_frames(ds.shards[1])
    frames = np.stack([ds.episode(e).frame(f) for e, f in rows])
    np.testing.assert_allclose(stored(second)[1].astype(np.float32), extractor(frames), atol=4e-3, rtol=2e-3)

    # rerunning with the dataset's own copy resumes; any other basis is refused
    assert cache_teacher(second, weights, CONFIG, pca_file=second / PCA_FILE, progress=False).shards_written == 0
    q, _ = np.linalg.qr(np.random.default_rng(5).normal(size=(384, 256)))
    foreign = tmp_path / "foreign.npz"
    PcaBasis(np.zeros(384, np.float32), q.T.astype(np.float32), np.ones(256, np.float32)).save(foreign)
    with pytest.raises(StageConflict, match="pca_sha256 differ"):
        cache_teacher(second, weights, CONFIG, pca_file=foreign, progress=False)
    assert (second / PCA_FILE).read_bytes() == shared.read_bytes()
    with pytest.raises(DatasetError, match=r"pca.npz: basis is mean \(384,\), components \(256, 384\); .* need "
                                           r"mean \(288,\)"):
        cache_teacher(second, weights, TeacherConfig(layers=(1, 2, 3)), pca_file=shared, progress=False)


def error_lines(output: str) -> list[str]:
    return [line for line in output.splitlines() if line.startswith("error:")]


def test_cli(weights, tmp_path):
    dataset = synthetic_dataset(tmp_path / "cli", num_episodes=2, num_frames=8, height=32, width=32, num_keysteps=2)
    runner = CliRunner()
    result = runner.invoke(app, ["cache-teacher", str(dataset)])
    assert result.exit_code == 2 and "Traceback" not in result.output
    (line,) = error_lines(result.output)
    assert line.startswith("error: --weights: DINOv3 weights are needed") and "huggingface.co" in line

    result = runner.invoke(app, ["cache-teacher", str(dataset), "--weights", str(weights)])
    assert result.exit_code == 2
    assert error_lines(result.output) == [f"error: --layers: {weights.resolve()} has 4 layers, so layer(s) 6,12,18,24 "
                                          f"do not exist; valid layers: 1,2,3,4"]

    result = runner.invoke(app, ["cache-teacher", str(dataset), "--weights", str(weights), "--layers", "1,2,3,4",
                                 "--batch-size", "3"])
    assert result.exit_code == 0, result.output
    assert "teacher features for 4 keysteps in 2 shards (0 already done), 16x16x256 float16" in result.output

    result = runner.invoke(app, ["cache-teacher", str(dataset), "--weights", str(weights), "--layers", "1,2"])
    assert result.exit_code == 2 and "--pca-dim 256 exceeds the 192 features" in error_lines(result.output)[0]

    result = runner.invoke(app, ["cache-teacher", str(dataset), "--weights", str(weights), "--layers", "1,3",
                                 "--pca-dim", "64"])
    assert result.exit_code == 1 and "Traceback" not in result.output
    (line,) = error_lines(result.output)
    assert "dataset.json" in line and "--overwrite" in line

"""DINOv3 teacher features on a tiny random DINOv3ViTModel loaded through the real, offline loading path."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file
from transformers import Dinov2Config

from echo_data.store.errors import DatasetError
from echo_data.teacher import (FeatureExtractor, PcaBasis, TeacherConfig, TeacherError, file_sha256, fit_basis,
                               load_basis, load_teacher)
from echo_data.teacher.features import layer_tokens
from echo_data.teacher.layers import normed_layers, patch_tokens
from echo_data.teacher.model import DEFAULTS_SOURCE, DINOV3_MEAN, DINOV3_STD, Normalization
from echo_data.teacher.pca import CovarianceAccumulator
from echo_data.teacher.preprocess import pixel_values, shift
from echo_data.teacher.random_model import TINY, save_random_dinov3

LAYERS = (1, 2, 3, 4)
CONFIG = TeacherConfig(layers=LAYERS)


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    return save_random_dinov3(tmp_path_factory.mktemp("dinov3") / "tiny")


@pytest.fixture(scope="module")
def teacher(weights):
    mp = pytest.MonkeyPatch()
    mp.setenv("HF_HUB_OFFLINE", "1")  # loading a directory must not touch the network
    try:
        yield load_teacher(weights)
    finally:
        mp.undo()


@pytest.fixture(scope="module")
def images():
    return np.random.default_rng(0).integers(0, 256, (3, 64, 64, 3), dtype=np.uint8)


@pytest.fixture(scope="module")
def basis(teacher):
    frames = np.random.default_rng(1).integers(0, 256, (8, 64, 64, 3), dtype=np.uint8)
    return fit_basis(teacher, CONFIG, [frames[:4], frames[4:]])


def test_loads_the_saved_model_offline_with_default_normalization(teacher, weights):
    assert teacher.name == str(weights.resolve())
    assert (teacher.num_layers, teacher.hidden_size, teacher.num_prefix_tokens, teacher.patch_size) == (4, 96, 5, 16)
    assert not teacher.model.training
    n = teacher.normalization
    assert (n.mean, n.std, n.rescale, n.source) == (DINOV3_MEAN, DINOV3_STD, 1 / 255, DEFAULTS_SOURCE)
    assert teacher.describe()["normalization"]["source"] == DEFAULTS_SOURCE


def test_processor_config_sets_the_normalization(weights, tmp_path):
    model_dir = tmp_path / "with-processor"
    model_dir.mkdir()
    for f in weights.iterdir():
        (model_dir / f.name).write_bytes(f.read_bytes())
    (model_dir / "preprocessor_config.json").write_text(json.dumps(
        {"image_mean": [0.5, 0.25, 0.0], "image_std": [0.5, 0.25, 2.0], "rescale_factor": 1 / 255}))
    t = load_teacher(model_dir)
    assert t.normalization.source == "preprocessor_config.json"
    grey = np.full((1, 256, 256, 3), 51, np.uint8)  # 0.2 after rescaling
    px = pixel_values(grey, 256, t.normalization, t.device)
    expected = [(0.2 - 0.5) / 0.5, (0.2 - 0.25) / 0.25, (0.2 - 0.0) / 2.0]
    np.testing.assert_allclose(px[0, :, 10, 10].numpy(), expected, rtol=1e-6)


def test_bad_weights_are_refused_with_the_flag(tmp_path, weights):
    with pytest.raises(TeacherError, match="huggingface.co/facebook/dinov3") as e:
        load_teacher(None)
    assert e.value.flag == "--weights"
    with pytest.raises(TeacherError, match="no config.json"):
        load_teacher(tmp_path)
    with pytest.raises(TeacherError, match="no such directory"):
        load_teacher(tmp_path / "missing")
    Dinov2Config(hidden_size=32, num_hidden_layers=2, num_attention_heads=2).save_pretrained(tmp_path / "v2")
    with pytest.raises(TeacherError, match="is a 'dinov2' model, not DINOv3 ViT"):
        load_teacher(tmp_path / "v2")
    (tmp_path / "v2" / "config.json").write_text("{not json")
    with pytest.raises(TeacherError, match="could not read a DINOv3 config from the directory"):
        load_teacher(tmp_path / "v2")
    partial = tmp_path / "partial"
    partial.mkdir()
    (partial / "config.json").write_bytes((weights / "config.json").read_bytes())
    with pytest.raises(TeacherError, match="could not load the weights"):
        load_teacher(partial)
    tensors = load_file(weights / "model.safetensors")
    del tensors["norm.weight"]
    save_file(tensors, partial / "model.safetensors", metadata={"format": "pt"})
    with pytest.raises(TeacherError, match=r"lacks 1 weights \(e.g. norm.weight\)"):
        load_teacher(partial)


def test_layers_the_model_lacks_are_refused_with_the_valid_ones(teacher):
    with pytest.raises(TeacherError, match=r"valid layers: 1,2,3,4$") as e:
        FeatureExtractor(teacher, TeacherConfig(), PcaBasis(np.zeros(4 * 96, np.float32),
                                                           np.zeros((256, 4 * 96), np.float32), np.zeros(256)))
    assert e.value.flag == "--layers" and "6,12,18,24" in e.value.message
    with pytest.raises(TeacherError, match="exceeds the 192 features") as e:
        fit_basis(teacher, TeacherConfig(layers=(1, 2)), [])
    assert e.value.flag == "--pca-dim"


def _manual_layers(model, px):
    """Reference: run the blocks one by one and apply the final norm to each output."""
    h = model.embeddings(px)
    pos = model.rotary_emb(px)
    out = []
    for block in model.model.layer:
        h = block(h, position_embeddings=pos)
        out.append(model.norm(h))
    return out


@torch.inference_mode()
def test_every_layer_gets_the_final_norm_once_under_both_transformers_behaviours(teacher, images):
    model = teacher.model
    px = pixel_values(images, 256, teacher.normalization, teacher.device)
    reference = _manual_layers(model, px)
    out = model(pixel_values=px, output_hidden_states=True)
    assert len(out.hidden_states) == 5
    # transformers 4.56 handed back the final-normed output as the last entry, later versions the raw one.
    old_style = out.hidden_states[:-1] + (out.last_hidden_state,)
    new_style = tuple(h for h in out.hidden_states[:-1]) + (out.hidden_states[-1].clone(),)
    without_embedding = out.hidden_states[1:]
    for hs in (old_style, new_style, without_embedding):
        got = normed_layers(hs, out.last_hidden_state, model.norm, 4, LAYERS)
        for g, r in zip(got, reference):
            torch.testing.assert_close(g, r, rtol=1e-5, atol=1e-5)
    tokens = patch_tokens(model, px, (4, 2), teacher.num_prefix_tokens)
    expected = torch.cat([reference[3][:, 5:], reference[1][:, 5:]], dim=-1)
    assert tokens.shape == (3, 256, 192)
    torch.testing.assert_close(tokens, expected, rtol=1e-5, atol=1e-5)


def test_shift_moves_the_image_by_one_pixel_with_replicated_edges():
    x = torch.arange(2 * 3 * 5 * 5, dtype=torch.float32).reshape(2, 3, 5, 5)
    down = shift(x, 1, 0)
    assert torch.equal(down[..., 1:, :], x[..., :-1, :]) and torch.equal(down[..., 0, :], x[..., 0, :])
    right = shift(x, 0, 1)
    assert torch.equal(right[..., :, 1:], x[..., :, :-1]) and torch.equal(right[..., :, 0], x[..., :, 0])
    both = shift(x, 1, 1)
    assert torch.equal(both[..., 1:, 1:], x[..., :-1, :-1]) and both[0, 0, 0, 0] == x[0, 0, 0, 0]
    assert shift(x, 0, 0) is x


def test_resize_to_the_model_resolution():
    images = np.random.default_rng(2).integers(0, 256, (2, 64, 48, 3), dtype=np.uint8)
    norm = Normalization(DINOV3_MEAN, DINOV3_STD, 1 / 255, "test")
    px = pixel_values(images, 256, norm, torch.device("cpu"))
    assert px.shape == (2, 3, 256, 256) and px.dtype == torch.float32
    flat = np.full((1, 64, 64, 3), 200, np.uint8)
    out = pixel_values(flat, 256, norm, torch.device("cpu"))[0]
    np.testing.assert_allclose(out.mean(dim=(1, 2)).numpy(), (200 / 255 - np.array(DINOV3_MEAN)) / DINOV3_STD,
                               rtol=1e-5)
    assert float(out.std(dim=(1, 2)).max()) < 1e-5


def test_features_shape_and_layer_norm_of_each_shifted_run(teacher, basis, images):
    extractor = FeatureExtractor(teacher, CONFIG, basis)
    runs = extractor.shifted(images).numpy()
    assert runs.shape == (4, 3, 256, 256)
    np.testing.assert_allclose(runs.mean(-1), 0, atol=1e-5)
    np.testing.assert_allclose(runs.var(-1), 1, atol=1e-3)
    features = extractor(images)
    assert features.shape == (3, 256, 256) and features.dtype == np.float32
    np.testing.assert_allclose(features.mean(-1), 0, atol=1e-5)
    assert features.var(-1).max() <= 1 + 1e-4


def test_shift_average_equals_the_mean_of_the_four_shifted_runs(teacher, basis, images):
    combined = FeatureExtractor(teacher, CONFIG, basis)(images)
    runs = [FeatureExtractor(teacher, TeacherConfig(layers=LAYERS, shifts=(s,)), basis)(images)
            for s in ((0, 0), (0, 1), (1, 0), (1, 1))]
    np.testing.assert_allclose(combined, np.mean(runs, axis=0), rtol=1e-4, atol=1e-5)
    assert np.abs(runs[0] - runs[3]).max() > 1e-2  # the shifts see different inputs


def test_pca_matches_numpy_svd_and_is_orthonormal():
    rng = np.random.default_rng(3)
    data = (rng.normal(size=(3000, 40)) @ rng.normal(size=(40, 40)) + rng.normal(size=40) * 5).astype(np.float32)
    acc = CovarianceAccumulator(40, torch.device("cpu"))
    for part in np.array_split(data, 3):
        acc.add(torch.from_numpy(part))
    basis = acc.basis(10)
    assert basis.mean.dtype == basis.components.dtype == np.float32
    np.testing.assert_allclose(basis.components @ basis.components.T, np.eye(10), atol=1e-5)
    centred = data.astype(np.float64) - data.mean(0, dtype=np.float64)
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    np.testing.assert_allclose(basis.mean, data.mean(0, dtype=np.float64), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(basis.explained_variance, s[:10] ** 2 / (len(data) - 1), rtol=1e-5)
    np.testing.assert_allclose(np.abs(basis.components), np.abs(vt[:10]), atol=1e-4)
    # sign convention: each component's largest-magnitude entry is positive
    assert all(c[np.argmax(np.abs(c))] > 0 for c in basis.components)
    one_batch = CovarianceAccumulator(40, torch.device("cpu"))
    one_batch.add(torch.from_numpy(data))
    np.testing.assert_allclose(one_batch.basis(10).components, basis.components, atol=1e-5)
    projected = basis.project(torch.from_numpy(data)).numpy()
    np.testing.assert_allclose(projected.var(0, ddof=1), basis.explained_variance, rtol=1e-3)


def test_fitted_basis_is_orthonormal_and_round_trips_bit_identically(basis, tmp_path):
    assert basis.components.shape == (256, 384) and basis.mean.shape == (384,)
    np.testing.assert_allclose(basis.components @ basis.components.T, np.eye(256), atol=1e-5)
    a, b = tmp_path / "a.npz", tmp_path / "sub" / "b.npz"
    basis.save(a)
    basis.save(b)
    assert a.read_bytes() == b.read_bytes() and file_sha256(a) == file_sha256(b)
    loaded = load_basis(a, 384, 256)
    assert np.array_equal(loaded.mean, basis.mean) and np.array_equal(loaded.components, basis.components)
    with np.load(a) as npz:
        assert npz["components"].dtype == np.float32 and npz["mean"].shape == (384,)
    with pytest.raises(DatasetError, match=r"a\.npz: basis is mean \(384,\), components \(256, 384\)"):
        load_basis(a, 192, 256)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(DatasetError, match="junk.npz: not a readable .npz"):
        load_basis(tmp_path / "junk.npz", 384, 256)


def test_same_inputs_same_bytes(teacher, basis, images, tmp_path):
    frames = np.random.default_rng(1).integers(0, 256, (8, 64, 64, 3), dtype=np.uint8)
    again = fit_basis(teacher, CONFIG, [frames[:4], frames[4:]])
    basis.save(tmp_path / "1.npz")
    again.save(tmp_path / "2.npz")
    assert (tmp_path / "1.npz").read_bytes() == (tmp_path / "2.npz").read_bytes()
    extractor = FeatureExtractor(teacher, CONFIG, basis)
    assert np.array_equal(extractor(images), extractor(images))
    other_seed = fit_basis(teacher, TeacherConfig(layers=LAYERS, pca_seed=1), [frames[:4], frames[4:]])
    assert not np.array_equal(other_seed.mean, basis.mean)


def test_layer_tokens_runs_every_shift_in_one_batch(teacher, images):
    both = layer_tokens(teacher, CONFIG, images, ((0, 0), (1, 1)))
    assert both.shape == (2, 3, 256, 384)
    alone = layer_tokens(teacher, CONFIG, images, ((1, 1),))[0]
    torch.testing.assert_close(both[1], alone, rtol=1e-4, atol=1e-4)
    assert TINY["hidden_size"] * len(LAYERS) == both.shape[-1]

"""The trainers read the prepared shards: stored keystep voxels give the very samples (and losses) that voxelizing
on the fly gives, and run.json says which source each dataset's volumes came from."""
from __future__ import annotations

import json
import shutil

import pytest
import torch

from echo_data.api import EchoEpisode
from echo_data.loader import EpisodeSelection
from echo_data.pipeline.voxelize_stage import voxelize_dataset
from echo_model.policy.samples import PolicySamples
from echo_model.policy.trainer import train_policy
from echo_model.pretrain.samples import PretrainSamples
from echo_model.pretrain.trainer import pretrain
from echo_model.recipes import policy_config, recipe
from echo_model.training.config import TrainConfig
from tests.dataset_factories import make_dataset

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TRAIN = TrainConfig(steps=4, batch_size=2, lr=1e-3, warmup_steps=2, workers=0, threads=1, holdout=0.0)


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """The same dataset twice: without and with the voxelize stage."""
    base = tmp_path_factory.mktemp("prepared")
    bare = make_dataset(base / "bare", num_episodes=2, seed=3)
    staged = base / "staged"
    shutil.copytree(bare, staged)
    voxelize_dataset(staged, progress=False)
    return bare, staged



def test_policy_samples_from_stored_voxels_equal_computed_ones(pair, monkeypatch):
    bare, staged = pair
    for mode, dense in (("keystep", False), ("keystep", True), ("chunk", False)):
        config = policy_config("tiny", "full", mode, dense_keysteps=dense)
        a = PolicySamples(EpisodeSelection.all([bare]), config, shuffle=False)
        b = PolicySamples(EpisodeSelection.all([staged]), config, shuffle=False)
        assert len(a) == len(b)
        for p in range(len(a)):
            x, y = a[p], b[p]
            for key in x:
                assert torch.equal(x[key], y[key]), (mode, dense, p, key)
    config = policy_config("tiny", "full")
    staged_samples = PolicySamples(EpisodeSelection.all([staged]), config, shuffle=False)
    assert staged_samples.prepared() == [{"voxels": "stored at keystep segments", "teacher": "unused"}]
    computed = []
    real_volume = EchoEpisode.volume
    monkeypatch.setattr(EchoEpisode, "volume", lambda self, *a, **k: computed.append(a) or real_volume(self, *a, **k))
    for p in range(len(staged_samples)):  # keystep samples: both windows are keystep segments, none is computed
        staged_samples[p]
    assert computed == []


def test_pretrain_samples_read_stored_anchors(pair):
    bare, staged = pair
    a = PretrainSamples(EpisodeSelection.all([bare]), seed=4)
    b = PretrainSamples(EpisodeSelection.all([staged]), seed=4)
    for p in range(12):
        x, y = a[p], b[p]
        for key in x:
            assert torch.equal(x[key], y[key]), (p, key)
    assert a.prepared() == [{"teacher": "stored", "voxels": "computed"}]
    assert b.prepared() == [{"teacher": "stored", "voxels": "stored (delta = 1 anchors)"}]


def test_runs_record_the_source_and_lose_nothing(pair, tmp_path):
    bare, staged = pair
    losses = {}
    for name, root in (("bare", bare), ("staged", staged)):
        enc = tmp_path / f"enc-{name}"
        pretrain([root], enc, recipe("pretrain", "tiny").model, TRAIN, device="cpu", progress=False)
        pol = tmp_path / f"pol-{name}"
        train_policy([root], pol, policy_config("tiny", "full"), TRAIN, encoder_run=enc, device="cpu", progress=False)
        losses[name] = [[json.loads(ln)["loss"] for ln in (run / "metrics.jsonl").read_text().splitlines()]
                        for run in (enc, pol)]
        losses[name + " prepared"] = [json.loads((run / "run.json").read_text())["prepared"] for run in (enc, pol)]
    assert losses["bare"] == losses["staged"]
    assert losses["bare prepared"] == [[{"teacher": "stored", "voxels": "computed"}],
                                       [{"voxels": "computed", "teacher": "unused"}]]
    assert losses["staged prepared"] == [[{"teacher": "stored", "voxels": "stored (delta = 1 anchors)"}],
                                         [{"voxels": "stored at keystep segments", "teacher": "unused"}]]

"""The losses of the first 10 steps of pretraining and of policy training (tiny presets, seed 0, a 4-episode
synthetic dataset with stand-in teacher features, one torch thread), pinned: a refactoring that changes what the
models compute, or which samples they see, fails here. The pretraining values are those the code gave before the
training engine was rebuilt (the rebuild reproduced 50 steps of both trainers bit for bit on the machine it was
pinned on); the policy's were taken after it, with the 10-step encoder below. Only the first 10 steps are pinned:
the CPU's kernels round differently from one processor to another (6e-8 relative at step 1, 1e-6 by step 15 and
3% by step 50 on another CPU), and training amplifies that; a changed sample or model moves the very first losses
by percent.
"""
from __future__ import annotations

import json

import pytest

from echo_model.policy.trainer import run_config, train_policy
from echo_model.pretrain.trainer import pretrain
from echo_model.recipes import recipe
from echo_model.training.config import TrainConfig
from tests.dataset_factories import make_dataset

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TRAIN = TrainConfig(steps=10, batch_size=2, lr=1e-3, warmup_steps=10, workers=0, threads=1, holdout=0.0,
                    checkpoint_every=10)

PRETRAIN_LOSSES = [
    0.9401840567588806, 0.9204988479614258, 0.8317195177078247, 0.70432448387146, 0.5812052488327026,
    0.6800685524940491, 0.6235218644142151, 0.5959710478782654, 0.6503583788871765, 0.6532175540924072,
]

POLICY_LOSSES = [
    1.0486522912979126, 1.100417971611023, 0.9418826699256897, 0.853611171245575, 0.84100341796875,
    1.16875422000885, 0.7910801768302917, 1.3019835948944092, 1.0253839492797852, 0.9007779359817505,
]


def logged_losses(run) -> list[float]:
    return [json.loads(line)["loss"] for line in (run / "metrics.jsonl").read_text().splitlines()]


def test_ten_steps_of_pretraining_then_the_policy_reproduce_the_pinned_losses(tmp_path):
    root = make_dataset(tmp_path / "ds", num_episodes=4, seed=5)
    pretrain([root], tmp_path / "enc", recipe("pretrain", "tiny").model, TRAIN, device="cpu", progress=False)
    assert logged_losses(tmp_path / "enc") == pytest.approx(PRETRAIN_LOSSES, rel=1e-5, abs=1e-6)
    config = run_config("tiny", "full", "keystep", tmp_path / "enc")
    train_policy([root], tmp_path / "policy", config, TRAIN, encoder_run=tmp_path / "enc", device="cpu",
                 progress=False)
    assert logged_losses(tmp_path / "policy") == pytest.approx(POLICY_LOSSES, rel=1e-4, abs=1e-6)

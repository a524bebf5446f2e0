"""The models decide which of their parameters get weight decay (`optimizer_groups`), and the trainers' AdamW
(`training.loop.adamw`) applies it: weight matrices decay, biases, norm gains and learned position tables do not."""
from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from echo_model.policy.config import VARIANTS
from echo_model.policy.model import EchoPolicy
from echo_model.pretrain.model import EchoPretrainModel
from echo_model.recipes import policy_config, recipe
from echo_model.training.config import TrainConfig
from echo_model.training.loop import adamw

def tiny_models():
    """(label, model, the names of its position tables) for every policy variant and both pretraining variants."""
    for name, variant in VARIANTS.items():
        tables = {"image.pos", "language_pos", "action_pos"} | ({"encoder.pos"} if variant.events else set()) | (
            {"foresight_queries.pos"} if variant.foresight != "none" else set())
        yield f"policy {name}", EchoPolicy(policy_config("tiny", name)), tables
    for variant, tables in (("warp+synthesis", {"encoder.pos", "synthesis.pos"}), ("warp", {"encoder.pos"})):
        model = EchoPretrainModel(replace(recipe("pretrain", "tiny").model, variant=variant))
        yield f"pretrain {variant}", model, tables


@pytest.mark.parametrize("model, tables", [m[1:] for m in tiny_models()], ids=[m[0] for m in tiny_models()])
def test_groups_hold_every_trainable_parameter_once_and_keep_tables_and_vectors_undecayed(model, tables):
    names = {id(p): n for n, p in model.named_parameters()}
    decay, keep = model.optimizer_groups(0.05)
    assert (decay["weight_decay"], keep["weight_decay"]) == (0.05, 0.0)
    grouped = [names[id(p)] for p in decay["params"] + keep["params"]]
    assert sorted(grouped) == sorted(n for n, p in model.named_parameters() if p.requires_grad)
    assert len(set(grouped)) == len(grouped)
    assert all(p.ndim >= 2 for p in decay["params"])
    assert {names[id(p)] for p in keep["params"] if p.ndim >= 2} == tables


def test_adamw_with_zero_gradients_shrinks_only_the_decayed_parameters_by_lr_times_decay():
    model = EchoPolicy(policy_config("tiny", "full"))
    config = TrainConfig(lr=0.1, weight_decay=0.05)
    optimizer = adamw(model, config)
    decayed = {id(p) for p in optimizer.param_groups[0]["params"]}
    before = {n: p.detach().clone() for n, p in model.named_parameters()}
    for p in model.parameters():
        p.grad = torch.zeros_like(p) if p.requires_grad else None
    optimizer.step()
    for n, p in model.named_parameters():
        factor = 1 - config.lr * config.weight_decay if id(p) in decayed else 1.0
        torch.testing.assert_close(p.detach(), before[n] * factor, rtol=1e-6, atol=0, msg=n)
    assert len(decayed) > 0 and not torch.equal(model.action_out.weight, before["action_out.weight"])
    assert torch.equal(model.action_pos, before["action_pos"])

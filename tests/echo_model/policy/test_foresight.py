"""Event foresight: target pooling 8x8 -> 4x4, the masked stop-gradient MSE, the queries, the loss in the policy."""
from dataclasses import replace

import pytest
import torch

from echo_model.policy.foresight import ForesightQueries, foresight_loss, pool_targets
from echo_model.policy.model import EchoPolicy
from tests.echo_model.policy.test_model import random_batch, small_config

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_pool_targets_averages_2x2_blocks_row_major():
    grid = 8
    yy, xx = torch.meshgrid(torch.arange(grid, dtype=torch.float32), torch.arange(grid, dtype=torch.float32),
                            indexing="ij")
    tokens = torch.stack([xx.flatten(), yy.flatten(), (xx * yy).flatten()], dim=-1)[None]  # (1, 64, 3)
    pooled = pool_targets(tokens, grid, 4)
    assert pooled.shape == (1, 16, 3)
    for i in range(4):
        for j in range(4):
            x, y = pooled[0, 4 * i + j, :2].tolist()
            assert (x, y) == (2 * j + 0.5, 2 * i + 0.5)
            block = [(2 * i + a) * (2 * j + b) for a in (0, 1) for b in (0, 1)]
            assert pooled[0, 4 * i + j, 2].item() == pytest.approx(sum(block) / 4)
    with pytest.raises(ValueError, match="cannot pool"):
        pool_targets(torch.zeros(1, 60, 3), 8, 4)


def test_loss_masks_missing_windows_and_stops_gradients():
    torch.manual_seed(0)
    pred = torch.randn(3, 16, 8, requires_grad=True)
    target = torch.randn(3, 16, 8, requires_grad=True)
    valid = torch.tensor([True, False, True])
    loss = foresight_loss(pred, target, valid)
    manual = ((pred[0] - target[0]) ** 2).mean() / 2 + ((pred[2] - target[2]) ** 2).mean() / 2
    torch.testing.assert_close(loss, manual)
    loss.backward()
    assert target.grad is None  # stop-gradient on the target
    assert not pred.grad[1].any() and pred.grad[0].abs().sum() > 0  # the invalid sample gets no gradient
    assert foresight_loss(pred, target, torch.zeros(3, dtype=torch.bool)).item() == 0.0


def test_queries_are_shared_by_every_sample():
    queries = ForesightQueries(16, 12)
    out = queries(5)
    assert out.shape == (5, 16, 12) and torch.equal(out[0], out[4])
    torch.testing.assert_close(out[0], queries.query + queries.pos + queries.type_embedding)


@pytest.mark.parametrize("variant", ["full", "foresight-in-expert"])
def test_policy_target_is_the_frozen_encoder_pooled_and_invalid_windows_are_ignored(variant):
    torch.manual_seed(1)
    config = small_config(variant)
    model = EchoPolicy(config)
    batch = random_batch(config)
    torch.manual_seed(2)
    _, terms = model.compute_loss(batch)
    changed = dict(batch, future_events=batch["future_events"].clone())
    changed["future_events"][1] = 1.0  # sample 1 has no future window
    torch.manual_seed(2)
    _, same = model.compute_loss(changed)
    assert same["foresight"] == terms["foresight"]
    changed["future_events"][0] = 1.0  # a valid sample's window changes the target
    torch.manual_seed(2)
    _, other = model.compute_loss(changed)
    assert other["foresight"] != terms["foresight"]
    # no gradient reaches the frozen copy, the trained encoder gets one from the foresight term
    torch.manual_seed(2)
    loss, _ = model.compute_loss(batch)
    loss.backward()
    assert all(p.grad is None for p in model.foresight_target.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.encoder.parameters())


def test_foresight_weight_scales_its_term():
    torch.manual_seed(3)
    config = small_config("full")
    batch = random_batch(config)
    losses = []
    for weight in (0.0, 2.0):
        torch.manual_seed(3)
        model = EchoPolicy(replace(config, foresight=replace(config.foresight, weight=weight)))
        torch.manual_seed(4)
        loss, terms = model.compute_loss(batch, step=10**6)
        losses.append((loss.item(), terms["action"].item(), terms["foresight"].item()))
    (l0, a0, f0), (l2, a2, f2) = losses
    assert a0 == pytest.approx(a2) and f0 == pytest.approx(f2)
    assert l0 == pytest.approx(a0) and l2 == pytest.approx(a2 + 2.0 * f2)

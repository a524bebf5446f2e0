"""Pretraining heads and loss terms on hand-made cases, gradient flow, and overfitting one batch."""
from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch
import torch.nn.functional as F

from echo_model.recipes import recipe
from echo_model.pretrain.model import (VAR_EPS, EchoPretrainModel, active_token_mask, backward_warp, mdc_loss, motion_weights, reconstruction_loss, to_teacher_grid, variance_loss)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def smooth_features(batch: int, seed: int) -> torch.Tensor:
    """(B, 256, 256) spatially smooth, per-token LayerNormed features, like a ViT teacher's."""
    g = torch.Generator().manual_seed(seed)
    coarse = torch.randn(batch, 256, 4, 4, generator=g)
    u = F.interpolate(coarse, size=16, mode="bicubic", align_corners=False).flatten(2).transpose(1, 2)
    return F.layer_norm(u, (256,))


DIRECTIONS = torch.tensor([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])  # (dx, dy) teacher cells


def translation_batch() -> dict[str, torch.Tensor]:
    """Four samples, each a one-cell shift of smooth features in its own direction, with an event volume of
    an edge sweeping that way (ON at the new position, OFF at the old one, one step per bin)."""
    b = len(DIRECTIONS)
    u = smooth_features(b, 0)
    u_next = backward_warp(u, DIRECTIONS[:, None, :].expand(b, 256, 2), 16)
    v = torch.zeros(b, 6, 64, 64)
    for i, (dx, dy) in enumerate(DIRECTIONS.tolist()):
        for j in range(6):
            new, old = 20 + 4 * j, 16 + 4 * j
            if dx:
                new, old = (new, old) if dx > 0 else (63 - new, 63 - old)
                v[i, j, :, new], v[i, j, :, old] = 1.0, -1.0
            else:
                new, old = (new, old) if dy > 0 else (63 - new, 63 - old)
                v[i, j, new, :], v[i, j, old, :] = 1.0, -1.0
    return {"u_t": u, "u_next": u_next, "v_anc": v, "v_pos": v.clone(), "v_rev": -v.flip(1)}


# ------------------------------------------------------------------------------------------ grids


def test_event_tokens_replicate_onto_2x2_teacher_blocks():
    tokens = torch.arange(64, dtype=torch.float32).view(1, 64, 1).expand(2, 64, 3)
    grid = to_teacher_grid(tokens, 8, 16).view(2, 16, 16, 3)
    for y in range(16):
        for x in range(16):
            assert torch.all(grid[:, y, x] == (y // 2) * 8 + x // 2)


def test_zero_displacement_warp_is_the_identity():
    u = torch.randn(2, 256, 5)
    assert torch.allclose(backward_warp(u, torch.zeros(2, 256, 2), 16), u, atol=1e-6)


def test_integer_displacement_reads_the_neighbour_with_border_padding():
    u = torch.randn(1, 256, 4)
    grid = u.view(1, 16, 16, 4)
    right = backward_warp(u, torch.tensor([1.0, 0.0]).expand(1, 256, 2), 16).view(1, 16, 16, 4)
    assert torch.allclose(right[:, :, :15], grid[:, :, 1:], atol=1e-5)
    assert torch.allclose(right[:, :, 15], grid[:, :, 15], atol=1e-5)  # border: the last column repeats
    down = backward_warp(u, torch.tensor([0.0, 1.0]).expand(1, 256, 2), 16).view(1, 16, 16, 4)
    assert torch.allclose(down[:, :15], grid[:, 1:], atol=1e-5)


def test_half_cell_displacement_interpolates_bilinearly():
    u = torch.randn(1, 256, 3)
    grid = u.view(1, 16, 16, 3)
    half = backward_warp(u, torch.tensor([0.5, 0.0]).expand(1, 256, 2), 16).view(1, 16, 16, 3)
    assert torch.allclose(half[:, :, :15], 0.5 * (grid[:, :, :15] + grid[:, :, 1:]), atol=1e-5)


# ------------------------------------------------------------------------------------------ losses


def test_identical_features_give_zero_reconstruction_loss():
    u = torch.randn(3, 256, 256)
    w = motion_weights(u, u + torch.randn_like(u), 1e-6)
    assert reconstruction_loss(u, u.clone(), w, 0.1).item() == 0.0
    # copy prediction of an unchanged frame: the motion weights are all zero too
    assert torch.all(motion_weights(u, u, 1e-6) == 0)


def test_motion_weights_are_distance_over_mean_distance_and_detached():
    u_from = torch.zeros(2, 4, 3, requires_grad=True)
    u_to = torch.zeros(2, 4, 3)
    u_to[0, :, 0] = torch.tensor([1.0, 2.0, 3.0, 2.0])  # distances 1, 2, 3, 2 -> mean 2
    u_to[1, 1] = torch.tensor([3.0, 4.0, 0.0])  # distances 0, 5, 0, 0 -> mean 1.25
    w = motion_weights(u_from, u_to, 0.0)
    assert torch.allclose(w[0], torch.tensor([0.5, 1.0, 1.5, 1.0]))
    assert torch.allclose(w[1], torch.tensor([0.0, 4.0, 0.0, 0.0]))
    assert torch.allclose(w.mean(dim=1), torch.ones(2))
    assert not w.requires_grad


def test_reconstruction_loss_is_weighted_smooth_l1_with_beta_0_1():
    target = torch.zeros(1, 2, 2)
    pred = torch.tensor([[[0.05, 0.0], [1.0, -1.0]]])  # quadratic zone, and linear zone
    weights = torch.tensor([[2.0, 0.5]])
    # SmoothL1_beta(x) = 0.5 x^2 / beta for |x| < beta, else |x| - beta / 2; mean over the 2 channels
    token0 = (0.5 * 0.05 ** 2 / 0.1 + 0.0) / 2
    token1 = ((1.0 - 0.05) + (1.0 - 0.05)) / 2
    expected = (2.0 * token0 + 0.5 * token1) / 2  # mean over the 2 tokens
    assert reconstruction_loss(pred, target, weights, 0.1).item() == pytest.approx(expected, rel=1e-6)


def test_variance_floor():
    tau = 0.5
    same = torch.ones(4, 64, 8)  # collapsed: std 0 everywhere
    assert variance_loss(same, tau).item() == pytest.approx(tau - math.sqrt(VAR_EPS), rel=1e-6)
    a = 0.2
    pair = torch.stack([torch.full((64, 8), a), torch.full((64, 8), -a)])  # unbiased std = a * sqrt(2)
    assert variance_loss(pair, tau).item() == pytest.approx(tau - math.sqrt(2 * a * a + VAR_EPS), rel=1e-5)
    spread = torch.stack([torch.full((64, 8), 1.0), torch.full((64, 8), -1.0)])  # std > tau: no penalty
    assert variance_loss(spread, tau).item() == 0.0


def test_active_tokens_are_the_most_changed_event_cells():
    u_from = torch.zeros(2, 256, 4)
    u_to = torch.zeros(2, 256, 4)
    grid = u_to.view(2, 16, 16, 4)
    grid[0, 5, 9] = 1.0  # teacher cell (5, 9) -> event token (2, 4), max-pooled from its 2x2 block
    grid[1, 0, 0], grid[1, 15, 15] = 2.0, 1.0
    mask = active_token_mask(u_from, u_to, 16, 8, 0.1)
    assert mask.shape == (2, 64) and mask.dtype == torch.bool
    assert mask.sum(dim=1).tolist() == [7, 7]  # ceil(10% of 64)
    assert mask[0, 2 * 8 + 4] and mask[1, 0] and mask[1, 63]


def test_mdc_gives_the_margin_when_reversed_equals_anchor():
    e = torch.randn(3, 64, 16)
    mask = torch.zeros(3, 64, dtype=torch.bool)
    mask[:, :7] = True
    assert mdc_loss(e, e.clone(), e.clone(), mask, 0.2).item() == pytest.approx(0.2, abs=1e-6)


def test_mdc_is_zero_when_the_reversed_view_points_away_and_ignores_inactive_tokens():
    e = torch.randn(2, 64, 16)
    rev = -e
    rev[:, 10:] = e[:, 10:]  # inactive tokens where reversed == anchor: must not count
    mask = torch.zeros(2, 64, dtype=torch.bool)
    mask[:, :10] = True
    assert mdc_loss(e, 2.0 * e, rev, mask, 0.2).item() == pytest.approx(0.0, abs=1e-6)  # scale-invariant (l2 norm)
    # cos(anc, pos) = 0, cos(anc, rev) = 0: hinge = m
    pos = torch.zeros_like(e)
    pos[..., 0], e2 = 1.0, torch.zeros_like(e)
    e2[..., 1] = 1.0
    assert mdc_loss(e2, pos, pos.roll(1, -1).roll(1, -1), mask, 0.3).item() == pytest.approx(0.3, abs=1e-6)


# ------------------------------------------------------------------------------------------ model


def test_untrained_warp_is_the_copy_baseline():
    torch.manual_seed(0)
    model = EchoPretrainModel(recipe("pretrain", "tiny").model)
    batch = translation_batch()
    with torch.no_grad():
        e_anc, _, _ = model.encode_views(batch)
        pred = model.predict(e_anc, batch["u_t"])
    assert torch.allclose(pred.warped, batch["u_t"], atol=1e-6)
    assert pred.alpha.shape == (4, 256, 1) and torch.all((pred.alpha > 0) & (pred.alpha < 1))
    assert torch.allclose(pred.u_hat, pred.alpha * pred.warped + (1 - pred.alpha) * pred.synthesized)


def test_total_loss_is_equation_14():
    torch.manual_seed(0)
    config = recipe("pretrain", "tiny").model
    config = replace(config, loss=replace(config.loss, lambda_var=2.5, lambda_mdc=0.7))
    model = EchoPretrainModel(config)
    loss, terms = model.compute_loss(translation_batch())
    expected = terms["rec"] + terms["rec_rev"] + 2.5 * terms["var"] + 0.7 * terms["mdc"]
    assert loss.item() == pytest.approx(expected.item(), rel=1e-6)


def test_reversed_branch_is_the_forward_branch_with_frames_and_volumes_swapped():
    torch.manual_seed(0)
    model = EchoPretrainModel(recipe("pretrain", "tiny").model).eval()
    batch = translation_batch()
    swapped = {**batch, "u_t": batch["u_next"], "u_next": batch["u_t"], "v_anc": batch["v_rev"],
               "v_rev": batch["v_anc"]}
    with torch.no_grad():
        a, b = model.loss_terms(batch), model.loss_terms(swapped)
    assert a["rec"].item() == pytest.approx(b["rec_rev"].item(), rel=1e-5)
    assert a["rec_rev"].item() == pytest.approx(b["rec"].item(), rel=1e-5)


@pytest.mark.parametrize("variant", ["warp+synthesis", "warp"])
def test_gradients_reach_the_encoder_from_every_term(variant):
    torch.manual_seed(0)
    model = EchoPretrainModel(replace(recipe("pretrain", "tiny").model, variant=variant))
    # Start the warp head off zero so its path to the encoder is open (zero-initialised it passes no gradient).
    torch.nn.init.normal_(model.warp.net[-1].weight, std=0.1)
    batch = translation_batch()
    batch["v_pos"] = batch["v_anc"] + 0.5 * torch.randn_like(batch["v_anc"])  # a view that differs from the anchor
    stem = model.encoder.stem[0].down.weight  # the first layer the volume meets
    for name, term in model.loss_terms(batch).items():
        assert term.item() > 0, f"{name} is already zero: it cannot show gradient flow"
        (grad,) = torch.autograd.grad(term, [stem], retain_graph=True)
        assert float(grad.norm()) > 0, f"no gradient from {name} reaches the encoder's stem"


def test_tiny_model_overfits_one_batch_and_learns_the_motion():
    torch.manual_seed(0)
    model = EchoPretrainModel(recipe("pretrain", "tiny").model)
    batch = translation_batch()
    optimizer = torch.optim.AdamW(model.parameters(), lr=3e-3)
    first = None
    for _ in range(25):
        loss, _ = model.compute_loss(batch)
        first = loss.item() if first is None else first
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    final, _ = model.compute_loss(batch)
    assert final.item() < first / 5, (first, final.item())
    with torch.no_grad():
        e_anc, _, _ = model.encode_views(batch)
        events = to_teacher_grid(e_anc, 8, 16)
        displacement = model.warp(events).mean(dim=1)  # (4, 2) mean over tokens
    # the warp head recovers each sample's shift direction from its events
    assert torch.all((displacement * DIRECTIONS).sum(-1) > 0.5), displacement

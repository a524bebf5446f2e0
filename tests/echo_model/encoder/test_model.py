"""The event encoder: shapes, parameter counts against the architecture's formula, grid order, input checks."""
from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from echo_model.encoder.config import EncoderConfig
from echo_model.recipes import recipe
from echo_model.encoder.model import EventEncoder, count_parameters


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def expected_parameters(c: EncoderConfig) -> int:
    """The parameter count the documented architecture implies, written out term by term."""
    total, c_in = 0, c.in_channels
    for c_out in c.stem_channels:
        total += 9 * c_in * c_out + c_out  # stride-2 conv
        total += 2 * (9 * c_out * c_out + c_out)  # residual block: two 3x3 convs
        total += 2 * 2 * c_out  # two GroupNorms
        c_in = c_out
    d = c.dim
    hidden = int(d * c.mlp_ratio)
    total += c_in * d + d  # 1x1 projection to tokens
    total += c.num_tokens * d  # position embeddings
    block = 2 * 2 * d + (3 * d * d + 3 * d) + (d * d + d) + (d * hidden + hidden) + (hidden * d + d)
    return total + c.depth * block + 2 * d  # blocks + final LayerNorm


@pytest.mark.parametrize("preset", ["tiny", "paper"])
def test_parameter_count_matches_the_architecture(preset):
    config = recipe("pretrain", preset).model.encoder
    n = count_parameters(EventEncoder(config))
    print(f"{preset} encoder: {n:,} parameters")
    assert n == expected_parameters(config)


def test_paper_preset_is_about_60m_parameters_at_d1024_with_64_tokens():
    config = recipe("pretrain", "paper").model.encoder
    assert (config.dim, config.num_tokens, config.grid, config.in_channels) == (1024, 64, 8, 6)
    assert 55e6 <= expected_parameters(config) <= 65e6


def test_tiny_preset_is_small():
    assert count_parameters(EventEncoder(recipe("pretrain", "tiny").model.encoder)) < 500_000


@pytest.mark.parametrize("size", [(64, 64), (128, 128), (64, 128), (96, 160)])
def test_tiny_output_is_64_tokens_for_any_valid_resolution(size):
    torch.manual_seed(0)
    enc = EventEncoder(recipe("pretrain", "tiny").model.encoder)
    out = enc(torch.randn(3, 6, *size))
    assert out.shape == (3, 64, 64)
    assert torch.isfinite(out).all()


def test_paper_output_shape():
    torch.manual_seed(0)
    enc = EventEncoder(recipe("pretrain", "paper").model.encoder).eval()
    with torch.no_grad():
        out = enc(torch.randn(1, 6, 64, 64))
    assert out.shape == (1, 64, 1024)
    # the final LayerNorm: every token has mean 0 and unit variance over its channels
    assert out.mean(-1).abs().max() < 1e-4
    assert (out.var(-1, unbiased=False) - 1).abs().max() < 1e-3


def test_tokens_are_row_major_on_the_8x8_grid():
    """Without attention, raising the volume inside grid cell (r, c) moves token r * 8 + c the most.

    GroupNorm statistics spread a little of every change over the whole map, and random weights skew the
    receptive field, so the most-moved token is required to be within one cell and exact for most cells.
    """
    torch.manual_seed(0)
    enc = EventEncoder(replace(recipe("pretrain", "tiny").model.encoder, depth=0)).eval()
    base = torch.randn(1, 6, 128, 128).clamp(-1, 1)
    bumped = base.repeat(64, 1, 1, 1)
    for r in range(8):
        for c in range(8):
            bumped[8 * r + c, :, 16 * r + 4: 16 * r + 12, 16 * c + 4: 16 * c + 12] += 3.0  # 16x16 px per cell
    with torch.no_grad():
        change = (enc(bumped) - enc(base)).norm(dim=-1)  # (64 bumps, 64 tokens)
    moved = change.argmax(dim=1)
    cell = torch.arange(64)
    assert torch.maximum((moved // 8 - cell // 8).abs(), (moved % 8 - cell % 8).abs()).max() <= 1
    assert (moved == cell).sum() >= 48


def test_samples_do_not_interact_within_a_batch():
    torch.manual_seed(0)
    enc = EventEncoder(recipe("pretrain", "tiny").model.encoder).eval()
    x = torch.randn(4, 6, 64, 64)
    with torch.no_grad():
        assert torch.allclose(enc(x)[1:2], enc(x[1:2]), atol=1e-5)


@pytest.mark.parametrize("shape, words", [
    ((2, 5, 64, 64), "(B, 6, H, W)"),
    ((2, 6, 60, 64), "multiples of the stem stride 8"),
    ((2, 6, 32, 64), "at least 64"),
    ((6, 64, 64), "(B, 6, H, W)"),
])
def test_unfit_volumes_are_refused_with_the_rule(shape, words):
    enc = EventEncoder(recipe("pretrain", "tiny").model.encoder)
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")):
        enc(torch.zeros(shape))

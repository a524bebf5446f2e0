"""Hidden states of chosen DINOv3 blocks, each passed through the model's final LayerNorm exactly once.

`hidden_states` of DINOv3ViTModel holds the patch embedding then the output of every block (N + 1 entries).
transformers 4.56 replaced the last entry with the final-normed `last_hidden_state`; later versions keep the raw
block output there. Which one a run got is detected from the output itself (the last entry is the very tensor, or an
equal one, as `last_hidden_state`), so the norm is applied to every layer exactly once under both behaviours.
"""
from __future__ import annotations

import torch
from torch import nn


def normed_layers(hidden_states: tuple[torch.Tensor, ...], last_hidden_state: torch.Tensor, norm: nn.Module,
                  num_layers: int, layers: tuple[int, ...]) -> list[torch.Tensor]:
    """The (B, N, D) output of each 1-based block in `layers`, final norm applied, in the order given."""
    if len(hidden_states) == num_layers + 1:
        offset = 0  # entry 0 is the patch embedding
    elif len(hidden_states) == num_layers:
        offset = -1
    else:
        raise RuntimeError(f"DINOv3 returned {len(hidden_states)} hidden states for {num_layers} layers")
    last = hidden_states[-1]
    last_is_normed = last is last_hidden_state or torch.equal(last, last_hidden_state)
    out = []
    for layer in layers:
        h = hidden_states[layer + offset]
        out.append(h if layer == num_layers and last_is_normed else norm(h))
    return out


def patch_tokens(model: nn.Module, pixels: torch.Tensor, layers: tuple[int, ...],
                 num_prefix_tokens: int) -> torch.Tensor:
    """(B, 3, S, S) normalized pixels -> (B, T, len(layers) * D) float32: the normed layers concatenated along the
    channels, CLS and register tokens dropped; T = (S / patch)^2 tokens in row-major grid order."""
    out = model(pixel_values=pixels, output_hidden_states=True)
    hs = normed_layers(out.hidden_states, out.last_hidden_state, model.norm, model.config.num_hidden_layers, layers)
    return torch.cat([h[:, num_prefix_tokens:, :] for h in hs], dim=-1).float()

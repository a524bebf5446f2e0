"""Off-camera trajectory memory: quantization, visiting order, the K and M limits, padding, context tokens."""
import numpy as np
import pytest
import torch

from echo_model.policy.context import ContextBlock, TrajectoryMemory, context_slots, quantize
from echo_model.policy.config import ContextConfig

pytestmark = pytest.mark.usefixtures("one_torch_thread")

DELTA = 0.025


def test_quantize_rounds_relative_to_the_origin():
    origin = np.array([0.5, -0.1, 1.0])
    positions = origin + np.array([[0.0, 0.0, 0.0], [0.0124, -0.0126, 0.03751], [-0.1, 0.26, -0.049]])
    cells = quantize(positions, origin, DELTA)
    assert cells.dtype == np.int64
    assert cells.tolist() == [[0, 0, 0], [0, -1, 2], [-4, 10, -2]]
    # exact halves (a binary cell size keeps them exact) go away from zero; np.round would give 0, 0, 2
    halves = quantize(np.array([[0.25, -0.25, 1.25]]), np.zeros(3), 0.5)
    assert halves.tolist() == [[1, -1, 3]]


def test_cells_keep_first_visit_order_without_repeats():
    config = ContextConfig(cell_size_m=DELTA, max_cells=64, slots=16)
    steps = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 0, 0), (1, 0, 0), (2, 0, 0), (1, 1, 0), (0, 0, -1)]
    p0 = np.array([0.4, 0.0, 1.1])
    # several samples per cell, jittered well inside it
    rng = np.random.default_rng(0)
    positions = np.concatenate([p0 + DELTA * (np.array(c) + rng.uniform(-0.4, 0.4, (3, 3))) for c in steps])
    positions[0] = p0  # the origin is the first position itself
    memory = TrajectoryMemory(config)
    memory.update(positions)
    assert memory.cells.tolist() == [[0, 0, 0], [1, 0, 0], [1, 1, 0], [2, 0, 0], [0, 0, -1]]
    centres, mask = memory.slots()
    assert centres.shape == (16, 3) and centres.dtype == np.float32 and mask.tolist() == [True] * 5 + [False] * 11
    np.testing.assert_allclose(centres[:5], p0 + DELTA * memory.cells, atol=1e-6)
    assert not centres[5:].any()  # unused slots are zero


def test_k_and_m_limits():
    config = ContextConfig(cell_size_m=DELTA, max_cells=64, slots=16)
    p0 = np.array([0.0, 0.0, 1.0])
    line = p0 + DELTA * np.arange(100)[:, None] * np.array([1.0, 0.0, 0.0])  # 100 distinct cells along x
    memory = TrajectoryMemory(config)
    memory.update(line)
    assert len(memory.cells) == 64 and memory.cells[:, 0].tolist() == list(range(64))
    memory.update(p0 - DELTA * np.array([[0.0, 5.0, 0.0]]))  # a new cell after the buffer is full is not kept
    assert len(memory.cells) == 64
    centres, mask = memory.slots()
    assert mask.all() and np.allclose(centres[:, 0], DELTA * np.arange(16))  # the first M, origin first


def test_incremental_updates_equal_one_update():
    config = ContextConfig(cell_size_m=DELTA, max_cells=8, slots=4)
    rng = np.random.default_rng(1)
    path = np.cumsum(rng.normal(0, 0.02, (200, 3)), axis=0) + np.array([0.5, 0.0, 1.0])
    whole = TrajectoryMemory(config)
    whole.update(path)
    pieces = TrajectoryMemory(config)
    for chunk in np.array_split(path, 37):
        pieces.update(chunk)
    assert np.array_equal(whole.cells, pieces.cells) and len(whole.cells) == 8
    for a, b in zip(whole.slots(), context_slots(path, config)):
        assert np.array_equal(a, b)


def test_empty_and_bad_inputs():
    centres, mask = TrajectoryMemory(ContextConfig()).slots()
    assert centres.shape == (16, 3) and not mask.any() and not centres.any()
    with pytest.raises(ValueError, match=r"\(T, 3\)"):
        TrajectoryMemory().update(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="slots"):
        ContextConfig(max_cells=8, slots=16)


def test_context_tokens_are_psi_plus_shared_event_term_and_zero_when_unused():
    torch.manual_seed(0)
    block = ContextBlock(width=8, event_dim=5)
    centres = torch.randn(2, 4, 3)
    mask = torch.tensor([[True, True, False, False], [True, False, False, False]])
    summary = torch.randn(2, 5)
    tokens = block(centres, mask, summary)
    expected = (block.psi(centres) + block.event_proj(summary)[:, None]) * mask[..., None]
    torch.testing.assert_close(tokens, expected)
    assert not tokens[~mask].any()
    # the event term is the same for every slot: token differences are psi differences alone
    torch.testing.assert_close(tokens[0, 0] - tokens[0, 1], block.psi(centres[0, 0]) - block.psi(centres[0, 1]))
    without = ContextBlock(width=8, event_dim=None)
    torch.testing.assert_close(without(centres, mask, None), without.psi(centres) * mask[..., None])

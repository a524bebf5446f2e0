"""Off-camera context (hindsight, paper Sec. IV-C): a bounded memory of the cells the gripper visited.

    c_tau = round((p_tau - p_0) / delta) in Z^3          p_0: the episode's first eef position, delta = 0.025 m
    memory = first K = 64 unique cells in visiting order (origin cell first)
    slots  = the first M = 16 of them, cell centres q_c = p_0 + delta c; unused slots zero and masked
    m_c    = psi(q_c) + W_e mean_n(E_t)_n                 psi a two-layer MLP, the event term shared by all slots

Rounding is half away from zero (np.round's half-to-even would put symmetric positions in asymmetric cells).
The numpy side (`TrajectoryMemory`, `context_slots`) builds the slots from eef positions, identically for training
samples and closed-loop rollouts; the torch side (`ContextBlock`) turns slots into prefix tokens.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

from echo_model.policy.config import ContextConfig


def quantize(positions: np.ndarray, origin: np.ndarray, cell_size_m: float) -> np.ndarray:
    """(T, 3) eef positions (m) -> (T, 3) int64 cells round((p - origin) / delta), halves away from zero."""
    scaled = (np.asarray(positions, np.float64) - np.asarray(origin, np.float64)) / cell_size_m
    return (np.sign(scaled) * np.floor(np.abs(scaled) + 0.5)).astype(np.int64)


class TrajectoryMemory:
    """The first `max_cells` unique cells an end effector visits, in visiting order.

    `update(positions)` takes positions in time order, any number per call (the first call's first position is
    p_0); feeding a trajectory in pieces gives the same memory as feeding it at once.
    """

    def __init__(self, config: ContextConfig = ContextConfig()):
        self.config = config
        self.origin: np.ndarray | None = None
        self._cells: list[tuple[int, int, int]] = []
        self._seen: set[tuple[int, int, int]] = set()

    def update(self, positions: np.ndarray) -> None:
        positions = np.atleast_2d(np.asarray(positions, np.float64))
        if positions.shape[-1] != 3:
            raise ValueError(f"eef positions must be (T, 3) metres, got shape {positions.shape}")
        if len(positions) == 0 or len(self._cells) >= self.config.max_cells:
            return
        if self.origin is None:
            self.origin = positions[0].copy()
        for cell in map(tuple, quantize(positions, self.origin, self.config.cell_size_m).tolist()):
            if cell not in self._seen:
                self._seen.add(cell)
                self._cells.append(cell)
                if len(self._cells) == self.config.max_cells:
                    return

    @property
    def cells(self) -> np.ndarray:
        """(n, 3) int64 cells in visiting order, n <= max_cells."""
        return np.asarray(self._cells, np.int64).reshape(-1, 3)

    def slots(self) -> tuple[np.ndarray, np.ndarray]:
        """The first M cells as centres q_c = p_0 + delta c: ((M, 3) float32 m, zero where unused; (M,) bool)."""
        m = self.config.slots
        centres = np.zeros((m, 3), np.float32)
        mask = np.zeros(m, bool)
        cells = self.cells[:m]
        if len(cells):
            centres[: len(cells)] = self.origin + self.config.cell_size_m * cells
            mask[: len(cells)] = True
        return centres, mask


def context_slots(positions: np.ndarray, config: ContextConfig = ContextConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Slots of the trajectory `positions` (T, 3), p_0 = positions[0]: ((M, 3) float32 cell centres, (M,) bool)."""
    memory = TrajectoryMemory(config)
    memory.update(positions)
    return memory.slots()


class ContextBlock(nn.Module):
    """Slots -> context tokens m_c = psi(q_c) + W_e e_bar (B, M, width); masked slots are zero.

    centres (B, M, 3) m, mask (B, M) bool, event_summary (B, D_enc) = mean of E_t over its tokens, or None for the
    variant without event context.
    """

    def __init__(self, width: int, event_dim: int | None):
        super().__init__()
        self.psi = nn.Sequential(nn.Linear(3, width), nn.GELU(), nn.Linear(width, width))
        self.event_proj = nn.Linear(event_dim, width) if event_dim is not None else None  # W_e

    def forward(self, centres: torch.Tensor, mask: torch.Tensor, event_summary: torch.Tensor | None) -> torch.Tensor:
        tokens = self.psi(centres)
        if self.event_proj is not None:
            tokens = tokens + self.event_proj(event_summary)[:, None, :]
        return tokens * mask[..., None].to(tokens.dtype)

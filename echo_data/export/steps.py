"""An episode's steps table as numpy arrays, for the exporters."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa


def list_column(table: pa.Table, name: str) -> np.ndarray:
    """(rows, n) float32 of a list column whose rows all have n values (n may be 0)."""
    column = table.column(name).combine_chunks()
    values = column.flatten().to_numpy(zero_copy_only=False).astype(np.float32)
    rows = len(column)
    return values.reshape(rows, values.size // rows if rows else 0)


@dataclass(frozen=True)
class EpisodeSteps:
    """One episode's per-frame values. t_us (F,) int64; eef_pos (F, 3) m; eef_quat (F, 4) xyzw; gripper (F,)
    opening in [0, 1]; joints (F, J) rad; action (F, A); keystep (F,) int32 segment index. NaN where unknown."""

    t_us: np.ndarray
    eef_pos: np.ndarray
    eef_quat: np.ndarray
    gripper: np.ndarray
    joints: np.ndarray
    action: np.ndarray
    keystep: np.ndarray

    @classmethod
    def of(cls, ep) -> "EpisodeSteps":
        steps = ep.steps
        return cls(t_us=np.asarray(ep.t_us, np.int64), eef_pos=list_column(steps, "eef_pos"),
                   eef_quat=list_column(steps, "eef_quat"),
                   gripper=steps.column("gripper").to_numpy().astype(np.float32),
                   joints=list_column(steps, "joints"), action=list_column(steps, "action"),
                   keystep=steps.column("keystep").to_numpy().astype(np.int32))

"""The policy's conventions, shared by its training samples and the closed-loop rollouts: language tokens, the 10-D
state and action (positions in m, rotations as 6D = the first two columns of the rotation matrix, gripper), and the
observation keys the model reads."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from echo_model.policy.config import PolicyConfig
from echo_model.policy.context import context_slots


def tokenize(instruction: str, max_tokens: int) -> np.ndarray:
    """(max_tokens,) int64: the instruction's UTF-8 bytes + 1, zero-padded (truncated past max_tokens)."""
    ids = np.frombuffer(instruction.encode("utf-8"), np.uint8)[:max_tokens].astype(np.int64) + 1
    return np.pad(ids, (0, max_tokens - len(ids)))


def quat_to_matrix(quat: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions xyzw -> (..., 3, 3) rotation matrices."""
    q = np.asarray(quat, np.float64)
    x, y, z, w = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def matrix_to_rot6d(m: np.ndarray) -> np.ndarray:
    """(..., 3, 3) -> (..., 6): the first two columns, column after column."""
    m = np.asarray(m)
    return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def rot6d_to_matrix(r6: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt (Zhou et al. 2019); exact inverse of matrix_to_rot6d on rotations."""
    r6 = np.asarray(r6, np.float64)
    a, b = r6[..., :3], r6[..., 3:]
    c1 = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b - (c1 * b).sum(-1, keepdims=True) * c1
    c2 = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.stack([c1, c2, np.cross(c1, c2)], axis=-1)


def state_vector(eef_pos: np.ndarray, eef_quat: np.ndarray, gripper: float) -> np.ndarray:
    """(10,) float32: eef position (3) m, rotation 6D (6), gripper opening in [0, 1] (1)."""
    return np.concatenate([eef_pos, matrix_to_rot6d(quat_to_matrix(eef_quat)), [gripper]]).astype(np.float32)


def pose_action(eef_pos: np.ndarray, target_pos: np.ndarray, target_quat: np.ndarray, gripper: float) -> np.ndarray:
    """(10,) float32 action towards a target pose: position offset from eef_pos (3), rotation 6D (6), gripper (1)."""
    offset = np.asarray(target_pos, np.float64) - np.asarray(eef_pos, np.float64)
    return np.concatenate([offset, matrix_to_rot6d(quat_to_matrix(target_quat)), [gripper]]).astype(np.float32)


@dataclass(frozen=True)
class PoseTarget:
    """An action read back as what the controller gets: position (3,) m, rotation (3, 3), gripper -1 / +1."""

    pos: np.ndarray
    rot: np.ndarray
    gripper: float


def action_target(action: np.ndarray, eef_pos: np.ndarray) -> PoseTarget:
    """Invert `pose_action` for one (10,) action taken at eef position eef_pos; the gripper snaps to -1 / +1."""
    action = np.asarray(action, np.float64)
    return PoseTarget(np.asarray(eef_pos, np.float64) + action[:3], rot6d_to_matrix(action[3:9]),
                      1.0 if action[9] > 0 else -1.0)


def observation(config: PolicyConfig, rgb: np.ndarray, instruction: str, state: np.ndarray,
                positions: np.ndarray, events: np.ndarray | None) -> dict[str, np.ndarray]:
    """The observation keys of one sample, as the model reads them (without batch axis).

    rgb (H, W, 3) uint8; state (10,) from `state_vector`; positions (T, 3) eef positions from the episode start to
    now (the context memory); events (6, He, We) float32 volume, or None for variants without events.
    """
    v = config.variant
    obs = {"rgb": np.ascontiguousarray(rgb, np.uint8), "state": np.asarray(state, np.float32),
           "language": tokenize(instruction, config.language_tokens)}
    if v.events:
        obs["events"] = np.asarray(events, np.float32)
    if v.context:
        obs["context_centres"], obs["context_mask"] = context_slots(positions, config.context)
    return obs

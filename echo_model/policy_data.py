"""Policy samples over format v1 datasets, and the observation / action conventions shared with closed-loop rollouts.

Keystep mode (H = 1), one sample per keystep k < K - 1 of an episode, at frame f = frame(k):

    rgb              (H, W, 3) uint8    the wrist frame f
    events           (6, He, We) f32    the volume of keystep k's segment [t(k-1), t(k)) (keystep 0: all zero)
    future_events    (6, He, We) f32    the window the action spans, [t(k), t(k+1)); future_valid (,) bool
    state            (10,) f32          eef position (3) m, rotation 6D (6), gripper opening (1), at frame f
    context_centres  (M, 3) f32, context_mask (M,) bool    the trajectory memory of eef positions 0..f
    language         (L,) int64         instruction bytes + 1, 0-padded
    actions          (1, 10) f32        keystep k+1: target position - eef position at f (3), target rotation 6D
                                        (6), gripper command (1, -1 open / +1 closed)

Dense keystep samples (`dense_keysteps`, ours): one sample per frame f before the last keystep, the target the next
keystep after f, the events those since the last keystep before f; at keystep frames these are the samples above.

Chunk mode (H = 16), one sample per frame f < F - 1: events over the last 16 RGB intervals, actions h = 0..15 the
eef pose of frame f+1+h (position relative to frame f) and the gripper command sent after frame f+h, clamped at
the last frame; the future window [t(f), t(f+H)) exists only when f + H < F.

The 6D rotation is the first two columns of the rotation matrix: continuous, unlike quaternions, whose sign flips
exactly at the Panda's top-down grasp. Only the keys a variant uses are produced (no events for `rgb`, ...).
Items are addressed by stream position like the pretraining samples (echo_model.data): same seed, same samples,
whatever the number of workers or ranks.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset as TorchDataset

from echo_data.events import VOXEL_BINS, episode_volume, recent_intervals_window
from echo_data.store import Dataset, DatasetError, EpisodeReader
from echo_model.context import context_slots
from echo_model.data import EpisodeSelection
from echo_model.policy_config import PolicyConfig

# ----------------------------------------------------------------------------------------------- conventions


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


# ----------------------------------------------------------------------------------------------- episodes


@dataclass(frozen=True)
class EpisodeTables:
    """The table columns of one episode that samples need, as numpy arrays (F frames, K keysteps)."""

    t_us: np.ndarray  # (F,) int64
    eef_pos: np.ndarray  # (F, 3)
    eef_quat: np.ndarray  # (F, 4) xyzw
    gripper: np.ndarray  # (F,) opening
    gripper_command: np.ndarray  # (F,) last entry of the action sent after each frame
    keystep_frame: np.ndarray  # (K,)
    target_pos: np.ndarray  # (K, 3)
    target_quat: np.ndarray  # (K, 4)
    keystep_gripper: np.ndarray  # (K,)
    instruction: str

    @classmethod
    def read(cls, ep: EpisodeReader) -> "EpisodeTables":
        s, k = ep.steps, ep.keysteps
        action = _list_column(s, "action")
        return cls(
            t_us=ep.t_us.astype(np.int64), eef_pos=_list_column(s, "eef_pos"), eef_quat=_list_column(s, "eef_quat"),
            gripper=s.column("gripper").to_numpy(), gripper_command=action[:, -1],
            keystep_frame=k.column("frame").to_numpy().astype(np.int64), target_pos=_list_column(k, "target_pos"),
            target_quat=_list_column(k, "target_quat"), keystep_gripper=k.column("gripper_command").to_numpy(),
            instruction=str(ep.info["instruction"]),
        )


def _list_column(table, name: str) -> np.ndarray:
    """(rows, width) float64 of a list column with one width."""
    column = table.column(name).combine_chunks()
    return np.asarray(column.flatten(), np.float64).reshape(len(column), -1)


def sample_frame(config: PolicyConfig, tables: EpisodeTables, index: int) -> int:
    """The frame of sample `index` of an episode: keystep index -> its frame (keystep mode), else the frame itself
    (dense keystep samples, chunk mode)."""
    if config.mode == "keystep" and not config.dense_keysteps:
        return int(tables.keystep_frame[index])
    return int(index)


def next_keystep(tables: EpisodeTables, frame: int) -> int:
    """The first keystep after `frame`: the target of a keystep-mode sample at that frame."""
    return int(np.searchsorted(tables.keystep_frame, frame, side="right"))


def samples_per_episode(config: PolicyConfig, tables: EpisodeTables) -> int:
    """Every keystep with a next keystep (dense: every frame before the last keystep), or every frame with a
    next frame (chunk mode)."""
    if config.mode == "chunk":
        return max(0, len(tables.t_us) - 1)
    if config.dense_keysteps:
        return int(tables.keystep_frame[-1])
    return max(0, len(tables.keystep_frame) - 1)


def sample_state_actions(config: PolicyConfig, tables: EpisodeTables, index: int) -> tuple[np.ndarray, np.ndarray]:
    """(state (10,), actions (H, 10)) of sample `index`, from the tables alone."""
    f = sample_frame(config, tables, index)
    state = state_vector(tables.eef_pos[f], tables.eef_quat[f], tables.gripper[f])
    if config.mode == "keystep":
        k = next_keystep(tables, f)
        actions = pose_action(tables.eef_pos[f], tables.target_pos[k], tables.target_quat[k],
                              tables.keystep_gripper[k])[None]
    else:
        last = len(tables.t_us) - 1
        actions = np.stack([pose_action(tables.eef_pos[f], tables.eef_pos[min(f + 1 + h, last)],
                                        tables.eef_quat[min(f + 1 + h, last)],
                                        tables.gripper_command[min(f + h, last)]) for h in range(config.horizon)])
    return state, actions


def sample_windows(config: PolicyConfig, tables: EpisodeTables, index: int) -> tuple[tuple[int, int], tuple[int, int] | None]:
    """The observed event window and the future one (None when the episode ends first), [t0, t1) us.

    Keystep mode: the events since the last keystep before the sample's frame (at a keystep frame: its segment;
    keystep 0: empty), and the window to the next keystep.
    """
    t = tables.t_us
    f = sample_frame(config, tables, index)
    if config.mode == "keystep":
        k = next_keystep(tables, f)
        before = np.searchsorted(tables.keystep_frame, f, side="left") - 1  # last keystep strictly before f
        start = int(t[tables.keystep_frame[before]]) if before >= 0 else int(t[f])
        return (start, int(t[f])), (int(t[f]), int(t[tables.keystep_frame[k]]))
    observed = recent_intervals_window(t, f, config.chunk_event_intervals)
    return observed, ((int(t[f]), int(t[f + config.horizon])) if f + config.horizon < len(t) else None)


# ----------------------------------------------------------------------------------------------- dataset


class PolicySamples(TorchDataset):
    """Map-style dataset of policy samples; `samples[p]` for any stream position p >= 0.

    shuffle=False visits the samples in index order every epoch (held-out reports). Raises DatasetError when the
    datasets differ in RGB or event size, or hold no sample.
    """

    def __init__(self, selection: EpisodeSelection, config: PolicyConfig, seed: int = 0, shuffle: bool = True):
        self.selection, self.config, self.seed, self.shuffle = selection, config, seed, shuffle
        index, self.tables, rgb_sizes, event_sizes = [], {}, set(), set()
        for d, (root, ids) in enumerate(zip(selection.roots, selection.episodes)):
            ds = Dataset(root)
            rgb_sizes.add(tuple(ds.rgb_size))
            event_sizes.add(tuple(ds.event_size))
            for e in ids:
                tables = self.tables[(d, e)] = EpisodeTables.read(ds.episode(e))
                index.extend((d, e, i) for i in range(samples_per_episode(config, tables)))
        where = selection.roots[0] if selection.roots else Path(".")
        for what, sizes in (("RGB", rgb_sizes), ("event", event_sizes)):
            if len(sizes) > 1:
                raise DatasetError(where, f"{what} sizes differ between datasets: {sorted(sizes)}",
                                   "train one policy on datasets generated at one resolution")
        if not index:
            raise DatasetError(where, f"no {config.mode} samples in the selected episodes",
                               "use episodes with at least two keysteps (frames in chunk mode)")
        self.index = np.asarray(index, np.int64)  # (n, 3): dataset, episode, keystep or frame
        self.rgb_size = rgb_sizes.pop()
        self.event_size = event_sizes.pop()
        self._pid = None
        self._datasets: dict[int, Dataset] = {}
        self._episodes: dict[tuple[int, int], EpisodeReader] = {}
        self._order: tuple[int, np.ndarray] | None = None

    def __len__(self) -> int:
        """Samples per epoch."""
        return len(self.index)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state.update(_pid=None, _datasets={}, _episodes={}, _order=None)
        return state

    def _episode(self, d: int, e: int) -> EpisodeReader:
        if self._pid != os.getpid():  # first use in this process: open the stores here (zarr threads must not fork)
            self._pid, self._datasets, self._episodes = os.getpid(), {}, {}
        ep = self._episodes.get((d, e))
        if ep is None:
            if d not in self._datasets:
                self._datasets[d] = Dataset(self.selection.roots[d])
            ep = self._episodes[(d, e)] = self._datasets[d].episode(e)
        return ep

    def sample_id(self, position: int) -> tuple[int, int, int]:
        """(dataset, episode, keystep or frame) of stream position p."""
        epoch, r = divmod(int(position), len(self.index))
        if self.shuffle:
            if self._order is None or self._order[0] != epoch:
                self._order = (epoch, np.random.default_rng([self.seed, epoch]).permutation(len(self.index)))
            r = self._order[1][r]
        d, e, i = (int(v) for v in self.index[r])
        return d, e, i

    def state_actions(self) -> tuple[np.ndarray, np.ndarray]:
        """(n, 10) states and (n, H, 10) actions of every sample, from the tables (for normalisation)."""
        pairs = [sample_state_actions(self.config, self.tables[(d, e)], i) for d, e, i in self.index.tolist()]
        return np.stack([s for s, _ in pairs]), np.stack([a for _, a in pairs])

    def __getitem__(self, position: int) -> dict[str, torch.Tensor]:
        if position < 0:
            raise IndexError(f"stream positions are >= 0, got {position}")
        cfg, v = self.config, self.config.variant
        d, e, i = self.sample_id(position)
        tables, ep = self.tables[(d, e)], self._episode(d, e)
        f = sample_frame(cfg, tables, i)
        state, actions = sample_state_actions(cfg, tables, i)
        (t0, t1), future = sample_windows(cfg, tables, i)
        events = episode_volume(ep, t0, t1, VOXEL_BINS) if v.events else None
        sample = observation(cfg, ep.frame(f), tables.instruction, state, tables.eef_pos[: f + 1], events)
        sample["actions"] = actions
        if v.foresight != "none":
            sample["future_valid"] = np.bool_(future is not None)
            sample["future_events"] = (episode_volume(ep, *future, VOXEL_BINS) if future is not None
                                       else np.zeros((VOXEL_BINS, *self.event_size), np.float32))
        out = {k: torch.from_numpy(np.asarray(x)) for k, x in sample.items()}
        out.update(dataset=torch.tensor(d), episode=torch.tensor(e), index=torch.tensor(i))
        return out


def normalization_stats(samples: PolicySamples) -> dict[str, np.ndarray]:
    """Per-dimension mean and std of the states and actions (all H steps pooled) of the samples."""
    states, actions = samples.state_actions()
    flat = actions.reshape(-1, actions.shape[-1])
    return {"state_mean": states.mean(0), "state_std": states.std(0),
            "action_mean": flat.mean(0), "action_std": flat.std(0)}

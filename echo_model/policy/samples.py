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
keystep after f that the arm has not already reached at f (`target_keystep`), the events those since the last
keystep before f; at keystep frames whose next keystep is not reached yet these are the samples above.

Chunk mode (H = 16), one sample per frame f < F - 1: events over the last 16 RGB intervals, actions h = 0..15 the
eef pose of frame f+1+h (position relative to frame f) and the gripper command sent after frame f+h, clamped at
the last frame; the future window [t(f), t(f+H)) exists only when f + H < F.

The 6D rotation is the first two columns of the rotation matrix: continuous, unlike quaternions, whose sign flips
exactly at the Panda's top-down grasp. Only the keys a variant uses are produced (no events for `rgb`, ...).
Items are addressed by stream position (echo_data.loader.StreamOrder) like the pretraining samples: same seed, same
samples, whatever the number of workers or ranks. Where `echo-data voxelize` stored keystep volumes, a window that is
exactly a keystep segment (the observed and the future window of every keystep-frame sample) is read from them,
bit-identical to voxelizing it; other windows are voxelized on the fly.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset as TorchDataset

from echo_data.api import EchoEpisode
from echo_data.events.voxelize import VOXEL_BINS
from echo_data.events.windows import recent_intervals_window
from echo_data.loader import EpisodeCache, EpisodeSelection, StreamOrder
from echo_data.sim.planner import REACH_ROT_TOL_RAD, REACH_TOL_M
from echo_data.store import DatasetError
from echo_model.policy.config import PolicyConfig
from echo_model.policy.conventions import observation, pose_action, state_vector

FINGERS_SETTLED = 0.02  # gripper opening in [0, 1]: fingers this close to a keystep's opening have stopped moving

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
    def read(cls, ep: EchoEpisode) -> "EpisodeTables":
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


def reached(tables: EpisodeTables, frame: int, k: int) -> bool:
    """Whether the arm at `frame` is already where keystep k leaves it: eef within the follower's arrival
    tolerances of k's target pose (REACH_TOL_M, REACH_ROT_TOL_RAD) and fingers within FINGERS_SETTLED of their
    opening at k's frame."""
    near = np.linalg.norm(tables.eef_pos[frame] - tables.target_pos[k]) <= REACH_TOL_M
    turn = 2.0 * np.arccos(min(1.0, abs(float(np.dot(tables.eef_quat[frame], tables.target_quat[k])))))  # rad
    fingers = abs(tables.gripper[frame] - tables.gripper[tables.keystep_frame[k]]) <= FINGERS_SETTLED
    return bool(near and turn <= REACH_ROT_TOL_RAD and fingers)


def target_keystep(config: PolicyConfig, tables: EpisodeTables, frame: int) -> int:
    """The keystep a keystep-mode sample at `frame` aims at: the next one; a dense sample skips those the arm has
    already reached there, since closed loop asks the policy again once it arrives and the answer must move on
    (the last keystep is never skipped)."""
    k = next_keystep(tables, frame)
    if config.dense_keysteps:
        while k < len(tables.keystep_frame) - 1 and reached(tables, frame, k):
            k += 1
    return k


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
        k = target_keystep(config, tables, f)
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
    keystep 0: empty), or with `dense_last_segment` those of the last whole keystep segment at or before it (the
    same at keystep frames; empty before keystep 1), and the window to the next keystep.
    """
    t, frames = tables.t_us, tables.keystep_frame
    f = sample_frame(config, tables, index)
    if config.mode == "keystep":
        future = (int(t[f]), int(t[frames[target_keystep(config, tables, f)]]))
        if config.dense_last_segment:
            last = np.searchsorted(frames, f, side="right") - 1  # last keystep at or before f
            observed = (int(t[frames[last - 1]]), int(t[frames[last]])) if last >= 1 else (int(t[f]), int(t[f]))
            return observed, future
        before = np.searchsorted(frames, f, side="left") - 1  # last keystep strictly before f
        start = int(t[frames[before]]) if before >= 0 else int(t[f])
        return (start, int(t[f])), future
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
        self.cache = EpisodeCache(selection.roots)
        for d, ids in enumerate(selection.episodes):
            ds = self.cache.dataset(d)
            rgb_sizes.add(tuple(ds.rgb_size))
            event_sizes.add(tuple(ds.event_size))
            for e in ids:
                tables = self.tables[(d, e)] = EpisodeTables.read(self.cache.episode(d, e))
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
        self.order = StreamOrder(len(self.index), seed, shuffle)

    def __len__(self) -> int:
        """Samples per epoch."""
        return len(self.index)

    def sample_id(self, position: int) -> tuple[int, int, int]:
        """(dataset, episode, keystep or frame) of stream position p."""
        d, e, i = (int(v) for v in self.index[self.order(position)])
        return d, e, i

    def prepared(self) -> list[dict]:
        """Per dataset, whether the samples' event windows come from stored voxels (what run.json records)."""
        def source(d: int) -> str:
            if not self.config.variant.events:
                return "unused"
            stored = [self.cache.episode(d, e).voxel_windows for e in self.selection.episodes[d]]
            if stored and all(w is not None and w[1] == VOXEL_BINS for w in stored):
                return "stored at keystep segments" if self.config.mode == "keystep" else "stored where windows match"
            return "computed"

        return [{"voxels": source(d), "teacher": "unused"} for d in range(len(self.selection.roots))]

    def state_actions(self) -> tuple[np.ndarray, np.ndarray]:
        """(n, 10) states and (n, H, 10) actions of every sample, from the tables (for normalisation)."""
        pairs = [sample_state_actions(self.config, self.tables[(d, e)], i) for d, e, i in self.index.tolist()]
        return np.stack([s for s, _ in pairs]), np.stack([a for _, a in pairs])

    def __getitem__(self, position: int) -> dict[str, torch.Tensor]:
        cfg, v = self.config, self.config.variant
        d, e, i = self.sample_id(position)
        tables, ep = self.tables[(d, e)], self.cache.episode(d, e)
        f = sample_frame(cfg, tables, i)
        state, actions = sample_state_actions(cfg, tables, i)
        (t0, t1), future = sample_windows(cfg, tables, i)
        events = ep.window_volume(t0, t1, VOXEL_BINS) if v.events else None
        sample = observation(cfg, ep.rgb[f], tables.instruction, state, tables.eef_pos[: f + 1], events)
        sample["actions"] = actions
        if v.foresight != "none":
            sample["future_valid"] = np.bool_(future is not None)
            sample["future_events"] = (ep.window_volume(*future, VOXEL_BINS) if future is not None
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

"""Keysteps of a recording without a planner: PerAct's keyframe rule, or frame indices from a JSON file.

PerAct (Shridhar et al. 2022, `keypoint_discovery` of the ARM/PerAct code) marks frame i a keyframe when the gripper
state changes, at the last frame, or when the arm stops: every joint velocity within `stop_velocity` of 0 while
the gripper state was steady over frames i-2..i+1, not at the second-to-last frame, and at least `stop_buffer`
frames after the previous stop. If the last two keyframes are adjacent, the earlier one is dropped. Keystep 0 of
an episode is always frame 0 (format v1), followed by the keyframes.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from echo_data.store.errors import DatasetError


@dataclass(frozen=True)
class PerActRule:
    stop_velocity: float = 0.1  # rad/s: PerAct's stopping_delta
    stop_buffer: int = 4  # frames: a stop re-arms this many frames after the previous one


def peract_keysteps(gripper_open: np.ndarray, joint_velocity: np.ndarray, rule: PerActRule = PerActRule()) -> np.ndarray:
    """(K,) int64 keystep frames, starting with 0, strictly increasing.

    gripper_open: (F,) bool, the gripper state per frame (constant when there is no gripper);
    joint_velocity: (F, J) float rad/s; with J = 0 (no joints recorded) no stop is detected.
    Written as PerAct's loop, including its reads of frames i-1 and i-2 (which wrap to the end at i < 2).
    """
    g = np.asarray(gripper_open, bool)
    n = len(g)
    velocity = np.asarray(joint_velocity, np.float64).reshape(n, -1)
    small = np.all(np.abs(velocity) <= rule.stop_velocity, axis=1) & (velocity.shape[1] > 0)
    keyframes: list[int] = []
    buffer = 0
    for i in range(n):
        steady = i < n - 2 and g[i] == g[i + 1] and g[i] == g[i - 1] and g[i - 2] == g[i - 1]
        stopped = buffer <= 0 and small[i] and i != n - 2 and steady
        buffer = rule.stop_buffer if stopped else buffer - 1
        if i != 0 and (g[i] != g[i - 1] or i == n - 1 or stopped):
            keyframes.append(i)
    if len(keyframes) > 1 and keyframes[-1] - 1 == keyframes[-2]:
        keyframes.pop(-2)
    return np.array([0] + keyframes, np.int64)


def keysteps_from_file(path: Path, episode: int, num_frames: int, only_episode: bool) -> np.ndarray:
    """(K,) int64 keystep frames of `episode` from a JSON file, with frame 0 added, sorted and unique.

    The file holds frame indices (0-based, into the imported episode's frames): a list when a single episode is
    imported (only_episode), or an object mapping episode ids to lists, e.g. {"0": [12, 40], "1": [9, 33, 51]}.
    """
    path = Path(path)
    try:
        spec = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(path, f"cannot read keysteps ({exc})",
                           'give a JSON list of frame indices or {"<episode>": [...]}')
    if isinstance(spec, dict):
        if str(episode) not in spec:
            raise DatasetError(path, f"no keysteps for episode {episode}",
                               f"add \"{episode}\": [frame, ...] to the object")
        spec = spec[str(episode)]
    elif not only_episode:
        raise DatasetError(path, "a plain list of keysteps is ambiguous when importing several episodes",
                           'map episode ids to lists: {"0": [...], "1": [...]}')
    if not isinstance(spec, list) or not all(isinstance(v, int) and not isinstance(v, bool) for v in spec):
        raise DatasetError(path, f"keysteps of episode {episode} must be a list of integer frame indices",
                           "e.g. [12, 40, 77]")
    frames = np.unique(np.array([0] + spec, np.int64))
    if frames[0] < 0 or frames[-1] >= num_frames:
        bad = frames[0] if frames[0] < 0 else frames[-1]
        raise DatasetError(path, f"episode {episode} has frames 0..{num_frames - 1}, keysteps name frame {bad}",
                           "use frame indices of the imported episode")
    return frames

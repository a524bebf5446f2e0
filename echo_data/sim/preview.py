"""An external camera's view of a stored simulated episode at its keysteps, for debugging what the wrist saw.

The simulation is deterministic and rendering does not touch the physics, so re-running the episode's seed replays
it exactly; the keystep frames are checked against the ones given.
"""
from __future__ import annotations

import numpy as np

from echo_data.sim.demo import run_demo
from echo_data.sim.env import WristEnv
from echo_data.sim.tasks import make_task

PREVIEW_CAMERAS = ("agentview", "frontview", "sideview", "birdview")


class ExternalViewSink:
    """Renders `camera` at every 20 Hz frame (and nothing in between)."""

    def __init__(self, env: WristEnv, camera: str, size: int):
        self.env, self.camera, self.size = env, camera, size
        self.frames: list[np.ndarray] = []

    def wants(self, t_us: int) -> bool:
        return False

    def sample(self, image: np.ndarray, t_us: int, is_frame: bool) -> None:
        if is_frame:
            self.frames.append(self.env.render_view(self.camera, self.size, self.size))


def keystep_views(task: str, seed: int, keystep_frames: np.ndarray | None = None, camera: str = "agentview",
                  size: int = 256, resolution: int = 64) -> np.ndarray:
    """(K, size, size, 3) uint8 renders of `camera` at the keystep frames of the episode simulated from `seed`.

    task, seed: the episode's `task` and `seed` (episodes.parquet). keystep_frames (K,): the stored keysteps, to
    check the replay against; ValueError if the replay differs. `resolution` only sizes the unused wrist camera.
    """
    if camera not in PREVIEW_CAMERAS:
        raise ValueError(f"camera must be one of {', '.join(PREVIEW_CAMERAS)}, got {camera!r}")
    env = WristEnv(make_task(task), resolution=resolution)
    sink = ExternalViewSink(env, camera, size)
    demo = run_demo(env, seed, sink)
    if keystep_frames is not None and not np.array_equal(np.asarray(keystep_frames), demo.keystep_frame):
        raise ValueError(f"replaying seed {seed} of {task} gave keystep frames {demo.keystep_frame.tolist()}, the "
                         f"episode has {np.asarray(keystep_frames).tolist()} (made by another toolkit version?)")
    return np.stack([sink.frames[f] for f in demo.keystep_frame])

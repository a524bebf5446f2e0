"""Whether a policy's grasp decision follows its image or its proprioceptive state, on its own training scenes.

For each of the first `--episodes` seeds of a dataset the run trained on, the keystep loop runs with the planner
naming the first target (bench/train_scenes.py --planner-first) until the policy is asked with the eef within
`--near` mm of the grasp pose (the target of the demonstration's first closing keystep) and the fingers open. That
moment is compared with the demonstration's open-finger frame nearest to it: the policy is asked with the image and
state of the closed loop, of the demonstration, and with one of the two swapped, and the report gives, per
combination, the share of 16 flow-noise draws that close the gripper and the mean target's distance from the grasp
pose (mm).

    python bench/state_or_image.py runs/rgb-umbrella-9k --data data/umbrella_ev0 --task umbrella [--episodes 8]
"""
from __future__ import annotations

import argparse

import numpy as np
import torch

from echo_data.api import EchoDataset
from echo_data.sim.env import WristEnv
from echo_data.sim.tasks import make_task
from echo_model.policy.closed_loop import open_run
from echo_model.policy.conventions import observation, state_vector
from echo_model.policy.eval_config import EvalConfig
from echo_model.policy.rollout import MAX_KEYSTEP_QUERIES, PolicyPilot, run_keysteps
from echo_model.policy.samples import EpisodeTables
from grasp_decision import OPEN, first_closing_keystep
from train_scenes import PlannerFirst

DRAWS = 16


class UntilNear:
    """Passes decisions to `pilot` and keeps the first moment the eef is within `near_m` of `grasp` (base frame)
    with open fingers; from then on it names no more targets (the episode ends)."""

    def __init__(self, pilot, grasp: np.ndarray, near_m: float):
        self.pilot, self.grasp, self.near_m, self.moment = pilot, grasp, near_m, None

    def begin(self, env, seed: int) -> None:
        self.pilot.begin(env, seed)

    def next_waypoint(self, moment, env, previous):
        p = moment.proprio
        if self.moment is None and np.linalg.norm(p["eef_pos"] - self.grasp) <= self.near_m and p["gripper"] > OPEN:
            self.moment = moment
        return None if self.moment is not None else self.pilot.next_waypoint(moment, env, previous)


@torch.no_grad()
def answers(model, instruction: str, rgb: np.ndarray, state: np.ndarray, eef: np.ndarray,
            grasp: np.ndarray) -> tuple[float, float]:
    """(share of DRAWS flow draws that close the gripper, distance of their mean target from `grasp` in mm)."""
    obs = observation(model.config, rgb, instruction, state, eef[None], None)
    batch = {k: torch.from_numpy(np.asarray(v))[None].repeat(DRAWS, *[1] * np.ndim(v)) for k, v in obs.items()}
    noise = torch.randn(DRAWS, model.config.horizon, 10, generator=torch.Generator().manual_seed(0))
    actions = model.sample_actions(batch, noise=noise)[:, 0].double().numpy()
    target = eef + actions[:, :3].mean(0)
    return float((actions[:, 9] > 0).mean()), float(1000 * np.linalg.norm(target - grasp))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", help="an echo-train policy run without event inputs (rgb)")
    ap.add_argument("--data", required=True, help="a dataset the run trained on")
    ap.add_argument("--task", required=True)
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--near", type=float, default=20.0, help="mm from the grasp pose where the moment is taken")
    a = ap.parse_args()
    torch.set_num_threads(1)
    run = open_run(a.run, "cpu")
    if run.model.config.variant.events:
        ap.error(f"{a.run}: variant {run.model.config.variant.name!r} reads events, which this bench does not swap")
    task = make_task(a.task)
    dataset = EchoDataset(a.data)
    seeds = dataset.episodes.column("seed").to_pylist()[: a.episodes]
    budget = run.step_budget(a.task, EvalConfig(tasks=(a.task,)).max_frames)
    env = WristEnv(make_task(a.task), resolution=run.rgb_size[0])
    setup = run.sensor_setup(a.task, 0.0)
    combos = ("closed loop", "demonstration", "demo image, loop state", "loop image, demo state")
    shares = {c: [] for c in combos}
    print(f"{'seed':>20s} {'loop mm':>8s} {'demo mm':>8s} " + " ".join(f"{c:>24s}" for c in combos))
    for episode, seed in enumerate(seeds):
        tables = EpisodeTables.read(dataset.episode(episode))
        closing = first_closing_keystep(tables)
        if closing is None:
            ap.error(f"{a.data}: episode {episode} has no keystep that closes the gripper; use a task with a grasp")
        grasp = tables.target_pos[closing]
        probe = UntilNear(PolicyPilot(run.model, task.instruction), grasp, a.near / 1000)
        run_keysteps(env, PlannerFirst(probe), setup, seed, MAX_KEYSTEP_QUERIES, budget)
        if probe.moment is None:
            print(f"{seed:20d} never asked within {a.near:g} mm of the grasp pose with open fingers")
            continue
        m, p = probe.moment, probe.moment.proprio
        frames = np.arange(tables.keystep_frame[closing - 1], tables.keystep_frame[closing] + 1)
        frames = frames[tables.gripper[frames] > OPEN]
        f = int(frames[np.argmin(np.linalg.norm(tables.eef_pos[frames] - p["eef_pos"], axis=1))])
        loop = (m.rgb, state_vector(p["eef_pos"], p["eef_quat"], p["gripper"]), p["eef_pos"])
        demo = (dataset.episode(episode).rgb[f], state_vector(tables.eef_pos[f], tables.eef_quat[f],
                                                                tables.gripper[f]), tables.eef_pos[f])
        cells = []
        for combo, (rgb, (_, state, eef)) in zip(combos, ((loop[0], loop), (demo[0], demo), (demo[0], loop),
                                                          (loop[0], demo))):
            share, miss = answers(run.model, task.instruction, rgb, state, eef, grasp)
            shares[combo].append(share)
            cells.append(f"close {share:.2f}, {miss:5.1f} mm")
        print(f"{seed:20d} {1000 * np.linalg.norm(p['eef_pos'] - grasp):8.1f} "
              f"{1000 * np.linalg.norm(tables.eef_pos[f] - grasp):8.1f} " + " ".join(f"{c:>24s}" for c in cells),
              flush=True)
    env.close()
    print("mean share closing: " + ", ".join(f"{c} {np.mean(v):.2f}" for c, v in shares.items() if v)
          + f" ({len(shares[combos[0]])} moments)")


if __name__ == "__main__":
    main()

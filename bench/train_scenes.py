"""A policy run's closed loop on scenes it trained on (echo-eval refuses them): does it fail only on new scenes?

    python bench/train_scenes.py runs/rgb-only-umbrella-9k --data data/umbrella_ev0 --task umbrella [--episodes 8]

Runs the first `--episodes` seeds of the dataset's episodes through echo-eval's keystep loop at EV 0 (the run's
sensors and step budget, 25 keysteps) and prints per episode success, frames, decisions and plan progress.
"""
from __future__ import annotations

import argparse

from echo_data.api import EchoDataset
from echo_data.sim.env import WristEnv
from echo_data.sim.tasks import make_task
from echo_model.policy.closed_loop import open_run
from echo_model.policy.eval_config import EvalConfig
from echo_model.policy.rollout import MAX_KEYSTEP_QUERIES, PolicyPilot, run_keysteps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run")
    parser.add_argument("--data", required=True, help="a dataset the run trained on")
    parser.add_argument("--task", required=True)
    parser.add_argument("--episodes", type=int, default=8)
    args = parser.parse_args()
    run = open_run(args.run, "cpu")
    seeds = EchoDataset(args.data).episodes.column("seed").to_pylist()[: args.episodes]
    budget = run.step_budget(args.task, EvalConfig(tasks=(args.task,)).max_frames)
    env = WristEnv(make_task(args.task), resolution=run.rgb_size[0])
    setup = run.sensor_setup(args.task, 0.0)
    wins = 0
    print(f"{'seed':>20s} success frames decisions reached closest (mm)")
    for seed in seeds:
        pilot = PolicyPilot(run.model, make_task(args.task).instruction)
        r = run_keysteps(env, pilot, setup, seed, MAX_KEYSTEP_QUERIES, budget)
        wins += r.success
        print(f"{seed:20d} {r.success!s:7s} {r.frames:6d} {r.queries:9d} {r.plan_reached:7d} {r.plan_closest_mm}",
              flush=True)
    env.close()
    print(f"{run.label} on {len(seeds)} training scenes of {args.data}: {wins}/{len(seeds)} succeeded")


if __name__ == "__main__":
    main()

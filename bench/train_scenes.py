"""A policy run's closed loop on scenes it trained on (echo-eval refuses them): does it fail only on new scenes?
And with its first target given by the planner: is the first decision what it loses?

    python bench/train_scenes.py runs/rgb-only-umbrella-9k --data data/umbrella_ev0 --task umbrella [--episodes 8]
        [--planner-first] [--noise-scale S]

Runs the first `--episodes` seeds of the dataset's episodes through echo-eval's keystep loop at EV 0 (the run's
sensors and step budget, 25 keysteps) and prints per episode success, frames, decisions, how many of the
policy's targets close the gripper, and plan progress.
--planner-first: the first decision is the planner's first waypoint, handed over as a policy's target would be
(bench/task_tolerance.py's OffsetPlannerPilot at 0 mm); the policy takes every decision after it.
--noise-scale: the policy's flow noise, as `echo-eval run --noise-scale` (1: sampled, 0: from the Gaussian's mean).
"""
from __future__ import annotations

import argparse

from echo_data.api import EchoDataset
from echo_data.sim.env import WristEnv
from echo_data.sim.tasks import make_task
from echo_model.policy.closed_loop import open_run
from echo_model.policy.eval_config import EvalConfig
from echo_model.policy.rollout import MAX_KEYSTEP_QUERIES, PolicyPilot, run_keysteps
from task_tolerance import OffsetPlannerPilot


class CountingCloses:
    """Counts the targets a pilot names and those that close the gripper."""

    def __init__(self, pilot):
        self.pilot, self.named, self.closing = pilot, 0, 0

    def begin(self, env, seed: int) -> None:
        self.pilot.begin(env, seed)

    def next_waypoint(self, moment, env, previous):
        waypoint = self.pilot.next_waypoint(moment, env, previous)
        self.named += 1
        self.closing += bool(waypoint is not None and waypoint.gripper > 0)
        return waypoint


class PlannerFirst:
    """The planner's first waypoint (as a policy's target), then the policy."""

    def __init__(self, policy):
        self.policy, self.planner = policy, OffsetPlannerPilot(0.0)

    def begin(self, env, seed: int) -> None:
        self.policy.begin(env, seed)
        self.planner.begin(env, seed)
        self.first = True

    def next_waypoint(self, moment, env, previous):
        pilot, self.first = (self.planner if self.first else self.policy), False
        return pilot.next_waypoint(moment, env, previous)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run")
    parser.add_argument("--data", required=True, help="a dataset the run trained on")
    parser.add_argument("--task", required=True)
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--planner-first", action="store_true", help="the planner names the first target")
    parser.add_argument("--noise-scale", type=float, default=1.0, help="flow noise x S (0: deterministic)")
    args = parser.parse_args()
    run = open_run(args.run, "cpu", noise_scale=args.noise_scale)
    seeds = EchoDataset(args.data).episodes.column("seed").to_pylist()[: args.episodes]
    budget = run.step_budget(args.task, EvalConfig(tasks=(args.task,)).max_frames)
    env = WristEnv(make_task(args.task), resolution=run.rgb_size[0])
    setup = run.sensor_setup(args.task, 0.0)
    wins = 0
    print(f"{'seed':>20s} success frames decisions closing reached closest (mm)")
    for seed in seeds:
        pilot = PolicyPilot(run.model, make_task(args.task).instruction, noise_scale=args.noise_scale)
        policy = CountingCloses(pilot)
        r = run_keysteps(env, PlannerFirst(policy) if args.planner_first else policy, setup, seed,
                         MAX_KEYSTEP_QUERIES, budget)
        wins += r.success
        print(f"{seed:20d} {r.success!s:7s} {r.frames:6d} {r.queries:9d} {policy.closing:7d} {r.plan_reached:7d} "
              f"{r.plan_closest_mm}", flush=True)
    env.close()
    first = ", the planner naming the first target" if args.planner_first else ""
    print(f"{run.label} on {len(seeds)} training scenes of {args.data}{first}: {wins}/{len(seeds)} succeeded")


if __name__ == "__main__":
    main()

"""How precise must a keystep policy be on each task? The scripted planner's targets, driven through the policy's
closed loop and moved off by a fixed error, against the planner itself.

    python bench/task_tolerance.py [--tasks laptop,umbrella] [--episodes 8] [--errors 0,5,10,20] [--out tol.json]

Rows per task, each on the same `--episodes` evaluation seeds (`demo_seed(1000, i, 0)`, echo-eval's default):
- planner: the task's waypoints with their own speed, tolerance, via points and dwell (echo-eval's planner row);
- as policy, E mm: the same waypoints as a keystep policy hands them to the loop (echo_model.policy.rollout's
  `policy_waypoint`: default speed and tolerances, straight lines, a settle dwell only where the gripper
  changes), each target moved E mm in a random direction (seeded per episode; E = 0 is a perfect policy).
Both go through `run_keysteps` with echo-eval's step budget (1.5x the planner's own episode) and 25 decisions.
The gap between "planner" and "as policy, 0 mm" is what the policy interface itself costs; the fall-off with E says
which next-target error (bench/event_use.py measures it offline, in mm) a task still forgives.
"""
from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from echo_data.sensors.wrist import SensorSetup
from echo_data.sim.demo import demo_seed
from echo_data.sim.env import WristEnv
from echo_data.sim.planner import Waypoint
from echo_data.sim.tasks import TASKS, make_task
from echo_model.policy.closed_loop import BUDGET_MARGIN
from echo_model.policy.rollout import MAX_KEYSTEP_QUERIES, PlannerPilot, policy_waypoint, run_keysteps

EVAL_SEED = 1000


class OffsetPlannerPilot(PlannerPilot):
    """The planner's waypoints as a policy would give them, each moved `error_m` in a random direction."""

    def __init__(self, error_m: float):
        self.error_m = error_m

    def begin(self, env: WristEnv, seed: int) -> None:
        super().begin(env, seed)
        self._rng = np.random.default_rng(seed)

    def next_waypoint(self, moment, env: WristEnv, previous: Waypoint | None) -> Waypoint | None:
        planned = super().next_waypoint(moment, env, previous)
        if planned is None:
            return None
        direction = self._rng.normal(size=3)
        offset = self.error_m * direction / np.linalg.norm(direction)
        return policy_waypoint(planned.pos + offset, planned.rot, planned.gripper, previous)


def summarise(outcomes: list) -> dict:
    """Success rate, mean frames and decisions, and MuJoCo errors of a row's rollouts."""
    return {"success": float(np.mean([o.success for o in outcomes])),
            "frames": float(np.mean([o.frames for o in outcomes])),
            "decisions": float(np.mean([o.queries for o in outcomes])),
            "physics_errors": sum(bool(o.physics_error) for o in outcomes)}


def bench_task(name: str, episodes: int, errors_mm: list[float]) -> list[dict]:
    env = WristEnv(make_task(name), resolution=64)
    setup = SensorSetup.from_preset(0.0, "default")
    seeds = [demo_seed(EVAL_SEED, i, 0) for i in range(episodes)]
    planner = [run_keysteps(env, PlannerPilot(), setup, s, max_queries=10**6, max_frames=10**6) for s in seeds]
    budgets = [math.ceil(BUDGET_MARGIN * p.frames) for p in planner]
    rows = [{"task": name, "row": "planner", **summarise(planner)}]
    for error in errors_mm:
        offset = [run_keysteps(env, OffsetPlannerPilot(error / 1000), setup, s, max_queries=MAX_KEYSTEP_QUERIES,
                               max_frames=b) for s, b in zip(seeds, budgets)]
        rows.append({"task": name, "row": f"as policy, {error:g} mm", **summarise(offset)})
    env.close()
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--errors", default="0,5,10,20", help="target errors in mm, comma-separated")
    parser.add_argument("--out", help="write the rows as JSON here too")
    args = parser.parse_args()
    errors = [float(e) for e in args.errors.split(",")]
    started = time.perf_counter()
    rows = []
    print(f"{'task':9s} {'row':22s} {'success %':>9s} {'frames':>7s} {'decisions':>9s}")
    for name in args.tasks.split(","):
        for row in bench_task(name, args.episodes, errors):
            rows.append(row)
            print(f"{row['task']:9s} {row['row']:22s} {100 * row['success']:9.0f} {row['frames']:7.1f} "
                  f"{row['decisions']:9.1f}" + (f"  ({row['physics_errors']} MuJoCo errors)"
                                                 if row["physics_errors"] else ""), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(rows, f, indent=1)
    print(f"{len(rows)} rows, {args.episodes} episodes each, in {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()

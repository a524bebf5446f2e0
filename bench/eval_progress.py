"""Where closed-loop episodes fail: how far along each task's scripted plan they got, from `echo-eval`'s log.

    python bench/eval_progress.py results/table1.jsonl [--rows full,rgb] [--tasks umbrella,frame]

Per row, task and EV: the success rate, how many episodes stopped before each of the planner's waypoints (the
eef never came within 2 cm of it after the previous one; echo_model.policy.rollout.plan_progress) and the median
closest approach to the waypoint they stopped before (mm); "after all" counts failures that came near every
waypoint (the fingers or the object did not follow). The waypoints are named by the task's plan on seed 0.
"""
from __future__ import annotations

import argparse
import json
from collections import defaultdict

import numpy as np

from echo_data.sim.env import WristEnv
from echo_data.sim.tasks import make_task


def waypoint_labels(task: str) -> list[str]:
    env = WristEnv(make_task(task), resolution=32)
    try:
        env.reset_episode(0)
        return [w.label for w in env.task.plan(env)]
    finally:
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("logs", nargs="+")
    parser.add_argument("--rows", help="comma-separated row names (prefixes) to keep")
    parser.add_argument("--tasks", help="comma-separated tasks to keep")
    args = parser.parse_args()
    cells = defaultdict(list)
    for path in args.logs:
        with open(path) as f:
            for line in f:
                r = json.loads(line)
                if "plan_reached" not in r:
                    continue
                if args.rows and not any(r["row"].startswith(p) for p in args.rows.split(",")):
                    continue
                if args.tasks and r["task"] not in args.tasks.split(","):
                    continue
                cells[(r["task"], r["row"], float(r["ev"]))].append(r)
    if not cells:
        raise SystemExit(f"{', '.join(args.logs)}: no episodes with plan progress (logged by echo-eval since it "
                         f"records plan_reached); rerun the evaluation into a new log")
    labels = {}
    for (task, row, ev), episodes in sorted(cells.items()):
        if task not in labels:
            labels[task] = waypoint_labels(task)
            print(f"\n{task}: waypoints " + " | ".join(f"{k} {name}" for k, name in enumerate(labels[task])))
        stops = defaultdict(list)  # first missed waypoint -> closest approach to it (mm)
        failed_on_plan = 0  # failures that came near every waypoint
        for e in episodes:
            if e["success"]:
                continue
            if e["plan_reached"] < len(e["plan_closest_mm"]):
                stops[e["plan_reached"]].append(e["plan_closest_mm"][e["plan_reached"]])
            else:
                failed_on_plan += 1
        sr = 100 * np.mean([e["success"] for e in episodes])
        where = ", ".join([f"before {k}: {len(v)} ({np.median(v):.0f} mm)" for k, v in sorted(stops.items())]
                          + ([f"after all: {failed_on_plan}"] if failed_on_plan else []))
        print(f"  {row[:58]:58s} EV {ev:4g}  SR {sr:5.1f} % of {len(episodes):3d}  stopped {where or '-'}")


if __name__ == "__main__":
    main()

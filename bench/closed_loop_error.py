"""Next-target error on the states a closed loop visits: where a policy's offline error and its success part ways.

Offline errors (bench/event_use.py) are measured on demonstration frames; closed loop, the policy sees the frames
and event windows its own moves make. This bench rolls out one driver per pass through echo-eval's keystep loop
(held-out seeds `demo_seed(1000, i, 0)`, the run's sensors and step budget) and at every decision asks every judged
run for its target on the same moment. Each answer is scored against the target the planner would name there: the
first waypoint of the task's scripted plan the eef has not reached yet (in order, within 2 cm: echo-eval's
"plan_reached"). Driver `planner` walks the demonstrations' own path (the plan, one waypoint per decision), so its
pass is the offline error on held-out scenes measured at keystep frames; a run as driver gives the errors on the
states that run visits. The driver's own decisions are the ones echo-eval takes (same flow noise), so its pass
reproduces echo-eval's episodes. The event count of every window is reported beside.

    python bench/closed_loop_error.py runs/rgb runs/rgb+event runs/full --task laptop --task fridge --ev -4 \
        [--drivers planner runs/rgb ...] [--episodes 16] [--out error.json]
    python bench/closed_loop_error.py --report error.json   # the summary of a saved run again

Prints one line per driver x task x EV x judge: decisions scored, mean position error (mm) at the first decision
(no events yet, the same for every driver) and at the later ones, the gripper agreement at the later ones, and the
driver's successes; then per driver, over every task and EV, the later decisions' mean error of each judge and its
paired difference from the first judge's on the same decisions (+- 1.96 standard errors).
"""
from __future__ import annotations

import argparse
import json
from collections import defaultdict

import numpy as np

from echo_data.sim.demo import demo_seed
from echo_data.sim.env import WristEnv
from echo_data.sim.tasks import make_task
from echo_model.policy.closed_loop import open_run
from echo_model.policy.conventions import action_target
from echo_model.policy.eval_config import EvalConfig
from echo_model.policy.rollout import (MAX_KEYSTEP_QUERIES, PlannerPilot, PolicyPilot, plan_progress,
                                       planned_positions, run_keysteps, waypoint_from_action)

EVAL_SEED = 1000  # echo-eval's default --seed


class JudgedPilot:
    """Drives with `driver` (a run name or "planner") and records, at every decision, each judged pilot's target
    against the plan's next unreached waypoint. records: (judge, decision index, position error m, gripper agrees,
    events in the window)."""

    def __init__(self, driver: str, pilots: dict[str, PolicyPilot]):
        self.driver, self.pilots = driver, pilots
        self.planner = PlannerPilot() if driver == "planner" else None
        self.records: list[tuple[str, int, float, bool, int]] = []

    def begin(self, env: WristEnv, seed: int) -> None:
        for pilot in self.pilots.values():
            pilot.begin(env, seed)
        if self.planner:
            self.planner.begin(env, seed)
        self.plan = list(env.task.plan(env))
        self.plan_pos = planned_positions(env)
        self.decision = 0

    def next_waypoint(self, moment, env, previous):
        reached, _ = plan_progress(self.plan_pos, moment.positions)
        actions = {name: pilot.actions(moment)[0] for name, pilot in self.pilots.items()}
        if reached < len(self.plan_pos):
            for name, action in actions.items():
                target = action_target(action, moment.proprio["eef_pos"])
                error = float(np.linalg.norm(target.pos - self.plan_pos[reached]))
                self.records.append((name, self.decision, error, target.gripper == self.plan[reached].gripper,
                                     len(moment.events.t)))
        self.decision += 1
        if self.planner:
            return self.planner.next_waypoint(moment, env, previous)
        return waypoint_from_action(actions[self.driver], moment, env, previous)


def summarize(report: list[dict]) -> None:
    """Per driver, pooled over tasks and EVs: the decisions after the first, each judge's mean error (mm), its
    paired difference from the first judge's, the median events per window and the driver's successes."""
    judges = list(dict.fromkeys(r["judge"] for r in report))
    for driver in dict.fromkeys(r["driver"] for r in report):
        rows = [r for r in report if r["driver"] == driver and r["decision"] > 0]
        moments = defaultdict(dict)
        for r in rows:
            moments[(r["task"], r["ev"], r["episode"], r["decision"])][r["judge"]] = r["error_mm"]
        error = {j: np.array([m[j] for m in moments.values()]) for j in judges}
        wins = {(r["task"], r["ev"], r["episode"]): r["driver_success"] for r in report if r["driver"] == driver}
        line = f"driver {driver:22s} decisions {len(moments):4d} " + " ".join(
            f"{j} {error[j].mean():6.1f}" for j in judges)
        for j in judges[1:]:
            diff = error[j] - error[judges[0]]
            line += f" | {j} - first {diff.mean():+6.1f} +- {1.96 * diff.std(ddof=1) / np.sqrt(len(diff)):4.1f}"
        events = np.median([r["events"] for r in rows if r["judge"] == judges[0]])
        print(f"{line} | events/window median {events:.0f} | driver {sum(wins.values())}/{len(wins)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="*", help="echo-train policy runs to judge (keystep mode)")
    ap.add_argument("--report", help="print the summary of a JSON written by --out instead of rolling out")
    ap.add_argument("--drivers", nargs="+", default=None, help="'planner' and/or runs among the judged (default: all)")
    ap.add_argument("--task", action="append")
    ap.add_argument("--ev", action="append", type=float)
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--out", help="write every record as JSON here")
    a = ap.parse_args()
    if a.report:
        with open(a.report) as f:
            summarize(json.load(f))
        return
    if not (a.runs and a.task and a.ev):
        ap.error("name the runs, at least one --task and one --ev (or --report FILE)")
    runs = {path: open_run(path, "cpu") for path in a.runs}
    drivers = a.drivers or ["planner", *a.runs]
    unknown = [d for d in drivers if d != "planner" and d not in runs]
    if unknown:
        ap.error(f"--drivers {' '.join(unknown)}: a driver is 'planner' or one of the judged runs")
    report = []
    for task in a.task:
        first = runs[a.runs[0]]
        env = WristEnv(make_task(task), resolution=first.rgb_size[0])
        budget = first.step_budget(task, EvalConfig(tasks=(task,)).max_frames)
        for ev in a.ev:
            for driver in drivers:
                setup = first.sensor_setup(task, ev)
                per_judge, wins = defaultdict(list), 0
                for i in range(a.episodes):
                    pilots = {p: PolicyPilot(r.model, make_task(task).instruction) for p, r in runs.items()}
                    pilot = JudgedPilot(driver, pilots)
                    rollout = run_keysteps(env, pilot, setup, demo_seed(EVAL_SEED, i, 0), MAX_KEYSTEP_QUERIES,
                                           budget)
                    wins += rollout.success
                    for judge, decision, error, grip, events in pilot.records:
                        per_judge[judge].append((decision, error, grip, events))
                        report.append({"driver": driver, "judge": judge, "task": task, "ev": ev, "episode": i,
                                       "decision": decision, "error_mm": 1000 * error, "gripper_agrees": grip,
                                       "events": events, "driver_success": rollout.success})
                for judge, rec in per_judge.items():
                    d, err, grip, events = (np.array(x) for x in zip(*rec))
                    later = d > 0
                    print(f"{task:8s} EV {ev:4g} driver {driver:22s} judge {judge:22s} decisions {len(d):4d}  "
                          f"first {1000 * err[~later].mean():6.1f} mm  later {1000 * err[later].mean():6.1f} mm  "
                          f"gripper {grip[later].mean():.2f}  events/window median {np.median(events[later]):7.0f}  "
                          f"driver {wins}/{a.episodes}", flush=True)
        env.close()
    summarize(report)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(report, f)


if __name__ == "__main__":
    main()

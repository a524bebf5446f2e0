"""What the planner's labels on stored rollouts say (`echo-eval collect`), and how their event windows compare.

    python bench/rollout_labels.py rollouts/rgb+event-s0/laptop_ev-4 ... [--demos data/laptop_ev-4 ...]

Per rollout dataset: the relabelled keysteps, how many name each plan waypoint, what the "in-order" relabel rule
would have named at the same decisions (from the stored eef path and gripper commands), and the share named behind the
plan: a waypoint earlier than one the eef had already come within 2 cm of (in any order) by the decision's frame.
For every dataset given (rollouts and --demos): the median number of events per keystep segment.
"""
from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

from echo_data.api import EchoDataset
from echo_data.sim.env import WristEnv
from echo_data.sim.planner import GRIPPER_OPEN
from echo_data.sim.tasks import make_task
from echo_model.policy.relabel import PlanPath, done_in_order, planner_answer
from echo_model.policy.rollout import PLAN_REACH_M
from echo_model.policy.samples import EpisodeTables


def segment_events(ds: EchoDataset) -> float:
    """Median events per keystep segment over the dataset's episodes."""
    counts = []
    for i in range(len(ds.episodes)):
        ep = ds.episode(i)
        bounds = np.searchsorted(ep.events().t, ep.t_us[ep.keysteps.column("frame").to_numpy()])
        counts += np.diff(bounds).tolist()
    return float(np.median(counts))


def label_counts(ds: EchoDataset) -> tuple[int, Counter, Counter, int]:
    """(relabelled keysteps, keysteps per plan waypoint label, the same by the in-order rule, keysteps named behind
    the plan)."""
    task = ds.meta["config"]["task"]
    env = WristEnv(make_task(task), resolution=ds.rgb_size[0])
    labels, in_order, behind, total = Counter(), Counter(), 0, 0
    try:
        for i in range(len(ds.episodes)):
            ep = ds.episode(i)
            env.reset_episode(int(ep.info["seed"]))
            path = PlanPath.of(env)
            plan, plan_pos = path.plan, path.pos
            tables = EpisodeTables.read(ep)
            actions = np.stack(ep.steps.column("action").to_pylist())
            for k in range(1, len(tables.keystep_frame)):
                frame = tables.keystep_frame[k - 1]  # the decision whose answer is keystep k's target
                answer = int(np.argmin(np.linalg.norm(plan_pos - tables.target_pos[k], axis=1)))
                passed = [w for w, p in enumerate(plan_pos)
                          if np.linalg.norm(tables.eef_pos[: frame + 1] - p, axis=1).min() <= PLAN_REACH_M]
                labels[plan[answer].label] += 1
                command = float(actions[frame - 1, 6]) if frame else GRIPPER_OPEN
                positions = tables.eef_pos[: frame + 1]
                rule = planner_answer(plan, done_in_order(path, positions, 0), positions[-1], plan_pos[0], command)
                in_order["done" if rule is None else plan[rule].label] += 1
                behind += int(bool(passed) and answer < max(passed))
                total += 1
    finally:
        env.close()
    return total, labels, in_order, behind


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("rollouts", nargs="+", help="datasets written by echo-eval collect")
    parser.add_argument("--demos", nargs="*", default=[], help="demonstration datasets to compare the windows with")
    args = parser.parse_args()
    for root in args.rollouts:
        ds = EchoDataset(root)
        total, labels, in_order, behind = label_counts(ds)
        named = ", ".join(f"{label} {n}" for label, n in labels.most_common())
        rule = ", ".join(f"{label} {n}" for label, n in in_order.most_common())
        print(f"{root}: {total} relabelled keysteps ({named}; in order: {rule}); behind the plan "
              f"{behind / max(total, 1):.0%}; "
              f"median events per segment {segment_events(ds):.0f}")
    for root in args.demos:
        print(f"{root}: median events per segment {segment_events(EchoDataset(root)):.0f}")


if __name__ == "__main__":
    main()

"""Scripted demos: success rate per task and where the wall time goes, with robosuite's stock rendering as baseline.

    python bench/demos.py [--seeds 20] [--resolution 128] [--tasks laptop,plants] [--generate-seeds 1] [--repeats 2]
    (--seeds 0 runs only part 3, --generate-seeds 0 only parts 1 and 2)

1. Every task runs `--seeds` episodes (seeds 0..N-1) rendering its 20 Hz wrist frames; success must be >= 95% per
   task. Wall time per episode is split into physics (robosuite controller + MuJoCo substeps), rendering, and our
   own code (planner, task logic, state readout, bookkeeping).
2. Rendering against the baseline: the same frames rendered by an environment with robosuite's stock settings
   (floor reflections, 4x multisampling, no culling), in the same run; the ratio is stock time / our time.
3. The generate pipeline on `--generate-seeds` episodes per task at -4 EV with `--sampling` (generate's default):
   sub-frame renders feeding the event simulator; the rest of the time is the sensor models and our code. Its
   baseline, in the same run and on the same seeds (interleaved): the same episodes with physics and one render per
   RGB frame only; each is the best of `--repeats` runs.
   Target: generate within 2x of the baseline's wall time on every task.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from echo_data.pipeline.wrist_sensors import DEFAULT_SAMPLING, SensorSetup, WristSensors
from echo_data.sensors import SAMPLINGS
from echo_data.sim.demo import FrameSink, run_demo
from echo_data.sim.env import SUBSTEP_US, WristEnv
from echo_data.sim.tasks import TASKS, make_task

SUCCESS_TARGET = 0.95
GENERATE_TARGET = 2.0  # generate's wall time / (physics + one render per RGB frame)


def bench_success(name: str, seeds: int, resolution: int) -> dict:
    env = WristEnv(make_task(name), resolution=resolution)
    env.timer.physics = env.timer.render = 0.0
    wall, wins, frames, lost = 0.0, 0, 0, 0
    for seed in range(seeds):
        start = time.perf_counter()
        demo = run_demo(env, seed, FrameSink())
        wall += time.perf_counter() - start
        wins += demo.success
        frames += demo.num_frames
        lost += int((demo.keystep_target_share < 0.005).sum())
    physics, render = env.timer.physics, env.timer.render
    return {"task": name, "success": wins / seeds, "frames": frames / seeds, "keysteps": make_task(name).num_keysteps,
            "lost": lost / seeds, "physics": physics / seeds, "render": render / seeds,
            "ours": (wall - physics - render) / seeds, "wall": wall / seeds, "render_per_frame": render / frames}


def bench_stock_render(name: str, resolution: int, frames: int = 40) -> float:
    """Seconds per wrist frame with robosuite's stock rendering, on the first `frames` frames of seed 0."""
    env = WristEnv(make_task(name), resolution=resolution, fast_render=False)
    env.timer.render = 0.0
    demo = run_demo(env, 0, FrameSink(), max_frames=frames)
    return env.timer.render / demo.num_frames


def bench_generate(name: str, seeds: int, resolution: int, sampling: str, repeats: int) -> dict:
    """Per seed, the best of `repeats` interleaved runs of the baseline (frames only) and of generate's loop."""
    env = WristEnv(make_task(name), resolution=resolution)
    setup = SensorSetup.from_preset(-4.0, "default", sampling)
    wall = {"generate": 0.0, "frames": 0.0}
    physics = render = 0.0
    samples, frames, events = 0, 0, 0
    for seed in range(seeds):
        best = {"generate": (float("inf"), 0.0, 0.0), "frames": (float("inf"), 0.0, 0.0)}
        for _ in range(repeats):
            start = time.perf_counter()
            run_demo(env, seed, FrameSink(), target_share=False)
            best["frames"] = min(best["frames"], (time.perf_counter() - start, 0.0, 0.0))
            sensors = WristSensors(setup, resolution, SUBSTEP_US, episode_seed=seed)
            env.timer.physics = env.timer.render = 0.0
            start = time.perf_counter()
            demo = run_demo(env, seed, sensors, target_share=False)
            best["generate"] = min(best["generate"], (time.perf_counter() - start, env.timer.physics, env.timer.render))
        wall["frames"] += best["frames"][0]
        wall["generate"] += best["generate"][0]
        physics, render = physics + best["generate"][1], render + best["generate"][2]
        samples += sensors.num_samples
        frames += demo.num_frames
        events += len(sensors.events)
    return {"task": name, "wall": wall["generate"] / seeds, "physics": physics / seeds, "render": render / seeds,
            "rest": (wall["generate"] - physics - render) / seeds, "samples_per_frame": samples / frames,
            "events": events / seeds, "baseline": wall["frames"] / seeds}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--generate-seeds", type=int, default=1)
    parser.add_argument("--sampling", default=DEFAULT_SAMPLING, choices=list(SAMPLINGS))
    parser.add_argument("--repeats", type=int, default=2, help="part 3: best of this many runs of each episode")
    args = parser.parse_args()
    names = args.tasks.split(",")

    ok = True
    if args.seeds:
        print(f"1) scripted demos, {args.seeds} seeds per task, wrist {args.resolution}x{args.resolution} at 20 Hz; "
              f"seconds per episode")
        print("| task | success | keysteps | frames | keysteps out of sight | physics s | rendering s | our code s | "
              "total s | stock render / ours |")
        print("|---|---|---|---|---|---|---|---|---|---|")
    for name in names if args.seeds else []:
        r = bench_success(name, args.seeds, args.resolution)
        stock = bench_stock_render(name, args.resolution)
        ok &= r["success"] >= SUCCESS_TARGET
        print(f"| {name} | {100 * r['success']:.0f}% | {r['keysteps']} | {r['frames']:.0f} | {r['lost']:.1f} | "
              f"{r['physics']:.2f} | {r['render']:.2f} | {r['ours']:.2f} | {r['wall']:.2f} | "
              f"{stock / r['render_per_frame']:.1f}x ({1e3 * stock:.1f} vs {1e3 * r['render_per_frame']:.1f} ms) |",
              flush=True)
    fast = True
    if args.generate_seeds:
        print(f"\n2) generate pipeline at -4 EV ({args.generate_seeds} episode per task, --sampling "
              f"{args.sampling}): seconds per episode; baseline = physics + one render per RGB frame")
        print("| task | renders per frame | events | physics s | rendering s | sensors + our code s | total s | "
              "baseline s | total / baseline |")
        print("|---|---|---|---|---|---|---|---|---|")
        for name in names:
            g = bench_generate(name, args.generate_seeds, args.resolution, args.sampling, args.repeats)
            fast &= g["wall"] <= GENERATE_TARGET * g["baseline"]
            print(f"| {name} | {g['samples_per_frame']:.1f} | {g['events']:.0f} | {g['physics']:.2f} | "
                  f"{g['render']:.2f} | {g['rest']:.2f} | {g['wall']:.2f} | {g['baseline']:.2f} | "
                  f"{g['wall'] / g['baseline']:.2f}x |", flush=True)
    if args.seeds:
        print(f"\nsuccess >= {100 * SUCCESS_TARGET:.0f}% on every task: {'PASS' if ok else 'FAIL'}")
    if args.generate_seeds:
        print(f"generate within {GENERATE_TARGET:g}x of physics + one render per frame on every task: "
              f"{'PASS' if fast else 'FAIL'}")


if __name__ == "__main__":
    main()

"""Event simulator throughput next to a plain per-pixel loop, and the sensors' share of generate's wall time.

    python bench/events.py                 # MUJOCO_GL=egl by default; MUJOCO_GL=osmesa renders on the CPU
    python bench/events.py --no-robosuite  # throughput only

1. A 128x128 moving texture sampled every 6.25 ms (8 sub-frames per 20 Hz control step): frames/s and events/s of
   EventSimulator for each preset, and of ReferenceEsim (ESIM's loop, one pixel at a time in Python) on the same
   frames with the ideal preset, whose output must be identical. Prints the speed-up.
2. A stock robosuite Lift scene with the wrist camera robot0_eye_in_hand at 128x128 under a fast scripted wrist
   motion: physics + controller per control step, rendering per sub-frame, and the sensors (sRGB -> linear,
   -4 EV, luminance, the default-preset event step, the adaptive sampling rule per sub-frame; the RGB camera
   model once per control step) on those rendered frames. Prints the sensors' share of the wall time for 2, 5 and
   8 sub-frames per control step, measured, and projected for GPU rendering at --gpu-render-fps.
3. generate's own recording loop (echo_data.sim.demo.run_demo with echo_data.sensors.wrist, which samples
   with the adaptive rule down to every physics substep) on one episode of --task: the sensors' share of its wall
   time, measured, and with its render time rescaled to --gpu-render-fps.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from echo_data.sensors import (AdaptiveSampler, CameraConfig, EventConfig, EventSimulator, RgbCamera,
                               apply_exposure, luminance, srgb_to_linear)
from echo_data.sensors.reference import ReferenceEsim

SIZE = 128
CONTROL_STEP_US = 50_000  # 20 Hz
SUBSTEP_US = 2_000  # robosuite's 500 Hz physics
EV = -4.0


def texture_frames(n: int, dt_us: int, speed_px_s: float = 120.0, seed: int = 0) -> list[np.ndarray]:
    """(SIZE, SIZE) float32 linear frames of a random multi-scale texture moving diagonally."""
    rng = np.random.default_rng(seed)
    k = rng.uniform(0.05, 0.8, (12, 2))
    phase = rng.uniform(0, 2 * np.pi, 12)
    y, x = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64)
    frames = []
    for i in range(n):
        shift = speed_px_s * i * dt_us * 1e-6
        s = sum(np.sin(k[j, 0] * (x - shift) + k[j, 1] * (y - 0.6 * shift) + phase[j]) for j in range(12)) / 4
        frames.append(np.clip(0.45 + 0.4 * np.tanh(s), 0.01, 1.0).astype(np.float32))
    return frames


def time_simulator(frames: list[np.ndarray], dt_us: int, config: EventConfig, repeats: int = 3):
    """Best-of-repeats seconds per step and events per step of EventSimulator over the frames."""
    best, events = np.inf, 0
    for _ in range(repeats):
        sim = EventSimulator(SIZE, SIZE, config)
        sim.reset(frames[0], 0)
        start = time.perf_counter()
        events = sum(len(sim.step(f, i * dt_us)[0]) for i, f in enumerate(frames[1:], start=1))
        best = min(best, time.perf_counter() - start)
    steps = len(frames) - 1
    return best / steps, events / steps


def throughput(num_frames: int) -> None:
    dt_us = CONTROL_STEP_US // 8
    frames = texture_frames(num_frames, dt_us)
    print(f"== event simulator, {SIZE}x{SIZE} moving texture, one sample every {dt_us} us, {num_frames} samples")
    print(f"{'':18s}{'ms/frame':>10s}{'frames/s':>12s}{'events/frame':>14s}{'events/s':>12s}")
    results = {}
    for preset in EventConfig.PRESETS:
        per_step, per_frame = time_simulator(frames, dt_us, EventConfig.preset(preset))
        results[preset] = per_step
        print(f"{'EventSimulator ' + preset:18s}{per_step * 1e3:10.3f}{1 / per_step:12.0f}{per_frame:14.0f}"
              f"{per_frame / per_step:12.3g}")

    ideal = EventConfig.preset("ideal")
    sim = EventSimulator(SIZE, SIZE, ideal)
    reference = ReferenceEsim(sim.c_on, sim.c_off, ideal.refractory_us, ideal.log_eps)
    sim.reset(frames[0], 0)
    reference.reset(frames[0], 0)
    ref_steps = min(6, num_frames - 1)
    identical, ref_events, ref_seconds = True, 0, 0.0
    for i, f in enumerate(frames[1:ref_steps + 1], start=1):
        ours = sim.step(f, i * dt_us)
        start = time.perf_counter()
        theirs = reference.step(f, i * dt_us)
        ref_seconds += time.perf_counter() - start
        identical &= all(np.array_equal(a, b) for a, b in zip(ours, theirs))
        ref_events += len(theirs[0])
    ref_step = ref_seconds / ref_steps
    print(f"{'ReferenceEsim':18s}{ref_step * 1e3:10.1f}{1 / ref_step:12.1f}{ref_events / ref_steps:14.0f}"
          f"{ref_events / ref_seconds:12.3g}")
    print(f"speed-up of the compiled kernel over the per-pixel loop (ideal preset, same frames): "
          f"{ref_step / results['ideal']:.0f}x; outputs identical: {identical}")


def wrist_action(t_s: float, dim: int) -> np.ndarray:
    """A fast sweeping wrist motion for the OSC_POSE arm controller: translate and rotate on sines, gripper open."""
    w = 2 * np.pi * 0.8
    a = np.zeros(dim)
    a[:6] = [0.4 * np.sin(w * t_s), 0.4 * np.cos(w * t_s), 0.2 * np.sin(2 * w * t_s),
             0.3 * np.sin(1.3 * w * t_s), 0.3 * np.cos(0.9 * w * t_s), 0.4 * np.sin(1.7 * w * t_s)]
    a[-1] = -1.0
    return a


def rendered_episode(control_steps: int, subframes: int):
    """Runs the Lift scene like generate does (physics substeps, a wrist render every few substeps).

    Returns (wrist frames (uint8), their times in us, physics seconds per control step, render seconds per frame).
    """
    import robosuite

    env = robosuite.make("Lift", robots="Panda", has_renderer=False, has_offscreen_renderer=True,
                         use_camera_obs=False, use_object_obs=False, camera_names="robot0_eye_in_hand",
                         camera_heights=SIZE, camera_widths=SIZE, control_freq=20, hard_reset=False)
    env.reset()
    substeps = int(round(env.control_timestep / env.model_timestep))
    every = substeps // subframes
    frames, times, physics, render = [], [], 0.0, 0.0
    t_us = 0

    def capture():
        nonlocal render
        start = time.perf_counter()
        img = env.sim.render(width=SIZE, height=SIZE, camera_name="robot0_eye_in_hand")[::-1]
        render += time.perf_counter() - start
        frames.append(np.ascontiguousarray(img))
        times.append(t_us)

    capture()
    for step in range(control_steps):
        action = wrist_action(step * env.control_timestep, env.action_dim)
        for i in range(substeps):
            start = time.perf_counter()
            env.sim.forward()
            env._pre_action(action, i == 0)  # robosuite's own substep loop (MujocoEnv.step), split to render
            env.sim.step()
            physics += time.perf_counter() - start
            t_us += SUBSTEP_US
            if (i + 1) % every == 0 and len(frames) < (step + 1) * subframes + 1:
                capture()
    env.close()
    return frames, np.array(times), physics / control_steps, render / len(frames)


def sensor_costs(frames: list[np.ndarray], times: np.ndarray, per_control_step: int, repeats: int = 3):
    """Best-of-repeats seconds per sub-frame (events, default preset) and per control step (RGB camera)."""
    config = EventConfig.preset("default")
    sampler = AdaptiveSampler()
    best_sub, best_rgb, events, predicted = np.inf, np.inf, 0, []
    for _ in range(repeats):
        sim = EventSimulator(SIZE, SIZE, config)
        camera = RgbCamera(CameraConfig())
        sim.reset(luminance(apply_exposure(srgb_to_linear(frames[0]), EV)), int(times[0]))
        events, predicted, sub, rgb = 0, [], 0.0, 0.0
        for i in range(1, len(frames)):
            start = time.perf_counter()
            exposed = apply_exposure(srgb_to_linear(frames[i]), EV)
            prev_log = sim.log_frame
            events += len(sim.step(luminance(exposed), int(times[i]))[0])
            predicted.append(sampler.next_interval_us(prev_log, sim.log_frame, int(times[i] - times[i - 1]),
                                                      SUBSTEP_US))
            sub += time.perf_counter() - start
            if i % per_control_step == 0:
                start = time.perf_counter()
                camera.capture(exposed)
                rgb += time.perf_counter() - start
        best_sub = min(best_sub, sub / (len(frames) - 1))
        best_rgb = min(best_rgb, rgb / ((len(frames) - 1) // per_control_step))
    return best_sub, best_rgb, events / (len(frames) - 1), np.array(predicted)


def generate_share(control_steps: int, gpu_render_fps: float) -> None:
    gl = os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("PYOPENGL_PLATFORM", gl)
    subframes = 5  # every 5 physics substeps = 10 ms
    print(f"\n== generate's wall time: robosuite Lift, wrist camera {SIZE}x{SIZE}, MUJOCO_GL={gl}, "
          f"{control_steps} control steps with {subframes} sub-frames each")
    try:
        frames, times, physics, render = rendered_episode(control_steps, subframes)
    except Exception as exc:  # no GL context on this machine: say how to get one
        print(f"rendering unavailable ({type(exc).__name__}: {exc}); rerun with MUJOCO_GL=egl on a GPU machine or "
              f"MUJOCO_GL=osmesa (apt-get install libosmesa6) on a CPU")
        return
    sub, rgb, events, predicted = sensor_costs(frames, times, subframes)
    print(f"physics + controller {physics * 1e3:.2f} ms per control step; rendering {render * 1e3:.2f} ms per "
          f"sub-frame; sensors {sub * 1e3:.3f} ms per sub-frame ({events:.0f} events, default preset, {EV:+g} EV) "
          f"+ RGB camera {rgb * 1e3:.3f} ms per control step")
    q10, q50, q90 = np.percentile(predicted, [10, 50, 90]) / 1e3
    print(f"adaptive rule on this motion (min {AdaptiveSampler().min_rate_hz:g} Hz, lambda "
          f"{AdaptiveSampler().max_log_step:g}, floor one substep): next interval 10/50/90th percentile "
          f"{q10:.1f}/{q50:.1f}/{q90:.1f} ms, i.e. {CONTROL_STEP_US / 1e3 / q50:.1f} sub-frames per control step "
          f"at the median")
    print(f"{'sub-frames':>11s}{'render ms':>11s}{'physics ms':>12s}{'sensors ms':>12s}{'share':>8s}  rendering")
    for label, render_s in ((f"measured, {gl}", render), (f"projected, {gpu_render_fps:g} fps", 1 / gpu_render_fps)):
        for n in (2, 5, 8):
            sensors = n * sub + rgb
            total = n * render_s + physics + sensors
            print(f"{n:11d}{n * render_s * 1e3:11.1f}{physics * 1e3:12.1f}{sensors * 1e3:12.2f}"
                  f"{sensors / total:8.1%}  {label}")


def generate_timed(control_steps: int, gpu_render_fps: float, task: str) -> None:
    """generate's own recording loop (echo_data.sensors.wrist + echo_data.sim.demo) on one episode."""
    try:
        from echo_data.sensors.wrist import SensorSetup, WristSensors
        from echo_data.sim.demo import run_demo
        from echo_data.sim.env import SUBSTEP_US as GENERATE_SUBSTEP_US
        from echo_data.sim.env import WristEnv
        from echo_data.sim.tasks import make_task
    except ImportError as exc:
        print(f"\n== generate timed directly: not available ({exc})")
        return
    gl = os.environ.get("MUJOCO_GL")
    print(f"\n== generate timed directly: task {task}, {EV:+g} EV, default preset, {control_steps} control steps, "
          f"MUJOCO_GL={gl}")
    env = WristEnv(make_task(task), SIZE)
    sink = WristSensors(SensorSetup.from_preset(EV, "default"), SIZE, GENERATE_SUBSTEP_US, episode_seed=0)
    clocks = {"sensors": 0.0, "wrist render": 0.0, "wrist renders": 0}

    def timed(fn, key, count=None):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            out = fn(*args, **kwargs)
            clocks[key] += time.perf_counter() - start
            if count:
                clocks[count] += 1
            return out
        return wrapper

    sink.sample = timed(sink.sample, "sensors")
    env.render_wrist = timed(env.render_wrist, "wrist render", "wrist renders")
    env.timer.physics = env.timer.render = 0.0
    start = time.perf_counter()
    run_demo(env, 0, sink, max_frames=control_steps + 1)
    wall = time.perf_counter() - start
    render, physics, sensors = env.timer.render, env.timer.physics, clocks["sensors"]
    other = wall - render - physics - sensors
    per_render = clocks["wrist render"] / clocks["wrist renders"]
    projected_render = render * (1 / gpu_render_fps) / per_render
    print(f"wall {wall:.2f} s: rendering {render:.2f} s ({clocks['wrist renders']} wrist renders, "
          f"{per_render * 1e3:.1f} ms each), physics {physics:.2f} s, sensors {sensors:.3f} s "
          f"({sink.num_samples} samples, {sensors / sink.num_samples * 1e3:.2f} ms each, {len(sink.events)} events), "
          f"other {other:.2f} s")
    print(f"sensors' share of generate's wall time: {sensors / wall:.1%} measured; "
          f"{sensors / (projected_render + physics + sensors + other):.1%} with rendering at {gpu_render_fps:g} fps")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=400, help="texture samples for the throughput part")
    parser.add_argument("--control-steps", type=int, default=12, help="control steps of the robosuite part")
    parser.add_argument("--gpu-render-fps", type=float, default=90.0,
                        help="wrist render rate on a GPU for the projected share (fastest rendering = worst case)")
    parser.add_argument("--task", default="umbrella", help="task of the directly timed generate episode")
    parser.add_argument("--no-robosuite", action="store_true", help="skip the parts that render")
    args = parser.parse_args()
    throughput(args.frames)
    if not args.no_robosuite:
        generate_share(args.control_steps, args.gpu_render_fps)
        generate_timed(args.control_steps, args.gpu_render_fps, args.task)


if __name__ == "__main__":
    main()

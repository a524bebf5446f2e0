"""The event presets against v2e's own EventEmulator on the same recorded wrist samples, at 0 and -4 EV.

    python bench/v2e_compare.py record DIR [--samples 3072] [--resolution 128]     (this project's venv)
    V2E/bin/python bench/v2e_compare.py v2e DIR --v2e PATH/TO/v2e [--seed 1]       (a venv with v2e's deps)
    python bench/v2e_compare.py compare DIR                                         (this project's venv)

1. `record`: the first --samples physics substeps (2 ms apart) of umbrella episode seed 0, every one rendered:
   DIR/luminance.npy (N, R, R) float32 linear Rec.709 luminance at nominal light, DIR/t_us.npy (N,) int64.
2. `v2e`: feeds 255 * luminance * 2**ev (v2e's 0..255 input, in float) at t_us / 1e6 s to v2ecore.emulator.EventEmulator
   with v2e's command-line defaults (v2e_args.py: thresholds 0.2 +- 0.03, cutoff 300 Hz, leak 0.01 Hz, shot noise
   0.001 Hz, refractory 0.5 ms) on the CPU, and writes DIR/v2e_ev<ev>.json (ON and OFF counts). This step imports
   nothing from this project: get v2e with `git clone https://github.com/SensorsINI/v2e` and run it from a venv
   holding `torch numpy opencv-python-headless h5py screeninfo easygui engineering-notation numba dv-processing`
   (what v2ecore/emulator.py imports).
3. `compare`: runs every EventConfig preset on the same samples and prints its counts against v2e's: the `v2e`
   preset must come within 10% of v2e's event count at both exposures and within 0.1 of its -4 / 0 EV count ratio.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

EXPOSURES = (0.0, -4.0)
COUNT_TOLERANCE = 0.10
RATIO_TOLERANCE = 0.1
# v2e_args.py's defaults for the DVS model
V2E_DEFAULTS = dict(pos_thres=0.2, neg_thres=0.2, sigma_thres=0.03, cutoff_hz=300.0, leak_rate_hz=0.01,
                    shot_noise_rate_hz=0.001, refractory_period_s=0.0005, leak_jitter_fraction=0.1,
                    noise_rate_cov_decades=0.1)


def record(out: Path, samples: int, resolution: int) -> None:
    from echo_data.sensors import luminance, srgb_to_linear
    from echo_data.sim.demo import run_demo
    from echo_data.sim.env import SUBSTEPS, WristEnv
    from echo_data.sim.tasks import make_task

    class EverySubstep:
        def __init__(self) -> None:
            self.frames: list[np.ndarray] = []
            self.times: list[int] = []

        def wants(self, t_us: int) -> bool:
            return True

        def sample(self, image: np.ndarray, t_us: int, is_frame: bool) -> None:
            self.frames.append(luminance(srgb_to_linear(image)))
            self.times.append(t_us)

    sink = EverySubstep()
    run_demo(WristEnv(make_task("umbrella"), resolution=resolution), 0, sink, max_frames=2 + samples // SUBSTEPS)
    out.mkdir(parents=True, exist_ok=True)
    np.save(out / "luminance.npy", np.stack(sink.frames[:samples]))
    np.save(out / "t_us.npy", np.array(sink.times[:samples], np.int64))
    print(f"recorded {min(samples, len(sink.times))} samples {resolution}x{resolution} -> {out}")


def run_v2e(out: Path, v2e_path: Path, seed: int) -> None:
    sys.path.insert(0, str(v2e_path))
    from v2ecore.emulator import EventEmulator  # noqa: E402  (v2e's own code, from the checkout given)

    frames, t_us = np.load(out / "luminance.npy", mmap_mode="r"), np.load(out / "t_us.npy")
    for ev in EXPOSURES:
        emulator = EventEmulator(**V2E_DEFAULTS, seed=seed, device="cpu")
        gain = 255.0 * 2.0 ** ev
        on = off = 0
        start = time.perf_counter()
        for frame, t in zip(frames, t_us):
            events = emulator.generate_events(np.asarray(frame, np.float64) * gain, float(t) * 1e-6)
            if events is not None and len(events):
                on += int((events[:, 3] > 0).sum())
                off += int((events[:, 3] < 0).sum())
        record = {"ev": ev, "on": on, "off": off, "samples": int(len(t_us)), "seed": seed,
                  "seconds": time.perf_counter() - start, "settings": V2E_DEFAULTS}
        (out / f"v2e_ev{ev:g}.json").write_text(json.dumps(record, indent=1))
        print(f"v2e at {ev:g} EV: {on} ON + {off} OFF events in {record['seconds']:.0f} s")


def run_ours(frames: np.ndarray, t_us: np.ndarray, ev: float, preset: str) -> tuple[int, int]:
    from echo_data.sensors import EventConfig, EventSimulator, apply_exposure

    sim = EventSimulator(frames.shape[1], frames.shape[2], EventConfig.preset(preset))
    sim.reset(apply_exposure(frames[0], ev), int(t_us[0]))
    on = off = 0
    for frame, t in zip(frames[1:], t_us[1:]):
        p = sim.step(apply_exposure(frame, ev), int(t))[3]
        on += int((p > 0).sum())
        off += len(p) - int((p > 0).sum())
    return on, off


def compare(out: Path) -> bool:
    from echo_data.sensors import EventConfig

    frames, t_us = np.load(out / "luminance.npy"), np.load(out / "t_us.npy")
    theirs = {ev: json.loads((out / f"v2e_ev{ev:g}.json").read_text()) for ev in EXPOSURES}
    v2e_total = {ev: theirs[ev]["on"] + theirs[ev]["off"] for ev in EXPOSURES}
    v2e_ratio = v2e_total[-4.0] / v2e_total[0.0]
    print(f"{len(t_us)} samples {frames.shape[1]}x{frames.shape[2]}, {(t_us[-1] - t_us[0]) / 1e6:.2f} s of umbrella "
          f"episode seed 0; v2e seed {theirs[0.0]['seed']}")
    print("| preset | 0 EV events | vs v2e | ON/OFF | -4 EV events | vs v2e | ON/OFF | -4 / 0 EV |")
    print("|---|---|---|---|---|---|---|---|")
    print(f"| v2e EventEmulator | {v2e_total[0.0]} | | {theirs[0.0]['on'] / max(theirs[0.0]['off'], 1):.2f} | "
          f"{v2e_total[-4.0]} | | {theirs[-4.0]['on'] / max(theirs[-4.0]['off'], 1):.2f} | {v2e_ratio:.3f} |")
    ok = True
    for preset in EventConfig.PRESETS:
        counts = {ev: run_ours(frames, t_us, ev, preset) for ev in EXPOSURES}
        total = {ev: sum(counts[ev]) for ev in EXPOSURES}
        rel = {ev: total[ev] / v2e_total[ev] - 1 for ev in EXPOSURES}
        ratio = total[-4.0] / total[0.0]
        print(f"| {preset} | {total[0.0]} | {100 * rel[0.0]:+.1f}% | {counts[0.0][0] / max(counts[0.0][1], 1):.2f} | "
              f"{total[-4.0]} | {100 * rel[-4.0]:+.1f}% | {counts[-4.0][0] / max(counts[-4.0][1], 1):.2f} | "
              f"{ratio:.3f} |", flush=True)
        if preset == "v2e":
            ok = all(abs(r) <= COUNT_TOLERANCE for r in rel.values()) and abs(ratio - v2e_ratio) <= RATIO_TOLERANCE
    print(f"\nv2e preset within {100 * COUNT_TOLERANCE:.0f}% of v2e's counts and {RATIO_TOLERANCE} of its -4/0 EV "
          f"ratio: {'PASS' if ok else 'FAIL'}")
    return ok


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("record")
    p.add_argument("dir", type=Path)
    p.add_argument("--samples", type=int, default=3072)
    p.add_argument("--resolution", type=int, default=128)
    p = sub.add_parser("v2e")
    p.add_argument("dir", type=Path)
    p.add_argument("--v2e", type=Path, required=True, help="a checkout of github.com/SensorsINI/v2e")
    p.add_argument("--seed", type=int, default=1)
    p = sub.add_parser("compare")
    p.add_argument("dir", type=Path)
    args = parser.parse_args()
    if args.command == "record":
        record(args.dir, args.samples, args.resolution)
    elif args.command == "v2e":
        run_v2e(args.dir, args.v2e, args.seed)
    else:
        sys.exit(0 if compare(args.dir) else 1)


if __name__ == "__main__":
    main()

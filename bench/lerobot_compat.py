"""Does LeRobot itself read our export? (not run in CI: it installs lerobot, several GB)

    python bench/lerobot_compat.py VENV [--work DIR] [--task laptop] [--episodes 2] [--resolution 64]

Generates a small dataset with `echo-data generate`, exports it with `export-lerobot`, builds VENV with
`pip install lerobot==0.4.4` unless it exists (lerobot 0.4 needs torch < 2.11, so it cannot share our venv), loads
the export there with `LeRobotDataset(repo_id, root=OUT)` with each video backend that works (torchcodec needs
FFmpeg's shared libraries on the system, e.g. Debian's libavcodec59; pyav needs nothing), also with
delta_timestamps (an action chunk), and compares every frame with the source dataset: states, actions, event
volumes and t_us exactly, wrist images within the H.264 codec's error.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

LEROBOT = "lerobot==0.4.4"
REPO_ID = "local/echo-compat"
CHUNK = 10  # frames of the action chunk asked with delta_timestamps

# Runs inside the lerobot venv: loads the export and saves what LeRobot returns, per backend.
CHILD = r'''
import json, sys, time, traceback
import numpy as np
root, repo_id, out_dir, chunk = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
import lerobot, torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
report = {"lerobot": lerobot.__version__, "torch": torch.__version__, "backends": {}}
for backend in ("torchcodec", "pyav"):
    try:
        start = time.time()
        ds = LeRobotDataset(repo_id, root=root, video_backend=backend)
        items = [ds[i] for i in range(len(ds))]
        arrays = {k: np.stack([it[k].numpy() for it in items]) for k in
                  ("observation.images.wrist", "observation.state", "action", "observation.events", "t_us",
                   "timestamp", "episode_index", "frame_index")}
        fps = ds.fps
        chunked = LeRobotDataset(repo_id, root=root, video_backend=backend,
                                 delta_timestamps={"action": [i / fps for i in range(chunk)]})
        probe = [chunked[i] for i in (0, len(chunked) // 2, len(chunked) - 1)]
        arrays["chunk_action"] = np.stack([p["action"].numpy() for p in probe])
        arrays["chunk_pad"] = np.stack([p["action_is_pad"].numpy() for p in probe])
        np.savez(f"{out_dir}/{backend}.npz", **arrays)
        report["backends"][backend] = {"ok": True, "frames": len(ds), "episodes": ds.num_episodes,
                                       "tasks": sorted({it["task"] for it in items}), "seconds": time.time() - start,
                                       "stats_keys": sorted(ds.meta.stats)}
    except Exception as exc:
        report["backends"][backend] = {"ok": False, "error": f"{type(exc).__name__}: {str(exc).splitlines()[0][:300]}"}
print(json.dumps(report))
'''


def ensure_venv(venv: Path) -> Path:
    python = venv / "bin" / "python"
    if not python.exists():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(python), "-m", "pip", "install", LEROBOT], check=True)
    return python


def source_dataset(work: Path, task: str, episodes: int, resolution: int) -> Path:
    root = work / f"{task}_src"
    subprocess.run([str(Path(sys.executable).parent / "echo-data"), "generate", "--task", task, "--episodes", str(episodes),
                    "--resolution", str(resolution), "--ev", "-4", "--out", str(root)], check=True)
    return root


def ours(root: Path) -> dict[str, np.ndarray]:
    """What the export should hold, read from the source dataset: per frame in export order."""
    from echo_data.events import episode_volume
    from echo_data.export.steps import EpisodeSteps
    from echo_data.store import Dataset

    ds = Dataset(root)
    rgb, state, action, events, t_us = [], [], [], [], []
    for e in ds.episode_ids:
        ep = ds.episode(e)
        s = EpisodeSteps.of(ep)
        rgb.append(ep.rgb())
        state.append(np.concatenate([s.eef_pos, s.eef_quat, s.gripper[:, None], s.joints], axis=1))
        action.append(s.action)
        t_us.append(s.t_us - s.t_us[0])
        height, width = ds.event_size
        volumes = np.zeros((ep.num_frames, 6, height, width), np.float32)
        for f in range(1, ep.num_frames):
            volumes[f] = episode_volume(ep, int(ep.t_us[f - 1]), int(ep.t_us[f]))
        events.append(volumes)
    return {"rgb": np.concatenate(rgb), "state": np.concatenate(state), "action": np.concatenate(action),
            "events": np.concatenate(events), "t_us": np.concatenate(t_us)}


def decode_export(out: Path) -> np.ndarray:
    """(N, H, W, 3) uint8: every frame of the export's wrist videos decoded with PyAV, in the data's frame order."""
    import av
    import pyarrow.parquet as pq

    from echo_data.export import lerobot_format as fmt

    frames = []
    for path in sorted((out / "meta" / "episodes").rglob("*.parquet")):
        for row in pq.read_table(path).to_pylist():
            video = out / fmt.VIDEO_PATH.format(video_key=fmt.WRIST, chunk_index=row[f"videos/{fmt.WRIST}/chunk_index"],
                                                file_index=row[f"videos/{fmt.WRIST}/file_index"])
            with av.open(str(video)) as c:
                stream = c.streams.video[0]
                rate = float(stream.average_rate)
                all_frames = [f.to_ndarray(format="rgb24") for f in c.decode(stream)]
            first = round(row[f"videos/{fmt.WRIST}/from_timestamp"] * rate)
            frames.extend(all_frames[first: first + row["length"]])
    return np.stack(frames)


def compare(want: dict, got: dict, decoded: np.ndarray) -> dict:
    images = np.rint(got["observation.images.wrist"].transpose(0, 2, 3, 1) * 255).astype(int)
    err = np.abs(images - want["rgb"].astype(int))
    mse = ((images - want["rgb"].astype(float)) ** 2).mean()
    return {
        "frames": len(images),
        "state_equal": bool(np.array_equal(got["observation.state"], want["state"], equal_nan=True)),
        "action_equal": bool(np.array_equal(got["action"], want["action"], equal_nan=True)),
        "events_equal": bool(np.array_equal(got["observation.events"], want["events"])),
        "t_us_equal": bool(np.array_equal(got["t_us"].reshape(-1), want["t_us"])),
        "timestamp_max_err_s": float(np.abs(got["timestamp"].reshape(-1) - want["t_us"] / 1e6).max()),
        "image_mean_abs_err": float(err.mean()), "image_max_abs_err": int(err.max()),
        "image_psnr_db": float(10 * np.log10(255 ** 2 / mse)) if mse else float("inf"),
        "images_equal_our_decode_of_frame_i": bool(np.array_equal(images, decoded)),
        "first_action_chunk_equal": bool(np.array_equal(got["chunk_action"][0], want["action"][:CHUNK])),
        "padded_steps_of_the_last_chunk": f"{int(got['chunk_pad'][-1].sum())} (expected {CHUNK - 1})",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("venv", type=Path, help="lerobot venv (created with pip install lerobot==0.4.4 if missing)")
    parser.add_argument("--work", type=Path, default=Path("out/lerobot_compat"))
    parser.add_argument("--task", default="laptop")
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--resolution", type=int, default=64)
    args = parser.parse_args()
    from echo_data.export.lerobot import export_lerobot

    args.work.mkdir(parents=True, exist_ok=True)
    python = ensure_venv(args.venv)
    src = source_dataset(args.work, args.task, args.episodes, args.resolution)
    out = args.work / "lerobot"
    shutil.rmtree(out, ignore_errors=True)  # a fresh export, timed
    start = time.time()
    result = export_lerobot(src, out)
    print(f"export: {result.episodes_written + result.episodes_skipped} episodes, {result.frames} frames in "
          f"{time.time() - start:.1f} s; {sum(p.stat().st_size for p in out.rglob('*') if p.is_file()) / 2**20:.1f} MiB")
    child = args.work / "lerobot_child.py"
    child.write_text(CHILD)
    run = subprocess.run([str(python), str(child), str(out), REPO_ID, str(args.work), str(CHUNK)],
                         capture_output=True, text=True)
    if run.returncode:
        sys.exit(f"lerobot child failed:\n{run.stderr[-3000:]}")
    report = json.loads(run.stdout.strip().splitlines()[-1])
    print(f"lerobot {report['lerobot']}, torch {report['torch']}")
    want = ours(src)
    decoded = decode_export(out)
    for backend, r in report["backends"].items():
        if not r["ok"]:
            print(f"{backend}: could not load: {r['error']}")
            continue
        got = dict(np.load(args.work / f"{backend}.npz"))
        numbers = compare(want, got, decoded)
        print(f"{backend}: loaded {r['frames']} frames of {r['episodes']} episodes in {r['seconds']:.1f} s, "
              f"tasks {r['tasks']}")
        for key, value in numbers.items():
            print(f"  {key}: {value}")


if __name__ == "__main__":
    main()

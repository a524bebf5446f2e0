"""Pictures of a dataset: event frames drawn red (ON) / blue (OFF) and per-episode contact sheets."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from echo_data.store.episode import EventArrays
from echo_data.store.errors import DatasetError

ON_RGB = np.array([230, 40, 40], np.uint8)
OFF_RGB = np.array([40, 80, 230], np.uint8)
BACKGROUND_RGB = np.array([255, 255, 255], np.uint8)


def event_frame(events: EventArrays, height: int, width: int) -> np.ndarray:
    """(H, W, 3) uint8: each pixel coloured by the sign of its summed polarity (white where it nets to zero)."""
    net = np.zeros(height * width, np.int64)
    np.add.at(net, events.y.astype(np.int64) * width + events.x.astype(np.int64), events.p.astype(np.int64))
    net = net.reshape(height, width)
    image = np.empty((height, width, 3), np.uint8)
    image[:] = BACKGROUND_RGB
    image[net > 0] = ON_RGB
    image[net < 0] = OFF_RGB
    return image


def _label(image: np.ndarray, text: str) -> np.ndarray:
    out = image.copy()
    scale = max(0.3, image.shape[1] / 400)
    cv2.putText(out, text, (3, int(24 * scale) + 2), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 0), 1, cv2.LINE_AA)
    return out


def _frame_or_blank(ep, f: int) -> np.ndarray:
    """Frame f, or a gray panel of the event sensor's size in a dataset without RGB (a frame clock's tick)."""
    if ep.dataset.has_rgb:
        return ep.frame(f)
    return np.full((*ep.dataset.event_size, 3), 128, np.uint8)


def contact_sheet(ep, scale: int = 2, voxels: bool = False, external: np.ndarray | None = None) -> np.ndarray:
    """(rows*H*scale, (2 + bins)*W*scale, 3) uint8: one row per keystep, its RGB frame beside the events of its
    segment, with voxels the stored voxel bins of that keystep, and external (K, h, w, 3) views after them."""
    from echo_data.events import voxel_image

    H, W = ep.dataset.rgb_size if ep.dataset.has_rgb else ep.dataset.event_size
    He, We = ep.dataset.event_size
    volumes = ep.voxels() if voxels else None
    if voxels and ep.dataset.stage_record("voxelize")["params"].get("window") != "keystep":
        raise DatasetError(ep.dataset.root, "the stored voxels are per frame", "voxelize with --window keystep to view them per keystep")
    rows = []
    for i, row in enumerate(ep.keysteps.to_pylist()):
        rgb = cv2.resize(_frame_or_blank(ep, row["frame"]), (W * scale, H * scale), interpolation=cv2.INTER_NEAREST)
        events = ep.events(row["segment_t0_us"], row["segment_t1_us"])
        ev = cv2.resize(event_frame(events, He, We), (W * scale, H * scale), interpolation=cv2.INTER_NEAREST)
        panels = [_label(rgb, f"k{row['keystep']} f{row['frame']}"), _label(ev, f"{len(events)} ev")]
        if volumes is not None:
            vox = voxel_image(volumes[i])
            panels.append(cv2.resize(vox, (vox.shape[1] * W * scale // We, H * scale), interpolation=cv2.INTER_NEAREST))
        if external is not None:
            panels.append(cv2.resize(external[i], (H * scale * external.shape[2] // external.shape[1], H * scale),
                                     interpolation=cv2.INTER_AREA))
        rows.append(np.concatenate(panels, axis=1))
    return np.concatenate(rows, axis=0)


def external_views(ep, camera: str, size: int) -> np.ndarray:
    """(K, size, size, 3) uint8 renders of an external sim camera at the episode's keysteps, by replaying its seed."""
    if ep.info["source"] != "sim":
        raise DatasetError(ep.dataset.root, f"episode {ep.episode} was not simulated (source {ep.info['source']!r})",
                           "external views exist only for datasets made with `echo-data generate`")
    from echo_data.sim.preview import keystep_views

    try:
        return keystep_views(ep.info["task"], ep.info["seed"], ep.keysteps.column("frame").to_numpy(), camera=camera,
                             size=size, resolution=ep.dataset.rgb_size[0])
    except ValueError as exc:
        raise DatasetError(ep.dataset.root, f"episode {ep.episode}: {exc}", "regenerate the episode with this toolkit version")


def episode_video(ep, out: Path, fps: float = 20.0, scale: int = 2) -> None:
    """Write an mp4: each frame's RGB beside the events since the previous frame."""
    H, W = ep.dataset.rgb_size if ep.dataset.has_rgb else ep.dataset.event_size
    He, We = ep.dataset.event_size
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), fps, (2 * W * scale, H * scale))
    for f in range(ep.num_frames):
        rgb = cv2.resize(_frame_or_blank(ep, f), (W * scale, H * scale), interpolation=cv2.INTER_NEAREST)
        events = ep.frame_events(max(f - 1, 0), f) if f else EventArrays.empty()
        ev = cv2.resize(event_frame(events, He, We), (W * scale, H * scale), interpolation=cv2.INTER_NEAREST)
        writer.write(cv2.cvtColor(np.concatenate([rgb, ev], axis=1), cv2.COLOR_RGB2BGR))
    writer.release()


def write_png(image: np.ndarray, out: Path) -> None:
    if not cv2.imwrite(str(out), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
        raise OSError(f"{out}: could not write the image (check the directory exists and the suffix is .png)")

"""`echo-data view --out FILE.png`: an episode's contact sheet, one row per keystep."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from echo_data.events.volumes import stored_volumes
from echo_data.outputs import check_output_path, writing
from echo_data.store.episode import EventArrays
from echo_data.store.errors import DatasetError
from echo_data.viz.colours import full_colour_count, net_polarity, shade, voxel_image
from echo_data.viz.panels import (captioned, event_caption, frame_height, frame_image, legend_strip, row, text_strip,
                                  to_height)

LEGEND_NOTE = ["shade: ON-OFF per pixel", "shade: ON-OFF"]


def event_panel(events: EventArrays, event_size: tuple[int, int], height: int) -> np.ndarray:
    """(height + STRIP_HEIGHT, w, 3) uint8: the events on the sensor's own aspect ratio, shaded by density, with a
    caption of their count."""
    net = net_polarity(events, *event_size)
    full_at = full_colour_count(net)
    n_on = int(np.count_nonzero(events.p > 0))
    return captioned(to_height(shade(net, full_at), height), event_caption(n_on, len(events) - n_on, full_at))


def contact_sheet(ep, scale: int = 2, voxels: bool = False, external: np.ndarray | None = None) -> np.ndarray:
    """(STRIP_HEIGHT + K * (H * scale + STRIP_HEIGHT), width, 3) uint8 under an ON/OFF legend: one row per keystep,
    its RGB frame beside the events of its segment (at the event sensor's aspect ratio), with voxels the stored
    voxel bins of that keystep, and external (K, h, w, 3) views after them."""
    height = frame_height(ep) * scale
    volumes = stored_volumes(ep) if voxels else None
    if voxels and ep.dataset.stage_record("voxelize")["params"].get("window") != "keystep":
        raise DatasetError(ep.dataset.root, "the stored voxels are per frame", "voxelize with --window keystep to view them per keystep")
    rows = []
    for i, ks in enumerate(ep.keysteps.to_pylist()):
        t_s = ks["t_us"] / 1e6
        panels = [captioned(to_height(frame_image(ep, ks["frame"]), height), f"k{ks['keystep']} f{ks['frame']} {t_s:.2f} s"),
                  event_panel(ep.events(ks["segment_t0_us"], ks["segment_t1_us"]), ep.dataset.event_size, height)]
        if volumes is not None:
            panels.append(captioned(to_height(voxel_image(volumes[i]), height), f"{volumes.shape[1]} voxel bins"))
        if external is not None:
            panels.append(captioned(to_height(external[i], height), "external view"))
        rows.append(row(panels))
    sheet = np.concatenate(rows, axis=0)
    return np.concatenate([legend_strip(sheet.shape[1], LEGEND_NOTE), sheet], axis=0)


def decision_sheet(decisions: list[tuple[np.ndarray, EventArrays, str | list[str]]], title: str | list[str],
                   event_size: tuple[int, int], scale: int = 3) -> np.ndarray:
    """(2 * STRIP_HEIGHT + n * (H * scale + STRIP_HEIGHT), width, 3) uint8: a title strip and the ON/OFF legend, then
    one row per decision of a closed-loop episode: its (H, W, 3) RGB frame with its caption beside the events of
    its observation window (at the event sensor's aspect ratio), drawn as the contact sheet draws keysteps. A title
    or caption may be several texts, longest first (panels.text_strip draws the first that fits)."""
    rows = []
    for rgb, events, caption in decisions:
        height = rgb.shape[0] * scale
        rows.append(row([captioned(to_height(rgb, height), caption), event_panel(events, event_size, height)]))
    sheet = np.concatenate(rows, axis=0)
    return np.concatenate([text_strip(sheet.shape[1], title), legend_strip(sheet.shape[1], LEGEND_NOTE), sheet], axis=0)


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


def write_png(image: np.ndarray, out: Path) -> None:
    """Write an RGB image as PNG (to a temporary name, then renamed); a bad output path is a one-line error."""
    out = check_output_path(out, (".png",))
    ok, data = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise DatasetError(out, "could not encode the image as PNG", "report this with the command line")
    with writing(out) as tmp:
        tmp.write_bytes(data.tobytes())

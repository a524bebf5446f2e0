"""Panels of a picture: images scaled to a common height (keeping their aspect ratio), caption strips with
readable text, and the ON/OFF legend."""
from __future__ import annotations

import cv2
import numpy as np

from echo_data.viz.colours import OFF_RGB, ON_RGB

STRIP_HEIGHT = 16  # px of a caption or legend strip, whatever the zoom
STRIP_RGB = (32, 32, 32)
TEXT_RGB = (255, 255, 255)
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_MAX_FONT_SCALE = 0.4
_MIN_FONT_SCALE = 0.25
_READABLE_FONT_SCALE = 0.3


def readable_count(n: int) -> str:
    """123 -> '123', 12345 -> '12.3k', 2_500_000 -> '2.50M'."""
    n = int(n)
    if n < 1000:
        return str(n)
    if n < 1_000_000:
        return f"{n / 1e3:.1f}k" if n < 100_000 else f"{n / 1e3:.0f}k"
    return f"{n / 1e6:.2f}M" if n < 100_000_000 else f"{n / 1e6:.0f}M"


def frame_image(ep, f: int) -> np.ndarray:
    """Frame f, or a gray panel of the event sensor's size in a dataset without RGB (a frame clock's tick)."""
    if ep.dataset.has_rgb:
        return ep.frame(f)
    return np.full((*ep.dataset.event_size, 3), 128, np.uint8)


def frame_height(ep) -> int:
    """Rows of the frame panel before scaling: the RGB height, or the event sensor's without RGB."""
    return (ep.dataset.rgb_size if ep.dataset.has_rgb else ep.dataset.event_size)[0]


def to_height(image: np.ndarray, height: int) -> np.ndarray:
    """The image scaled to `height` rows, its width scaled by the same factor (nearest neighbour when enlarging so
    pixels stay sharp, area averaging when shrinking so no event pixel is dropped)."""
    h, w = image.shape[:2]
    width = max(1, round(w * height / h))
    if (h, w) == (height, width):
        return image
    interpolation = cv2.INTER_NEAREST if height >= h else cv2.INTER_AREA
    return cv2.resize(image, (width, height), interpolation=interpolation)


def _fitted_scale(text: str, width: int) -> float:
    """The largest font scale up to _MAX_FONT_SCALE at which text fits in width px (never below _MIN_FONT_SCALE)."""
    (tw, _), _ = cv2.getTextSize(text, _FONT, 1.0, 1)
    return float(np.clip((width - 6) / max(tw, 1), _MIN_FONT_SCALE, _MAX_FONT_SCALE))


def _fits(text: str, width: int) -> bool:
    (tw, _), _ = cv2.getTextSize(text, _FONT, _READABLE_FONT_SCALE, 1)
    return tw <= width - 6


def text_strip(width: int, text: str | list[str]) -> np.ndarray:
    """(STRIP_HEIGHT, width, 3) uint8: white text on a dark strip, left aligned, shrunk to fit the width. Given
    several texts, longest first, the first that stays readable at this width is drawn."""
    texts = [text] if isinstance(text, str) else text
    chosen = next((t for t in texts if _fits(t, width)), texts[-1])
    strip = np.empty((STRIP_HEIGHT, width, 3), np.uint8)
    strip[:] = STRIP_RGB
    cv2.putText(strip, chosen, (3, STRIP_HEIGHT - 4), _FONT, _fitted_scale(chosen, width), TEXT_RGB, 1, cv2.LINE_AA)
    return strip


def captioned(image: np.ndarray, text: str | list[str]) -> np.ndarray:
    """The image with a caption strip under it (`text_strip`)."""
    return np.concatenate([image, text_strip(image.shape[1], text)], axis=0)


def legend_strip(width: int, note: str | list[str] = "") -> np.ndarray:
    """(STRIP_HEIGHT, width, 3) uint8: a red swatch 'ON', a blue swatch 'OFF', then `note` (of several notes,
    longest first, the first that stays readable in the room left; none if none does)."""
    strip = text_strip(width, "")
    x, size = 3, STRIP_HEIGHT - 6
    scale = _MAX_FONT_SCALE
    for colour, label in ((ON_RGB, "ON"), (OFF_RGB, "OFF")):
        strip[3:3 + size, x:x + size] = colour
        x += size + 3
        cv2.putText(strip, label, (x, STRIP_HEIGHT - 4), _FONT, scale, TEXT_RGB, 1, cv2.LINE_AA)
        x += cv2.getTextSize(label, _FONT, scale, 1)[0][0] + 8
    note = next((n for n in ([note] if isinstance(note, str) else note) if n and _fits(n, width - x)), "")
    if note:
        cv2.putText(strip, note, (x, STRIP_HEIGHT - 4), _FONT, _fitted_scale(note, width - x), TEXT_RGB, 1, cv2.LINE_AA)
    return strip


def row(panels: list[np.ndarray]) -> np.ndarray:
    """Panels of equal height side by side."""
    return np.concatenate(panels, axis=1)


def event_caption(n_on: int, n_off: int, full_at: int) -> list[str]:
    """Captions of an event panel, longest first: its events, ON and OFF, and the |ON-OFF| of full colour."""
    total, on, off = readable_count(n_on + n_off), readable_count(n_on), readable_count(n_off)
    return [f"{total} events: {on} ON, {off} OFF, full colour at {full_at}", f"{total} ev: {on} ON, {off} OFF",
            f"{total} ev, {on} ON", f"{total} ev"]

"""Linear light: sRGB decoding of rendered frames, the exposure shift 2**EV, luminance, sRGB encoding.

Renders come out sRGB-encoded at nominal light. Both sensors work on linear intensity, and the exposure shift is applied
there in float, so a -4 EV scene is 1/16 of the light before either sensor sees it (paper Sec. III-B, DESIGN.md).
"""
from __future__ import annotations

import numpy as np

REC709_WEIGHTS = np.array([0.2126, 0.7152, 0.0722], np.float32)  # linear R, G, B -> relative luminance Y

_SRGB_LINEAR_KNEE = 0.0031308  # IEC 61966-2-1: linear segment below this linear value
_SRGB_ENCODED_KNEE = 0.04045  # ... and below this encoded value


def _decode(encoded: np.ndarray) -> np.ndarray:
    return np.where(encoded <= _SRGB_ENCODED_KNEE, encoded / 12.92, ((encoded + 0.055) / 1.055) ** 2.4)


_SRGB_TO_LINEAR = _decode(np.arange(256, dtype=np.float64) / 255.0).astype(np.float32)


def srgb_to_linear(img: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 sRGB at nominal light -> (H, W, 3) float32 linear intensity in [0, 1] (exact EOTF table)."""
    img = np.asarray(img)
    if img.dtype != np.uint8:
        raise ValueError(f"srgb_to_linear expects a uint8 sRGB image, got dtype {img.dtype}")
    return np.take(_SRGB_TO_LINEAR, img)


def linear_to_srgb(linear: np.ndarray) -> np.ndarray:
    """Linear intensity in [0, 1] (any shape, float) -> sRGB-encoded value in [0, 1], float32."""
    v = np.clip(np.asarray(linear, np.float32), 0.0, 1.0)
    return np.where(v <= _SRGB_LINEAR_KNEE, v * np.float32(12.92),
                    np.float32(1.055) * np.power(v, np.float32(1 / 2.4)) - np.float32(0.055)).astype(np.float32)


def apply_exposure(linear: np.ndarray, ev: float) -> np.ndarray:
    """Exposure shift in linear light: linear * 2**ev as float32 (ev = -4 keeps 1/16 of the light). No clipping:
    the RGB camera saturates at its full well, the event pixel sees any non-negative intensity."""
    return np.asarray(linear, np.float32) * np.float32(2.0 ** float(ev))


def luminance(linear_rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) linear RGB -> (H, W) float32 relative luminance with Rec.709 weights (what a monochrome event
    pixel integrates)."""
    linear_rgb = np.asarray(linear_rgb, np.float32)
    if linear_rgb.ndim != 3 or linear_rgb.shape[-1] != 3:
        raise ValueError(f"luminance expects an (H, W, 3) linear RGB image, got shape {linear_rgb.shape}")
    return linear_rgb @ REC709_WEIGHTS

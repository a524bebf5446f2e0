"""The wrist RGB camera: photon shot noise, read noise, saturation, sRGB gamma and 8-bit quantisation.

Linear intensity 1.0 fills the pixel's full well at nominal exposure, so at -4 EV a white surface collects 1/16 of
it and the frame comes out dark with the grain of a real small-pixel sensor (shot noise grows as sqrt(signal)).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from echo_data.sensors.exposure import linear_to_srgb

# Above this multiple of the full well a pixel saturates whatever the noise draw; clipping the Poisson mean here
# keeps strongly over-exposed inputs cheap without changing the output.
_SATURATION_MARGIN = 2.0
# Below this many electrons the shot noise is drawn exactly from a Poisson law; above it from the Gaussian with the
# same variance (Foi et al. 2008's Poissonian-Gaussian model; skewness 1/sqrt(mean) < 0.23 there).
POISSON_BELOW_ELECTRONS = 20.0
_CODES = 1 << 16  # normalised signal -> 16-bit index -> 8-bit sRGB code, within 0.03 codes of the exact curve
_ENCODE = np.rint(linear_to_srgb(np.arange(_CODES) / (_CODES - 1)) * 255).astype(np.uint8)


@dataclass(frozen=True)
class CameraConfig:
    """A small CMOS wrist camera (1/4-inch class, ~2 um pixels, unity analogue gain).

    full_well_electrons: electrons a pixel holds; linear intensity 1.0 at nominal exposure fills it.
    read_noise_electrons: std of the Gaussian read noise added to every pixel, in electrons.
    seed: seeds the noise; a camera's frames are reproducible given the sequence of captures.
    """

    full_well_electrons: float = 6000.0
    read_noise_electrons: float = 2.5
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.full_well_electrons) and self.full_well_electrons > 0):
            raise ValueError(f"CameraConfig.full_well_electrons must be positive, got {self.full_well_electrons!r}")
        if not (math.isfinite(self.read_noise_electrons) and self.read_noise_electrons >= 0):
            raise ValueError(f"CameraConfig.read_noise_electrons must be >= 0, got {self.read_noise_electrons!r}")
        if int(self.seed) != self.seed:
            raise ValueError(f"CameraConfig.seed must be an integer, got {self.seed!r}")


class RgbCamera:
    """Turns exposed linear light into the uint8 frames the camera would record."""

    def __init__(self, config: CameraConfig = CameraConfig()):
        self.config = config
        self._rng = np.random.default_rng(config.seed)

    def capture(self, linear_exposed: np.ndarray) -> np.ndarray:
        """(H, W, 3) float32 linear intensity after the exposure shift -> (H, W, 3) uint8 sRGB frame.

        Per pixel and channel: electrons ~ Poisson(I * full_well) + Normal(0, read_noise), clipped to [0, full_well],
        divided by the full well, sRGB-encoded and rounded to 8 bits. Bright pixels draw the shot noise from its
        Gaussian limit (POISSON_BELOW_ELECTRONS).
        """
        linear = np.asarray(linear_exposed, np.float32)
        if linear.ndim != 3 or linear.shape[-1] != 3:
            raise ValueError(f"RgbCamera.capture expects an (H, W, 3) linear image, got shape {linear.shape}")
        if not np.isfinite(linear).all():
            raise ValueError("RgbCamera.capture got non-finite intensities; pass linear light >= 0")
        full_well = self.config.full_well_electrons
        read_var = self.config.read_noise_electrons ** 2
        mean = np.clip(linear, 0.0, _SATURATION_MARGIN) * np.float32(full_well)
        z = self._rng.standard_normal(mean.shape, dtype=np.float32)
        electrons = mean + np.sqrt(mean + np.float32(read_var)) * z
        dim = mean < POISSON_BELOW_ELECTRONS
        if dim.any():  # exact shot noise, plus read noise from the same (independent) normal draws
            electrons[dim] = self._rng.poisson(mean[dim]) + np.float32(self.config.read_noise_electrons) * z[dim]
        signal = np.clip(electrons * np.float32(1.0 / full_well), 0.0, 1.0)
        return np.take(_ENCODE, np.rint(signal * np.float32(_CODES - 1)).astype(np.uint16))

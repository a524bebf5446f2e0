"""Wrist sensors: exposure in linear light, the RGB camera model, the ESIM-style event camera, adaptive sampling.

Pure numpy + numba. Data flow per rendered sub-frame: srgb_to_linear -> apply_exposure(ev) -> luminance ->
EventSimulator.step; per recorded RGB frame: RgbCamera.capture on the same exposed linear image.
"""
from echo_data.sensors.adaptive_sampling import SAMPLINGS, AdaptiveSampler
from echo_data.sensors.event_config import EventConfig
from echo_data.sensors.event_simulator import EventSimulator
from echo_data.sensors.exposure import apply_exposure, luminance, srgb_to_linear
from echo_data.sensors.rgb_camera import CameraConfig, RgbCamera

__all__ = ["SAMPLINGS", "AdaptiveSampler", "CameraConfig", "EventConfig", "EventSimulator", "RgbCamera",
           "apply_exposure", "luminance", "srgb_to_linear"]

"""Exposure in linear light, the RGB camera's noise model, and ESIM's adaptive sampling rule."""
import math

import numpy as np
import pytest

from echo_data.sensors import (SAMPLINGS, AdaptiveSampler, CameraConfig, RgbCamera, apply_exposure, luminance,
                               srgb_to_linear)
from echo_data.sensors.exposure import linear_to_srgb

NOISELESS = CameraConfig(full_well_electrons=1e15, read_noise_electrons=0.0)


def srgb_decode(v):
    """IEC 61966-2-1 written out per value, the reference for the table."""
    return v / 12.92 if v <= 0.04045 else ((v + 0.055) / 1.055) ** 2.4


def test_srgb_to_linear_is_the_standard_curve():
    codes = np.arange(256, dtype=np.uint8).reshape(16, 16, 1).repeat(3, axis=2)
    linear = srgb_to_linear(codes)
    assert linear.dtype == np.float32 and linear.shape == (16, 16, 3)
    expected = np.array([srgb_decode(c / 255) for c in range(256)]).reshape(16, 16)
    assert np.abs(linear[..., 1] - expected).max() < 1e-7
    assert linear[0, 0, 0] == 0.0 and linear[-1, -1, 2] == 1.0 and (np.diff(linear[..., 0].ravel()) > 0).all()
    assert srgb_to_linear(np.array([[[188, 188, 188]]], np.uint8))[0, 0, 0] == pytest.approx(0.5, abs=0.003)
    with pytest.raises(ValueError, match="uint8"):
        srgb_to_linear(np.zeros((2, 2, 3), np.float32))


def test_noiseless_camera_inverts_srgb_to_linear_exactly():
    img = np.random.default_rng(0).integers(0, 256, (32, 24, 3), dtype=np.uint8)
    assert np.array_equal(RgbCamera(NOISELESS).capture(srgb_to_linear(img)), img)
    assert np.abs(linear_to_srgb(srgb_to_linear(img)) * 255 - img).max() < 1e-3


def test_exposure_scales_linear_light_by_two_to_the_ev():
    linear = srgb_to_linear(np.random.default_rng(1).integers(0, 256, (8, 8, 3), dtype=np.uint8))
    dark = apply_exposure(linear, -4.0)
    assert dark.dtype == np.float32 and np.array_equal(dark, linear / np.float32(16))
    assert np.array_equal(apply_exposure(linear, 0.0), linear)
    assert np.allclose(apply_exposure(linear, 1.5), linear * 2 ** 1.5, rtol=1e-6)


def test_luminance_uses_rec709_weights():
    rgb = np.zeros((2, 3, 3), np.float32)
    rgb[0, 0] = (1, 0, 0)
    rgb[0, 1] = (0, 1, 0)
    rgb[0, 2] = (0, 0, 1)
    rgb[1] = 1.0
    y = luminance(rgb)
    assert y.dtype == np.float32 and y.shape == (2, 3)
    assert np.allclose(y[0], [0.2126, 0.7152, 0.0722]) and np.allclose(y[1], 1.0)
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        luminance(np.zeros((4, 4), np.float32))


def decoded_std(frame):
    return float(np.std(srgb_to_linear(frame).astype(np.float64)))


@pytest.mark.parametrize("level", [0.5, 0.5 / 16, 0.02, 0.002])  # 0.002: 12 electrons, exact Poisson
def test_camera_noise_is_shot_plus_read_noise(level):
    config = CameraConfig(seed=3)
    frame = RgbCamera(config).capture(np.full((128, 128, 3), level, np.float32))
    electrons = level * config.full_well_electrons
    signal_std = math.sqrt(electrons + config.read_noise_electrons ** 2) / config.full_well_electrons
    # 8-bit quantisation adds (step)^2 / 12, step = the linear width of one code at this level
    code = linear_to_srgb(np.array([level]))[0] * 255
    step = srgb_decode((code + 0.5) / 255) - srgb_decode((code - 0.5) / 255)
    expected = math.sqrt(signal_std ** 2 + step ** 2 / 12)
    assert decoded_std(frame) == pytest.approx(expected, rel=0.05)  # std of 49k samples: ~0.5% sampling error
    assert float(np.mean(srgb_to_linear(frame))) == pytest.approx(level, rel=0.02)


def test_minus_4_ev_frames_are_dark_and_four_times_noisier_relative_to_signal():
    scene = np.full((128, 128, 3), 0.5, np.float32)
    camera = RgbCamera(CameraConfig(seed=4))
    bright, dark = camera.capture(scene), camera.capture(apply_exposure(scene, -4.0))
    assert bright.mean() > 180 and dark.mean() < 75
    rel = [decoded_std(f) / float(np.mean(srgb_to_linear(f))) for f in (bright, dark)]
    assert rel[1] / rel[0] == pytest.approx(4.0, rel=0.1)  # shot-noise limited: sqrt(16)


def test_camera_saturates_and_clips():
    frame = RgbCamera(CameraConfig(seed=5)).capture(np.full((16, 16, 3), 2.5, np.float32))
    assert (frame == 255).all()
    black = RgbCamera(CameraConfig(read_noise_electrons=0.0, seed=5)).capture(np.zeros((16, 16, 3), np.float32))
    assert (black == 0).all()
    with pytest.raises(ValueError, match="non-finite"):
        RgbCamera().capture(np.full((4, 4, 3), np.nan, np.float32))
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        RgbCamera().capture(np.zeros((4, 4), np.float32))
    with pytest.raises(ValueError, match="full_well_electrons"):
        CameraConfig(full_well_electrons=0)


def test_camera_is_reproducible_from_its_seed():
    scene = np.random.default_rng(6).random((32, 32, 3)).astype(np.float32) / 16
    a, b = RgbCamera(CameraConfig(seed=8)), RgbCamera(CameraConfig(seed=8))
    assert all(np.array_equal(a.capture(scene), b.capture(scene)) for _ in range(3))
    assert not np.array_equal(RgbCamera(CameraConfig(seed=9)).capture(scene), RgbCamera(CameraConfig(seed=8)).capture(scene))


def test_adaptive_sampler_follows_esims_rule():
    sampler = AdaptiveSampler(min_rate_hz=30.0, max_log_step=0.5)
    prev = np.zeros((8, 8))
    cur = prev.copy()
    cur[3, 4] = -0.25  # fastest pixel: 0.25 log units in 2 ms -> 125 /s -> 0.5 / 125 s = 4 ms
    cur[1, 1] = 0.1
    assert sampler.next_interval_us(prev, cur, 2_000, 500) == 4_000
    assert sampler.next_interval_us(prev, cur * 10, 2_000, 500) == 500  # clamped at one physics substep
    assert sampler.next_interval_us(prev, cur / 100, 2_000, 500) == 33_333  # at least 30 Hz
    assert sampler.next_interval_us(prev, prev, 2_000, 500) == sampler.max_interval_us == 33_333
    assert sampler.next_interval_us(prev, prev, 2_000, 50_000) == 50_000  # the substep floor wins a conflict
    with pytest.raises(ValueError, match="dt_us"):
        sampler.next_interval_us(prev, cur, 0, 500)
    with pytest.raises(ValueError, match="shapes differ"):
        sampler.next_interval_us(prev, cur[:4], 2_000, 500)
    with pytest.raises(ValueError, match="max_log_step"):
        AdaptiveSampler(max_log_step=0.0)


def test_sampling_settings_are_esims_rule_above_a_floor():
    prev, cur = np.zeros((4, 4)), np.full((4, 4), 0.25)  # 0.25 log units in 2 ms: the rule asks for 4 ms
    floors = {name: s.floor_substeps for name, s in SAMPLINGS.items()}
    assert floors == {"dense": 1, "esim": 1, "floor2": 2, "floor5": 5, "floor10": 10, "floor13": 13, "floor25": 25}
    assert all(s.max_log_step == 0.5 and s.min_rate_hz == 30.0 for s in SAMPLINGS.values())
    assert SAMPLINGS["esim"] == AdaptiveSampler()
    # dense ignores the rule: every substep, moving or still
    assert SAMPLINGS["dense"].next_interval_us(prev, cur, 2_000, 2_000) == 2_000
    assert SAMPLINGS["dense"].next_interval_us(prev, prev, 2_000, 2_000) == 2_000
    assert SAMPLINGS["esim"].next_interval_us(prev, prev, 2_000, 2_000) == 33_333
    assert SAMPLINGS["esim"].next_interval_us(prev, cur, 2_000, 2_000) == 4_000
    assert SAMPLINGS["floor5"].next_interval_us(prev, cur, 2_000, 5 * 2_000) == 10_000  # the floor wins
    with pytest.raises(ValueError, match="floor_substeps"):
        AdaptiveSampler(floor_substeps=0)


def test_adaptive_sampling_keeps_the_log_step_per_sample_bounded():
    """Following the rule on a brightening ramp that speeds up, each sample's largest log change stays near
    max_log_step while the rate allows, and the samples get denser as the change gets faster."""
    sampler = AdaptiveSampler(min_rate_hz=20.0, max_log_step=0.2)

    def log_image(t_us):  # log intensity rises as (t / 1 s)^3 * 6: ever faster
        return np.full((4, 4), 6.0 * (t_us * 1e-6) ** 3)

    times = [0, 1_000]
    while times[-1] < 1_000_000:
        dt = sampler.next_interval_us(log_image(times[-2]), log_image(times[-1]), times[-1] - times[-2], 100)
        times.append(times[-1] + dt)
    intervals = np.diff(times)
    steps = np.array([float(np.max(np.abs(log_image(b) - log_image(a)))) for a, b in zip(times[:-1], times[1:])])
    fast = steps[intervals < sampler.max_interval_us]
    assert intervals[0] == 1_000 and intervals[1] == 50_000  # starts at the minimum rate
    assert len(fast) > 10 and fast.max() < 0.2 * 1.5  # a convex ramp overshoots the backward estimate a little
    assert intervals[-1] < intervals[len(intervals) // 2] < intervals[2]

"""The ESIM-style event simulator: analytic ramps and edges, ESIM's bound, symmetry, exposure steps, the v2e
non-idealities (bandwidth, leak, shot noise), refractory semantics, a cross-check against a plain transcription of
ESIM's loop, and byte-for-byte reproducibility."""
import dataclasses
import json
import math

import numpy as np
import pytest

from echo_data.sensors import EventConfig, EventSimulator, apply_exposure
from echo_data.sensors.counter_rng import derive_key, mix64, uniform
from echo_data.sensors.esim_kernel import SHOT_NOISE_BRIGHT_FACTOR, pixel_input
from echo_data.sensors.reference import ReferenceEsim

IDEAL = EventConfig.preset("ideal")
EPS = IDEAL.log_eps


def run(sim, frames, times):
    """Reset on frames[0] at times[0], step through the rest; returns the events of every step."""
    sim.reset(frames[0], times[0])
    return [sim.step(f, t) for f, t in zip(frames[1:], times[1:])]


def concat(steps):
    return tuple(np.concatenate([s[k] for s in steps]) for k in range(4))


def pixel_events(events, x, y):
    t, ex, ey, p = events
    m = (ex == x) & (ey == y)
    return t[m], p[m]


def moving_texture(height, width, times_us, velocity=(37.0, -21.0), seed=0):
    """A smooth random texture translating at velocity px/s, linear intensity in [0.05, 0.9], float32 frames."""
    rng = np.random.default_rng(seed)
    kx, ky = rng.uniform(0.2, 0.9, (2, 4))
    phase = rng.uniform(0, 2 * np.pi, 4)
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    frames = []
    for t in times_us:
        u, v = x - velocity[0] * t * 1e-6, y - velocity[1] * t * 1e-6
        s = sum(np.sin(kx[i] * u + ky[i] * v + phase[i]) for i in range(4)) / 4
        frames.append((0.475 + 0.425 * s).astype(np.float32))
    return frames


# --- ESIM's rule on analytic inputs -------------------------------------------------------------------------------

@pytest.mark.parametrize("schedule", ["one interval", "uneven"])
def test_log_ramp_gives_floor_aT_over_C_events_at_nC_over_a(schedule):
    a, duration_us, c = 3.3, 1_000_000, IDEAL.c_pos  # log units per second; 3.3 / 0.2 = 16.5
    l0 = np.log(np.linspace(0.004, 0.03, 12)).reshape(3, 4)
    if schedule == "one interval":
        times = [0, duration_us]
    else:
        cuts = np.sort(np.random.default_rng(1).choice(np.arange(1, duration_us), 96, replace=False))
        times = [0, *cuts.tolist(), duration_us]
    frames = [(np.exp(l0 + a * t * 1e-6) - EPS).astype(np.float32) for t in times]
    events = concat(run(EventSimulator(3, 4, IDEAL), frames, times))
    expected_n = math.floor(a * duration_us * 1e-6 / c)
    assert expected_n == 16
    expected_t = np.arange(1, expected_n + 1) * c / a * 1e6
    for y in range(3):
        for x in range(4):
            t, p = pixel_events(events, x, y)
            assert len(t) == expected_n and (p == 1).all()
            assert np.abs(t - expected_t).max() <= 1.0


def edge_frames(k, times_us, width=40, x_start=5.0, speed=20.0, dark=0.05):
    """A vertical edge, bright on the left, moving right at speed px/s; contrast (k + 0.5) C in log(eps + I).
    Pixels are area-sampled, so a pixel brightens gradually while the edge crosses it."""
    bright = (dark + EPS) * math.exp((k + 0.5) * IDEAL.c_pos) - EPS
    cols = np.arange(width, dtype=np.float64)
    frames = []
    for t in times_us:
        cover = np.clip(x_start + speed * t * 1e-6 - cols, 0.0, 1.0)
        frames.append(np.tile(dark + (bright - dark) * cover, (3, 1)).astype(np.float32))
    return frames


@pytest.mark.parametrize("k", [1, 3, 5])
def test_moving_edge_of_contrast_kC_gives_k_events_per_crossed_pixel(k):
    times = list(range(0, 1_250_001, 5_000))  # the edge moves from x=5 to x=30
    frames = edge_frames(k, times)
    steps = run(EventSimulator(3, 40, IDEAL), frames, times)
    events = concat(steps)
    counts = np.zeros((3, 40), np.int64)
    np.add.at(counts, (events[2], events[1]), 1)
    assert (events[3] == 1).all()
    assert (counts[:, 5:30] == k).all()
    assert counts[:, :5].sum() == 0 and counts[:, 30:].sum() == 0

    # ESIM's bound at every sample: the log change not yet explained by events is below one threshold.
    logs = np.log(EPS + np.stack(frames).astype(np.float64))
    explained = np.zeros((3, 40))
    for s, (t, x, y, p) in enumerate(steps, start=1):
        np.add.at(explained, (y, x), p * IDEAL.c_pos)
        assert np.abs(logs[s] - logs[0] - explained).max() <= IDEAL.c_pos + 1e-12


def test_inverting_intensity_flips_every_polarity_at_the_same_times():
    times = list(range(0, 300_001, 2_500))
    frames = moving_texture(16, 20, times, velocity=(160.0, -90.0))
    # (eps + I) -> 1 / (eps + I) negates log(eps + I), the quantity the pixel thresholds.
    inverted = [(1.0 / (EPS + f.astype(np.float64)) - EPS).astype(np.float32) for f in frames]
    a = concat(run(EventSimulator(16, 20, IDEAL), frames, times))
    b = concat(run(EventSimulator(16, 20, IDEAL), inverted, times))
    assert len(a[0]) > 1500 and len(a[0]) == len(b[0])
    order_a, order_b = np.lexsort((a[0], a[1], a[2])), np.lexsort((b[0], b[1], b[2]))
    ta, tb = a[0][order_a], b[0][order_b]
    assert (a[1][order_a] == b[1][order_b]).all() and (a[2][order_a] == b[2][order_b]).all()
    assert (a[3][order_a] == -b[3][order_b]).all()
    assert np.abs(ta - tb).max() <= 1 and np.mean(ta == tb) > 0.99  # float32 inputs: rounding only


# --- exposure shift -----------------------------------------------------------------------------------------------

def test_minus_4_ev_step_gives_13_off_events_per_bright_pixel():
    bright = np.random.default_rng(2).uniform(0.3, 1.0, (16, 16)).astype(np.float32)
    dark = apply_exposure(bright, -4.0)
    times = [0, 10_000, 20_000, 30_000]
    events = concat(run(EventSimulator(16, 16, IDEAL), [bright, dark, dark, dark], times))
    counts = np.zeros((16, 16), np.int64)
    np.add.at(counts, (events[2], events[1]), 1)
    expected = np.floor((np.log(EPS + bright.astype(np.float64)) - np.log(EPS + dark.astype(np.float64))) / 0.2)
    assert math.floor(4 * math.log(2) / 0.2) == 13
    assert (expected == 13).all() and (counts == 13).all()
    assert (events[3] == -1).all()
    assert events[0].min() > 0 and events[0].max() <= 10_000  # all inside the interval of the step


def static_events(config, intensity, steps=200, dt_us=10_000, size=32):
    frame = np.full((size, size), intensity, np.float32)
    sim = EventSimulator(size, size, config)
    events = concat(run(sim, [frame] * (steps + 1), [k * dt_us for k in range(steps + 1)]))
    return sim, events


def expected_shot_noise_count(sim, intensity, steps, dt_us):
    scale = (255 * intensity + 20) / 275
    rate = sim.config.shot_noise_hz * (1 + (SHOT_NOISE_BRIGHT_FACTOR - 1) * scale)
    per_pixel = 0.5 * rate * (sim.config.c_pos / sim.c_on + sim.config.c_neg / sim.c_off)
    return steps * float(np.sum(-np.expm1(-per_pixel * dt_us * 1e-6)))


def test_shot_noise_rate_matches_the_model_and_rises_in_the_dark():
    config = dataclasses.replace(EventConfig.preset("noisy"), leak_hz=0.0, seed=7)
    light, dark = 0.8, 0.8 / 16
    counts, expected = {}, {}
    for name, intensity in (("light", light), ("dark", dark)):
        sim, events = static_events(config, intensity)
        counts[name] = len(events[0])
        expected[name] = expected_shot_noise_count(sim, intensity, 200, 10_000)
        # Poisson count: 5 sigma bound around the model's expectation (about 4.3e3 light, 9.9e3 dark events)
        assert abs(counts[name] - expected[name]) < 5 * math.sqrt(expected[name])
        on = np.mean(events[3] == 1)
        assert abs(on - 0.5) < 5 * math.sqrt(0.25 / counts[name])
    assert counts["dark"] > 2 * counts["light"]


def test_noisy_preset_fires_measurably_more_in_the_dark():
    noisy = dataclasses.replace(EventConfig.preset("noisy"), seed=3)
    light = len(static_events(noisy, 0.8)[1][0])
    dark = len(static_events(noisy, 0.05)[1][0])
    # Both counts are Poisson-like; the difference exceeds 5 sigma of its own spread.
    assert dark - light > 5 * math.sqrt(dark + light)


def test_leak_fires_on_events_at_the_pixel_leak_rate():
    config = dataclasses.replace(IDEAL, leak_hz=20.0, seed=5)
    sim, events = static_events(config, 0.4, steps=100, size=8)  # 1 s
    assert (events[3] == 1).all()
    counts = np.zeros((8, 8))
    np.add.at(counts, (events[2], events[1]), 1)
    expected = sim.leak_rate_hz * 1.0
    assert np.std(np.log10(sim.leak_rate_hz / 20.0)) == pytest.approx(0.1, abs=0.03)  # v2e's 0.1-decade spread
    # drift per event is one threshold: count = floor(integrated rate) up to the jitter's average (~1% here)
    assert (np.abs(counts - expected) <= 1 + 0.05 * expected).all()


def test_photoreceptor_lowpass_is_slower_in_the_dark():
    config = dataclasses.replace(IDEAL, cutoff_hz=100.0)
    c = config.c_pos
    results = {}
    for name, start, end in (("brightening", 0.05, 0.8), ("darkening", 0.8, 0.05)):
        times = [0, 1, *range(20, 60_001, 20)]
        frames = [np.full((2, 2), start, np.float32)] + [np.full((2, 2), end, np.float32)] * (len(times) - 1)
        events = concat(run(EventSimulator(2, 2, config), frames, times))
        t, p = pixel_events(events, 1, 1)
        delta = abs(math.log(EPS + end) - math.log(EPS + start))
        n = math.floor(delta / c)
        tau_us = 1e6 / (2 * math.pi * config.cutoff_hz * (255 * end + 20) / 275)
        expected = -tau_us * np.log(1 - np.arange(1, n + 1) * c / delta)
        assert len(t) == n and (p == (1 if end > start else -1)).all()
        assert np.abs(t - expected).max() <= 2.0
        results[name] = t[-1]
    assert results["darkening"] > 5 * results["brightening"]


def test_refractory_drops_events_but_the_reference_keeps_moving():
    config = dataclasses.replace(IDEAL, refractory_us=300)
    # log(eps + I) rises by 2.05 (10 crossings, about one per 100 us) in 1 ms, holds, then falls by 2.1.
    times = [0, 1_000, 5_000, 6_000, 10_000]
    frames = [np.full((1, 1), 0.02 * math.exp(v) - EPS, np.float32) for v in (0.0, 2.05, 2.05, -0.05, -0.05)]
    steps = run(EventSimulator(1, 1, config), frames, times)
    t, _, _, p = concat(steps)
    level = [math.log(EPS + float(f[0, 0])) - math.log(EPS + float(frames[0][0, 0])) for f in frames]
    rises = [math.floor(k * 0.2 / level[1] * 1000 + 0.5) for k in range(1, 11)]
    falls = [5000 + math.floor((level[2] - (10 - k) * 0.2) / (level[2] - level[3]) * 1000 + 0.5) for k in range(1, 11)]

    def refractory(crossings):
        kept = []
        for c in crossings:
            if not kept or c - kept[-1] >= 300:
                kept.append(c)
        return kept

    assert list(t[p == 1]) == refractory(rises) and len(refractory(rises)) == 3
    assert len(steps[1][0]) == 0  # holding still: no catch-up burst for the dropped crossings
    assert list(t[p == -1]) == refractory(falls)


def test_held_refractory_delays_crossings_without_losing_them():
    """v2e's rule: a crossing inside the refractory window leaves the reference alone, so the pixel fires when the
    window ends (still a threshold away), one event per window, until it has caught up with every crossing."""
    config = dataclasses.replace(IDEAL, refractory_us=300, refractory_holds=True)
    times = [0, 1_000, 5_000, 6_000, 10_000]
    frames = [np.full((1, 1), 0.02 * math.exp(v) - EPS, np.float32) for v in (0.0, 2.05, 2.05, -0.05, -0.05)]
    t, _, _, p = concat(run(EventSimulator(1, 1, config), frames, times))
    level = [math.log(EPS + float(f[0, 0])) - math.log(EPS + float(frames[0][0, 0])) for f in frames]
    first_rise = math.floor(0.2 / level[1] * 1000 + 0.5)
    # the reference sits 10 thresholds up before the fall; the first OFF crossing is 0.2 below it
    first_fall = 5000 + math.floor((level[2] - 9 * 0.2) / (level[2] - level[3]) * 1000 + 0.5)
    assert list(t[p == 1]) == [first_rise + 300 * k for k in range(10)]  # all 10 crossings, 300 us apart
    assert list(t[p == -1]) == [first_fall + 300 * k for k in range(10)]


def test_held_refractory_fires_nothing_once_the_signal_returns():
    """A crossing held past its window is not owed if the signal has come back below the threshold by then."""
    config = dataclasses.replace(IDEAL, refractory_us=2_000, refractory_holds=True)
    frames = [np.full((1, 1), 0.1 * math.exp(v) - EPS, np.float32) for v in (0.0, 0.5, 0.1, 0.1)]
    t, _, _, p = concat(run(EventSimulator(1, 1, config), frames, [0, 1_000, 2_000, 9_000]))
    # rises 0.5 in 1 ms (crossings at 400 and 800 us), back down to 0.1 by 2 ms: only the first fires; when the
    # window ends at 2400 us the pixel is 0.1 - 0.2 from its reference, so neither the second ON nor an OFF is due
    assert list(t) == [400] and list(p) == [1]


def test_lin_log_input_is_v2es_linear_below_the_knee():
    knee = 20.0
    assert pixel_input(knee / 255, EPS, knee) == pytest.approx(math.log(knee))  # continuous at the knee
    assert pixel_input(80 / 255, EPS, knee) == pytest.approx(math.log(80))
    assert pixel_input(5 / 255, EPS, knee) == pytest.approx(5 * math.log(knee) / knee)
    assert pixel_input(0.5, EPS, 0.0) == math.log(EPS + 0.5)
    # a linear ramp from 0 to the knee in 1 s: lin-log rises ln(20) = 3.0 linearly, 14 ON events evenly spaced
    config = dataclasses.replace(IDEAL, lin_log_dn=knee)
    frames = [np.zeros((1, 1), np.float32), np.full((1, 1), knee / 255, np.float32)]
    t, _, _, p = concat(run(EventSimulator(1, 1, config), frames, [0, 1_000_000]))
    c = config.c_pos
    assert list(t) == [math.floor(k * c / math.log(knee) * 1e6 + 0.5) for k in range(1, 15)] and (p == 1).all()
    # 8 -> 16 DN, then the same at 1/16 of the light: the linear segment sees 1/16 of the change, a log pixel the
    # same ratio (compressed by log_eps)
    bright = [np.full((1, 1), dn / 255, np.float32) for dn in (8, 16)]
    dark = [f / np.float32(16) for f in bright]
    counts = [len(concat(run(EventSimulator(1, 1, cfg), f, [0, 1_000]))[0])
              for cfg, f in ((config, bright), (config, dark), (IDEAL, dark))]
    slope = math.log(knee) / knee
    assert counts == [math.floor(8 * slope / c), math.floor(0.5 * slope / c),
                      math.floor(math.log((EPS + 1 / 255) / (EPS + 0.5 / 255)) / c)] == [5, 0, 2]


def test_compiled_kernel_matches_plain_esim_transcription():
    config = EventConfig(sigma_mismatch=0.03, refractory_us=300, cutoff_hz=0.0, shot_noise_hz=0.0, leak_hz=0.0,
                         seed=11)
    times = [0, *np.cumsum(np.random.default_rng(4).integers(500, 4000, 60)).tolist()]
    frames = moving_texture(24, 20, times, velocity=(90.0, 40.0), seed=2)
    sim = EventSimulator(24, 20, config)
    reference = ReferenceEsim(sim.c_on, sim.c_off, config.refractory_us, config.log_eps)
    sim.reset(frames[0], times[0])
    reference.reset(frames[0], times[0])
    total = 0
    for f, t in zip(frames[1:], times[1:]):
        ours, theirs = sim.step(f, t), reference.step(f, t)
        for a, b in zip(ours, theirs):
            assert a.dtype == b.dtype and np.array_equal(a, b)
        total += len(ours[0])
    assert total > 3000


# --- stream contract ----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("preset", EventConfig.PRESETS)
def test_output_types_sorted_and_within_the_interval(preset):
    times = list(range(0, 100_001, 4_000))
    frames = moving_texture(20, 24, times, velocity=(150.0, 60.0))
    sim = EventSimulator(20, 24, EventConfig.preset(preset))
    sim.reset(frames[0], 0)
    total = 0
    for t0, t1, f in zip(times[:-1], times[1:], frames[1:]):
        t, x, y, p = sim.step(f, t1)
        assert (t.dtype, x.dtype, y.dtype, p.dtype) == (np.int64, np.uint16, np.uint16, np.int8)
        assert (np.diff(t) >= 0).all() and (t >= t0).all() and (t <= t1).all()
        assert set(np.unique(p)) <= {-1, 1} and (x < 24).all() and (y < 20).all()
        total += len(t)
    assert total > 500


def test_same_seed_same_bytes_other_seed_other_noise():
    times = list(range(0, 200_001, 5_000))
    frames = moving_texture(16, 16, times, velocity=(60.0, 30.0))
    noisy = dataclasses.replace(EventConfig.preset("noisy"), seed=21)
    first = concat(run(EventSimulator(16, 16, noisy), frames, times))
    again = concat(run(EventSimulator(16, 16, noisy), frames, times))
    other = concat(run(EventSimulator(16, 16, dataclasses.replace(noisy, seed=22)), frames, times))
    assert all(a.tobytes() == b.tobytes() for a, b in zip(first, again))
    assert not all(len(a) == len(b) and a.tobytes() == b.tobytes() for a, b in zip(first, other))


def test_a_second_episode_on_the_same_simulator_draws_fresh_noise():
    noisy = dataclasses.replace(EventConfig.preset("noisy"), leak_hz=0.0, seed=1)
    frame = np.full((16, 16), 0.05, np.float32)
    sim = EventSimulator(16, 16, noisy)
    first = concat(run(sim, [frame] * 51, list(range(0, 500_001, 10_000))))
    second = concat(run(sim, [frame] * 51, list(range(0, 500_001, 10_000))))
    assert len(first[0]) > 100 and first[0].tobytes() != second[0].tobytes()


def test_bad_input_is_rejected_and_leaves_the_state_alone():
    frame = np.full((4, 5), 0.5, np.float32)
    sim = EventSimulator(4, 5, IDEAL)
    with pytest.raises(RuntimeError, match="reset"):
        sim.step(frame, 10)
    sim.reset(frame, 0)
    with pytest.raises(ValueError, match=r"\(4, 5\)"):
        sim.step(np.zeros((5, 4), np.float32), 10)
    with pytest.raises(ValueError, match="after the previous sample"):
        sim.step(frame, 0)
    bad = frame.copy()
    bad[1, 2] = np.nan
    bad[0, 0] = -0.1
    with pytest.raises(ValueError, match="2 pixels"):
        sim.step(bad, 10)
    with pytest.raises(ValueError, match="negative or non-finite"):
        EventSimulator(4, 5, IDEAL).reset(bad, 0)
    darker = np.full((4, 5), 0.25, np.float32)
    after_bad = sim.step(darker, 20)
    clean = EventSimulator(4, 5, IDEAL)
    clean.reset(frame, 0)
    assert all(np.array_equal(a, b) for a, b in zip(after_bad, clean.step(darker, 20)))
    assert len(after_bad[0]) == 4 * 5 * 3  # ln(0.501 / 0.251) / 0.2 = 3.45


def test_log_frame_snapshots_survive_later_steps():
    sim = EventSimulator(2, 2, IDEAL)
    sim.reset(np.full((2, 2), 0.5, np.float32), 0)
    first = sim.log_frame
    sim.step(np.full((2, 2), 0.1, np.float32), 1_000)
    assert np.allclose(first, math.log(EPS + 0.5)) and np.allclose(sim.log_frame, math.log(EPS + 0.1))


# --- configuration ------------------------------------------------------------------------------------------------

def test_presets_carry_their_sources_values():
    ideal, default, v2e, noisy = (EventConfig.preset(n) for n in ("ideal", "default", "v2e", "noisy"))
    assert EventConfig.PRESETS == ("ideal", "default", "v2e", "noisy") and default == EventConfig()
    assert (ideal.sigma_mismatch, ideal.refractory_us, ideal.cutoff_hz, ideal.shot_noise_hz, ideal.leak_hz) == \
        (0.0, 0, 0.0, 0.0, 0.0)
    # v2e EventEmulator.set_dvs_params('noisy')
    assert (noisy.c_pos, noisy.c_neg, noisy.sigma_mismatch, noisy.cutoff_hz, noisy.leak_hz, noisy.shot_noise_hz,
            noisy.refractory_us) == (0.2, 0.2, 0.05, 30.0, 0.1, 5.0, 0)
    # v2e's command-line defaults
    assert (default.sigma_mismatch, default.cutoff_hz, default.leak_hz, default.shot_noise_hz,
            default.refractory_us) == (0.03, 300.0, 0.01, 0.001, 500)
    # ... as v2e's EventEmulator runs them; default keeps ESIM's log pixel and refractory rule
    assert v2e == dataclasses.replace(default, refractory_holds=True, lin_log_dn=20.0)
    assert not (ideal.refractory_holds or default.refractory_holds or noisy.refractory_holds)
    assert ideal.lin_log_dn == default.lin_log_dn == noisy.lin_log_dn == 0.0
    record = json.loads(json.dumps(dataclasses.asdict(noisy)))
    assert set(record) == {"c_pos", "c_neg", "sigma_mismatch", "refractory_us", "refractory_holds", "log_eps",
                           "lin_log_dn", "cutoff_hz", "shot_noise_hz", "leak_hz", "seed"}
    assert EventConfig(**record) == noisy
    with pytest.raises(ValueError, match="ideal, default, v2e, noisy"):
        EventConfig.preset("clean")
    with pytest.raises(ValueError, match="c_neg"):
        EventConfig(c_neg=0.0)
    with pytest.raises(ValueError, match="refractory_us"):
        EventConfig(refractory_us=2.5)


def test_threshold_mismatch_is_drawn_once_per_pixel_from_the_seed():
    config = dataclasses.replace(EventConfig.preset("noisy"), seed=9)
    a, b = EventSimulator(64, 64, config), EventSimulator(64, 64, config)
    assert np.array_equal(a.c_on, b.c_on) and not np.array_equal(a.c_on, a.c_off)
    assert np.std(a.c_on) == pytest.approx(0.05, rel=0.05) and np.mean(a.c_on) == pytest.approx(0.2, abs=0.003)
    c_before = a.c_on.copy()
    a.reset(np.full((64, 64), 0.5, np.float32), 0)
    a.reset(np.full((64, 64), 0.5, np.float32), 0)
    assert np.array_equal(a.c_on, c_before)


def test_counter_rng_is_splitmix64():
    # SplitMix64 seeded with 0: first output 0xE220A8397B1DCDAF (the published reference sequence)
    assert mix64(0) == 0xE220A8397B1DCDAF
    assert uniform(np.uint64(0), 1) == (0xE220A8397B1DCDAF >> 11) / 2.0 ** 53
    key = derive_key(3, 1, 4)
    draws = np.array([uniform(key, i) for i in range(20_000)])
    assert abs(draws.mean() - 0.5) < 5 * math.sqrt(1 / 12 / 20_000)
    assert abs(np.corrcoef(draws[:-1], draws[1:])[0, 1]) < 5 / math.sqrt(20_000)
    assert derive_key(3, 1, 4) == key and derive_key(3, 1, 5) != key

"""Event windows: keystep segments, multi-segment spans, duration jitter, recent RGB intervals, per-frame windows."""
import numpy as np
import pyarrow as pa
import pytest

from echo_data.events import (
    interval_windows,
    jittered_window,
    keystep_window,
    keystep_windows,
    recent_intervals_window,
    span_window,
)

# An episode with irregular frame times and keysteps at frames 0, 3, 7, 8, 12.
T_US = np.array([0, 50, 100, 160, 200, 250, 300, 340, 400, 450, 500, 560, 600], np.int64) * 1000
KEYSTEP_FRAMES = np.array([0, 3, 7, 8, 12])


def keysteps_dict():
    starts = np.concatenate([KEYSTEP_FRAMES[:1], KEYSTEP_FRAMES[:-1]])
    return {"t_us": T_US[KEYSTEP_FRAMES], "segment_t0_us": T_US[starts], "segment_t1_us": T_US[KEYSTEP_FRAMES]}


@pytest.fixture(params=["dict", "table"])
def keysteps(request):
    ks = keysteps_dict()
    return ks if request.param == "dict" else pa.table(ks)


def test_keystep_window_is_the_segment_from_the_previous_keystep(keysteps):
    assert keystep_window(keysteps, 0) == (0, 0)  # keystep 0: empty
    assert keystep_window(keysteps, 1) == (0, 160_000)
    assert keystep_window(keysteps, 2) == (160_000, 340_000)
    assert keystep_window(keysteps, 4) == (400_000, 600_000)
    windows = keystep_windows(keysteps)
    assert windows.dtype == np.int64 and windows.shape == (5, 2)
    assert [tuple(w) for w in windows] == [keystep_window(keysteps, k) for k in range(5)]
    # consecutive segments tile the episode
    np.testing.assert_array_equal(windows[1:, 0], windows[:-1, 1])


def test_span_window_covers_delta_segments(keysteps):
    for k in range(4):
        assert span_window(keysteps, k, 1) == keystep_window(keysteps, k + 1)
    assert span_window(keysteps, 1, 3) == (keystep_window(keysteps, 2)[0], keystep_window(keysteps, 4)[1])
    assert span_window(keysteps, 0, 2) == (0, 340_000)
    with pytest.raises(ValueError, match="outside"):
        span_window(keysteps, 2, 3)
    with pytest.raises(ValueError, match="at least one"):
        span_window(keysteps, 1, 0)


def test_missing_column_names_it():
    with pytest.raises(KeyError, match="segment_t0_us"):
        keystep_window({"t_us": T_US}, 1)


def test_jittered_window_keeps_the_end_and_scales_the_duration():
    rng = np.random.default_rng(0)
    t0, t1 = 1_000_000, 1_500_000
    draws = [jittered_window(t0, t1, rng) for _ in range(2000)]
    ends = {e for _, e in draws}
    ratios = np.array([(e - s) / (t1 - t0) for s, e in draws])
    assert ends == {t1}
    assert ratios.min() >= 0.8 - 1e-6 and ratios.max() <= 1.2 + 1e-6
    assert ratios.min() < 0.81 and ratios.max() > 1.19  # both directions are drawn
    assert abs(ratios.mean() - 1.0) < 0.01
    again = np.random.default_rng(0)
    assert [jittered_window(t0, t1, again) for _ in range(2000)] == draws  # seeded: reproducible


def test_jittered_window_limits():
    rng = np.random.default_rng(1)
    assert jittered_window(10, 20, rng, max_jitter=0.0) == (10, 20)
    for _ in range(50):
        s, e = jittered_window(10, 11, rng)
        assert (s, e) == (10, 11)  # a 1 us window cannot shrink below 1 us
        s, e = jittered_window(100, 200, rng, t_min=95)
        assert 95 <= s <= 120 and e == 200
    with pytest.raises(ValueError, match="empty or reversed"):
        jittered_window(5, 5, rng)
    with pytest.raises(ValueError, match="max_jitter"):
        jittered_window(0, 5, rng, max_jitter=1.0)
    with pytest.raises(ValueError, match="t_min"):
        jittered_window(0, 5, rng, t_min=5)


def test_recent_intervals_window():
    t = np.arange(40, dtype=np.int64) * 33_333
    assert recent_intervals_window(t, 20) == (t[4], t[20])
    assert recent_intervals_window(t, 20, n=1) == (t[19], t[20])
    assert recent_intervals_window(t, 5) == (t[0], t[5])  # clipped at the first frame
    assert recent_intervals_window(t, 0) == (t[0], t[0])
    with pytest.raises(ValueError, match="frame 40"):
        recent_intervals_window(t, 40)


def test_interval_windows_default_is_the_previous_rgb_interval():
    w = interval_windows(T_US)
    assert w.shape == (len(T_US), 2) and w.dtype == np.int64
    assert tuple(w[0]) == (0, 0)
    np.testing.assert_array_equal(w[1:, 0], T_US[:-1])
    np.testing.assert_array_equal(w[:, 1], T_US)


def test_interval_windows_with_a_length_clip_at_the_episode_start():
    t = T_US + 7_000_000  # an episode that does not start at 0
    w = interval_windows(t, 120_000)
    np.testing.assert_array_equal(w[:, 1], t)
    np.testing.assert_array_equal(w[:, 0], np.maximum(t - 120_000, t[0]))
    assert tuple(w[2]) == (t[0], t[2])  # 100 ms after the start: clipped
    assert tuple(w[5]) == (t[5] - 120_000, t[5])
    with pytest.raises(ValueError, match="interval_us"):
        interval_windows(t, 0)

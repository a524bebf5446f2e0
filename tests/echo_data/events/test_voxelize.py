"""Signed voxel volumes: exact binning, invariants, polarity encodings, halving/clipping, time reversal."""
import numpy as np
import pytest

from echo_data.events import (
    counts_to_stored,
    counts_to_volume,
    reverse,
    stored_to_volume,
    voxel_counts,
    voxelize,
)

H, W, C = 12, 16, 6


def random_events(rng, n, t_lo, t_hi, height=H, width=W, sort=True):
    t = rng.integers(t_lo, t_hi, n).astype(np.int64)
    if sort:
        t.sort()
    x = rng.integers(0, width, n).astype(np.uint16)
    y = rng.integers(0, height, n).astype(np.uint16)
    p = np.where(rng.random(n) < 0.5, 1, -1).astype(np.int8)
    return t, x, y, p


def reference_counts(t, x, y, p, t0, t1, bins, height, width):
    """Independent reference: masked integer arithmetic and np.bincount (the numpy baseline of bench/voxelize.py)."""
    m = (t >= t0) & (t < t1)
    b = ((t[m] - t0) * bins) // (t1 - t0)
    idx = (b * height + y[m].astype(np.int64)) * width + x[m].astype(np.int64)
    sign = np.where(p[m] > 0, 1, -1)
    on = np.bincount(idx[sign > 0], minlength=bins * height * width)
    off = np.bincount(idx[sign < 0], minlength=bins * height * width)
    return (on - off).reshape(bins, height, width)


@pytest.mark.parametrize("bins", [1, 4, 6, 7])
def test_matches_reference_with_events_outside_the_window(bins):
    rng = np.random.default_rng(bins)
    t, x, y, p = random_events(rng, 5000, 0, 10_000)
    t0, t1 = 1234, 8765  # duration not divisible by bins: exercises the floor
    got = voxel_counts(t, x, y, p, t0, t1, bins, H, W)
    assert got.shape == (bins, H, W) and np.issubdtype(got.dtype, np.integer)
    np.testing.assert_array_equal(got, reference_counts(t, x, y, p, t0, t1, bins, H, W))
    np.testing.assert_array_equal(voxelize(t, x, y, p, t0, t1, bins, H, W),
                                  np.clip(got / 2.0, -1, 1).astype(np.float32))


def test_bin_edges_are_exact_integer_floor():
    # duration 10, 3 bins: b = floor(3 * dt / 10)
    dt = np.arange(10, dtype=np.int64)
    t = 1_000_000_000_000 + dt
    x = np.arange(10, dtype=np.uint16)
    y = np.zeros(10, np.uint16)
    p = np.ones(10, np.int8)
    counts = voxel_counts(t, x, y, p, t[0], t[0] + 10, 3, 1, 10)
    bins_of_event = counts[:, 0, :].argmax(axis=0)
    np.testing.assert_array_equal(bins_of_event, [0, 0, 0, 0, 1, 1, 1, 2, 2, 2])
    assert counts.sum() == 10


def test_sum_over_bins_equals_sum_of_polarity_inside_window():
    rng = np.random.default_rng(1)
    t, x, y, p = random_events(rng, 20_000, -500, 3_000)
    t0, t1 = 0, 2_500
    counts = voxel_counts(t, x, y, p, t0, t1, C, H, W)
    inside = (t >= t0) & (t < t1)
    assert counts.sum() == int(p[inside].astype(np.int64).sum())
    per_pixel = np.zeros((H, W), np.int64)
    np.add.at(per_pixel, (y[inside], x[inside]), p[inside].astype(np.int64))
    np.testing.assert_array_equal(counts.sum(axis=0), per_pixel)


def test_event_order_does_not_matter():
    rng = np.random.default_rng(2)
    t, x, y, p = random_events(rng, 3000, 0, 6_000)
    order = rng.permutation(len(t))
    a = voxel_counts(t, x, y, p, 100, 5_900, C, H, W)
    b = voxel_counts(t[order], x[order], y[order], p[order], 100, 5_900, C, H, W)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("shift", [-7_000, 1, 12_345, 10**12])
def test_shifting_times_and_window_together_changes_nothing(shift):
    rng = np.random.default_rng(3)
    t, x, y, p = random_events(rng, 3000, 0, 6_000)
    a = voxel_counts(t, x, y, p, 250, 5_000, C, H, W)
    b = voxel_counts(t + shift, x, y, p, 250 + shift, 5_000 + shift, C, H, W)
    np.testing.assert_array_equal(a, b)


def test_window_is_half_open():
    t = np.array([999, 1000, 1999, 2000], np.int64)
    x = np.array([0, 1, 2, 3], np.uint16)
    y = np.zeros(4, np.uint16)
    p = np.ones(4, np.int8)
    counts = voxel_counts(t, x, y, p, 1000, 2000, C, 1, 4)
    assert counts[0, 0, 1] == 1  # t_start: included, first bin
    assert counts[C - 1, 0, 2] == 1  # t_end - 1: included, last bin
    assert counts[:, 0, 0].sum() == 0  # before t_start
    assert counts[:, 0, 3].sum() == 0  # t_end: excluded
    assert counts.sum() == 2


def test_polarity_encodings_agree():
    rng = np.random.default_rng(4)
    t, x, y, p = random_events(rng, 4000, 0, 5_000)
    as_int8 = voxel_counts(t, x, y, p, 0, 5_000, C, H, W)
    on = p > 0
    np.testing.assert_array_equal(voxel_counts(t, x, y, on, 0, 5_000, C, H, W), as_int8)
    np.testing.assert_array_equal(voxel_counts(t, x, y, on.astype(np.uint8), 0, 5_000, C, H, W), as_int8)
    np.testing.assert_array_equal(voxelize(t, x, y, on, 0, 5_000, C, H, W), voxelize(t, x, y, p, 0, 5_000, C, H, W))


def test_counts_accumulate_in_integers_then_halve_and_clip():
    n = 300  # beyond int8 and float16-safe ranges of a naive accumulator
    t = np.zeros(n + 5, np.int64)
    x = np.array([0] * n + [1, 2, 2, 3, 3], np.uint16)
    y = np.zeros(n + 5, np.uint16)
    p = np.array([1] * n + [1, -1, -1, 1, -1], np.int8)
    counts = voxel_counts(t, x, y, p, 0, 6, C, 1, 5)
    np.testing.assert_array_equal(counts[0, 0], [300, 1, -2, 0, 0])
    vol = voxelize(t, x, y, p, 0, 6, C, 1, 5)
    assert vol.dtype == np.float32
    np.testing.assert_array_equal(vol[0, 0], [1.0, 0.5, -1.0, 0.0, 0.0])
    stored = counts_to_stored(counts)
    assert stored.dtype == np.int8
    np.testing.assert_array_equal(stored[0, 0], [2, 1, -2, 0, 0])
    np.testing.assert_array_equal(stored_to_volume(stored), vol)  # the int8 form is lossless
    np.testing.assert_array_equal(counts_to_volume(counts), vol)


def test_empty_input_gives_zero_volume():
    e = np.zeros(0, np.int64)
    vol = voxelize(e, e.astype(np.uint16), e.astype(np.uint16), e.astype(np.int8), 0, 10, C, H, W)
    assert vol.shape == (C, H, W) and not vol.any()


@pytest.mark.parametrize("t0,t1", [(5, 5), (10, 3)])
def test_empty_or_reversed_window_raises(t0, t1):
    t, x, y, p = random_events(np.random.default_rng(5), 10, 0, 20)
    with pytest.raises(ValueError, match="empty or reversed"):
        voxelize(t, x, y, p, t0, t1, C, H, W)


def test_bad_inputs_raise_clear_errors():
    t, x, y, p = random_events(np.random.default_rng(6), 10, 0, 20)
    with pytest.raises(ValueError, match="equal length"):
        voxelize(t[:-1], x, y, p, 0, 20, C, H, W)
    with pytest.raises(ValueError, match="integer microseconds"):
        voxelize(t.astype(np.float64), x, y, p, 0, 20, C, H, W)
    with pytest.raises(ValueError, match="outside the 16x12 sensor"):
        voxelize(t, x + W, y, p, 0, 20, C, H, W)


def test_reverse_flips_bins_and_negates():
    rng = np.random.default_rng(7)
    t, x, y, p = random_events(rng, 3000, 0, 6_000)
    v = voxelize(t, x, y, p, 0, 6_000, C, H, W)
    r = reverse(v)
    assert r.shape == v.shape and r.dtype == v.dtype and r.flags.c_contiguous
    for b in range(C):
        np.testing.assert_array_equal(r[b], -v[C - 1 - b])
    np.testing.assert_array_equal(reverse(r), v)
    batch = np.stack([v, 2 * v])
    np.testing.assert_array_equal(reverse(batch)[1], 2 * r)


def test_reverse_equals_voxelizing_the_time_reversed_stream():
    # With the duration a multiple of the bins, t -> t0 + t1 - 1 - t maps bin b onto bin C-1-b exactly.
    rng = np.random.default_rng(8)
    t0, t1 = 600, 600 + 6 * 500
    t, x, y, p = random_events(rng, 5000, t0, t1)
    forward = voxelize(t, x, y, p, t0, t1, C, H, W)
    backward = voxelize(t0 + t1 - 1 - t, x, y, -p, t0, t1, C, H, W)
    np.testing.assert_array_equal(reverse(forward), backward)


def test_reverse_on_torch_tensors_matches_numpy():
    torch = pytest.importorskip("torch")
    v = np.random.default_rng(9).integers(-2, 3, (2, C, 4, 5)).astype(np.float32) / 2
    np.testing.assert_array_equal(reverse(torch.from_numpy(v)).numpy(), reverse(v))

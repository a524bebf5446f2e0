"""Event and voxel colours: exact palettes, density shading instead of saturation, readable counts."""
import numpy as np

from echo_data.store.episode import EventArrays
from echo_data.viz import BACKGROUND_RGB, OFF_RGB, ON_RGB, event_frame, voxel_image
from echo_data.viz.colours import full_colour_count, net_polarity, shade
from echo_data.viz.panels import readable_count


def events_at(pixels: list[tuple[int, int, int]]) -> EventArrays:
    """Events from (x, y, p) triples, one microsecond apart."""
    x, y, p = (np.array(c) for c in zip(*pixels))
    return EventArrays(np.arange(len(x), dtype=np.int64), x.astype(np.uint16), y.astype(np.uint16), p.astype(np.int8))


def test_voxel_image_layout_and_colours():
    v = np.zeros((3, 2, 4), np.float32)
    v[0, 0, 0] = 1.0
    v[1, 1, 2] = -1.0
    v[2, 0, 3] = 0.5
    img = voxel_image(v)
    assert img.shape == (2, 3 * 4, 3) and img.dtype == np.uint8
    np.testing.assert_array_equal(img[0, 0], ON_RGB)
    np.testing.assert_array_equal(img[1, 4 + 2], OFF_RGB)  # bin 1 starts at column W
    np.testing.assert_array_equal(img[0, 8 + 3], np.round((BACKGROUND_RGB.astype(float) + ON_RGB) / 2))
    untouched = np.ones((2, 12), bool)
    untouched[0, 0] = untouched[1, 6] = untouched[0, 11] = False
    assert (img[untouched] == 255).all()


def test_sparse_events_are_full_colours():
    ev = events_at([(0, 0, 1), (1, 0, -1), (2, 1, 1), (2, 1, -1), (3, 2, 1)])
    img = event_frame(ev, 3, 4)
    np.testing.assert_array_equal(img[0, 0], ON_RGB)
    np.testing.assert_array_equal(img[0, 1], OFF_RGB)
    np.testing.assert_array_equal(img[1, 2], BACKGROUND_RGB)  # one ON and one OFF net to zero
    np.testing.assert_array_equal(img[2, 3], ON_RGB)
    assert (img[[0, 1, 1, 2], [2, 0, 1, 0]] == 255).all()


def test_dense_windows_are_shaded_by_density_not_saturated():
    """200k events: a hot pixel of 2000 ON, 198 pixels of 1000 ON each (hot too), 1 OFF pixel of 10, 1 ON pixel of
    10: the 99th percentile of |net| is 1000, so the sparse pixels get sqrt(10/1000) = 10% of their colour."""
    pixels = [(0, 0, 1)] * 2000 + [(1 + i % 99, 1 + i // 99, 1) for i in range(198) for _ in range(1000)]
    pixels += [(5, 5, -1)] * 10 + [(6, 5, 1)] * 10
    ev = events_at(pixels)
    assert len(ev) == 200_020
    net = net_polarity(ev, 8, 100)
    assert net[0, 0] == 2000 and net[5, 5] == -10 and full_colour_count(net) == 1000
    img = event_frame(ev, 8, 100)
    np.testing.assert_array_equal(img[0, 0], ON_RGB)
    np.testing.assert_array_equal(img[1, 1], ON_RGB)
    expected_off = np.rint(255 + 0.1 * (OFF_RGB.astype(float) - 255))
    np.testing.assert_array_equal(img[5, 5], expected_off)
    assert img[5, 6, 0] > img[5, 6, 2]  # the sparse ON pixel is pale red, not white and not full red
    np.testing.assert_array_equal(shade(np.array([0, 4, -4, 1]), 4), [BACKGROUND_RGB, ON_RGB, OFF_RGB,
                                                                    np.rint(255 + 0.5 * (ON_RGB.astype(float) - 255))])


def test_readable_counts():
    assert [readable_count(n) for n in (0, 999, 1000, 12_345, 123_456, 2_500_000, 123_456_789)] == \
        ["0", "999", "1.0k", "12.3k", "123k", "2.50M", "123M"]

"""pdrl.predictor.raster: known boxes give known pixels; windows, planes, markings, mirroring."""

import numpy as np
import pytest

from pdrl.predictor.raster import box_centre_x, crop, lane_markings, lane_profile, rasterize_boxes

GEOM = dict(px_per_m_x=1.0, px_per_m_y=4.0)


def test_known_box_gives_known_pixels():
    # window: x in [0, 20) (20 cols), y in (5 - 10/4, 5] = (2.5, 5] (10 rows); left is up
    # box: front bumper x = 10, length 4 -> x in [6, 10]; centre y = 4, width 1 -> y in [3.5, 4.5]
    img = rasterize_boxes(box_centre_x(10.0, 4.0), 4.0, 4.0, 1.0, x0=0.0, y0=5.0, shape=(10, 20), **GEOM)
    expected = np.zeros((10, 20), np.float32)
    # columns whose centre (c + 0.5) lies in [6, 10): 6..9; rows whose centre y = 5 - (r + 0.5)/4 lies
    # in (3.5, 4.5]: y = 4.375 (r=2), 4.125 (r=3), 3.875 (r=4), 3.625 (r=5)
    expected[2:6, 6:10] = 1.0
    np.testing.assert_array_equal(img, expected)


def test_left_is_up_and_forward_is_right():
    img = rasterize_boxes([18.5, 2.5], [4.8, 2.6], 1.0, 0.2, x0=0.0, y0=5.0, shape=(10, 20), **GEOM)
    rows, cols = np.nonzero(img)
    # the box ahead (x in [18, 19]) and to the left (y=4.8) is top right; the other bottom left
    assert set(zip(rows.tolist(), cols.tolist(), strict=True)) == {(0, 18), (9, 2)}


def test_clipping_values_and_overlap_max():
    img = rasterize_boxes(
        [0.0, 5.0, 100.0], [4.0, 4.0, 4.0], [4.0, 4.0, 4.0], [1.0, 1.0, 1.0],
        x0=0.0, y0=5.0, shape=(10, 20), values=[2.0, 3.0, 9.0], **GEOM,
    )  # fmt: skip
    # first box x in [-2, 2] -> cols 0, 1; second x in [3, 7] -> cols 3..6; third outside
    assert img[3, 0] == 2.0 and img[3, 1] == 2.0 and img[3, 2] == 0.0
    assert np.all(img[3, 3:7] == 3.0) and img.max() == 3.0
    over = rasterize_boxes(
        [5.0, 5.0], [4.0, 4.0], 4.0, 1.0, x0=0.0, y0=5.0, shape=(10, 20), values=[1.0, 7.0], **GEOM
    )
    assert over.max() == 7.0 and set(np.unique(over)) == {0.0, 7.0}


def test_thin_box_never_vanishes_and_antialias_area():
    img = rasterize_boxes(4.2, 4.0, 0.3, 1.0, x0=0.0, y0=5.0, shape=(10, 20), **GEOM)
    assert np.all(img[2:6, 4] == 1.0) and img.sum() == 4.0
    # antialias: the drawn mass equals the box area in pixel units (length * ppx * width * ppy)
    aa = rasterize_boxes(7.3, 3.9, 4.4, 1.7, x0=0.0, y0=5.0, shape=(10, 20), antialias=True, **GEOM)
    assert aa.sum() == pytest.approx(4.4 * 1.0 * 1.7 * 4.0, rel=1e-6)
    assert aa.max() == pytest.approx(1.0)


def test_planes_and_per_box_windows():
    # the same box seen from two windows shifted by 3 m along and 0.5 m across
    out = rasterize_boxes(
        [8.0, 8.0], [4.0, 4.0], 4.0, 1.0, x0=[0.0, 3.0], y0=[5.0, 5.5],
        shape=(2, 10, 20), plane=[0, 1], **GEOM,
    )  # fmt: skip
    np.testing.assert_array_equal(out[1], np.roll(np.roll(out[0], -3, axis=1), 2, axis=0))
    with pytest.raises(ValueError, match="plane"):
        rasterize_boxes([1.0], [1.0], 1.0, 1.0, x0=0.0, y0=0.0, shape=(2, 4, 4), **GEOM)


def test_lane_markings_rows():
    # window y in (-1.25, 8.75]: lines at y = 0, 3.75, 7.5 fall in rows (8.75 - y) * 4 -> 35, 20, 5
    img = lane_markings(2, y0=8.75, shape=(40, 20), px_per_m_y=4.0)
    # the keywords of rasterize_boxes are accepted (x is irrelevant to a line across the window)
    np.testing.assert_array_equal(lane_markings(2, x0=-7.0, y0=8.75, shape=(40, 20), **GEOM), img)
    assert np.nonzero(img.any(axis=1))[0].tolist() == [5, 20, 35]
    assert np.all(img[[5, 20, 35]] == 1.0)
    stack = lane_markings(2, y0=np.array([8.75, 9.0]), shape=(2, 40, 20), px_per_m_y=4.0)
    np.testing.assert_array_equal(stack[0], img)
    assert np.nonzero(stack[1].any(axis=1))[0].tolist() == [6, 21, 36]
    # antialiased: a line centred in a row fills it; one centred on a row boundary splits evenly
    aa = lane_profile(1, y0=4.125, px_per_m_y=4.0, rows=20, antialias=True)[0]  # lines at u = 1.5, 16.5
    assert aa[1] == pytest.approx(1.0) and aa[16] == pytest.approx(1.0) and aa.sum() == pytest.approx(2.0)
    aa = lane_profile(1, y0=4.25, px_per_m_y=4.0, rows=20, antialias=True)[0]  # lines at u = 2, 17
    np.testing.assert_allclose(aa[[1, 2, 16, 17]], 0.5)
    assert aa.sum() == pytest.approx(2.0)


def test_crop_pads_and_shifts():
    img = np.arange(5 * 6, dtype=np.float32).reshape(5, 6) + 1
    w = crop(img, -1, 4, (3, 3))
    np.testing.assert_array_equal(w, [[0, 0, 0], [5, 6, 0], [11, 12, 0]])
    many = crop(img, np.array([0, 2]), np.array([0, 1]), (2, 2))
    assert many.shape == (2, 2, 2)
    np.testing.assert_array_equal(many[1], img[2:4, 1:3])
    stack = np.stack([img, -img])
    assert crop(stack, [0, 1], [0, 0], (2, 2)).shape == (2, 2, 2, 2)


def test_mirroring_turns_the_other_carriageway():
    """A scene and its mirror image (x -> -x, y -> -y, the other carriageway) give the
    same target-centred window once the mirrored one is cropped with mirror=True."""
    rng = np.random.default_rng(0)
    n = 12
    cx, cy = rng.uniform(-60, 60, n), rng.uniform(-6, 6, n)
    ln, wd = rng.uniform(3.5, 16, n), rng.uniform(1.6, 2.6, n)
    big = dict(x0=-100.0, y0=10.0, shape=(80, 200), **GEOM)  # x in [-100, 100), y in (-10, 10]
    a = rasterize_boxes(cx, cy, ln, wd, **big)
    b = rasterize_boxes(-cx, -cy, ln, wd, **big)
    assert not np.array_equal(a, b)
    win = (40, 100)  # centred window: rows 20..59, cols 50..149
    np.testing.assert_array_equal(crop(b, 20, 50, win, mirror=True), crop(a, 20, 50, win))
    # per-window mirror flags
    both = crop(np.stack([a, b]), [20, 20], [50, 50], win, mirror=[False, True])
    np.testing.assert_array_equal(both[0][0], both[1][1])


@pytest.mark.parametrize("antialias", [True, False])
@pytest.mark.parametrize("with_values", [True, False])
def test_compiled_kernel_equals_the_numpy_reference(antialias, with_values):
    """The numba kernel behind draw_boxes draws bit for bit what the vectorised numpy version draws:
    boxes partly outside, thinner than a pixel, overlapping, in several planes."""
    from pdrl.predictor.raster import draw_boxes, draw_boxes_numpy

    rng = np.random.default_rng(7)
    for _ in range(10):
        n = int(rng.integers(1, 150))
        cx, cy = rng.uniform(-20, 150, n), rng.uniform(-5, 25, n)
        length, width = rng.uniform(0.1, 20, n), rng.uniform(0.05, 3, n)
        x0, y0 = rng.uniform(-5, 5, n), rng.uniform(15, 25, n)
        plane = rng.integers(0, 4, n)
        vals = rng.uniform(0.1, 1, n) if with_values else None
        got, want = (np.zeros((4, 40, 128), np.float32) for _ in range(2))
        draw_boxes(got, cx, cy, length, width, x0, y0, 1.0, 2.0, plane, vals, antialias)
        draw_boxes_numpy(want, cx, cy, length, width, x0, y0, 1.0, 2.0, plane, vals, antialias)
        np.testing.assert_array_equal(got, want)
        assert got.any()


@pytest.mark.parametrize("antialias", [True, False])
@pytest.mark.parametrize("px_per_m_y", [2.0, 4.0, 0.5])
def test_compiled_lane_rows_equal_lane_profile(antialias, px_per_m_y):
    """draw_lane_rows (the env's compiled lane channel) fills every column with lane_profile's rows,
    bit for bit, for windows straddling the road's edges and lines between rows."""
    from pdrl.predictor.raster import draw_lane_rows

    rng = np.random.default_rng(3)
    rows, cols = 32, 7
    y0s = np.concatenate([rng.uniform(-4.0, 20.0, 200), [8.0, 3.75, 4.125, 0.0]])
    want = lane_profile(3, y0=y0s, px_per_m_y=px_per_m_y, rows=rows, antialias=antialias)
    got = np.zeros((y0s.size, rows, cols), np.float32)
    for i, y0 in enumerate(y0s):
        draw_lane_rows(got.reshape(-1), i * rows * cols, rows, cols, float(y0), 3, 3.75, px_per_m_y, antialias)
    np.testing.assert_array_equal(got, np.broadcast_to(want[:, :, None], got.shape))
    assert want.any(axis=1).mean() > 0.5  # most windows show a line

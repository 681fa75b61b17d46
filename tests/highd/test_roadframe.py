"""The road frame on known points (independent of the round trip, which uses the inverse)."""

from __future__ import annotations

import numpy as np
import pytest

from highd2sumo.fixtures import MARKINGS_3, lane_centres
from highd2sumo.roadframe import RoadFrame
from sumo_net import LANE_WIDTH

UPPER, LOWER = MARKINGS_3


@pytest.mark.parametrize("direction", [1, 2])
def test_markings_map_to_nominal_boundaries(direction):
    marks = UPPER if direction == 1 else LOWER
    rf = RoadFrame(direction, tuple(marks), 400.0 if direction == 1 else None)
    y, _ = rf.lateral(np.array(marks))
    expected = np.arange(4) * LANE_WIDTH
    np.testing.assert_allclose(y, expected if direction == 1 else expected[::-1], atol=1e-12)
    # lane centres of the picture land on the nominal lane centres, lane 0 = rightmost
    yc, _ = rf.lateral(lane_centres(marks, direction))
    np.testing.assert_allclose(yc, (np.arange(3) + 0.5) * LANE_WIDTH, atol=1e-12)


def test_front_bumper_and_direction():
    # direction 2 drives +x in the picture: front = x + length; direction 1: front = x_img, mirrored
    rf2 = RoadFrame(2, tuple(LOWER))
    r = rf2.to_road([100.0], [28.0], [4.0], [2.0], [30.0], [-1.0], [0.5])
    assert r["x"][0] == 104.0 and r["speed"][0] == 30.0 and r["accel"][0] == 0.5
    assert r["vy"][0] > 0  # moving up the picture = to the left for direction 2
    rf1 = RoadFrame(1, tuple(UPPER), x_mirror=420.0)
    r = rf1.to_road([300.0, 290.0], [8.0, 8.0], [4.0, 4.0], [2.0, 2.0], [-30.0, -30.0], [1.0, 1.0], [-0.5, -0.5])
    np.testing.assert_allclose(r["x"], [120.0, 130.0])  # x grows over time
    assert (r["speed"] == 30.0).all() and (r["accel"] == 0.5).all()
    assert (r["vy"] > 0).all()  # moving down the picture = to the left for direction 1
    # centre y = 9.0 is 3.0 m below marking 6.0 in a 3.8 m lane
    np.testing.assert_allclose(r["y"], 3.0 / 3.8 * LANE_WIDTH)


@pytest.mark.parametrize("direction", [1, 2])
def test_inverse(direction):
    marks = UPPER if direction == 1 else LOWER
    rf = RoadFrame(direction, tuple(marks), 430.0 if direction == 1 else None)
    rng = np.random.default_rng(0)
    n = 200
    x, y = rng.uniform(0, 420, n), rng.uniform(marks[0] - 2, marks[-1] + 1, n)
    ln, w = rng.uniform(3, 15, n), rng.uniform(1.5, 2.6, n)
    vx, vy, ax = rng.normal(0, 30, n), rng.normal(0, 1, n), rng.normal(0, 1, n)
    road = rf.to_road(x, y, ln, w, vx, vy, ax)
    back = rf.to_image(road["x"], road["y"], ln, w, road["speed"], road["vy"], road["accel"])
    for k, v in (("x", x), ("y", y), ("xVelocity", vx), ("yVelocity", vy), ("xAcceleration", ax)):
        np.testing.assert_allclose(back[k], v, atol=1e-9)
    ids = np.array([2, 3, 4]) if direction == 1 else np.array([6, 7, 8])
    first = ids[0]
    lanes = rf.lane_index(ids, first)
    assert sorted(lanes.tolist()) == [0, 1, 2]
    assert lanes[0] == (0 if direction == 1 else 2)  # top lane: rightmost for direction 1 only
    np.testing.assert_array_equal(rf.lane_id(lanes, first), ids)

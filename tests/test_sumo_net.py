"""The committed networks: rebuilding gives the same file; sumolib reads the expected lanes."""

import filecmp

import pytest
import sumolib

import sumo_net


@pytest.mark.parametrize("lanes", sumo_net.LANE_COUNTS)
def test_rebuild_is_identical(lanes, tmp_path):
    out = sumo_net.build(lanes, tmp_path / "net.xml")
    assert filecmp.cmp(out, sumo_net.net_path(lanes), shallow=False), (
        f"{sumo_net.net_path(lanes)} is stale: run `make net` and commit the result"
    )


@pytest.mark.parametrize("lanes", sumo_net.LANE_COUNTS)
def test_lanes_and_centres(lanes):
    net = sumolib.net.readNet(str(sumo_net.net_path(lanes)))
    edge = net.getEdge(sumo_net.EDGE_ID)
    assert edge.getLaneNumber() == lanes
    for i, lane in enumerate(edge.getLanes()):
        assert lane.getIndex() == i
        assert lane.getWidth() == pytest.approx(sumo_net.LANE_WIDTH)
        (x0, y0), (x1, y1) = lane.getShape()[0], lane.getShape()[-1]
        assert (x0, x1) == (pytest.approx(sumo_net.ENTRY_X), pytest.approx(sumo_net.EXIT_X))
        assert y0 == y1 == pytest.approx(sumo_net.lane_center(i), abs=1e-9)
    # the observed HighD stretch lies well inside the edge
    assert sumo_net.ENTRY_X < -100 and sumo_net.EXIT_X > 500


@pytest.mark.parametrize("lanes", sumo_net.LANE_COUNTS)
def test_a_longer_road_has_the_same_cross_section(lanes, tmp_path):
    out = sumo_net.build(lanes, tmp_path / "long.net.xml", exit_x=2400.0)
    edge = sumolib.net.readNet(str(out)).getEdge(sumo_net.EDGE_ID)
    assert edge.getLaneNumber() == lanes
    for i, lane in enumerate(edge.getLanes()):
        (x0, y0), (x1, y1) = lane.getShape()[0], lane.getShape()[-1]
        assert (x0, x1) == (pytest.approx(sumo_net.ENTRY_X), pytest.approx(2400.0))
        assert y0 == y1 == pytest.approx(sumo_net.lane_center(i), abs=1e-9)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.net.xml"]  # no leftovers

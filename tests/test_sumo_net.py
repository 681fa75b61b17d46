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


def test_bottleneck_road_drops_the_left_lanes(tmp_path):
    bn = sumo_net.Bottleneck(start_x=900.0, through_lanes=2, speed=80 / 3.6, end_x=1400.0)
    out = sumo_net.build(3, tmp_path / "bn.net.xml", exit_x=2000.0, bottleneck=bn)
    net = sumolib.net.readNet(str(out))
    assert [e.getID() for e in map(net.getEdge, sumo_net.route_edges(bn))] == ["highway", "bottleneck", "downstream"]
    highway, section, after = (net.getEdge(e) for e in sumo_net.route_edges(bn))
    assert (highway.getLaneNumber(), section.getLaneNumber(), after.getLaneNumber()) == (3, 2, 3)
    assert section.getSpeed() == pytest.approx(80 / 3.6, abs=0.01)
    # the road's right lanes continue into the section at the same lateral position; the left one ends
    for i, lane in enumerate(highway.getLanes()):
        targets = [c.getToLane().getID() for c in lane.getOutgoing()]
        assert targets == ([f"bottleneck_{i}"] if i < 2 else [])
        assert lane.getShape()[-1] == pytest.approx((900.0, sumo_net.lane_center(i)), abs=5.0)  # junction cut
        assert lane.getShape()[-1][1] == pytest.approx(sumo_net.lane_center(i), abs=1e-6)
    for i, lane in enumerate(section.getLanes()):
        assert lane.getShape()[0][1] == pytest.approx(sumo_net.lane_center(i), abs=1e-6)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bn.net.xml"]  # no leftovers
    with pytest.raises(ValueError, match="start_x"):
        sumo_net.Bottleneck(start_x=300.0, through_lanes=2, speed=20.0, end_x=1400.0)  # inside the stretch
    with pytest.raises(ValueError, match="does not fit"):
        sumo_net.build(2, tmp_path / "x.net.xml", exit_x=2000.0, bottleneck=bn)

"""Round trip: converted rows map back onto the source CSV (both directions, within 1 cm)."""

from __future__ import annotations

import pytest

from highd2sumo import fixtures
from highd2sumo.convert import convert
from tests.highd.roundtrip import check_round_trip


def test_round_trip_small(small_root, tmp_path):
    convert(small_root, tmp_path / "out")
    checked = check_round_trip(small_root, tmp_path / "out")
    assert checked["scenarios"] == 2 and checked["lane_changes"] == 4


def test_round_trip_traffic_two_lane(tmp_path):
    root = fixtures.write_recording(tmp_path / "highd", 3, fixtures.make_traffic(60, minutes=2, seed=4, lanes=2),
                                    fixtures.MARKINGS_2)
    convert(root, tmp_path / "out")
    checked = check_round_trip(root, tmp_path / "out")
    assert checked["scenarios"] == 2 and checked["lane_changes"] > 3


@pytest.mark.slow
def test_round_trip_synthetic(tmp_path):
    synth = pytest.importorskip("highd2sumo.synth")
    root = tmp_path / "highd"
    synth.generate(root, recordings=2, minutes=2.0, seed=7)
    convert(root, tmp_path / "out")
    checked = check_round_trip(root, tmp_path / "out")
    assert checked["scenarios"] == 4 and checked["lane_changes"] > 0


def test_round_trip_mixed_lane_counts(tmp_path):
    """2 lanes above, 3 below: laneIds 2-3 and 5-7, derived from the markings."""
    upper, lower = fixtures.MARKINGS_2[0], fixtures.MARKINGS_3[1]
    V, C = fixtures.Vehicle, fixtures.Change
    vehicles = [V(1, 1, 1, 300, lane=0, changes=[C(50, +1, 120)]), V(2, 1, 20, 250, lane=1),
                V(3, 2, 1, 300, lane=2, changes=[C(30, -1, 100), C(160, -1, 100)]),
                V(4, 2, 40, 200, lane=0, cls="Truck", length=15.0, width=2.5)]
    root = fixtures.write_recording(tmp_path / "highd", 9, vehicles, (upper, lower))
    report = convert(root, tmp_path / "out")
    assert report.converted == ["09-d1", "09-d2"]
    checked = check_round_trip(root, tmp_path / "out")
    assert checked["lane_changes"] == 3

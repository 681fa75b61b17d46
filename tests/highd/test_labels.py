"""Labels on hand-made tracks with known left and right lane changes in both directions."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from highd2sumo import fixtures, schema
from highd2sumo.convert import convert
from highd2sumo.labels import LK, LLC, RLC, label


def test_label_exact_values():
    # vehicle 7: lane 0 -> 1 at row 3, 1 -> 0 at row 7; vehicle 9 starts in another lane (no change)
    ids = np.array([7] * 10 + [9] * 3)
    lane = np.array([0, 0, 0, 1, 1, 1, 1, 0, 0, 0, 2, 2, 2])
    code, ttlc = label(ids, lane, frame_rate=1.0, horizon=2.0)
    assert code.tolist() == [LK, LLC, LLC, LLC, LK, RLC, RLC, RLC, LK, LK, LK, LK, LK]
    nan = np.nan
    np.testing.assert_array_equal(ttlc, np.array([nan, 2, 1, 0, nan, 2, 1, 0] + [nan] * 5, dtype=np.float32))


def test_label_at_horizon_and_track_boundary():
    # the change at row 126 is exactly 5.0 s ahead of row 1; row 0 is 5.04 s ahead -> LK
    ids = np.r_[np.full(130, 1), np.full(5, 2)]
    lane = np.r_[np.zeros(126, int), np.ones(4, int), np.zeros(5, int)]
    code, ttlc = label(ids, lane)
    assert code[0] == LK and np.isnan(ttlc[0])
    assert code[1] == LLC and ttlc[1] == np.float32(5.0)
    assert code[126] == LLC and ttlc[126] == 0.0
    # the next track starting in another lane is not a lane change of either track
    assert (code[127:] == LK).all()


@pytest.fixture(scope="module")
def converted(small_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("labels") / "out"
    convert(small_root, out)
    return out


@pytest.mark.parametrize("vid", [1, 3, 4])
def test_known_lane_changes(small_root, converted, vid):
    """Direction and timing of every fixture lane change: left raises the lane index in both
    directions, the label changes at the first frame with the new laneId in the CSV."""
    spec = {v.id: v for v in fixtures.small_vehicles()}[vid]
    tracks = pd.read_csv(schema.recording_files(small_root, 1)["tracks"])
    src = tracks[tracks["id"] == vid].sort_values("frame")
    lane_id = src["laneId"].to_numpy()
    change_rows = np.flatnonzero(lane_id[1:] != lane_id[:-1]) + 1
    assert len(change_rows) == len(spec.changes)
    traj = pd.read_parquet(converted / f"01-d{spec.direction}" / "trajectories.parquet")
    veh = traj[traj["id"] == vid].sort_values("frame").reset_index(drop=True)
    assert veh["lane"][0] == spec.lane
    expected_lane = spec.lane
    prev = 0
    for ch, g in zip(spec.changes, change_rows, strict=True):
        expected_lane += ch.delta
        assert veh["lane"][g] == expected_lane and veh["lane"][g - 1] == expected_lane - ch.delta
        name = "LLC" if ch.delta > 0 else "RLC"
        window = veh.iloc[max(prev, g - 125): g + 1]
        assert (window["manoeuvre"] == name).all()
        np.testing.assert_array_equal(window["ttlc"].to_numpy(),
                                      ((g - window.index.to_numpy()) / 25).astype(np.float32))
        if g - 126 >= prev:
            assert veh["manoeuvre"][g - 126] == "LK" and np.isnan(veh["ttlc"][g - 126])
        # a left change moves the centre to larger road y
        assert np.sign(veh["y"][g + 20] - veh["y"][g - 20]) == np.sign(ch.delta)
        prev = g + 1
    assert veh["manoeuvre"].iloc[prev:].eq("LK").all()

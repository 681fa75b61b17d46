"""``highd2sumo stats`` on a generated folder and on hand-made tracks."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from highd2sumo import schema, stats, synth
from highd2sumo.cli import main as cli_main


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    out = tmp_path_factory.mktemp("stats")
    synth.generate(out, [1, 2], 0.5, 11)
    return out


def test_summary_matches_the_files(root):
    parts, total = stats.summarise(root)
    assert [p.name for p in parts] == ["01", "02"]
    for p, r in zip(parts, (1, 2), strict=True):
        meta = pd.read_csv(schema.recording_files(root, r)["tracksMeta"], engine="pyarrow")
        assert p.vehicles == len(meta) > 0
        assert p.trucks == (meta["class"] == "Truck").sum()
        assert p.lane_changers == (meta["numLaneChanges"] > 0).sum()
        cars = meta.loc[meta["class"] == "Car", "meanXVelocity"]
        assert p.speed["Car"].mean() == pytest.approx(cars.mean())
        assert 0.5 < p.trucks_right_lane <= 1.0  # trucks keep right
        assert len(p.thw) > 0 and (p.thw > 0).all() and (p.dhw > 0).all()
    assert total.vehicles == sum(p.vehicles for p in parts)
    assert len(total.lc_durations) == sum(len(p.lc_durations) for p in parts)
    assert 0 < total.truck_share < 0.5


def test_cli_prints_tables_and_writes_markdown(root, tmp_path, capsys):
    md = tmp_path / "stats.md"
    assert cli_main(["stats", str(root), "--recordings", "2", "--markdown", str(md)]) == 0
    out = capsys.readouterr().out
    assert "Per recording" in out and "Truck" in out
    text = md.read_text()
    assert "| 02 |" in text and "| 01 |" not in text and "| total |" in text
    assert "lane-change duration (s)" in text


def test_missing_folder_or_recording_is_a_clear_error(root, tmp_path, capsys):
    assert cli_main(["stats", str(tmp_path / "nowhere")]) == 2
    assert "data" in capsys.readouterr().err
    with pytest.raises(FileNotFoundError, match="recordings \\[5\\] not found"):
        stats.summarise(root, [5])


def _track(track_id: int, y: np.ndarray, lane: np.ndarray) -> pd.DataFrame:
    n = len(y)
    vy = np.gradient(y, 1 / 25)
    return pd.DataFrame({"id": track_id, "frame": np.arange(1, n + 1), "yVelocity": vy, "laneId": lane})


def test_lane_change_duration_from_lateral_motion():
    # 2 s still, 4.0 s moving down at 1 m/s (crossing a marking half-way), 2 s still
    y = np.concatenate([np.zeros(50), np.arange(1, 101) * 0.04, np.full(50, 4.0)])
    lane = np.where(y < 2.0, 3, 4)
    # the same manoeuvre upwards (laneId falls), and one cut off by the track's end
    up = _track(2, -y, np.where(-y > -2.0, 3, 2))
    cut = _track(3, y[:120], lane[:120])
    durations = stats.lane_change_durations(pd.concat([_track(1, y, lane), up, cut]))
    assert sorted(durations) == pytest.approx([4.0, 4.0], abs=0.1)
    # lateral motion without a lane change is not a lane change
    assert len(stats.lane_change_durations(_track(4, y, np.full(len(y), 3)))) == 0


def test_histogram_mode_and_shares():
    thw = np.array([0.31, 0.95, 0.91, 0.99, 1.02, 1.5, 2.4, 0.45])
    assert stats.histogram_mode(thw, 0.1) == pytest.approx(0.95)  # bin [0.9, 1.0)
    assert stats.share_below(thw, 1.0) == pytest.approx(5 / 8)
    assert stats.share_below(thw, 0.5) == pytest.approx(2 / 8)
    assert np.isnan(stats.histogram_mode(np.zeros(0), 0.1)) and np.isnan(stats.share_below(np.zeros(0), 1))
    kmh = np.array([79.0, 81.0, 82.0, 118.0, 121.0, 122.0, 123.0])
    assert stats.histogram_mode(kmh, 5.0) == pytest.approx(122.5)


def test_lanes_from_right():
    # 3 + 3 lanes: upper carriageway (direction 1) lanes 2-4, right lane on top;
    # lower (direction 2) lanes 6-8, right lane at the bottom
    lane = np.array([2, 3, 4, 6, 7, 8])
    d = np.array([1, 1, 1, 2, 2, 2])
    assert list(stats.lanes_from_right(lane, d, 4, 4)) == [0, 1, 2, 2, 1, 0]
    assert list(stats.lanes_from_right(np.array([2, 3, 5, 6]), np.array([1, 1, 2, 2]), 3, 3)) == [0, 1, 1, 0]


def _cut_in(direction: int) -> tuple[pd.DataFrame, float]:
    """A changer (id 1) crosses into the lane of a follower (id 2) at frame 3."""
    v_f = 30.0
    gap = 24.0  # changer's rear to the follower's front, first frame in the new lane
    rows = []
    for f in range(1, 6):
        new = f >= 3
        if direction == 2:  # drives +x: rear = x; left = smaller laneId
            lane1 = 6 if new else 7
            x1, x2 = 100.0 + 28 * f, 100.0 + 28 * 3 - gap - 5.0 + v_f * (f - 3) / 25
        else:  # drives -x: rear = x + width; left = larger laneId
            lane1 = 3 if new else 2
            x1, x2 = 300.0 - 28 * f, 300.0 - 28 * 3 + 4.0 + gap - v_f * (f - 3) / 25
        sign = 1 if direction == 2 else -1
        rows.append(dict(frame=f, id=1, x=x1, width=4.0, xVelocity=sign * 28.0, laneId=lane1,
                         followingId=2 if new else 0))  # fmt: skip
        rows.append(dict(frame=f, id=2, x=x2, width=5.0, xVelocity=sign * v_f, laneId=6 if direction == 2 else 3,
                         followingId=0))  # fmt: skip
    return pd.DataFrame(rows), gap / v_f


@pytest.mark.parametrize("direction", [1, 2])
def test_new_follower_headway_at_a_cut_in(direction):
    tracks, expected = _cut_in(direction)
    thw, v, left = stats.new_follower_headways(tracks, {1: direction, 2: direction})
    assert thw == pytest.approx([expected], abs=1e-9)
    assert v == pytest.approx([30.0]) and list(left) == [True]
    # no follower in the new lane: no sample
    alone = tracks[tracks["id"] == 1].assign(followingId=0)
    assert len(stats.new_follower_headways(alone, {1: direction})[0]) == 0


def test_behaviour_tables_on_a_generated_folder(root, tmp_path):
    parts, total = stats.summarise(root)
    lanes = stats.lane_mean_speeds(total)
    rows = sum(
        len(pd.read_csv(schema.recording_files(root, r)["tracks"], engine="pyarrow", usecols=["id"]))
        for r in (1, 2)
    )
    assert len(lanes) == 3 and total.lane_rows.sum() == rows
    assert len(total.cut_thw) == len(total.cut_speed) == len(total.cut_left) > 0
    assert (total.cut_thw > 0).all()
    md = tmp_path / "stats.md"
    assert cli_main(["stats", str(root), "--markdown", str(md)]) == 0
    text = md.read_text()
    for item in ("mode s (0.1 s bins)", "new-follower THW at lane changes", "< 0.5 s %", "| middle |", "strictly",
                 "| Truck |", "per 100 vehicles"):  # fmt: skip
        assert item in text, item


def _crossing(track_id: int, direction: int, t: float, lane_id: int) -> list[dict]:
    """Two frames of a vehicle whose box centre passes x = 202 m (the middle below) at time t."""
    f = int(round(t * 25))
    xs = (195.0, 205.0) if direction == 2 else (205.0, 195.0)
    v = 30.0 if direction == 2 else -30.0
    return [dict(frame=f - 1 + i, id=track_id, x=x, width=4.0, laneId=lane_id, xVelocity=v) for i, x in enumerate(xs)]


def test_lane_shares_flows_and_peaks_at_the_middle():
    # direction 2 (lanes 6-8, right = 8): interval 0 has 3 right (minute 0), 2 middle
    # (minute 1), 1 left; interval 1 has 3 left in its first minute; one after the recording
    plan = [(10, 8), (20, 8), (30, 8), (70, 7), (80, 7), (130, 6), (301, 6), (302, 6), (303, 6), (610, 8)]
    rows = [r for i, (t, lane) in enumerate(plan) for r in _crossing(i + 1, 2, t, lane)]
    rows += _crossing(50, 1, 100.0, 2)  # direction 1, its right lane (laneId 2)
    tracks = pd.DataFrame(rows)
    direction = pd.Series({i: (1 if i == 50 else 2) for i in tracks["id"].unique()})
    c = stats.middle_crossings(tracks, direction, 4, 4, 25.0)
    assert len(c) == 11
    assert sorted(c.loc[c["direction"] == 2, "lane"].tolist()) == [0, 0, 0, 0, 1, 1, 2, 2, 2, 2]
    assert c.loc[c["direction"] == 1, "lane"].tolist() == [0]
    assert c["speed"].tolist() == pytest.approx([30.0] * 11)
    use = stats.lane_intervals(c, 3, 600.0)
    assert len(use) == 4  # 2 directions x 2 complete intervals; t = 610 s is outside
    d2 = use[use["direction"] == 2].set_index("start")
    assert d2.loc[0.0, "flow"] == pytest.approx(6 / 3 * 12)  # veh/h/lane over 5 minutes
    assert [d2.loc[0.0, f"share_{j}"] for j in range(3)] == pytest.approx([1 / 2, 1 / 3, 1 / 6])
    assert d2.loc[0.0, "flow_0"] == pytest.approx(36.0)
    assert d2.loc[0.0, "peak1_0"] == pytest.approx(180.0) and d2.loc[0.0, "peak1_1"] == pytest.approx(120.0)
    assert d2.loc[300.0, "share_2"] == 1.0 and d2.loc[300.0, "peak1_2"] == pytest.approx(180.0)
    assert d2.loc[0.0, "speed_0"] == pytest.approx(108.0)
    d1 = use[use["direction"] == 1].set_index("start")
    assert d1.loc[0.0, "share_0"] == 1.0 and np.isnan(d1.loc[300.0, "share_0"])
    s = stats.lane_use_summary(use, 3)
    assert s.intervals == 4 and s.low_intervals == 4
    assert s.low_left == pytest.approx((1 / 6 + 1.0 + 0.0) / 3)  # the empty interval has no share
    assert s.low_right == pytest.approx((1 / 2 + 0.0 + 1.0) / 3)
    assert s.peak5 == pytest.approx(36.0) and s.peak1 == pytest.approx(180.0)


def test_rank_correlation():
    a = np.array([1.0, 2.0, 3.0, 4.0])
    assert stats.rank_correlation(a, 10 * a) == pytest.approx(1.0)
    assert stats.rank_correlation(a, -(a**3)) == pytest.approx(-1.0)
    assert stats.rank_correlation(a, np.array([1.0, 1.0, 2.0, 2.0])) == pytest.approx(0.894, abs=1e-3)
    assert np.isnan(stats.rank_correlation(a[:2], a[:2]))
    assert np.isnan(stats.rank_correlation(a, np.full(4, np.nan)))

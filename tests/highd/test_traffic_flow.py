"""Traffic-flow measures on hand-made trajectories with hand-computed values, and on a generated folder."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from highd2sumo import stats, synth
from highd2sumo import traffic_flow as tf
from highd2sumo.cli import main as cli_main

FR = 25
LENGTH = 420.0  # stretch (m)
CAR = 4.0  # box length (m)
KMH = 3.6


def _lane_id(direction: int, lane: int, markings: int) -> int:
    """HighD laneId of ``lane`` (1 = rightmost) with ``markings`` markings per carriageway."""
    return lane + 1 if direction == 1 else 2 * markings - lane + 1


def _traj(centre, frame, speed, direction, lane_id, markings, duration, region=None) -> tf.Trajectories:
    """Trajectories from road-frame box centres (m along the direction of travel) and speeds (m/s)."""
    centre, frame, speed = (np.asarray(a) for a in (centre, frame, speed))
    d = np.full(len(centre), direction)
    x = centre if direction == 2 else LENGTH - centre
    tracks = pd.DataFrame(
        {"frame": frame, "x": x - CAR / 2, "width": CAR, "xVelocity": speed if direction == 2 else -speed}
    )
    lane = stats.lanes_from_right(np.full(len(centre), lane_id), d, markings, markings) + 1
    lanes = {1: markings - 1, 2: markings - 1}
    return tf.trajectories(tracks, d, lane, FR, duration, lanes, region)


def _stream(v: float, spacing: float, seconds: float, first: float):
    """Box centres, frames and speeds of a platoon at constant speed ``v`` and ``spacing``, inside the stretch."""
    frames = np.arange(1, int(seconds * FR) + 1)
    front = first + v * (frames - 1) / FR
    n = int((front[-1] + CAR) // spacing) + 1
    centre = front[:, None] - spacing * np.arange(n)[None, :]
    inside = (centre - CAR / 2 >= 0) & (centre + CAR / 2 <= LENGTH)
    f = np.broadcast_to(frames[:, None], centre.shape)
    return centre[inside], f[inside], np.full(int(inside.sum()), v)


@pytest.mark.parametrize("direction", [1, 2])
def test_constant_stream_gives_q_and_k_exactly(direction):
    v, s = 25.0, 25.0  # 1 m per frame: every frame holds exactly 8 vehicles in a 200 m region
    centre, frame, speed = _stream(v, s, 130.0, LENGTH - 2.5)
    right = _lane_id(direction, 1, 3)
    region = (100.0, 300.0) if direction == 2 else (LENGTH - 300.0, LENGTH - 100.0)
    traj = _traj(centre, frame, speed, direction, right, 3, 130.0, region)
    cells = tf.edie_cells(traj)
    assert len(cells) == 2 * 2 * 2  # both carriageways, 2 lanes, 2 complete minutes
    mine = cells[(cells["direction"] == direction) & (cells["lane"] == 1)]
    assert mine["flow"].to_numpy() == pytest.approx([3600 * v / s] * 2, rel=1e-9)
    assert mine["density"].to_numpy() == pytest.approx([1000 / s] * 2, rel=1e-9)
    assert mine["speed"].to_numpy() == pytest.approx([v * KMH] * 2, rel=1e-9)
    assert list(mine["start"]) == [0.0, 60.0] and (mine["length"] == 200.0).all()
    empty = cells[(cells["direction"] != direction) | (cells["lane"] == 2)]
    assert (empty["flow"] == 0).all() and (empty["density"] == 0).all() and empty["speed"].isna().all()
    minutes = tf.carriageway_minutes(cells)
    mine_cw = minutes[minutes["direction"] == direction]
    assert mine_cw["flow"].to_numpy() == pytest.approx([1800.0, 1800.0])  # mean per lane of 2 lanes
    assert mine_cw["speed"].to_numpy() == pytest.approx([90.0, 90.0])


def test_measurement_region_trims_the_box_centres():
    assert tf.measurement_region(np.array([0.0, 400.0]), np.array([4.0, 18.0])) == pytest.approx((12.0, 399.0))
    with pytest.raises(ValueError, match="no region"):
        tf.measurement_region(np.array([0.0, 10.0]), np.array([4.0, 4.0]))


def _cells(flows: dict[tuple[int, int], list[float]], lanes: int = 2) -> pd.DataFrame:
    """Lane cells from per-(recording, direction) minute flows per lane (veh/h/lane), split -/+200 over 2 lanes."""
    rows = []
    for (rec, d), series in flows.items():
        for i, f in enumerate(series):
            for lane, share in zip(range(1, lanes + 1), (-200.0, 200.0), strict=True):
                rows.append(dict(recording=rec, direction=d, lane=lane, lanes=lanes, start=60.0 * i,
                                 flow=f + share, density=(f + share) / 100.0, length=400.0))  # fmt: skip
    return pd.DataFrame(rows)


def test_capacity_is_the_highest_level_held_five_minutes():
    flows = [1000, 2000, 2100, 2200, 2050, 2300, 1900, 2500, 1000]
    # windows of 5: minima 1000, 2000, 1900, 1900, 1000 -> 2000; the 1-minute peak is 2500
    assert tf.sustained_level(np.array(flows), 5) == 2000.0
    assert np.isnan(tf.sustained_level(np.array(flows[:4]), 5))
    cap = tf.capacity(_cells({(1, 1): flows, (1, 2): [1500.0] * 6, (2, 1): [900.0] * 4}))
    by = cap.set_index(["recording", "direction"])
    assert by.loc[(1, 1), "capacity"] == pytest.approx(2000.0) and by.loc[(1, 1), "peak"] == pytest.approx(2500.0)
    assert by.loc[(1, 2), "capacity"] == pytest.approx(1500.0) and by.loc[(1, 1), "minutes"] == 9
    assert np.isnan(by.loc[(2, 1), "capacity"]) and by.loc[(2, 1), "peak"] == pytest.approx(900.0)
    s = tf.summarise(_cells({(1, 1): flows, (1, 2): [1500.0] * 6, (2, 1): [900.0] * 4}), pd.DataFrame())
    assert s.capacity_max == pytest.approx(2000.0) and s.capacity_median == pytest.approx(1750.0)
    assert s.peak_lane == pytest.approx(2700.0) and s.peak_carriageway == pytest.approx(2500.0)


def _fd_cells(densities: np.ndarray) -> pd.DataFrame:
    """Lane cells on a triangular diagram: 100 km/h up to 25 veh/km (2,500 veh/h), jam density 125 veh/km."""
    flow = np.where(densities <= 25.0, 100.0 * densities, 25.0 * (125.0 - densities))
    return pd.DataFrame({"density": densities, "flow": flow})


def test_critical_density_of_a_triangular_diagram():
    k = np.arange(1, 401) * 0.25  # 10 cells per 2.5 veh/km bin
    cd = tf.critical_density(_fd_cells(k))
    # bin [25, 27.5): k = 25.00..27.25, mean 26.125 -> 25 * (125 - 26.125); [22.5, 25): 100 * 23.625
    assert cd.density == pytest.approx(26.25) and cd.flow == pytest.approx(25.0 * (125.0 - 26.125))
    assert cd.bins.set_index("density").loc[23.75, "flow"] == pytest.approx(2362.5)
    assert cd.reason == ""


def test_critical_density_is_nan_without_a_peak():
    free = tf.critical_density(_fd_cells(np.arange(1, 81) * 0.25))  # up to 20 veh/km: flow still rising
    assert np.isnan(free.density) and "still rises" in free.reason and "18.8" in free.reason
    sparse = tf.critical_density(_fd_cells(np.array([1.0, 2.0, 30.0])))  # no bin with 5 cells
    assert np.isnan(sparse.density) and "no density bin" in sparse.reason
    # a bin with 4 cells does not count: the peak bin below it stays the edge
    k = np.concatenate([np.arange(1, 81) * 0.25, [40.0, 40.5, 41.0, 41.5]])
    assert np.isnan(tf.critical_density(_fd_cells(k)).density)


def _band_model(direction, v_free, v_band, c, band, period, offset, seconds, spacing=50.0) -> tf.Trajectories:
    """A kinematic band model: vehicles drive v_free, and v_band while ``x + c t`` mod period is in [offset, offset + band).

    ``c`` > 0: the band moves upstream at c (m/s); c < 0: downstream.
    """
    n_frames = int(seconds * FR)
    x = LENGTH + 50.0 - spacing * np.arange(int((v_free * seconds + LENGTH + 3000.0) / spacing))
    cs, fs, vs = [], [], []
    for f in range(1, n_frames + 1):
        t = (f - 1) / FR
        v = np.where((x + c * t - offset) % period < band, v_band, v_free)
        inside = (x - CAR / 2 >= 0) & (x + CAR / 2 <= LENGTH)
        cs.append(x[inside])
        fs.append(np.full(int(inside.sum()), f))
        vs.append(v[inside])
        x = x + v / FR
    return _traj(np.concatenate(cs), np.concatenate(fs), np.concatenate(vs), direction,
                 _lane_id(direction, 1, 2), 2, seconds)  # fmt: skip


@pytest.mark.parametrize("direction", [1, 2])
def test_a_band_moving_upstream_at_15_kmh_is_found(direction):
    c, v_free, v_jam = 15 / KMH, 90 / KMH, 18 / KMH
    period, offset, band = 600.0, 100.0, 200.0
    traj = _band_model(direction, v_free, v_jam, c, band, period, offset, 360.0)
    waves = tf.find_waves(traj)
    assert len(waves) == 2
    assert waves["wave_speed"].to_numpy() == pytest.approx([-15.0, -15.0], abs=2.0)
    assert waves["trough_speed"].to_numpy() == pytest.approx([18.0, 18.0], abs=5.0)
    assert (waves["direction"] == direction).all() and (waves["lane"] == 1).all()
    assert (waves["detectors"] == 8).all()
    # the band's middle passes the downstream detector's centre (region end minus half a cell)
    series = tf.detector_series(traj, direction, 1)
    cell = traj.length / series.speed.shape[1]
    x_down = traj.region[1] - cell / 2 if direction == 2 else traj.region[0] + cell / 2
    road = x_down if direction == 2 else LENGTH - x_down
    expected = [(offset + band / 2 + m * period - road) / c for m in (1, 2)]
    assert waves["time"].to_numpy() == pytest.approx(expected, abs=3.0)
    assert waves["duration"].to_numpy() == pytest.approx([band / c] * 2, abs=10.0)  # plus the cell's blur
    s = tf.summarise(tf.edie_cells(traj), waves)
    assert s.median("wave_speed") == pytest.approx(-15.0, abs=2.0)


def test_free_flow_and_downstream_dips_make_no_wave():
    steady = _band_model(2, 30.0, 30.0, 15 / KMH, 100.0, 600.0, 100.0, 300.0)
    assert len(tf.find_waves(steady)) == 0
    # a slow zone (54 km/h) moving downstream at 36 km/h: dips at every detector, in the wrong order
    moving = _band_model(2, 30.0, 15.0, -10.0, 100.0, 800.0, 100.0, 300.0)
    series = tf.detector_series(moving, 2, 1)
    assert np.nanmin(series.speed) == pytest.approx(54.0, abs=1e-6)
    assert len(tf.find_waves(moving)) == 0
    # an upstream band whose speed stays above DIP_CEILING is free flow, not a wave
    mild = _band_model(2, 120 / KMH, 80 / KMH, 15 / KMH, 200.0, 600.0, 100.0, 360.0)
    assert len(tf.find_waves(mild)) == 0
    assert len(tf.waves_in_series(tf.detector_series(mild, 2, 1), ceiling=np.inf)) == 2


def test_speed_field_of_a_lane():
    traj = _band_model(2, 25.0, 25.0, 15 / KMH, 100.0, 600.0, 100.0, 70.0)
    field = tf.speed_field(traj, 2, 1, title="t")
    assert field.speed.shape == (len(field.position) - 1, len(field.time) - 1) == (40, 70)
    assert np.nanmin(field.speed) == pytest.approx(90.0) and np.nanmax(field.speed) == pytest.approx(90.0)


def test_parse_folders(tmp_path):
    odd = tmp_path / "a=b"
    odd.mkdir()
    assert stats.parse_folders(["dense=data/x", "data/y", str(odd), "x/y=z"]) == [
        ("dense", "data/x"), ("data/y", "data/y"), (str(odd), str(odd)), ("x/y=z", "x/y=z"),
    ]  # fmt: skip


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    out = tmp_path_factory.mktemp("flow")
    synth.generate(out, [1], 1.0, 11)
    return out


def test_stats_prints_the_traffic_flow_table_and_draws_the_figure(root, tmp_path, capsys):
    md, png = tmp_path / "stats.md", tmp_path / "fd.png"
    assert cli_main(["stats", str(root), "--markdown", str(md), "--figure", str(png)]) == 0
    out = capsys.readouterr().out
    assert "Traffic flow" in out and "critical density" in out and "Per recording" in out
    parts, total = stats.summarise(root)
    tabs = stats.tables(parts, total)
    assert tabs[-1][0] == tf.FLOW_TITLE
    assert md.read_text() == f"Statistics of `{root}` (`highd2sumo stats`)\n\n" + stats.to_markdown(tabs)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    cells = total.flow_cells
    assert len(cells) == 6 and set(cells["lane"]) == {1, 2, 3} and (cells["flow"] > 0).any()
    assert cells["speed"].dropna().between(40.0, 160.0).all()


def test_stats_on_several_labelled_folders(root, tmp_path, capsys):
    md = tmp_path / "two.md"
    assert cli_main(["stats", f"first={root}", f"second={root}", "--recordings", "1", "--markdown", str(md)]) == 0
    out = capsys.readouterr().out
    assert out.count(tf.FLOW_TITLE[:20]) == 2 and "Traffic flow by folder" in out
    text = md.read_text()
    assert "| quantity | first | second | published |" in text
    assert f"## first: `{root}`" in text and f"## second: `{root}`" in text
    assert "critical density, all folders' lane cells pooled" in text  # the branches of all folders together


def test_pooled_critical_density_row():
    free = pd.DataFrame({"density": np.repeat([5.0, 10.0, 15.0], 6), "flow": np.repeat([800.0, 1500.0, 2000.0], 6)})
    jam = pd.DataFrame({"density": np.repeat([30.0, 50.0], 6), "flow": np.repeat([1200.0, 900.0], 6)})
    pooled = tf.critical_density(pd.concat([free, jam], ignore_index=True))
    assert pooled.density == pytest.approx(16.25) and pooled.flow == pytest.approx(2000.0)  # bin [15, 17.5)
    assert np.isnan(tf.critical_density(free).density)  # the free branch alone has no peak

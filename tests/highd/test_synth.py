"""Synthetic HighD recordings: layout, types, semantics, determinism (real libsumo runs)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from highd2sumo import schema, stats, synth, writer
from highd2sumo.cli import main as cli_main
from highd2sumo.picture import image_size

MINUTES = 1.0
SEED = 7


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth")
    assert synth.generate(out, 1, MINUTES, SEED) == [1]
    return out


@pytest.fixture(scope="module")
def rec(root):
    files = schema.recording_files(root, 1)
    tracks = pd.read_csv(files["tracks"], engine="pyarrow")
    meta = pd.read_csv(files["tracksMeta"], engine="pyarrow")
    rmeta = pd.read_csv(files["recordingMeta"], engine="pyarrow", dtype={"startTime": str})
    upper = np.array(schema.parse_markings(rmeta["upperLaneMarkings"].iloc[0]))
    lower = np.array(schema.parse_markings(rmeta["lowerLaneMarkings"].iloc[0]))
    return tracks, meta, rmeta, upper, lower


def _kind_ok(series: pd.Series, kind: str) -> bool:
    if kind == schema.INT:
        return pd.api.types.is_integer_dtype(series.dtype)
    if kind == schema.FLOAT:
        return pd.api.types.is_float_dtype(series.dtype)
    return series.map(lambda v: isinstance(v, str)).all()


def test_files_columns_and_types(root, rec):
    tracks, meta, rmeta, upper, lower = rec
    files = schema.recording_files(root, 1)
    assert all(p.exists() for p in files.values())
    assert not [p for p in files["tracks"].parent.iterdir() if p.name.startswith(".")]  # no temp left
    for df, columns in ((tracks, schema.TRACKS_COLUMNS), (meta, schema.TRACKS_META_COLUMNS)):
        assert list(df.columns) == list(columns)
        for c, kind in columns.items():
            assert _kind_ok(df[c], kind), c
            if kind != schema.STR:
                assert df[c].notna().all(), c
    assert list(rmeta.columns) == list(schema.RECORDING_META_COLUMNS)
    assert len(rmeta) == 1
    r = rmeta.iloc[0]
    assert r["id"] == 1 and r["frameRate"] == 25 and r["duration"] == MINUTES * 60
    assert r["numVehicles"] == len(meta) == r["numCars"] + r["numTrucks"]
    assert r["numTrucks"] == (meta["class"] == "Truck").sum() > 0
    assert set(meta["class"]) <= set(schema.CLASSES)
    assert r["speedLimit"] == -1 or 20 < r["speedLimit"] < 45
    assert r["weekDay"] in ("Mon", "Tue", "Wed", "Thu", "Fri") and len(r["startTime"]) == 5
    assert len(upper) == len(lower) == 4 and np.all(np.diff(upper) > 3) and upper[-1] < lower[0]
    assert abs(r["totalDrivenDistance"] - meta["traveledDistance"].sum()) < 1.0
    assert abs(r["totalDrivenTime"] - meta["numFrames"].sum() / 25) < 0.05
    # two decimals, no quoting, like HighD's files
    line = files["tracks"].read_text().splitlines()[1]
    assert '"' not in line and all(len(v.split(".")[1]) == 2 for v in line.split(",") if "." in v)
    with Image.open(files["highway"]) as img:
        assert img.format == "PNG"
        stretch = (tracks["frontSightDistance"] + tracks["backSightDistance"]).median()
        assert img.size == image_size(stretch, lower)
        assert 1000 <= img.size[0] <= 1060  # ~420 m at 0.404 m/px


def test_directions_frames_and_meta(rec):
    tracks, meta, _, _, _ = rec
    m = meta.set_index("id")
    d = m["drivingDirection"].reindex(tracks["id"]).to_numpy()
    assert set(np.unique(d)) == {1, 2}
    assert (tracks["xVelocity"].to_numpy()[d == 1] < 0).all()
    assert (tracks["xVelocity"].to_numpy()[d == 2] > 0).all()
    t = tracks.sort_values(["id", "frame"])
    g = t.groupby("id")
    dx = g["x"].diff().dropna()
    dd = m["drivingDirection"].reindex(t.loc[dx.index, "id"]).to_numpy()
    assert (dx.to_numpy()[dd == 1] <= 0).all() and (dx.to_numpy()[dd == 2] >= 0).all()
    assert tracks["frame"].min() == 1 and tracks["frame"].max() == MINUTES * 60 * 25
    assert (g["frame"].diff().dropna() == 1).all()  # contiguous
    assert (g["frame"].min() == m["initialFrame"]).all()
    assert (g["frame"].max() == m["finalFrame"]).all()
    assert (g.size() == m["numFrames"]).all()
    assert (m["finalFrame"] - m["initialFrame"] + 1 == m["numFrames"]).all()
    assert list(m.index) == list(range(1, len(m) + 1))
    assert (m.sort_index()["initialFrame"].diff().dropna() >= 0).all()  # ids in order of appearance
    # the whole body inside the observed stretch, sizes like HighD's
    assert (tracks["x"] >= 0).all() and (tracks["frontSightDistance"] >= 0).all()
    cars, trucks = m[m["class"] == "Car"], m[m["class"] == "Truck"]
    assert cars["width"].between(3.3, 6.3).all() and cars["height"].between(1.5, 2.3).all()
    assert trucks["width"].between(6.9, 19).all() and trucks["height"].between(2.3, 2.7).all()
    assert cars["meanXVelocity"].mean() > trucks["meanXVelocity"].mean() + 3
    speed = tracks["xVelocity"].abs().groupby(tracks["id"])
    assert np.allclose(speed.mean().round(2), m["meanXVelocity"], atol=0.011)
    assert np.allclose(speed.min(), m["minXVelocity"]) and np.allclose(speed.max(), m["maxXVelocity"])


def test_lane_ids_match_markings(rec):
    tracks, meta, _, upper, lower = rec
    yc = tracks["y"].to_numpy() + tracks["height"].to_numpy() / 2
    expected = 1 + (yc[:, None] > np.concatenate([upper, lower])[None, :]).sum(axis=1)
    assert (tracks["laneId"].to_numpy() == expected).all()
    d = meta.set_index("id")["drivingDirection"].reindex(tracks["id"]).to_numpy()
    assert set(tracks["laneId"][d == 1]) <= {2, 3, 4} and set(tracks["laneId"][d == 2]) <= {6, 7, 8}
    # numLaneChanges counts laneId changes
    t = tracks.sort_values(["id", "frame"])
    changes = (t.groupby("id")["laneId"].diff().fillna(0) != 0).groupby(t["id"]).sum()
    assert (changes.to_numpy() == meta.set_index("id")["numLaneChanges"].to_numpy()).all()


def _expected_neighbours(frame_rows: pd.DataFrame, direction: dict[int, int]) -> dict[int, dict[str, int]]:
    """Brute-force neighbours of one frame from positions (independent of writer's search)."""
    out = {}
    rows = frame_rows.to_dict("records")
    for r in rows:
        d = direction[r["id"]]
        sgn = 1 if d == 2 else -1
        front = r["x"] + r["width"] if d == 2 else -r["x"]
        rear = r["x"] if d == 2 else -(r["x"] + r["width"])
        left = r["laneId"] - 1 if d == 2 else r["laneId"] + 1
        right = r["laneId"] + 1 if d == 2 else r["laneId"] - 1
        res = {}
        for name, lane in (("", r["laneId"]), ("left", left), ("right", right)):
            ahead, behind, along = [], [], []
            for o in rows:
                if o["id"] == r["id"] or o["laneId"] != lane:
                    continue
                o_front = o["x"] + o["width"] if sgn > 0 else -o["x"]
                o_rear = o["x"] if sgn > 0 else -(o["x"] + o["width"])
                if o_rear > front:
                    ahead.append((o_rear, o["id"]))
                elif o_front < rear:
                    behind.append((-o_front, o["id"]))
                else:
                    along.append(o["id"])
            key = (lambda s: s[0].lower() + s[1:]) if not name else (lambda s, n=name: n + s)
            res[key("Preceding" + "Id")] = min(ahead)[1] if ahead else 0
            res[key("Following" + "Id")] = min(behind)[1] if behind else 0
            if name:
                res[key("Alongside" + "Id")] = along
        out[r["id"]] = res
    return out


def test_neighbours_match_positions(rec):
    tracks, meta, _, _, _ = rec
    direction = dict(zip(meta["id"], meta["drivingDirection"], strict=True))
    rng = np.random.default_rng(0)
    frames = rng.choice(tracks["frame"].unique(), size=40, replace=False)
    checked = {c: 0 for c in schema.NEIGHBOUR_COLUMNS}
    for f in frames:
        rows = tracks[tracks["frame"] == f]
        exp = _expected_neighbours(rows, direction)
        for r in rows.to_dict("records"):
            e = exp[r["id"]]
            for c in schema.NEIGHBOUR_COLUMNS:
                if "Alongside" in c:
                    assert (r[c] == 0 and not e[c]) or r[c] in e[c], (f, r["id"], c)
                else:
                    assert r[c] == e[c], (f, r["id"], c)
                checked[c] += r[c] != 0
    assert all(v > 0 for v in checked.values()), checked  # every kind of neighbour occurs


def test_dhw_thw_ttc_consistent(rec):
    tracks, meta, _, _, _ = rec
    t = tracks
    direction = meta.set_index("id")["drivingDirection"]
    d = direction.reindex(t["id"]).to_numpy()
    key = t.set_index(["frame", "id"])
    has = t["precedingId"].to_numpy() > 0
    p = key.loc[list(zip(t["frame"][has], t["precedingId"][has], strict=True))]
    x, w = t["x"].to_numpy()[has], t["width"].to_numpy()[has]
    gap = np.where(d[has] == 2, p["x"].to_numpy() - (x + w), x - (p["x"].to_numpy() + p["width"].to_numpy()))
    assert (gap > 0).all()
    assert np.allclose(t["dhw"].to_numpy()[has], gap, atol=0.011)
    v = t["xVelocity"].abs().to_numpy()[has]
    assert np.allclose(t["thw"].to_numpy()[has], t["dhw"].to_numpy()[has] / v, atol=0.011)
    assert np.allclose(t["precedingXVelocity"].to_numpy()[has], p["xVelocity"].to_numpy())
    closing = v - p["xVelocity"].abs().to_numpy()
    ttc = t["ttc"].to_numpy()[has]
    assert (ttc[closing <= 0] == 0).all()
    c = closing > 0.05
    assert c.any() and np.allclose(ttc[c], t["dhw"].to_numpy()[has][c] / closing[c], rtol=0.02, atol=0.05)
    for col in ("dhw", "thw", "ttc", "precedingXVelocity"):
        assert (t[col].to_numpy()[~has] == 0).all(), col
    # sight distances from the box centre to the stretch ends
    total = t["frontSightDistance"] + t["backSightDistance"]
    assert total.max() - total.min() < 0.021  # each rounded to 1 cm
    # tracksMeta minima: -1 when never defined
    m = meta.set_index("id")
    for col, src in (("minDHW", "dhw"), ("minTHW", "thw"), ("minTTC", "ttc")):
        pos = t[src].where(t[src] > 0).groupby(t["id"]).min().fillna(-1)
        assert np.allclose(pos.to_numpy(), m[col].to_numpy()), col
    assert (m["minDHW"] == -1).any() and (m["minDHW"] > 0).any()


def test_no_overlapping_vehicles(rec):
    tracks = rec[0]
    assert synth.overlapping_pairs(tracks) == 0
    # the check itself finds an overlap when there is one
    bad = tracks.copy()
    i = bad.index[bad["precedingId"] > 0][0]
    p = bad[(bad["frame"] == bad.at[i, "frame"]) & (bad["id"] == bad.at[i, "precedingId"])].index[0]
    bad.loc[p, ["x", "y"]] = bad.loc[i, ["x", "y"]].to_numpy() + [0.5, 0.1]
    assert synth.overlapping_pairs(bad) >= 1


def test_lane_changes_are_gradual(rec):
    tracks, meta, _, _, _ = rec
    assert (meta["numLaneChanges"] > 0).sum() >= 3
    durations = stats.lane_change_durations(tracks)
    assert len(durations) >= 2
    assert (durations > 2.0).all(), durations
    assert 3.5 <= np.median(durations) <= 7.0
    # the lateral position moves in many small steps, never jumps
    t = tracks.sort_values(["id", "frame"])
    dy = t.groupby("id")["y"].diff().abs().dropna()
    assert dy.max() < 0.1


def test_determinism_and_seed(root, tmp_path):
    again = tmp_path / "again"
    other = tmp_path / "other"
    synth.generate(again, [1], MINUTES, SEED)
    synth.generate(other, [1], MINUTES, SEED + 100)
    a, b, c = (schema.recording_files(r, 1) for r in (root, again, other))
    for key in a:
        assert a[key].read_bytes() == b[key].read_bytes(), key
    assert a["tracks"].read_bytes() != c["tracks"].read_bytes()


def test_existing_recording_is_kept(root, capsys):
    files = schema.recording_files(root, 1)
    before = files["tracks"].stat().st_mtime_ns
    with pytest.raises(FileExistsError):
        synth.generate(root, 1, MINUTES, SEED)
    code = cli_main(["synth", "--out", str(root), "--recordings", "1", "--minutes", "0.1", "--seed", "1"])
    assert code == 2 and "--force" in capsys.readouterr().err
    assert files["tracks"].stat().st_mtime_ns == before


def test_densities_and_markings_vary_across_recordings():
    plans = [synth.plan_recording(r, 5.0, 2026) for r in range(1, 13)]
    flows = np.array([cw.flow for p in plans for cw in p.carriageways])
    assert flows.min() < 2500 and flows.max() > 4000  # free flow to dense (3 lanes)
    shares = [cw.truck_share for p in plans for cw in p.carriageways]
    assert 0.1 < np.mean(shares) < 0.3
    assert len({p.upper_markings for p in plans}) == 12
    lc = np.array([cw.lc_duration for p in plans for cw in p.carriageways])
    assert ((lc >= 4.5) & (lc <= 5.5)).all() and lc.std() > 0.1
    with pytest.raises(ValueError, match="lanes"):
        synth.plan_recording(1, 5.0, 1, lanes=4)


def test_conditions_scale_only_the_demand():
    for r in range(1, 13):
        base = synth.plan_recording(r, 5.0, 2026)
        assert base.condition is synth.CONDITIONS["default"]
        for name in ("dense", "congested"):
            other = synth.plan_recording(r, 5.0, 2026, condition=name)
            cond = synth.CONDITIONS[name]
            # the same draws: road, calendar and truck shares are the default's
            assert (other.upper_markings, other.speed_limit, other.start_time) == (
                base.upper_markings, base.speed_limit, base.start_time)
            assert [c.truck_share for c in other.carriageways] == [c.truck_share for c in base.carriageways]
            per_lane = np.array([c.flow / 3 for c in other.carriageways])
            assert (per_lane >= 0.85 * cond.flow_range[0] - 1e-9).all() and (per_lane <= cond.max_lane_flow).all()
            assert per_lane.min() > max(c.flow / 3 for c in base.carriageways) * 0.9 or name == "congested"
    assert synth.CONDITIONS["congested"].bottleneck is not None and synth.CONDITIONS["dense"].bottleneck is None
    with pytest.raises(ValueError, match="unknown condition 'jam'"):
        synth.plan_recording(1, 5.0, 1, condition="jam")


def test_conditions_enter_as_configured():
    """Dense demand enters at the lane's mean speed, congested demand 300 m down the road; the default as before."""
    import dataclasses

    plan = synth.plan_recording(1, 1.0, 2026)
    for name, speed, lo in (("default", "max", 0.0), ("dense", "avg", 0.0), ("congested", "max", 300.0)):
        cond = synth.CONDITIONS[name]
        dem = synth._demand(np.random.default_rng(7), plan.carriageways[0], 0.0, 3, 60.0, cond.entry_offset)
        assert cond.depart_speed == speed and lo <= dem["pos"].min() and dem["pos"].max() <= lo + synth.ENTRY_SPREAD
        xml = synth._routes_xml(dem, depart_speed=cond.depart_speed)
        assert xml.count(f'departSpeed="{speed}"') == len(dem["depart"])
    plain = synth._demand(np.random.default_rng(7), plan.carriageways[0], 0.0, 3, 60.0)
    assert plain["pos"].tolist() == synth._demand(np.random.default_rng(7), plan.carriageways[0], 0.0, 3, 60.0,
                                                   0.0)["pos"].tolist()
    with pytest.raises(ValueError, match="entry_offset >= 0"):
        dataclasses.replace(synth.CONDITIONS["congested"], entry_offset=-1.0)


def test_condition_configs_load(tmp_path):
    from highd2sumo.splits import load_config

    for name, condition in (("synthetic", "default"), ("synthetic-dense", "dense"),
                            ("synthetic-congested", "congested")):
        cfg = load_config(name, base=tmp_path)
        assert cfg.synth is not None and cfg.synth.condition == condition
        test = set(cfg.split("drl", "test"))
        assert not test & set(cfg.split("predictor", "train")) and max(test) <= cfg.synth.recordings
    bad = tmp_path / "bad.toml"
    bad.write_text('[dataset]\nname="x"\nhighd_dir="a"\nscenario_dir="b"\n[synth]\ncondition="jam"\n'
                   '[splits.drl]\ntest=[1]\n')
    with pytest.raises(ValueError, match="bad.toml: \\[synth\\] condition must be one of"):
        load_config(bad)
    bad.write_text(bad.read_text().replace('condition="jam"', 'speed=3'))
    with pytest.raises(ValueError, match="unknown keys \\['speed'\\]"):
        load_config(bad)
    with pytest.raises(SystemExit):  # argparse refuses an unknown condition
        cli_main(["synth", "--out", str(tmp_path), "--condition", "jam"])


def test_writer_neighbours_on_hand_made_frame():
    # direction 2 (drives +x), lane markings 24/28/32/36 -> lanes 6 (top), 7, 8
    kin = pd.DataFrame(
        {
            "frame": [1, 1, 1, 1, 1],
            "id": [1, 2, 3, 4, 5],
            "x": [100.0, 120.0, 80.0, 102.0, 130.0],
            "y": [29.0, 29.0, 29.0, 25.0, 33.0],
            "width": [5.0, 5.0, 5.0, 5.0, 5.0],
            "height": [2.0, 2.0, 2.0, 2.0, 2.0],
            "drivingDirection": [2] * 5,
            "xVelocity": [30.0, 25.0, 32.0, 30.0, 30.0],
        }
    )
    t = writer.derive_tracks(kin, [8.0, 12.0, 16.0, 20.0], [24.0, 28.0, 32.0, 36.0], 400.0).set_index("id")
    assert list(t["laneId"]) == [7, 7, 7, 6, 8]
    assert t.loc[1, "precedingId"] == 2 and t.loc[1, "followingId"] == 3
    assert t.loc[1, "leftAlongsideId"] == 4 and t.loc[1, "rightPrecedingId"] == 5  # left = upper lane
    assert t.loc[1, "dhw"] == 15.0 and t.loc[1, "thw"] == 0.5 and t.loc[1, "ttc"] == 3.0
    assert t.loc[3, "ttc"] == pytest.approx(15.0 / 2.0) and t.loc[2, "ttc"] == 0 and t.loc[2, "dhw"] == 0
    assert t.loc[1, "frontSightDistance"] == 297.5 and t.loc[1, "backSightDistance"] == 102.5


def test_two_lane_recording_and_bad_arguments(tmp_path, capsys):
    synth.generate(tmp_path, [3], 0.5, 3, lanes=2)
    files = schema.recording_files(tmp_path, 3)
    tracks = pd.read_csv(files["tracks"], engine="pyarrow")
    rmeta = pd.read_csv(files["recordingMeta"], engine="pyarrow", dtype={"startTime": str})
    assert len(schema.parse_markings(rmeta["upperLaneMarkings"].iloc[0])) == 3
    assert set(tracks["laneId"]) <= {2, 3, 5, 6} and {2, 3, 5, 6} & set(tracks["laneId"])
    assert synth.overlapping_pairs(tracks) == 0
    assert cli_main(["synth", "--out", str(tmp_path), "--recordings", "0", "--minutes", "1"]) == 2
    assert cli_main(["synth", "--out", str(tmp_path), "--recordings", "1", "--minutes", "-1"]) == 2
    assert "minutes must be > 0" in capsys.readouterr().err


def test_reader_validates_generated_recordings(root, rec, capsys):
    from highd2sumo.readers.highd import read_recording

    tracks, meta, _, upper, lower = rec
    r = read_recording(root, 1)
    assert len(r.tracks) == len(tracks) and len(r.tracks_meta) == len(meta)
    assert r.lanes(1) == r.lanes(2) == 3
    assert np.allclose(r.upper_markings, upper) and np.allclose(r.lower_markings, lower)
    assert (r.tracks["x"].to_numpy() == tracks.sort_values(["id", "frame"])["x"].to_numpy()).all()
    assert cli_main(["validate", "--highd", str(root)]) == 0
    assert "recording 01: ok" in capsys.readouterr().out


def test_drift_before_a_lane_change():
    # one vehicle: 4 s still at y = 1.875, a 4 s move to the next lane at constant speed, 2 s still
    still, move = np.full(100, 1.875), 1.875 + 3.75 * np.arange(1, 101) / 100
    y = np.concatenate([still, move, np.full(50, move[-1])])
    n = len(y)
    frame, vid = np.arange(1, n + 1), np.zeros(n, np.int64)
    starts = np.zeros(n, bool)
    starts[0] = True
    off = synth._drift(y, frame, vid, starts, np.array([0.4]), np.array([2.0]))
    assert (off[:49] == 0).all()  # more than 2 s before the move: none
    pre = off[50:100]
    assert (np.diff(pre) >= 0).all() and 0.39 < pre[-1] <= 0.4  # grows towards the line it will cross
    assert (off[100:200] <= 0.4).all() and (np.diff(off[100:200]) <= 0).all()  # given back during the move
    assert abs(off[199]) < 1e-9 and (off[200:] == 0).all()  # centred in the new lane
    down = synth._drift(y[::-1].copy(), frame, vid, starts, np.array([0.4]), np.array([2.0]))
    assert down.min() < -0.39 and down.max() <= 0  # a move the other way drifts the other way
    assert (synth._drift(y, frame, vid, starts, np.array([0.0]), np.array([2.0])) == 0).all()


def test_short_headways_and_cut_ins(rec):
    """Following vehicles sit near HighD's ~1 s gaps (not the old ~2 s) and no box overlaps."""
    tracks, meta, _, _, _ = rec
    thw = tracks.loc[tracks["precedingId"] > 0, "thw"].to_numpy()
    assert 0.6 <= stats.histogram_mode(thw, 0.1) <= 1.3
    assert stats.share_below(thw, 1.0) > 0.1
    cars = meta[meta["class"] == "Car"]
    assert cars["meanXVelocity"].mean() * 3.6 > 100
    d = meta.set_index("id")["drivingDirection"]
    cut, _, _ = stats.new_follower_headways(tracks, d)
    assert len(cut) >= 3 and (cut > 0).all()


class _FakeSumo:
    """The two libsumo calls the memory effect makes, on a fixed set of vehicles."""

    def __init__(self, speeds):
        self.speeds = speeds
        self.taus = {}
        self.vehicle = self

    def getIDList(self):  # noqa: N802
        return tuple(self.speeds)

    def getSpeed(self, vid):  # noqa: N802
        return self.speeds[vid]

    def setTau(self, vid, tau):  # noqa: N802
        self.taus[vid] = tau


def test_memory_lengthens_gaps_in_slow_traffic_only():
    tau0 = np.array([0.8, 1.0, 1.2])
    mem = synth._Memory(tau0)
    fake = _FakeSumo({"0": 0.0, "1": synth.MEMORY_SPEED * 1.2, "2": synth.MEMORY_SPEED / 2})
    f = synth.JAM_GAP_FACTOR
    k = synth.MEMORY_EVERY / synth.MEMORY_TIME
    mem.update(fake)
    # a driver enters with the level of its entry speed (MEMORY_FROM_ENTRY): standing 0, half MEMORY_SPEED 0.5
    assert synth.MEMORY_FROM_ENTRY and mem.level == pytest.approx([0.0, 1.0, 0.5])
    assert fake.taus == pytest.approx({"0": f * 0.8, "2": (f + (1 - f) * 0.5) * 1.2})
    # vehicle 1 drives faster than MEMORY_SPEED: its calibrated gap is never touched
    assert "1" not in fake.taus and mem.tau[1] == 1.0
    # from then on the level relaxes towards the target: vehicle 0 speeds up to MEMORY_SPEED, one step of k
    fake.speeds["0"] = synth.MEMORY_SPEED
    mem.update(fake)
    assert mem.level == pytest.approx([k, 1.0, 0.5])
    assert fake.taus["0"] == pytest.approx(0.8 * (f + (1 - f) * k))
    for _ in range(2000):  # converged: its calibrated gap again
        mem.update(fake)
    assert fake.taus["0"] == pytest.approx(0.8, abs=0.011)
    # a vehicle first seen later (entered standing) starts at level 0; the others keep theirs
    mem = synth._Memory(np.array([0.8, 1.0, 1.2, 0.9]))
    mem.update(_FakeSumo({"0": synth.MEMORY_SPEED}))
    mem.update(_FakeSumo({"0": synth.MEMORY_SPEED, "3": 0.0}))
    assert mem.level == pytest.approx([1.0, 1.0, 1.0, 0.0])

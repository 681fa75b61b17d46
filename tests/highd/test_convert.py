"""The convert command: output format, idempotence and --force, --skip-invalid, lane counts."""

from __future__ import annotations

import filecmp
import hashlib
import json

import pandas as pd
import pyarrow.parquet as pq
import pytest

import highd2sumo
import sumo_net
from highd2sumo import fixtures, schema
from highd2sumo.convert import convert
from highd2sumo.scenario_format import read_index, read_manifest
from tests.highd.conftest import run_cli, run_main

TRAJ_TYPES = {
    "frame": "int32", "id": "int32", "x": "double", "y": "double", "speed": "float", "vy": "float",
    "accel": "float", "lane": "int8", "manoeuvre": "dictionary<values=string, indices=int8, ordered=0>",
    "ttlc": "float", "class": "dictionary<values=string, indices=int8, ordered=0>", "length": "float",
    "width": "float",
}
VEHICLE_COLUMNS = ["id", "class", "length", "width", "first_frame", "last_frame", "x_first", "x_last",
                   "lane_first", "lane_last", "speed_first", "speed_mean", "num_lane_changes"]
MANIFEST_KEYS = {"format_version", "converter_version", "sumo_version", "recording", "direction", "location_id",
                 "frame_rate", "step_length", "lanes", "num_vehicles", "num_frames", "first_frame", "last_frame",
                 "x_mirror", "stretch", "lane_markings", "lane_width", "speed_limit", "sources"}


def _digest(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_format(small_root, tmp_path):
    out = tmp_path / "out"
    report = convert(small_root, out)
    assert report.converted == ["01-d1", "01-d2"] and not report.skipped
    index = read_index(out)
    assert [(e["name"], e["recording"], e["direction"], e["lanes"], e["vehicles"]) for e in index] == [
        ("01-d1", 1, 1, 3, 3), ("01-d2", 1, 2, 3, 2)]
    for e in index:
        folder = out / e["name"]
        assert sorted(p.name for p in folder.iterdir()) == sorted(
            ["trajectories.parquet", "vehicles.parquet", "routes.rou.xml", "network.net.xml",
             "scenario.sumocfg", "manifest.json"])
        schema_ = pq.read_schema(folder / "trajectories.parquet")
        assert {f.name: str(f.type) for f in schema_} == TRAJ_TYPES
        traj = pd.read_parquet(folder / "trajectories.parquet")
        assert traj.equals(traj.sort_values(["frame", "id"]))
        assert set(traj["manoeuvre"].astype(str)) <= {"LK", "LLC", "RLC"}
        assert list(pd.read_parquet(folder / "vehicles.parquet").columns) == VEHICLE_COLUMNS
        m = read_manifest(folder)
        assert set(m) == MANIFEST_KEYS
        assert m["converter_version"] == highd2sumo.__version__ and m["sumo_version"] == "1.28.0"
        assert (m["x_mirror"] is None) == (e["direction"] == 2)
        assert m["num_frames"] == e["frames"] == m["last_frame"] - m["first_frame"] + 1
        assert m["lane_markings"] == fixtures.MARKINGS_3[e["direction"] - 1]
        files = schema.recording_files(small_root, 1)
        assert m["sources"] == {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
                                for k, p in files.items() if k != "highway"}
        assert filecmp.cmp(folder / "network.net.xml", sumo_net.net_path(3), shallow=False)
        # every x increases over time, both directions (traffic drives +x)
        assert (traj.sort_values(["id", "frame"]).groupby("id")["x"].diff().dropna() > 0).all()
    report = json.loads((out / "conversion-report.json").read_text())
    assert report["converted"] == ["01-d1", "01-d2"]
    # deterministic: a second conversion is byte for byte the same
    convert(small_root, tmp_path / "again")
    for e in index:
        assert _digest(out / e["name"]) == _digest(tmp_path / "again" / e["name"])


def test_idempotent_and_force(small_copy, tmp_path, capsys):
    out = tmp_path / "out"
    res = run_main(capsys, "convert", "--highd", small_copy, "--out", out)
    assert res.returncode == 0, res.stderr
    before = _digest(out / "01-d1")
    mtime = (out / "01-d1" / "trajectories.parquet").stat().st_mtime_ns
    res = run_main(capsys, "convert", "--highd", small_copy, "--out", out)
    assert res.returncode == 0, res.stderr
    assert "up to date  01-d1" in res.stdout and "up to date  01-d2" in res.stdout
    assert (out / "01-d1" / "trajectories.parquet").stat().st_mtime_ns == mtime
    assert _digest(out / "01-d1") == before
    # the source changes: an error naming the scenario, unless --force
    tracks = schema.recording_files(small_copy, 1)["tracks"]
    tracks.write_text(tracks.read_text().replace("\n2,1,1.7,", "\n2,1,1.71,", 1))
    res = run_cli("convert", "--highd", small_copy, "--out", out)
    assert res.returncode == 2 and "01-d1" in res.stderr and "--force" in res.stderr, res.stderr
    assert _digest(out / "01-d1") == before
    assert not list(out.glob(".*")), "temporary folders left behind"
    res = run_main(capsys, "convert", "--highd", small_copy, "--out", out, "--force")
    assert res.returncode == 0, res.stderr
    m = read_manifest(out / "01-d1")
    assert m["sources"]["01_tracks.csv"] == hashlib.sha256(tracks.read_bytes()).hexdigest()
    assert not list(out.glob(".*")), "temporary folders left behind"
    # --force rebuilds even an up-to-date scenario; an incomplete one is an error without it
    mtime = (out / "01-d2" / "trajectories.parquet").stat().st_mtime_ns
    assert convert(small_copy, out, force=True).converted == ["01-d1", "01-d2"]
    assert (out / "01-d2" / "trajectories.parquet").stat().st_mtime_ns != mtime
    (out / "01-d2" / "routes.rou.xml").unlink()
    with pytest.raises(FileExistsError, match="01-d2"):
        convert(small_copy, out)
    assert convert(small_copy, out, force=True).converted == ["01-d1", "01-d2"]
    assert convert(small_copy, out).up_to_date == ["01-d1", "01-d2"]


def _two_recordings(tmp_path):
    root = fixtures.write_small(tmp_path / "highd", 1)
    fixtures.write_small(root, 2)
    path = schema.recording_files(root, 2)["recordingMeta"]
    path.write_text(path.read_text().replace(",25,", ",30,", 1))  # frameRate 30: invalid
    return root


def test_invalid_stops_the_run_and_leaves_nothing(tmp_path, capsys):
    root = _two_recordings(tmp_path)
    res = run_main(capsys, "convert", "--highd", root, "--out", tmp_path / "out")
    assert res.returncode == 2 and "02_recordingMeta.csv" in res.stderr and "frameRate" in res.stderr
    assert not (tmp_path / "out").exists()  # not even the valid recording 01


def test_skip_invalid(tmp_path, capsys):
    root = _two_recordings(tmp_path)
    out = tmp_path / "out"
    res = run_main(capsys, "convert", "--highd", root, "--out", out, "--skip-invalid")
    assert res.returncode == 0, res.stderr
    report = json.loads((out / "conversion-report.json").read_text())
    assert report["converted"] == ["01-d1", "01-d2"]
    assert len(report["skipped"]) == 1
    skipped = report["skipped"][0]
    assert skipped["recording"] == 2 and skipped["direction"] is None
    assert "02_recordingMeta.csv" in skipped["reason"] and "frameRate" in skipped["reason"]
    assert "skipped     02" in res.stdout
    assert [e["name"] for e in read_index(out)] == ["01-d1", "01-d2"]
    # only invalid recordings: exit 2
    res = run_main(capsys, "convert", "--highd", root, "--out", tmp_path / "out2", "--skip-invalid", "--recordings", "2")
    assert res.returncode == 2


def test_two_lanes(tmp_path, capsys):
    root = fixtures.write_small(tmp_path / "highd", 4, lanes=2)
    report = convert(root, tmp_path / "out")
    assert report.converted == ["04-d1", "04-d2"]
    for name in report.converted:
        assert read_manifest(tmp_path / "out" / name)["lanes"] == 2
        assert filecmp.cmp(tmp_path / "out" / name / "network.net.xml", sumo_net.net_path(2), shallow=False)
        traj = pd.read_parquet(tmp_path / "out" / name / "trajectories.parquet")
        assert set(traj["lane"]) == {0, 1}
    report = convert(root, tmp_path / "out-skip", two_lane="skip")
    assert report.converted == [] and len(report.skipped) == 2
    assert all("2 lanes" in s["reason"] for s in report.skipped)
    res = run_main(capsys, "convert", "--highd", root, "--out", tmp_path / "out-skip2", "--two-lane", "skip")
    assert res.returncode == 0 and "skipped     04-d1: 2 lanes" in res.stdout


def test_unsupported_lane_counts(tmp_path):
    """4 lanes above, 1 below: both directions skipped with the lane count as the reason."""
    upper = [4.0, 7.8, 11.6, 15.4, 19.2]
    lower = [23.0, 26.8]
    vehicles = [fixtures.Vehicle(1, 1, 1, 100, lane=3), fixtures.Vehicle(2, 2, 1, 100, lane=0),
                fixtures.Vehicle(3, 1, 10, 100, lane=1, changes=[fixtures.Change(10, +1, 50)])]
    root = fixtures.write_recording(tmp_path / "highd", 7, vehicles, (upper, lower))
    report = convert(root, tmp_path / "out")
    assert report.converted == []
    reasons = {s["direction"]: s["reason"] for s in report.skipped}
    assert reasons[1].startswith("4 lanes") and reasons[2].startswith("1 lanes")
    assert read_index(tmp_path / "out") == []


@pytest.mark.parametrize("bad", ["missing", "empty"])
def test_no_recordings(tmp_path, bad, capsys):
    root = tmp_path / "highd"
    if bad == "empty":
        (root / "data").mkdir(parents=True)
    res = run_main(capsys, "convert", "--highd", root, "--out", tmp_path / "out")
    assert res.returncode == 2 and str(root) in res.stderr
    assert not (tmp_path / "out").exists()


def test_direction_without_vehicles(tmp_path):
    vehicles = [v for v in fixtures.small_vehicles() if v.direction == 2]
    root = fixtures.write_recording(tmp_path / "highd", 3, vehicles)
    report = convert(root, tmp_path / "out")
    assert report.converted == ["03-d2"]
    assert report.skipped == [{"recording": 3, "direction": 1, "reason": "no vehicles in this direction"}]

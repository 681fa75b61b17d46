"""Round trip: converted scenarios against their source CSVs, for any HighD-format root.

``check_round_trip(highd_root, out)`` maps every converted row back into the image frame
with the inverse road frame (markings and x_mirror from the manifest) and compares it with
the source CSV read independently with plain pandas: positions and speeds within 1 cm
(1 cm/s), lane indices exactly, labels against a per-vehicle reference implementation.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from highd2sumo import scenario_format, schema
from highd2sumo.roadframe import RoadFrame

TOL = 0.01
"""Position (m) and speed (m/s) tolerance."""


def reference_labels(lane: np.ndarray, frame_rate: float = 25.0, horizon: float = 5.0):
    """Labels of one vehicle's lane sequence (contiguous frames), the plain way."""
    n = lane.size
    names = np.full(n, "LK", dtype=object)
    ttlc = np.full(n, np.nan)
    changes = [g for g in range(1, n) if lane[g] != lane[g - 1]]
    for f in range(n):
        g = next((g for g in changes if g >= f), None)
        if g is not None and (g - f) / frame_rate <= horizon:
            names[f] = "LLC" if lane[g] > lane[g - 1] else "RLC"
            ttlc[f] = (g - f) / frame_rate
    return names, ttlc


def check_round_trip(highd_root: Path, out: Path, max_label_vehicles: int | None = None) -> dict:
    """Assert that every scenario in ``out/index.json`` reproduces its source; return counts."""
    checked = {"scenarios": 0, "rows": 0, "lane_changes": 0}
    sources: dict[int, tuple[pd.DataFrame, pd.DataFrame]] = {}
    for entry in scenario_format.read_index(out):
        folder = Path(out) / entry["name"]
        manifest = scenario_format.read_manifest(folder)
        rec, d = manifest["recording"], manifest["direction"]
        if rec not in sources:
            f = schema.recording_files(highd_root, rec)
            sources[rec] = (pd.read_csv(f["tracks"]), pd.read_csv(f["tracksMeta"]))
        tracks, tmeta = sources[rec]
        ids = tmeta.loc[tmeta["drivingDirection"] == d, "id"]
        src = tracks[tracks["id"].isin(ids)].sort_values(["frame", "id"]).reset_index(drop=True)
        traj = pd.read_parquet(folder / "trajectories.parquet")
        assert len(traj) == len(src), f"{entry['name']}: {len(traj)} rows, source has {len(src)}"
        assert (traj["frame"].to_numpy() == src["frame"].to_numpy()).all()
        assert (traj["id"].to_numpy() == src["id"].to_numpy()).all()
        frame = RoadFrame(d, tuple(manifest["lane_markings"]), manifest["x_mirror"])
        img = frame.to_image(traj["x"], traj["y"], traj["length"], traj["width"], traj["speed"], traj["vy"],
                             traj["accel"])
        for col in ("x", "y", "xVelocity", "yVelocity", "xAcceleration"):
            err = np.abs(img[col] - src[col].to_numpy())
            assert err.max() <= TOL, f"{entry['name']}: {col} off by {err.max():.4f} (row {int(err.argmax())})"
        for col, s in (("length", "width"), ("width", "height")):
            assert np.abs(traj[col].to_numpy() - src[s].to_numpy()).max() <= TOL
        assert (traj["lane"].between(0, manifest["lanes"] - 1)).all()
        # lanes: laneId back from the lane index; laneId of the top lane of this carriageway
        upper = schema.parse_markings(pd.read_csv(schema.recording_files(highd_root, rec)["recordingMeta"])
                                      ["upperLaneMarkings"][0])
        first = 2 if d == 1 else len(upper) + 2
        assert (frame.lane_id(traj["lane"].to_numpy(), first) == src["laneId"].to_numpy()).all(), entry["name"]
        # labels, per vehicle, against the plain implementation
        by_id = traj.sort_values(["id", "frame"])
        groups = list(by_id.groupby("id", sort=True))
        if max_label_vehicles is not None:
            groups = groups[:max_label_vehicles]
        for vid, g in groups:
            names, ttlc = reference_labels(g["lane"].to_numpy())
            got = g["manoeuvre"].astype(str).to_numpy()
            assert (got == names).all(), f"{entry['name']} vehicle {vid}: manoeuvre differs"
            np.testing.assert_array_equal(g["ttlc"].to_numpy(), ttlc.astype(np.float32),
                                          err_msg=f"{entry['name']} vehicle {vid}: ttlc")
            checked["lane_changes"] += int((np.diff(g["lane"].to_numpy()) != 0).sum())
        checked["scenarios"] += 1
        checked["rows"] += len(traj)
    return checked

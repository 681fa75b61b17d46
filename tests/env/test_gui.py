"""Watching an episode in sumo-gui (``pdrl render --gui``): the painter on a recording fake of traci, and
one real run under Xvfb with sumo-gui's own screenshot (skipped where xvfb-run or sumo-gui is missing)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from pdrl.envs.render import BACKGROUND, EGO, GUI_LABEL, INTENT, ROAD, GuiPainter, main
from pdrl.sim import scenes
from tests.env.conftest import ego_track

REPO = Path(__file__).resolve().parents[2]


class _Recorder:
    """traci as the painter sees it: reads go to the env's libsumo, writes are recorded."""

    def __init__(self, sumo):
        self.colour, self.label, self.polygons, self.view = {}, {}, [], []
        rec = self

        class Vehicle:
            def setColor(self, vid, colour):
                rec.colour[vid] = tuple(colour)

            def setParameter(self, vid, key, value):
                assert key == GUI_LABEL
                rec.label[vid] = value

            getIDList = staticmethod(sumo.vehicle.getIDList)
            getTypeID = staticmethod(sumo.vehicle.getTypeID)

        class Gui:
            def __getattr__(self, name):
                return lambda *a: rec.view.append(name) or 100.0

        class Polygon:
            def add(self, pid, shape, colour, fill=False, ptype="", layer=0, line_width=1):
                rec.polygons.append(pid)

        self.vehicle, self.vehicletype, self.gui, self.polygon = Vehicle(), sumo.vehicletype, Gui(), Polygon()


def test_painter_colours_and_labels_by_intention(scene_env):
    ego = ego_track(speed=30.0, lane=1)
    cut_in = scenes.with_lane_change(scenes.until(scenes.straight(2, 1, 900, 60.0, 0, 30.0), 425.0), 50, 1)
    slow_a = scenes.until(scenes.straight(3, 1, 900, 150.0, 2, 10.0), 425.0)
    slow_b = scenes.until(scenes.straight(4, 1, 900, 175.0, 2, 10.0), 425.0)
    env = scene_env([ego, cut_in, slow_a, slow_b], env_id="pdrl/HighwayGroundTruth-v0")
    env.reset(seed=0, options={"ego_id": 1})
    fake = _Recorder(env.world.api)
    painter = GuiPainter(api=fake)
    painter.paint(env)
    assert fake.colour["ego"] == (*EGO.tolist(), 255) and fake.label["ego"].startswith("ego ")
    assert fake.polygons and {"setBoundary", "trackVehicle", "setZoom"} <= set(fake.view)  # markings, view
    # vehicle 2 is about to cut in from the right: right_front, coloured and labelled as a left change
    ttlc = float(env.last_features[4, 3])
    assert 0.0 < ttlc < 5.0
    assert fake.colour["2"] == (*INTENT[2].astype(np.uint8).tolist(), 255)
    assert fake.label["2"] == f"right_front\nleft 1.00 TTLC {ttlc:.1f}s"
    assert fake.label["3"] == "left_front\nkeep 1.00" and fake.colour["3"] == (*INTENT[0].astype(np.uint8).tolist(), 255)
    assert "4" not in fake.label  # behind 3 in the left lane: not a neighbour
    grey = tuple(env.world.api.vehicletype.getColor("pdrl_car"))
    seen = set()
    while True:
        _, _, term, trunc, _ = env.step(0)
        painter.paint(env, "keep")
        idx, ids, _ = env.neighbour_ids()
        slot = dict(zip(ids.tolist(), range(6), strict=True))
        seen |= {s for s in ("3", "4") if fake.label.get(s, "").startswith("left_rear")}
        if 3 not in slot and "3" in fake.label:  # overtaken twice: no longer a neighbour
            assert fake.label["3"] == "" and fake.colour["3"] == grey
            break
        assert not (term or trunc), "vehicle 3 should drop out of the neighbour slots before the end"
    assert seen == {"3", "4"} and fake.label["ego"] == f"ego {env.world.v * 3.6:.0f} km/h\nkeep"


def test_gui_options_are_checked(traffic_dir, capsys):
    with pytest.raises(SystemExit):
        main(["--recording", "1", "--scenario-dir", str(traffic_dir), "--screenshot", "x.png", "--out", "x.gif"])
    assert "--screenshot needs --gui" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--recording", "1", "--scenario-dir", str(traffic_dir)])
    assert "--out is required without --gui" in capsys.readouterr().err


def _have_sumo_gui() -> bool:
    from pdrl.sim.session import sumo_binary

    try:
        sumo_binary(True)
    except FileNotFoundError:
        return False
    return True


def _near(pixels: np.ndarray, colour, tol: int = 12) -> int:
    return int((np.abs(pixels.astype(int) - np.asarray(colour, int)).max(axis=1) <= tol).sum())


@pytest.mark.skipif(shutil.which("xvfb-run") is None,
                    reason="xvfb-run not installed (Debian/Ubuntu: apt-get install xvfb)")
@pytest.mark.skipif(not _have_sumo_gui(), reason="sumo-gui not in the eclipse-sumo wheel")
def test_sumo_gui_episode_screenshot(tmp_path, traffic_dir):
    shot = tmp_path / "shot.png"
    cmd = ["xvfb-run", "-a", "-s", "-screen 0 1600x900x24", sys.executable, "-m", "pdrl", "render", "--gui",
           "--recording", "1", "--scenario-dir", str(traffic_dir), "--policy", "mobil", "--state", "ground_truth",
           "--delay", "0", "--max-decisions", "3", "--window-size", "1200,400", "--screenshot", str(shot),
           "--screenshot-at", "-1"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env.pop("DISPLAY", None)
    res = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=180)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert f"{shot}: sumo-gui screenshot" in res.stdout and "3 decisions" in res.stdout
    img = Image.open(shot)
    w, h = img.size
    assert 1100 <= w <= 1200 and 100 <= h <= 400  # the view: the window less sumo-gui's menus and borders
    px = np.asarray(img.convert("RGB")).reshape(-1, 3)
    assert _near(px, ROAD) > 0.15 * len(px)  # 3 lanes x 3.75 m of road across the view
    assert _near(px, BACKGROUND) > 0.3 * len(px)
    assert _near(px, EGO) > 100  # the ego (4.5 m x 1.8 m at ~5.5 px/m: ~250 px, less its label)
    assert _near(px, INTENT[0]) > 100  # neighbours in view, coloured lane keep (ground truth); ~190-250 px each
    assert _near(px, (160, 160, 160)) > 100  # other cars, in their type's grey
    assert _near(px, (230, 230, 230)) > 500  # lane lines

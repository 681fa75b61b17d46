"""Reference policies and the top-down renderer / GIF writer."""

import gymnasium as gym
import numpy as np
from PIL import Image

from pdrl.envs.render import EGO, main
from pdrl.envs.rules import MOBIL, make_policy
from pdrl.sim import scenes
from tests.env.conftest import ego_track


def test_mobil_overtakes_a_slow_leader_and_keep_does_not(scene_env):
    ego = ego_track(speed=30.0, lane=0)
    slow = scenes.until(scenes.straight(2, 1, 2000, 120.0, 0, 15.0), 425.0)
    for name, changes in (("keep", 0), ("mobil", 1)):
        env = scene_env([ego, slow])
        pol = make_policy(name)
        env.reset(seed=0, options={"ego_id": 1})
        while True:
            obs, r, term, trunc, info = env.step(pol.act(env))
            if term or trunc:
                break
        assert info["lane_changes"] == changes, name
        if name == "mobil":
            assert info["end"] == "goal"


def test_mobil_refuses_an_unsafe_gap(scene_env):
    ego = ego_track(speed=30.0, lane=0)
    slow = scenes.until(scenes.straight(2, 1, 2000, 120.0, 0, 15.0), 425.0)
    fast = scenes.until(scenes.straight(3, 40, 400, 0.0, 1, 40.0), 425.0)  # comes up the left lane
    env = scene_env([ego, slow, fast])
    pol = MOBIL()
    env.reset(seed=0, options={"ego_id": 1})
    refused = 0
    while True:
        idx, ids, gaps = env.neighbour_ids()
        a = pol.act(env)
        if ids[1] == 3 and gaps[1] < 4.0 * (40.0 - env.world.v) and env.world.lane == 0 and env.world.x > 90:
            assert a == 0  # the fast car closes in on the target gap in under 4 s
            refused += 1
        obs, r, term, trunc, info = env.step(a)
        if term or trunc:
            break
    assert refused > 0 and not info["collision"]


def test_rgb_array_and_gif(tmp_path, traffic_dir):
    env = gym.make("pdrl/HighwayGroundTruth-v0", render_mode="rgb_array", scenario_dir=str(traffic_dir),
                   recordings=[1])
    env.reset(seed=0)
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert (img == EGO).all(axis=2).sum() > 10  # the ego is drawn
    env.close()
    out = tmp_path / "ep.gif"
    assert main(["--recording", "1", "--scenario-dir", str(traffic_dir), "--out", str(out), "--policy", "keep",
                 "--decision-period", "0.8"]) == 0
    gif = Image.open(out)
    assert gif.n_frames > 5

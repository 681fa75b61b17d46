"""The ego's placement (issue 12, section 2): ``replace`` a recorded car or ``insert`` an extra ego."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from pdrl.envs import EnvConfig
from pdrl.envs.config import EgoPlacement
from pdrl.sim import placement, scenes
from pdrl.sim.idm import IDMParams, safe_gap
from sumo_net import lane_center
from tests.env.conftest import ego_track
from tests.env.test_api import run_episodes

IDM = IDMParams()


def lane_stream(first_id, lane, first_frame, n, every, speed=30.0):
    """``n`` cars entering ``lane`` at x = 0 every ``every`` frames, crossing the whole stretch."""
    frames = int(430.0 / (speed * scenes.DT)) + 2
    return [scenes.until(scenes.straight(first_id + i, first_frame + i * every, frames, 0.0, lane, speed), 425.0)
            for i in range(n)]


def recorded(scn, frame):
    rows = scn.rows(frame)
    return {int(scn.ids[v]): (x, y) for v, x, y in zip(scn.vidx[rows], scn.x[rows], scn.y[rows], strict=True)}


def test_config_field_validated():
    assert EnvConfig().ego_placement is EgoPlacement.REPLACE  # provisional default (docs/env.md)
    assert EnvConfig(ego_placement="insert").ego_placement is EgoPlacement.INSERT
    with pytest.raises(ValueError, match=r"EnvConfig.ego_placement = 'swap': expected one of \['replace', 'insert'\]"):
        EnvConfig(ego_placement="swap")
    with pytest.raises(ValueError, match="ego_placement"):
        gym.make("pdrl/Highway-v0", ego_placement=None)


def test_safe_gaps_is_the_idm_safe_gap():
    v, lead = np.array([0.0, 10.0, 30.0, 40.0]), np.array([30.0, 10.0, 30.0, 20.0])
    assert placement.safe_gaps(v, lead, IDM).tolist() == [safe_gap(a, b, IDM) for a, b in zip(v, lead, strict=True)]


def test_insert_enters_the_first_free_gap_behind_the_slot_car(scene_env):
    # R (the slot car) enters lane 1 at frame 1, F 1.6 s behind it: too close for the ego in between
    # (it needs the IDM gap to R ahead and to F behind); G 10 s later
    slot, follower, later = ego_track(id=1, speed=30.0, lane=1), *lane_stream(2, 1, 41, 2, 250)
    env = scene_env([slot, follower, later], ego_placement="insert", decision_period=0.04)
    obs, info = env.reset(seed=0, options={"ego_id": 1})
    s, w, scn = env.start, env.world, env.scn
    assert info["ego_id"] == 1 and not s.replaces and s.lane == 1 and s.speed == 30.0
    assert (w.x, w.y, w.v, w.ego_len) == (0.0, lane_center(1), 30.0, 4.5)  # at the stretch start, slot car's size
    assert w.frame == s.frame > follower.first_frame and s.wait == pytest.approx((s.frame - 1) * 0.04)

    def gap_to_follower(frame):
        return follower.x[frame - follower.first_frame] - follower.length - w.x

    assert gap_to_follower(s.frame) >= safe_gap(30.0, 30.0, IDM) > gap_to_follower(s.frame - 1)  # the first one
    # every recorded vehicle stays, the slot car included
    assert {int(i) for i in w.api.vehicle.getIDList() if i != "ego"} == set(recorded(scn, w.frame)) == {1, 2}
    assert w.contact is None
    # G appears later behind the ego, farther than the ego's IDM gap
    while w.frame < later.first_frame:
        env.step(0)
    assert (w.x - w.ego_len) - later.x[0] >= safe_gap(30.0, w.v, IDM)


def test_insert_falls_back_to_another_lane_then_to_no_slot(scene_env):
    # lanes 1 and 0 carry 1 s headways for 14 s, lane 2 is empty: the ego waits no longer than 10 s in
    # lane 1, then takes the nearer lanes, the right one first (0, blocked too), then 2
    tracks = lane_stream(1, 1, 1, 14, 25) + lane_stream(101, 0, 1, 14, 25)
    env = scene_env(tracks, ego_placement="insert")
    obs, info = env.reset(seed=0, options={"ego_id": 1})
    s = env.start
    assert (s.lane, s.frame, s.wait, s.speed) == (2, 1, 0.0, 30.0)  # empty lane: the slot car's entry speed
    assert info["lane"] == 2 and env.world.contact is None
    assert placement.lane_order(1, 3) == [1, 0, 2] and placement.lane_order(0, 3) == [0, 1, 2]

    # every lane blocked for 14 s: the first cars have no free gap within 10 s, the last ones do
    env = scene_env(tracks + lane_stream(201, 2, 1, 14, 25), ego_placement="insert")
    name = env.entries[0].name
    insert_slots = set(env.ego_slots(name))
    replace_env = scene_env(tracks + lane_stream(201, 2, 1, 14, 25))
    assert insert_slots < set(replace_env.ego_slots(replace_env.entries[0].name))
    assert 1 not in insert_slots and 14 in insert_slots
    with pytest.raises(ValueError, match="not an ego slot of insert placement: no lane has a free gap"):
        env.reset(seed=0, options={"ego_id": 1})
    for _ in range(5):  # drawn episodes use placeable slots only
        _, info = env.reset()
        assert info["ego_id"] in insert_slots and env.world.contact is None


def _slow_slot_and_fast_follower():
    # the slot car drives at 15 m/s in the right lane; a recorded car at 33 m/s enters 10.4 s after the
    # ego's entry, far enough behind it to pass the entry check, and closes in on the slow ego
    return [ego_track(id=1, speed=15.0, lane=0), *lane_stream(2, 0, 281, 1, 1, speed=33.0)]


def test_replayed_vehicles_ignore_the_inserted_ego(scene_env):
    env = scene_env(_slow_slot_and_fast_follower(), ego_placement="insert", decision_period=0.04)
    obs, info = env.reset(seed=0, options={"ego_id": 1})
    w, scn = env.world, env.scn
    assert env.start.lane == 0 and env.start.speed == 15.0
    checked = 0
    while True:
        obs, r, term, trunc, info = env.step(0)
        rec = recorded(scn, w.frame)
        assert set(rec) == {int(i) for i in w.api.vehicle.getIDList() if i != "ego"}
        for hid, xy in rec.items():  # exactly the recorded trajectories, the ego on the road
            assert w.api.vehicle.getPosition(str(hid)) == pytest.approx(xy, abs=1e-9)
            checked += 1
        if term or trunc:
            break
    assert checked > 500
    assert info["end"] == "collision" and info["other_id"] == 2
    assert info["cause"] == "rear_end_by_other" and info["at_fault"] is False  # the blind replay's
    assert w.v < 20.0


def test_reactive_vehicles_may_react_to_the_inserted_ego(scene_env):
    env = scene_env(_slow_slot_and_fast_follower(), env_id="pdrl/HighwayReactive-v0", ego_placement="insert")
    obs, info = env.reset(seed=0, options={"ego_id": 1})
    w, scn, off = env.world, env.scn, []
    while True:
        obs, r, term, trunc, info = env.step(0)
        rec = recorded(scn, w.frame)
        if 2 in rec and "2" in w.api.vehicle.getIDList():
            off.append(np.hypot(*np.subtract(w.api.vehicle.getPosition("2"), rec[2])))
        if term or trunc:
            break
    assert not info["collision"]  # (the recording ends as the slow ego nears the goal)
    assert off[0] < 0.1 and max(off) > 5.0  # SUMO drove it off its recording (braking or overtaking the ego)


def test_insert_on_traffic_keeps_every_recorded_vehicle(traffic_dir):
    env = gym.make("pdrl/Highway-v0", scenario_dir=str(traffic_dir), recordings=[1, 2], ego_placement="insert")
    u = env.unwrapped
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        w, scn = u.world, u.scn
        assert w.x == scn.stretch[0] and w.contact is None and u.start.slot == scn.index_of(info["ego_id"])
        for _ in range(10):
            env.step(0)
            rec = recorded(scn, w.frame)
            assert info["ego_id"] in rec or w.frame > scn.v_last_frame[u.start.slot]
            assert set(rec) == {int(i) for i in w.api.vehicle.getIDList() if i != "ego"}
    env.close()


@pytest.mark.parametrize("traffic", ["replay", "reactive"])
@pytest.mark.parametrize("where", ["replace", "insert"])
def test_deterministic(where, traffic, traffic_dir):
    def run(seed):
        env = gym.make("pdrl/Highway-v0", scenario_dir=str(traffic_dir), recordings=[1, 2], traffic=traffic,
                       ego_placement=where)
        try:
            return run_episodes(env, 4, seed=seed)
        finally:
            env.close()

    first = run(7)
    assert run(7) == first and run(8) != first


def test_slots_and_episodes_pair_across_placements(traffic_dir):
    kw = dict(scenario_dir=str(traffic_dir), recordings=[1, 2])
    rep = gym.make("pdrl/Highway-v0", **kw).unwrapped
    ins = gym.make("pdrl/Highway-v0", ego_placement="insert", **kw).unwrapped
    for e in rep.entries:
        assert set(ins.ego_slots(e.name)) <= set(rep.ego_slots(e.name))
        slot = ins.ego_slots(e.name)[0]
        _, a = rep.reset(seed=0, options={"scenario": e.name, "ego_id": slot})
        _, b = ins.reset(seed=0, options={"scenario": e.name, "ego_id": slot})
        assert a["ego_id"] == b["ego_id"] == slot and a["scenario"] == b["scenario"]
        assert rep.start.replaces and not ins.start.replaces and ins.start.frame >= rep.start.frame
    rep.close()
    ins.close()


@pytest.mark.parametrize("traffic", ["replay", "reactive"])
def test_check_env_with_insert(traffic, traffic_dir):
    env = gym.make("pdrl/Highway-v0", scenario_dir=str(traffic_dir), recordings=[1, 2], traffic=traffic,
                   ego_placement="insert")
    try:
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env, warn=True)
    finally:
        env.close()


def test_evaluation_episode_list_with_insert(traffic_dir):
    # pdrl evaluate's path: the slots from the env, a deterministic list, each played by (scenario, ego_id)
    from pdrl.experiments import evaluate

    kw = {"scenario_dir": str(traffic_dir), "recordings": (1, 2), "ego_placement": "insert"}
    specs = evaluate.episode_list(evaluate.ego_slots("pdrl/Highway-v0", kw), 4, seed=0)
    assert specs == evaluate.episode_list(evaluate.ego_slots("pdrl/Highway-v0", kw), 4, seed=0)
    env = evaluate.make_env("pdrl/Highway-v0", kw)
    try:
        policy = evaluate.make_rule_policy("idm", env)
        rows = [evaluate.run_episode(env, policy, s) for s in specs]
        again = [evaluate.run_episode(env, policy, s) for s in specs]
    finally:
        env.close()
    assert len(rows) == 4 and len({(s.scenario, s.ego_id) for s in specs}) == 4
    assert rows == again

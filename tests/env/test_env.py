"""The env on crafted scenes: lane changes, episode ends, replay fidelity, observation, history."""

import math

import numpy as np
import pytest

from pdrl.envs import observation
from pdrl.sim import scenes
from pdrl.sim.history import EGO_ID
from sumo_net import LANE_WIDTH, lane_center
from tests.env.conftest import ego_track


def test_lane_change_duration_and_path(scene_env):
    env = scene_env([ego_track(speed=30.0, lane=1)], decision_period=0.04, lane_change_duration=3.0)
    obs, info = env.reset(seed=0)
    w = env.world
    assert w.y == lane_center(1) and info["lane"] == 1
    obs, r, *_ = env.step(1)
    assert r == env.cfg.reward_lane_change
    ys, lanes = [w.y], [w.lane]
    for _ in range(80):
        obs, r, term, trunc, info = env.step(0)
        assert r == 0.0
        ys.append(w.y)
        lanes.append(w.lane)
    ys = np.array(ys)
    steps = int(round(3.0 / 0.04))
    assert ys[steps - 1] == pytest.approx(lane_center(2)) and ys[steps - 2] < lane_center(2) - 1e-6
    assert (ys[steps:] == lane_center(2)).all()
    d = np.diff(ys[:steps])
    assert (d > 0).all()  # monotone, continuous
    assert d.max() <= math.pi / 2 * LANE_WIDTH / 3.0 * 0.04 + 1e-9  # cosine profile, no jumps
    assert lanes[0] == 1 and lanes[-1] == 2 and info["lane_changes"] == 1
    # SUMO has the ego where Python has it
    x, y = w.api.vehicle.getPosition("ego")
    assert (x, y) == (pytest.approx(w.x), pytest.approx(w.y))


def test_illegal_and_ongoing_actions(scene_env):
    env = scene_env([ego_track(speed=30.0, lane=2)])
    obs, info = env.reset(seed=0)
    assert list(env.action_masks()) == [True, False, True]  # leftmost lane of three
    obs, r, term, trunc, info = env.step(1)
    assert r == 0.0 and info["action_ignored"] and env.world.lc is None and info["lane_changes"] == 0
    obs, r, term, trunc, info = env.step(2)
    assert r == env.cfg.reward_lane_change and not info["action_ignored"]
    assert list(env.action_masks()) == [True, False, False]  # change under way
    assert obs[4] < 0  # ego_lane_change: a right change, part left
    obs, r, term, trunc, info = env.step(1)  # ignored while the change runs
    assert info["action_ignored"] and env.world.lc.target == 1 and info["lane_changes"] == 1
    for _ in range(10):
        obs, r, term, trunc, info = env.step(0)
    assert info["lane"] == 1 and env.world.lc is None and list(env.action_masks()) == [True, True, True]
    with pytest.raises(ValueError, match="not in Discrete"):
        env.step(3)


def test_goal_terminates_with_reward(scene_env):
    env = scene_env([ego_track(speed=30.0)])
    env.reset(seed=0)
    total, n = 0.0, 0
    while True:
        obs, r, term, trunc, info = env.step(0)
        total, n = total + r, n + 1
        if term or trunc:
            break
    assert term and not trunc and info["end"] == "goal" and total == env.cfg.reward_goal
    assert env.world.x >= 420 - env.cfg.track_margin
    assert info["distance"] == pytest.approx(env.world.x - 5.0)
    assert info["mean_speed"] == pytest.approx(info["distance"] / info["time"])
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_time_limit_truncates(scene_env):
    env = scene_env([ego_track(speed=30.0)], time_limit=2.0)
    env.reset(seed=0)
    ends = [env.step(0)[3] for _ in range(5)]  # 2 s = 5 decisions of 0.4 s
    info = env._info()
    assert ends == [False] * 4 + [True] and info["end"] == "time_limit" and info["time"] == pytest.approx(2.0)


def test_recording_end_truncates(scene_env):
    # the recorded car crossed in 4 s (101 frames); the IDM ego, starting at its recorded 10 m/s, cannot
    ego = scenes.Track(1, 1, np.linspace(5.0, 420.0, 101), np.full(101, lane_center(1)), speed=np.full(101, 10.0))
    other = scenes.straight(2, 1, 100, 300.0, 0, 20.0)
    env = scene_env([ego, other], last_frame=101)
    env.reset(seed=0, options={"ego_id": 1})
    for _ in range(20):
        obs, r, term, trunc, info = env.step(0)
        if trunc or term:
            break
    assert trunc and info["end"] == "recording_end" and env.world.frame == 101


def test_replay_vehicles_sit_on_recorded_positions(scene_env):
    tracks = scenes.traffic(seed=3, minutes=0.5)
    env = scene_env(tracks)
    env.reset(seed=1)
    w, scn = env.world, env.scn
    checked = 0
    for _ in range(15):
        obs, r, term, trunc, info = env.step(0)
        rows = scn.rows(w.frame)
        rec = {int(scn.ids[v]): (x, y) for v, x, y in zip(scn.vidx[rows], scn.x[rows], scn.y[rows], strict=True)}
        rec.pop(info["ego_id"])
        assert set(rec) == {int(i) for i in w.api.vehicle.getIDList() if i != "ego"}
        for hid, (x, y) in rec.items():
            assert w.api.vehicle.getPosition(str(hid)) == (pytest.approx(x, abs=1e-9), pytest.approx(y, abs=1e-9))
            checked += 1
        if term or trunc:
            break
    assert checked > 50


def test_observation_slots_and_bounds(scene_env):
    ego = ego_track(speed=30.0, lane=1)
    front = scenes.until(scenes.straight(2, 1, 400, 60.0, 1, 30.0), 425.0)
    left_rear = scenes.until(scenes.straight(3, 1, 400, 2.0, 2, 30.0), 425.0)  # alongside, centre behind
    env = scene_env([ego, front, left_rear], env_id="pdrl/HighwayGroundTruth-v0")
    obs, info = env.reset(seed=0, options={"ego_id": 1})
    names = [r[0] for r in observation.layout(True)]
    assert len(obs) == len(names) == 55 and env.observation_space.contains(obs)
    o = dict(zip(names, obs.tolist(), strict=True))
    assert o["ego_lane"] == 0.5 and o["ego_speed"] == pytest.approx(30 / (130 / 3.6), rel=1e-6)
    assert o["own_front.present"] == 1 and o["own_front.gap"] == pytest.approx((60 - 4.5 - 5) / 250, rel=1e-5)
    assert o["left_rear.present"] == 1 and o["left_rear.gap"] < 0
    assert o["left_rear.rel_lateral"] == pytest.approx(LANE_WIDTH / 7.5, rel=1e-6)
    assert o["left_front.present"] == 0 and o["left_front.gap"] == 1 and o["right_front.present"] == 0
    assert o["own_front.P_LK"] == 1 and o["own_front.TTLC"] == 1  # ground truth: lane keep


def test_ground_truth_intentions_follow_the_labels(scene_env):
    ego = ego_track(speed=30.0, lane=1)
    changer = scenes.with_lane_change(scenes.until(scenes.straight(2, 1, 400, 80.0, 2, 30.0), 425.0), 60, 1, 4.0)
    env = scene_env([ego, changer], env_id="pdrl/HighwayGroundTruth-v0", decision_period=0.2)
    obs, info = env.reset(seed=0, options={"ego_id": 1})
    names = [r[0] for r in observation.layout(True)]
    o = dict(zip(names, obs.tolist(), strict=True))
    # frame 1: the lane index changes at the first frame where y < 7.5
    g = 1 + int(np.argmax(changer.y < 2 * LANE_WIDTH))
    ttlc = (g - 1) * 0.04
    assert ttlc <= 5.0
    assert o["left_front.P_RLC"] == 1 and o["left_front.TTLC"] == pytest.approx(ttlc / 5.0, rel=1e-5)


def test_history_5hz_with_ego(scene_env):
    env = scene_env(scenes.traffic(seed=4, minutes=0.5))
    env.reset(seed=0)
    h = env.world.history
    assert len(h) == 1
    for _ in range(6):
        env.step(0)
    snaps = h.snapshots()
    assert len(snaps) == 10 and h.period == pytest.approx(0.2)
    assert np.diff([s.time for s in snaps]) == pytest.approx([0.2] * 9)
    last = snaps[-1]
    assert (last.ids == EGO_ID).sum() == 1 and last.x[last.ids == EGO_ID][0] == pytest.approx(env.world.x)
    assert len(last.ids) == len(env.world.o_x) + 1


def test_docs_table_matches_the_layout():
    from pathlib import Path

    from pdrl.envs.highway import HighwayEnv

    table = observation.markdown_table(True)
    root = Path(__file__).resolve().parents[2]
    for doc in ("docs/env.md", "README.md"):
        assert table in (root / doc).read_text(), f"{doc} is stale: paste pdrl.envs.observation.markdown_table()"
    assert "`right_rear.TTLC`" in HighwayEnv.__doc__
    lo, hi = observation.bounds(False)
    assert len(lo) == 31 and (lo < hi).all()


def test_reactive_vehicles_enter_as_recorded(scene_env):
    # free-flowing constant-speed traffic: SUMO-driven vehicles stay close to their recordings
    tracks = [scenes.straight(10 + k, 1 + 50 * k, 300, 0.0, k % 3, 25.0 + k % 3) for k in range(8)]
    env = scene_env([ego_track(speed=30.0, lane=1, first_frame=1), *tracks], env_id="pdrl/HighwayReactive-v0")
    env.reset(seed=0, options={"ego_id": 1})
    w, scn = env.world, env.scn
    for _ in range(15):  # 6 s
        env.step(0)
    rows = scn.rows(w.frame)
    recorded = {int(scn.ids[v]): x for v, x in zip(scn.vidx[rows], scn.x[rows], strict=True) if scn.ids[v] != 1}
    now = {int(scn.ids[v]): x for v, x in zip(w.o_vidx, w.o_x, strict=True)}
    assert set(recorded) <= set(now) and len(recorded) >= 4
    for hid, x in recorded.items():
        assert abs(now[hid] - x) < 2.5, (hid, now[hid], x)


def test_traci_backend_runs(scene_env):
    env = scene_env([ego_track(speed=30.0)], backend="traci", time_limit=2.0)
    env.reset(seed=0)
    for _ in range(5):
        obs, r, term, trunc, info = env.step(0)
    assert trunc and env.world.api.vehicle.getPosition("ego")[0] == pytest.approx(env.world.x)
    env.close()


def test_start_touching_another_vehicle_is_refused(scene_env):
    ego = ego_track(speed=30.0, lane=1)
    ego.y[:] = 2 * LANE_WIDTH - 0.2  # the recorded car starts on the line; centred in lane 1 ...
    alongside = scenes.until(scenes.straight(2, 1, 400, 6.0, 1, 30.0), 425.0)  # ... it would sit in this one
    alongside.id = 2
    env = scene_env([ego, alongside], track_margin=10.0)
    with pytest.raises(ValueError, match="touches vehicle 2 at its start"):
        env.reset(seed=0, options={"ego_id": 1})


def test_speed_shortfall_reward_prices_time_behind_a_slow_leader(scene_env):
    slow = scenes.until(scenes.straight(2, 1, 800, 60.0, 1, 20.0), 500.0)
    kw = dict(reward_speed_shortfall=-1.0, reward_goal=0.0, reward_lane_change=0.0)
    returns = {}
    for first in (0, 1):  # keep the lane behind the 20 m/s car, or overtake it on the left
        env = scene_env([ego_track(speed=30.0, lane=1), slow], **kw)
        _, info = env.reset(seed=0)
        vd, total, action = env.cfg.idm.v_desired, 0.0, first
        while True:
            x0, t0 = info["distance"], info["time"]
            _, r, term, trunc, info = env.step(action)
            action = 0
            v = (info["distance"] - x0) / (info["time"] - t0)
            assert r == pytest.approx(-max(0.0, 1.0 - v / vd))
            total += r
            if term or trunc:
                break
        assert info["end"] == "goal" and not info["collision"]
        returns[first] = total
    assert returns[0] < returns[1] < 0  # time lost behind the slow car costs; overtaking costs less
    with pytest.raises(ValueError, match="reward_speed_shortfall"):
        scene_env([ego_track()], reward_speed_shortfall=float("inf"))

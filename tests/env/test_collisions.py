"""Bounding-box contacts and who caused them, on crafted scenes (real libsumo)."""

from pdrl.sim import scenes
from sumo_net import lane_center
from tests.env.conftest import ego_track


def drive(env, actions=(), max_steps=2000, ego_id=1):
    obs, info = env.reset(seed=0, options={"ego_id": ego_id})
    assert info["ego_id"] == ego_id
    actions = list(actions)
    for _ in range(max_steps):
        obs, r, term, trunc, info = env.step(actions.pop(0) if actions else 0)
        if term or trunc:
            return r, term, trunc, info
    raise AssertionError("episode did not end")


def test_rear_end_by_replayed_follower(scene_env):
    ego = ego_track(speed=8.0)
    follower = scenes.until(scenes.straight(2, 30, 400, 0.0, 1, 45.0), 425.0)  # enters 1.2 s later, much faster
    env = scene_env([ego, follower])
    r, term, trunc, info = drive(env)
    assert term and info["collision"] and info["end"] == "collision"
    assert info["cause"] == "rear_end_by_other" and info["at_fault"] is False and info["other_id"] == 2
    assert r == env.cfg.reward_collision


def test_ego_into_leader(scene_env):
    ego = ego_track(speed=36.0)
    import numpy as np

    stopped = scenes.Track(2, 1, np.full(600, 200.0), np.full(600, lane_center(1)), speed=np.zeros(600))
    env = scene_env([ego, stopped], max_decel=1.5)  # brakes too weak to stop in time
    r, term, trunc, info = drive(env)
    assert info["cause"] == "ego_rear_end" and info["at_fault"] is True and info["other_id"] == 2


def test_no_collision_when_the_ego_can_brake(scene_env):
    import numpy as np
    ego = ego_track(speed=30.0)
    stopped = scenes.Track(2, 1, np.full(900, 200.0), np.full(900, lane_center(1)), speed=np.zeros(900))
    env = scene_env([ego, stopped], time_limit=20.0)
    r, term, trunc, info = drive(env)
    assert not info["collision"] and trunc and info["end"] == "time_limit"
    assert 0 < 200 - 4.5 - (env.world.x) < 15  # stopped behind it


def test_side_contact_during_own_lane_change(scene_env):
    ego = ego_track(speed=36.11, lane=1)
    alongside = scenes.until(scenes.straight(2, 1, 400, 6.0, 2, 36.11), 425.0)
    env = scene_env([ego, alongside], lane_change_duration=2.0)
    r, term, trunc, info = drive(env, actions=[1])
    assert info["cause"] == "ego_lane_change" and info["at_fault"] is True and info["other_id"] == 2
    assert r == env.cfg.reward_collision and info["lane_changes"] == 1  # contact ~1 s in: a later decision


def test_cut_in_by_replayed_vehicle(scene_env):
    ego = ego_track(speed=36.11, lane=1)
    other = scenes.until(scenes.straight(2, 1, 400, 8.0, 2, 36.11), 425.0)
    other = scenes.with_lane_change(other, 20, 1, duration=1.5)
    env = scene_env([ego, other])
    r, term, trunc, info = drive(env)
    assert info["cause"] == "cut_in" and info["at_fault"] is False and info["other_id"] == 2


def test_reactive_follower_brakes_for_the_ego(scene_env):
    # the replay follower of test_rear_end_by_replayed_follower, driven by SUMO: it sees the ego and brakes
    ego = ego_track(speed=8.0)
    follower = scenes.until(scenes.straight(2, 30, 400, 0.0, 1, 45.0), 425.0)
    env = scene_env([ego, follower], env_id="pdrl/HighwayReactive-v0", time_limit=30.0)
    r, term, trunc, info = drive(env)
    assert not info["collision"] and info["end"] == "goal"

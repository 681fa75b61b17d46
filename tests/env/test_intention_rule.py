"""intention-mobil on crafted scenes (real SUMO, ground-truth intentions): it sees a neighbour about to
change lanes in the lane it is entering."""

import numpy as np
import pytest

from pdrl.envs.rules import LF, MOBIL, RULES, IntentionMOBIL, make_policy
from pdrl.sim import scenes
from tests.env.conftest import ego_track

GT = "pdrl/HighwayGroundTruth-v0"


def play(env, pol):
    """Run one episode of the scene's ego; per decision (time, action, plain MOBIL's action, the
    left-front slot's features); and the final info."""
    env.reset(seed=0, options={"ego_id": 1})
    log = []
    while True:
        a = pol.act(env)
        feats = env.intentions() if env.with_intentions else None
        log.append((env.world.time - env.world.start_time, a, getattr(pol, "plain_action", a), feats))
        obs, r, term, trunc, info = env.step(a)
        if term or trunc:
            return log, info


def merging_scene():
    """The ego (lane 0, 30 m/s) closes on a slow car (15 m/s): MOBIL goes left at ~3.2 s. A car two
    lanes left, level with the ego, starts moving into that lane at 2.5 s (its centre crosses at 4.5 s)."""
    ego = ego_track(speed=30.0, lane=0)
    slow = scenes.until(scenes.straight(2, 1, 2000, 120.0, 0, 15.0), 425.0)
    merging = scenes.until(scenes.with_lane_change(scenes.straight(3, 1, 2000, 0.0, 2, 28.0), 63, 1), 425.0)
    return [ego, slow, merging]


def test_a_neighbour_entering_the_target_lane_blocks_the_change_mobil_makes(scene_env):
    tracks = merging_scene()
    log, info = play(scene_env(tracks, env_id=GT), MOBIL())
    assert info["cause"] == "ego_lane_change"  # plain MOBIL changes into the car coming over
    log, info = play(scene_env(tracks, env_id=GT), IntentionMOBIL())
    vetoed = [t for t, a, plain, _ in log if plain == 1 and a == 0]
    assert vetoed and vetoed[0] == pytest.approx(3.2, abs=0.05)  # MOBIL's moment
    assert not info["collision"] and info["end"] == "goal"
    assert info["lane_changes"] >= 1  # it does overtake, once the car is in the lane


def cut_in_scene(side_car):
    """The ego (lane 1, 30 m/s); a car 10 m ahead in lane 2 starts cutting in at 3 s (centre across at
    5 s). ``side_car``: a car level with the ego in lane 0 (the escape to the right is not safe)."""
    ego = ego_track(speed=30.0, lane=1)
    cut = scenes.until(scenes.with_lane_change(scenes.straight(3, 1, 2000, 19.5, 2, 30.0), 76, 1), 425.0)
    tracks = [ego, cut]
    if side_car:
        tracks.append(scenes.until(scenes.straight(4, 1, 2000, 10.0, 0, 30.0), 425.0))
    return tracks


def first_change(log):
    return next(((t, a, plain, f) for t, a, plain, f in log if a != 0), None)


def test_an_imminent_cut_in_ahead_makes_it_move_away_when_safe(scene_env):
    log, info = play(scene_env(cut_in_scene(False), env_id=GT), IntentionMOBIL())
    t, a, plain, feats = first_change(log)
    assert a == 2 and plain == 0  # away to the right, where plain MOBIL kept its lane
    assert feats[LF, 1] == 1.0 and feats[LF, 3] <= 4.0  # the left-front car about to come right
    assert t < 4.0  # before the cutter's box reaches the ego's lane (~4.4 s)
    mobil_log, _ = play(scene_env(cut_in_scene(False), env_id=GT), MOBIL())
    assert first_change(mobil_log)[0] > t + 1.0  # plain MOBIL moves only once the car is in its lane
    assert not info["collision"]


def test_an_imminent_cut_in_does_not_move_it_into_an_unsafe_lane(scene_env):
    log, info = play(scene_env(cut_in_scene(True), env_id=GT), IntentionMOBIL())
    warned = [t for t, a, plain, f in log if f[LF, 1] == 1.0 and f[LF, 3] <= 4.0]
    assert len(warned) > 3  # the cut-in was announced for several decisions
    assert info["lane_changes"] == 0  # but the right lane had a car alongside throughout


def test_intention_mobil_needs_intentions(scene_env):
    env = scene_env(cut_in_scene(False))  # state base
    env.reset(seed=0, options={"ego_id": 1})
    with pytest.raises(ValueError, match="state 'base'"):
        IntentionMOBIL().act(env)
    with pytest.raises(ValueError, match="state 'base'"):
        env.intentions()


def test_env_intentions_of_slots_and_rows(scene_env):
    env = scene_env(cut_in_scene(True), env_id=GT)
    obs, _ = env.reset(seed=0, options={"ego_id": 1})
    for _ in range(8):  # 3.2 s: the cutter announces its change
        obs, *_ = env.step(0)
    feats = env.intentions()
    assert feats.shape == (6, 4) and feats.dtype == np.float32
    np.testing.assert_allclose(obs[31:], (feats * [1, 1, 1, 0.2]).ravel(), atol=1e-6)  # the observation's
    idx, ids, _ = env.neighbour_ids()
    rows = np.array([idx[LF], -1])
    got = env.intentions(rows)
    np.testing.assert_array_equal(got[0], feats[LF])
    np.testing.assert_array_equal(got[1], [1, 0, 0, 5])  # no vehicle: lane keep, TTLC = horizon


def test_registry():
    assert isinstance(make_policy("intention-mobil"), IntentionMOBIL)
    assert RULES["intention-mobil"].reads_intentions and not RULES["mobil"].reads_intentions

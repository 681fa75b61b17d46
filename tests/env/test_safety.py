"""Safety measures (pdrl.sim.safety): the arithmetic on crafted numbers worked out by hand, then the
world's wiring on crafted scenes and on crafted traffic (real libsumo)."""

import math

import numpy as np
import pytest

from pdrl.experiments.episodes import outcome
from pdrl.sim import geometry, safety, scenes
from pdrl.sim.safety import (
    DRAC_CRITICAL,
    HARD_BRAKE,
    THW_CRITICAL,
    TTC_HIGH,
    TTC_LOW,
    SafetyMonitor,
    drac,
    lane_neighbours,
    nuplan_collision,
    thw,
    ttc,
    unsafe_gap,
)
from pdrl.sim.traffic import block, cmp_block
from sumo_net import LANE_WIDTH, lane_center
from tests.env.conftest import ego_track

INF = math.inf


# ---- the formulas --------------------------------------------------------------------------------

def test_constants_are_the_named_ones():
    assert (TTC_LOW, TTC_HIGH, DRAC_CRITICAL, THW_CRITICAL, HARD_BRAKE) == (1.5, 3.0, 3.4, 0.5, 4.0)


def test_ttc_drac_thw_by_hand():
    assert ttc(20.0, 30.0, 25.0) == 4.0            # 20 m closed at 5 m/s
    assert ttc(20.0, 25.0, 30.0) == INF            # opening
    assert ttc(20.0, 30.0, 30.0) == INF            # same speed
    assert ttc(0.0, 25.0, 30.0) == ttc(-1.0, 30.0, 25.0) == 0.0  # no gap left (alongside or touching)
    assert drac(6.4, 38.0, 30.0) == pytest.approx(5.0)  # 8^2 / (2 * 6.4)
    assert drac(16.0, 38.0, 30.0) == pytest.approx(2.0)  # 8^2 / (2 * 16)
    assert drac(16.0, 30.0, 38.0) == 0.0 and drac(-0.5, 30.0, 38.0) == INF
    assert thw(15.0, 30.0) == 0.5 and thw(10.0, 0.0) == INF and thw(-2.0, 30.0) == 0.0


def test_unsafe_gap_thresholds():
    assert unsafe_gap(drac(6.4, 38.0, 30.0), INF, INF)          # the new follower needs 5 m/s^2
    assert not unsafe_gap(drac(16.0, 38.0, 30.0), 16.0 / 38.0 + 1.0, INF)  # needs 2 m/s^2, headway fine
    assert not unsafe_gap(3.4, 0.5, 0.5)                         # the thresholds themselves are not unsafe
    assert unsafe_gap(3.41, INF, INF) and unsafe_gap(0.0, 0.49, INF) and unsafe_gap(0.0, INF, 0.49)


def test_tet_tit_of_a_leader_closing_at_constant_speed():
    # dt 0.25 s, leader 24 m ahead closing at 4 m/s: gap 24 - k m, TTC (24 - k) / 4 s at step k = 0..23
    m = SafetyMonitor(0.25)
    for k in range(24):
        m.step(ttc(24.0 - k, 30.0, 26.0), 0.0)
    assert m.ttc_min == 0.25
    assert m.tet_high == 12 * 0.25   # TTC <= 3 s from k = 12 (TTC 3.0) to 23
    assert m.tet_low == 6 * 0.25     # TTC <= 1.5 s from k = 18
    # TIT: sum over TTC = j / 4, j = 1..12, of (3 - TTC) * dt = (36 - 78 / 4) * 0.25
    assert m.tit == pytest.approx(16.5 * 0.25)
    assert m.hard_brakes == 0 and m.decel_max == 0.0 and m.unsafe == 0


def test_tet_at_the_env_step():
    # the same exposure at 0.04 s steps: a leader 30 m ahead closing at 5 m/s, until 1 m is left
    m = SafetyMonitor(0.04)
    t = 0.0
    while 30.0 - 5.0 * t > 1.0:
        m.step(ttc(30.0 - 5.0 * t, 30.0, 25.0), 0.0)
        t += 0.04
    assert m.ttc_min == pytest.approx(0.2, abs=0.04)
    assert m.tet_high == pytest.approx(3.0 - 0.2, abs=0.041)   # TTC falls 1 s per s from 3 to 0.2
    assert m.tet_low == pytest.approx(1.5 - 0.2, abs=0.041)
    assert m.tit == pytest.approx((3.0 - 0.2) ** 2 / 2, rel=0.03)  # integral of (3 - TTC) while below


def test_no_conflict_leaves_ttc_infinite():
    m = SafetyMonitor(0.04)
    for _ in range(10):
        m.step(INF, 1.0)
    assert m.ttc_min == INF and m.tet_low == m.tet_high == m.tit == 0.0


def test_hard_brakes_count_episodes_beyond_b_safe():
    m = SafetyMonitor(0.04)
    for a in (-1.0, -4.0, -4.5, -5.0, -3.0, -4.01, 0.0, -9.0, -9.0, 2.0):
        m.step(INF, a)
    assert m.hard_brakes == 3        # (-4.5, -5), (-4.01), (-9, -9); exactly -4 is b_safe, not beyond
    assert m.decel_max == 9.0


def test_unsafe_lane_changes_are_counted_once():
    m = SafetyMonitor(0.04)
    for _ in range(5):  # change at t = 1: the new follower needs 2 m/s^2, headways 1 s
        m.lane_change_step(1.0, drac(16.0, 38.0, 30.0), 1.0, 1.2)
    for k in range(5):  # change at t = 9: needs 5 m/s^2 on three of its steps
        m.lane_change_step(9.0, drac(6.4, 38.0, 30.0) if k < 3 else 0.0, 2.0, 2.0)
    for _ in range(3):  # change at t = 20: the ego 0.4 s behind its new leader
        m.lane_change_step(20.0, 0.0, INF, 0.4)
    assert m.unsafe == 2
    assert m.drac_max == pytest.approx(5.0) and m.thw_min == 0.4


def _cmp(xs, ys, length=4.5, width=1.8):
    x, y = np.asarray(xs, float), np.asarray(ys, float)
    n = len(x)
    return cmp_block(block(x, y, np.zeros(n), np.zeros(n), np.full(n, length), np.full(n, width)))


def test_lane_neighbours_by_box():
    c1, c2 = lane_center(1), lane_center(2)
    edge = 2 * LANE_WIDTH  # the line between lanes 1 and 2
    #        0: lane 2 ahead   1: lane 2 further   2: lane 2 behind   3: lane 2 far behind
    #        4: lane 1 ahead   5: straddling 1|2, behind            6: lane 0
    p = _cmp([130.0, 180.0, 95.0, 40.0, 110.0, 99.0, 101.0], [c2, c2, c2, c2, c1, edge, lane_center(0)])
    ego_centre = 100.0 - 2.25
    assert lane_neighbours(p, 2, ego_centre) == (0, 5)   # the straddling car is in lane 2 too, and nearer
    assert lane_neighbours(p, 1, ego_centre) == (4, 5)
    assert lane_neighbours(p, 0, ego_centre) == (6, -1)
    assert lane_neighbours(p[[2, 3]], 2, ego_centre) == (-1, 0)
    assert lane_neighbours(p[:0], 2, ego_centre) == (-1, -1)


# ---- nuPlan's at-fault rule -----------------------------------------------------------------------

EGO = dict(ego_x=100.0, ego_y=lane_center(1), ego_len=4.5, ego_w=1.8, ego_v=30.0, ego_vy=0.0, lanes=3)


def _nuplan(o_x, o_y, o_speed=30.0, o_len=4.5, **ego):
    kw = {**EGO, **ego}
    return nuplan_collision(**kw, o_x=o_x, o_rear=o_x - o_len, o_y=o_y, o_w=1.8, o_speed=o_speed)


def test_nuplan_rule_on_crafted_contacts():
    c1 = lane_center(1)
    assert _nuplan(96.0, c1) == ("active_rear", False)          # run into from behind in its lane
    assert _nuplan(104.3, c1) == ("active_front", True)         # the ego's front into a leader
    assert _nuplan(103.0, c1 + 1.7) == ("active_front", True)   # a cut-in ahead touching the ego's front
    assert _nuplan(99.0, c1 + 1.7) == ("active_lateral", False)  # side contact, the ego inside its lane
    straddling = dict(ego_y=2 * LANE_WIDTH - 0.2, ego_vy=1.2)
    assert _nuplan(99.0, 2 * LANE_WIDTH + 1.5, **straddling) == ("active_lateral", True)
    # hit from behind during the ego's own lane change: behind the rear axle (> 150 degrees) is never its fault
    assert _nuplan(96.5, 2 * LANE_WIDTH + 0.4, **straddling) == ("active_rear", False)
    assert _nuplan(104.3, c1, ego_v=0.0) == ("stopped_ego", False)
    assert _nuplan(96.0, c1, o_speed=0.0) == ("stopped_track", True)


# ---- through the env (real libsumo) ---------------------------------------------------------------

def _oracle_ttc(w):
    """The step's TTC to the IDM's leader from the world's full state."""
    j = w.leader()
    return ttc(float(w.o_rear[j]) - w.x, w.v, float(w.o_speed[j])) if j >= 0 else INF


def _expected_lane_change(w, target):
    """(TTC, DRAC of the follower, THW follower, THW ego) of the target lane's neighbours, found with
    pdrl.sim.geometry from the world's full state instead of the CMP block."""
    x, v = w.x, w.v
    inl = geometry.in_lanes(w.o_y, w.o_w, target, target)
    ahead = w.o_centre > x - 0.5 * w.ego_len
    t, d, tf, te = INF, 0.0, INF, INF
    lead = np.flatnonzero(inl & ahead)
    if len(lead):
        i = lead[np.argmin(w.o_rear[lead])]
        gap = float(w.o_rear[i]) - x
        t, te = min(t, ttc(gap, v, float(w.o_speed[i]))), thw(gap, v)
    behind = np.flatnonzero(inl & ~ahead)
    if len(behind):
        k = behind[np.argmax(w.o_x[behind])]
        gap, vf = x - w.ego_len - float(w.o_x[k]), float(w.o_speed[k])
        t, d, tf = min(t, ttc(gap, vf, v)), drac(gap, vf, v), thw(gap, vf)
    return t, d, tf, te


def _play_and_check(env, actions, seed=0):
    """Play with one simulation step per decision and recompute every measure from the world's state."""
    obs, info = env.reset(seed=seed, options={"ego_id": 1})
    w = env.world
    m = SafetyMonitor(0.04)
    actions = list(actions)
    while True:
        lc_before = w.lc
        obs, r, term, trunc, info = env.step(actions.pop(0) if actions else 0)
        lc = lc_before if lc_before is not None else w.lc  # the change under way during this step
        t = _oracle_ttc(w)
        if lc is not None:
            t2, d, tf, te = _expected_lane_change(w, lc.target)
            t = min(t, t2)
            m.lane_change_step(lc.start, d, tf, te)
        m.step(t, w.a)
        if term or trunc:
            break
    assert info["ttc_min"] == m.ttc_min
    assert (info["tet_1_5"], info["tet_3"], info["tit_3"]) == (m.tet_low, m.tet_high, pytest.approx(m.tit))
    assert (info["lane_changes_unsafe"], info["hard_brakes"], info["decel_max"]) == (m.unsafe, m.hard_brakes,
                                                                                     m.decel_max)
    assert info["lane_change_drac_max"] == pytest.approx(m.drac_max)
    return info


def test_leader_closing_in_the_env(scene_env):
    # the ego at 30 m/s, 20 m behind a leader at 22 m/s: its IDM wants far more than max_decel (9 m/s^2),
    # so the first step is the closest: v = 30 - 9 * 0.04, x = 5 + v * 0.04, the leader's rear 25 + 22 * 0.04
    ego = ego_track(speed=30.0)
    leader = scenes.until(scenes.straight(2, 1, 900, 29.5, 1, 22.0), 425.0)
    env = scene_env([ego, leader], decision_period=0.04, time_limit=15.0)
    info = _play_and_check(env, [])
    assert not info["collision"]
    v1 = 30.0 - 9.0 * 0.04
    assert info["ttc_min"] == pytest.approx((25.0 + 22.0 * 0.04 - (5.0 + v1 * 0.04)) / (v1 - 22.0))  # 2.578 s
    assert info["tet_1_5"] == 0.0 and 0.0 < info["tet_3"] < info["time"] and info["tit_3"] > 0.0
    assert info["hard_brakes"] == 1 and info["decel_max"] == 9.0 and info["lane_changes_unsafe"] == 0


def test_unsafe_and_safe_lane_changes_in_the_env(scene_env):
    # the ego (30 m/s, lane 1) changes left at once; in lane 2 a follower 38 m/s with 2 m left behind the
    # ego's rear (it needs far more than 3.4 m/s^2), or one 60 m back at the ego's speed
    ego = ego_track(speed=30.0)
    close = scenes.until(scenes.straight(2, 1, 400, -1.5, 2, 38.0), 425.0)
    env = scene_env([ego, close], decision_period=0.04, lane_change_duration=3.0)
    info = _play_and_check(env, [1])
    assert info["lane_changes"] == 1 and info["lane_changes_unsafe"] == 1
    assert info["lane_change_drac_max"] > DRAC_CRITICAL or info["lane_change_thw_min"] < THW_CRITICAL
    far = scenes.until(scenes.straight(2, 1, 600, -60.0, 2, 30.0), 425.0)
    env = scene_env([ego_track(speed=30.0), far], decision_period=0.04, lane_change_duration=3.0)
    info = _play_and_check(env, [1])
    assert info["lane_changes"] == 1 and info["lane_changes_unsafe"] == 0 and not info["collision"]
    assert info["lane_change_drac_max"] == 0.0 and info["lane_change_thw_min"] > 1.0


def test_hard_brake_in_the_env(scene_env):
    ego = ego_track(speed=30.0)
    stopped = scenes.Track(2, 1, np.full(900, 200.0), np.full(900, lane_center(1)), speed=np.zeros(900))
    env = scene_env([ego, stopped], decision_period=0.04, time_limit=20.0)
    info = _play_and_check(env, [])
    assert not info["collision"] and info["hard_brakes"] >= 1 and info["decel_max"] > HARD_BRAKE
    assert info["decel_max"] <= env.cfg.max_decel


def _drive(env, actions=()):
    obs, info = env.reset(seed=0, options={"ego_id": 1})
    actions = list(actions)
    while True:
        obs, r, term, trunc, info = env.step(actions.pop(0) if actions else 0)
        if term or trunc:
            return info, term, trunc


def test_nuplan_and_our_attribution_on_the_collision_scenes(scene_env):
    # rear-ended by a blind replayed follower: both say the other
    follower = scenes.until(scenes.straight(2, 30, 400, 0.0, 1, 45.0), 425.0)
    info, term, trunc = _drive(scene_env([ego_track(speed=8.0), follower]))
    assert (info["cause"], info["at_fault"]) == ("rear_end_by_other", False)
    assert (info["cause_nuplan"], info["at_fault_nuplan"]) == ("active_rear", False)
    row = outcome(info, term, trunc)
    assert (row["fault"], row["fault_nuplan"], row["cause_nuplan"]) == ("other", "other", "active_rear")
    # a replayed car cutting in touches the ego's front: ours blames it, nuPlan the ego (front bumper)
    other = scenes.with_lane_change(scenes.until(scenes.straight(2, 1, 400, 8.0, 2, 36.11), 425.0), 20, 1, 1.5)
    info, term, trunc = _drive(scene_env([ego_track(speed=36.11), other]))
    assert (info["cause"], info["at_fault"]) == ("cut_in", False)
    assert (info["cause_nuplan"], info["at_fault_nuplan"]) == ("active_front", True)
    row = outcome(info, term, trunc)
    assert (row["fault"], row["fault_nuplan"]) == ("other", "ego")


def test_columns_filled_plausible_and_deterministic(traffic_dir):
    import gymnasium as gym

    def play():
        env = gym.make("pdrl/Highway-v0", scenario_dir=str(traffic_dir), recordings=[1, 2])
        rng = np.random.default_rng(3)
        rows = []
        for ep in range(6):
            env.reset(seed=100 + ep)
            while True:
                _, _, term, trunc, info = env.step(int(rng.integers(3)))
                if term or trunc:
                    break
            rows.append(outcome(info, term, trunc))
        env.close()
        return rows

    rows = play()
    assert rows == play()  # same seeds, same numbers
    for r in rows:
        assert 0.0 <= r["tet_1_5_s"] <= r["tet_3_s"] <= r["duration_s"] + 1e-9
        assert r["tit_3_s2"] >= 0.0 and r["ttc_min_s"] >= 0.0
        assert (r["tet_3_s"] > 0) == (r["ttc_min_s"] <= TTC_HIGH)
        assert 0 <= r["lane_changes_unsafe"] <= r["lane_changes"]
        assert r["hard_brakes"] >= 0 and 0.0 <= r["decel_max_mps2"] <= 9.0
        assert r["fault_nuplan"] in (("ego", "other") if r["collision"] else ("",))
    assert sum(r["lane_changes"] for r in rows) > 0  # random actions change lanes
    assert safety.INF == INF


def test_lane_neighbours_numpy_and_python_agree():
    # up to SMALL vehicles a Python loop, above numpy: both against pdrl.sim.geometry's lane membership
    rng = np.random.default_rng(7)
    off_road = _cmp([1e4] * (safety.SMALL + 1), [-50.0] * (safety.SMALL + 1))  # pads a block to the numpy path
    for n in (1, 5, safety.SMALL, 90):
        x, y = rng.uniform(0.0, 400.0, n), rng.uniform(0.0, 3 * LANE_WIDTH, n)
        p = _cmp(x, y)
        for lane in range(3):
            inl = geometry.in_lanes(y, np.full(n, 1.8), lane, lane)
            for centre in (-10.0, 100.0, 250.0, 500.0):
                ahead = np.flatnonzero(inl & (x - 2.25 > centre))
                behind = np.flatnonzero(inl & (x - 2.25 <= centre))
                want = (int(ahead[np.argmin(x[ahead])]) if len(ahead) else -1,
                        int(behind[np.argmax(x[behind])]) if len(behind) else -1)
                assert lane_neighbours(p, lane, centre) == want
                assert lane_neighbours(np.concatenate([p, off_road]), lane, centre) == want

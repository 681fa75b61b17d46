"""Registration, config validation, check_env, determinism, providers, reliability."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import pdrl
from pdrl.envs import EnvConfig
from pdrl.envs.providers import make_provider
from pdrl.sim import scenes
from pdrl.sim.session import SimulationError, get_session


@pytest.mark.parametrize("env_id", sorted(pdrl.ENV_IDS))
def test_check_env(env_id, traffic_dir):
    env = gym.make(env_id, scenario_dir=str(traffic_dir), recordings=[1, 2])
    try:
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env, warn=True)
    finally:
        env.close()


def run_episodes(env, n, seed):
    out = []
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out.append((obs.tobytes(), repr(sorted((k, repr(v)) for k, v in info.items()))))
    done = 0
    while done < n:
        obs, r, term, trunc, info = env.step(int(rng.integers(3)))
        out.append((obs.tobytes(), r, term, trunc, repr(sorted((k, repr(v)) for k, v in info.items()))))
        if term or trunc:
            done += 1
            obs, info = env.reset()
            out.append((obs.tobytes(), repr(sorted((k, repr(v)) for k, v in info.items()))))
    return out


@pytest.mark.parametrize("traffic", ["replay", "reactive"])
def test_deterministic(traffic, traffic_dir):
    runs = []
    for _ in range(2):
        env = gym.make("pdrl/Highway-v0", scenario_dir=str(traffic_dir), recordings=[1, 2], traffic=traffic)
        runs.append(run_episodes(env, 4, seed=7))
        env.close()  # close, then a new env in the same process works
    assert runs[0] == runs[1]
    env = gym.make("pdrl/Highway-v0", scenario_dir=str(traffic_dir), recordings=[1, 2], traffic=traffic)
    assert run_episodes(env, 4, seed=8) != runs[0]
    env.close()


def test_reset_options_pick_the_episode(traffic_dir):
    env = gym.make("pdrl/Highway-v0", scenario_dir=str(traffic_dir), recordings=[1, 2]).unwrapped
    slots = env.ego_slots("02-d2")
    assert len(slots) > 3
    obs, info = env.reset(options={"scenario": "02-d2", "ego_id": slots[2]})
    assert info["scenario"] == "02-d2" and info["ego_id"] == slots[2] and info["recording"] == 2
    assert obs[0] in (0.0, 1.0)  # two lanes
    with pytest.raises(ValueError, match="not an ego slot"):
        env.reset(options={"scenario": "02-d2", "ego_id": _non_slot(env, "02-d2")})
    env.close()


def _non_slot(env, name):
    scn = env.scenario(name)
    slots = set(env.ego_slots(name))
    return next(int(i) for i in scn.ids if int(i) not in slots)


@pytest.mark.parametrize("kwargs, match", [
    ({"traffic": "magic"}, "traffic"),
    ({"state": "oracle"}, "state"),
    ({"decision_period": 0.5}, "multiple of the simulation step"),
    ({"decision_period": -1}, "decision_period"),
    ({"lane_change_duration": 0}, "lane_change_duration"),
    ({"reward_collision": float("nan")}, "reward_collision"),
    ({"split": "dev"}, "split"),
    ({"recordings": [0]}, "recordings"),
    ({"traffic": "reactive", "state": "ground_truth"}, "needs traffic 'replay'"),
])
def test_bad_config_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EnvConfig(**kwargs)


def test_unknown_option_and_missing_data(tmp_path, monkeypatch):
    with pytest.raises(TypeError, match="unknown env option"):
        gym.make("pdrl/Highway-v0", lane_chnage_duration=2.0)
    monkeypatch.setenv("PDRL_ROOT", str(tmp_path))
    with pytest.raises(FileNotFoundError, match="make convert-highd"):
        gym.make("pdrl/Highway-v0")


def test_kwargs_set_fields(traffic_dir):
    env = gym.make("pdrl/HighwayReactive-v0", scenario_dir=str(traffic_dir), recordings=[1], decision_period=0.8,
                   reward_goal=2.0)
    cfg = env.unwrapped.cfg
    assert cfg.traffic == "reactive" and cfg.decision_period == 0.8 and cfg.reward_goal == 2.0
    assert cfg.recordings == (1,) and cfg.steps_per_decision == 20
    env.close()


def test_predicted_provider_fails_clearly(tmp_path):
    with pytest.raises(ValueError, match="predictor_checkpoint"):
        make_provider("predicted")
    with pytest.raises(FileNotFoundError, match="not found"):
        make_provider("predicted", str(tmp_path / "missing.pt"))
    with pytest.raises(ValueError, match="unknown intention provider"):
        make_provider("crystal_ball")


def test_sumo_error_mid_episode_then_clean_restart(traffic_dir):
    env = gym.make("pdrl/Highway-v0", scenario_dir=str(traffic_dir), recordings=[1]).unwrapped
    env.reset(seed=0)
    env.step(0)
    env.world.api.vehicle.remove("ego")  # break the simulation under the env's feet
    env.world.api.simulationStep()
    with pytest.raises(SimulationError, match="next reset starts a fresh one"):
        env.step(0)
    obs, info = env.reset(seed=0)
    obs, r, term, trunc, info = env.step(0)
    assert env.observation_space.contains(obs)
    env.close()


def test_two_envs_in_one_process_do_not_mix(traffic_dir):
    a = gym.make("pdrl/Highway-v0", scenario_dir=str(traffic_dir), recordings=[1]).unwrapped
    b = gym.make("pdrl/Highway-v0", scenario_dir=str(traffic_dir), recordings=[1]).unwrapped
    a.reset(seed=0)
    b.reset(seed=0)  # libsumo: one simulation per process; b now owns it
    with pytest.raises(SimulationError, match="taken over"):
        a.step(0)
    b.step(0)
    a.close()
    b.close()


def _default_data() -> bool:
    from highd2sumo.splits import load_config
    from pdrl.paths import project_root

    return (load_config("synthetic", base=project_root()).scenario_dir / "index.json").exists()


@pytest.mark.skipif(not _default_data(), reason="no converted synthetic scenarios (make convert-highd)")
def test_default_env_on_the_converted_synthetic_data():
    env = gym.make("pdrl/Highway-v0")
    obs, info = env.reset(seed=0)
    u = env.unwrapped
    assert {e.recording for e in u.entries} <= set(u.cfg.recordings or (1, 2, 3, 4, 5, 6))
    assert all(len(u.ego_slots(e.name)) > 0 for e in u.entries[:2])
    ends = []
    while len(ends) < 3:
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        if term or trunc:
            ends.append(info["end"])
            env.reset()
    env.close()


@pytest.mark.parametrize("traffic", ["replay", "reactive"])
def test_reset_with_seed_ignores_what_came_before(traffic, traffic_dir):
    kw = {"scenario_dir": str(traffic_dir), "recordings": [1, 2], "traffic": traffic}
    env = gym.make("pdrl/Highway-v0", **kw)
    run_episodes(env, 3, seed=1)  # some history in the shared SUMO session (soft resets)
    after = run_episodes(env, 2, seed=7)
    env.close()  # the next env starts SUMO afresh
    env = gym.make("pdrl/Highway-v0", **kw)
    fresh = run_episodes(env, 2, seed=7)
    env.close()
    assert after == fresh


@pytest.mark.parametrize("traffic", ["replay", "reactive"])
def test_resets_between_episodes_are_soft(traffic, traffic_dir):
    # simulation.load (slow, leaks in SUMO 1.28) only when the lane count or traffic mode changes
    env = gym.make("pdrl/Highway-v0", scenario_dir=str(traffic_dir), recordings=[1], traffic=traffic)
    env.reset(seed=3)
    s = get_session()
    loads, soft = s.loads, s.soft_resets
    run_episodes(env, 3, seed=4)
    env.close()
    assert s.loads == loads and s.soft_resets >= soft + 4


def test_missing_recordings_say_which_the_folder_holds(tmp_path):
    scenes.write_scene(tmp_path, scenes.traffic(seed=1, minutes=0.5), recording=4)
    with pytest.raises(ValueError, match=r"recordings \[16, 17\].*holds recordings \[4\]; pass recordings="):
        gym.make("pdrl/Highway-v0", scenario_dir=str(tmp_path), recordings=[16, 17])

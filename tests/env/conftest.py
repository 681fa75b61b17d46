import itertools

import gymnasium as gym
import pytest

import pdrl  # noqa: F401 - registers the ids
from pdrl.sim import scenes

_count = itertools.count(1)


@pytest.fixture
def scene_env(tmp_path):
    """make(tracks, env_id="pdrl/Highway-v0", scene kwargs..., **env kwargs) -> unwrapped env on a crafted scene."""
    made = []

    def make(tracks, env_id="pdrl/Highway-v0", lanes=3, last_frame=None, stretch=(0.0, 420.0), **kw):
        rec = next(_count)
        scenes.write_scene(tmp_path, tracks, recording=rec, lanes=lanes, last_frame=last_frame, stretch=stretch)
        env = gym.make(env_id, scenario_dir=str(tmp_path), recordings=[rec], **kw)
        made.append(env)
        return env.unwrapped

    yield make
    for env in made:
        env.close()


@pytest.fixture(scope="session")
def traffic_dir(tmp_path_factory):
    """Two recordings of crafted free-flowing traffic (benchmark-like)."""
    d = tmp_path_factory.mktemp("traffic")
    scenes.write_scene(d, scenes.traffic(seed=1, minutes=1.5), recording=1, stretch=(0.0, 420.0))
    scenes.write_scene(d, scenes.traffic(seed=2, minutes=1.5, lanes=2), recording=2, lanes=2, stretch=(0.0, 420.0))
    return d


EGO_LEN = 4.5


def ego_track(id=1, lane=1, speed=30.0, x0=5.0, first_frame=1, **kw):
    """A recorded car crossing the stretch [0, 420] at constant speed: the ego slot."""
    frames = int(430.0 / (speed * scenes.DT)) + 2
    return scenes.until(scenes.straight(id, first_frame, frames, x0, lane, speed, **kw), 425.0)

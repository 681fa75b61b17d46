"""``pdrl/Highway-v0``: lane-change decisions for an ego car in recorded HighD traffic (SUMO).

Episode: a recording of the split and an ego slot (a recorded car that crosses the whole
observed stretch) are drawn with the env's RNG. ``ego_placement="replace"`` (default): that car
leaves the traffic and the ego starts with its recorded position, speed and lane (centred in it) at
its recorded time. ``"insert"``: every recorded vehicle stays and the ego enters the stretch at its
start as an extra vehicle, in the first free gap behind that car in its lane (or a later one, or
another lane; pdrl.sim.placement), at the lane's local speed. The other vehicles are replayed
(``traffic="replay"``, blind to the ego) or driven by SUMO (``"reactive"``, they see it). The ego's
speed is always the paper's IDM; the agent only chooses lanes.

Actions (Discrete(3)): 0 keep lane, 1 change left (lane index + 1), 2 change right (lane index - 1).
A change moves the ego continuously (cosine lateral profile) to the centre of the next lane over
``lane_change_duration`` s. While a change is under way every action is ignored (the change
completes); a change toward a lane that does not exist is ignored too (no penalty, the ego keeps
its lane). ``action_masks()`` gives the actions that have an effect (keep is always valid).

Observation: float32 Box, see ``pdrl.envs.observation`` / docs/env.md for every index:
7 ego values, then 4 per neighbour slot (present, gap, relative speed, lateral offset) for the
six slots left/own/right x front/rear; with ``state`` ground_truth/predicted also
(P_LK, P_RLC, P_LLC, TTLC/5) per slot (55 values instead of 31).

Reward: ``reward_goal`` on reaching x_goal (end of the stretch minus ``track_margin``),
``reward_lane_change`` per lane change started, ``reward_collision`` on contact, and (not in the paper,
off by default) ``reward_speed_shortfall`` per decision times ``max(0, 1 - v_mean / v_desired)``.
Terminated on a collision (the env's own bounding-box check every 0.04 s) or at the goal;
truncated at ``time_limit`` or when the recording ends.

info: collision, at_fault (None without collision), cause, other_id, end (goal | collision |
time_limit | recording_end | None), recording, direction, scenario, ego_id, time (s since
start), distance (m), mean_speed (m/s), lane_changes, action_ignored, action_mask; and the
episode's safety measures so far (pdrl.sim.safety, measured after every 0.04 s step; docs/evaluation.md):
ttc_min (s, smallest time to collision at constant speeds, bumper to bumper, to the IDM's leader and,
during the ego's lane changes, to the target lane's leader and of its follower to the ego; inf when
nothing ever closed in), tet_1_5 and tet_3 (s with that TTC <= 1.5 s / 3 s), tit_3 (s^2, the
integral of 3 s - TTC while below), lane_changes_unsafe (lane changes during which the new
follower's DRAC exceeded 3.4 m/s^2 or a new neighbour's time headway fell below 0.5 s),
lane_change_drac_max (m/s^2) and lane_change_thw_min (s) of those changes, hard_brakes (episodes of
ego deceleration beyond b_safe 4 m/s^2), decel_max (m/s^2), at_fault_nuplan (nuPlan's at-fault
rule; None without collision) and cause_nuplan (its collision type: stopped_ego, stopped_track,
active_rear, active_front, active_lateral).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, SupportsFloat

import numpy as np
from gymnasium import Env, spaces
from numpy.typing import NDArray

from highd2sumo.splits import ScenarioConfig, load_config
from pdrl.envs import observation
from pdrl.envs.config import EgoPlacement, EnvConfig
from pdrl.envs.providers import STATE_PROVIDER, make_provider
from pdrl.envs.reward import reward, speed_shortfall
from pdrl.paths import project_root
from pdrl.sim.history import NO_VEHICLE
from pdrl.sim.intention import IntentionProvider
from pdrl.sim.placement import MAX_WAIT, EgoStart, insert_start, replace_start
from pdrl.sim.scenario import IndexEntry, Scenario, ego_candidates, load_scenario, read_index
from pdrl.sim.session import STEP_LENGTH, get_session
from pdrl.sim.world import World

ACTIONS = ("keep", "left", "right")

Obs = NDArray[np.float32]
Action = int | np.integer[Any]
"""An action index (0 keep, 1 left, 2 right): a Python int or a numpy integer (what SB3 passes)."""


class HighwayEnv(Env[Obs, Action]):
    """Lane-change decisions in recorded traffic; see the module docstring and docs/env.md.
    The observation, index by index (``state="base"`` stops at index 30):

    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None, config: EnvConfig | None = None, **kwargs: Any) -> None:
        if config is not None and kwargs:
            raise TypeError("pass either config=EnvConfig(...) or keyword options, not both")
        self.cfg = config if config is not None else EnvConfig.from_kwargs(**kwargs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        cfg = self.cfg
        self.with_intentions = cfg.state != "base"
        self._low, self._high = observation.bounds(self.with_intentions)
        self.observation_space = spaces.Box(self._low, self._high, dtype=np.float32)
        self.action_space = spaces.Discrete(3)
        self.entries = self._entries()
        self.provider: IntentionProvider = make_provider(STATE_PROVIDER[cfg.state], cfg.predictor_checkpoint)
        self.world: World | None = None
        self.last_features: NDArray[np.float32] | None = None
        """The provider's features of the six slots at the last observation (state ground_truth / predicted)."""
        self._starts: dict[str, dict[int, EgoStart | None]] = {}
        self.start: EgoStart | None = None
        """The ego's start in the current episode (pdrl.sim.placement.EgoStart)."""
        self._seeded = False
        self._done = True

    # ---- scenarios -------------------------------------------------------------------------
    def _entries(self) -> list[IndexEntry]:
        cfg = self.cfg
        root = project_root()
        sc: ScenarioConfig | None = None
        if cfg.recordings is None or cfg.scenario_dir is None:
            sc = load_config(cfg.scenario, base=root)
        if cfg.scenario_dir is None:
            assert sc is not None  # loaded above
            d = sc.scenario_dir
        else:
            d = root / cfg.scenario_dir
        if cfg.recordings is None:
            assert sc is not None  # loaded above
            recs = sc.split("drl", cfg.split)
        else:
            recs = cfg.recordings
        index = read_index(d)
        entries = [e for e in index if e.recording in recs]
        if not entries:
            have = sorted({e.recording for e in index})
            raise ValueError(f"no scenario of recordings {list(recs)} (split '{cfg.split}' of {cfg.scenario}) "
                             f"in {d / 'index.json'}, which holds recordings {have or 'none'}; pass "
                             "recordings=[...] (--recordings) or a scenario config whose splits it holds, "
                             "or build them: `make convert-highd`")
        self.scenario_dir: Path = d
        return entries

    def scenario(self, name: str) -> Scenario:
        for e in self.entries:
            if e.name == name:
                return load_scenario(e.path)
        raise KeyError(f"scenario {name!r} not in this env's split; have {[e.name for e in self.entries]}")

    def ego_slots(self, name: str) -> list[int]:
        """HighD ids of the ego slots of scenario ``name`` (for exhaustive evaluation): the recorded cars
        crossing the stretch; with ``ego_placement="insert"`` those whose entry has a free gap for the ego
        (pdrl.sim.placement). ``reset(options={"scenario": name, "ego_id": id})`` plays one."""
        scn = self.scenario(name)
        return [int(scn.ids[v]) for v in self._slots(scn)]

    def _slots(self, scn: Scenario) -> NDArray[np.intp]:
        """Vehicle indices of the ego slots of ``scn`` under this env's placement."""
        cands = ego_candidates(scn, self.cfg.track_margin)
        if self.cfg.ego_placement is EgoPlacement.REPLACE:
            return cands
        starts = self._insert_starts(scn)
        return np.array([v for v in cands.tolist() if starts[v] is not None], dtype=np.intp)

    def _insert_starts(self, scn: Scenario) -> dict[int, EgoStart | None]:
        """Insert placement of every candidate of ``scn`` (None: no free gap), computed once per scenario."""
        key = str(scn.path)
        if key not in self._starts:
            cfg = self.cfg
            self._starts[key] = {v: insert_start(scn, v, cfg.idm, cfg.radar_range)
                                 for v in ego_candidates(scn, cfg.track_margin).tolist()}
        return self._starts[key]

    def _start(self, scn: Scenario, ego: int) -> EgoStart:
        if self.cfg.ego_placement is EgoPlacement.REPLACE:
            return replace_start(scn, ego)
        start = self._insert_starts(scn)[ego]
        assert start is not None  # the slot lists only placeable candidates
        return start

    # ---- gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Obs, dict[str, Any]]:
        """``options``: ``scenario`` (a folder name such as "01-d2") and/or ``ego_id`` (a HighD id) to pick
        the episode instead of drawing it."""
        if seed is None and not self._seeded:
            seed = self.cfg.seed
        super().reset(seed=seed)
        self._seeded = True
        options = options or {}
        rng = self.np_random
        cfg = self.cfg
        if "scenario" in options:
            names = [options["scenario"]]
        else:
            names = [e.name for e in self.entries]
        order = rng.permutation(len(names)) if len(names) > 1 else [0]
        scn: Scenario | None = None
        cands: NDArray[np.intp] | None = None
        for k in order:
            scn = self.scenario(names[k])
            cands = self._slots(scn)
            if len(cands):
                break
        if scn is None or cands is None or not len(cands):
            extra = (f" with a free gap to insert the ego within {MAX_WAIT:g} s of its entry"
                     if cfg.ego_placement is EgoPlacement.INSERT else "")
            raise ValueError(f"no ego slot (a car crossing the whole stretch{extra}) in scenarios {names}")
        fixed = "ego_id" in options
        if fixed:
            ego = scn.index_of(int(options["ego_id"]))
            if ego not in set(cands.tolist()):
                if ego in set(ego_candidates(scn, cfg.track_margin).tolist()):
                    raise ValueError(f"vehicle {options['ego_id']} of {scn.name} is not an ego slot of insert "
                                     f"placement: no lane has a free gap at the stretch start within "
                                     f"{MAX_WAIT:g} s of its entry (pdrl.sim.placement)")
                raise ValueError(f"vehicle {options['ego_id']} of {scn.name} is not an ego slot "
                                 f"(a car seen within {cfg.track_margin} m of both ends of the stretch)")
        else:
            ego = int(cands[rng.integers(len(cands))])
        sumo_seed = int(rng.integers(2**31 - 1))
        if self.world is None:
            self.world = World(get_session(cfg.backend, cfg.gui), cfg.idm, cfg.lane_change_duration,
                               cfg.max_decel, cfg.cut_in_window, cfg.reactive_lane_change_duration)
        self.x_goal = scn.stretch[1] - cfg.track_margin
        self.scn = scn
        limit_frames = int(round(cfg.time_limit / STEP_LENGTH))
        for _attempt in range(20):
            start = self._start(scn, ego)
            f0 = start.frame
            self.frame_end = min(scn.last_frame, f0 + limit_frames)
            self.end_is_recording = scn.last_frame < f0 + limit_frames
            self.world.reset(scn, start, cfg.traffic, self.frame_end, sumo_seed)
            self.start = start
            if self.world.contact is None:
                break
            # centred in its recorded lane, the ego touches another vehicle at its start (its recorded
            # car was crossing a line): not a usable start (insert placement starts in a free gap)
            if fixed:
                raise ValueError(f"ego slot {options['ego_id']} of {scn.name} touches vehicle "
                                 f"{self.world.contact.other_id} at its start (centred in its lane)")
            ego = int(cands[rng.integers(len(cands))])
        else:
            raise ValueError(f"{scn.name}: no ego slot found that starts clear of the traffic")
        self.provider.reset(str(scn.path), sumo_seed)
        self._done = False
        self._last_ignored = False
        self._end: str | None = None
        return self._obs(), self._info()

    def live_world(self) -> World:
        """The world of the current episode (a RuntimeError before the first reset or after close)."""
        if self.world is None:
            raise RuntimeError("no episode: call reset()")
        return self.world

    def step(self, action: Action) -> tuple[Obs, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._done or self.world is None:
            raise RuntimeError("step() after the episode ended: call reset()")
        if not (0 <= action < 3 if type(action) is int else self.action_space.contains(action)):
            raise ValueError(f"action {action!r} not in {self.action_space} (0 keep, 1 left, 2 right)")
        a = int(action)
        w, cfg = self.world, self.cfg
        started = False
        if a != 0:
            started = w.start_lane_change(1 if a == 1 else -1)
        self._last_ignored = a != 0 and not started
        goal = False
        x0, t0 = w.x, w.time
        for _ in range(cfg.steps_per_decision):
            w.step()
            goal = w.x >= self.x_goal
            if w.contact is not None or goal or w.frame >= self.frame_end:
                break
        collided = w.contact is not None
        terminated = collided or goal
        truncated = not terminated and w.frame >= self.frame_end
        self._end = ("collision" if collided else "goal" if goal else
                     ("recording_end" if self.end_is_recording else "time_limit") if truncated else None)
        self._done = terminated or truncated
        dt = w.time - t0
        shortfall = speed_shortfall((w.x - x0) / dt if dt > 0 else w.v, cfg.idm.v_desired)
        r = reward(cfg, started, goal and not collided, collided, shortfall)
        return self._obs(), r, terminated, truncated, self._info()

    def action_masks(self) -> NDArray[np.bool_]:
        """Actions with an effect now: keep always; left/right when no change is under way and the lane exists."""
        w = self.world
        if w is None:
            return np.ones(3, dtype=bool)
        return np.array([True, w.can_change(1), w.can_change(-1)], dtype=bool)

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode != "rgb_array" or self.world is None:
            return None
        from pdrl.envs.render import draw

        return draw(self)

    def close(self) -> None:
        w = self.world
        if w is not None and w.session.owner is w:
            w.session.close()
        self.world = None
        self._done = True

    # ---- helpers ---------------------------------------------------------------------------
    def neighbour_ids(self) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
        """(row in the world's arrays or -1, HighD id or NO_VEHICLE, gap) for the six slots."""
        w = self.live_world()
        idx, gaps = w.neighbours(self.cfg.radar_range)
        ids = np.full(6, NO_VEHICLE, dtype=np.int64)
        have = idx >= 0
        ids[have] = self.scn.ids[w.o_vidx[idx[have]]]
        return idx, ids, gaps

    def intentions(self, rows: NDArray[np.int64] | None = None) -> NDArray[np.float32]:
        """The env's provider's (P_LK, P_RLC, P_LLC, TTLC) (float32 (n, 4), TTLC in s) now: of the six
        neighbour slots (``rows`` None: those of the current observation), or of the vehicles at
        ``rows`` of the world's arrays (-1: no vehicle, ``EMPTY_FEATURES``). A ValueError with state
        ``base``, which has no provider of intentions."""
        if not self.with_intentions:
            raise ValueError("this env has state 'base': no intentions (use state 'ground_truth' or 'predicted')")
        w = self.live_world()
        if rows is None:
            if self.last_features is None:
                raise RuntimeError("no observation yet: call reset()")
            return self.last_features.copy()
        rows = np.asarray(rows, dtype=np.int64)
        ids = np.full(len(rows), NO_VEHICLE, dtype=np.int64)
        have = rows >= 0
        ids[have] = self.scn.ids[w.o_vidx[rows[have]]]
        return self._features(ids)

    def _features(self, ids: NDArray[np.int64]) -> NDArray[np.float32]:
        w = self.live_world()
        frame = w.frame if self.cfg.traffic == "replay" else -1  # recorded labels exist for replay only
        feats: NDArray[np.float32] = self.provider.features(w.history, frame, ids)
        return feats

    def _obs(self) -> Obs:
        w, cfg = self.live_world(), self.cfg
        idx, ids, gaps = self.neighbour_ids()
        feats = None
        if self.with_intentions:
            feats = self.last_features = self._features(ids)
        return observation.build(w, idx, gaps, self.x_goal, cfg.idm.v_desired, cfg.radar_range, feats,
                                 self._low, self._high)

    def _info(self) -> dict[str, Any]:
        w = self.live_world()
        c, sm = w.contact, w.safety
        elapsed = w.time - w.start_time
        dist = w.x - w.x_start
        return {
            "collision": c is not None,
            "at_fault": None if c is None else c.at_fault,
            "cause": None if c is None else c.cause,
            "other_id": None if c is None else c.other_id,
            "end": self._end,
            "recording": self.scn.recording,
            "direction": self.scn.direction,
            "scenario": self.scn.name,
            "ego_id": int(self.scn.ids[w.ego]),
            "time": round(elapsed, 6),
            "distance": dist,
            "mean_speed": dist / elapsed if elapsed > 0 else w.v,
            "speed": w.v,
            "lane": w.lane,
            "lane_changes": w.lane_changes,
            "lane_changes_unsafe": sm.unsafe,
            "lane_change_drac_max": sm.drac_max,
            "lane_change_thw_min": sm.thw_min,
            "ttc_min": sm.ttc_min,
            "tet_1_5": sm.tet_low,
            "tet_3": sm.tet_high,
            "tit_3": sm.tit,
            "hard_brakes": sm.hard_brakes,
            "decel_max": sm.decel_max,
            "at_fault_nuplan": None if c is None else c.at_fault_nuplan,
            "cause_nuplan": None if c is None else c.nuplan_type,
            "action_ignored": self._last_ignored,
            "action_mask": self.action_masks(),
        }


HighwayEnv.__doc__ = (HighwayEnv.__doc__ or "") + observation.markdown_table(True).replace("\n", "\n    ") + "\n"

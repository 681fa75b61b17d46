"""The env's configuration: a frozen, validated dataclass; ``gymnasium.make`` kwargs set its fields."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from pdrl.sim.idm import IDMParams
from pdrl.sim.session import STEP_LENGTH


class TrafficMode(StrEnum):
    """Who drives the recorded vehicles."""

    REPLAY = "replay"
    """Their recorded trajectories, blind to the ego (the paper's)."""
    REACTIVE = "reactive"
    """SUMO, from their recorded entry (they see and react to the ego)."""


class StateMode(StrEnum):
    """What the observation says of the neighbours' intentions."""

    BASE = "base"
    """Nothing: positions and speeds only (the paper's base state)."""
    GROUND_TRUTH = "ground_truth"
    """The recording's own lane-change labels and TTLC."""
    PREDICTED = "predicted"
    """The TTLC predictor's output (needs a checkpoint)."""

    @property
    def label(self) -> str:
        """The paper's column title."""
        return {"base": "Base", "ground_truth": "Ground-truth TTLC", "predicted": "Predicted TTLC"}[self.value]

    @property
    def needs_replay(self) -> bool:
        """The recorded labels describe the recorded trajectories, which reactive traffic does not follow."""
        return self is StateMode.GROUND_TRUTH

    @property
    def needs_checkpoint(self) -> bool:
        return self is StateMode.PREDICTED

    def works_with(self, traffic: str) -> bool:
        """Whether this state exists in ``traffic`` (the rule :func:`check_modes` enforces)."""
        return not self.needs_replay or TrafficMode(traffic) is TrafficMode.REPLAY


class EgoPlacement(StrEnum):
    """Where the ego comes from (docs/env.md, "Ego placement")."""

    REPLACE = "replace"
    """The ego takes the place of the slot's recorded car, which is removed from the traffic."""
    INSERT = "insert"
    """The ego is an extra vehicle entering the stretch at its start in a free gap (by the rule of
    ``pdrl.sim.placement``) near the slot's recorded car, which stays; replayed vehicles cannot see it."""


TRAFFIC_MODES = tuple(m.value for m in TrafficMode)
STATE_MODES = tuple(m.value for m in StateMode)
EGO_PLACEMENTS = tuple(m.value for m in EgoPlacement)
SPLITS = ("train", "validation", "test")


def check_modes(state: str, traffic: str, owner: str = "EnvConfig") -> None:
    """The one rule between the modes: ground-truth intentions exist for replayed traffic only.
    A ValueError starting with ``owner`` otherwise (unknown names too)."""
    for value, enum in ((state, StateMode), (traffic, TrafficMode)):
        if value not in tuple(enum):
            raise ValueError(f"{owner}: unknown {enum.__name__} {value!r}; known: {', '.join(enum)}")
    if not StateMode(state).works_with(traffic):
        raise ValueError(
            f"{owner}: state '{state}' needs traffic 'replay': the recorded lane-change labels "
            "describe the recorded trajectories, which reactive traffic does not follow; use traffic "
            "replay, or state base / predicted with reactive traffic")


@dataclass(frozen=True)
class EnvConfig:
    """Everything an episode depends on. Times in s, distances in m, speeds in m/s."""

    scenario: str = "synthetic"
    """Scenario config: a name of ``scenarios/NAME.toml`` or a path to a TOML file."""
    scenario_dir: str | None = None
    """Converted scenario folder (holds index.json); None: the config's ``scenario_dir``
    resolved against $PDRL_ROOT or the current folder."""
    split: str = "train"
    """DRL split of the scenario config whose recordings the episodes use."""
    recordings: tuple[int, ...] | None = None
    """Recording numbers to use instead of the split's (None: the split's)."""
    traffic: TrafficMode = TrafficMode.REPLAY
    """``replay`` (recorded trajectories, the paper's) or ``reactive`` (SUMO drives the recorded vehicles)."""
    state: StateMode = StateMode.BASE
    """``base`` (no intentions), ``ground_truth`` (labels, replay only) or ``predicted`` (the TTLC model)."""
    ego_placement: EgoPlacement = EgoPlacement.REPLACE
    """``replace`` (the ego replaces the slot's recorded car) or ``insert`` (an extra vehicle entering in a
    free gap behind it; every recorded vehicle stays). The default is provisional (docs/env.md)."""
    predictor_checkpoint: str | None = None
    """Checkpoint of the TTLC predictor (state ``predicted``)."""
    decision_period: float = 0.4
    """Time between decisions (s); a multiple of the 0.04 s simulation step."""
    lane_change_duration: float = 3.0
    """Duration of the ego's lane change (s), continuous lateral motion."""
    reactive_lane_change_duration: float = 3.0
    """SUMO's --lanechange.duration for reactive traffic (s)."""
    time_limit: float = 60.0
    """Episode truncated after this much simulated time (s)."""
    track_margin: float = 10.0
    """The goal is this far before the end of the observed stretch (m); ego slots are cars seen within
    this margin of both ends."""
    radar_range: float = 250.0
    """Neighbour range (m), centre to centre."""
    reward_goal: float = 1.0
    """Reward for reaching the end of the track."""
    reward_lane_change: float = -0.05
    """Reward for starting a lane change (small, negative)."""
    reward_collision: float = -10.0
    """Reward for a collision (large, negative), whoever caused it."""
    reward_speed_shortfall: float = 0.0
    """Reward per decision times the ego's shortfall from its desired speed, ``max(0, 1 - v/v_desired)``
    with v the mean speed over the decision (dimensionless share). Not in the paper: 0 (default) is the
    paper's reward; a negative value (e.g. -0.1) makes overtaking a slow leader worth a lane change."""
    max_decel: float = 9.0
    """Physical braking limit applied to the ego's IDM output (m/s²)."""
    cut_in_window: float = 1.0
    """A contact within this time (s) of the other box first overlapping the ego's laterally counts as a
    lateral manoeuvre (cut-in or the ego's lane change), later as a rear-end."""
    idm: IDMParams = field(default_factory=IDMParams)
    """The ego's longitudinal model (paper, Table I)."""
    seed: int = 0
    """Seed of the first reset when ``reset`` gets none; SUMO's seed is drawn from it per episode."""
    backend: str = "libsumo"
    """``libsumo`` (fast, in-process) or ``traci`` (subprocess; only for watching in sumo-gui)."""
    gui: bool = False
    """With backend ``traci``: run sumo-gui."""

    def __post_init__(self) -> None:
        def bad(name: str, expected: str) -> ValueError:
            return ValueError(f"EnvConfig.{name} = {getattr(self, name)!r}: expected {expected}")

        def choice(name: str, options: tuple[str, ...]) -> None:
            if getattr(self, name) not in options:
                raise bad(name, f"one of {list(options)}")

        choice("traffic", TRAFFIC_MODES)
        choice("state", STATE_MODES)
        object.__setattr__(self, "traffic", TrafficMode(self.traffic))
        object.__setattr__(self, "state", StateMode(self.state))
        choice("ego_placement", EGO_PLACEMENTS)
        object.__setattr__(self, "ego_placement", EgoPlacement(self.ego_placement))
        choice("split", SPLITS)
        choice("backend", ("libsumo", "traci"))
        if self.recordings is not None:
            recs = tuple(self.recordings) if isinstance(self.recordings, list | tuple) else None
            if not recs or not all(isinstance(r, int) and not isinstance(r, bool) and r > 0 for r in recs):
                raise bad("recordings", "None or a non-empty list of positive recording numbers")
            object.__setattr__(self, "recordings", recs)
        for name in ("decision_period", "lane_change_duration", "reactive_lane_change_duration", "time_limit",
                     "radar_range", "max_decel"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v <= 0:
                raise bad(name, "a finite number > 0")
        for name in ("track_margin", "cut_in_window"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
                raise bad(name, "a finite number >= 0")
        steps = self.decision_period / STEP_LENGTH
        if abs(steps - round(steps)) > 1e-6:
            raise bad("decision_period", f"a multiple of the simulation step {STEP_LENGTH} s")
        if self.time_limit < self.decision_period:
            raise bad("time_limit", "at least one decision period")
        for name in ("reward_goal", "reward_lane_change", "reward_collision", "reward_speed_shortfall"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise bad(name, "a finite number")
        if not isinstance(self.idm, IDMParams):
            raise bad("idm", "an IDMParams")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise bad("seed", "an integer >= 0")
        check_modes(self.state, self.traffic)
        if self.gui and self.backend != "traci":
            raise bad("gui", "False unless backend='traci'")

    @property
    def steps_per_decision(self) -> int:
        return int(round(self.decision_period / STEP_LENGTH))

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> EnvConfig:
        """Build from keyword arguments; unknown names get a clear message listing the fields."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(kwargs) - names)
        if unknown:
            raise TypeError(f"unknown env option(s) {unknown}; known: {sorted(names)}")
        if isinstance(kwargs.get("idm"), dict):
            kwargs["idm"] = IDMParams(**kwargs["idm"])
        return cls(**kwargs)

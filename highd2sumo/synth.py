"""Synthetic HighD recordings from a SUMO microsimulation (``highd2sumo synth``).

Each recording simulates the two carriageways as two independent one-way runs
of ``sumo_net``'s highway cross-section, its road extended to x = ROAD_EXIT_X
(libsumo, step 0.04 s = HighD's 25 Hz). Traffic enters at x = -1000 m and is
observed only after a warm-up, on the stretch x in [0, L] (L about 420 m), so
what is recorded is steady flow on an open motorway. A
vehicle is recorded in every frame its whole body is inside the stretch. The
positions are mapped into HighD's image frame: direction 2 is the lower
carriageway driving +x, direction 1 the upper one driving -x (mirrored), y
downwards, the lanes placed between the recording's lane markings. The derived
columns (neighbours, dhw, thw, ttc, laneId, meta files) come from
:mod:`highd2sumo.writer`.

Traffic (see docs/synthetic.md for the published HighD figures it aims at):
cars and trucks with HighD-like sizes and desired speeds, trucks mostly
entering on the right lane, heterogeneous drivers in their own vTypes: IDM car
following (acceleration exponent 8, log-normal desired time headways around
0.8 s for cars, so that followers sit at HighD's ~1 s gaps with a tail of
tailgaters), LC2013 lane changing with per-driver assertiveness (the gaps
accepted in front of a new follower), speed gain and a German keep-right rule
(drivers move back right once they can keep their speed there for 10-30 s, so
the left lane's share grows with flow), gradual lane
changes (``--lanechange.duration`` with a per-vehicle lateral speed: durations
around a per-carriageway median of 4.5-5.5 s, smoothed at start and end), a
drift towards the line before the move for a share of drivers, a small
lateral wander, and a density drawn per recording from free flow to dense. Everything random comes from
``numpy.random.default_rng(seed + recording)`` and SUMO's ``--seed``; the same
seed gives byte-identical files.
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

import sumo_net
from highd2sumo import schema, writer
from highd2sumo.picture import draw_highway

STEP = 1.0 / schema.FRAME_RATE
"""Simulation step (s): one HighD frame."""
WARMUP = 100.0
"""Simulated time before frame 1 (s): the entry is 1000 m upstream of x = 0."""
FLOW_RANGE = (600.0, 1700.0)
"""Demand per lane (veh/h) from free flow (level 0) to dense (level 1), level uniform."""
MAX_LANE_FLOW = 1500.0
"""Demand cap (veh/h/lane): above it, insertion upstream cannot keep up."""
LC_DURATION_FLOOR = 3.0
"""SUMO ``--lanechange.duration`` (s): the fastest lane change; each vehicle's own
duration comes from its vType ``maxSpeedLat`` (lane width / duration)."""
LC_SMOOTHING = 1.0
"""Moving-average window (s) over the lateral position: SUMO changes lanes at a
constant lateral speed; the average rounds the start and end of the manoeuvre."""
ENTRY_SPREAD = 400.0
"""Vehicles enter at a random point of the first ENTRY_SPREAD m of the edge (x from -1000 m)."""
TRUCKS_ON_RIGHT = 0.92
"""Share of trucks entering on the rightmost lane (the others on the next one)."""
MIN_LANE_WIDTH = 3.6
"""Narrowest lane of a recording's markings (m; drawn in 3.6-3.95)."""
DRIFT_SHARE_CAR = 0.6
"""Share of car drivers who drift towards the line before a lane change (our choice)."""
DRIFT_SHARE_TRUCK = 0.3
"""Share of truck drivers who do so."""
DRIFT_AMPLITUDE = (0.2, 0.5)
"""Range (m) of a drifting driver's lateral offset towards the line at the start of the move."""
DRIFT_LEAD_TIME = (1.0, 3.0)
"""Range (s) of how long before the lateral move the drift starts."""
DRIFT_MARGIN = 0.15
"""The drift stops this far (m) inside the lane line (box edge, with the driver's wander)."""
CAR_SPEED_FREE = (39.0, 5.5)
"""Cars' desired speed without a limit (m/s): mean, standard deviation."""
CAR_SPEED_LIMITED = (1.05, 0.08)
"""Cars' desired speed with a limit, as factors of the limit: mean, standard deviation."""
IDM_DELTA = 8.0
"""IDM acceleration exponent (SUMO's default 4). With 4 a driver following a leader a
little slower than its own desired speed keeps a gap far above ``tau`` (the free-road
term (v/v0)^delta still brakes it); 8 keeps followers near their desired headway."""
CAR_TAU = (0.8, 0.4, 0.25)
"""Cars' desired time headway tau (s): median, log-normal sigma, lower clip (upper 3 s)."""
TRUCK_TAU = (1.7, 0.13, 0.6)
"""Trucks' tau: median, log-normal sigma, lower clip."""
CAR_ASSERTIVE = (1.0, 10.0)
"""Cars' LC2013 lcAssertive range (uniform): the follower's secure gap a driver accepts is
divided by it. Trucks 1."""
CAR_SPEED_GAIN = (0.1, 0.6)
"""Cars' LC2013 lcSpeedGain range (uniform). Trucks 0.1-0.6."""
CAR_KEEP_RIGHT = (2.0, 6.0)
"""Cars' LC2013 lcKeepRight range (uniform). Trucks 2-4."""
CAR_KEEP_RIGHT_ACCEPTANCE: tuple[float, float] | None = (10.0, 30.0)
"""Cars' LC2013 lcKeepRightAcceptanceTime range (s, uniform): how long a driver must be able to
keep its speed in the lane to the right before it moves back. None: SUMO's default, 7 s per m/s of
speed (about 4 minutes at motorway speed), which keeps drivers in the passing lanes."""
TRUCK_KEEP_RIGHT_ACCEPTANCE: tuple[float, float] | None = (2.0, 10.0)
"""Trucks' lcKeepRightAcceptanceTime range (s, uniform); None: SUMO's default."""
CAR_SPEED_GAIN_REMAIN = (60.0, 120.0)
"""Cars' LC2013 lcSpeedGainRemainTime range (s, uniform): a change for speed is made only if
the gain can be kept at least this long (SUMO's default 20 s)."""
TRUCK_SPEED_GAIN_REMAIN = (30.0, 90.0)
"""Trucks' lcSpeedGainRemainTime range (s, uniform)."""
EXTRA_LC: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {}
"""Further LC2013 attributes drawn uniformly per driver: name -> (cars' range, trucks' range).
Empty by default; benchmarks/lane_usage.py sets it to measure a lever."""
ROAD_EXIT_X = 2000.0
"""x (m) where the generator's road ends (the env's road ends at sumo_net.EXIT_X = 600 m).
LC2013 weighs a lane change against the road left ahead (keep-right needs room to drive at the
desired speed, a change for speed must pay off for lcSpeedGainRemainTime): a road that ends
180 m after the stretch suppresses both inside it. Measured: 2000 and 3000 m give the same lane
shares (docs/synthetic.md)."""
JAM_GAP_FACTOR = 1.8
"""A driver's time gap in a standing jam over its free-flow one: the "frustration effect" of Treiber and
Helbing (2003, Phys. Rev. E 68, 046119), who couple the IDM's time gap to a subjective level of service
lam in [0, 1] as T = T0 (f + (1 - f) lam), with f = 1.8 in their simulations; single-vehicle data show
the larger gaps in congested traffic. It sets the speed of stop-and-go waves: with HighD's free-flow
gaps (tau about 0.8 s) alone they move upstream at about 25 km/h, with it at the published ~15."""
MEMORY_SPEED = 80.0 / 3.6
"""Speed (m/s) from which a driver's level of service is 1 (its free-flow, HighD-calibrated gap);
below it lam's target is speed / MEMORY_SPEED (our choice: Treiber and Helbing use speed / desired
speed, which would lengthen the calibrated gaps of drivers following slower leaders in free flow)."""
MEMORY_TIME = 60.0
"""Relaxation time (s) of the level of service towards its target (ours; Treiber and Helbing: a few
minutes, which a driver crossing the 1.4 km of queue before the stretch would not complete)."""
MEMORY_EVERY = 1.0
"""How often (s of simulated time) the level of service and the time gaps are updated."""
MEMORY_FROM_ENTRY = True
"""A driver enters with the level of service of its entry speed (its target), not with 1: the simulated road
starts inside the queue (Condition.entry_offset), whose upstream part a real driver has already crossed.
Entering at 1, drivers relaxed for only the ~60 s between the entry and the stretch and kept short, free-flow
gaps in the waves (measured: docs/synthetic.md)."""


@dataclass(frozen=True)
class Condition:
    """A traffic condition: the demand and the road downstream of the stretch; the drivers are the same."""

    name: str
    flow_range: tuple[float, float]
    """Demand per lane (veh/h) from the lightest (level 0) to the heaviest recording (level 1), level uniform."""
    max_lane_flow: float
    """Demand cap per lane and carriageway (veh/h/lane)."""
    bottleneck: sumo_net.Bottleneck | None = None
    """A narrower, slower section downstream of the stretch, outside the view; None: an open road."""
    warmup: float = WARMUP
    """Simulated time before frame 1 (s)."""
    depart_pos: str | None = None
    """SUMO ``departPos`` for every vehicle; None: a point drawn in the first ENTRY_SPREAD m."""
    entry_offset: float = 0.0
    """Added to every vehicle's entry point (m along the road): vehicles enter in [offset, offset + ENTRY_SPREAD]
    from the road's start. A queue that reaches the entry holds the vehicles waiting there outside the simulation,
    so a later entry keeps SUMO's jam (the cost of making a congested recording) short."""
    depart_speed: str = "max"
    """SUMO ``departSpeed`` of every vehicle. "max" (the highest safe speed) drops a fifth to a third of a
    dense demand at the entry, where a vehicle put into a moving stream at its own speed finds no gap (max-depart-
    delay 30 s); "avg" (the lane's mean speed) lets it merge: measured on dense recording 1 (2,305 veh/h/lane
    demand), 620 of 886 vehicles inserted and 1,520 veh/h/lane sustained for 5 min through the stretch with
    "max", 701 and 1,860 with "avg" (docs/synthetic.md)."""
    memory: bool = False
    """Drivers lengthen their time gap in slow traffic (JAM_GAP_FACTOR, MEMORY_SPEED, MEMORY_TIME). Off for
    the default, whose recordings stay byte-identical to those the published grid was trained on."""

    def __post_init__(self) -> None:
        lo, hi = self.flow_range
        if not 0 < lo <= hi or not self.max_lane_flow > 0 or not self.warmup >= 0 or not self.entry_offset >= 0:
            raise ValueError(f"synth: condition {self.name!r}: need 0 < flow_range[0] <= [1], max_lane_flow > 0, warmup >= 0, entry_offset >= 0")


CONDITIONS: dict[str, Condition] = {
    "default": Condition("default", FLOW_RANGE, MAX_LANE_FLOW),
    "dense": Condition("dense", (2000.0, 2600.0), 2600.0, depart_speed="avg", memory=True),
    "congested": Condition(
        "congested",
        (1500.0, 1900.0),
        1900.0,
        bottleneck=sumo_net.Bottleneck(start_x=900.0, through_lanes=2, speed=80 / 3.6, end_x=1400.0),
        warmup=WARMUP,
        entry_offset=300.0,
        memory=True,
    ),
}
"""The shipped conditions (``highd2sumo synth --condition``); docs/synthetic.md gives their sources."""


def get_condition(name: str | Condition) -> Condition:
    """The condition called ``name`` (one of CONDITIONS), or ``name`` itself."""
    if isinstance(name, Condition):
        return name
    if name not in CONDITIONS:
        raise ValueError(f"synth: unknown condition {name!r}; known: {', '.join(CONDITIONS)}")
    return CONDITIONS[name]


_WEEKDAYS = ("Mon", "Tue", "Wed", "Thu", "Fri", "Sat", "Sun")


@dataclass(frozen=True)
class Carriageway:
    """Traffic on one carriageway of one recording."""

    direction: int
    """HighD drivingDirection: 1 upper (drives -x), 2 lower (drives +x)."""
    flow: float
    """Demand entering upstream (veh/h, all lanes)."""
    truck_share: float
    """Share of trucks in the demand (0-1)."""
    lc_duration: float
    """Median time a car's lane change takes on this carriageway (s); per vehicle it varies."""
    sumo_seed: int
    """SUMO ``--seed``."""


@dataclass(frozen=True)
class RecordingPlan:
    """Everything drawn for one recording before simulating it."""

    recording: int
    lanes: int
    """Lanes per carriageway (2 or 3)."""
    minutes: float
    """Recorded time (min)."""
    stretch_length: float
    """Observed stretch length L (m); x in [0, L]."""
    upper_markings: tuple[float, ...]
    """y of the upper carriageway's lane markings, top to bottom (m)."""
    lower_markings: tuple[float, ...]
    """y of the lower carriageway's lane markings, top to bottom (m)."""
    speed_limit: float
    """Speed limit (m/s), -1 for none."""
    location_id: int
    month: str
    """"MM.YYYY", as HighD writes it (recorded 2017-2018)."""
    week_day: str
    start_time: str
    carriageways: tuple[Carriageway, Carriageway]
    """Direction 1, then direction 2."""
    seed: int
    """numpy seed of this recording (master seed + recording)."""
    condition: Condition = CONDITIONS["default"]
    """The demand range and the road downstream."""

    def __post_init__(self) -> None:
        if self.lanes not in sumo_net.LANE_COUNTS:
            raise ValueError(f"synth: lanes must be one of {sumo_net.LANE_COUNTS}, got {self.lanes}")
        if not self.minutes > 0:
            raise ValueError(f"synth: minutes must be > 0, got {self.minutes}")
        for name in ("upper_markings", "lower_markings"):
            marks = getattr(self, name)
            if len(marks) != self.lanes + 1 or any(b <= a for a, b in zip(marks, marks[1:], strict=False)):
                raise ValueError(f"synth: {name} must be {self.lanes + 1} increasing values, got {marks}")
        if not self.upper_markings[-1] < self.lower_markings[0]:
            raise ValueError("synth: the upper carriageway must lie above the lower one")
        if not 100.0 <= self.stretch_length <= sumo_net.EXIT_X - 50.0:
            raise ValueError(f"synth: stretch_length must be in [100, {sumo_net.EXIT_X - 50.0}] m")


def _month(m: int) -> str:
    """HighD's "MM.YYYY" for month m of its recording period (Sep 2017 - Aug 2018)."""
    return f"{m:02d}.{2017 if m >= 9 else 2018}"


def plan_recording(
    recording: int, minutes: float, seed: int, lanes: int = 3, condition: str | Condition = "default"
) -> RecordingPlan:
    """Draw the recording's road, demand and calendar from ``seed + recording``.

    The draws are the same for every condition; only the demand they scale differs."""
    cond = get_condition(condition)
    if lanes not in sumo_net.LANE_COUNTS:
        raise ValueError(f"synth: lanes must be one of {sumo_net.LANE_COUNTS}, got {lanes}")
    if not minutes > 0:
        raise ValueError(f"synth: minutes must be > 0, got {minutes}")
    if seed < 0:
        raise ValueError(f"synth: seed must be >= 0, got {seed}")
    rng = np.random.default_rng(seed + recording)
    location = int(rng.integers(1, 7))
    # markings: HighD-like positions (upper ~8.5-19.9 m, lower ~24.0-35.4 m for 3 lanes)
    lane_w = rng.uniform(MIN_LANE_WIDTH, 3.95)
    top = rng.uniform(8.2, 8.8)
    median = rng.uniform(3.6, 4.6)
    upper = top + lane_w * np.arange(lanes + 1) + rng.normal(0, 0.04, lanes + 1)
    lower = upper[-1] + median + lane_w * np.arange(lanes + 1) + rng.normal(0, 0.04, lanes + 1)
    level = rng.uniform()  # 0 free flow .. 1 dense
    per_lane = cond.flow_range[0] + (cond.flow_range[1] - cond.flow_range[0]) * level  # veh/h/lane
    split = rng.uniform(0.85, 1.15)
    truck_share = rng.uniform(0.08, 0.30)
    speed_limit = float(rng.choice([-1.0, -1.0, 120 / 3.6, 130 / 3.6]))
    hour, minute = int(rng.integers(7, 19)), int(rng.integers(0, 60))
    cws = tuple(
        Carriageway(
            direction=d,
            flow=min(per_lane * (split if d == 1 else 2.0 - split), cond.max_lane_flow) * lanes,
            truck_share=float(np.clip(truck_share + rng.normal(0, 0.03), 0.03, 0.4)),
            lc_duration=round(float(rng.uniform(4.5, 5.5)), 2),
            sumo_seed=int((seed + recording) * 2 + d) % (2**31 - 1),
        )
        for d in (1, 2)
    )
    return RecordingPlan(
        recording=recording,
        lanes=lanes,
        minutes=float(minutes),
        stretch_length=round(float(rng.uniform(405.0, 425.0)), 2),
        upper_markings=tuple(np.round(upper, 2).tolist()),
        lower_markings=tuple(np.round(lower, 2).tolist()),
        speed_limit=round(speed_limit, 2),
        location_id=location,
        month=_month(int(rng.integers(1, 13))),
        week_day=_WEEKDAYS[int(rng.integers(0, 5))],
        start_time=f"{hour:02d}:{minute:02d}",
        carriageways=cws,  # type: ignore[arg-type]
        seed=seed + recording,
        condition=cond,
    )


# --------------------------------------------------------------------------- demand


def _demand(rng: np.random.Generator, cw: Carriageway, speed_limit: float, lanes: int, seconds: float,
            entry_offset: float = 0.0):
    """Vehicles entering upstream: Poisson arrivals with per-vehicle size and driver."""
    n_max = int(cw.flow / 3600.0 * seconds * 1.5) + 20
    gaps = rng.exponential(3600.0 / cw.flow, n_max)
    depart = np.cumsum(gaps)
    depart = depart[depart < seconds]
    n = len(depart)
    truck = rng.random(n) < cw.truck_share
    # sizes (m): HighD cars ~4.0-5.2 x 1.8-2.1, trucks mostly semi-trailers ~16-18 x 2.5
    length = np.where(
        truck,
        np.where(rng.random(n) < 0.75, rng.normal(16.3, 1.0, n), rng.normal(10.5, 1.8, n)),
        rng.normal(4.55, 0.42, n),
    )
    length = np.where(truck, np.clip(length, 7.0, 18.75), np.clip(length, 3.4, 6.2))
    width = np.where(
        truck, np.clip(rng.normal(2.5, 0.04, n), 2.35, 2.6), np.clip(rng.normal(1.92, 0.09, n), 1.6, 2.25)
    )
    # desired speeds (m/s): trucks ~85-90 km/h, cars ~130 km/h free (or around the limit)
    if speed_limit > 0:
        car_v = rng.normal(speed_limit * CAR_SPEED_LIMITED[0], CAR_SPEED_LIMITED[1] * speed_limit, n)
    else:
        car_v = rng.normal(*CAR_SPEED_FREE, n)
    v0 = np.where(truck, np.clip(rng.normal(25.0, 1.0, n), 22.2, 27.8), np.clip(car_v, 24.0, 55.0))
    # desired time headway: log-normal per driver (a few tailgaters below 0.5 s)
    tau = np.where(
        truck,
        np.clip(TRUCK_TAU[0] * np.exp(rng.normal(0.0, TRUCK_TAU[1], n)), TRUCK_TAU[2], 3.0),
        np.clip(CAR_TAU[0] * np.exp(rng.normal(0.0, CAR_TAU[1], n)), CAR_TAU[2], 3.0),
    )
    accel = np.where(truck, rng.uniform(0.5, 1.0, n), rng.uniform(1.4, 2.6, n))
    decel = np.where(truck, rng.uniform(2.5, 3.5, n), rng.uniform(3.0, 4.5, n))
    speed_gain = np.where(truck, rng.uniform(0.1, 0.6, n), rng.uniform(*CAR_SPEED_GAIN, n))
    assertive = np.where(truck, 1.0, rng.uniform(*CAR_ASSERTIVE, n))
    keep_right = np.where(truck, rng.uniform(2.0, 4.0, n), rng.uniform(*CAR_KEEP_RIGHT, n))
    optional = {}
    if CAR_KEEP_RIGHT_ACCEPTANCE is not None or TRUCK_KEEP_RIGHT_ACCEPTANCE is not None:
        # -1 is SUMO's default (speed-scaled acceptance) for a class without a range
        car_v = rng.uniform(*CAR_KEEP_RIGHT_ACCEPTANCE, n) if CAR_KEEP_RIGHT_ACCEPTANCE else np.full(n, -1.0)
        trk_v = rng.uniform(*TRUCK_KEEP_RIGHT_ACCEPTANCE, n) if TRUCK_KEEP_RIGHT_ACCEPTANCE else np.full(n, -1.0)
        optional["lcKeepRightAcceptanceTime"] = (np.where(truck, trk_v, car_v), 2)
    remain = np.where(truck, rng.uniform(*TRUCK_SPEED_GAIN_REMAIN, n), rng.uniform(*CAR_SPEED_GAIN_REMAIN, n))
    optional["lcSpeedGainRemainTime"] = (remain, 1)
    for name, (car_range, truck_range) in EXTRA_LC.items():
        optional[name] = (np.where(truck, rng.uniform(*truck_range, n), rng.uniform(*car_range, n)), 3)
    # lane-change duration per vehicle: log-normal around the carriageway's median, trucks slower
    lc_time = cw.lc_duration * np.exp(rng.normal(0.0, 0.22, n)) * np.where(truck, 1.15, 1.0)
    lc_time = np.clip(lc_time, LC_DURATION_FLOOR + 0.2, 9.0)
    lane = _entry_lanes(rng, truck, lanes)
    # entry points spread over the first ENTRY_SPREAD m: one point alone cannot insert dense flow
    pos = rng.uniform(0.0, ENTRY_SPREAD, n) + entry_offset
    vtype = {
        "length": (length, 2), "width": (width, 2), "maxSpeed": (v0, 2), "accel": (accel, 2),
        "decel": (decel, 2), "tau": (tau, 2), "maxSpeedLat": (sumo_net.LANE_WIDTH / lc_time, 3),
        "lcSpeedGain": (speed_gain, 2), "lcKeepRight": (keep_right, 2), "lcAssertive": (assertive, 2),
        **optional,
    }  # fmt: skip
    return {
        "depart": depart,
        "truck": truck,
        "length": length,
        "width": width,
        "v0": v0,
        "tau": tau,
        "lane": lane,
        "pos": pos,
        "vtype": vtype,
    }


def _entry_lanes(rng: np.random.Generator, truck: np.ndarray, lanes: int) -> np.ndarray:
    """Entry lane per vehicle (0 = rightmost): trucks mostly right, cars fill the lanes evenly.

    Balancing the load per lane keeps insertion from dropping vehicles of one class.
    """
    n = len(truck)
    share = float(truck.mean()) if n else 0.0
    truck_lane = np.where(rng.random(n) < TRUCKS_ON_RIGHT, 0, 1)
    load = np.zeros(lanes)
    load[0] = share * TRUCKS_ON_RIGHT
    load[min(1, lanes - 1)] += share * (1 - TRUCKS_ON_RIGHT)
    room = np.maximum(1.0 / lanes - load, 0.02)
    car_lane = rng.choice(lanes, size=n, p=room / room.sum())
    return np.where(truck, truck_lane, car_lane)


def _routes_xml(dem: dict, edges: Sequence[str] = (sumo_net.EDGE_ID,), depart_pos: str | None = None,
                depart_speed: str = "max") -> str:
    lines = ["<routes>", f'    <route id="r" edges="{" ".join(edges)}"/>']
    attrs = [(name, values, digits) for name, (values, digits) in dem["vtype"].items()]
    for i in range(len(dem["depart"])):
        truck = bool(dem["truck"][i])
        own = " ".join(f'{name}="{values[i]:.{digits}f}"' for name, values, digits in attrs)
        lines.append(
            f'    <vType id="t{i}" vClass="{"truck" if truck else "passenger"}" carFollowModel="IDM" '
            f'delta="{IDM_DELTA:g}" minGap="2.0" speedFactor="1" emergencyDecel="7.5" {own}/>'
        )
    for i in range(len(dem["depart"])):
        lane = str(int(dem["lane"][i]))
        lines.append(
            f'    <vehicle id="{i}" type="t{i}" route="r" depart="{dem["depart"][i]:.2f}" '
            f'departLane="{lane}" departPos="{depart_pos or format(dem["pos"][i], ".1f")}" departSpeed="{depart_speed}"/>'
        )
    lines.append("</routes>\n")
    return "\n".join(lines)


# --------------------------------------------------------------------------- simulation


def road(lanes: int, folder: Path, bottleneck: sumo_net.Bottleneck | None = None) -> Path:
    """The generator's road: ``sumo_net``'s cross-section, ending at ROAD_EXIT_X, with the condition's bottleneck."""
    if ROAD_EXIT_X == sumo_net.EXIT_X and bottleneck is None:
        return sumo_net.net_path(lanes)
    return sumo_net.build(lanes, Path(folder) / f"road{lanes}.net.xml", exit_x=ROAD_EXIT_X, bottleneck=bottleneck)


class _Memory:
    """The drivers' level of service and the time gaps it sets (JAM_GAP_FACTOR), updated every MEMORY_EVERY s."""

    def __init__(self, tau: np.ndarray) -> None:
        self.tau0 = np.asarray(tau, float)
        self.level = np.ones(len(self.tau0))
        self.seen = np.zeros(len(self.tau0), bool)
        self.tau = self.tau0.copy()
        self.every = int(round(MEMORY_EVERY / STEP))

    def update(self, libsumo) -> None:
        ids = libsumo.vehicle.getIDList()
        if not ids:
            return
        idx = np.fromiter((int(i) for i in ids), np.int64, len(ids))
        speed = np.fromiter((libsumo.vehicle.getSpeed(i) for i in ids), float, len(ids))
        target = np.minimum(speed / MEMORY_SPEED, 1.0)
        self.level[idx] += (target - self.level[idx]) * min(MEMORY_EVERY / MEMORY_TIME, 1.0)
        if MEMORY_FROM_ENTRY:
            new = ~self.seen[idx]
            self.level[idx[new]] = target[new]
            self.seen[idx] = True
        tau = self.tau0[idx] * (JAM_GAP_FACTOR + (1.0 - JAM_GAP_FACTOR) * self.level[idx])
        for k in np.flatnonzero(np.abs(tau - self.tau[idx]) > 0.01):
            libsumo.vehicle.setTau(ids[k], float(tau[k]))
            self.tau[idx[k]] = tau[k]


def _simulate(
    plan: RecordingPlan, cw: Carriageway, routes: Path, net: Path, tau: np.ndarray | None = None
) -> dict[str, np.ndarray]:
    """Run one carriageway; return one row per vehicle and step near the stretch.

    ``tau``: the drivers' free-flow time gaps, when the condition has the memory effect."""
    import libsumo
    import sumo
    from libsumo import constants as tc

    binary = os.path.join(sumo.SUMO_HOME, "bin", "sumo")
    n_warm = int(round(plan.condition.warmup / STEP))
    n_rec = int(round(plan.minutes * 60.0 / STEP))
    cmd = [
        binary, "-n", str(net), "-r", str(routes),
        "--step-length", f"{STEP}", "--seed", str(cw.sumo_seed),
        "--lanechange.duration", f"{LC_DURATION_FLOOR}",
        "--no-step-log", "--no-warnings", "--duration-log.disable",
        "--collision.action", "warn", "--collision.mingap-factor", "0",
        "--time-to-teleport", "-1", "--max-depart-delay", "30",
    ]  # fmt: skip
    libsumo.start(cmd)
    try:
        centre = plan.stretch_length / 2
        libsumo.poi.add("stretch", centre, plan.lanes * sumo_net.LANE_WIDTH / 2, (0, 0, 0, 0))
        variables = [tc.VAR_POSITION, tc.VAR_SPEED, tc.VAR_ACCELERATION, tc.VAR_ANGLE]
        libsumo.poi.subscribeContext("stretch", tc.CMD_GET_VEHICLE_VARIABLE, centre + 45.0, variables)
        memory = _Memory(tau) if tau is not None and plan.condition.memory else None

        def step(k: int) -> None:
            libsumo.simulation.step()
            if memory is not None and k % memory.every == 0:
                memory.update(libsumo)

        for k in range(n_warm):
            step(k)
        frame, vid, px, py, v, a, ang = [], [], [], [], [], [], []
        for k in range(1, n_rec + 1):
            step(n_warm + k)
            res = libsumo.poi.getContextSubscriptionResults("stretch")
            for key, d in res.items():
                p = d[tc.VAR_POSITION]
                frame.append(k)
                vid.append(key)
                px.append(p[0])
                py.append(p[1])
                v.append(d[tc.VAR_SPEED])
                a.append(d[tc.VAR_ACCELERATION])
                ang.append(d[tc.VAR_ANGLE])
    finally:
        libsumo.close()
    return {
        "frame": np.asarray(frame, np.int64),
        "vid": np.asarray(vid, dtype=np.int64) if vid else np.zeros(0, np.int64),
        "x_front": np.asarray(px, float),
        "y_front": np.asarray(py, float),
        "speed": np.asarray(v, float),
        "accel": np.asarray(a, float),
        "angle": np.asarray(ang, float),
    }


def _moving_average(values: np.ndarray, starts: np.ndarray, half: int) -> np.ndarray:
    """Centred moving average over 2 * half + 1 rows, windows cut at segment starts/ends."""
    n = len(values)
    if n == 0 or half <= 0:
        return values
    idx = np.arange(n)
    seg_start = np.maximum.accumulate(np.where(starts, idx, 0))
    ends = np.append(starts[1:], True)
    seg_end = np.minimum.accumulate(np.where(ends, idx, n - 1)[::-1])[::-1]
    lo = np.maximum(idx - half, seg_start)
    hi = np.minimum(idx + half, seg_end)
    csum = np.concatenate([[0.0], np.cumsum(values)])
    return (csum[hi + 1] - csum[lo]) / (hi - lo + 1)


def _drift(y: np.ndarray, frame: np.ndarray, vid: np.ndarray, starts: np.ndarray, amp, lead) -> np.ndarray:
    """Lateral offset (m) of the pre-change drift, per row (rows sorted by vehicle, then frame).

    SUMO's lateral move of a lane change is a run of rows with a changing lateral
    position. A drifting driver (``amp[vid] > 0``) moves towards the line it is about
    to cross during the ``lead[vid]`` s before the move (a half-cosine from 0 to
    ``amp``) and gives the offset back linearly during the move, so it ends centred
    in its new lane.
    """
    n = len(y)
    out = np.zeros(n)
    if n < 2:
        return out
    dy = np.zeros(n)
    dy[1:] = np.where(starts[1:], 0.0, y[1:] - y[:-1])
    moving = np.abs(dy) > 1e-5
    # a run of moving rows: its first and last row and its sign
    run_start = moving & ~np.append(False, moving[:-1] & ~starts[1:])
    run_end = moving & ~np.append(moving[1:] & ~starts[1:], False)
    if not run_start.any():
        return out
    s_idx, e_idx = np.flatnonzero(run_start), np.flatnonzero(run_end)
    sign = np.sign(y[e_idx] - y[s_idx - 1])  # s_idx >= 1: a run starts after a still row
    idx = np.arange(n)
    # before each run: rows of the same vehicle within the lead time
    run_of_next = np.searchsorted(s_idx, idx, side="left")  # first run starting at or after the row
    has = run_of_next < len(s_idx)
    nxt = np.where(has, run_of_next, 0)
    same = has & (vid[s_idx[nxt]] == vid) & ~moving
    tu = (frame[s_idx[nxt]] - frame) * STEP
    a, lt = amp[vid], lead[vid]
    pre = same & (tu > 0) & (tu <= lt)
    ramp = 0.5 * (1.0 - np.cos(np.pi * np.clip(1.0 - tu / np.maximum(lt, 1e-9), 0.0, 1.0)))
    out = np.where(pre, sign[nxt] * a * ramp, 0.0)
    # during each run: give the offset back
    run_id = np.cumsum(run_start) - 1
    inside = moving & (run_id >= 0)
    rid = np.clip(run_id, 0, len(s_idx) - 1)
    progress = (idx - s_idx[rid] + 1) / (e_idx[rid] - s_idx[rid] + 1)
    out = np.where(inside, sign[rid] * a * (1.0 - progress), out)
    return out


def _to_image_frame(plan: RecordingPlan, cw: Carriageway, sim: dict, dem: dict, rng) -> pd.DataFrame:
    """Rows of vehicles whose body is inside the stretch, in HighD's image frame."""
    order = np.lexsort((sim["frame"], sim["vid"]))
    sim = {k: v[order] for k, v in sim.items()}
    vid = sim["vid"]
    length = dem["length"][vid]
    width = dem["width"][vid]
    heading = np.radians(90.0 - sim["angle"])  # 0 = +x, > 0 turning left (+y road)
    xc = sim["x_front"] - 0.5 * length * np.cos(heading)
    yc = sim["y_front"] - 0.5 * length * np.sin(heading)
    starts = np.ones(len(vid), bool)
    starts[1:] = (vid[1:] != vid[:-1]) | (sim["frame"][1:] != sim["frame"][:-1] + 1)
    # per-driver lateral behaviour: a small wander around the lane centre (HighD vehicles
    # do not drive on a line) and, for a share of drivers, a drift towards the line
    # before the lateral move of a lane change
    n_veh = len(dem["depart"])
    offset = np.clip(rng.normal(0.0, 0.12, n_veh), -0.3, 0.3)
    amp = rng.uniform(0.0, 0.12, n_veh)
    period = rng.uniform(8.0, 25.0, n_veh)
    phase = rng.uniform(0.0, 2 * np.pi, n_veh)
    drifts = rng.random(n_veh) < np.where(dem["truck"], DRIFT_SHARE_TRUCK, DRIFT_SHARE_CAR)
    # the drift keeps the box DRIFT_MARGIN inside its lane (with its wander), so it never
    # reaches a vehicle alongside in the next lane
    room = (MIN_LANE_WIDTH - dem["width"]) / 2 - DRIFT_MARGIN - np.abs(offset) - amp
    drift_amp = np.where(
        drifts, np.clip(rng.uniform(*DRIFT_AMPLITUDE, n_veh), 0.0, np.maximum(room, 0.0)), 0.0
    )
    drift_time = rng.uniform(*DRIFT_LEAD_TIME, n_veh)
    yc = yc + _drift(yc, sim["frame"], vid, starts, drift_amp, drift_time)
    yc = _moving_average(yc, starts, int(round(LC_SMOOTHING / STEP / 2)))
    L = plan.stretch_length
    inside = (xc - length / 2 >= 0.0) & (xc + length / 2 <= L)
    keep = np.flatnonzero(inside)
    vid, length, width, xc, yc = vid[keep], length[keep], width[keep], xc[keep], yc[keep]
    frame = sim["frame"][keep]
    speed, accel = sim["speed"][keep], sim["accel"][keep]

    t = frame * STEP
    yc = yc + offset[vid] + amp[vid] * np.sin(2 * np.pi * t / period[vid] + phase[vid])

    # road lateral (0 = right edge, lane boundaries k * LANE_WIDTH) -> image y
    bounds = sumo_net.LANE_WIDTH * np.arange(plan.lanes + 1)
    if cw.direction == 2:
        marks = np.asarray(plan.lower_markings)[::-1]  # right edge is the bottom line
        y_img = np.interp(yc, bounds, marks)
        x_left = xc - length / 2
        sign = 1.0
    else:
        marks = np.asarray(plan.upper_markings)  # right edge is the top line
        y_img = np.interp(yc, bounds, marks)
        x_left = L - (xc + length / 2)
        sign = -1.0
    # top edge as written (2 decimals); a centre exactly on a marking would make laneId
    # depend on the reader's boundary convention, so such frames move 1 cm onwards
    y_top = np.round(y_img - width / 2, writer.DECIMALS)
    centre = y_top + np.round(width, writer.DECIMALS) / 2
    on_line = np.abs(centre[:, None] - np.asarray(marks)[None, :]).min(axis=1) < 0.006
    y_top = np.where(on_line, y_top + 0.01, y_top)
    out = pd.DataFrame(
        {
            "frame": frame,
            "vid": vid,
            "x": x_left,
            "y": y_top,
            "width": length,
            "height": width,
            "xVelocity": sign * speed,
            "xAcceleration": sign * accel,
            "yc": y_img,
            "drivingDirection": cw.direction,
        }
    )
    out = out.sort_values(["vid", "frame"], kind="stable").reset_index(drop=True)
    starts = np.ones(len(out), bool)
    starts[1:] = out["vid"].to_numpy()[1:] != out["vid"].to_numpy()[:-1]
    out["yVelocity"] = writer.segment_gradient(out["yc"].to_numpy(), starts, STEP)
    out["yAcceleration"] = writer.segment_gradient(out["yVelocity"].to_numpy(), starts, STEP)
    out["truck"] = dem["truck"][out["vid"].to_numpy()]
    return out.drop(columns="yc")


def simulate_recording(plan: RecordingPlan, progress: tqdm | None = None):
    """Simulate both carriageways of ``plan``; return (tracks, tracksMeta, recordingMeta)."""
    rng = np.random.default_rng(plan.seed)
    seconds = plan.condition.warmup + plan.minutes * 60.0
    parts = []
    bottleneck = plan.condition.bottleneck
    with tempfile.TemporaryDirectory(prefix="highd2sumo-synth-") as tmp:
        net = road(plan.lanes, Path(tmp), bottleneck)
        for cw in plan.carriageways:
            dem = _demand(rng, cw, plan.speed_limit, plan.lanes, seconds, plan.condition.entry_offset)
            routes = Path(tmp) / f"d{cw.direction}.rou.xml"
            routes.write_text(_routes_xml(dem, sumo_net.route_edges(bottleneck), plan.condition.depart_pos,
                                          plan.condition.depart_speed))
            sim = _simulate(plan, cw, routes, net, dem["tau"])
            parts.append(_to_image_frame(plan, cw, sim, dem, rng))
            if progress is not None:
                progress.update(1)
    kin = pd.concat(parts, ignore_index=True)
    if kin.empty:
        raise RuntimeError(f"synth: recording {plan.recording:02d}: no vehicle reached the stretch")
    # HighD ids: ascending in order of appearance (then direction, then position)
    first = kin.groupby(["drivingDirection", "vid"], sort=True).agg(f0=("frame", "min"), x0=("x", "first"))
    first = first.reset_index().sort_values(["f0", "drivingDirection", "x0", "vid"], kind="stable")
    first["id"] = np.arange(1, len(first) + 1)
    kin = kin.merge(first[["drivingDirection", "vid", "id"]], on=["drivingDirection", "vid"], how="left")
    tracks = writer.derive_tracks(kin, plan.upper_markings, plan.lower_markings, plan.stretch_length)
    per_id = kin.groupby("id", sort=True).agg(truck=("truck", "first"), d=("drivingDirection", "first"))
    classes = {int(i): ("Truck" if t else "Car") for i, t in zip(per_id.index, per_id["truck"], strict=True)}
    directions = {int(i): int(d) for i, d in zip(per_id.index, per_id["d"], strict=True)}
    meta = writer.tracks_meta(tracks, classes, directions)
    rec = writer.recording_meta(
        plan.recording,
        meta,
        plan.upper_markings,
        plan.lower_markings,
        duration=plan.minutes * 60.0,
        location_id=plan.location_id,
        speed_limit=plan.speed_limit,
        month=plan.month,
        week_day=plan.week_day,
        start_time=plan.start_time,
    )
    return tracks, meta, rec


def generate(
    out_root: Path | str,
    recordings: int | Sequence[int],
    minutes: float,
    seed: int,
    force: bool = False,
    lanes: int = 3,
    condition: str | Condition = "default",
) -> list[int]:
    """Write synthetic recordings under ``out_root/data``; return the recording numbers written.

    ``recordings``: a count N (recordings 1..N) or explicit numbers. Existing
    recordings raise FileExistsError unless ``force``; the check happens before any
    simulation, so nothing is written when one exists.
    """
    out_root = Path(out_root)
    numbers = list(range(1, recordings + 1)) if isinstance(recordings, int) else [int(r) for r in recordings]
    if not numbers or any(r < 1 or r > 99 for r in numbers):
        raise ValueError(f"synth: recordings must be numbers in 1..99, got {numbers}")
    if not force:
        for r in numbers:
            for p in schema.recording_files(out_root, r).values():
                if p.exists():
                    raise FileExistsError(f"{p} exists; pass --force to overwrite recording {r:02d}")
    plans = [plan_recording(r, minutes, seed, lanes, condition) for r in numbers]
    with tqdm(total=2 * len(plans), desc="synth", unit="carriageway", leave=False) as bar:
        for plan in plans:
            bar.set_postfix(recording=f"{plan.recording:02d}")
            tracks, meta, rec = simulate_recording(plan, bar)

            def picture(path: Path, plan: RecordingPlan = plan) -> None:
                draw_highway(path, plan.stretch_length, plan.upper_markings, plan.lower_markings)

            writer.write_recording(out_root, plan.recording, tracks, meta, rec, picture, force=force)
    return numbers


def overlapping_pairs(tracks: pd.DataFrame, tolerance: float = 0.0) -> int:
    """Number of (frame, vehicle pair) whose bounding boxes overlap by more than ``tolerance`` m."""
    t = tracks
    order = np.lexsort((t["x"].to_numpy(), t["frame"].to_numpy()))
    f = t["frame"].to_numpy()[order]
    x0 = t["x"].to_numpy()[order]
    x1 = x0 + t["width"].to_numpy()[order]
    y0 = t["y"].to_numpy()[order]
    y1 = y0 + t["height"].to_numpy()[order]
    n = len(f)
    count = 0
    shift = 1
    while shift < n:
        a, b = slice(0, n - shift), slice(shift, n)
        same = f[a] == f[b]
        x_hit = same & (x0[b] < x1[a] - tolerance)
        if not x_hit.any():
            break
        y_hit = (np.minimum(y1[a], y1[b]) - np.maximum(y0[a], y0[b])) > tolerance
        count += int((x_hit & y_hit).sum())
        shift += 1
    return count


def run(args) -> int:
    """``highd2sumo synth --out DIR --recordings N --minutes M --seed S [--force]``."""
    import time

    t0 = time.perf_counter()
    try:
        written = generate(
            args.out,
            args.recordings,
            args.minutes,
            args.seed,
            force=args.force,
            lanes=getattr(args, "lanes", 3),
            condition=getattr(args, "condition", "default"),
        )
    except ValueError as exc:  # bad numbers on the command line
        print(f"highd2sumo synth: error: {exc}", file=sys.stderr)
        return 2
    dt = time.perf_counter() - t0
    data = Path(args.out) / "data"
    print(
        f"highd2sumo synth: wrote {len(written)} {getattr(args, 'condition', 'default')} recordings "
        f"({args.minutes:g} min each, seed {args.seed}) "
        f"to {data} in {dt:.1f} s"
    )
    return 0


__all__ = ["generate", "run", "plan_recording", "Condition", "CONDITIONS", "get_condition", "simulate_recording", "overlapping_pairs", "RecordingPlan"]

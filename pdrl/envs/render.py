"""Top-down pictures of an episode (numpy, via pdrl.predictor.raster) and ``pdrl render`` (GIF via Pillow).

The picture shows the observed stretch: lanes and markings, the goal line, the traffic (grey,
trucks darker), the ego (red) and its six neighbours coloured by their intention when the env
knows it (green lane keep, blue left change, orange right change; mixed by the probabilities),
yellow otherwise.

    pdrl render --recording 1 --out episode.gif [--policy mobil|keep|random] [--traffic reactive]
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, TypedDict

import numpy as np
from numpy.typing import NDArray

from pdrl.envs.config import STATE_MODES, TRAFFIC_MODES
from pdrl.envs.rules import RULES, make_policy
from pdrl.predictor import raster
from sumo_net import LANE_WIDTH

if TYPE_CHECKING:
    from pdrl.sim.scenario import Scenario
    from pdrl.sim.world import World

PX_X, PX_Y = 2.0, 6.0
"""Pixels per metre along and across the road."""
MARGIN_X, MARGIN_Y = 10.0, 1.5
BACKGROUND = np.array([40, 110, 40], np.uint8)
ROAD = np.array([70, 70, 75], np.uint8)
MARKING = np.array([230, 230, 230], np.uint8)
CAR, TRUCK = np.array([175, 175, 175], np.uint8), np.array([120, 120, 150], np.uint8)
EGO = np.array([230, 30, 30], np.uint8)
NEIGHBOUR = np.array([240, 210, 40], np.uint8)
INTENT = np.array([[40, 200, 80], [250, 140, 20], [40, 120, 250]], np.float64)
"""Colours of P_LK, P_RLC, P_LLC."""


class DrawableEnv(Protocol):
    """What :func:`draw` reads of the env (pdrl.envs.highway.HighwayEnv; not imported: it imports this module)."""

    scn: Scenario
    x_goal: float
    with_intentions: bool

    def live_world(self) -> World: ...

    def neighbour_ids(self) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]: ...


class _Frame(TypedDict):
    """The picture's frame, as pdrl.predictor.raster's keyword arguments."""

    x0: float
    y0: float
    px_per_m_x: float
    px_per_m_y: float
    shape: tuple[int, int]


def draw(env: DrawableEnv) -> NDArray[np.uint8]:
    """(rows, cols, 3) uint8 picture of the env's current state."""
    w, scn = env.live_world(), env.scn
    lanes = w.lanes
    x0 = scn.stretch[0] - MARGIN_X
    span = (scn.stretch[1] - scn.stretch[0]) + 2 * MARGIN_X
    y0 = lanes * LANE_WIDTH + MARGIN_Y
    shape = (int(round((lanes * LANE_WIDTH + 2 * MARGIN_Y) * PX_Y)), int(round(span * PX_X)))
    kw: _Frame = {"x0": x0, "y0": y0, "px_per_m_x": PX_X, "px_per_m_y": PX_Y, "shape": shape}
    img = np.empty((*shape, 3), np.uint8)
    img[:] = BACKGROUND
    road = raster.rasterize_boxes(x0 + span / 2, lanes * LANE_WIDTH / 2, span, lanes * LANE_WIDTH, **kw) > 0
    img[road] = ROAD
    img[raster.lane_markings(lanes, **kw) > 0] = MARKING
    goal = raster.rasterize_boxes(env.x_goal, lanes * LANE_WIDTH / 2, 1.0, lanes * LANE_WIDTH, **kw) > 0
    img[goal] = MARKING
    if len(w.o_x):
        cx = raster.box_centre_x(w.o_x, w.o_len)
        kind = np.where(scn.is_car[w.o_vidx], 1.0, 2.0)
        veh = raster.rasterize_boxes(cx, w.o_y, w.o_len, w.o_w, values=kind, **kw)
        img[veh == 1] = CAR
        img[veh == 2] = TRUCK
        idx, _, _ = env.neighbour_ids()
        feats = getattr(env, "last_features", None) if env.with_intentions else None
        for k in np.flatnonzero(idx >= 0):
            j = idx[k]
            m = raster.rasterize_boxes(cx[j], w.o_y[j], w.o_len[j], w.o_w[j], **kw) > 0
            col = NEIGHBOUR if feats is None else np.clip(feats[k, :3] @ INTENT, 0, 255).astype(np.uint8)
            img[m] = col
    ego = raster.rasterize_boxes(w.x - 0.5 * w.ego_len, w.y, w.ego_len, w.ego_w, **kw) > 0
    img[ego] = EGO
    return img


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="pdrl render", description="Write one episode to a GIF.")
    ap.add_argument("--recording", type=int, required=True, help="HighD recording number")
    ap.add_argument("--out", type=Path, required=True, help="output .gif")
    ap.add_argument("--scenario", default="synthetic", help="scenario config name or TOML path")
    ap.add_argument("--scenario-dir", default=None, help="converted scenario folder (overrides the config's)")
    ap.add_argument("--direction", type=int, choices=(1, 2), default=None)
    ap.add_argument("--ego-id", type=int, default=None)
    ap.add_argument("--policy", choices=[*RULES, *(a for r in RULES.values() for a in r.aliases)], default="mobil")
    ap.add_argument("--traffic", choices=TRAFFIC_MODES, default="replay")
    ap.add_argument("--state", choices=STATE_MODES, default="base")
    ap.add_argument("--predictor-checkpoint", default=None)
    ap.add_argument("--decision-period", type=float, default=0.2, help="s; one GIF frame per decision")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scale", type=int, default=2, help="integer upscaling of the picture")
    args = ap.parse_args(argv)
    if args.out.suffix.lower() != ".gif":
        ap.error("--out must end in .gif")

    import gymnasium as gym
    from PIL import Image

    import pdrl  # noqa: F401

    env = gym.make("pdrl/Highway-v0", render_mode="rgb_array", scenario=args.scenario,
                   scenario_dir=args.scenario_dir, recordings=[args.recording], traffic=args.traffic,
                   state=args.state, predictor_checkpoint=args.predictor_checkpoint,
                   decision_period=args.decision_period, seed=args.seed).unwrapped
    options = {}
    if args.direction is not None:
        options["scenario"] = f"{args.recording:02d}-d{args.direction}"
    if args.ego_id is not None:
        options["ego_id"] = args.ego_id
    policy = make_policy(args.policy, seed=args.seed)
    obs, info = env.reset(seed=args.seed, options=options)
    frames = [env.render()]
    while True:
        obs, r, term, trunc, info = env.step(policy.act(env))
        frames.append(env.render())
        if term or trunc:
            break
    env.close()
    pics = [Image.fromarray(np.kron(f, np.ones((args.scale, args.scale, 1), np.uint8))) for f in frames]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(args.out.name + ".tmp.gif")
    pics[0].save(tmp, save_all=True, append_images=pics[1:], duration=int(args.decision_period * 1000), loop=0)
    tmp.replace(args.out)
    print(f"{args.out}: {len(frames)} frames, {info['scenario']} ego {info['ego_id']}, end {info['end']}"
          + (f" ({info['cause']}, at fault {info['at_fault']})" if info["collision"] else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

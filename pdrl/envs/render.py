"""Pictures of an episode: top-down frames in numpy (via pdrl.predictor.raster; ``pdrl render`` writes
them to a GIF with Pillow) and the sumo-gui view (``pdrl render --gui``: colours, labels, screenshots).

Both show the same things: lanes and markings, the traffic (grey, trucks darker), the ego (red) and its
six neighbours coloured by their intention when the env knows it (green lane keep, blue left change,
orange right change; mixed by the probabilities), yellow otherwise. In sumo-gui each neighbour also
carries a label (its slot, and with intentions the likeliest manoeuvre, its probability and the TTLC);
the ego's label gives its speed and the last action. Both are updated at every decision.

    pdrl render --recording 1 --out episode.gif [--policy mobil|keep|random] [--traffic reactive]
    pdrl render --gui --recording 1 --policy mobil --state ground_truth [--screenshot shot.png]

The sumo-gui run is the env with ``backend="traci", gui=True``: the libsumo training path is not
touched, the painting (~15 traci calls per decision) happens only here.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TypedDict, cast

import numpy as np
from numpy.typing import NDArray

from pdrl.envs.config import STATE_MODES, TRAFFIC_MODES
from pdrl.envs.rules import RULES, make_policy
from pdrl.predictor import raster
from pdrl.sim.geometry import SLOTS
from pdrl.sim.intention import HORIZON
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


# ---- sumo-gui ------------------------------------------------------------------------------------
GUI_VIEW = "View #0"
"""sumo-gui's one view."""
GUI_LABEL = "PARAM_TEXT"
"""The vehicle parameter sumo-gui shows as a vehicle's text (its default ``vehicleTextParam``)."""
GUI_SETTINGS = """<viewsettings>
    <scheme name="pdrl">
        <opengl antialiase="0" dither="0"/>
        <background backgroundColor="{background}" showGrid="0"/>
        <edges laneEdgeMode="0" laneShowBorders="1" showLinkDecals="0" showRails="0" hideConnectors="1">
            <colorScheme name="uniform"><entry color="{road}" name="road"/></colorScheme>
        </edges>
        <vehicles vehicleMode="0" vehicleQuality="1" vehicle_exaggeration="1" vehicle_minSize="0"
                  showBlinker="0" vehicleName_show="0"
                  vehicleText_show="1" vehicleText_size="{text_size}" vehicleText_color="white"
                  vehicleText_bgColor="0,0,0,170" vehicleText_constantSize="1" vehicleText_onlySelected="0"/>
        <legend showSizeLegend="1" showColorLegend="0" showVehicleColorLegend="0"/>
    </scheme>
</viewsettings>
"""
"""The view's scheme: the GIF's background and road colours, vehicles as boxes (the env's collision
shapes) in their own colour, each vehicle's GUI_LABEL parameter shown as text."""
MANOEUVRES = ("keep", "right", "left")
"""Names of P_LK, P_RLC, P_LLC in the labels."""
ACTION_NAMES = ("keep", "change left", "change right")
"""The env's actions 0, 1, 2 in the ego's label."""
RGBA = tuple[int, int, int, int]


def _rgba(colour: NDArray[np.uint8] | NDArray[np.float64]) -> RGBA:
    r, g, b = (int(c) for c in np.clip(np.round(colour), 0, 255))
    return r, g, b, 255


def _csv(colour: NDArray[np.uint8]) -> str:
    return ",".join(str(int(c)) for c in colour)


def gui_options(settings_dir: Path, window: tuple[int, int] = (1400, 400), delay_ms: float = 40.0,
                text_size: int = 40) -> tuple[str, ...]:
    """sumo-gui options for watching: the view scheme (written to ``settings_dir``), window size, step delay."""
    path = Path(settings_dir) / "pdrl-gui.xml"
    path.write_text(GUI_SETTINGS.format(background=_csv(BACKGROUND), road=_csv(ROAD), text_size=text_size))
    return ("--gui-settings-file", str(path), "--window-size", f"{window[0]},{window[1]}",
            "--delay", repr(float(delay_ms)))


class GuiVehicleAPI(Protocol):
    def setColor(self, vehID: str, color: RGBA) -> None: ...
    def setParameter(self, objID: str, key: str, value: str) -> None: ...
    def getIDList(self) -> tuple[str, ...]: ...
    def getTypeID(self, vehID: str) -> str: ...


class GuiTypeAPI(Protocol):
    def getColor(self, typeID: str) -> RGBA: ...


class GuiViewAPI(Protocol):
    def screenshot(self, viewID: str, filename: str, width: int = ..., height: int = ...) -> None: ...
    def trackVehicle(self, viewID: str, vehID: str) -> None: ...
    def setZoom(self, viewID: str, zoom: float) -> None: ...
    def getZoom(self, viewID: str = ...) -> float: ...
    def setBoundary(self, viewID: str, xmin: float, ymin: float, xmax: float, ymax: float) -> None: ...


class GuiPolygonAPI(Protocol):
    def add(self, polygonID: str, shape: list[tuple[float, float]], color: RGBA, fill: bool = ...,
            polygonType: str = ..., layer: int = ..., lineWidth: float = ...) -> None: ...


class GuiAPI(Protocol):
    """The part of traci (with sumo-gui) the painter calls."""

    vehicle: GuiVehicleAPI
    vehicletype: GuiTypeAPI
    gui: GuiViewAPI
    polygon: GuiPolygonAPI

    def simulationStep(self, step: float = ...) -> None: ...


def neighbour_colour(feats: NDArray[Any] | None, k: int) -> NDArray[np.uint8]:
    """Colour of neighbour slot ``k``: its intention mix, or NEIGHBOUR without intentions."""
    if feats is None:
        return NEIGHBOUR
    return np.clip(np.asarray(feats[k, :3], np.float64) @ INTENT, 0, 255).astype(np.uint8)


def neighbour_label(feats: NDArray[Any] | None, k: int) -> str:
    """Label of neighbour slot ``k``: the slot; with intentions the likeliest manoeuvre, its probability and
    the TTLC (when a change is likelier than keeping the lane or expected within the horizon)."""
    if feats is None:
        return SLOTS[k]
    p = np.asarray(feats[k, :3], np.float64)
    ttlc = float(feats[k, 3])
    m = int(np.argmax(p))
    text = f"{SLOTS[k]}\n{MANOEUVRES[m]} {p[m]:.2f}"
    if m != 0 or ttlc < HORIZON - 1e-6:
        text += f" TTLC {ttlc:.1f}s"
    return text


class GuiPainter:
    """Colours and labels of the ego and its six neighbours in sumo-gui, set at every decision; the view
    follows the ego. The neighbours of the previous decision that are no longer neighbours get their
    type's colour back and no label."""

    def __init__(self, view_width: float = 220.0, api: GuiAPI | None = None) -> None:
        self.view_width = view_width
        """Metres of road across the view."""
        self.api = api
        """The traci module; None: the env world's."""
        self._painted: set[str] = set()
        self._type_colour: dict[str, RGBA] = {}
        self._tracking = False

    def api_of(self, env: DrawableEnv) -> GuiAPI:
        return self.api if self.api is not None else cast(GuiAPI, env.live_world().api)

    def paint(self, env: DrawableEnv, action: str | None = None) -> None:
        api, w = self.api_of(env), env.live_world()
        if not self._tracking:  # the first decision of the episode
            self._mark_road(api, env)
            self._follow(api, w)
        idx, _, _ = env.neighbour_ids()
        feats = getattr(env, "last_features", None) if env.with_intentions else None
        sids = env.scn.sids
        now: dict[str, tuple[RGBA, str]] = {}
        for k in np.flatnonzero(idx >= 0).tolist():
            sid = sids[int(w.o_vidx[idx[k]])]
            now[sid] = (_rgba(neighbour_colour(feats, k)), neighbour_label(feats, k))
        present = set(api.vehicle.getIDList())
        for sid in self._painted - now.keys():
            if sid in present:  # back to its type's colour, no label
                api.vehicle.setColor(sid, self._colour_of_type(api, sid))
                api.vehicle.setParameter(sid, GUI_LABEL, "")
        for sid, (colour, label) in now.items():
            api.vehicle.setColor(sid, colour)
            api.vehicle.setParameter(sid, GUI_LABEL, label)
        self._painted = set(now)
        ego = f"ego {w.v * 3.6:.0f} km/h" + (f"\n{action}" if action else "")
        if w.contact is not None:
            ego += f"\n{w.contact.cause}"
        api.vehicle.setColor("ego", _rgba(EGO))
        api.vehicle.setParameter("ego", GUI_LABEL, ego)

    def _colour_of_type(self, api: GuiAPI, sid: str) -> RGBA:
        tid = api.vehicle.getTypeID(sid)
        if tid not in self._type_colour:
            self._type_colour[tid] = api.vehicletype.getColor(tid)
        return self._type_colour[tid]

    def _mark_road(self, api: GuiAPI, env: DrawableEnv) -> None:
        """Lane lines (dashed, 3 m in 6 m, as sumo-gui's) and the goal line, 0.3 m wide polygons: sumo-gui's
        own markings are 0.1 m wide and vanish at this zoom."""
        lanes, (x0, x1) = env.live_world().lanes, env.scn.stretch
        white, half = _rgba(MARKING), 0.15
        k = 0

        def box(xa: float, xb: float, ya: float, yb: float) -> None:
            nonlocal k
            api.polygon.add(f"pdrl_mark{k}", [(xa, ya), (xb, ya), (xb, yb), (xa, yb)], white, True, "marking", 10)
            k += 1

        for i in range(1, lanes):
            y = i * LANE_WIDTH
            for xa in np.arange(x0 - 150.0, x1 + 150.0, 6.0).tolist():
                box(xa, xa + 3.0, y - half, y + half)
        box(env.x_goal - 0.5, env.x_goal + 0.5, 0.0, lanes * LANE_WIDTH)

    def _follow(self, api: GuiAPI, w: World) -> None:
        """Zoom to ``view_width`` m around the ego, then keep it centred."""
        half = 0.5 * self.view_width
        mid = 0.5 * w.lanes * LANE_WIDTH
        api.gui.setBoundary(GUI_VIEW, w.x - half, mid - half, w.x + half, mid + half)
        zoom = api.gui.getZoom(GUI_VIEW)
        api.gui.trackVehicle(GUI_VIEW, "ego")
        api.gui.setZoom(GUI_VIEW, zoom)
        self._tracking = True

    def screenshot(self, env: DrawableEnv, path: Path, size: tuple[int, int] | None = None) -> None:
        """Ask sumo-gui for a PNG of the view (``size``: pixels, default the view's); it is written at the
        next simulation step."""
        path.parent.mkdir(parents=True, exist_ok=True)
        w, h = size if size is not None else (-1, -1)
        self.api_of(env).gui.screenshot(GUI_VIEW, str(path.resolve()), w, h)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().replace("x", ",").split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTH,HEIGHT in pixels, got {text!r}") from None
    if w < 100 or h < 100:
        raise argparse.ArgumentTypeError(f"at least 100,100 pixels, got {text!r}")
    return w, h


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="pdrl render", description="Write one episode to a GIF, or watch it in sumo-gui.")
    ap.add_argument("--recording", type=int, required=True, help="HighD recording number")
    ap.add_argument("--out", type=Path, default=None, help="output .gif (needed without --gui)")
    ap.add_argument("--scenario", default="synthetic", help="scenario config name or TOML path")
    ap.add_argument("--scenario-dir", default=None, help="converted scenario folder (overrides the config's)")
    ap.add_argument("--direction", type=int, choices=(1, 2), default=None)
    ap.add_argument("--ego-id", type=int, default=None)
    ap.add_argument("--policy", choices=[*RULES, *(a for r in RULES.values() for a in r.aliases)], default="mobil")
    ap.add_argument("--traffic", choices=TRAFFIC_MODES, default="replay")
    ap.add_argument("--state", choices=STATE_MODES, default="base")
    ap.add_argument("--predictor-checkpoint", default=None)
    ap.add_argument("--decision-period", type=float, default=0.2, help="s; one GIF frame / sumo-gui update per decision")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scale", type=int, default=2, help="integer upscaling of the GIF picture")
    ap.add_argument("--max-decisions", type=int, default=None, help="stop after this many decisions")
    g = ap.add_argument_group("sumo-gui (--gui)")
    g.add_argument("--gui", action="store_true",
                   help="play the episode in sumo-gui (traci backend; needs a display, e.g. xvfb-run)")
    g.add_argument("--delay", type=float, default=40.0,
                   help="ms of sumo-gui delay per 0.04 s step (40: about real time; 0: as fast as it draws)")
    g.add_argument("--window-size", type=_size, default=(1400, 400), metavar="W,H", help="sumo-gui window, pixels")
    g.add_argument("--view-width", type=float, default=220.0, help="metres of road across the view")
    g.add_argument("--screenshot", default=None, metavar="PATH",
                   help="PNG of the sumo-gui view at decision --screenshot-at; with {n} in PATH "
                        "(frames/{n:04d}.png) one per decision")
    g.add_argument("--screenshot-at", type=int, default=0,
                   help="decision of the single screenshot (0: the start, -1: the end)")
    g.add_argument("--hold", action="store_true", help="keep sumo-gui open at the end until Enter is pressed")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = _parser()
    args = ap.parse_args(argv)
    if args.out is None and not args.gui:
        ap.error("--out is required without --gui")
    if args.out is not None and args.out.suffix.lower() != ".gif":
        ap.error("--out must end in .gif")
    if args.screenshot is not None and not args.gui:
        ap.error("--screenshot needs --gui (it is sumo-gui's own screenshot)")
    if args.screenshot is not None and not args.screenshot.lower().endswith(".png"):
        ap.error("--screenshot must end in .png")
    if args.max_decisions is not None and args.max_decisions < 1:
        ap.error("--max-decisions must be at least 1")

    import gymnasium as gym

    import pdrl  # noqa: F401
    from pdrl.sim.session import SimulationError, get_session

    gui_kw: dict[str, Any] = {}
    painter: GuiPainter | None = None
    tmp_dir: tempfile.TemporaryDirectory[str] | None = None
    if args.gui:
        from pdrl.sim.session import sumo_binary

        try:
            sumo_binary(True)
        except FileNotFoundError as exc:
            print(f"pdrl render: {exc}", file=sys.stderr)
            return 2
        if not os.environ.get("DISPLAY") and sys.platform.startswith("linux"):
            print("pdrl render: --gui needs a display; without one run it under Xvfb: "
                  "xvfb-run -a pdrl render --gui ... (apt-get install xvfb)", file=sys.stderr)
            return 2
        tmp_dir = tempfile.TemporaryDirectory(prefix="pdrl-gui-")
        get_session("traci", True).gui_options = gui_options(Path(tmp_dir.name), args.window_size, args.delay)
        gui_kw = {"backend": "traci", "gui": True}
        painter = GuiPainter(args.view_width)
    env = gym.make("pdrl/Highway-v0", render_mode="rgb_array" if args.out is not None else None,
                   scenario=args.scenario, scenario_dir=args.scenario_dir, recordings=[args.recording],
                   traffic=args.traffic, state=args.state, predictor_checkpoint=args.predictor_checkpoint,
                   decision_period=args.decision_period, seed=args.seed, **gui_kw).unwrapped
    view = cast(DrawableEnv, env)
    options = {}
    if args.direction is not None:
        options["scenario"] = f"{args.recording:02d}-d{args.direction}"
    if args.ego_id is not None:
        options["ego_id"] = args.ego_id
    policy = make_policy(args.policy, seed=args.seed)
    shots: list[Path] = []

    def shoot(n: int, last: bool) -> None:
        if painter is None or args.screenshot is None:
            return
        if "{" in args.screenshot:
            path = Path(args.screenshot.format(n=n))
        elif n == args.screenshot_at or (last and args.screenshot_at == -1):
            path = Path(args.screenshot)
        else:
            return
        painter.screenshot(view, path)
        shots.append(path)

    frames = []
    try:
        obs, info = env.reset(seed=args.seed, options=options)
        n, action, term, trunc = 0, None, False, False
        while True:
            if args.out is not None:
                frames.append(env.render())
            done = term or trunc or (args.max_decisions is not None and n >= args.max_decisions)
            if painter is not None:
                painter.paint(view, action)
                shoot(n, done)
            if done:
                break
            a = policy.act(env)
            action = ACTION_NAMES[a]
            obs, r, term, trunc, info = env.step(a)
            n += 1
        if painter is not None:
            if shots:
                painter.api_of(view).simulationStep()  # sumo-gui writes a requested screenshot at the next step
            if args.hold:
                input("sumo-gui: press Enter to close ")
    except SimulationError as exc:
        if painter is None:
            raise
        print(f"pdrl render: sumo-gui stopped ({exc})", file=sys.stderr)
        return 1
    finally:
        env.close()
        if tmp_dir is not None:
            tmp_dir.cleanup()
    if args.out is not None:
        from PIL import Image

        pics = [Image.fromarray(np.kron(f, np.ones((args.scale, args.scale, 1), np.uint8))) for f in frames]
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_name(args.out.name + ".tmp.gif")
        pics[0].save(tmp, save_all=True, append_images=pics[1:], duration=int(args.decision_period * 1000), loop=0)
        tmp.replace(args.out)
        print(f"{args.out}: {len(frames)} frames")
    for path in dict.fromkeys(shots):
        print(f"{path}: sumo-gui screenshot")
    if args.screenshot is not None and not shots:
        print(f"pdrl render: no screenshot: the episode ended after {n} decisions, before --screenshot-at "
              f"{args.screenshot_at}", file=sys.stderr)
    print(f"{info['scenario']} ego {info['ego_id']}, {n} decisions, end {info['end']}"
          + (f" ({info['cause']}, at fault {info['at_fault']})" if info["collision"] else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

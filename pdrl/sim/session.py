"""The one SUMO session of this process (libsumo), started lazily and reused per episode.

libsumo runs one simulation per process and a second ``start`` silently replaces the
first, so the session is a process-wide singleton: every env in the process shares it.
Between episodes :meth:`Session.fresh` removes every vehicle it added and steps once (a
*soft* reset, ~0.3 ms) while the network and SUMO options stay the same; otherwise (first
start, another lane count or traffic mode, after an error) it runs ``simulation.load``
(~3-4 ms). Measured on SUMO 1.28: every ``simulation.load`` leaks ~0.8 KB (8 MB per 10,000
resets), the soft reset nothing. SUMO's clock keeps running across soft resets; callers use
the returned start time. ``backend="traci"`` runs sumo or sumo-gui as a subprocess instead
(slow; for watching an episode).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from typing import Protocol

import sumo_net


class SimulationError(RuntimeError):
    """SUMO failed; the session was closed and the next reset starts a fresh one."""


STEP_LENGTH = 0.04
SUMO_OPTIONS = (
    "--step-length", str(STEP_LENGTH),
    "--collision.action", "none",
    "--collision.mingap-factor", "0",
    "--time-to-teleport", "-1",
    "--no-step-log", "true",
    "--no-warnings", "true",
    "--duration-log.disable", "true",
)


# ---- the part of the SUMO API (libsumo or traci, both untyped) this package calls ------------------
class VehicleAPI(Protocol):
    def add(self, vehID: str, routeID: str, typeID: str = ..., depart: str | None = ..., departLane: str = ...,
            departPos: str = ..., departSpeed: str = ...) -> None: ...
    def remove(self, vehID: str) -> None: ...
    def moveToXY(self, vehID: str, edgeID: str, laneIndex: int, x: float, y: float, angle: float = ...,
                 keepRoute: int = ..., matchThreshold: float = ...) -> None: ...
    def setSpeed(self, vehID: str, speed: float) -> None: ...
    def setMaxSpeed(self, vehID: str, speed: float) -> None: ...
    def setLength(self, vehID: str, length: float) -> None: ...
    def setWidth(self, vehID: str, width: float) -> None: ...
    def setSpeedMode(self, vehID: str, speedMode: int) -> None: ...
    def setLaneChangeMode(self, vehID: str, laneChangeMode: int) -> None: ...
    def getPosition(self, vehID: str) -> tuple[float, float]: ...
    def getSpeed(self, vehID: str) -> float: ...
    def getLateralSpeed(self, vehID: str) -> float: ...


class VehicleTypeAPI(Protocol):
    def copy(self, origTypeID: str, newTypeID: str) -> None: ...
    def setColor(self, typeID: str, color: tuple[int, int, int, int]) -> None: ...
    def setSpeedFactor(self, typeID: str, factor: float) -> None: ...
    def setSpeedDeviation(self, typeID: str, deviation: float) -> None: ...
    def setImperfection(self, typeID: str, imperfection: float) -> None: ...
    def setVehicleClass(self, typeID: str, clazz: str) -> None: ...


class RouteAPI(Protocol):
    def add(self, routeID: str, edges: list[str]) -> None: ...


class SimulationAPI(Protocol):
    def getTime(self) -> float: ...
    def load(self, args: list[str]) -> None: ...
    def getDepartedIDList(self) -> tuple[str, ...]: ...
    def getArrivedIDList(self) -> tuple[str, ...]: ...


class SumoAPI(Protocol):
    """The libsumo / traci module as this package uses it."""

    vehicle: VehicleAPI
    vehicletype: VehicleTypeAPI
    route: RouteAPI
    simulation: SimulationAPI

    def simulationStep(self, step: float = ...) -> None: ...
    def close(self) -> None: ...


MoveToXY = Callable[[str, str, int, float, float, float, int, float], None]
"""vehicle.moveToXY(id, edge, lane, x, y, angle, keepRoute, matchThreshold)."""
SetSpeed = Callable[[str, float], None]
Step = Callable[[], None]
GetPosition = Callable[[str], tuple[float, float]]
GetFloat = Callable[[str], float]


def sumo_binary(gui: bool = False) -> str:
    """The pinned sumo (or sumo-gui) of the eclipse-sumo wheel; no SUMO_HOME needed."""
    import sumo  # the wheel; sets SUMO_HOME for child processes

    path = os.path.join(sumo.SUMO_HOME, "bin", "sumo-gui" if gui else "sumo")
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path} not found: install eclipse-sumo (pip install eclipse-sumo==1.28.0)")
    return path


class Session:
    """Wraps the SUMO API module (libsumo or traci) with start-once / load-per-episode."""

    def __init__(self, backend: str = "libsumo", gui: bool = False) -> None:
        self.backend = backend
        self.gui = gui
        self.api: SumoAPI | None = None
        self.owner: object | None = None
        """The env that loaded the current simulation."""
        self.key: tuple[int, tuple[str, ...]] | None = None
        """(lanes, extra options) of the loaded simulation."""
        self.added: set[str] = set()
        """Vehicles added since the last (soft) reset."""
        self.loads = 0
        self.soft_resets = 0
        self.gui_options: tuple[str, ...] = ()
        """Extra sumo-gui options at start (settings file, window size, delay); set before the first reset."""

    @property
    def running(self) -> bool:
        return self.api is not None

    def args(self, lanes: int, begin: float, seed: int, extra: tuple[str, ...] = ()) -> list[str]:
        return ["-n", str(sumo_net.net_path(lanes)), "--begin", repr(float(begin)), "--seed", str(int(seed)),
                *SUMO_OPTIONS, *extra]

    def fresh(self, lanes: int, seed: int, extra: tuple[str, ...] = (),
              owner: object = None) -> tuple[SumoAPI, float, bool]:
        """An empty simulation of the ``lanes``-lane network: (api, SUMO time now, loaded?).

        ``loaded`` is True after a ``simulation.load`` (routes and types must be defined again)."""
        key = (lanes, tuple(extra))
        if self.api is not None and self.key == key:
            api = self.api
            try:
                for vid in self.added:
                    try:
                        api.vehicle.remove(vid)
                    except Exception:  # noqa: BLE001, S110 - it already left the network
                        pass
                self.added.clear()
                api.simulationStep()
                self.owner = owner
                self.soft_resets += 1
                return api, api.simulation.getTime(), False
            except Exception:  # noqa: BLE001 - fall back to a full load
                pass
        api = self.load(lanes, 0.0, seed, extra, owner)
        self.key = key
        return api, api.simulation.getTime(), True

    def load(self, lanes: int, begin: float, seed: int, extra: tuple[str, ...] = (), owner: object = None) -> SumoAPI:
        """A fresh simulation of the ``lanes``-lane network at time ``begin``; returns the API module."""
        args = self.args(lanes, begin, seed, extra)
        api = self.api
        try:
            if api is None:
                api = self._start(args)
            else:
                api.simulation.load(args)
        except Exception as exc:  # noqa: BLE001 - anything from SUMO: restart once, then give up clearly
            self.close()
            try:
                api = self._start(args)
            except Exception as exc2:
                self.close()
                raise SimulationError(f"SUMO failed to start with {args}: {exc2} (first error: {exc})") from exc2
        self.owner = owner
        self.added.clear()
        self.key = None
        self.loads += 1
        return api

    def _start(self, args: list[str]) -> SumoAPI:
        """Start SUMO; sets and returns ``self.api``."""
        api: SumoAPI
        if self.backend == "libsumo":
            import libsumo

            libsumo.start([sumo_binary(False), *args])
            api = libsumo
        elif self.backend == "traci":
            import traci

            gui = ("--start", "--quit-on-end", *self.gui_options) if self.gui else ()
            traci.start([sumo_binary(self.gui), *args, *gui])
            api = traci
        else:
            raise ValueError(f"backend must be 'libsumo' or 'traci', got {self.backend!r}")
        self.api = api
        return api

    def close(self) -> None:
        api, self.api, self.owner, self.key = self.api, None, None, None
        self.added.clear()
        if api is not None:
            try:
                api.close()
            except Exception:  # noqa: BLE001 - closing a broken session must not raise
                pass


def raw_calls(api: SumoAPI) -> tuple[MoveToXY, SetSpeed, Step]:
    """(moveToXY, setSpeed, simulationStep) with libsumo's thin Python wrappers skipped (the hot loop
    calls them ~50 times per step); the API's own functions for traci."""
    raw = getattr(getattr(api, "libsumo", None), "_libsumo", None)
    if raw is None:
        return api.vehicle.moveToXY, api.vehicle.setSpeed, api.simulationStep
    return raw.vehicle_moveToXY, raw.vehicle_setSpeed, functools.partial(raw.simulation_step, 0.0)


def raw_getters(api: SumoAPI) -> tuple[GetPosition, GetFloat, GetFloat]:
    """(getPosition, getSpeed, getLateralSpeed) of a vehicle, libsumo's raw functions where available."""
    raw = getattr(getattr(api, "libsumo", None), "_libsumo", None)
    if raw is None:
        return api.vehicle.getPosition, api.vehicle.getSpeed, api.vehicle.getLateralSpeed
    return raw.vehicle_getPosition, raw.vehicle_getSpeed, raw.vehicle_getLateralSpeed


_SESSIONS: dict[tuple[str, bool], Session] = {}


def get_session(backend: str = "libsumo", gui: bool = False) -> Session:
    """The process-wide session for ``backend``."""
    key = (backend, gui)
    if key not in _SESSIONS:
        if backend == "traci" and any(k[0] == "traci" for k in _SESSIONS):
            raise RuntimeError("one traci session per process")
        _SESSIONS[key] = Session(backend, gui)
    return _SESSIONS[key]


def close_all() -> None:
    for s in _SESSIONS.values():
        s.close()



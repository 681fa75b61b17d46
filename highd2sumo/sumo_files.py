"""SUMO input files of a converted scenario: ``routes.rou.xml`` and ``scenario.sumocfg``.

Routes: one vType per distinct (class, length, width) -- vClass passenger or truck, the
recorded size, no randomness -- and one vehicle per track departing at its first frame,
on its recorded lane, with its front bumper at its recorded x (SUMO's position is the
front bumper: ``departPos = x - ENTRY_X``) and its recorded speed. ``insertionChecks="none"``
forces each vehicle in where it was recorded, whatever the gaps to the others.
"""

from __future__ import annotations

from pathlib import Path
from xml.etree import ElementTree as ET
from xml.sax.saxutils import quoteattr

import numpy as np

import sumo_net
from sumo_net import EDGE_ID, ENTRY_X

STEP_LENGTH = 0.04
"""SUMO step length (s): HighD's 25 Hz."""
ROUTE_ID = "highway"
MAX_SPEED = 70.0
"""vType maxSpeed (m/s), raised above the fastest departure when needed, so none is refused."""
VCLASS = {"Car": "passenger", "Truck": "truck"}


def lane_speed(lanes: int) -> float:
    """The speed limit (m/s) of the network's lanes."""
    root = ET.parse(sumo_net.net_path(lanes)).getroot()
    return min(float(lane.attrib["speed"]) for lane in root.iter("lane"))


def routes_xml(ids, classes, length, width, depart, lane, x, speed, lanes: int = 3) -> str:
    """The routes file for vehicles given as per-vehicle arrays (any order; written by departure).

    A vehicle departing faster than the lanes' speed limit gets a ``speedFactor`` just above
    its speed over the limit (SUMO refuses such a departure otherwise).
    """
    ids = np.asarray(ids)
    classes = np.asarray(classes).astype(str)
    length = np.round(np.asarray(length, dtype=np.float64), 2)
    width = np.round(np.asarray(width, dtype=np.float64), 2)
    depart = np.asarray(depart, dtype=np.float64)
    order = np.lexsort((ids, depart))
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<routes>"]
    pos = np.asarray(x, dtype=np.float64) - ENTRY_X
    spd = np.maximum(np.asarray(speed, dtype=np.float64), 0.0)
    max_speed = max(MAX_SPEED, float(np.ceil(spd.max(initial=0.0))) + 1.0)
    types: dict[tuple[str, float, float], str] = {}
    for c, ln, w in sorted(set(zip(classes.tolist(), length.tolist(), width.tolist(), strict=True))):
        tid = f"{c.lower()}_{ln:.2f}x{w:.2f}"
        types[(c, ln, w)] = tid
        lines.append(
            f'    <vType id="{tid}" vClass="{VCLASS[c]}" length="{ln:.2f}" width="{w:.2f}" minGap="0.00" '
            f'maxSpeed="{max_speed:.2f}" speedFactor="1" speedDev="0" sigma="0"/>'
        )
    lines.append(f'    <route id="{ROUTE_ID}" edges="{EDGE_ID}"/>')
    limit = lane_speed(lanes)
    factor = np.ceil(spd / limit * 1000.0 + 1.0) / 1000.0  # > speed / limit, 3 decimals
    for i in order.tolist():
        tid = types[(classes[i], length[i], width[i])]
        fast = f' speedFactor="{factor[i]:.3f}"' if spd[i] >= limit else ""
        lines.append(
            f'    <vehicle id="{int(ids[i])}" type="{tid}" route="{ROUTE_ID}" depart="{depart[i]:.2f}" '
            f'departLane="{int(lane[i])}" departPos="{pos[i]:.3f}" departSpeed="{spd[i]:.3f}"{fast} '
            f'insertionChecks="none"/>'
        )
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


def sumocfg_xml(net_file: str = "network.net.xml", route_file: str = "routes.rou.xml",
                end: float | None = None) -> str:
    """The scenario's .sumocfg (files relative to it), step length 0.04 s, no teleports."""
    end_line = f'\n        <end value="{end:.2f}"/>' if end is not None else ""
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<configuration>
    <input>
        <net-file value={quoteattr(net_file)}/>
        <route-files value={quoteattr(route_file)}/>
    </input>
    <time>
        <begin value="0"/>{end_line}
        <step-length value="{STEP_LENGTH}"/>
    </time>
    <processing>
        <time-to-teleport value="-1"/>
    </processing>
    <report>
        <no-step-log value="true"/>
    </report>
</configuration>
"""


def write_text(path: Path, text: str) -> None:
    Path(path).write_text(text, encoding="utf-8")

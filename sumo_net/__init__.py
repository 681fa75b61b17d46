"""The road: a straight one-way highway whose x equals HighD's x (road frame).

Geometry (both variants): the edge ``highway`` runs from x = ENTRY_X to x = EXIT_X,
lane index 0 is the rightmost lane, the right road edge is y = 0 and lane i spans
y in [i * LANE_WIDTH, (i + 1) * LANE_WIDTH]. The HighD observed stretch is
x in [0, ~420] m.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

NET_DIR = Path(__file__).resolve().parent
LANE_WIDTH = 3.75
"""Nominal lane width (m)."""
ENTRY_X = -1000.0
"""x of the upstream end of the edge (m)."""
EXIT_X = 600.0
"""x of the downstream end of the edge (m)."""
EDGE_ID = "highway"
LANE_COUNTS = (2, 3)


@dataclass(frozen=True)
class Bottleneck:
    """A narrower, slower section downstream of the recorded stretch (the traffic generator's road only).

    The leftmost ``lanes - through_lanes`` lanes end at ``start_x``; the remaining lanes run on at
    ``speed`` up to ``end_x``, after which the road has all its lanes again.
    """

    start_x: float
    """x (m) where the lanes end and the section begins (downstream of the stretch, x > EXIT_X)."""
    through_lanes: int
    """Lanes through the section (fewer than the road's)."""
    speed: float
    """Speed limit inside the section (m/s)."""
    end_x: float
    """x (m) where the section ends."""

    def __post_init__(self) -> None:
        if not EXIT_X <= self.start_x < self.end_x:
            raise ValueError(f"Bottleneck: need {EXIT_X} <= start_x < end_x, got {self.start_x}, {self.end_x}")
        if self.through_lanes < 1 or not self.speed > 0:
            raise ValueError("Bottleneck: through_lanes >= 1 and speed > 0 required")


def net_path(lanes: int = 3) -> Path:
    """The committed ``.net.xml`` for ``lanes`` lanes."""
    if lanes not in LANE_COUNTS:
        raise ValueError(f"sumo_net: lanes must be one of {LANE_COUNTS}, got {lanes}")
    return NET_DIR / f"highway{lanes}.net.xml"


def lane_center(index: int) -> float:
    """Lateral centre (m, road frame) of lane ``index``."""
    return (index + 0.5) * LANE_WIDTH


def lane_pos(x: float) -> float:
    """SUMO lane position (m from the edge start) of road-frame x."""
    return x - ENTRY_X


def netconvert_binary() -> str:
    """Path of the pinned netconvert from the eclipse-sumo wheel (no SUMO_HOME needed)."""
    import sumo  # the wheel; importing sets SUMO_HOME for child processes

    path = os.path.join(sumo.SUMO_HOME, "bin", "netconvert")
    if not os.path.exists(path):
        raise FileNotFoundError(f"netconvert not found at {path}: install eclipse-sumo")
    return path


def build(lanes: int, out: Path, exit_x: float = EXIT_X, bottleneck: Bottleneck | None = None) -> Path:
    """Build the network for ``lanes`` lanes from the plain-XML sources into ``out``.

    ``exit_x``: where the edge ends (m); other values than EXIT_X give a longer or
    shorter road of the same cross-section (the synthetic traffic generator's road).
    ``bottleneck``: the road continues after ``highway`` on the edges ``bottleneck`` (fewer,
    slower lanes; the left lanes end) and ``downstream`` (all lanes again) up to ``exit_x``;
    ``route_edges`` names them in order.
    Writes atomically: a temporary file in the target folder, then a rename.
    """
    if bottleneck is not None:
        if not bottleneck.through_lanes < lanes or not bottleneck.end_x < exit_x:
            raise ValueError(f"sumo_net: {bottleneck} does not fit a {lanes}-lane road ending at {exit_x}")
        return _build_with_bottleneck(lanes, Path(out), exit_x, bottleneck)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".net.xml", dir=out.parent)
    os.close(fd)
    nodes = NET_DIR / f"highway{lanes}.nod.xml"
    if exit_x != EXIT_X:
        text = nodes.read_text()
        exit_attr = f'id="exit" x="{EXIT_X:.1f}"'
        if exit_attr not in text:
            raise RuntimeError(f"{nodes}: no node {exit_attr}")
        nodes = Path(tmp).with_suffix(".nod.xml")
        nodes.write_text(text.replace(exit_attr, f'id="exit" x="{float(exit_x):.1f}"'))
    cmd = [
        netconvert_binary(),
        "--node-files", str(nodes),
        "--edge-files", str(NET_DIR / f"highway{lanes}.edg.xml"),
        "--type-files", str(NET_DIR / "highway.typ.xml"),
        "--offset.disable-normalization",
        "--no-internal-links",
        "--no-turnarounds",
        "--precision", "3",
        "--no-warnings",
        "--output.street-names", "false",
        "--output-file", tmp,
    ]
    try:
        subprocess.run(cmd, check=True, capture_output=True, text=True)
        _strip_header_comment(Path(tmp))
        os.replace(tmp, out)
    except subprocess.CalledProcessError as exc:
        raise RuntimeError(f"netconvert failed for {lanes} lanes:\n{exc.stderr}") from exc
    finally:
        for leftover in (tmp, Path(tmp).with_suffix(".nod.xml")):
            if os.path.exists(leftover):
                os.unlink(leftover)
    return out


def route_edges(bottleneck: Bottleneck | None = None) -> tuple[str, ...]:
    """The edges a vehicle drives, entry to exit, on ``build``'s road."""
    return (EDGE_ID,) if bottleneck is None else (EDGE_ID, "bottleneck", "downstream")


def _build_with_bottleneck(lanes: int, out: Path, exit_x: float, bn: Bottleneck) -> Path:
    y_left = lanes * LANE_WIDTH
    y_bn = bn.through_lanes * LANE_WIDTH
    nodes = f"""<nodes>
    <node id="entry" x="{ENTRY_X:.1f}" y="{y_left:.2f}" type="priority"/>
    <node id="bn_start" x="{bn.start_x:.1f}" y="{y_left:.2f}" type="priority"/>
    <node id="bn_end" x="{bn.end_x:.1f}" y="{y_left:.2f}" type="priority"/>
    <node id="exit" x="{exit_x:.1f}" y="{y_left:.2f}" type="priority"/>
</nodes>
"""
    # the section's left border is lower, so its lanes continue the road's right lanes
    edges = f"""<edges>
    <edge id="{EDGE_ID}" from="entry" to="bn_start" type="highway{lanes}" spreadType="right"/>
    <edge id="bottleneck" from="bn_start" to="bn_end" numLanes="{bn.through_lanes}" speed="{bn.speed:.2f}"
          priority="10" width="{LANE_WIDTH}" spreadType="right"
          shape="{bn.start_x:.1f},{y_bn:.2f} {bn.end_x:.1f},{y_bn:.2f}"/>
    <edge id="downstream" from="bn_end" to="exit" type="highway{lanes}" spreadType="right"/>
</edges>
"""
    links = "".join(
        f'    <connection from="{EDGE_ID}" to="bottleneck" fromLane="{i}" toLane="{i}"/>\n'
        f'    <connection from="bottleneck" to="downstream" fromLane="{i}" toLane="{i}"/>\n'
        for i in range(bn.through_lanes)
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        files = {"nod": nodes, "edg": edges, "con": f"<connections>\n{links}</connections>\n"}
        for ext, text in files.items():
            (Path(tmp) / f"road.{ext}.xml").write_text(text)
        net = Path(tmp) / "road.net.xml"
        cmd = [
            netconvert_binary(),
            "--node-files", str(Path(tmp) / "road.nod.xml"),
            "--edge-files", str(Path(tmp) / "road.edg.xml"),
            "--connection-files", str(Path(tmp) / "road.con.xml"),
            "--type-files", str(NET_DIR / "highway.typ.xml"),
            "--offset.disable-normalization", "--no-internal-links", "--no-turnarounds",
            "--precision", "3", "--no-warnings", "--output.street-names", "false",
            "--output-file", str(net),
        ]  # fmt: skip
        try:
            subprocess.run(cmd, check=True, capture_output=True, text=True)
        except subprocess.CalledProcessError as exc:
            raise RuntimeError(f"netconvert failed for a {lanes}-lane road with {bn}:\n{exc.stderr}") from exc
        _strip_header_comment(net)
        os.replace(net, out)
    return out


def _strip_header_comment(path: Path) -> None:
    """Drop netconvert's generated header comment (it holds a date and absolute paths)."""
    text = path.read_text()
    start = text.find("<!--")
    end = text.find("-->", start)
    if start != -1 and end != -1 and start < text.find("<net"):
        text = text[:start] + text[end + 3 :].lstrip("\n")
    path.write_text(text)


def main() -> None:
    """Rebuild both committed networks (``make net``)."""
    for lanes in LANE_COUNTS:
        print(build(lanes, net_path(lanes)))


if __name__ == "__main__":
    main()


__all__ = ["LANE_WIDTH", "ENTRY_X", "EXIT_X", "EDGE_ID", "Bottleneck", "net_path", "lane_center", "lane_pos", "build",
           "route_edges"]

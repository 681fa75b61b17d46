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


def build(lanes: int, out: Path, exit_x: float = EXIT_X) -> Path:
    """Build the network for ``lanes`` lanes from the plain-XML sources into ``out``.

    ``exit_x``: where the edge ends (m); other values than EXIT_X give a longer or
    shorter road of the same cross-section (the synthetic traffic generator's road).
    Writes atomically: a temporary file in the target folder, then a rename.
    """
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


__all__ = ["LANE_WIDTH", "ENTRY_X", "EXIT_X", "EDGE_ID", "net_path", "lane_center", "lane_pos", "build"]

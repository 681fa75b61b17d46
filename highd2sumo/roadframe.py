"""The road frame (docs/formats.md, "The road frame"): the table every dataset reader
produces, and HighD's image frame <-> road frame.

:class:`RoadTable` is one carriageway of one recording in the road frame, the only input
the converter needs (``highd2sumo.scenario_format.write_scenario``); a dataset reader
(``highd2sumo.readers.<dataset>``) maps its own files onto it. :class:`RoadFrame` is
HighD's map (``highd2sumo.readers.highd`` uses it).

Road frame: all traffic drives towards +x; ``x`` is the front bumper; ``y`` the lateral
position of the centre, 0 at the right road edge, growing to the left; lane i spans
``[i * LANE_WIDTH, (i + 1) * LANE_WIDTH]`` (0 = rightmost). The carriageway's markings
(image y) are mapped piecewise-linearly onto the nominal lane boundaries, extrapolated
linearly beyond the outer markings.

Direction 2 (lower carriageway, +x in the picture): ``x = x_img + length``; its rightmost
lane is the bottom one. Direction 1 (upper, -x in the picture): ``x = x_mirror - x_img``;
its rightmost lane is the top one. A left lane change raises the lane index in both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sumo_net import LANE_WIDTH


@dataclass(frozen=True, eq=False)
class RoadTable:
    """One carriageway of one recording in the road frame: what a dataset reader produces.

    Per-row arrays are sorted by (id, frame) with contiguous frames per vehicle; per-vehicle
    arrays follow the ids of the rows in that order (one entry per distinct id).
    """

    recording: int
    direction: int
    """The dataset's driving direction (HighD: 1 upper, 2 lower); names the scenario ``NN-dD``."""
    lanes: int
    # per row
    id: np.ndarray
    frame: np.ndarray
    x: np.ndarray
    """Front bumper (m), growing in the driving direction."""
    y: np.ndarray
    """Lateral centre (m), 0 at the right road edge, + left."""
    speed: np.ndarray
    vy: np.ndarray
    accel: np.ndarray
    lane: np.ndarray
    """Lane index, 0 = rightmost."""
    length: np.ndarray
    width: np.ndarray
    # per vehicle
    vehicle_class: np.ndarray
    """"Car" or "Truck"."""
    vehicle_length: np.ndarray
    vehicle_width: np.ndarray
    # provenance and constants (the manifest's)
    frame_rate: int = 25
    lane_markings: tuple[float, ...] = ()
    """The source's lane markings of this carriageway (m, the source's lateral axis); empty: the
    road frame's own lane boundaries (crafted data)."""
    x_mirror: float | None = None
    """The mirror of a carriageway driven towards the source's -x (None: not mirrored)."""
    location_id: int = 0
    speed_limit: float | None = None
    """m/s, None when the source has none."""

    @classmethod
    def from_rows(cls, rows: dict[str, np.ndarray], *, recording: int, direction: int, lanes: int,
                  **provenance) -> RoadTable:
        """A table from per-row arrays in any order (``id, frame, x, y, speed, vy, lane, length,
        width``, optionally ``accel`` (default 0) and ``class`` (default "Car")); the vehicles'
        class and size are those of their first row."""
        order = np.lexsort((rows["frame"], rows["id"]))
        r = {k: np.asarray(v)[order] for k, v in rows.items()}
        n = r["id"].size
        first = np.flatnonzero(np.r_[True, r["id"][1:] != r["id"][:-1]]) if n else np.zeros(0, np.int64)
        cls_row = r["class"] if "class" in r else np.full(n, "Car", dtype=object)
        return cls(recording, direction, lanes, id=r["id"], frame=r["frame"],
                   x=r["x"].astype(np.float64), y=r["y"].astype(np.float64),
                   speed=r["speed"].astype(np.float64), vy=r["vy"].astype(np.float64),
                   accel=np.asarray(r["accel"] if "accel" in r else np.zeros(n), np.float64),
                   lane=r["lane"].astype(np.int8), length=r["length"], width=r["width"],
                   vehicle_class=np.asarray(cls_row)[first].astype(str),
                   vehicle_length=r["length"][first], vehicle_width=r["width"][first], **provenance)


@dataclass(frozen=True)
class RoadFrame:
    """The map of one carriageway of one recording."""

    direction: int
    """HighD drivingDirection: 1 (upper, towards -x) or 2 (lower, towards +x)."""
    markings: tuple[float, ...]
    """The carriageway's lane markings, image y (m), increasing (top to bottom)."""
    x_mirror: float | None = None
    """Direction 1: the largest ``x_img + length`` of the recording (m); None for direction 2."""

    def __post_init__(self) -> None:
        if self.direction not in (1, 2):
            raise ValueError(f"direction must be 1 or 2, got {self.direction}")
        if len(self.markings) < 2 or np.any(np.diff(self.markings) <= 0):
            raise ValueError(f"markings must be >= 2 increasing values, got {self.markings}")
        if self.direction == 1 and self.x_mirror is None:
            raise ValueError("direction 1 needs x_mirror")

    @property
    def lanes(self) -> int:
        return len(self.markings) - 1

    # lateral map: image y -> road y, as increasing knots in image y
    def _knots(self) -> tuple[np.ndarray, np.ndarray]:
        img = np.asarray(self.markings, dtype=np.float64)
        k = np.arange(img.size, dtype=np.float64) * LANE_WIDTH
        road = k if self.direction == 1 else k[::-1]  # direction 2: the bottom marking is the right edge
        return img, road

    def lateral(self, y_img) -> tuple[np.ndarray, np.ndarray]:
        """Road y of image y (both of centres) and the slope d(road y)/d(image y) there."""
        img, road = self._knots()
        y_img = np.asarray(y_img, dtype=np.float64)
        seg = np.clip(np.searchsorted(img, y_img, side="right") - 1, 0, img.size - 2)
        slope = (road[seg + 1] - road[seg]) / (img[seg + 1] - img[seg])
        return road[seg] + (y_img - img[seg]) * slope, slope

    def lateral_inverse(self, y_road) -> tuple[np.ndarray, np.ndarray]:
        """Image y of road y and the slope d(image y)/d(road y) there."""
        img, road = self._knots()
        if self.direction == 2:
            img, road = img[::-1], road[::-1]  # increasing in road y
        y_road = np.asarray(y_road, dtype=np.float64)
        seg = np.clip(np.searchsorted(road, y_road, side="right") - 1, 0, road.size - 2)
        slope = (img[seg + 1] - img[seg]) / (road[seg + 1] - road[seg])
        return img[seg] + (y_road - road[seg]) * slope, slope

    def to_road(self, x, y, length, width, x_velocity, y_velocity, x_acceleration) -> dict[str, np.ndarray]:
        """HighD columns (top-left corner, image axes) -> road-frame x, y, speed, vy, accel."""
        x = np.asarray(x, dtype=np.float64)
        length = np.asarray(length, dtype=np.float64)
        yc = np.asarray(y, dtype=np.float64) + 0.5 * np.asarray(width, dtype=np.float64)
        y_road, slope = self.lateral(yc)
        sign = -1.0 if self.direction == 1 else 1.0
        x_road = (self.x_mirror - x) if self.direction == 1 else (x + length)
        return {
            "x": x_road,
            "y": y_road,
            "speed": sign * np.asarray(x_velocity, dtype=np.float64),
            "vy": slope * np.asarray(y_velocity, dtype=np.float64),
            "accel": sign * np.asarray(x_acceleration, dtype=np.float64),
        }

    def to_image(self, x, y, length, width, speed, vy, accel) -> dict[str, np.ndarray]:
        """The inverse of :meth:`to_road`: HighD's x, y (top-left corner), xVelocity, yVelocity,
        xAcceleration."""
        x = np.asarray(x, dtype=np.float64)
        yc, slope = self.lateral_inverse(y)
        sign = -1.0 if self.direction == 1 else 1.0
        x_img = (self.x_mirror - x) if self.direction == 1 else (x - np.asarray(length, dtype=np.float64))
        return {
            "x": x_img,
            "y": yc - 0.5 * np.asarray(width, dtype=np.float64),
            "xVelocity": sign * np.asarray(speed, dtype=np.float64),
            "yVelocity": slope * np.asarray(vy, dtype=np.float64),
            "xAcceleration": sign * np.asarray(accel, dtype=np.float64),
        }

    def lane_index(self, lane_id, first_lane_id: int):
        """HighD laneId of this carriageway -> lane index (0 = rightmost).

        ``first_lane_id`` is the carriageway's smallest laneId (the top lane).
        """
        lane_id = np.asarray(lane_id)
        if self.direction == 1:
            return lane_id - first_lane_id
        return (first_lane_id + self.lanes - 1) - lane_id

    def lane_id(self, lane_index, first_lane_id: int):
        """The inverse of :meth:`lane_index`."""
        lane_index = np.asarray(lane_index)
        if self.direction == 1:
            return lane_index + first_lane_id
        return (first_lane_id + self.lanes - 1) - lane_index


def x_mirror(x_img, length) -> float:
    """The mirror of direction 1: the largest ``x_img + length`` of a recording (m)."""
    return float(np.max(np.asarray(x_img, dtype=np.float64) + np.asarray(length, dtype=np.float64)))

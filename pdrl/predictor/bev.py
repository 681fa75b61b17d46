"""The predictor's bird's-eye input: a target-centred raster stacked over the history.

One sample is ``(frames + 1, rows, cols)`` float32 in [0, 1]:

- channels ``0 .. frames-1``: vehicle occupancy (every vehicle, the target
  included) at the history frames, oldest first, each frame's window centred
  along the road on the target's box centre *at that frame* (so the target stays
  in the middle columns and the others move by their speed relative to it);
- channel ``frames``: the lane lines.

Across the road every frame of a sample shares one window, centred on the
target's lateral centre at the newest frame, so the target's lateral drift
against the lane lines shows over the history. Pixels follow ``pdrl.raster``:
columns grow with x (forwards), rows with -y (left is up). In the converted
road frame all traffic already drives +x, so no sample needs mirroring. With
``antialias`` the pixel values are area coverages, which keeps sub-pixel
lateral positions (0.25 m pixels) visible to the network.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from pdrl.raster import draw_boxes, lane_profile


@dataclass(frozen=True)
class BevConfig:
    """Geometry of the bird's-eye input."""

    frames: int = 10
    """History frames stacked (oldest first)."""
    period: float = 0.2
    """Time between history frames (s); 0.2 s = 5 Hz."""
    behind: float = 48.0
    """Window length behind the target's box centre (m)."""
    ahead: float = 48.0
    """Window length ahead of the target's box centre (m)."""
    half_width: float = 8.0
    """Window half-width across the road (m): the target's lane and two lanes either side."""
    px_per_m_x: float = 1.0
    """Pixels per metre along the road."""
    px_per_m_y: float = 2.0
    """Pixels per metre across the road."""
    antialias: bool = True
    """Area-coverage pixel values instead of the binary pixel-centre rule."""

    def __post_init__(self) -> None:
        if self.frames < 1:
            raise ValueError(f"BevConfig.frames must be >= 1, got {self.frames}")
        if self.period <= 0:
            raise ValueError(f"BevConfig.period must be > 0 s, got {self.period}")
        for name in ("behind", "ahead", "half_width", "px_per_m_x", "px_per_m_y"):
            if getattr(self, name) <= 0:
                raise ValueError(f"BevConfig.{name} must be > 0, got {getattr(self, name)}")
        for name, span, ppm in (
            ("behind", self.behind, self.px_per_m_x),
            ("ahead", self.ahead, self.px_per_m_x),
            ("half_width", self.half_width, self.px_per_m_y),
        ):
            if abs(span * ppm - round(span * ppm)) > 1e-9:
                raise ValueError(f"BevConfig.{name} * pixels per metre must be a whole number of pixels")

    @property
    def rows(self) -> int:
        return round(2 * self.half_width * self.px_per_m_y)

    @property
    def cols(self) -> int:
        return round((self.behind + self.ahead) * self.px_per_m_x)

    @property
    def channels(self) -> int:
        return self.frames + 1

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.channels, self.rows, self.cols)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> BevConfig:
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"BevConfig: unknown fields {sorted(unknown)}")
        return cls(**d)


def render(
    cfg: BevConfig,
    *,
    n: int,
    sample: np.ndarray,
    frame: np.ndarray,
    cx: np.ndarray,
    cy: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    centre_x: np.ndarray,
    centre_y: np.ndarray,
    lanes: np.ndarray,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Rasterise ``n`` samples at once.

    Boxes (one entry per vehicle and history frame): ``sample`` and ``frame``
    (ints, which sample and which history frame 0..frames-1), ``cx``/``cy`` box
    centres and ``length``/``width`` (m). ``centre_x`` (n, frames): each frame's
    window centre along the road (the target's box centre); ``centre_y`` (n,):
    the window centre across; ``lanes`` (n,): lane count of each sample's road.
    Returns float32 ``(n, frames + 1, rows, cols)``.
    """
    F, C, R, W = cfg.frames, cfg.channels, cfg.rows, cfg.cols
    if out is None:
        out = np.zeros((n, C, R, W), dtype=np.float32)
    else:
        if out.shape != (n, C, R, W):
            raise ValueError(f"bev.render: out has shape {out.shape}, expected {(n, C, R, W)}")
        out.fill(0.0)
    if n == 0:
        return out
    centre_x = np.asarray(centre_x, dtype=np.float64).reshape(n, F)
    centre_y = np.asarray(centre_y, dtype=np.float64).reshape(n)
    sample = np.asarray(sample, dtype=np.int64)
    frame = np.asarray(frame, dtype=np.int64)
    stack = out.reshape(n * C, R, W)
    if sample.size:
        # every box into its sample's window (those outside it cover no pixel and draw nothing)
        f64 = np.float64
        draw_boxes(
            stack, np.asarray(cx, f64), np.asarray(cy, f64), np.asarray(length, f64), np.asarray(width, f64),
            centre_x[sample, frame] - cfg.behind, centre_y[sample] + cfg.half_width, cfg.px_per_m_x,
            cfg.px_per_m_y, sample * C + frame, None, cfg.antialias,
        )  # fmt: skip
    lanes = np.broadcast_to(np.asarray(lanes, dtype=np.int64), (n,))
    for count in np.unique(lanes):
        idx = np.flatnonzero(lanes == count)
        prof = lane_profile(
            int(count),
            y0=centre_y[idx] + cfg.half_width,
            px_per_m_y=cfg.px_per_m_y,
            rows=R,
            antialias=cfg.antialias,
        )
        if idx.size == n:
            out[:, F] = prof[:, :, None]
        else:
            out[idx, F] = prof[:, :, None]
    return out

"""The predictor's bird's-eye input: a target-centred raster stacked over the history.

One sample is ``(frames + 1, rows, cols)`` float32 in [0, 1]:

- channels ``0 .. frames-1``: vehicle occupancy (every vehicle, the target
  included) at the history frames, oldest first, each frame's window centred
  along the road on the target's box centre *at that frame* (so the target stays
  in the middle columns and the others move by their speed relative to it);
- channel ``frames``: the lane lines.

Across the road every frame of a sample shares one window, centred on the
target's lateral centre at the newest frame, so the target's lateral drift
against the lane lines shows over the history. Pixels follow ``pdrl.predictor.raster``:
columns grow with x (forwards), rows with -y (left is up). In the converted
road frame all traffic already drives +x, so no sample needs mirroring. With
``antialias`` the pixel values are area coverages, which keeps sub-pixel
lateral positions (0.25 m pixels) visible to the network.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numba
import numpy as np

from pdrl.predictor.raster import draw_box_tiled, draw_boxes, draw_lane_rows, lane_profile
from sumo_net import LANE_WIDTH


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
        prof = lane_rows_of(cfg, int(count), centre_y[idx])
        if idx.size == n:
            out[:, F] = prof[:, :, None]
        else:
            out[idx, F] = prof[:, :, None]
    return out


def render_history(
    cfg: BevConfig, out: np.ndarray, x, y, length, width, start, src, trow, centre_y, lanes: int,
    tiles: tuple[int, int] | None = None,
) -> np.ndarray:
    """:func:`render` for snapshots stacked end to end (the env's history), in one compiled pass.

    ``x``/``y``/``length``/``width`` (float64): every vehicle of every snapshot, snapshot ``s`` at rows
    ``start[s]:start[s + 1]``; ``src`` / ``trow`` (int64 (n, frames)): the snapshot each sample's
    history frame shows and the target's row in it (its window's centre along the road);
    ``centre_y`` (n,): the target's lateral centre. Draws into ``out`` (float32, C-contiguous,
    overwritten) exactly what :func:`render` draws for the same boxes: laid out (n, channels, rows,
    cols), or with ``tiles = (th, tw)`` as (n, rows / th, cols / tw, channels * th * tw), every
    th x tw patch of every channel in one row (:func:`tiled_to_planes` turns it back)."""
    n = src.shape[0]
    out.fill(0.0)
    if n == 0:
        return out
    C, R, W = cfg.channels, cfg.rows, cfg.cols
    if out.size != n * C * R * W or not out.flags.c_contiguous:
        raise ValueError(f"render_history: out must be C-contiguous with {n} x {C * R * W} values")
    th, tw = (R, W) if tiles is None else (int(tiles[0]), int(tiles[1]))
    if R % th or W % tw:
        raise ValueError(f"render_history: tiles {th} x {tw} must divide the raster {R} x {W}")
    f64 = np.float64
    _history_kernel(
        out.reshape(-1), C, R, W, np.asarray(x, f64), np.asarray(y, f64),
        np.asarray(length, f64), np.asarray(width, f64), np.asarray(start, np.int64), np.asarray(src, np.int64),
        np.asarray(trow, np.int64), np.asarray(centre_y, f64), float(cfg.behind), float(cfg.half_width),
        float(cfg.px_per_m_x), float(cfg.px_per_m_y), bool(cfg.antialias), int(lanes), float(LANE_WIDTH), th, tw,
    )  # fmt: skip
    return out


def tiled_to_planes(cfg: BevConfig, x: np.ndarray, tiles: tuple[int, int]) -> np.ndarray:
    """A tiled raster of :func:`render_history` as (n, channels, rows, cols)."""
    th, tw = tiles
    n = x.shape[0]
    t = x.reshape(n, cfg.rows // th, cfg.cols // tw, cfg.channels, th, tw)
    return np.ascontiguousarray(t.transpose(0, 3, 1, 4, 2, 5)).reshape(n, cfg.channels, cfg.rows, cfg.cols)


def planes_to_tiled(x: np.ndarray, tiles: tuple[int, int]) -> np.ndarray:
    """(n, channels, rows, cols) as :func:`render_history`'s tiled layout (the inverse of
    :func:`tiled_to_planes`)."""
    th, tw = tiles
    n, C, R, W = x.shape
    t = x.reshape(n, C, R // th, th, W // tw, tw).transpose(0, 2, 4, 1, 3, 5)
    return np.ascontiguousarray(t).reshape(n, R // th, W // tw, C * th * tw)


def lane_rows_of(cfg: BevConfig, lanes: int, centre_y) -> np.ndarray:
    """The lane-line channel's rows, (len(centre_y), rows), for windows centred at ``centre_y``."""
    return lane_profile(int(lanes), y0=np.asarray(centre_y, dtype=np.float64) + cfg.half_width,
                        px_per_m_y=cfg.px_per_m_y, rows=cfg.rows, antialias=cfg.antialias)  # fmt: skip


@numba.njit(cache=True, nogil=True)
def _history_kernel(flat, C, R, W, x, y, length, width, start, src, trow, centre_y, behind, half_width, ppx, ppy,
                    antialias, lanes, lane_width, th, tw):  # fmt: skip  # noqa: ANN001 - numba
    n, F = src.shape
    stride = C * th * tw  # (th, tw) = (R, W): one tile per channel, the row-major layout
    for i in range(n):
        y0 = centre_y[i] + half_width
        for f in range(F + 1):
            base = i * C * R * W + f * th * tw
            if f == F:
                draw_lane_rows(flat, base, R, W, y0, lanes, lane_width, ppy, antialias, th, tw, stride)
                continue
            t = trow[i, f]
            x0 = (x[t] - 0.5 * length[t]) - behind
            s = src[i, f]
            for k in range(start[s], start[s + 1]):
                cx = x[k] - 0.5 * length[k]
                draw_box_tiled(flat, base, R, W, th, tw, stride, (cx - 0.5 * length[k] - x0) * ppx,
                               (cx + 0.5 * length[k] - x0) * ppx, (y0 - y[k] - 0.5 * width[k]) * ppy,
                               (y0 - y[k] + 0.5 * width[k]) * ppy, 1.0, False, antialias)  # fmt: skip

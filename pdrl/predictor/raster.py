"""Vectorised rasterisation of axis-aligned vehicle boxes in the road frame.

Shared by the env's renderer and the predictor's bird's-eye input.

Image convention (a picture of traffic driving to the right):

- an image is ``(rows, cols)``, or a stack ``(planes, rows, cols)``;
- **columns follow x** (forwards): column ``c`` covers
  ``x in [x0 + c / px_per_m_x, x0 + (c + 1) / px_per_m_x)``, so x grows to the right;
- **rows follow y reversed** (left is up): row ``r`` covers
  ``y in (y0 - (r + 1) / px_per_m_y, y0 - r / px_per_m_y]``, so ``y0`` is the y of
  the top edge (the leftmost y shown) and y falls downwards.

Boxes are given by their centre: in the road frame (docs/formats.md) ``x`` is the
front bumper, so a vehicle's box centre is ``x - length / 2`` (:func:`box_centre_x`)
and ``y`` is already the centre.

Two pixel rules: ``antialias=False`` sets a pixel to the box's value when the
pixel's centre lies inside the box (half-open, ``[lo, hi)``), and a box that
covers no pixel centre still sets the pixel holding its own centre, so nothing
vanishes at coarse resolutions; ``antialias=True`` scales the value by the
fraction of the pixel's area the box covers (exact for axis-aligned boxes: the
product of the row and column overlaps). Where boxes overlap, the larger value
wins. The work is proportional to the number of pixels drawn, not the image size.

:func:`draw_boxes` runs a numba-compiled loop over the boxes' pixels (compiled once, cached on
disk); :func:`draw_boxes_numpy` is the same computation in vectorised numpy, kept as the
reference the compiled one is tested against (bit for bit).
"""

from __future__ import annotations

import numba
import numpy as np

from sumo_net import LANE_WIDTH

__all__ = [
    "box_centre_x",
    "draw_boxes",
    "draw_boxes_numpy",
    "crop",
    "lane_markings",
    "lane_profile",
    "rasterize_boxes",
]


def box_centre_x(front_x: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Box centre (m) from the road frame's front-bumper x."""
    return np.asarray(front_x, dtype=np.float64) - 0.5 * np.asarray(length, dtype=np.float64)


def _spans(lo: np.ndarray, hi: np.ndarray, size: int, antialias: bool):
    """Per-box pixel index range [start, stop) along one axis, clipped to [0, size).

    ``lo``/``hi`` are the box edges in pixel units (pixel k spans [k, k + 1))."""
    if antialias:
        start = np.floor(lo)
        stop = np.ceil(hi)
    else:
        start = np.ceil(lo - 0.5)
        stop = np.ceil(hi - 0.5)
        # a box narrower than a pixel that covers no pixel centre: draw the pixel holding its centre
        thin = (stop <= start) & (hi > lo)
        mid = np.floor(0.5 * (lo + hi))
        start = np.where(thin, mid, start)
        stop = np.where(thin, mid + 1, stop)
    start = np.minimum(np.maximum(start, 0), size).astype(np.int64)
    stop = np.minimum(np.maximum(stop, 0), size).astype(np.int64)
    return start, np.maximum(stop, start)


def rasterize_boxes(
    cx,
    cy,
    length,
    width,
    *,
    x0,
    y0,
    px_per_m_x: float,
    px_per_m_y: float,
    shape: tuple[int, ...],
    values=1.0,
    plane=None,
    out: np.ndarray | None = None,
    antialias: bool = False,
    dtype=np.float32,
) -> np.ndarray:
    """Draw axis-aligned boxes (centre ``cx``, ``cy``; ``length`` along x, ``width`` along y, m).

    ``x0``/``y0`` (m): the window's left and top edges (module docstring), scalars or
    one per box (so each box can go to its own window). ``shape``: ``(rows, cols)``
    or ``(planes, rows, cols)``; with planes, ``plane`` (int, one per box) says which
    image each box is drawn into. ``values``: scalar or one per box. ``out``: draw
    into this array (max with what is there) instead of a new zero one.
    """
    try:
        cx, cy, length, width = (
            np.ravel(a)
            for a in np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (cx, cy, length, width)))
        )
    except ValueError:
        raise ValueError(
            f"rasterize_boxes: cx, cy, length, width need one value per box (or a scalar), got shapes "
            f"{[np.shape(a) for a in (cx, cy, length, width)]}"
        ) from None
    n = cx.size
    shape = tuple(int(s) for s in shape)
    if len(shape) not in (2, 3):
        raise ValueError(f"rasterize_boxes: shape must be (rows, cols) or (planes, rows, cols), got {shape}")
    rows, cols = shape[-2:]
    if out is None:
        out = np.zeros(shape, dtype=dtype)
    elif out.shape != shape:
        raise ValueError(f"rasterize_boxes: out has shape {out.shape}, expected {shape}")
    if n == 0:
        return out
    if len(shape) == 3:
        if plane is None:
            raise ValueError("rasterize_boxes: a (planes, rows, cols) shape needs plane= (one index per box)")
        plane = np.broadcast_to(np.asarray(plane, dtype=np.int64), (n,))
        if plane.min() < 0 or plane.max() >= shape[0]:
            raise ValueError(
                f"rasterize_boxes: plane indices must be in [0, {shape[0]}), got {plane.min()}..{plane.max()}"
            )
    elif plane is not None:
        raise ValueError("rasterize_boxes: plane= needs a (planes, rows, cols) shape")
    vals = (
        None
        if np.ndim(values) == 0 and float(values) == 1.0
        else np.broadcast_to(np.asarray(values, dtype=np.float64), (n,))
    )
    x0 = np.broadcast_to(np.asarray(x0, dtype=np.float64), (n,))
    y0 = np.broadcast_to(np.asarray(y0, dtype=np.float64), (n,))
    return draw_boxes(out, cx, cy, length, width, x0, y0, px_per_m_x, px_per_m_y, plane, vals, antialias)


def draw_boxes(out, cx, cy, length, width, x0, y0, px_per_m_x, px_per_m_y, plane, vals, antialias):
    """:func:`rasterize_boxes` on checked arguments: float64 (n,) arrays (``x0``/``y0`` too), ``plane``
    int64 (n,) in range or None for a 2-D ``out``, ``vals`` float64 (n,) or None (all 1). ``out`` must
    be C-contiguous float32 for the compiled kernel (otherwise the numpy reference draws it)."""
    if out.dtype != np.float32 or not out.flags.c_contiguous:
        return draw_boxes_numpy(out, cx, cy, length, width, x0, y0, px_per_m_x, px_per_m_y, plane, vals, antialias)
    rows, cols = out.shape[-2:]
    n = cx.shape[0]
    offset = np.zeros(n, np.int64) if plane is None else plane * (rows * cols)
    _draw_kernel(out.reshape(-1), rows, cols, cx, cy, length, width, x0, y0, float(px_per_m_x),
                 float(px_per_m_y), offset, np.ones(0) if vals is None else vals, vals is not None,
                 bool(antialias))  # fmt: skip
    return out


@numba.njit(cache=True, nogil=True)
def _span(lo, hi, size, antialias):  # noqa: ANN001 - numba
    if antialias:
        start, stop = np.floor(lo), np.ceil(hi)
    else:
        start, stop = np.ceil(lo - 0.5), np.ceil(hi - 0.5)
        if stop <= start and hi > lo:  # thinner than a pixel, covering no pixel centre: its own pixel
            start = np.floor(0.5 * (lo + hi))
            stop = start + 1.0
    a = int(min(max(start, 0.0), float(size)))
    b = int(min(max(stop, 0.0), float(size)))
    return a, max(a, b)


@numba.njit(cache=True, nogil=True)
def draw_box(flat, base, rows, cols, c_lo, c_hi, r_lo, r_hi, val, has_val, antialias):  # noqa: ANN001
    """One box (edges in pixel units) into the row-major image at ``flat[base:]`` (compiled; max with
    what is there). The pixel rules of the module docstring, computed as :func:`draw_boxes_numpy`
    does."""
    draw_box_tiled(flat, base, rows, cols, rows, cols, 0, c_lo, c_hi, r_lo, r_hi, val, has_val, antialias)


@numba.njit(cache=True, nogil=True)
def tiled_row(base, r, th, tw, tile_stride, cols):  # noqa: ANN001
    """Offset of pixel row ``r``'s first pixel in a tiled image (see :func:`draw_box_tiled`)."""
    return base + (r // th) * (cols // tw) * tile_stride + (r % th) * tw


@numba.njit(cache=True, nogil=True)
def draw_box_tiled(flat, base, rows, cols, th, tw, tile_stride, c_lo, c_hi, r_lo, r_hi, val, has_val,
                   antialias):  # fmt: skip  # noqa: ANN001
    """:func:`draw_box` into an image stored as ``th`` x ``tw`` tiles: pixel (r, c) at ``base +
    tiled_row(r) + (c // tw) * tile_stride + c % tw`` (``th, tw = rows, cols``: row-major). With
    tiles interleaved over channels (``tile_stride = channels * th * tw``) a patchifying convolution
    of kernel and stride (th, tw) reads each patch as one contiguous row."""
    c0, c1 = _span(c_lo, c_hi, cols, antialias)
    r0, r1 = _span(r_lo, r_hi, rows, antialias)
    if r1 <= r0 or c1 <= c0:
        return
    one = np.float32(1.0)
    for r in range(r0, r1):
        if antialias:
            wr = np.float32(min(max(min(r_hi, r + 1.0) - max(r_lo, float(r)), 0.0), 1.0))
        else:
            wr = one
        if has_val:
            wr = wr * np.float32(val)
        row = tiled_row(base, r, th, tw, tile_stride, cols)
        tile, within = c0 // tw, c0 % tw
        for c in range(c0, c1):
            if antialias:
                wc = np.float32(min(max(min(c_hi, c + 1.0) - max(c_lo, float(c)), 0.0), 1.0))
            else:
                wc = one
            v = wr * wc
            k = row + tile * tile_stride + within
            if v > flat[k]:
                flat[k] = v
            within += 1
            if within == tw:
                tile, within = tile + 1, 0


@numba.njit(cache=True, nogil=True)
def _draw_kernel(flat, rows, cols, cx, cy, length, width, x0, y0, ppx, ppy, offset, vals, has_vals,
                 antialias):  # fmt: skip  # noqa: ANN001 - numba
    for i in range(cx.shape[0]):
        c_lo = (cx[i] - 0.5 * length[i] - x0[i]) * ppx
        c_hi = (cx[i] + 0.5 * length[i] - x0[i]) * ppx
        r_lo = (y0[i] - cy[i] - 0.5 * width[i]) * ppy
        r_hi = (y0[i] - cy[i] + 0.5 * width[i]) * ppy
        draw_box(flat, offset[i], rows, cols, c_lo, c_hi, r_lo, r_hi, vals[i] if has_vals else 1.0, has_vals,
                 antialias)  # fmt: skip


def draw_boxes_numpy(out, cx, cy, length, width, x0, y0, px_per_m_x, px_per_m_y, plane, vals, antialias):
    """:func:`draw_boxes` in vectorised numpy (the reference of the compiled kernel)."""
    rows, cols = out.shape[-2:]
    # box edges in pixel units: columns from x, rows from y reversed
    c_lo = (cx - 0.5 * length - x0) * px_per_m_x
    c_hi = (cx + 0.5 * length - x0) * px_per_m_x
    r_lo = (y0 - cy - 0.5 * width) * px_per_m_y
    r_hi = (y0 - cy + 0.5 * width) * px_per_m_y
    c0, c1 = _spans(c_lo, c_hi, cols, antialias)
    r0, r1 = _spans(r_lo, r_hi, rows, antialias)
    nr, nc = r1 - r0, c1 - c0
    drawn = (nr > 0) & (nc > 0)
    if not drawn.any():
        return out
    base = r0 * cols + c0
    if plane is not None:
        base = base + plane * (rows * cols)
    flat_out = out.reshape(-1)
    # separable footprints: per box a (KR, KC) block of row x column coverage, padded to the largest
    # block of its group; long vehicles get their own group so cars do not pay for their padding
    small = drawn & (nc <= 8) & (nr <= 12)
    for group in (small, drawn & ~small):
        g = np.flatnonzero(group)
        if g.size == 0:
            continue
        KR, KC = int(nr[g].max()), int(nc[g].max())
        rr = np.arange(KR)
        ccol = np.arange(KC)
        if antialias:
            ra = r0[g, None] + rr  # absolute row of each block row
            ca = c0[g, None] + ccol
            wr = np.minimum(r_hi[g, None], ra + 1) - np.maximum(r_lo[g, None], ra)
            wc = np.minimum(c_hi[g, None], ca + 1) - np.maximum(c_lo[g, None], ca)
            wr = np.where(rr < nr[g, None], np.minimum(np.maximum(wr, 0.0), 1.0), 0.0).astype(out.dtype)
            wc = np.where(ccol < nc[g, None], np.minimum(np.maximum(wc, 0.0), 1.0), 0.0).astype(out.dtype)
        else:
            wr = (rr < nr[g, None]).astype(out.dtype)
            wc = (ccol < nc[g, None]).astype(out.dtype)
        if vals is not None:
            wr = wr * vals[g, None].astype(out.dtype)
        block = wr[:, :, None] * wc[:, None, :]  # (m, KR, KC)
        idx = base[g, None, None] + (rr * cols)[None, :, None] + ccol[None, None, :]
        keep = block > 0
        np.maximum.at(flat_out, idx[keep], block[keep])
    return out


def lane_profile(
    lanes: int,
    *,
    y0,
    px_per_m_y: float,
    rows: int,
    antialias: bool = False,
    lane_width: float = LANE_WIDTH,
    line_width: float | None = None,
    dtype=np.float32,
) -> np.ndarray:
    """The rows of the ``lanes + 1`` lane lines (``y = k * lane_width``): ``(len(y0), rows)``, one
    profile per window top ``y0`` (m). A line is a box ``line_width`` m thick; by default half a
    pixel in the binary rule (so it fills exactly the one row holding its y) and one pixel with
    ``antialias`` (so it splits between the two nearest rows by its sub-pixel position)."""
    if lanes < 1:
        raise ValueError(f"lane_profile: lanes must be >= 1, got {lanes}")
    y0 = np.atleast_1d(np.asarray(y0, dtype=np.float64)).ravel()
    ys = np.arange(lanes + 1, dtype=np.float64) * lane_width
    u = (y0[:, None] - ys[None, :]) * px_per_m_y  # (P, k): line centres in row units
    prof = np.zeros((y0.size, rows), dtype=dtype)
    p_idx = np.broadcast_to(np.arange(y0.size)[:, None], u.shape)
    if line_width is None and not antialias:
        r = np.floor(u).astype(np.int64)  # the row holding the line
        ok = (r >= 0) & (r < rows)
        prof[p_idx[ok], r[ok]] = 1.0
        return prof
    half = 0.5 * ((1.0 if antialias else 0.5) if line_width is None else float(line_width) * px_per_m_y)
    lo, hi = u - half, u + half
    first = np.floor(lo).astype(np.int64)
    if antialias and half == 0.5 and lane_width * px_per_m_y >= 2.0:
        # one-pixel lines at least two rows apart: each covers rows first and first + 1 with weights
        # summing to 1 and no two lines share a row, so plain assignment is the max
        for r, w in ((first, (first + 1) - lo), (first + 1, hi - (first + 1))):
            w = np.minimum(np.maximum(w, 0.0), 1.0)
            ok = (r >= 0) & (r < rows) & (w > 0)
            prof[p_idx[ok], r[ok]] = w[ok]
        return prof
    for off in range(int(np.ceil(2 * half)) + 1):  # the rows a line touches
        r = first + off
        if antialias:
            w = np.clip(np.minimum(hi, r + 1) - np.maximum(lo, r), 0.0, 1.0)
        else:
            w = ((r + 0.5 >= lo) & (r + 0.5 < hi)).astype(np.float64)
        ok = (r >= 0) & (r < rows) & (w > 0)
        np.maximum.at(prof, (p_idx[ok], r[ok]), w[ok].astype(dtype))
    return prof


@numba.njit(cache=True, nogil=True)
def draw_lane_rows(flat, base, rows, cols, y0, lanes, lane_width, px_per_m_y, antialias, th=0, tw=0,
                   tile_stride=0):  # fmt: skip  # noqa: ANN001
    """:func:`lane_profile`'s rows for one window (top ``y0``), each spread over all ``cols`` of the
    image at ``flat[base:]`` (compiled; max with what is there; row-major, or tiled as in
    :func:`draw_box_tiled` when ``th`` > 0): the same values, computed in the same order, for the
    default line width."""
    if th == 0:
        th, tw = rows, cols
    for k in range(lanes + 1):
        u = (y0 - k * lane_width) * px_per_m_y
        if antialias:
            lo, hi = u - 0.5, u + 0.5
            first = np.floor(lo)
            n_rows, w0, w1 = 2, (first + 1.0) - lo, hi - (first + 1.0)
        else:
            first, n_rows, w0, w1 = np.floor(u), 1, 1.0, 0.0
        for j in range(n_rows):
            r, w = first + j, min(max(w0 if j == 0 else w1, 0.0), 1.0)
            if not (0.0 <= r < rows and w > 0.0):
                continue
            row = tiled_row(base, int(r), th, tw, tile_stride, cols)
            v = np.float32(w)
            for c in range(cols):
                q = row + (c // tw) * tile_stride + c % tw
                flat[q] = max(flat[q], v)


def lane_markings(
    lanes: int,
    *,
    y0,
    px_per_m_y: float,
    shape: tuple[int, ...],
    x0=None,
    px_per_m_x: float | None = None,
    values=1.0,
    out: np.ndarray | None = None,
    antialias: bool = False,
    lane_width: float = LANE_WIDTH,
    line_width: float | None = None,
    dtype=np.float32,
) -> np.ndarray:
    """Draw the lane lines across whole windows: ``shape`` ``(rows, cols)`` with a scalar ``y0``, or
    ``(planes, rows, cols)`` with ``y0`` a scalar or one per plane (see :func:`lane_profile`).
    ``values`` scales the lines (scalar or one per plane); drawn as a max into ``out``. ``x0`` and
    ``px_per_m_x`` are accepted so the keywords of :func:`rasterize_boxes` can be passed on, and
    ignored: a line spans the whole window."""
    shape = tuple(int(v) for v in shape)
    if out is None:
        out = np.zeros(shape, dtype=dtype)
    elif out.shape != shape:
        raise ValueError(f"lane_markings: out has shape {out.shape}, expected {shape}")
    planes = shape[0] if len(shape) == 3 else 1
    y0 = np.broadcast_to(np.asarray(y0, dtype=np.float64), (planes,))
    prof = lane_profile(
        lanes, y0=y0, px_per_m_y=px_per_m_y, rows=shape[-2], antialias=antialias,
        lane_width=lane_width, line_width=line_width, dtype=out.dtype,
    )  # fmt: skip
    prof *= np.broadcast_to(np.asarray(values, dtype=out.dtype), (planes,))[:, None]
    view = out if len(shape) == 3 else out[None]
    np.maximum(view, prof[:, :, None], out=view)
    return out


def crop(
    image: np.ndarray,
    row0,
    col0,
    size: tuple[int, int],
    *,
    mirror=False,
    fill: float = 0.0,
) -> np.ndarray:
    """Cut ``size = (rows, cols)`` windows out of ``image`` (``(..., R, C)``) at top-left
    pixel ``(row0, col0)`` (ints, scalars or one per window: then a stack comes back),
    padding with ``fill`` outside.

    ``mirror=True`` (scalar or per window) turns a window by 180 degrees: x reversed
    (driving -x becomes driving +x) and y reversed (left and right swap), which is
    what turns a vehicle of the other carriageway into one driving to the right."""
    rows, cols = (int(s) for s in size)
    row0 = np.asarray(row0, dtype=np.int64)
    col0 = np.asarray(col0, dtype=np.int64)
    single = row0.ndim == 0 and col0.ndim == 0
    row0, col0 = np.broadcast_arrays(np.atleast_1d(row0), np.atleast_1d(col0))
    mirror = np.broadcast_to(np.asarray(mirror, dtype=bool), row0.shape)
    R, C = image.shape[-2:]
    pad_r, pad_c = rows, cols
    padded = np.full(image.shape[:-2] + (R + 2 * pad_r, C + 2 * pad_c), fill, dtype=image.dtype)
    padded[..., pad_r : pad_r + R, pad_c : pad_c + C] = image
    # gather index grids (n, rows, cols): one fancy-indexing pass for every window
    rr = np.clip(row0[:, None] + pad_r + np.arange(rows)[None, :], 0, R + 2 * pad_r - 1)
    cc = np.clip(col0[:, None] + pad_c + np.arange(cols)[None, :], 0, C + 2 * pad_c - 1)
    rr = np.where(mirror[:, None], rr[:, ::-1], rr)
    cc = np.where(mirror[:, None], cc[:, ::-1], cc)
    out = padded[..., rr[:, :, None], cc[:, None, :]]  # (..., n, rows, cols)
    out = np.moveaxis(out, -3, 0) if image.ndim > 2 else out
    return out[0] if single else out

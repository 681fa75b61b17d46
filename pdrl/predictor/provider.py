"""``PredictedProvider``: the neighbours' (P_LK, P_RLC, P_LLC, TTLC) from a trained predictor.

Works from the env's :class:`pdrl.sim.intention.History` alone (every vehicle, the
ego included, every 0.2 s), so it serves replayed and reactive traffic alike.
Per decision the targets' rows, rasters and state vectors come from compiled
(numba) passes over the stacked history, and go through the network in one
batched forward pass.

A target seen in fewer snapshots than the model's history (a short history at
the episode start, or a vehicle that just appeared) has its oldest available
snapshot repeated in place of the missing ones. A target missing from every
snapshot gets ``EMPTY_FEATURES``. The TTLC returned is the expectation over the
classes: ``P_LK * HORIZON + (1 - P_LK) * TTLC_pred``, so it is HORIZON where no
lane change is expected, like the ground truth.
"""

from __future__ import annotations

import json
from pathlib import Path

import numba
import numpy as np
import torch
from threadpoolctl import ThreadpoolController

from pdrl.predictor import bev as bevmod
from pdrl.predictor.checkpoint import load_checkpoint
from pdrl.predictor.dataset import RADAR_RANGE, STATE_DIM
from pdrl.predictor.model import InferenceCNN
from pdrl.sim.history import NO_VEHICLE, History
from pdrl.sim.intention import EMPTY_FEATURES, HORIZON, N_FEATURES
from sumo_net import LANE_WIDTH


@numba.njit(cache=True, nogil=True)
def _history_rows(ids, start, tid, F):  # noqa: ANN001 - numba
    """Per target (ids ``tid``) and history frame: the snapshot it reads (``src``) and the target's
    row there (``trow``), for snapshots stacked end to end (snapshot s at rows start[s]:start[s+1]).
    A short history repeats its oldest snapshot, a target first seen later repeats its first
    sighting, and one missing from a later snapshot keeps its last seen row. ``present``: seen at
    all."""
    n, S = tid.shape[0], start.shape[0] - 1
    where = np.full((n, S), -1, dtype=np.int64)
    for s in range(S):
        for k in range(start[s], start[s + 1]):
            for i in range(n):
                if ids[k] == tid[i]:
                    where[i, s] = k
    present = np.zeros(n, dtype=np.bool_)
    src = np.zeros((n, F), dtype=np.int64)
    trow = np.zeros((n, F), dtype=np.int64)
    for i in range(n):
        first = -1
        for s in range(S):
            if where[i, s] >= 0:
                first = s
                break
        if first < 0:
            continue
        present[i] = True
        for f in range(F):
            sf = min(max(f - (F - S), 0), S - 1)
            sr = max(sf, first)
            r = where[i, sr]
            if r < 0:  # vanished: carry the previous frame forward
                sr, r = src[i, f - 1], trow[i, f - 1]
            src[i, f], trow[i, f] = sr, r
    return present, src, trow


@numba.njit(cache=True, nogil=True)
def _state_rows(out, t, c0, c1, x, y, speed, vy, lane, lanes, lane_width, radar):  # noqa: ANN001 - numba
    """``dataset.state_vector`` for targets at rows ``t``, the vehicles at rows ``c0:c1`` (the newest
    snapshot) the candidate neighbours: the same values, computed in the same order."""
    for i in range(t.shape[0]):
        k = t[i]
        tl = lane[k]
        out[i, 0] = y[k] - (tl + 0.5) * lane_width
        out[i, 1] = vy[k]
        out[i, 2] = speed[k] / 10.0
        out[i, 3] = 1.0 if tl == 0 else 0.0
        out[i, 4] = 1.0 if tl == lanes - 1 else 0.0
        dist = np.full(6, np.inf)
        best = np.zeros(6)
        for j in range(c0, c1):
            rel = lane[j] - tl
            dx = x[j] - x[k]
            adx = abs(dx)
            if j == k or adx > radar or abs(rel) > 1:
                continue
            slot = 2 * (1 - rel) + (1 if dx < 0 else 0)
            if adx <= dist[slot]:  # the nearest; ties: the last, as state_vector
                dist[slot] = adx
                best[slot] = speed[j] - speed[k]
        for slot in range(6):
            have = np.isfinite(dist[slot])
            out[i, 5 + 3 * slot] = (dist[slot] if have else radar) / 100.0
            out[i, 6 + 3 * slot] = (best[slot] if have else 0.0) / 10.0
            out[i, 7 + 3 * slot] = 1.0 if have else 0.0


class _Head:
    """:class:`InferenceCNN`'s layers after the convolutions, in numpy: the same function (to float
    rounding) at a fraction of torch's per-call overhead on six samples. Each quadrant's pooled
    features are one gather of its pooling windows' cells (a window padded by repeating a cell: the
    max is unchanged) and a max, projected by its own block of ``InferenceCNN.w_proj`` (the
    quadrants as one batched product, not the block-sparse whole: a fifth of the weights to read)."""

    def __init__(self, net: InferenceCNN) -> None:
        b = {k: v.detach().numpy().copy() for k, v in net.named_buffers()}
        self.w = b
        d = self.d = net.cfg.dim
        c2 = self.c2 = net.cfg.c2
        fr, fc = net.fr, net.fc
        self.hr, self.hc = fr // 2, fc // 2
        pr, pc = net.pooled  # cells per quadrant (the quadrant itself when not pooled)

        def windows(n_in: int, n_out: int) -> list[np.ndarray]:  # torch's adaptive pooling windows
            return [np.arange((i * n_in) // n_out, -(-((i + 1) * n_in) // n_out)) for i in range(n_out)]

        if net.pool:
            rows, cols = windows(fr, 2 * pr), windows(fc, 2 * pc)
        else:
            rows, cols = [np.array([r]) for r in range(fr)], [np.array([c]) for c in range(fc)]
        k = max(r.size for r in rows) * max(c.size for c in cols)
        gather, blocks = [], []
        for q, (ro, co) in enumerate(((pr, pc), (0, pc), (pr, 0), (0, 0))):  # QUADRANTS; top = left
            cells, rows_in_proj = [], []
            for ch in range(c2):  # the model's order of a quadrant's features: (c2, pr, pc)
                for i in range(ro, ro + pr):
                    for j in range(co, co + pc):
                        win = (ch * fr * fc + rows[i][:, None] * fc + cols[j][None, :]).ravel()
                        cells.append(np.resize(win, k))
                        rows_in_proj.append((ch * 2 * pr + i) * 2 * pc + j)
            gather.append(np.stack(cells))
            blocks.append(b["w_proj"][rows_in_proj, q * d : (q + 1) * d])
        self.gather = np.stack(gather)  # (4, c2 pr pc, k): flat indices into the feature map
        self.w_quad = np.ascontiguousarray(np.stack(blocks))  # (4, c2 pr pc, d)
        self.b_quad = b["b_proj"][: 4 * d].reshape(4, 1, d).copy()
        n_pooled = c2 * 4 * pr * pc
        self.w_target = np.ascontiguousarray(b["w_proj"][n_pooled:, 4 * d :])  # the 2 x 2 centre cells
        self.b_target = b["b_proj"][4 * d :].copy()
        self.track = net.cfg.track_span if net.cfg.track_cols else None
        self.state_enc = net.state_enc

    def __call__(
        self, f: np.ndarray, state: np.ndarray | None, x: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Feature map ``f``, state vector, and the raster ``x`` as (B, channels, rows, cols) (read by
        the track branch only)."""
        w, d, B = self.w, self.d, f.shape[0]
        hr, hc = self.hr, self.hc
        pooled = f.reshape(B, -1)[:, self.gather].max(axis=3)  # (B, 4, c2 pr pc)
        q = np.matmul(pooled.transpose(1, 0, 2), self.w_quad)  # (4, B, d)
        q += self.b_quad
        np.maximum(q, 0.0, out=q)
        q = q.transpose(1, 0, 2)  # (B, 4, d)
        t = f[:, :, hr - 1 : hr + 1, hc - 1 : hc + 1].reshape(B, -1) @ self.w_target
        t += self.b_target
        np.maximum(t, 0.0, out=t)
        a = (q.reshape(B * 4, d) @ w["w_k"]).reshape(B, 4, d)
        a += w["b_k"]
        a += (t @ w["w_q"])[:, None, :]
        score = (np.tanh(a, out=a) @ w["w_v"]).reshape(B, 4)
        score = np.exp(score - score.max(axis=1, keepdims=True))
        att = score / score.sum(axis=1, keepdims=True)
        ctx = np.matmul(att[:, None, :], q).reshape(B, d)
        parts = [t, ctx]
        if self.track is not None:  # model.track_profiles
            a0, a1 = self.track
            assert x is not None  # the caller passes the raster whenever there is a track branch
            m = x[:, :-1, :, a0:a1].sum(axis=3)
            m /= m.sum(axis=2, keepdims=True) + np.float32(1e-3)
            tr = m.reshape(B, -1) @ w["w_tr"]
            tr += w["b_tr"]
            parts.append(np.maximum(tr, 0.0, out=tr))
        if state is not None:
            if self.state_enc:
                se = state @ w["w_se"]
                se += w["b_se"]
                state = np.maximum(se, 0.0, out=se)
            parts.append(state)
        h = np.concatenate(parts, axis=1) @ w["w_h"]
        h += w["b_h"]
        np.maximum(h, 0.0, out=h)
        out = h @ w["w_out"]
        out += w["b_out"]
        logit = out[:, :3]
        e = np.exp(logit - logit.max(axis=1, keepdims=True))
        return e / e.sum(axis=1, keepdims=True), np.clip(out[:, 3], 0.0, HORIZON)


class _Convs:
    """:class:`InferenceCNN`'s convolutions (ReLU after each) in numpy, on the tiled raster of
    :func:`bev.render_history`: the first (patchifying: kernel = stride, no padding) is one matrix
    product over the raster's rows of patches, the others are matrix products over strided views
    of their padded, channels-last input. The same function as torch's (to float rounding) at
    about half its per-call cost on batches of 1-6. ``x`` (B, rows / th, cols / tw, channels * th *
    tw) -> feature map (B, c2, fr, fc)."""

    def __init__(self, net: InferenceCNN) -> None:
        ws = [getattr(net, f"w{i}").detach().numpy() for i in range(len(net.conv_args))]
        bs = [getattr(net, f"b{i}").detach().numpy().copy() for i in range(len(net.conv_args))]
        (stride0, pad0), w0 = net.conv_args[0], ws[0]
        if tuple(stride0) != tuple(w0.shape[2:]) or tuple(pad0) != (0, 0):
            raise ValueError(f"_Convs: the first convolution must patchify (kernel = stride, no padding), got "
                             f"kernel {tuple(w0.shape[2:])}, stride {tuple(stride0)}, padding {tuple(pad0)}")  # fmt: skip
        self.tiles = (int(stride0[0]), int(stride0[1]))
        self.w0 = np.ascontiguousarray(w0.transpose(1, 2, 3, 0).reshape(-1, w0.shape[0]))  # (C th tw, c1)
        self.b0 = bs[0]
        self.layers = []
        for (stride, pad), w, b in zip(net.conv_args[1:], ws[1:], bs[1:], strict=True):
            if stride[0] != stride[1] or pad[0] != pad[1] or w.shape[2] != w.shape[3]:
                raise ValueError(f"_Convs: square kernels, strides and paddings only, got {w.shape}, {stride}, {pad}")
            wm = np.ascontiguousarray(w.transpose(2, 3, 1, 0).reshape(-1, w.shape[0]))  # (k k cin, cout)
            self.layers.append((wm, b, int(w.shape[2]), int(stride[0]), int(pad[0])))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        B, H, W, _ = x.shape
        f = x.reshape(B * H * W, -1) @ self.w0
        f += self.b0
        f = np.maximum(f, 0.0, out=f).reshape(B, H, W, -1)
        for wm, b, k, st, pd in self.layers:
            H, W, C = f.shape[1:]
            fp = np.zeros((B, H + 2 * pd, W + 2 * pd, C), np.float32)
            fp[:, pd : pd + H, pd : pd + W] = f
            Ho, Wo = (H + 2 * pd - k) // st + 1, (W + 2 * pd - k) // st + 1
            s0, s1, s2, s3 = fp.strides
            cols = np.lib.stride_tricks.as_strided(fp, (B, Ho, Wo, k, k, C), (s0, st * s1, st * s2, s1, s2, s3))
            f = cols.reshape(B * Ho * Wo, k * k * C) @ wm
            f += b
            f = np.maximum(f, 0.0, out=f).reshape(B, Ho, Wo, -1)
        return np.ascontiguousarray(f.transpose(0, 3, 1, 2))


def _numpy_blas() -> list:
    """threadpoolctl controllers of the BLAS numpy itself links (the one in its wheel's
    ``numpy.libs``), none when it cannot be told apart. Not every BLAS in the process: libsumo
    ships two OpenBLAS builds, and setting their thread counts changes torch's OpenMP threads (a
    predicted cell after any other cell in a sweep worker trained 5x slower, its learner on two
    spinning threads)."""
    root = Path(np.__file__).resolve().parent
    dirs = (root, root.parent / f"{root.name}.libs")
    return [c for c in ThreadpoolController().select(user_api="blas").lib_controllers
            if any(Path(c.filepath).resolve().is_relative_to(d) for d in dirs)]


class PredictedProvider:
    """IntentionProvider backed by an attention-CNN checkpoint (``pdrl predictor train``)."""

    name = "predicted"

    def __init__(
        self, checkpoint_path: str | Path, *, threads: int | None = None, lanes: int | None = None
    ) -> None:
        """``threads``: set torch's CPU threads (process-wide) when given (the forward pass itself is
        numpy, on one BLAS thread). ``lanes``: lane count
        when no scenario manifest says it (default: read at reset, else 3)."""
        self.checkpoint_path = Path(checkpoint_path)
        self.model, self.bev, payload = load_checkpoint(self.checkpoint_path)
        net = InferenceCNN(self.model)
        self.convs = _Convs(net)
        # The matrix products are small: one BLAS thread is fastest (and the budget is one core).
        self._blas = _numpy_blas()
        self.head = _Head(net)
        self.epoch = payload.get("epoch")
        if threads is not None:
            torch.set_num_threads(threads)
        self._default_lanes = lanes
        self.lanes = lanes if lanes is not None else 3
        th, tw = self.convs.tiles
        C, R, W = self.bev.shape
        self._buf = np.zeros((6, R // th, W // tw, C * th * tw), dtype=np.float32)  # tiled rasters

    def reset(self, scenario_dir: str, seed: int | None = None) -> None:
        m = Path(scenario_dir) / "manifest.json"
        if self._default_lanes is None and m.exists():
            self.lanes = int(json.loads(m.read_text()).get("lanes", 3))

    def rasters(self, history: History, target_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rasters of the targets present in the history: (m, channels, rows, cols) and the slot of
        each (int64 (m,))."""
        x, slots, _ = self.inputs(history, target_ids, with_state=False)
        return bevmod.tiled_to_planes(self.bev, x, self.convs.tiles), slots

    def inputs(
        self, history: History, target_ids: np.ndarray, *, with_state: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """What the network reads for the targets present in the history: their rasters, tiled
        (m, rows / th, cols / tw, channels * th * tw) for ``_Convs`` (``bev.tiled_to_planes`` turns
        them into :meth:`rasters`), the slot of each (int64 (m,)) and, ``with_state``, their state
        vectors (float32 (m, STATE_DIM)) at the newest snapshot."""
        target_ids = np.asarray(target_ids, dtype=np.int64).ravel()
        F = self.bev.frames
        ids, start, st, lane = history.stacked(F)
        S = start.size - 1
        if S == 0:
            return self._buf[:0], np.zeros(0, np.int64), None
        x, y, speed, vy, length, width = st
        slots = np.flatnonzero(target_ids != NO_VEHICLE)
        present, src, trow = _history_rows(ids, start, target_ids[slots], F)
        slots, src, trow = slots[present], src[present], trow[present]
        m = slots.size
        if m == 0:
            return self._buf[:0], slots, None
        out = bevmod.render_history(self.bev, self._buf[:m], x, y, length, width, start, src, trow,
                                    y[trow[:, -1]], self.lanes, self.convs.tiles)  # fmt: skip
        state = None
        if with_state:  # the state vector at the newest snapshot (candidates: its vehicles)
            state = np.empty((m, STATE_DIM), dtype=np.float32)
            _state_rows(state, trow[:, -1], int(start[S - 1]), int(start[S]), x, y, speed, vy, lane, self.lanes,
                        LANE_WIDTH, RADAR_RANGE)  # fmt: skip
        return out, slots, state

    def features(self, history: History, frame: int, target_ids: np.ndarray) -> np.ndarray:
        target_ids = np.asarray(target_ids, dtype=np.int64).ravel()
        feats = np.empty((target_ids.size, N_FEATURES), dtype=np.float32)
        feats[:] = EMPTY_FEATURES
        x, slots, state = self.inputs(history, target_ids, with_state=self.model.cfg.state_dim > 0)
        if slots.size == 0:
            return feats
        planes = bevmod.tiled_to_planes(self.bev, x, self.convs.tiles) if self.head.track is not None else None
        before = [lib.get_num_threads() for lib in self._blas]
        for lib in self._blas:
            lib.set_num_threads(1)
        try:
            prob, ttlc = self.head(self.convs(x), state, planes)
        finally:
            for lib, n in zip(self._blas, before, strict=True):
                lib.set_num_threads(n)
        feats[slots, :3] = prob
        feats[slots, 3] = np.minimum(
            np.maximum(prob[:, 0] * HORIZON + (1.0 - prob[:, 0]) * ttlc, 0.0), HORIZON
        )
        return feats

"""The attention CNN: lane-change intention (LK / RLC / LLC) and TTLC from the bird's-eye input.

After Mozaffari et al. (IEEE T-IV 2022), sized for a 2 ms decision on one core:

- feature extractor: a patchifying first convolution (kernel = stride, by
  default 1 m across x 4 m along per cell), then two 3 x 3 convolutions (the second
  strided), ReLU;
- the feature map is cut into the four quadrants around the target (the
  window's centre): front-right, front-left, back-right, back-left; each
  quadrant is flattened and projected (its own weights) to a ``dim`` vector;
- the target's own features (the feature cells around the centre) form the
  query of an additive attention over the four quadrants;
- the attended context and the target features (optionally with the state
  vector of the MLP baseline, ``state_dim``) feed two heads: 3-class logits
  (cross-entropy) and the TTLC (s; MSE on lane-change samples), linear while
  training and clamped to [0, HORIZON] in eval mode.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import torch
from torch import nn

from pdrl.sim.intention import HORIZON

QUADRANTS = ("front-right", "front-left", "back-right", "back-left")


@dataclass(frozen=True)
class ModelConfig:
    """Sizes of the attention CNN."""

    channels: int = 11
    """Input channels (history frames + lane lines)."""
    rows: int = 40
    """Input rows (across the road)."""
    cols: int = 128
    """Input columns (along the road)."""
    c1: int = 16
    """Channels of the first (patchifying) convolution."""
    c2: int = 32
    """Channels of the second and third convolutions."""
    patch_rows: int = 2
    """Kernel and stride of the first convolution across the road (pixels)."""
    patch_cols: int = 4
    """Kernel and stride of the first convolution along the road (pixels)."""
    dim: int = 64
    """Width of the quadrant, target and hidden features."""
    quadrant_pool: tuple[int, int] | None = None
    """Max-pool each quadrant to (rows, cols) cells before its projection (fewer weights, less
    memorising); None: project the whole quadrant."""
    dropout: float = 0.0
    """Dropout on the quadrant, target and hidden features while training."""
    state_dim: int = 0
    """Length of an optional state vector (``dataset.state_vector``) joined to the heads' input;
    0: the raster only."""
    track_cols: int = 0
    """Track branch: the raster's middle ``track_cols`` columns (the target's own box) of every
    occupancy channel summed along the road and normalised over the rows, i.e. the target's lateral
    profile at each history frame, projected to ``track_dim`` (ReLU) and joined to the heads'
    input; 0: no track branch."""
    track_dim: int = 32
    """Width of the track branch's features."""
    state_hidden: int = 0
    """Encode the state vector with a ``state_hidden``-wide ReLU layer (the state MLP's first layer)
    before joining it; 0: join the raw state vector."""

    def __post_init__(self) -> None:
        # patch, then stride 2, then two halves per axis, and 2 x 2 target cells in the middle
        for name, size, patch in (("rows", self.rows, self.patch_rows), ("cols", self.cols, self.patch_cols)):
            if size % (patch * 4) or size < patch * 8:
                raise ValueError(
                    f"ModelConfig: {name} ({size}) must be a multiple of {patch * 4} and >= {patch * 8} "
                    f"(patch {patch} x stride 2 x two quadrants)"
                )

        if not 0 <= self.track_cols <= self.cols or self.track_cols % 2 or self.track_dim < 1:
            raise ValueError(
                f"ModelConfig: track_cols ({self.track_cols}) must be even and in [0, cols], track_dim >= 1"
            )

    @property
    def track_span(self) -> tuple[int, int]:
        """First and last + 1 column of the track branch's strip."""
        return self.cols // 2 - self.track_cols // 2, self.cols // 2 + self.track_cols // 2

    def to_dict(self) -> dict:
        d = asdict(self)
        d["quadrant_pool"] = None if self.quadrant_pool is None else list(self.quadrant_pool)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ModelConfig:
        unknown = set(d) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"ModelConfig: unknown fields {sorted(unknown)}")
        d = dict(d)
        if d.get("quadrant_pool") is not None:
            d["quadrant_pool"] = tuple(d["quadrant_pool"])
        return cls(**d)


class AttentionCNN(nn.Module):
    def __init__(self, cfg: ModelConfig = ModelConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        p = (cfg.patch_rows, cfg.patch_cols)
        self.features = nn.Sequential(
            nn.Conv2d(cfg.channels, cfg.c1, p, stride=p),
            nn.ReLU(),
            nn.Conv2d(cfg.c1, cfg.c2, 3, stride=2, padding=1),
            nn.ReLU(),
            nn.Conv2d(cfg.c2, cfg.c2, 3, padding=1),
            nn.ReLU(),
        )
        self.fr, self.fc = cfg.rows // (2 * p[0]), cfg.cols // (2 * p[1])  # feature map size
        qr, qc = self.fr // 2, self.fc // 2
        if cfg.quadrant_pool is not None:
            qr, qc = (int(v) for v in cfg.quadrant_pool)
        qdim = cfg.c2 * qr * qc
        self.quad_w = nn.Parameter(torch.randn(4, qdim, cfg.dim) / qdim**0.5)
        self.quad_b = nn.Parameter(torch.zeros(4, cfg.dim))
        self.target = nn.Linear(cfg.c2 * 4, cfg.dim)  # the 2 x 2 cells around the centre
        self.att_q = nn.Linear(cfg.dim, cfg.dim, bias=False)
        self.att_k = nn.Linear(cfg.dim, cfg.dim)
        self.att_v = nn.Linear(cfg.dim, 1, bias=False)
        self.drop = nn.Dropout(cfg.dropout)
        track = cfg.track_dim if cfg.track_cols else 0
        if cfg.track_cols:
            self.track = nn.Linear((cfg.channels - 1) * cfg.rows, cfg.track_dim)
        state = cfg.state_hidden if cfg.state_dim and cfg.state_hidden else cfg.state_dim
        if cfg.state_dim and cfg.state_hidden:
            self.state_enc = nn.Linear(cfg.state_dim, cfg.state_hidden)
        self.hidden = nn.Sequential(
            nn.Linear(2 * cfg.dim + track + state, cfg.dim), nn.ReLU(), nn.Dropout(cfg.dropout)
        )
        self.cls = nn.Linear(cfg.dim, 3)
        self.ttlc = nn.Linear(cfg.dim, 1)

    def forward(
        self, x: torch.Tensor, state: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``x`` (B, channels, rows, cols) [, ``state`` (B, state_dim)] -> logits (B, 3), TTLC (B,) in s,
        attention (B, 4)."""
        if (state is None) != (self.cfg.state_dim == 0):
            raise ValueError(
                f"AttentionCNN: state_dim is {self.cfg.state_dim}; pass state= exactly when it is > 0"
            )
        f = self.features(x)  # (B, c2, fr, fc)
        B = f.shape[0]
        hr, hc = self.fr // 2, self.fc // 2
        # rows: top = left (y up); cols: right = front
        quads = torch.stack(
            [
                f[:, :, hr:, hc:],  # front-right
                f[:, :, :hr, hc:],  # front-left
                f[:, :, hr:, :hc],  # back-right
                f[:, :, :hr, :hc],  # back-left
            ],
            dim=1,
        )  # (B, 4, c2, hr, hc)
        if self.cfg.quadrant_pool is not None:
            quads = nn.functional.adaptive_max_pool2d(quads.flatten(0, 1), tuple(self.cfg.quadrant_pool))
        quads = quads.reshape(B, 4, -1)
        q = torch.relu(
            torch.bmm(quads.transpose(0, 1), self.quad_w).transpose(0, 1) + self.quad_b
        )  # (B, 4, dim)
        t = torch.relu(self.target(f[:, :, hr - 1 : hr + 1, hc - 1 : hc + 1].reshape(B, -1)))  # (B, dim)
        score = self.att_v(torch.tanh(self.att_k(q) + self.att_q(t)[:, None, :])).squeeze(-1)  # (B, 4)
        att = torch.softmax(score, dim=1)
        ctx = (att[:, :, None] * q).sum(dim=1)
        t, ctx = self.drop(t), self.drop(ctx)
        parts = [t, ctx]
        if self.cfg.track_cols:
            a, b = self.cfg.track_span
            parts.append(self.drop(torch.relu(self.track(track_profiles(x, a, b)))))
        if state is not None:
            parts.append(torch.relu(self.state_enc(state)) if self.cfg.state_hidden else state)
        h = self.hidden(torch.cat(parts, dim=1))
        ttlc = 0.5 * HORIZON + self.ttlc(h).squeeze(-1)  # linear while training: no saturated gradient
        if not self.training:
            ttlc = ttlc.clamp(0.0, HORIZON)
        return self.cls(h), ttlc, att


def track_profiles(x: torch.Tensor, a: int, b: int) -> torch.Tensor:
    """(B, frames * rows): per occupancy channel, the occupancy of columns ``a:b`` summed along the
    road and normalised over the rows, i.e. the lateral distribution of the target's box at every
    history frame (a linear layer reads its centre exactly, however much of the box the columns
    hold)."""
    m = x[:, :-1, :, a:b].sum(dim=3)
    return (m / (m.sum(dim=2, keepdim=True) + 1e-3)).flatten(1)


def loss_fn(
    logits: torch.Tensor, ttlc_pred: torch.Tensor, label: torch.Tensor, ttlc: torch.Tensor, ttlc_weight: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Cross-entropy + ``ttlc_weight`` x MSE of the TTLC on lane-change samples (label != 0)."""
    ce = nn.functional.cross_entropy(logits, label)
    lc = label != 0
    if lc.any():
        mse = ((ttlc_pred[lc] - ttlc[lc]) ** 2).mean()
    else:
        mse = logits.new_zeros(())
    return ce + ttlc_weight * mse, ce, mse


class InferenceCNN(nn.Module):
    """:class:`AttentionCNN` in eval mode with its head folded into a few matrix products: the same
    function (to float rounding), for the env's per-decision calls.

    Pooling each quadrant (half of an even-sized map per axis) to (pr, pc) cells equals pooling the
    whole map to (2 pr, 2 pc): adaptive pooling's windows of 2h cells to 2p are those of h to p,
    twice. So one pooling call serves the four quadrants, and their projections and the target's
    become one matrix product over the pooled map (a block-sparse weight: each quadrant's cells feed only its own 64 outputs),
    the classification and TTLC heads one more. No autograd state: every tensor is a buffer."""

    # buffers registered in __init__ (w{i}, b{i} of the convolutions are read with getattr)
    w_proj: torch.Tensor
    b_proj: torch.Tensor
    w_k: torch.Tensor
    b_k: torch.Tensor
    w_q: torch.Tensor
    w_v: torch.Tensor
    w_se: torch.Tensor
    b_se: torch.Tensor
    w_tr: torch.Tensor
    b_tr: torch.Tensor
    w_h: torch.Tensor
    b_h: torch.Tensor
    w_out: torch.Tensor
    b_out: torch.Tensor

    def __init__(self, model: AttentionCNN) -> None:
        super().__init__()
        cfg = self.cfg = model.cfg
        self.fr, self.fc = model.fr, model.fc
        hr, hc = self.fr // 2, self.fc // 2
        pr, pc = (hr, hc) if cfg.quadrant_pool is None else (int(v) for v in cfg.quadrant_pool)
        self.pool = cfg.quadrant_pool is not None
        self.pooled = (pr, pc)
        d, c2 = cfg.dim, cfg.c2
        with torch.no_grad():
            convs = [m for m in model.features if isinstance(m, nn.Conv2d)]
            for i, cv in enumerate(convs):
                self.register_buffer(f"w{i}", cv.weight.detach().clone())
                assert cv.bias is not None  # the model's convolutions have biases
                self.register_buffer(f"b{i}", cv.bias.detach().clone())
            self.conv_args = [(cv.stride, cv.padding) for cv in convs]
            qw = model.quad_w.detach().reshape(4, c2, pr, pc, d)
            wq = torch.zeros(c2, 2 * pr, 2 * pc, 4, d)  # rows: the flattened (c2, 2 pr, 2 pc) pooled map
            # quadrant k (QUADRANTS order): its (row, column) offset; top = left, right = front
            for k, (ro, co) in enumerate(((pr, pc), (0, pc), (pr, 0), (0, 0))):
                wq[:, ro : ro + pr, co : co + pc, k] = qw[k]
            wq = wq.reshape(c2 * 4 * pr * pc, 4 * d)
            wt = model.target.weight.detach().T  # (c2 * 4, d)
            w = torch.zeros(wq.shape[0] + wt.shape[0], 5 * d)
            w[: wq.shape[0], : 4 * d] = wq
            w[wq.shape[0] :, 4 * d :] = wt
            self.register_buffer("w_proj", w)
            self.register_buffer(
                "b_proj", torch.cat([model.quad_b.detach().reshape(-1), model.target.bias.detach()])
            )
            self.register_buffer("w_k", model.att_k.weight.detach().T.contiguous())
            self.register_buffer("b_k", model.att_k.bias.detach().clone())
            self.register_buffer("w_q", model.att_q.weight.detach().T.contiguous())
            self.register_buffer("w_v", model.att_v.weight.detach().reshape(-1, 1).clone())
            self.state_enc = bool(cfg.state_dim and cfg.state_hidden)
            if self.state_enc:
                self.register_buffer("w_se", model.state_enc.weight.detach().T.contiguous())
                self.register_buffer("b_se", model.state_enc.bias.detach().clone())
            hidden = model.hidden[0]
            assert isinstance(hidden, nn.Linear)
            if cfg.track_cols:
                self.register_buffer("w_tr", model.track.weight.detach().T.contiguous())
                self.register_buffer("b_tr", model.track.bias.detach().clone())
            self.register_buffer("w_h", hidden.weight.detach().T.contiguous())
            self.register_buffer("b_h", hidden.bias.detach().clone())
            self.register_buffer(
                "w_out", torch.cat([model.cls.weight, model.ttlc.weight]).detach().T.contiguous()
            )
            self.register_buffer(
                "b_out", torch.cat([model.cls.bias, model.ttlc.bias + 0.5 * HORIZON]).detach().clone()
            )
        self.eval()

    def forward(
        self, x: torch.Tensor, state: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``x`` (B, channels, rows, cols) [, ``state``] -> class probabilities (B, 3), TTLC (B,) in
        [0, HORIZON] s."""
        F = nn.functional
        f = x
        for i, (stride, padding) in enumerate(self.conv_args):
            f = torch.relu_(F.conv2d(f, getattr(self, f"w{i}"), getattr(self, f"b{i}"), stride, padding))
        B = f.shape[0]
        d = self.cfg.dim
        hr, hc = self.fr // 2, self.fc // 2
        p = F.adaptive_max_pool2d(f, (2 * self.pooled[0], 2 * self.pooled[1])) if self.pool else f
        p = p.reshape(B, -1)
        centre = f[:, :, hr - 1 : hr + 1, hc - 1 : hc + 1].reshape(B, -1)
        qt = torch.relu_(torch.addmm(self.b_proj, torch.cat([p, centre], dim=1), self.w_proj))
        q, t = qt[:, : 4 * d].reshape(B, 4, d), qt[:, 4 * d :]
        a = torch.addmm(self.b_k, q.reshape(B * 4, d), self.w_k).reshape(B, 4, d) + (t @ self.w_q)[:, None, :]
        att = torch.softmax(torch.tanh_(a).reshape(B * 4, d).mm(self.w_v).reshape(B, 4), dim=1)
        ctx = torch.bmm(att[:, None, :], q).reshape(B, d)
        parts = [t, ctx]
        if self.cfg.track_cols:
            m = track_profiles(x, *self.cfg.track_span)
            parts.append(torch.relu_(torch.addmm(self.b_tr, m, self.w_tr)))
        if state is not None:
            parts.append(torch.relu_(torch.addmm(self.b_se, state, self.w_se)) if self.state_enc else state)
        hin = torch.cat(parts, dim=1)
        out = torch.addmm(self.b_out, torch.relu_(torch.addmm(self.b_h, hin, self.w_h)), self.w_out)
        return torch.softmax(out[:, :3], dim=1), out[:, 3].clamp(0.0, HORIZON)

"""Two baselines for the predictor's report, on the same samples.

- :class:`Kinematic`: the target's lateral position and velocity at the newest
  instant extrapolated to its lane's lines; the line reached first within the
  horizon gives the class and the time to reach it the TTLC. A dead band on the
  lateral speed (chosen on the training split by macro F1) separates noise from
  drift. Scores for the AUC fall linearly with the time to the line.
- :class:`StateMLP`: a small MLP on the state vector of
  :func:`pdrl.predictor.dataset.state_vector` (the target's lane offset, speeds,
  lane position and its six neighbours' gaps and relative speeds) with the same
  two heads and loss as the attention CNN.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from pdrl.predictor.dataset import LK, LLC, RLC, STATE_DIM, SampleSet
from pdrl.predictor.model import loss_fn
from pdrl.sim.intention import HORIZON
from sumo_net import LANE_WIDTH


class Kinematic:
    name = "kinematic"

    def __init__(self, dead_band: float = 0.1) -> None:
        self.dead_band = float(dead_band)
        """Lateral speeds below this (m/s) count as lane keeping."""

    @staticmethod
    def _inputs(ss: SampleSet):
        t = ss.rows[:, -1]
        return ss.y[t].astype(np.float64), ss.vy[t].astype(np.float64), ss.lane[t].astype(np.int64)

    def predict(self, ss: SampleSet) -> tuple[np.ndarray, np.ndarray]:
        y, vy, lane = self._inputs(ss)
        return self.predict_arrays(y, vy, lane, ss.lanes)

    def predict_arrays(self, y, vy, lane, lanes) -> tuple[np.ndarray, np.ndarray]:
        """Probabilities (n, 3) and TTLC (n,) from the lateral centre, speed, lane and lane count."""
        y, vy = np.asarray(y, dtype=np.float64), np.asarray(vy, dtype=np.float64)
        lane, lanes = np.asarray(lane), np.asarray(lanes)
        left_line = (lane + 1) * LANE_WIDTH
        right_line = lane * LANE_WIDTH
        moving = np.abs(vy) > self.dead_band
        with np.errstate(divide="ignore", invalid="ignore"):
            t_left = np.where(moving & (vy > 0) & (lane < lanes - 1), (left_line - y) / vy, np.inf)
            t_right = np.where(moving & (vy < 0) & (lane > 0), (right_line - y) / vy, np.inf)
        t_left, t_right = np.maximum(t_left, 0.0), np.maximum(t_right, 0.0)
        s_left = np.clip(1.0 - t_left / HORIZON, 0.0, 1.0)
        s_right = np.clip(1.0 - t_right / HORIZON, 0.0, 1.0)
        prob = np.zeros((y.size, 3))
        prob[:, LLC], prob[:, RLC] = s_left, s_right
        prob[:, LK] = np.clip(1.0 - np.maximum(s_left, s_right), 0.0, 1.0) + 1e-6
        prob /= prob.sum(axis=1, keepdims=True)
        ttlc = np.clip(np.minimum(t_left, t_right), 0.0, HORIZON)
        return prob.astype(np.float32), ttlc.astype(np.float32)

    def fit(self, ss: SampleSet, grid=(0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5)) -> Kinematic:
        from pdrl.predictor.metrics import confusion, per_class

        best = (-1.0, self.dead_band)
        for db in grid:
            self.dead_band = db
            prob, _ = self.predict(ss)
            f1 = per_class(confusion(ss.label, prob.argmax(axis=1)))["f1"].mean()
            best = max(best, (float(f1), db))
        self.dead_band = best[1]
        return self


class _MLP(nn.Module):
    def __init__(self, hidden: int = 64, inputs: int = STATE_DIM) -> None:
        super().__init__()
        self.body = nn.Sequential(nn.Linear(inputs, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU())
        self.cls = nn.Linear(hidden, 3)
        self.ttlc = nn.Linear(hidden, 1)

    def forward(self, x):
        h = self.body(x)
        ttlc = 0.5 * HORIZON + self.ttlc(h).squeeze(-1)
        return self.cls(h), ttlc if self.training else ttlc.clamp(0.0, HORIZON)


class StateMLP:
    name = "state-mlp"

    def __init__(self, *, seed: int = 0, epochs: int = 60, batch_size: int = 256, lr: float = 2e-3,
                 ttlc_weight: float = 0.5) -> None:  # fmt: skip
        self.seed, self.epochs, self.batch_size, self.lr, self.ttlc_weight = (
            seed,
            epochs,
            batch_size,
            lr,
            ttlc_weight,
        )
        self.net: _MLP | None = None

    def fit(self, train: SampleSet, validation: SampleSet | None = None) -> StateMLP:
        """Adam on the same loss as the CNN; keeps the epoch with the lowest validation loss. The input
        width is that of ``train.state()`` (any object with ``state()``, ``label``, ``ttlc``, ``len``)."""
        torch.manual_seed(self.seed)
        rng = np.random.default_rng(self.seed)
        X, y, t = (torch.from_numpy(a) for a in (train.state(), train.label, np.nan_to_num(train.ttlc)))
        net = _MLP(inputs=X.shape[1])
        opt = torch.optim.Adam(net.parameters(), lr=self.lr)
        val = validation if validation is not None and len(validation) else None
        if val is not None:
            Xv, yv, tv = (torch.from_numpy(a) for a in (val.state(), val.label, np.nan_to_num(val.ttlc)))
        best, best_state = np.inf, None
        for _ in range(self.epochs):
            net.train()
            for b in np.array_split(rng.permutation(len(y)), max(1, len(y) // self.batch_size)):
                bi = torch.from_numpy(b)
                logits, tp = net(X[bi])
                loss, _, _ = loss_fn(logits, tp, y[bi], t[bi], self.ttlc_weight)
                opt.zero_grad()
                loss.backward()
                opt.step()
            if val is not None:
                net.eval()
                with torch.no_grad():
                    logits, tp = net(Xv)
                    vloss = float(loss_fn(logits, tp, yv, tv, self.ttlc_weight)[0])
                if vloss < best:
                    best, best_state = vloss, {k: v.clone() for k, v in net.state_dict().items()}
        if best_state is not None:
            net.load_state_dict(best_state)
        self.net = net.eval()
        return self

    def predict(self, ss: SampleSet) -> tuple[np.ndarray, np.ndarray]:
        if self.net is None:
            raise RuntimeError("StateMLP.predict before fit")
        with torch.no_grad():
            logits, tp = self.net(torch.from_numpy(ss.state()))
        return torch.softmax(logits, dim=1).numpy(), tp.numpy()

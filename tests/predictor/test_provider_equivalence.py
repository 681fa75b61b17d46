"""The provider's features equal a plain reference computation (the model as first written, fed
the training rasters and state vectors) to 1e-5, so speed-ups cannot change behaviour."""

import numpy as np
import pytest
import torch
from test_provider import history_of, samples  # noqa: F401 - fixture

from pdrl.predictor.bev import tiled_to_planes
from pdrl.predictor.checkpoint import save_checkpoint
from pdrl.predictor.model import AttentionCNN
from pdrl.predictor.provider import PredictedProvider
from pdrl.predictor.train import PredictorTrainConfig
from pdrl.sim.history import NO_VEHICLE
from pdrl.sim.intention import EMPTY_FEATURES, HORIZON


def reference_forward(m: AttentionCNN, x: torch.Tensor, state: torch.Tensor | None):
    """The eval-mode forward pass op by op, as in the first version of model.py (plus the state
    encoder and the track branch)."""
    f = m.features(x)
    B = f.shape[0]
    hr, hc = m.fr // 2, m.fc // 2
    quads = torch.stack([f[:, :, hr:, hc:], f[:, :, :hr, hc:], f[:, :, hr:, :hc], f[:, :, :hr, :hc]], dim=1)
    if m.cfg.quadrant_pool is not None:
        quads = torch.nn.functional.adaptive_max_pool2d(quads.flatten(0, 1), tuple(m.cfg.quadrant_pool))
    quads = quads.reshape(B, 4, -1)
    q = torch.relu(torch.einsum("bqi,qio->bqo", quads, m.quad_w) + m.quad_b)
    t = torch.relu(m.target(f[:, :, hr - 1 : hr + 1, hc - 1 : hc + 1].reshape(B, -1)))
    score = m.att_v(torch.tanh(m.att_k(q) + m.att_q(t)[:, None, :])).squeeze(-1)
    att = torch.softmax(score, dim=1)
    ctx = (att[:, :, None] * q).sum(dim=1)
    parts = [t, ctx]
    if m.cfg.track_cols:  # the target's lateral profile per history frame, plain ops
        a, b = m.cfg.track_span
        strip = x[:, :-1, :, a:b].sum(dim=3)
        parts.append(torch.relu(m.track((strip / (strip.sum(dim=2, keepdim=True) + 1e-3)).reshape(B, -1))))
    if state is not None:
        parts.append(torch.relu(m.state_enc(state)) if m.cfg.state_hidden else state)
    h = m.hidden(torch.cat(parts, dim=1))
    ttlc = (0.5 * HORIZON + m.ttlc(h).squeeze(-1)).clamp(0.0, HORIZON)
    return m.cls(h), ttlc


@pytest.mark.parametrize("state_inputs", [True, False])
@pytest.mark.parametrize("n_snaps", [10, 4])
@pytest.mark.parametrize("track_cols", [0, 8])
def test_features_equal_the_reference(tmp_path, samples, state_inputs, n_snaps, track_cols):  # noqa: F811
    tc = PredictorTrainConfig(state_inputs=state_inputs, track_cols=track_cols)
    torch.manual_seed(1)
    model = AttentionCNN(tc.model_config())
    with torch.no_grad():  # every weight and bias non-trivial, so every path shows in the output
        for prm in model.parameters():
            prm.copy_(torch.randn_like(prm) * (0.5 / max(1, prm[0].numel()) ** 0.5))
    save_checkpoint(tmp_path / "m.pt", model, tc, {"epoch": 1})
    p = PredictedProvider(tmp_path / "m.pt")
    ref_model = model.eval()
    ss = samples
    checked = 0
    for i in np.linspace(0, len(ss) - 1, 6).astype(int):
        h = history_of(ss, i, n=n_snaps)
        tid = int(ss.track[i])
        others = [int(v) for v in h.latest.ids if v != tid][:3]
        targets = np.array(([NO_VEHICLE, tid, *others] + [NO_VEHICLE] * 6)[:6])
        got = p.features(h, -1, targets)
        x, slots, state = p.inputs(h, targets, with_state=state_inputs)
        x = tiled_to_planes(p.bev, x, p.convs.tiles)  # the provider draws patch-major tiles
        if n_snaps == 10:  # full histories: the rasters are the training ones
            own = np.flatnonzero(targets == tid)
            np.testing.assert_allclose(
                x[np.flatnonzero(slots == own[0])[0]], ss.bev([i], p.bev)[0], atol=1e-6
            )
        with torch.inference_mode():
            logits, ttlc = reference_forward(
                ref_model,
                torch.from_numpy(x.copy()),
                None if state is None else torch.from_numpy(state.copy()),
            )
        prob = torch.softmax(logits, dim=1).numpy()
        want = np.tile(EMPTY_FEATURES, (6, 1))
        want[slots, :3] = prob
        want[slots, 3] = np.clip(prob[:, 0] * HORIZON + (1 - prob[:, 0]) * ttlc.numpy(), 0, HORIZON)
        np.testing.assert_allclose(got, want, atol=1e-5)
        assert np.ptp(got[slots, :3]) > 1e-3  # not a constant answer
        checked += slots.size
    assert checked >= 12

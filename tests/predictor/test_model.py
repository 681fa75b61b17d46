"""The attention CNN overfits a tiny batch; checkpoints round-trip and foreign files are refused."""

import numpy as np
import pytest
import torch

from pdrl.predictor.bev import BevConfig
from pdrl.predictor.checkpoint import load_checkpoint, save_checkpoint
from pdrl.predictor.dataset import load_split
from pdrl.predictor.model import AttentionCNN, ModelConfig, loss_fn
from pdrl.predictor.train import PredictorTrainConfig


def test_shapes_and_ranges():
    pure = AttentionCNN(PredictorTrainConfig(state_inputs=False).model_config()).eval()
    hybrid = AttentionCNN(PredictorTrainConfig(state_inputs=True).model_config()).eval()
    x = torch.rand(3, *PredictorTrainConfig().bev.shape)
    for logits, ttlc, att in (pure(x), hybrid(x, torch.rand(3, 23))):
        assert logits.shape == (3, 3) and ttlc.shape == (3,) and att.shape == (3, 4)
        assert torch.all((ttlc >= 0) & (ttlc <= 5))
        torch.testing.assert_close(att.sum(dim=1), torch.ones(3))
    with pytest.raises(ValueError, match="state"):
        hybrid(x)
    with pytest.raises(ValueError, match="multiple of"):
        ModelConfig(rows=70)


def test_overfits_a_tiny_batch(toy):
    base, cfg = toy
    ss = load_split(cfg, "train", root=base)
    rng = np.random.default_rng(0)
    idx = np.concatenate([rng.choice(np.flatnonzero(ss.label == c), 8, replace=False) for c in range(3)])
    # the default model (raster + state vector) on a small window: a fast test
    tc = PredictorTrainConfig(bev=BevConfig(behind=32.0, ahead=32.0, half_width=8.0), dropout=0.0)
    x = torch.from_numpy(ss.bev(idx, tc.bev))
    st = torch.from_numpy(ss.state(idx))
    y = torch.from_numpy(ss.label[idx])
    t = torch.from_numpy(np.nan_to_num(ss.ttlc[idx]))
    torch.manual_seed(0)
    m = AttentionCNN(tc.model_config())
    opt = torch.optim.Adam(m.parameters(), lr=3e-3)
    first = None
    for _ in range(80):
        logits, tp, _ = m(x, st)
        loss, ce, mse = loss_fn(logits, tp, y, t, 0.5)
        first = loss.item() if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    m.eval()
    with torch.no_grad():
        logits, tp, _ = m(x, st)
    assert loss.item() < 0.1 * first
    assert (logits.argmax(dim=1) == y).all()
    lc = y != 0
    assert float(torch.sqrt(((tp[lc] - t[lc]) ** 2).mean())) < 0.3


def test_checkpoint_round_trip(tmp_path):
    tc = PredictorTrainConfig(c1=8, c2=16)
    torch.manual_seed(1)
    m = AttentionCNN(tc.model_config()).eval()
    save_checkpoint(tmp_path / "best.pt", m, tc, {"epoch": 3, "config": "x"})
    m2, bev, payload = load_checkpoint(tmp_path / "best.pt")
    assert bev == tc.bev and payload["epoch"] == 3
    x, st = torch.rand(2, *bev.shape), torch.rand(2, 23)
    with torch.no_grad():
        for a, b in zip(m(x, st), m2(x, st), strict=True):
            torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_checkpoint_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="pdrl predictor train"):
        load_checkpoint(tmp_path / "missing.pt")
    torch.save({"something": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a predictor checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="not a predictor checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")
    tc = PredictorTrainConfig()
    save_checkpoint(tmp_path / "ok.pt", AttentionCNN(tc.model_config()), tc, {})
    payload = torch.load(tmp_path / "ok.pt", weights_only=True)
    payload["model"]["c2"] = 32  # declares another model than its weights
    torch.save(payload, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="weights do not match"):
        load_checkpoint(tmp_path / "bad.pt")


@pytest.mark.parametrize("pool", [(2, 3), (2, 2), (1, 1), None])
@pytest.mark.parametrize("state_dim", [0, 5])
@pytest.mark.parametrize("track_cols", [0, 8])
@pytest.mark.parametrize("state_hidden", [0, 16])
def test_inference_cnn_is_the_same_function(pool, state_dim, track_cols, state_hidden):
    from pdrl.predictor.model import InferenceCNN

    torch.manual_seed(3)
    cfg = ModelConfig(c1=8, c2=16, quadrant_pool=pool, state_dim=state_dim, track_cols=track_cols,
                      state_hidden=state_hidden)
    m = AttentionCNN(cfg).eval()
    with torch.no_grad():
        for prm in m.parameters():
            prm.add_(torch.randn_like(prm) * 0.1)  # non-zero biases
    fast = InferenceCNN(m)
    from pdrl.predictor.bev import planes_to_tiled
    from pdrl.predictor.provider import _Convs, _Head

    convs, head = _Convs(fast), _Head(fast)  # the provider's numpy path, on tiled rasters
    for B in (1, 4):
        x = torch.rand(B, 11, 40, 128)
        s = torch.randn(B, state_dim) if state_dim else None
        with torch.inference_mode():
            logits, ttlc, _ = m(x, s)
            prob, ttlc_fast = fast(x, s)
        torch.testing.assert_close(prob, torch.softmax(logits, dim=1), atol=1e-6, rtol=0)
        torch.testing.assert_close(ttlc_fast, ttlc, atol=1e-5, rtol=0)
        assert B == 1 or ttlc.std() > 0
        prob_np, ttlc_np = head(convs(planes_to_tiled(x.numpy(), convs.tiles)), None if s is None else s.numpy(),
                                x.numpy())  # fmt: skip
        np.testing.assert_allclose(prob_np, prob.numpy(), atol=1e-5, rtol=0)
        np.testing.assert_allclose(ttlc_np, ttlc.numpy(), atol=1e-4, rtol=0)

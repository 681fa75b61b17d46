"""PredictedProvider on hand-built histories: the same rasters as training, batched features."""

import numpy as np
import pytest
import torch

from highd2sumo.splits import load_config
from pdrl.predictor.checkpoint import save_checkpoint
from pdrl.predictor.dataset import DatasetConfig, build_samples, scenes_of_split
from pdrl.predictor.model import AttentionCNN
from pdrl.predictor.provider import PredictedProvider
from pdrl.predictor.train import PredictorTrainConfig
from pdrl.sim.history import EGO_ID, NO_VEHICLE, History, Snapshot
from pdrl.sim.intention import EMPTY_FEATURES, IntentionProvider


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    tc = PredictorTrainConfig()
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "best.pt"
    save_checkpoint(path, AttentionCNN(tc.model_config()), tc, {"epoch": 1})
    return path


@pytest.fixture(scope="module")
def samples(toy):
    base, cfg = toy
    c = load_config(cfg, base=base)
    return build_samples(scenes_of_split(c.scenario_dir, (1,)), DatasetConfig(balance=False))


def snapshot(ss, gframe, *, ego_of=None):
    a, b = ss.frame_start[gframe], ss.frame_start[gframe + 1]
    ids = ss.id[a:b].astype(np.int64)
    if ego_of is not None:  # the env names the ego EGO_ID
        ids = np.where(ids == ego_of, EGO_ID, ids)
    f = np.float64
    return Snapshot(time=gframe * 0.2, ids=ids, x=ss.x[a:b].astype(f), y=ss.y[a:b].astype(f),
                    speed=ss.speed[a:b].astype(f), vy=ss.vy[a:b].astype(f), length=ss.length[a:b].astype(f),
                    width=ss.width[a:b].astype(f), lane=ss.lane[a:b])  # fmt: skip


def history_of(ss, i, *, n=10, ego_of=None):
    g = np.searchsorted(ss.frame_start, ss.rows[i], side="right") - 1
    h = History(maxlen=10, period=0.2)
    for gf in g[-n:]:
        h.append(snapshot(ss, gf, ego_of=ego_of))
    return h


def test_is_an_intention_provider(checkpoint):
    p = PredictedProvider(checkpoint)
    assert isinstance(p, IntentionProvider) and p.name == "predicted"


def test_online_rasters_equal_the_training_rasters(checkpoint, samples):
    p = PredictedProvider(checkpoint)
    ss = samples
    # two targets seen at the same instant
    last = ss.rows[:, -1]
    frame_of = ss.frame
    _, first_idx, counts = np.unique(frame_of, return_index=True, return_counts=True)
    f = frame_of[first_idx[np.argmax(counts)]]
    pair = np.flatnonzero(frame_of == f)[:2]
    assert pair.size == 2
    h = history_of(ss, pair[0], ego_of=int(ss.id[last[pair[1]]]))
    targets = np.array([NO_VEHICLE, int(ss.id[last[pair[0]]]), NO_VEHICLE, EGO_ID, NO_VEHICLE, NO_VEHICLE])
    x, slots = p.rasters(h, targets)
    assert slots.tolist() == [1, 3]
    np.testing.assert_allclose(x, ss.bev(pair, p.bev), atol=1e-6)


def test_online_state_vector_equals_the_training_one(tmp_path, samples):
    tc = PredictorTrainConfig(state_inputs=True)
    save_checkpoint(tmp_path / "s.pt", AttentionCNN(tc.model_config()), tc, {"epoch": 1})
    p = PredictedProvider(tmp_path / "s.pt")
    ss = samples
    i = len(ss) // 4
    h = history_of(ss, i)
    targets = np.array([int(ss.track[i])] + [NO_VEHICLE] * 5)
    x, slots, state = p.inputs(h, targets, with_state=True)
    np.testing.assert_allclose(state, ss.state([i]), atol=1e-5)
    feats = p.features(h, -1, targets)
    np.testing.assert_allclose(feats[0, :3].sum(), 1.0, rtol=1e-5)


def test_features_batched_and_empty_slots(checkpoint, samples):
    p = PredictedProvider(checkpoint)
    ss = samples
    i = len(ss) // 2
    h = history_of(ss, i)
    tid = int(ss.track[i])
    others = [int(v) for v in h.latest.ids if v != tid][:2]
    targets = np.array([tid, NO_VEHICLE, *others, 999_999, NO_VEHICLE])
    feats = p.features(h, -1, targets)
    assert feats.shape == (6, 4) and feats.dtype == np.float32
    np.testing.assert_array_equal(feats[[1, 5]], np.tile(EMPTY_FEATURES, (2, 1)))
    np.testing.assert_array_equal(feats[4], EMPTY_FEATURES)  # not in the history at all
    np.testing.assert_allclose(feats[:, :3].sum(axis=1), 1.0, rtol=1e-5)
    assert np.all((feats[:, 3] >= 0) & (feats[:, 3] <= 5))
    # the same answer from the single-target call: the batch does not mix targets
    alone = p.features(h, -1, np.array([NO_VEHICLE] * 5 + [tid]))
    np.testing.assert_allclose(alone[5], feats[0], atol=1e-5)


def test_short_history_repeats_the_oldest_snapshot(checkpoint, samples):
    p = PredictedProvider(checkpoint)
    ss = samples
    i = len(ss) // 3
    h = history_of(ss, i, n=3)
    x, slots = p.rasters(h, np.array([int(ss.track[i])] + [NO_VEHICLE] * 5))
    full = ss.bev([i], p.bev)[0]
    for f in range(8):
        np.testing.assert_allclose(x[0, f], full[7], atol=1e-6)
    np.testing.assert_allclose(x[0, 8:], full[8:], atol=1e-6)
    empty = p.features(History(), -1, np.array([NO_VEHICLE] * 6))
    np.testing.assert_array_equal(empty, np.tile(EMPTY_FEATURES, (6, 1)))


def test_missing_or_foreign_checkpoint(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        PredictedProvider(tmp_path / "nope.pt")
    torch.save({"format": "something-else"}, tmp_path / "x.pt")
    with pytest.raises(ValueError, match="not a predictor checkpoint"):
        PredictedProvider(tmp_path / "x.pt")


"""Labels, sample extraction, balancing, splits and the cache on hand-made scenarios."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from highd2sumo.errors import ScenarioError
from pdrl.predictor import toytraffic
from pdrl.predictor.dataset import (
    LK,
    LLC,
    RLC,
    DatasetConfig,
    balance,
    build_samples,
    load_split,
    scenes_of_split,
)


def test_fixture_labels_follow_the_format(hand_scene):
    t = pq.read_table(hand_scene / "01-d2" / "trajectories.parquet").to_pandas()
    v2 = t[t.id == 2].set_index("frame")
    # the lane index of vehicle 2 rises at frame 151 (centre crosses the line halfway through 101..201)
    assert v2.lane[150] == 1 and v2.lane[151] == 2
    assert v2.manoeuvre[151] == "LLC" and v2.ttlc[151] == 0.0
    assert v2.manoeuvre[26] == "LLC" and v2.ttlc[26] == pytest.approx(5.0)
    assert v2.manoeuvre[25] == "LK" and np.isnan(v2.ttlc[25])
    assert v2.manoeuvre[152] == "LK"
    assert set(t[t.id == 3].manoeuvre) == {"LK", "RLC"}


def test_samples_at_5hz_with_full_history(hand_scene):
    ss = build_samples(scenes_of_split(hand_scene, (1,)), DatasetConfig(balance=False))
    # 300 frames at 25 Hz -> instants 1, 6, ..., 296 (60); a full 10-instant history leaves 51 per vehicle
    assert len(ss) == 3 * 51
    assert np.all(np.diff(ss.frame[ss.track == 1]) == 5)
    assert ss.frame.min() == 1 + 9 * 5
    # every history is one vehicle at consecutive instants, oldest first
    assert np.all(ss.id[ss.rows] == ss.track[:, None])
    assert np.all(np.diff(ss.x[ss.rows], axis=1) > 0)
    v2 = ss.track == 2
    # vehicle 2: LLC from frame 26 (ttlc 5.0) to 151 (ttlc 0), at 5 Hz: frames 46..151 within the history
    llc = ss.frame[v2 & (ss.label == LLC)]
    assert llc.min() == 46 and llc.max() == 151
    at = v2 & (ss.frame == 51)
    assert ss.ttlc[at][0] == pytest.approx(4.0)
    assert ss.label[v2 & (ss.frame == 156)][0] == LK
    # vehicle 3: RLC at frames 77..201 (change at 202), at 5 Hz instants 81..201
    assert (ss.label[ss.track == 3] == RLC).sum() == 25
    assert (ss.label[ss.track == 1] != LK).sum() == 0
    st = ss.state()
    assert st.shape == (len(ss), 23) and np.isfinite(st).all()


def test_balancing_is_seeded_and_balanced():
    label = np.array([LK] * 1000 + [RLC] * 100 + [LLC] * 60)
    a, b = balance(label, seed=3), balance(label, seed=3)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, balance(label, seed=4))
    counts = np.bincount(label[a], minlength=3)
    assert counts.tolist() == [80, 100, 60]
    # fewer lane keepers than the target: all kept
    few = np.array([LK] * 5 + [RLC] * 100)
    assert np.bincount(few[balance(few, seed=0)]).tolist()[0] == 5


def test_splits_cache_and_rebuild(hand_scene, tmp_path):
    # more recordings for the other splits
    for r in (2, 3):
        t = toytraffic.simulate(seconds=30, seed=r)
        toytraffic.write_scene(hand_scene / f"{r:02d}-d2", t, recording=r, direction=2, lanes=3)
    cfg = toytraffic.write_config(tmp_path / "c.toml", hand_scene, train=[1], validation=[3], test=[2])
    tr = load_split(cfg, "train", root=tmp_path)
    assert tr.scene_names == ["01-d2"]
    assert load_split(cfg, "test", root=tmp_path).scene_names == ["02-d2"]
    cache = sorted((tmp_path / "data" / "cache" / "predictor").glob("*-train-*.npz"))
    assert len(cache) == 1
    again = load_split(cfg, "train", root=tmp_path)
    np.testing.assert_array_equal(again.rows, tr.rows)
    np.testing.assert_array_equal(again.x, tr.x)
    # a changed scenario (its manifest) gives a new key and a rebuild
    m = hand_scene / "01-d2" / "manifest.json"
    man = json.loads(m.read_text())
    man["converter_version"] = "changed"
    m.write_text(json.dumps(man))
    load_split(cfg, "train", root=tmp_path)
    assert len(list((tmp_path / "data" / "cache" / "predictor").glob("*-train-*.npz"))) == 2


def test_clear_errors(hand_scene, tmp_path):
    with pytest.raises(ScenarioError, match="none of the 1 scenarios"):
        scenes_of_split(hand_scene, (7,))
    with pytest.raises(ScenarioError, match="no converted scenarios"):
        scenes_of_split(tmp_path / "nowhere", (1,))
    p = hand_scene / "01-d2" / "trajectories.parquet"
    pq.write_table(pq.read_table(p).drop(["ttlc"]), p)
    with pytest.raises(ScenarioError, match=r"trajectories.parquet: columns \['ttlc'\] missing"):
        build_samples(scenes_of_split(hand_scene, (1,)), DatasetConfig())


def test_window_shift_moves_the_picture(hand_scene):
    from pdrl.predictor.bev import BevConfig

    ss = build_samples(scenes_of_split(hand_scene, (1,)), DatasetConfig(balance=False))
    cfg = BevConfig(antialias=False)
    idx = np.arange(0, len(ss), 17)
    base = ss.bev(idx, cfg)
    np.testing.assert_array_equal(ss.bev(idx, cfg, shift=np.zeros((idx.size, 2))), base)
    # the window 3 m further forward and one row further left: the picture moves 3 columns left and
    # one row down
    moved = ss.bev(idx, cfg, shift=np.tile([3.0 / cfg.px_per_m_x, 1.0 / cfg.px_per_m_y], (idx.size, 1)))
    np.testing.assert_array_equal(moved[:, :, 1:, : cfg.cols - 3], base[:, :, :-1, 3:])


def test_a_mix_of_configs_concatenates_their_samples(hand_scene, tmp_path):
    from pdrl.predictor import bev as bevmod
    from pdrl.predictor.dataset import concat_samples

    for r in (2, 3):
        t = toytraffic.simulate(seconds=30, seed=r)
        toytraffic.write_scene(hand_scene / f"{r:02d}-d2", t, recording=r, direction=2, lanes=3)
    a = toytraffic.write_config(tmp_path / "a.toml", hand_scene, train=[1], validation=[3], test=[2])
    b = toytraffic.write_config(tmp_path / "b.toml", hand_scene, train=[2], validation=[3], test=[1])
    sa, sb = load_split(a, "train", root=tmp_path), load_split(b, "train", root=tmp_path)
    mix = concat_samples([sa, sb], ["a", "b"])
    assert len(mix) == len(sa) + len(sb) and mix.scene_names == ["a/01-d2", "b/02-d2"]
    np.testing.assert_array_equal(mix.class_counts(), sa.class_counts() + sb.class_counts())
    # every sample's inputs are those it had in its own set
    cfg = bevmod.BevConfig(frames=sa.rows.shape[1])
    na = len(sa)
    np.testing.assert_array_equal(mix.state(), np.concatenate([sa.state(), sb.state()]))
    np.testing.assert_array_equal(mix.bev(np.arange(na, len(mix)), cfg), sb.bev(np.arange(len(sb)), cfg))
    np.testing.assert_array_equal(mix.bev(np.arange(na), cfg), sa.bev(np.arange(na), cfg))
    assert list(mix.scene[na:]) == [1] * len(sb)
    with pytest.raises(ValueError, match="one name per sample set"):
        concat_samples([sa], ["a", "b"])

"""The env's LazyHistory: the stacked view the predictor reads equals the one built from Snapshots."""

import numpy as np

from pdrl.sim.history import EGO_ID, History, LazyHistory


def _state(rng, n):
    m = np.empty((6, n))
    m[0] = rng.uniform(-50, 400, n)  # x
    m[1] = rng.uniform(-1.0, 12.5, n)  # y: below the road and beyond the third lane too
    m[2:4] = rng.normal(30, 3, (2, n))
    m[4] = rng.uniform(4, 16, n)
    m[5] = rng.uniform(1.7, 2.5, n)
    return m


def test_stacked_equals_the_snapshots_and_keeps_the_newest():
    rng = np.random.default_rng(0)
    lazy, plain = LazyHistory(maxlen=10, lanes=3), History(maxlen=10)
    calls = []
    for k in range(13):  # more than maxlen: the oldest fall out
        n = int(rng.integers(1, 9))
        ids = np.append(rng.choice(100, n - 1, replace=False), EGO_ID).astype(np.int64)
        m = _state(rng, n)
        if k % 2:
            lazy.push(0.2 * k, ids, m)
        else:
            lazy.push_lazy(0.2 * k, lambda ids=ids, m=m, k=k: (calls.append(k), (ids, m))[1])
        plain.append(LazyHistory._build([0.2 * k, ids, m, None], 3))
    for last in (10, 4, 1):
        got, want = lazy.stacked(last), plain.stacked(last)
        for g, w in zip(got, want, strict=True):
            np.testing.assert_array_equal(g, w)
        assert got[1].size == last + 1 and got[0].dtype == np.int64 and got[3].dtype == np.int64
    assert sorted(set(calls)) == [4, 6, 8, 10, 12]  # only the kept lazy snapshots were assembled
    assert lazy.stacked(0)[0].size == 0 and lazy.stacked(0)[1].tolist() == [0]
    # a history of appended Snapshots (the benchmarks' and tests') gives the same view
    mixed = LazyHistory(maxlen=10, lanes=3)
    for s in plain.snapshots():
        mixed.append(s)
    for g, w in zip(mixed.stacked(10), plain.stacked(10), strict=True):
        np.testing.assert_array_equal(g, w)

"""Samples for the intention / TTLC predictor from converted scenarios.

A sample is a target vehicle at a 5 Hz instant with a full history of
``frames`` instants (2 s at the defaults) and its label at the newest instant:
``LK``, ``RLC`` or ``LLC`` (the lane change within the next 5 s, from the
``manoeuvre`` column of ``trajectories.parquet``, docs/formats.md) and, for lane
changes, the TTLC. Lane-keep samples are undersampled (seeded) to balance the
classes. Splits come from the scenario config (``[splits.predictor]``).

Storage is compact: the 5 Hz state of every vehicle (a few floats per vehicle
and instant) plus, per sample, the rows of its target. Rasters are drawn from
that on demand (:meth:`SampleSet.bev`). A split is cached as one ``.npz`` under
``data/cache/predictor/``, keyed on the scenarios' manifests and trajectory
files and the builder's settings, so it is rebuilt when the scenarios change.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from highd2sumo import scenario_format
from highd2sumo.atomic import atomic_path
from highd2sumo.errors import ScenarioError
from highd2sumo.splits import load_config
from pdrl.predictor import bev as bevmod
from pdrl.sim.intention import HORIZON
from sumo_net import LANE_WIDTH

CLASSES = ("LK", "RLC", "LLC")
"""Class order: the same as the provider's (P_LK, P_RLC, P_LLC)."""
LK, RLC, LLC = 0, 1, 2
BUILDER_VERSION = 1
TRAJ_COLUMNS = ("frame", "id", "x", "y", "speed", "vy", "lane", "manoeuvre", "ttlc", "length", "width")
RADAR_RANGE = 250.0
"""Neighbour search range of the state vector (m), as the env's radar."""
STATE_DIM = 5 + 6 * 3


@dataclass(frozen=True)
class DatasetConfig:
    """How samples are drawn from the scenarios."""

    frames: int = 10
    """History instants per sample."""
    step: int = 5
    """Recording frames between instants (25 Hz / 5 = 5 Hz)."""
    balance: bool = True
    """Undersample lane keeping to the mean count of the two lane-change classes."""
    seed: int = 0
    """Seed of the undersampling."""

    def __post_init__(self) -> None:
        if self.frames < 1 or self.step < 1:
            raise ValueError(f"DatasetConfig: frames and step must be >= 1, got {self.frames}, {self.step}")


@dataclass
class SampleSet:
    """Samples of one split over the concatenated 5 Hz tables of its scenes."""

    frame_start: np.ndarray
    """int64 (G + 1,): first row of each global 5 Hz instant (rows sorted by instant)."""
    id: np.ndarray
    x: np.ndarray
    """float32 (rows,): front bumper (m)."""
    y: np.ndarray
    speed: np.ndarray
    vy: np.ndarray
    length: np.ndarray
    width: np.ndarray
    lane: np.ndarray
    rows: np.ndarray
    """int64 (N, frames): the target's row at each history instant, oldest first."""
    label: np.ndarray
    """int64 (N,): index into CLASSES."""
    ttlc: np.ndarray
    """float32 (N,): s; NaN for LK."""
    lanes: np.ndarray
    """int64 (N,): lanes of the sample's road."""
    scene: np.ndarray
    """int64 (N,): index into scene_names."""
    frame: np.ndarray
    """int64 (N,): recording frame of the newest instant."""
    scene_names: list[str]

    def __len__(self) -> int:
        return int(self.label.size)

    @property
    def track(self) -> np.ndarray:
        return self.id[self.rows[:, -1]]

    def class_counts(self) -> np.ndarray:
        return np.bincount(self.label, minlength=len(CLASSES))

    # ---- inputs ---------------------------------------------------------------------------------
    def _frame_rows(self, gframes: np.ndarray):
        """All rows of the given global instants: (row index, position of its instant in gframes)."""
        gframes = np.asarray(gframes, dtype=np.int64).ravel()
        start = self.frame_start[gframes]
        count = self.frame_start[gframes + 1] - start
        total = int(count.sum())
        owner = np.repeat(np.arange(gframes.size), count)
        local = np.arange(total) - np.repeat(np.cumsum(count) - count, count)
        return start[owner] + local, owner

    def bev(
        self,
        idx: np.ndarray,
        cfg: bevmod.BevConfig,
        out: np.ndarray | None = None,
        shift: np.ndarray | None = None,
    ) -> np.ndarray:
        """Rasters of samples ``idx``: float32 (len(idx), channels, rows, cols). ``shift`` (len(idx), 2):
        move each sample's window centre by (dx, dy) m (training augmentation)."""
        idx = np.asarray(idx, dtype=np.int64)
        F = self.rows.shape[1]
        if cfg.frames != F:
            raise ValueError(f"BevConfig.frames={cfg.frames} but the samples have {F} history instants")
        trows = self.rows[idx]  # (B, F)
        gframes = np.searchsorted(self.frame_start, trows, side="right") - 1
        rows, owner = self._frame_rows(gframes)
        sample, frame = np.divmod(owner, F)
        length = self.length[rows]
        centre_x = self.x[trows].astype(np.float64) - 0.5 * self.length[trows]
        centre_y = self.y[trows[:, -1]].astype(np.float64)
        if shift is not None:
            centre_x = centre_x + np.asarray(shift)[:, :1]
            centre_y = centre_y + np.asarray(shift)[:, 1]
        return bevmod.render(
            cfg, n=idx.size, sample=sample, frame=frame,
            cx=self.x[rows].astype(np.float64) - 0.5 * length, cy=self.y[rows], length=length, width=self.width[rows],
            centre_x=centre_x, centre_y=centre_y, lanes=self.lanes[idx], out=out,
        )  # fmt: skip

    def state(self, idx: np.ndarray | None = None) -> np.ndarray:
        """The state vector of the MLP baseline at the newest instant, float32 (B, STATE_DIM)."""
        idx = np.arange(len(self)) if idx is None else np.asarray(idx, dtype=np.int64)
        t = self.rows[idx, -1]
        gframes = np.searchsorted(self.frame_start, t, side="right") - 1
        rows, owner = self._frame_rows(gframes)
        return state_vector(
            tx=self.x[t], ty=self.y[t], tspeed=self.speed[t], tvy=self.vy[t], tlane=self.lane[t],
            lanes=self.lanes[idx], owner=owner, is_target=rows == t[owner],
            x=self.x[rows], speed=self.speed[rows], lane=self.lane[rows],
        )  # fmt: skip

    def subset(self, idx: np.ndarray) -> SampleSet:
        idx = np.asarray(idx, dtype=np.int64)
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        for k in ("rows", "label", "ttlc", "lanes", "scene", "frame"):
            d[k] = d[k][idx]
        return SampleSet(**d)


def state_vector(*, tx, ty, tspeed, tvy, tlane, lanes, owner, is_target, x, speed, lane) -> np.ndarray:
    """Per target: offset from its lane centre (m), lateral and longitudinal speed (m/s), rightmost /
    leftmost lane flags, then for the six neighbours (left front, left rear, own front, own rear,
    right front, right rear; nearest within RADAR_RANGE) the gap dx / 100 m, dv / 10 m/s and a
    presence flag (empty slots: RADAR_RANGE / 100, 0, 0). ``owner``: target of each candidate row."""
    B = np.asarray(tx).size
    tlane = np.asarray(tlane, dtype=np.int64)
    lanes = np.asarray(lanes, dtype=np.int64)
    out = np.zeros((B, STATE_DIM), dtype=np.float32)
    out[:, 0] = np.asarray(ty) - (tlane + 0.5) * LANE_WIDTH
    out[:, 1] = tvy
    out[:, 2] = np.asarray(tspeed) / 10.0
    out[:, 3] = tlane == 0
    out[:, 4] = tlane == lanes - 1
    dx = np.asarray(x, dtype=np.float64) - np.asarray(tx, dtype=np.float64)[owner]
    dv = np.asarray(speed, dtype=np.float64) - np.asarray(tspeed, dtype=np.float64)[owner]
    rel = np.asarray(lane, dtype=np.int64) - tlane[owner]
    adx = np.abs(dx)
    # neighbour slot of each candidate (left / own / right lane, front dx >= 0 / rear), all at once
    ok = ~np.asarray(is_target) & (adx <= RADAR_RANGE) & (np.abs(rel) <= 1)
    key = (owner * 6 + 2 * (1 - rel) + (dx < 0))[ok]
    adx, dv = adx[ok], dv[ok]
    dist: np.ndarray = np.full(B * 6, np.inf)  # reshaped to (B, 6) below
    np.minimum.at(dist, key, adx)
    # the dv of the nearest: match each candidate against its slot's minimum (ties: the last)
    hit = adx == dist[key]
    best: np.ndarray = np.zeros(B * 6)
    best[key[hit]] = dv[hit]
    dist, best = dist.reshape(B, 6), best.reshape(B, 6)
    present = np.isfinite(dist)
    out[:, 5::3] = np.where(present, dist, RADAR_RANGE) / 100.0
    out[:, 6::3] = np.where(present, best, 0.0) / 10.0
    out[:, 7::3] = present
    return out


# ---- building ------------------------------------------------------------------------------------
def _manifest(scene_dir: Path) -> dict:
    return scenario_format.read_manifest(scene_dir, ("recording", "lanes"))


def scenes_of_split(scenario_dir: Path, recordings: tuple[int, ...]) -> list[Path]:
    """The converted scenario folders (``NN-dD``) whose recording is in ``recordings``, sorted."""
    scenario_dir = Path(scenario_dir)
    if not scenario_dir.is_dir():
        raise ScenarioError(
            f"{scenario_dir}: no converted scenarios; run `highd2sumo convert` (or `make convert-highd`) first"
        )
    found = sorted(p.parent for p in scenario_dir.glob(f"*/{scenario_format.MANIFEST_FILE}"))
    chosen = [p for p in found if int(_manifest(p)["recording"]) in set(recordings)]
    if not chosen:
        raise ScenarioError(
            f"{scenario_dir}: none of the {len(found)} scenarios belongs to recordings {list(recordings)}"
        )
    return chosen


def read_scene(scene_dir: Path, step: int) -> dict:
    """The 5 Hz table of one scenario, rows sorted by (instant, id)."""
    path = Path(scene_dir) / "trajectories.parquet"
    if not path.exists():
        raise ScenarioError(f"{path}: missing; expected the converted trajectories (docs/formats.md)")
    schema = pq.read_schema(path)
    missing = [c for c in TRAJ_COLUMNS if c not in schema.names]
    if missing:
        raise ScenarioError(f"{path}: columns {missing} missing; expected {list(TRAJ_COLUMNS)}")
    tab = pq.read_table(path, columns=list(TRAJ_COLUMNS))
    frame = tab.column("frame").to_numpy().astype(np.int64)
    first = int(_manifest(Path(scene_dir)).get("first_frame") or frame.min())
    keep = (frame - first) % step == 0
    cols = {c: tab.column(c).to_numpy(zero_copy_only=False)[keep] for c in TRAJ_COLUMNS if c != "manoeuvre"}
    man = np.asarray(tab.column("manoeuvre").to_pylist(), dtype=object)[keep]
    code = np.full(man.size, -1, dtype=np.int64)
    for i, name in enumerate(CLASSES):
        code[man == name] = i
    if (code < 0).any():
        bad = sorted({str(v) for v in man[code < 0]})
        raise ScenarioError(f"{path}: column 'manoeuvre' has values {bad}; expected one of {list(CLASSES)}")
    k = (cols["frame"].astype(np.int64) - first) // step
    order = np.lexsort((cols["id"], k))
    out = {c: v[order] for c, v in cols.items()}
    out["k"] = k[order]
    out["code"] = code[order]
    ttlc = out["ttlc"].astype(np.float32)
    lc = out["code"] != LK
    if np.isnan(ttlc[lc]).any() or (ttlc[lc] < 0).any() or (ttlc[lc] > HORIZON + 1e-6).any():
        raise ScenarioError(f"{path}: column 'ttlc' must be in [0, {HORIZON}] s on lane-change rows")
    out["ttlc"] = ttlc
    return out


def _cache_key(scenes: list[Path], dcfg: DatasetConfig) -> str:
    h = hashlib.sha256()
    h.update(json.dumps({"builder": BUILDER_VERSION, **asdict(dcfg)}, sort_keys=True).encode())
    for p in scenes:
        h.update(p.name.encode())
        h.update(hashlib.sha256((p / "manifest.json").read_bytes()).digest())
        st = (p / "trajectories.parquet").stat()
        h.update(f"{st.st_size}:{st.st_mtime_ns}".encode())
    return h.hexdigest()[:16]


def build_samples(scenes: list[Path], dcfg: DatasetConfig, *, split_seed: int = 0) -> SampleSet:
    """Draw the samples of ``scenes`` (no cache)."""
    F = dcfg.frames
    parts: dict[str, list[np.ndarray]] = {
        k: [] for k in ("id", "x", "y", "speed", "vy", "length", "width", "lane", "counts")
    }
    s_rows, s_label, s_ttlc, s_lanes, s_scene, s_frame = [], [], [], [], [], []
    row_base = 0
    for si, scene_dir in enumerate(scenes):
        t = read_scene(scene_dir, dcfg.step)
        lanes = int(_manifest(scene_dir)["lanes"])
        n = t["k"].size
        k0 = int(t["k"].min()) if n else 0
        K = int(t["k"].max()) - k0 + 1 if n else 0
        parts["counts"].append(np.bincount(t["k"] - k0, minlength=K))
        for c in ("id", "x", "y", "speed", "vy", "length", "width", "lane"):
            parts[c].append(t[c])
        # history windows: rows ordered by (id, instant); a window is full when the row F-1 back
        # is the same vehicle exactly F-1 instants earlier
        by_track = np.lexsort((t["k"], t["id"]))
        ids, ks = t["id"][by_track], t["k"][by_track]
        if n >= F:
            j = np.arange(F - 1, n)
            full = (ids[j] == ids[j - F + 1]) & (ks[j] - ks[j - F + 1] == F - 1)
            j = j[full]
            hist = by_track[j[:, None] - np.arange(F - 1, -1, -1)[None, :]]  # (m, F) oldest first
            newest = hist[:, -1]
            s_rows.append(hist + row_base)
            s_label.append(t["code"][newest])
            s_ttlc.append(t["ttlc"][newest])
            s_lanes.append(np.full(j.size, lanes))
            s_scene.append(np.full(j.size, si))
            s_frame.append(t["frame"][newest].astype(np.int64))
        row_base += n
    counts = np.concatenate(parts.pop("counts")) if parts["id"] else np.zeros(0, np.int64)
    cat = {c: np.concatenate(v) for c, v in parts.items()}
    rows = np.concatenate(s_rows) if s_rows else np.zeros((0, F), np.int64)
    label = np.concatenate(s_label).astype(np.int64) if s_label else np.zeros(0, np.int64)
    ttlc = np.concatenate(s_ttlc) if s_ttlc else np.zeros(0, np.float32)
    lanes_a = np.concatenate(s_lanes) if s_lanes else np.zeros(0, np.int64)
    scene_a = np.concatenate(s_scene) if s_scene else np.zeros(0, np.int64)
    frame_a = np.concatenate(s_frame) if s_frame else np.zeros(0, np.int64)
    keep = balance(label, seed=dcfg.seed + split_seed) if dcfg.balance else np.arange(label.size)
    # deterministic order: scene, frame, track
    tid = cat["id"][rows[keep, -1]] if keep.size else np.zeros(0, np.int64)
    keep = keep[np.lexsort((tid, frame_a[keep], scene_a[keep]))]
    return SampleSet(
        frame_start=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        id=cat["id"].astype(np.int32),
        x=cat["x"].astype(np.float32),
        y=cat["y"].astype(np.float32),
        speed=cat["speed"].astype(np.float32),
        vy=cat["vy"].astype(np.float32),
        length=cat["length"].astype(np.float32),
        width=cat["width"].astype(np.float32),
        lane=cat["lane"].astype(np.int8),
        rows=rows[keep].astype(np.int64),
        label=label[keep],
        ttlc=ttlc[keep].astype(np.float32),
        lanes=lanes_a[keep].astype(np.int64),
        scene=scene_a[keep].astype(np.int64),
        frame=frame_a[keep],
        scene_names=[p.name for p in scenes],
    )


def balance(label: np.ndarray, *, seed: int) -> np.ndarray:
    """Indices kept: every lane-change sample and a seeded random subset of lane keeping the size of
    the mean lane-change class (all of it when there are fewer). Sorted."""
    label = np.asarray(label)
    lk = np.flatnonzero(label == LK)
    lc = np.flatnonzero(label != LK)
    n_lc_classes = int((np.bincount(label, minlength=3)[1:] > 0).sum())
    target = round(lc.size / max(n_lc_classes, 1))
    rng = np.random.default_rng(seed)
    if lk.size > target:
        lk = np.sort(rng.choice(lk, size=target, replace=False))
    return np.sort(np.concatenate([lk, lc]))


_SPLIT_SEED = {"train": 0, "validation": 1, "test": 2}


def load_split(
    config: str | Path = "synthetic",
    split: str = "train",
    *,
    root: Path | None = None,
    dcfg: DatasetConfig = DatasetConfig(),
    cache: bool = True,
    verbose: bool = False,
) -> SampleSet:
    """The samples of ``[splits.predictor].<split>`` of scenario config ``config``, cached.

    ``config`` may join several configs with ``+`` (``synthetic+synthetic-dense``): their samples,
    concatenated (a predictor trained on a mix of traffic conditions)."""
    from pdrl.paths import project_root

    if "+" in str(config) and not str(config).endswith(".toml"):
        parts = [c for c in str(config).split("+") if c]
        sets = [load_split(c, split, root=root, dcfg=dcfg, cache=cache, verbose=verbose) for c in parts]
        return concat_samples(sets, parts)
    root = project_root() if root is None else Path(root)
    cfg = load_config(config, base=root)
    scenes = scenes_of_split(cfg.scenario_dir, cfg.split("predictor", split))
    split_seed = _SPLIT_SEED.get(split, 3)
    if not cache:
        return build_samples(scenes, dcfg, split_seed=split_seed)
    key = _cache_key(scenes, dcfg)
    path = root / "data" / "cache" / "predictor" / f"{cfg.name}-{split}-{key}.npz"
    if path.exists():
        return _load_npz(path)
    if verbose:
        print(f"building the {split} samples from {len(scenes)} scenarios -> {path}")
    ss = build_samples(scenes, dcfg, split_seed=split_seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            # numpy's stub lets **kwds reach the allow_pickle: bool parameter
            np.savez_compressed(fh, **_to_arrays(ss))  # type: ignore[arg-type]
    return ss


_ROW_FIELDS = ("id", "x", "y", "speed", "vy", "length", "width", "lane")
_SAMPLE_FIELDS = ("label", "ttlc", "lanes", "frame")


def concat_samples(sets: Sequence[SampleSet], names: Sequence[str]) -> SampleSet:
    """One sample set of several (their rows, instants and scenes renumbered); scene names get the
    prefix ``NAME/`` of the set they came from."""
    if not sets or len(sets) != len(names):
        raise ValueError("concat_samples: need one name per sample set, and at least one set")
    row_off = np.cumsum([0] + [s.x.size for s in sets[:-1]])
    scene_off = np.cumsum([0] + [len(s.scene_names) for s in sets[:-1]])
    starts = [s.frame_start[:-1] + off for s, off in zip(sets, row_off, strict=True)]
    out = {k: np.concatenate([getattr(s, k) for s in sets]) for k in _ROW_FIELDS + _SAMPLE_FIELDS}
    return SampleSet(
        frame_start=np.concatenate(starts + [np.asarray([sum(s.x.size for s in sets)], np.int64)]),
        rows=np.concatenate([s.rows + off for s, off in zip(sets, row_off, strict=True)]),
        scene=np.concatenate([s.scene + off for s, off in zip(sets, scene_off, strict=True)]),
        scene_names=[f"{n}/{name}" for s, n in zip(sets, names, strict=True) for name in s.scene_names],
        **out,
    )


def _to_arrays(ss: SampleSet) -> dict[str, np.ndarray]:
    d = {k: getattr(ss, k) for k in ss.__dataclass_fields__ if k != "scene_names"}
    d["scene_names"] = np.asarray(ss.scene_names, dtype=str)
    return d


def _load_npz(path: Path) -> SampleSet:
    with np.load(path, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    d["scene_names"] = [str(s) for s in d["scene_names"]]
    return SampleSet(**d)

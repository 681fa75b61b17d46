"""The embedded default dataset, for the Makefile: ``python -m highd2sumo.make_default STEP``.

Steps (each skips work already done with the same settings):

- ``synth``: generate the synthetic HighD-format recordings of ``scenarios/<name>.toml``
- ``convert``: ``synth``, then convert them into SUMO scenarios
- ``stats``: print the statistics of the generated recordings

The config's data paths resolve against ``$PDRL_ROOT`` when set, else the current folder.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

import scenarios
import sumo_net
from highd2sumo.atomic import atomic_file
from highd2sumo.errors import HighDFormatError, ScenarioError
from highd2sumo.schema import recording_files
from highd2sumo.splits import ScenarioConfig, load_config


def missing_recordings(cfg: ScenarioConfig) -> list[int]:
    """Recordings of the synthetic config whose four files are not all present."""
    assert cfg.synth is not None
    return [
        r
        for r in range(1, cfg.synth.recordings + 1)
        if not all(p.exists() for p in recording_files(cfg.highd_dir, r).values())
    ]


STAMP = "synth.json"
"""Settings and generator fingerprint of a generated synthetic dataset (in its HighD root)."""
_GENERATOR_SOURCES = ("synth.py", "writer.py", "picture.py")
_ROAD_SOURCES = ("__init__.py", "highway.typ.xml", "highway2.nod.xml", "highway2.edg.xml",
                 "highway3.nod.xml", "highway3.edg.xml")
"""sumo_net's files the generator's road is built from (synth.road)."""


def synth_stamp(cfg: ScenarioConfig) -> dict:
    """What the synthetic recordings depend on: the settings and the generator's source."""
    assert cfg.synth is not None
    h = hashlib.sha256()
    for name in _GENERATOR_SOURCES:
        h.update((Path(__file__).parent / name).read_bytes())
    for name in _ROAD_SOURCES:
        h.update((sumo_net.NET_DIR / name).read_bytes())
    return {
        "recordings": cfg.synth.recordings,
        "minutes": cfg.synth.minutes,
        "seed": cfg.synth.seed,
        "condition": cfg.synth.condition,
        "generator_sha256": h.hexdigest(),
    }


def ensure_synthetic(cfg: ScenarioConfig) -> bool:
    """Generate the synthetic recordings unless they are present and current; True if (re)generated.

    The recordings are a deterministic function of the stamp, so stale ones (other
    settings, a changed generator) are regenerated rather than kept.
    """
    from highd2sumo import synth

    if cfg.synth is None:
        raise ScenarioError(f"{cfg.source}: no [synth] table: this dataset is not synthetic")
    stamp_path = Path(cfg.highd_dir) / STAMP
    want = synth_stamp(cfg)
    have = json.loads(stamp_path.read_text()) if stamp_path.exists() else None
    missing = missing_recordings(cfg)
    if have == want and not missing:
        print(f"synthetic recordings ({cfg.synth.condition}): {cfg.synth.recordings} up to date in {cfg.highd_dir}")
        return False
    stale = have is not None and have != want
    todo = list(range(1, cfg.synth.recordings + 1)) if stale or have is None else missing
    if stale:
        print(f"synthetic recordings in {cfg.highd_dir} were made with other settings or generator: regenerating")
    t0 = time.perf_counter()
    synth.generate(
        cfg.highd_dir, todo, minutes=cfg.synth.minutes, seed=cfg.synth.seed, force=True, condition=cfg.synth.condition
    )
    with atomic_file(stamp_path) as fh:
        fh.write(json.dumps(want, indent=2) + "\n")
    print(f"synthetic recordings: generated {len(todo)} in {time.perf_counter() - t0:.1f} s -> {cfg.highd_dir}")
    return True


def ensure_converted(cfg: ScenarioConfig, *, regenerated: bool = False) -> None:
    """Convert the synthetic recordings; rebuild the scenarios when the recordings were regenerated."""
    from highd2sumo.convert import convert

    t0 = time.perf_counter()
    convert(cfg.highd_dir, cfg.scenario_dir, force=regenerated)
    print(f"scenarios: {cfg.scenario_dir} ({time.perf_counter() - t0:.1f} s)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m highd2sumo.make_default", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("step", choices=("synth", "convert", "stats"))
    parser.add_argument("--config", default="synthetic",
                        help=f"scenario config: one of {scenarios.names()} (shipped) or a TOML path")
    args = parser.parse_args(argv)
    try:
        cfg = load_config(args.config)
        regenerated = ensure_synthetic(cfg)
        if args.step == "convert":
            ensure_converted(cfg, regenerated=regenerated)
        elif args.step == "stats":
            from highd2sumo.cli import main as cli_main

            return cli_main(["stats", str(cfg.highd_dir)])
    except (HighDFormatError, ScenarioError, FileNotFoundError, FileExistsError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

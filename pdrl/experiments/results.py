"""Everything a per-episode file gives, written to one folder: Table II, the run and method tables
(CSV + Markdown) and the figures (PNG). ``python -m pdrl.experiments.results EPISODES`` rebuilds
them from the file alone."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from highd2sumo.atomic import atomic_file
from pdrl.experiments.episodes import read_episodes
from pdrl.experiments.figures import plot_collisions, plot_training
from pdrl.experiments.tables import (
    method_metrics,
    methods_markdown,
    run_metrics,
    table2_by_traffic,
    table2_markdown,
)


def _write_text(path: Path, text: str) -> Path:
    with atomic_file(path) as fh:
        fh.write(text)
    return path


def _write_csv(path: Path, df: pd.DataFrame) -> Path:
    with atomic_file(path) as fh:
        df.to_csv(fh, index=False, lineterminator="\n", float_format="%.6f")
    return path


def write_results(episodes: pd.DataFrame | str | Path, out_dir: str | Path, *,
                  run_dirs: Sequence[str | Path] | None = None, figures: bool = True,
                  confidence: float = 0.95) -> dict[str, Path]:
    """Write the tables (CSV + Markdown) and figures (PNG) to ``out_dir``.

    ``episodes``: the per-episode table or the path of ``episodes.parquet``/``.csv``.
    ``run_dirs``: the training runs whose logs give the loss and score figures.
    Returns name -> path of every file written."""
    df = episodes if isinstance(episodes, pd.DataFrame) else read_episodes(episodes)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs = run_metrics(df, confidence)
    meth = method_metrics(runs, confidence)
    paths = {"runs_csv": _write_csv(out / "runs.csv", runs),
             "methods_csv": _write_csv(out / "methods.csv", meth),
             "methods_md": _write_text(out / "methods.md", methods_markdown(meth))}
    for suffix, traffic, t2 in table2_by_traffic(meth):
        n_eps = int(df.loc[(df["kind"] == "agent") & (df["traffic"] == traffic), "episode"].nunique())
        paths[f"table2{suffix}_csv"] = _write_csv(out / f"table2{suffix}.csv", t2)
        paths[f"table2{suffix}_md"] = _write_text(out / f"table2{suffix}.md",
                                                  table2_markdown(t2, episodes=n_eps, traffic=traffic))
    if figures and len(meth):
        paths["collisions_png"] = plot_collisions(meth, out / "collisions.png")
        if run_dirs:
            paths.update(plot_training(run_dirs, out))
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m pdrl.experiments.results EPISODES [--out DIR] [--runs RUN_DIR...]``: rebuild the tables and
    figures from a per-episode file alone."""
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="pdrl results",
                                description="Rebuild Table II, the summary tables and the figures from a "
                                            "per-episode file written by `pdrl evaluate`.")
    p.add_argument("episodes", help="episodes.parquet / episodes.csv, or the folder holding it")
    p.add_argument("--out", default=None, help="output folder (default: the per-episode file's folder)")
    p.add_argument("--runs", nargs="*", default=None, metavar="RUN_DIR",
                   help="training runs for the loss and score figures")
    p.add_argument("--no-figures", action="store_true", help="tables only")
    args = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    src = Path(args.episodes)
    out = Path(args.out) if args.out else (src if src.is_dir() else src.parent)
    try:
        paths = write_results(src, out, run_dirs=args.runs, figures=not args.no_figures)
    except (FileNotFoundError, ValueError) as exc:
        print(f"pdrl results: {exc}", file=sys.stderr)
        return 2
    for name, path in paths.items():
        print(f"  {name:<18} {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

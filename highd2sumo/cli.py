"""``highd2sumo``: validate, convert, synthesise and summarise HighD-format data.

Exit status: 0 on success, 2 on invalid input (a HighD format error, a missing
folder, an output that exists without --force), 1 on anything else.
"""

from __future__ import annotations

import argparse
import sys

from highd2sumo.errors import DatasetFormatError, ScenarioError


def _recordings(text: str) -> list[int]:
    """``"1,2,5-7"`` -> ``[1, 2, 5, 6, 7]``."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        if "-" in part:
            lo, hi = part.split("-", 1)
            out.extend(range(int(lo), int(hi) + 1))
        else:
            out.append(int(part))
    if not out or any(r < 1 for r in out):
        raise argparse.ArgumentTypeError(f"expected recording numbers like '1,2,5-7', got {text!r}")
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="highd2sumo",
        description="Read HighD recordings (real or synthetic) and convert them into SUMO scenarios.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("convert", help="convert HighD recordings into SUMO scenarios")
    p.add_argument("--highd", required=True, help="HighD root folder (the one holding data/NN_tracks.csv)")
    p.add_argument("--out", required=True, help="output folder for the converted scenarios")
    p.add_argument("--recordings", type=_recordings, default=None, help="e.g. '1,2,5-7' (default: all found)")
    p.add_argument("--force", action="store_true", help="overwrite scenarios that already exist")
    p.add_argument(
        "--skip-invalid",
        action="store_true",
        help="convert the valid recordings and report the invalid ones (default: stop at the first)",
    )
    p.add_argument(
        "--two-lane",
        choices=("convert", "skip"),
        default="convert",
        help="directions with 2 lanes: convert onto the 2-lane network, or skip them (default: convert)",
    )

    p = sub.add_parser("validate", help="check HighD recordings without converting them")
    p.add_argument("--highd", required=True, help="HighD root folder")
    p.add_argument("--recordings", type=_recordings, default=None, help="e.g. '1,2,5-7' (default: all found)")

    p = sub.add_parser("synth", help="generate synthetic recordings in the HighD format from a SUMO simulation")
    p.add_argument("--out", required=True, help="output HighD root (data/ is created inside)")
    p.add_argument("--recordings", type=int, default=12, help="number of recordings (default 12)")
    p.add_argument("--minutes", type=float, default=5.0, help="length of each recording in minutes (default 5)")
    p.add_argument("--seed", type=int, default=2026, help="master seed; recording k uses seed + k (default 2026)")
    p.add_argument(
        "--condition",
        choices=("default", "dense", "congested"),
        default="default",
        help="traffic: default (free flow to heavy), dense (near capacity), congested (a bottleneck downstream "
        "makes stop-and-go waves); default: default",
    )
    p.add_argument("--force", action="store_true", help="overwrite recordings that already exist")

    p = sub.add_parser("stats", help="print statistics of HighD-format folders (real or synthetic)")
    p.add_argument(
        "highd", nargs="+", metavar="[NAME=]DIR", help="HighD root folder(s), optionally labelled, e.g. dense=DIR"
    )
    p.add_argument(
        "--recordings", type=_recordings, default=None, help="e.g. '1,2,5-7', in every folder (default: all found)"
    )
    p.add_argument("--markdown", default=None, help="also write the tables to this Markdown file")
    p.add_argument(
        "--figure",
        default=None,
        metavar="PNG",
        help="draw the fundamental diagram of every folder (and a congested lane's speed field) to this PNG",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "convert":
            from highd2sumo.convert import run
        elif args.command == "validate":
            from highd2sumo.readers.highd import run_validate as run
        elif args.command == "synth":
            from highd2sumo.synth import run
        else:
            from highd2sumo.stats import run
        return int(run(args) or 0)
    except (DatasetFormatError, ScenarioError, FileNotFoundError, FileExistsError, NotADirectoryError) as exc:
        print(f"highd2sumo {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())

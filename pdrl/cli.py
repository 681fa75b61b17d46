"""``pdrl``: one entry point for the toolkit's commands.

``pdrl COMMAND ARGS...`` hands ``ARGS`` to that command's own parser, so
``pdrl train --help`` is the same as ``python train.py --help``.
"""

from __future__ import annotations

import importlib
import sys

COMMANDS = {
    "train": ("pdrl.experiments.train", "train a DQN variant"),
    "render": ("pdrl.envs.render", "write an episode to a GIF, or watch it in sumo-gui (--gui)"),
    "predictor": ("pdrl.predictor.cli", "train / evaluate the lane-change intention and TTLC predictor"),
    "evaluate": ("pdrl.experiments.evaluate", "batch evaluation on the test split"),
    "publish": ("pdrl.experiments.publish", "trained runs as small folders: weights, config, manifest (no pickles)"),
    "sweep": ("pdrl.experiments.sweep", "train and evaluate a grid of variants x state modes x seeds"),
    "results": ("pdrl.experiments.results", "rebuild the tables and figures from a per-episode file"),
    "report": ("pdrl.experiments.report", "the results page of a sweep, beside the paper's Table II"),
    "demo": ("pdrl.experiments.demo", "the whole pipeline at a small budget (make demo)"),
    "conditions": ("pdrl.experiments.conditions", "the agents and rule drivers in the default, dense and congested traffic"),
}


def _usage() -> str:
    lines = ["usage: pdrl COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<10} {text}" for name, (_, text) in COMMANDS.items()]
    lines += ["", "Run 'pdrl COMMAND --help' for a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"pdrl: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    return int(module.main(rest) or 0)


if __name__ == "__main__":
    raise SystemExit(main())

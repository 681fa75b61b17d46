"""The scenario configs (``NAME.toml``): shipped with the package, found through ``importlib.resources``.

Every command that takes a scenario config name (``--scenario``, ``--config``) resolves it here, so a
wheel install (``pip install .`` outside the repository) finds the same configs as a checkout. Data paths
inside a config are relative: they resolve against ``$PDRL_ROOT`` or the current folder
(``highd2sumo.splits.load_config``).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

SUFFIX = ".toml"


def config_dir() -> Path:
    """The folder that holds the shipped configs (inside the installed package)."""
    root = resources.files(__name__)
    if not isinstance(root, Path):  # a zipped install: the configs are not plain files
        raise RuntimeError(f"scenario configs of {__name__} are not on the file system ({root})")
    return root


def names() -> list[str]:
    """Names of the shipped configs (``synthetic``, ``highd``, ...), sorted."""
    return sorted(p.stem for p in config_dir().glob(f"*{SUFFIX}"))


def config_path(name: str) -> Path:
    """``NAME.toml`` among the shipped configs; a FileNotFoundError that lists them when absent."""
    path = config_dir() / f"{name}{SUFFIX}"
    if not path.is_file():
        raise FileNotFoundError(f"scenario config {name!r} not found; known configs: {names()} "
                                f"(in {config_dir()}), or give a path to a .toml file")
    return path

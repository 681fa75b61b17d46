"""A wheel install works outside the repository: the package data (scenario configs, SUMO networks)
is found through the installed packages (importlib.resources), not through a checkout.

The default test builds the wheel from a copy of the sources and imports it from another folder; the
slow one installs it into a fresh venv (``pip install .``) and runs the commands a user runs."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "LICENSE", "pdrl", "highd2sumo", "sumo_net", "scenarios")


def source_copy(dst: Path) -> Path:
    """The files a build sees, copied (so that the build neither writes into the checkout nor reads from it)."""
    dst.mkdir(parents=True)
    for name in SOURCES:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dst / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(src, dst / name)
    return dst


def build_wheel(tmp: Path) -> Path:
    setuptools = pytest.importorskip("setuptools")
    if int(setuptools.__version__.split(".")[0]) < 77:
        pytest.skip(f"setuptools {setuptools.__version__} is older than the build's (>= 77)")
    src = source_copy(tmp / "src")
    p = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                        "-w", str(tmp / "dist"), str(src)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    (wheel,) = (tmp / "dist").glob("pdrl-*.whl")
    return wheel


def test_wheel_ships_the_package_data_and_finds_it_when_installed(tmp_path):
    wheel = build_wheel(tmp_path)
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        entry_points = next(z.read(n).decode() for n in names if n.endswith(".dist-info/entry_points.txt"))
    shipped = {f"scenarios/{p.name}" for p in (ROOT / "scenarios").glob("*.toml")}
    assert shipped and shipped <= names
    assert {f"sumo_net/{p.name}" for p in (ROOT / "sumo_net").glob("*.xml")} <= names
    assert "highd2sumo = highd2sumo.cli:main" in entry_points and "pdrl = pdrl.cli:main" in entry_points

    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:
        z.extractall(site)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    probe = (
        "import json, highd2sumo, pdrl, scenarios, sumo_net\n"
        "from highd2sumo.splits import load_config\n"
        "cfg = load_config('highd')\n"
        "print(json.dumps({'modules': [m.__file__ for m in (highd2sumo, pdrl, scenarios, sumo_net)],\n"
        "    'names': scenarios.names(), 'source': str(cfg.source), 'scenario_dir': str(cfg.scenario_dir),\n"
        "    'net': str(sumo_net.net_path(3)), 'net_exists': sumo_net.net_path(3).is_file()}))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(PYTHONPATH=str(site), PDRL_ROOT=str(tmp_path / "data-root"))
    p = subprocess.run([sys.executable, "-c", probe], cwd=elsewhere, env=env, capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr[-3000:]
    import json

    got = json.loads(p.stdout)
    assert all(Path(m).is_relative_to(site) for m in got["modules"]), got["modules"]
    assert got["names"] == sorted(p.stem for p in (ROOT / "scenarios").glob("*.toml"))
    assert got["source"] == str(site / "scenarios" / "highd.toml")
    assert got["scenario_dir"] == str(tmp_path / "data-root" / "data" / "scenarios" / "highd")
    assert Path(got["net"]).is_relative_to(site) and got["net_exists"]


def test_unknown_config_name_lists_the_shipped_ones():
    import scenarios
    from highd2sumo.splits import load_config

    with pytest.raises(FileNotFoundError, match="known configs: .*'highd'.*'synthetic'"):
        load_config("nope")
    assert scenarios.config_path("tiny").parent == scenarios.config_dir()


@pytest.mark.slow
def test_fresh_venv_install_runs_the_commands_from_another_folder(tmp_path):
    """``pip install .`` into a fresh venv (torch 2.13.0 first, as `make setup`), then from another folder
    with PDRL_ROOT: the --help of both commands, the synthetic default, a tiny training run."""
    python = shutil.which("python3.11") or sys.executable
    venv = tmp_path / "venv"
    subprocess.run([python, "-m", "venv", str(venv)], check=True, timeout=300)
    pip = [str(venv / "bin" / "python"), "-m", "pip", "install", "-q"]
    subprocess.run([*pip, "torch==2.13.0"], check=True, timeout=1200)
    subprocess.run([*pip, str(source_copy(tmp_path / "src"))], check=True, timeout=1800)
    elsewhere, root = tmp_path / "elsewhere", tmp_path / "root"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PDRL_ROOT"] = str(root)

    def run(*cmd: str) -> subprocess.CompletedProcess:
        p = subprocess.run([str(venv / "bin" / cmd[0]), *cmd[1:]], cwd=elsewhere, env=env, capture_output=True,
                           text=True, timeout=600)
        assert p.returncode == 0, f"{cmd}: {p.stderr[-3000:]}"
        return p

    assert "train" in run("pdrl", "--help").stdout
    assert "synth" in run("highd2sumo", "--help").stdout
    run("python", "-m", "highd2sumo.make_default", "convert", "--config", "tiny")
    assert (root / "data" / "scenarios" / "tiny" / "index.json").is_file()
    run("highd2sumo", "synth", "--out", str(root / "cli-highd"), "--recordings", "1", "--minutes", "0.3")
    run("pdrl", "train", "--scenario", "tiny", "--timesteps", "80", "--learning-starts", "20", "--eval-every", "40",
        "--eval-episodes", "1", "--checkpoint-every", "0", "--no-progress", "--runs-dir", str(root / "runs"))
    (run_dir,) = (root / "runs").iterdir()
    assert (run_dir / "final_model.zip").is_file()
    assert list(elsewhere.iterdir()) == []  # nothing written into the folder the commands ran in

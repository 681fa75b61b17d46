"""Benchmark data: the converted synthetic scenarios when present, else crafted traffic."""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from highd2sumo.splits import load_config  # noqa: E402
from pdrl.paths import project_root  # noqa: E402


def scenario_kwargs() -> tuple[dict, str]:
    """(env kwargs restricted to one training recording, description)."""
    cfg = load_config("synthetic", base=project_root())
    if (cfg.scenario_dir / "index.json").exists():
        rec = cfg.split("drl", "train")[0]
        return {"recordings": [rec]}, f"synthetic recording {rec} ({cfg.scenario_dir})"
    from pdrl.sim import scenes

    d = Path(tempfile.mkdtemp(prefix="pdrl-bench-"))
    scenes.write_scene(d, scenes.traffic(seed=0, minutes=5.0, headway=1.2), recording=1, stretch=(0.0, 420.0))
    return ({"scenario_dir": str(d), "recordings": [1]},
            f"CRAFTED traffic (pdrl.sim.scenes.traffic; no converted synthetic data at {cfg.scenario_dir})")

"""ament_python package fpr_sim (its setup: tools/package_setup.py, shared)."""

import runpy
from pathlib import Path

ENTRY_POINTS: list[str] = ["sim_node = fpr_sim.sim_node:main"]

SETUP = Path(__file__).resolve().parents[1] / "tools" / "package_setup.py"
runpy.run_path(str(SETUP))["setup_package"](ENTRY_POINTS)

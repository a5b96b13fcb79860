"""ament_python package fpr_controller (its setup: tools/package_setup.py, shared)."""

import runpy
from pathlib import Path

ENTRY_POINTS: list[str] = [
    "fpr_controller = fpr_controller.controller_node:main",
    "fpr_feasibility = fpr_controller.feasibility:main",
    "fpr_propose_gains = fpr_controller.gain_proposal:main",
]

SETUP = Path(__file__).resolve().parents[1] / "tools" / "package_setup.py"
runpy.run_path(str(SETUP))["setup_package"](ENTRY_POINTS)

"""ament_python package fpr_estimator (its setup: tools/package_setup.py, shared)."""

import runpy
from pathlib import Path

ENTRY_POINTS: list[str] = [
    "fpr_mocap = fpr_estimator.mocap_node:main",
    "fpr_estimator = fpr_estimator.estimator_node:main",
]

SETUP = Path(__file__).resolve().parents[1] / "tools" / "package_setup.py"
runpy.run_path(str(SETUP))["setup_package"](ENTRY_POINTS)

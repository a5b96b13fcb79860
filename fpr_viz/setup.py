"""ament_python package fpr_viz (its setup: tools/package_setup.py, shared)."""

import runpy
from pathlib import Path

ENTRY_POINTS: list[str] = [
    "fpr_viz = fpr_viz.viz_node:main",
    "fpr_video = fpr_viz.video:main",
]

SETUP = Path(__file__).resolve().parents[1] / "tools" / "package_setup.py"
runpy.run_path(str(SETUP))["setup_package"](ENTRY_POINTS)

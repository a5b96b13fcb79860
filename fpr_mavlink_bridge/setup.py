"""ament_python package fpr_mavlink_bridge (its setup: tools/package_setup.py, shared)."""

import runpy
from pathlib import Path

ENTRY_POINTS: list[str] = [
    "relay = fpr_mavlink_bridge.relay_node:main",
    "fpr_calibrate_thrust = fpr_mavlink_bridge.calibrate_thrust:main",
]

SETUP = Path(__file__).resolve().parents[1] / "tools" / "package_setup.py"
runpy.run_path(str(SETUP))["setup_package"](ENTRY_POINTS)

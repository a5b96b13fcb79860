"""ament_python package fpr_bringup (its setup: tools/package_setup.py, shared)."""

import runpy
from pathlib import Path

ENTRY_POINTS: list[str] = [
    "fpr_record = fpr_bringup.recorder_node:main",
    "fpr_director = fpr_bringup.director_node:main",
    "fpr_fly = fpr_bringup.fly:main",
    "fpr_replay = fpr_bringup.replay_node:main",
    "fpr_report = fpr_bringup.report:main",
    "fpr_rt_exec = fpr_bringup.scheduling:rt_exec_main",
    "fpr_container = fpr_bringup.container:console_main",
]

SETUP = Path(__file__).resolve().parents[1] / "tools" / "package_setup.py"
runpy.run_path(str(SETUP))["setup_package"](ENTRY_POINTS)

"""Every shipped robot other than the 3-DSR (whose flights are tests/test_full_graph_flight.py's)
flies its CI segment through the whole graph with the defaults: the generic manoeuvre's short
form built from its description, the one controller.yaml resolved per coordinate group, the
director's pre-arm feasibility check, the 4dsr's forces through eq. 30's pseudo-inverse."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
@pytest.mark.parametrize(
    "robot, given_as, slot, report",
    [
        # a lab's file by its path (here the 4dsr's own), a shipped robot by its name
        ("4dsr", str(REPO / "config" / "robots" / "4dsr.yaml"), 0, False),
        ("6dus", "6dus", 1, True),
    ],
)
def test_shipped_robot_flies_its_ci_segment(tmp_path, robot, given_as, slot, report):
    port = 19400 + (os.getpid() % 200) * 16 + slot * 8  # per run and robot, like the domain id
    cmd = [sys.executable, "-m", "fpr_bringup.fly", "--set", f"robot={given_as}"]
    cmd += ["--trajectory", "generic_short", "--profile", "ideal", "--output", str(tmp_path)]
    cmd += ["--mavlink-base-port", str(port), "--timeout", "400"]
    cmd += [] if report else ["--no-report"]
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    print(res.stdout[-4000:], res.stderr[-2000:])
    assert res.returncode == 0
    codes = json.loads((tmp_path / "exit_codes.json").read_text())["codes"]
    assert codes and set(codes.values()) == {0}, codes
    assert f"pre-arm feasibility: feasible: generic_short on {robot}" in res.stdout
    assert "trajectory finished: 13.00 s of trajectory" in res.stdout
    if report:
        t3 = json.loads((tmp_path / "report" / "table3.json").read_text())
        rows = {r["coordinate"]: r for r in t3["table3"]}
        assert t3["robot"] == robot and len(rows) == 6 + 12  # names from the description
        for name, r in rows.items():
            bound = 0.01 if r["unit"] == "m" else 2.0  # ideal profile: cm / deg level at most
            assert r["max_abs_error"] < bound, (name, r)

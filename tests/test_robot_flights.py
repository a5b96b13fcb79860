"""Every shipped robot other than the 3-DSR (whose flights are tests/test_full_graph_flight.py's)
flies its CI segment through the whole graph with the defaults: the generic manoeuvre's short
form built from its description, the one controller.yaml resolved per coordinate group, the
director's pre-arm feasibility check, the 4dsr's forces through eq. 30's pseudo-inverse (ideal
profile), the 6dus with the paper profile's realism (MOCAP noise, latency and drops, mass
errors, drone CoM offsets, gusts, propeller wash, motor lag)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers.slot import run_slot

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
@pytest.mark.parametrize(
    "robot, given_as, profile, slot, report",
    [
        # a lab's file by its path (here the 4dsr's own), a shipped robot by its name
        ("4dsr", str(REPO / "config" / "robots" / "4dsr.yaml"), "ideal", 0, False),
        ("6dus", "6dus", "paper", 1, True),
    ],
)
def test_shipped_robot_flies_its_ci_segment(tmp_path, robot, given_as, profile, slot, report):
    port = 19400 + (run_slot() % 200) * 16 + slot * 8  # per run and robot, like the domain id
    cmd = [sys.executable, "-m", "fpr_bringup.fly", "--set", f"robot={given_as}"]
    cmd += ["--trajectory", "generic_short", "--profile", profile, "--output", str(tmp_path)]
    cmd += ["--mavlink-base-port", str(port), "--timeout", "400"]
    # the report's tables only: its video is tests/test_viz_video.py's (rendering it here cost
    # about a minute of the two cores)
    cmd += ["--no-video"] if report else ["--no-report"]
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    print(res.stdout[-4000:], res.stderr[-2000:])
    assert res.returncode == 0
    codes = json.loads((tmp_path / "exit_codes.json").read_text())["codes"]
    assert codes and set(codes.values()) == {0}, codes
    assert f"pre-arm feasibility: feasible: generic_short on {robot}" in res.stdout
    assert "trajectory finished: 17.00 s of trajectory" in res.stdout
    if report:
        t3 = json.loads((tmp_path / "report" / "table3.json").read_text())
        rows = {r["coordinate"]: r for r in t3["table3"]}
        assert t3["robot"] == robot and len(rows) == 6 + 12  # names from the description
        for name, r in rows.items():
            # paper profile (2026-12-24, whole graph): max 2.7 cm, 3.1 deg on the platform,
            # 9.6 deg on the joints; a robot that falls off the stand is off by metres
            bound = 0.05 if r["unit"] == "m" else 15.0
            assert r["max_abs_error"] < bound, (name, r)


@pytest.mark.parametrize("robot", ["3dsr", "4dsr", "6dus"])
def test_drones_start_facing_the_controllers_heading(robot):
    # a drone whose start yaw differs from the commanded heading turns when the stand lets go,
    # and the yaw torque takes collective thrust from its motors: the 6dus (drones 27 deg off
    # when they faced away from the platform centre) fell off the stand with the paper
    # profile's seed 2
    import numpy as np

    from fpr_controller import blocks
    from fpr_model import quaternion as quat
    from fpr_model.description import load_description
    from fpr_model.model import FprModel
    from fpr_sim.core import along_leg_attitudes

    model = FprModel(load_description(robot))
    q = model.nominal_configuration()
    q[3:7] = quat.exp_map(np.array([0.05, -0.1, 0.4]))  # a turned, tilted platform too
    want = blocks.mount_heading_vectors(model, q, model.tip_positions(q), 0.0)
    got = [quat.to_matrix(a)[:, 0] for a in along_leg_attitudes(model, q)]
    np.testing.assert_allclose(got, want, atol=1e-12)


@pytest.mark.parametrize("robot", ["3dsr", "4dsr", "6dus"])
def test_shipped_drones_are_clear_of_each_other(robot):
    import numpy as np

    from fpr_model.description import load_description
    from fpr_model.model import FprModel

    desc = load_description(robot)
    model = FprModel(desc)
    xi = np.asarray(model.tip_positions(model.nominal_configuration()))
    reach = [d.arm_length_m + d.rotor_diameter_m / 2 for d in desc.drones]  # frame + rotor disc
    for i in range(model.n):
        for j in range(i + 1, model.n):
            gap = np.linalg.norm(xi[i, :2] - xi[j, :2]) - reach[i] - reach[j]
            assert gap > 0.1, (desc.drones[i].name, desc.drones[j].name, gap)

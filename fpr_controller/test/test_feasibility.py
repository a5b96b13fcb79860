"""Pre-flight feasibility check along a whole reference (fpr_controller.feasibility)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from fpr_controller import feasibility
from fpr_controller.feasibility import check_trajectory
from fpr_model.description import load_description, parse_description
from fpr_model.model import FprModel
from fpr_model.trajectory import Trajectory, Waypoint


def test_nominal_table2_is_feasible_and_reports_where_the_margin_is_smallest(model, table2):
    rep = check_trajectory(model, table2, dt_s=0.05)
    assert rep.feasible
    s = rep.summary()
    w = s["worst"]
    # pitched -30 deg with leg 1 at -71.6 deg (65-70 s): leg 1's drone carries the most
    assert w["drone"] == "drone1"
    assert 63.0 <= w["time_s"] <= 72.0
    assert 0.0 < w["margin_n"] < 18.0 - 12.3  # more than in hover, still below the limit
    assert s["violations"] == []
    # hover share at the start: the total weight over three drones
    total_mass = 0.185 + 3 * 0.139 + 3 * 1.05
    np.testing.assert_allclose(rep.thrust_n[0].sum(), total_mass * 9.81, rtol=0.05)
    assert "feasible" in rep.message() and "drone1" in rep.message()


def test_lower_thrust_limit_is_flagged_naming_drone_and_time(model, table2):
    raw = copy.deepcopy(load_description("3dsr").raw)
    raw["defaults"]["leg"]["drone"]["max_thrust_n"] = 14.0
    weak = FprModel(parse_description(raw))
    rep = check_trajectory(weak, table2, dt_s=0.05)
    assert not rep.feasible
    v = rep.violations()
    assert [d for d, *_ in v] == ["drone1"]
    _, t_from, t_to, worst = v[0]
    assert 60.0 < t_from < 65.0 and 70.0 < t_to < 75.0 and worst > 14.0
    assert "NOT FEASIBLE" in rep.message() and "drone1" in rep.message()


def test_too_fast_trajectory_is_flagged(model):
    j = np.radians([-54.4] * 3)
    wps = [
        Waypoint(0.0, np.array([0, 0, 2.5]), np.zeros(3), j),
        Waypoint(1.0, np.array([0, 2.0, 2.5]), np.zeros(3), j),
    ]
    rep = check_trajectory(model, Trajectory(wps), dt_s=0.01)
    assert not rep.feasible
    assert rep.violations()


def test_required_margin_makes_it_stricter(model, table2):
    rep = check_trajectory(model, table2, dt_s=0.1, required_margin_n=4.0)
    assert not rep.feasible  # the nominal margin is about 3.2 N


def test_cli_writes_json_and_exit_code(tmp_path):
    out = tmp_path / "feas.json"
    rc = feasibility.main(
        ["--robot", "3dsr", "--trajectory", "table2", "--dt", "0.1", "--json", str(out)]
    )
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["feasible"] and d["worst"]["drone"] == "drone1"
    assert len(d["series"]["times_s"]) == len(d["series"]["thrust_n"])
    assert feasibility.main(["--trajectory", "table2", "--dt", "0.1", "--margin", "5"]) == 1


def test_cli_prints_one_line_without_traceback_on_bad_input(tmp_path, capsys):
    # table2 names the 3-DSR's joints: it does not fit the 4dsr
    assert feasibility.main(["--robot", "4dsr", "--trajectory", "table2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("fpr_feasibility: ") and "table2.yaml" in err
    bad = tmp_path / "bad.yaml"
    text = Path(load_description("3dsr").source).read_text()
    bad.write_text(text.replace("gravity_m_s2", "gravity"))
    assert feasibility.main(["--robot", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{bad}: gravity: unknown key" in err


def test_refusal_names_the_drone_the_time_and_the_missing_margin(table2):
    raw = copy.deepcopy(load_description("3dsr").raw)
    raw["defaults"]["leg"]["drone"]["max_thrust_n"] = 14.0
    rep = check_trajectory(FprModel(parse_description(raw)), table2, dt_s=0.05)
    k, i = np.unravel_index(int(np.argmin(rep.margin_n)), rep.margin_n.shape)
    missing = -rep.margin_n[k, i]
    assert rep.drone_names[i] == "drone1" and missing > 0.5
    why = rep.refusal()
    assert f"drone1 needs {rep.thrust_n[k, i]:.2f} N at t = {rep.times_s[k]:.2f} s" in why
    assert f"{missing:.2f} N of margin missing" in why and "limit 14.00 N" in why
    # a required margin counts as missing too; a feasible trajectory has no refusal
    ok = check_trajectory(load_model := FprModel(load_description("3dsr")), table2, dt_s=0.1)
    assert ok.refusal() is None
    strict = check_trajectory(load_model, table2, dt_s=0.1, required_margin_n=4.0)
    assert "of margin missing" in strict.refusal() and "required margin 4.00 N" in strict.refusal()


@pytest.mark.parametrize("robot", ["3dsr", "4dsr", "6dus"])
def test_every_shipped_robots_default_and_ci_trajectories_are_feasible(robot):
    from fpr_model.manoeuvre import robot_trajectory

    model = FprModel(load_description(robot))
    for name in ("default", "generic_short"):
        rep = check_trajectory(model, robot_trajectory(name, model.description), dt_s=0.05)
        assert rep.refusal() is None, rep.message()
        assert rep.summary()["worst"]["margin_n"] > 3.0


def test_preflight_on_a_robot_file_refuses_an_infeasible_trajectory(tmp_path):
    # the director's check: a lab's robot whose drones are too weak for its own manoeuvre
    text = Path(load_description("4dsr").source).read_text()
    weak = tmp_path / "weak.yaml"
    weak.write_text(text.replace("max_thrust_n: 18.0", "max_thrust_n: 12.5"))
    rep = feasibility.preflight(str(weak), "default")
    why = rep.refusal()
    assert why.startswith("trajectory 'generic' on robot '4dsr': drone")
    assert "of margin missing (limit 12.50 N" in why
    assert feasibility.preflight("4dsr", "default").refusal() is None


def test_drones_that_overlap_are_refused_naming_the_pair():
    # the 6dus's first layout: mounts every 60 deg at 0.2 m, legs swung +-30 deg towards each
    # other, so drones 1 and 2 sat 0.20 m apart, each reaching 0.27 m (arm + rotor radius)
    raw = copy.deepcopy(load_description("6dus").raw)
    raw["defaults"]["leg"]["mount"]["radius_m"] = 0.2
    for k, leg in enumerate(raw["legs"]):
        leg["mount"]["azimuth_deg"] = 60.0 * k
    raw["nominal"]["joint_positions_deg"] = [30, -50, -30, -50] * 3
    model = FprModel(parse_description(raw))
    p, rpy, joints = np.array([0.0, 0.0, 1.0]), np.zeros(3), np.radians([30, -50, -30, -50] * 3)
    traj = Trajectory(
        [Waypoint(0.0, p, rpy, joints), Waypoint(1.0, p, rpy, joints)],
        name="hover",
        joint_names=model.joint_names,
    )
    rep = check_trajectory(model, traj, dt_s=0.25)
    assert not rep.feasible
    a, b, t, over = rep.collision()
    assert (a, b, t) == ("drone1", "drone2", 0.0)
    assert over == pytest.approx(2 * (0.17 + 0.1016) - 0.2, abs=2e-3)
    assert "drone1 and drone2 overlap by 0.34" in rep.refusal()
    assert "NOT FEASIBLE" in rep.message() and "overlap" in rep.message()


@pytest.mark.parametrize("robot", ["3dsr", "4dsr", "6dus"])
def test_shipped_robots_keep_their_drones_apart_on_their_default_trajectory(robot):
    rep = feasibility.preflight(robot, "default")
    assert rep.collision() is None and rep.summary()["min_clearance_m"] > 0.1, robot

"""Pre-flight feasibility check along a whole reference (fpr_controller.feasibility)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np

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

"""The generic manoeuvre (fpr_model.manoeuvre) and trajectories that name what they set."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from fpr_model import quaternion as quat
from fpr_model.description import load_description, parse_description
from fpr_model.manoeuvre import generic_manoeuvre, robot_trajectory
from fpr_model.model import FprModel
from fpr_model.trajectory import TrajectoryError, parse_trajectory


def _rotation_deg(h_a, h_b) -> float:
    rel = quat.hamilton(quat.conjugate(np.asarray(h_a)), np.asarray(h_b))
    return math.degrees(float(np.linalg.norm(quat.log_map(rel))))


@pytest.mark.parametrize("robot", ["3dsr", "4dsr", "6dus"])
@pytest.mark.parametrize("short", [False, True])
def test_generic_manoeuvre_moves_every_group_and_returns_to_the_nominal(robot, short):
    desc = load_description(robot)
    traj = generic_manoeuvre(desc, short=short)
    q0 = FprModel(desc).nominal_configuration()
    start, end = traj.sample(traj.start_s).q, traj.sample(traj.start_s + traj.duration_s).q
    np.testing.assert_allclose(start, q0, atol=1e-12)
    np.testing.assert_allclose(end, q0, atol=1e-12)
    qs = np.array([w for w in (traj.waypoint_configuration(i) for i in range(len(traj.waypoints)))])
    dp = qs[:, 0:3] - q0[0:3]
    assert dp[:, 2].max() == pytest.approx(0.5)  # take-off
    assert dp[:, 0].max() == pytest.approx(0.3)  # x
    assert dp[:, 1].max() == pytest.approx(0.0 if short else 0.3)  # y
    turns = [_rotation_deg(q0[3:7], q[3:7]) for q in qs]
    assert max(turns) == pytest.approx(30.0)  # the yaw turn (the tilt is 8 deg)
    moved = np.abs(qs[:, 7:] - q0[7:]).max(axis=0)
    n_moved = len(desc.legs[0].coordinate_names) if short else desc.n_joint_coordinates
    np.testing.assert_allclose(moved[:n_moved], math.radians(8.0))
    np.testing.assert_allclose(moved[n_moved:], 0.0)
    # one leg at a time: no waypoint moves coordinates of two legs
    legs = np.repeat(np.arange(desc.n_drones), [len(leg.coordinate_names) for leg in desc.legs])
    for q in qs:
        assert len(set(legs[np.abs(q[7:] - q0[7:]) > 1e-12])) <= 1


def test_generic_short_is_the_gentle_ci_segment():
    # degree 7: the lowest peak jerk of the blends; the durations that track the ideal profile
    # to 1 mm / 0.1 deg (benchmarks/results/bench_robots_ideal_target.md)
    traj = robot_trajectory("generic_short", load_description("3dsr"))
    assert traj.degree == 7 and robot_trajectory("generic", load_description("3dsr")).degree == 7
    np.testing.assert_allclose(traj.waypoint_times_s, [0, 3, 5, 7, 9, 11, 12.5, 14, 17])
    t = np.arange(traj.start_s, traj.start_s + traj.duration_s, 0.001)
    yaw_acc = np.array([traj.sample(x).dv[5] for x in t])
    jerk = np.abs(np.diff(yaw_acc)).max() / 0.001
    assert jerk == pytest.approx(52.5 * math.radians(30.0) / 2.0**3, rel=1e-2)


def test_default_trajectory_is_the_robots_file_else_the_generic_manoeuvre():
    assert robot_trajectory("default", load_description("3dsr")).name == "table2"
    for robot in ("4dsr", "6dus"):
        assert robot_trajectory("default", load_description(robot)).name == "generic"
    # a robot the project never saw: built from its description alone
    raw = copy.deepcopy(load_description("3dsr").raw)
    raw["name"] = "my_robot"
    raw["legs"][1]["drone"]["mass_kg"] = 1.2
    desc = parse_description(raw)
    traj = robot_trajectory("default", desc)
    assert traj.name == "generic" and traj.joint_names == desc.joint_names


def test_joints_not_named_are_held_at_the_nominal():
    desc = load_description("4dsr")
    data = {
        "waypoints": [
            {"t_s": 0, "platform_position_m": [0, 0, 0.8], "platform_rpy_deg": [0, 0, 0]},
            {
                "t_s": 3,
                "platform_position_m": [0, 0, 1.2],
                "platform_rpy_deg": [0, 0, 10],
                "joint_positions_deg": {"leg3_rev": -45.0},
            },
        ]
    }
    traj = parse_trajectory(
        data, joint_names=desc.joint_names, nominal_joints=desc.nominal_joint_positions
    )
    np.testing.assert_allclose(traj.waypoints[0].joints, desc.nominal_joint_positions)
    np.testing.assert_allclose(np.degrees(traj.waypoints[1].joints), [-54.4, -54.4, -45.0, -54.4])
    # without the robot's nominal a waypoint without joints or with some is still refused
    with pytest.raises(TrajectoryError, match=r"waypoints\[0\]: needs joint_positions_deg"):
        parse_trajectory(data, joint_names=desc.joint_names)
    data["waypoints"][0]["joint_positions_deg"] = [-54.4] * 4
    with pytest.raises(TrajectoryError, match=r"missing joints \['leg1_rev', 'leg2_rev', 'leg4"):
        parse_trajectory(data, joint_names=desc.joint_names)
    # an unknown joint always
    data["waypoints"][1]["joint_positions_deg"] = {"leg5_rev": 0.0}
    with pytest.raises(TrajectoryError, match="unknown"):
        parse_trajectory(
            data, joint_names=desc.joint_names, nominal_joints=desc.nominal_joint_positions
        )

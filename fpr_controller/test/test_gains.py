"""Per-coordinate parameters per coordinate group (fpr_controller.gains)."""

from __future__ import annotations

import numpy as np
import pytest

from fpr_controller import gains
from fpr_controller.gains import GainError, resolve
from fpr_model.description import load_description


def _graph_parameters() -> dict:
    from fpr_bringup.graph import load_graph

    p = load_graph("flight").node("fpr_controller").effective_parameters()
    return {k: v for k, v in p.items() if k in gains.parameter_names()}, p.get(
        "joint_overrides", ""
    )


def test_the_flight_graph_gives_the_3dsr_exactly_the_values_it_flew_before_the_groups():
    # controller.yaml's n_q lists until the groups, with the graph's integral_limit [2.0]
    values, overrides = _graph_parameters()
    per = resolve(load_description("3dsr").joint_names, values, overrides)
    np.testing.assert_array_equal(per["kp"], [23.5] * 3 + [45.0] * 3 + [23.0] * 3)
    np.testing.assert_array_equal(per["kd"], [7.5] * 9)
    np.testing.assert_array_equal(per["ki"], [10.0] * 3 + [40.0] * 3 + [15.625] * 3)
    np.testing.assert_array_equal(per["integral_limit"], [2.0] * 9)
    np.testing.assert_array_equal(
        per["disturbance_compensation"], [1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.0, 0.0, 0.0]
    )


@pytest.mark.parametrize("robot, n_q, kp_joints", [("4dsr", 10, 23.0), ("6dus", 18, 35.0)])
def test_the_same_file_serves_every_shipped_robot(robot, n_q, kp_joints):
    # the 6dus's own K_p on its joints comes from its description (6dus.yaml's controller block)
    values, overrides = _graph_parameters()
    desc = load_description(robot)
    per = resolve(desc.joint_names, values, overrides, desc.controller_joint_overrides)
    assert {k: v.shape for k, v in per.items()} == {k: (n_q,) for k in gains.PER_COORDINATE}
    np.testing.assert_array_equal(per["kp"][6:], kp_joints)
    np.testing.assert_array_equal(per["kp"][:6], [23.5] * 3 + [45.0] * 3)
    assert np.all(per["ki"] < per["kp"] * per["kd"])


def test_joint_overrides_by_name_and_defaults():
    names = load_description("3dsr").joint_names
    per = resolve(names, {"kp_joints": [20.0]}, "leg2_rev: kp=21 kd=6.5; leg3_rev: ki=3")
    np.testing.assert_array_equal(per["kp"], [7.0] * 6 + [20.0, 21.0, 20.0])
    np.testing.assert_array_equal(per["kd"], [5.0] * 7 + [6.5, 5.0])
    np.testing.assert_array_equal(per["ki"], [1.75] * 8 + [3.0])
    # nothing given: the paper's law
    np.testing.assert_array_equal(resolve(names, {})["kp"], 7.0)


@pytest.mark.parametrize(
    "values, overrides, expected",
    [
        ({"kp_position": [1.0, 2.0]}, "", "kp_position: expected 1 or 3 values, got 2"),
        ({"kp_joints": [1.0, 2.0]}, "", "kp_joints: expected 1 or 3 values, got 2"),
        ({"kp_orientation": [float("nan")]}, "", "kp_orientation: values must be finite"),
        (
            {"kp_postion": [1.0]},
            "",
            "kp_postion: not a per-group parameter .did you mean 'kp_position'",
        ),
        ({}, "leg2_revv: kp=1", "unknown joint 'leg2_revv' .did you mean 'leg2_rev'"),
        ({}, "leg2_rev: kpp=1", "unknown parameter 'kpp' .did you mean 'kp'"),
        ({}, "leg2_rev: kp=fast", "needs a finite number"),
        ({}, "leg2_rev kp=1", "is not 'JOINT: key=value"),
    ],
)
def test_bad_group_parameters_name_the_problem(values, overrides, expected):
    with pytest.raises(GainError, match=expected):
        resolve(load_description("3dsr").joint_names, values, overrides)


def test_a_robots_own_overrides_apply_over_the_groups_and_under_the_parameter():
    import copy

    from fpr_model.description import parse_description

    raw = copy.deepcopy(load_description("3dsr").raw)
    raw["controller"] = {"joint_overrides": {"leg1_rev": {"kp": 30.0}, "leg2_rev": {"kd": 6.0}}}
    desc = parse_description(raw, "x.yaml")
    values, overrides = _graph_parameters()
    per = resolve(desc.joint_names, values, overrides, desc.controller_joint_overrides)
    np.testing.assert_array_equal(per["kp"][6:], [30.0, 23.0, 23.0])
    np.testing.assert_array_equal(per["kd"][6:], [7.5, 6.0, 7.5])
    # the node's joint_overrides (the operator's) has the last word, key by key
    per = resolve(desc.joint_names, values, "leg1_rev: kp=25", desc.controller_joint_overrides)
    np.testing.assert_array_equal(per["kp"][6:], [25.0, 23.0, 23.0])
    np.testing.assert_array_equal(per["kd"][6:], [7.5, 6.0, 7.5])


@pytest.mark.parametrize(
    "robot_overrides, expected",
    [
        ({"leg1_u_a": {"kp": 30.0}}, "unknown joint 'leg1_u_a'"),
        ({"leg1_rev": {"kpp": 30.0}}, "leg1_rev: unknown parameter 'kpp' .did you mean 'kp'"),
        ({"leg1_rev": {"kp": float("inf")}}, "kp needs a finite number"),
    ],
)
def test_a_robot_mapping_built_elsewhere_is_checked_too(robot_overrides, expected):
    with pytest.raises(GainError, match=expected):
        resolve(load_description("3dsr").joint_names, {}, "", robot_overrides)

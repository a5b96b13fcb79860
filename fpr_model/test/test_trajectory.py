"""Reference trajectory generator (fpr_model.trajectory): Table 2, C^2 continuity, eq. A.6
consistency, the 180 deg yaw turn direction and no quaternion sign flips."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fpr_model import quaternion as quat
from fpr_model.description import load_description
from fpr_model.trajectory import (
    Trajectory,
    TrajectoryError,
    Waypoint,
    blend,
    load_trajectory,
    parse_trajectory,
)

JOINTS = load_description("3dsr").joint_names


@pytest.fixture(scope="module")
def table2() -> Trajectory:
    return load_trajectory("table2", joint_names=JOINTS)


def _rot_err(h1: np.ndarray, h2: np.ndarray) -> float:
    return float(np.linalg.norm(quat.log_map(quat.hamilton(h1, quat.conjugate(h2)))))


def test_table2_duration_and_waypoints(table2):
    assert table2.duration_s == pytest.approx(80.0)
    assert len(table2.waypoints) == 15
    assert table2.degree == 9
    for i, w in enumerate(table2.waypoints):
        s = table2.sample(w.t_s)
        np.testing.assert_allclose(s.q[0:3], w.position_m, atol=1e-12)
        np.testing.assert_allclose(s.q[7:], w.joints, atol=1e-12)
        assert _rot_err(s.q[3:7], table2.waypoint_configuration(i)[3:7]) < 1e-9
        # rest-to-rest: at rest at every waypoint
        np.testing.assert_allclose(s.v, 0.0, atol=1e-12)
        np.testing.assert_allclose(s.dv, 0.0, atol=1e-12)
    # a couple of table values in degrees, as the paper writes them
    assert math.degrees(table2.waypoints[6].joints[1]) == pytest.approx(-71.6)
    assert math.degrees(table2.waypoints[11].rpy_rad[1]) == pytest.approx(-30.0)


@pytest.mark.parametrize("degree", [5, 7, 9])
def test_blend_boundary_conditions(degree):
    s0, ds0, dds0 = blend(0.0, degree)
    s1, ds1, dds1 = blend(1.0, degree)
    assert (s0, ds0, dds0) == (0.0, 0.0, 0.0)
    assert s1 == pytest.approx(1.0) and abs(ds1) < 1e-9 and abs(dds1) < 1e-9
    # monotone in between (no overshoot of a waypoint)
    taus = np.linspace(0, 1, 201)
    vals = [blend(t, degree)[0] for t in taus]
    assert np.all(np.diff(vals) >= -1e-12)


def test_c2_at_every_waypoint_numerically(table2):
    """q, v_q, dv_q continuous across each waypoint (left/right limits agree), and v_q, dv_q are
    the numerical derivatives of q and v_q (on the manifold for the orientation)."""
    eps = 1e-6
    for t in table2.waypoint_times_s[1:-1]:
        a, b = table2.sample(t - eps), table2.sample(t + eps)
        assert np.linalg.norm(a.q[0:3] - b.q[0:3]) < 1e-9
        assert _rot_err(a.q[3:7], b.q[3:7]) < 1e-9
        np.testing.assert_allclose(a.v, b.v, atol=1e-8)
        np.testing.assert_allclose(a.dv, b.dv, atol=1e-6)
    # derivative consistency everywhere, including the rotation (eq. A.6)
    h = 1e-5
    for t in np.linspace(0.3, 79.7, 157):
        s0, sp, sm = table2.sample(t), table2.sample(t + h), table2.sample(t - h)
        np.testing.assert_allclose((sp.q[0:3] - sm.q[0:3]) / (2 * h), s0.v[0:3], atol=1e-6)
        np.testing.assert_allclose((sp.q[7:] - sm.q[7:]) / (2 * h), s0.v[6:], atol=1e-6)
        hdot = (sp.q[3:7] - sm.q[3:7]) / (2 * h)
        np.testing.assert_allclose(quat.omega_from_hdot(s0.q[3:7], hdot), s0.v[3:6], atol=1e-6)
        np.testing.assert_allclose(quat.hdot_from_omega(s0.q[3:7], s0.v[3:6]), hdot, atol=1e-6)
        np.testing.assert_allclose((sp.v - sm.v) / (2 * h), s0.dv, atol=1e-5)


def test_yaw_turns_plus_180_and_back_without_sign_flip(table2):
    ts = np.arange(0.0, 80.0, 0.01)
    prev = None
    yaw_rate_45_53 = []
    yaw_rate_53_60 = []
    for t in ts:
        s = table2.sample(t)
        h = s.q[3:7]
        assert quat.is_unit(h, 1e-9)
        if prev is not None:
            assert float(h @ prev) > 0.99, f"quaternion jump at t={t}"
        prev = h
        if 45.0 < t < 53.0:
            yaw_rate_45_53.append(s.v[5])
        elif 53.0 < t < 60.0:
            yaw_rate_53_60.append(s.v[5])
    assert min(yaw_rate_45_53) >= 0.0 and max(yaw_rate_45_53) > 0.3
    assert max(yaw_rate_53_60) <= 0.0
    # integrated yaw: +180 deg then back to 0
    dt = 0.01
    assert math.degrees(sum(yaw_rate_45_53) * dt) == pytest.approx(180.0, abs=1.0)
    assert math.degrees(sum(yaw_rate_53_60) * dt) == pytest.approx(-180.0, abs=1.0)
    # halfway through the turn the platform is at +90 deg yaw, not -90
    rpy = quat.quat_to_rpy(table2.sample(49.0).q[3:7])
    assert math.degrees(rpy[2]) == pytest.approx(90.0, abs=1e-6)
    # and no roll/pitch motion during a pure yaw segment
    np.testing.assert_allclose(table2.sample(49.0).v[3:5], 0.0, atol=1e-12)


def test_negative_180_turn_goes_the_other_way():
    wps = [
        Waypoint(0.0, np.zeros(3), np.zeros(3), np.zeros(3)),
        Waypoint(4.0, np.zeros(3), np.array([0.0, 0.0, -math.pi]), np.zeros(3)),
    ]
    tr = Trajectory(wps, degree=5)
    assert tr.sample(2.0).v[5] < 0.0
    assert math.degrees(quat.quat_to_rpy(tr.sample(2.0).q[3:7])[2]) == pytest.approx(-90.0)


def test_pitch_segment_angular_velocity_about_y(table2):
    s = table2.sample(62.5)
    assert s.v[4] < 0.0  # pitching down to -30 deg
    np.testing.assert_allclose(s.v[[3, 5]], 0.0, atol=1e-12)
    rpy = quat.quat_to_rpy(table2.sample(67.0).q[3:7])
    assert math.degrees(rpy[1]) == pytest.approx(-30.0, abs=1e-9)


def test_clamped_outside_and_rejects_nan(table2):
    np.testing.assert_allclose(table2.sample(-5.0).q, table2.sample(0.0).q)
    np.testing.assert_allclose(table2.sample(100.0).q, table2.sample(80.0).q)
    with pytest.raises(TrajectoryError, match="finite"):
        table2.sample(float("nan"))


def _doc(**over):
    d = {
        "name": "t",
        "joint_names": ["a", "b"],
        "waypoints": [
            {"t_s": 0, "platform_position_m": [0, 0, 1], "platform_rpy_deg": [0, 0, 0],
             "joint_positions_deg": [10, 20]},
            {"t_s": 2, "platform_position_m": [0, 0, 2], "platform_rpy_deg": [0, 0, 0],
             "joint_positions_deg": {"b": 30, "a": 40}},
        ],
    }  # fmt: skip
    d.update(over)
    return d


def test_generic_format_mapping_and_reorder():
    tr = parse_trajectory(_doc(), joint_names=["b", "a"])
    np.testing.assert_allclose(np.degrees(tr.sample(0.0).q[7:]), [20, 10])
    np.testing.assert_allclose(np.degrees(tr.sample(2.0).q[7:]), [30, 40])


@pytest.mark.parametrize(
    "over, match",
    [
        ({"polynomial_degree": 6}, "polynomial_degree"),
        ({"waypoints": []}, "at least two"),
        ({"joint_names": ["a", "c"]}, "joint_names"),
    ],
)
def test_bad_files_name_the_problem(over, match):
    with pytest.raises(TrajectoryError, match=match):
        parse_trajectory(_doc(**over), joint_names=["a", "b"] if "c" in str(over) else None)


def test_bad_times_and_values():
    d = _doc()
    d["waypoints"][1]["t_s"] = 0
    with pytest.raises(TrajectoryError, match=r"waypoints\[1\].t_s"):
        parse_trajectory(d)
    d = _doc()
    d["waypoints"][0]["platform_position_m"] = [0, float("nan"), 1]
    with pytest.raises(TrajectoryError, match="platform_position_m"):
        parse_trajectory(d)
    with pytest.raises(TrajectoryError, match="do not match the robot"):
        parse_trajectory(_doc(), joint_names=["a", "b", "c"])
    d = _doc(joint_names=None)
    d["waypoints"][1]["joint_positions_deg"] = [1, 2]
    with pytest.raises(
        TrajectoryError, match=r"waypoints\[0\].joint_positions_deg: expected a list of 3"
    ):
        parse_trajectory(d, joint_names=["a", "b", "c"])


def test_fast_rotation_equals_quaternion_module():
    from fpr_model.trajectory import _rotate_left

    rng = np.random.default_rng(1)
    for _ in range(20):
        axis = rng.normal(0, 1, 3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(-4, 4)
        h = quat.exp_map(rng.normal(0, 1, 3))
        want = quat.hamilton(quat.exp_map(axis * angle), h)
        np.testing.assert_allclose(_rotate_left(tuple(axis), angle, h), want, atol=1e-14)

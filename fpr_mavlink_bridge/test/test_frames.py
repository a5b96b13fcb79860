"""ENU/FLU <-> NED/FRD attitude conversions and the (x, y, z, w) <-> (w, x, y, z) boundary."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fpr_mavlink_bridge import frames

# Vectors ENU -> NED and FLU -> FRD (each its own inverse).
P_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
P_FLU_FRD = np.diag([1.0, -1.0, -1.0])


def quat_from_axis_angle_xyzw(axis, angle_rad):
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    s = math.sin(angle_rad / 2.0)
    return (*(axis * s), math.cos(angle_rad / 2.0))


def test_identity_enu_flu_is_yaw_90_deg_in_ned():
    # Body x pointing east is a heading of +90 deg in NED; body z up is z down in FRD.
    q_wxyz = frames.q_enu_flu_xyzw_to_ned_frd_wxyz((0.0, 0.0, 0.0, 1.0))
    assert q_wxyz == pytest.approx((math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)))


@pytest.mark.parametrize("yaw_enu_deg", [0.0, 30.0, 90.0, -120.0, 179.0])
def test_yaw_only_maps_to_ned_heading(yaw_enu_deg):
    yaw_enu = math.radians(yaw_enu_deg)
    q_enu = quat_from_axis_angle_xyzw((0, 0, 1), yaw_enu)
    w, x, y, z = frames.q_enu_flu_xyzw_to_ned_frd_wxyz(q_enu)
    assert x == pytest.approx(0.0, abs=1e-12) and y == pytest.approx(0.0, abs=1e-12)
    yaw_ned = 2.0 * math.atan2(z, w)
    expected = frames.yaw_enu_to_ned_rad(yaw_enu)
    assert math.remainder(yaw_ned - expected, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
    assert expected == pytest.approx(math.remainder(math.pi / 2 - yaw_enu, 2 * math.pi))


def test_yaw_ned_frd_is_the_heading_of_the_attitude_also_tilted():
    """frames.yaw_ned_frd_rad (the emulated PX4s' heading) against the rotation matrix: the
    heading of body x projected on the horizontal plane, for tilted attitudes too."""
    for yaw_enu_deg, tilt_deg in [(0.0, 0.0), (30.0, 10.0), (-120.0, 25.0), (179.0, 5.0)]:
        q_yaw = quat_from_axis_angle_xyzw((0, 0, 1), math.radians(yaw_enu_deg))
        q_tilt = quat_from_axis_angle_xyzw((1, 0, 0), math.radians(tilt_deg))
        x1, y1, z1, w1 = q_yaw
        x2, y2, z2, w2 = q_tilt  # q_yaw * q_tilt: a roll about body x, then the heading
        q_enu = (
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        )
        q_ned = frames.q_enu_flu_xyzw_to_ned_frd_wxyz(q_enu)
        r = frames.rotation_matrix_xyzw(frames.wxyz_to_xyzw(q_ned))
        want = math.atan2(r[1, 0], r[0, 0])
        got = frames.yaw_ned_frd_rad(q_ned)
        assert math.remainder(got - want, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
        expected = frames.yaw_enu_to_ned_rad(math.radians(yaw_enu_deg))
        assert math.remainder(got - expected, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_roll_pitch_yaw_matches_matrix_change_of_frames():
    rng = np.random.default_rng(7)
    for _ in range(50):
        q = rng.normal(size=4)
        q = tuple(q / np.linalg.norm(q))
        r_enu_flu = frames.rotation_matrix_xyzw(q)
        q_ned_wxyz = frames.q_enu_flu_xyzw_to_ned_frd_wxyz(q)
        assert q_ned_wxyz[0] >= 0.0
        r_ned_frd = frames.rotation_matrix_xyzw(frames.wxyz_to_xyzw(q_ned_wxyz))
        np.testing.assert_allclose(r_ned_frd, P_NED_ENU @ r_enu_flu @ P_FLU_FRD, atol=1e-12)
        back = frames.q_ned_frd_wxyz_to_enu_flu_xyzw(q_ned_wxyz)
        np.testing.assert_allclose(back, frames.quat_canonical_xyzw(q), atol=1e-12)


def test_thrust_axis_up_in_enu_is_down_in_ned():
    # A drone pitched nose-down by 20 deg about ENU y (FLU left axis): thrust (+z FLU) tilts
    # towards +x ENU; in NED/FRD the thrust axis is -z FRD and must point the same way physically.
    q_enu = quat_from_axis_angle_xyzw((0, 1, 0), math.radians(20.0))
    thrust_dir_enu = frames.rotation_matrix_xyzw(q_enu) @ np.array([0.0, 0.0, 1.0])
    q_ned = frames.wxyz_to_xyzw(frames.q_enu_flu_xyzw_to_ned_frd_wxyz(q_enu))
    thrust_dir_ned = frames.rotation_matrix_xyzw(q_ned) @ np.array([0.0, 0.0, -1.0])
    np.testing.assert_allclose(thrust_dir_ned, P_NED_ENU @ thrust_dir_enu, atol=1e-12)
    assert thrust_dir_enu[0] > 0.3 and thrust_dir_ned[1] > 0.3  # east is NED y


def test_order_conversions_are_inverse_and_not_identity():
    q = (0.1, -0.2, 0.3, 0.927)
    assert frames.xyzw_to_wxyz(q) == (0.927, 0.1, -0.2, 0.3)
    assert frames.wxyz_to_xyzw(frames.xyzw_to_wxyz(q)) == q


def test_world_vectors_swap_x_y_and_flip_z_between_ned_and_enu():
    v_enu = (0.3, -1.2, 2.5)  # east, north, up
    v_ned = frames.vector_enu_to_ned(v_enu)
    assert v_ned == (-1.2, 0.3, -2.5)  # north, east, down
    assert frames.vector_ned_to_enu(v_ned) == v_enu
    # the same as the quaternion's change of frames applied to a vector
    r_ned_enu = frames.rotation_matrix_xyzw(frames.Q_NED_ENU_XYZW)
    np.testing.assert_allclose(r_ned_enu @ np.array(v_enu), v_ned, atol=1e-12)


def test_frames_module_needs_neither_rclpy_nor_pymavlink():
    import subprocess
    import sys

    code = (
        "import sys; import fpr_mavlink_bridge.frames, fpr_mavlink_bridge.thrust_curve; "
        "bad = [m for m in ('rclpy', 'pymavlink') if m in sys.modules]; print(bad); "
        "sys.exit(1 if bad else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stdout + out.stderr

"""Quaternion tools (Appendix A.1, eq. 25, eq. 33) with non-identity quaternions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fpr_model import quaternion as quat


def _random_quats(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        h = rng.normal(size=4)
        out.append(h / np.linalg.norm(h))
    return out


def test_hamilton_product_composes_rotations():
    for h1, h2 in zip(_random_quats(20, 1), _random_quats(20, 2), strict=True):
        R12 = quat.to_matrix(quat.hamilton(h1, h2))
        np.testing.assert_allclose(R12, quat.to_matrix(h1) @ quat.to_matrix(h2), atol=1e-12)
        np.testing.assert_allclose(quat.hamilton(h1, quat.conjugate(h1)), [0, 0, 0, 1], atol=1e-12)


def test_rotate_matches_matrix_and_eq_a4():
    p = np.array([0.3, -1.2, 2.0])
    for h in _random_quats(10, 3):
        pq = np.array([p[0], p[1], p[2], 0.0])
        conj = quat.hamilton(quat.hamilton(h, pq), quat.conjugate(h))
        np.testing.assert_allclose(quat.rotate(h, p), conj[:3], atol=1e-12)
        np.testing.assert_allclose(quat.rotate(h, p), quat.to_matrix(h) @ p, atol=1e-12)


def test_delta_epsilon_eq25():
    for h1, h2 in zip(_random_quats(20, 4), _random_quats(20, 5), strict=True):
        ref = quat.hamilton(h1, quat.conjugate(h2))[:3]
        np.testing.assert_allclose(quat.delta_epsilon(h1, h2), ref, atol=1e-12)
        np.testing.assert_allclose(quat.delta_epsilon(h1, h1), 0.0, atol=1e-12)
        # the same rotation written with the opposite sign has no error either
        np.testing.assert_allclose(quat.delta_epsilon(h1, -h1), 0.0, atol=1e-12)
    # small error: about half the world-frame rotation vector from h to h_d
    h = quat.rpy_to_quat(0.2, -0.4, 1.0)
    rv = np.array([1e-4, -2e-4, 3e-4])
    h_d = quat.hamilton(quat.exp_map(rv), h)
    np.testing.assert_allclose(quat.delta_epsilon(h_d, h), rv / 2, atol=1e-10)


def test_eq_a6_rates_round_trip_and_finite_difference():
    rng = np.random.default_rng(6)
    for h in _random_quats(10, 7):
        omega = rng.normal(size=3)
        hdot = quat.hdot_from_omega(h, omega)
        np.testing.assert_allclose(quat.omega_from_hdot(h, hdot), omega, atol=1e-12)
        dt = 1e-7
        h_next = quat.hamilton(quat.exp_map(omega * dt), h)  # world-frame angular velocity
        np.testing.assert_allclose((h_next - h) / dt, hdot, atol=1e-6)


@pytest.mark.parametrize("angle", [0.0, 0.5, 2.0, math.pi - 1e-9, math.pi])
def test_from_matrix_accurate_up_to_180_degrees(angle):
    for axis in ([1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 2, -2]):
        u = np.array(axis, dtype=float) / np.linalg.norm(axis)
        h = quat.from_parts(math.cos(angle / 2), math.sin(angle / 2) * u)
        back = quat.from_matrix(quat.to_matrix(h))
        # same rotation, sign fixed to eta >= 0
        assert abs(abs(back @ h) - 1.0) < 1e-12
        assert back[3] >= 0.0
        np.testing.assert_allclose(quat.to_matrix(back), quat.to_matrix(h), atol=1e-12)


def test_rpy_round_trip_and_convention():
    h = quat.rpy_to_quat(0.1, -0.3, 2.5)
    np.testing.assert_allclose(quat.quat_to_rpy(h), [0.1, -0.3, 2.5], atol=1e-12)
    # pure yaw of 90 deg turns x into y (ENU, right-handed about z)
    hz = quat.rpy_to_quat(0.0, 0.0, math.pi / 2)
    np.testing.assert_allclose(quat.rotate(hz, np.array([1.0, 0, 0])), [0, 1, 0], atol=1e-12)


def test_exp_log_and_boundary_order():
    rv = np.array([0.4, -0.2, 1.1])
    np.testing.assert_allclose(quat.log_map(quat.exp_map(rv)), rv, atol=1e-12)
    h = quat.rpy_to_quat(0.3, 0.2, -0.7)
    wxyz = quat.xyzw_to_wxyz(h)
    assert wxyz[0] == h[3] and wxyz[1] == h[0]
    np.testing.assert_allclose(quat.wxyz_to_xyzw(wxyz), h)


def test_is_unit_and_normalized_reject_bad_input():
    assert quat.is_unit(quat.rpy_to_quat(0.1, 0.2, 0.3))
    assert not quat.is_unit(np.array([0.0, 0.0, 0.0, 2.0]))
    assert not quat.is_unit(np.array([np.nan, 0.0, 0.0, 1.0]))
    with pytest.raises(ValueError):
        quat.normalized(np.zeros(4))


def test_z_axis_is_the_third_column_of_the_normalised_matrix():
    rng = np.random.default_rng(8)
    for _ in range(100):
        h = rng.normal(size=4) * rng.uniform(0.2, 3.0)  # not unit, not identity
        want = quat.to_matrix(quat.normalized(h))[:, 2]
        np.testing.assert_allclose(quat.z_axis(h), want, rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="quaternion"):
        quat.z_axis((0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="quaternion"):
        quat.z_axis((math.nan, 0.0, 0.0, 1.0))


def test_hamilton_is_pinocchios_product_and_the_one_the_relay_and_autopilot_use():
    """fpr_model's product, fpr_common's (the relay's frames, fpr_sim's autopilot) and
    Pinocchio's Quaternion product agree on non-identity quaternions."""
    import pinocchio as pin

    from fpr_common.quat import hamilton_xyzw

    hs = _random_quats(20, seed=7)
    for h1, h2 in zip(hs[::2], hs[1::2], strict=True):
        assert abs(h1[3]) < 0.999 and abs(h2[3]) < 0.999  # not (near) the identity
        x1, y1, z1, w1 = h1
        x2, y2, z2, w2 = h2
        p = pin.Quaternion(w1, x1, y1, z1) * pin.Quaternion(w2, x2, y2, z2)
        want = np.array([p.x, p.y, p.z, p.w])
        np.testing.assert_allclose(quat.hamilton(h1, h2), want, atol=1e-14)
        one = hamilton_xyzw(h1.tolist(), h2.tolist())
        np.testing.assert_array_equal(quat.hamilton(h1, h2), one)

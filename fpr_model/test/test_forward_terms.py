"""forward_acceleration (one ABA pass) equals forward_dynamics(evaluate()) (eq. 23) at random
configurations, velocities and forces, for every robot description (any platform attitude)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fpr_model.description import load_description
from fpr_model.forward_terms import forward_acceleration, forward_acceleration_force_gain
from fpr_model.model import FprModel

ROBOTS = sorted(
    p.stem for p in (Path(__file__).resolve().parents[2] / "config" / "robots").glob("*.yaml")
)


def random_states(model: FprModel, seed: int, count: int):
    """count (q, v, f, rng): any platform attitude, velocities ~1, forces around hover."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = model.random_configuration(rng, spread_rad=1.0, spread_m=1.0)
        v = rng.normal(0.0, 1.0, model.n_q)
        yield q, v, model.hover_forces(q) + rng.normal(0.0, 5.0, 3 * model.n), rng


@pytest.mark.parametrize("robot", ROBOTS or ["3dsr"])
def test_forward_acceleration_equals_evaluate(robot):
    model = FprModel(load_description(robot))
    for q, v, f, _ in random_states(model, 5, 30):
        want = model.forward_dynamics(model.evaluate(q, v), f)
        got = forward_acceleration(model, q, v, f)
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10 * np.abs(want).max())


def test_forward_acceleration_rejects_non_finite_forces():
    model = FprModel(load_description("3dsr"))
    q = model.nominal_configuration()
    f = model.hover_forces(q)
    f[0] = np.inf
    with np.errstate(all="ignore"), pytest.raises(ValueError, match="non-finite"):
        forward_acceleration(model, q, np.zeros(model.n_q), f)


@pytest.mark.parametrize("robot", ROBOTS or ["3dsr"])
def test_force_gain_is_the_derivative_in_the_force_scale(robot):
    """(a, g) at scale s: a = forward_dynamics of s f, and g = d a / d s by central differences
    of forward_dynamics (independent path: crba + rnea + a dense solve)."""
    model = FprModel(load_description(robot))
    for q, v, f, rng in random_states(model, 11, 20):
        s = float(rng.uniform(0.7, 1.3))
        a, g = forward_acceleration_force_gain(model, q, v, f, s)
        ev = model.evaluate(q, v)
        want = model.forward_dynamics(ev, s * f)
        np.testing.assert_allclose(a, want, rtol=1e-9, atol=1e-9 * np.abs(want).max())
        h = 1e-4
        fd = model.forward_dynamics(ev, (s + h) * f) - model.forward_dynamics(ev, (s - h) * f)
        fd /= 2 * h
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max())
        assert np.abs(g).max() > 1e-3  # not trivially zero


def test_force_acceleration_map_is_m_inverse_j_transpose_from_evaluate():
    """G = M^-1 J^T from ABA's M^-1 equals the dense solve on evaluate()'s M and J, at tilted,
    moving configurations, whether or not forward_acceleration has just prepared the buffers."""
    from fpr_model.forward_terms import force_acceleration_map, forward_acceleration

    model = FprModel(load_description("3dsr"))
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = model.nominal_configuration().copy()
        h = rng.normal(size=4)
        q[3:7] = h / np.linalg.norm(h)
        q[7:] += rng.normal(scale=0.3, size=q.size - 7)
        v = rng.normal(size=model.n_q)
        ev = model.evaluate(q, v)
        expected = np.linalg.solve(ev.M, ev.J.T)
        np.testing.assert_allclose(force_acceleration_map(model, q, v), expected, atol=1e-10)
        forward_acceleration(model, q, v, rng.normal(size=3 * model.n))
        G = force_acceleration_map(model, q, v, prepared=True)
        np.testing.assert_allclose(G, expected, atol=1e-10)
        # and it is the force derivative of the forward dynamics itself
        f0 = rng.normal(size=3 * model.n)
        df = rng.normal(size=3 * model.n)
        a0 = forward_acceleration(model, q, v, f0)
        a1 = forward_acceleration(model, q, v, f0 + df)
        np.testing.assert_allclose(a1 - a0, G @ df, atol=1e-9)


def test_set_rotation_is_eigens_rotation_matrix_bit_for_bit():
    """T's R^T blocks from floats equal Pinocchio's (Eigen's) toRotationMatrix().T exactly, for
    unit and slightly non-unit quaternions (the filter's are unit to rounding)."""
    import pinocchio as pin

    model = FprModel(load_description("3dsr"))
    buf = model._buf
    rng = np.random.default_rng(3)
    for i in range(2000):
        h = rng.normal(size=4)
        h /= np.linalg.norm(h)
        if i % 2:
            h *= 1.0 + 1e-6 * rng.normal()
        buf.set_rotation(h)
        want = np.eye(model.n_q)
        want[0:3, 0:3] = want[3:6, 3:6] = pin.Quaternion(h).toRotationMatrix().T
        assert np.array_equal(buf.T, want), h


@pytest.mark.parametrize("robot", ROBOTS or ["3dsr"])
def test_prepared_tip_jacobians_equal_the_joint_jacobian_path(robot):
    """The tip Jacobians forward_acceleration leaves in the buffers (one computeFrameJacobian a
    tip) equal J of eq. 9 from computeJointJacobians + getFrameJacobian (FprModel.jacobian) to
    1e-12, and its acceleration equals ABA fed that J's forces to 1e-12."""
    import pinocchio as pin

    from fpr_model.model import LWA

    model = FprModel(load_description(robot))
    buf = model._buf
    n3 = 3 * model.n
    for q, v, f, _ in random_states(model, 13, 20):
        got = forward_acceleration(model, q, v, f)
        J = model.jacobian(q)
        np.testing.assert_allclose(buf.JM[:n3].dot(buf.T), J, rtol=0, atol=1e-12)
        # the same pass on the joint-Jacobian path (the filter's before this was written)
        pin.computeJointJacobians(buf.model, buf.data, q)
        jm = np.vstack(
            [pin.getFrameJacobian(buf.model, buf.data, fr, LWA)[:3] for fr, _ in buf.tip_rows]
        )
        buf.set_rotation(q[3:7])
        v_pin = buf.T.dot(v)
        a = pin.aba(buf.model, buf.data, q, v_pin, f.dot(jm)).copy()
        u, w = v_pin[0:3], v_pin[3:6]
        a[0:3] += np.cross(w, u)
        want = a.dot(buf.T)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * max(1.0, np.abs(want).max()))
